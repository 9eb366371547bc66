"""IAM-20380 register scaling used on the wire (TDK InvenSense datasheet DS-000195, ref. [24]).

The driver's own constants, from the datasheet (not from the sensor model in
:mod:`lct_ff.sim.gyro_model`, which carries the emulated device's: a test holds the two equal,
so a wrong value in either shows):

- Rate: ``GYRO_[XYZ]OUT`` are signed 16-bit counts; the sensitivity depends on ``FS_SEL``
  (0..3: ±250, ±500, ±1000, ±2000 dps at 131, 65.5, 32.8, 16.4 LSB/dps, datasheet table 1).
  Every sample frame carries the ``FS_SEL`` the device is running at; :func:`check_full_scale`
  refuses a frame whose range is not the configured one (a silent factor 2-8 otherwise).
- Validity (:class:`SampleValidity`): a sample with an axis at or near full scale is flagged
  (the true rate may be beyond it), as is every axis of a sample whose frame reports a FIFO
  overflow; a flagged axis is published as ``±inf`` (REP 117: beyond the measurement range).
- Temperature: ``TEMP_OUT`` signed 16-bit, ``T = (TEMP_OUT - RoomTemp_Offset) / 326.8 + 25`` °C
  with ``RoomTemp_Offset = 0`` LSB (datasheet typical values).
"""
from __future__ import annotations

import math

import numpy as np

from lct_ff.drivers.frames import GYRO_FLAG_FIFO_OVERFLOW
from lct_ff.errors import LctFfError

#: FS_SEL -> full-scale range (deg/s), datasheet register GYRO_CONFIG
FS_SEL_DPS = (250, 500, 1000, 2000)
#: FS_SEL -> sensitivity scale factor (LSB per deg/s), datasheet table 1
SENSITIVITY_LSB_PER_DPS = (131.0, 65.5, 32.8, 16.4)
TEMP_SENSITIVITY_LSB_PER_C = 326.8
TEMP_ROOM_OFFSET_LSB = 0.0
TEMP_ROOM_C = 25.0
_RAD_PER_DEG = math.pi / 180.0


def full_scale_dps(fs_sel: int) -> int:
    if int(fs_sel) not in (0, 1, 2, 3):
        raise LctFfError(f'FS_SEL must be 0..3, got {fs_sel!r}')
    return FS_SEL_DPS[int(fs_sel)]


def fs_sel_from_dps(dps: int) -> int:
    if int(dps) not in FS_SEL_DPS:
        raise LctFfError(f'full-scale range must be one of {FS_SEL_DPS} dps, got {dps!r}')
    return FS_SEL_DPS.index(int(dps))


def check_full_scale(configured_dps: int, reported_fs_sel: int) -> None:
    """Raise :class:`LctFfError` unless the device's ``FS_SEL`` is the configured range."""
    reported = full_scale_dps(reported_fs_sel)
    if int(configured_dps) != reported:
        raise LctFfError(f'the gyro reports FS_SEL={int(reported_fs_sel)} (±{reported} dps) '
                         f'but full_scale_dps is configured as {int(configured_dps)}: its rates '
                         f'would be scaled {reported / int(configured_dps):g}x wrong')


def rate_rad_s_from_counts(counts, fs_sel: int) -> np.ndarray:
    """Rate counts -> rad/s for the frame's FS_SEL (datasheet sensitivity)."""
    sens = SENSITIVITY_LSB_PER_DPS[FS_SEL_DPS.index(full_scale_dps(fs_sel))]
    return np.asarray(counts, dtype=float) / sens * _RAD_PER_DEG


def counts_from_rate_rad_s(omega_rad_s, fs_sel: int) -> np.ndarray:
    """rad/s -> rate counts (rounded, clipped to int16) for FS_SEL."""
    sens = SENSITIVITY_LSB_PER_DPS[FS_SEL_DPS.index(full_scale_dps(fs_sel))]
    c = np.rint(np.asarray(omega_rad_s, dtype=float) / _RAD_PER_DEG * sens)
    return np.clip(c, -32768, 32767).astype(np.int16)


def temperature_c_from_counts(temp_counts):
    """``TEMP_OUT`` counts -> °C."""
    return ((np.asarray(temp_counts, dtype=float) - TEMP_ROOM_OFFSET_LSB)
            / TEMP_SENSITIVITY_LSB_PER_C + TEMP_ROOM_C)


def temp_counts_from_c(temperature_c) -> np.ndarray:
    """°C -> ``TEMP_OUT`` counts (rounded, clipped to int16)."""
    c = np.rint((np.asarray(temperature_c, dtype=float) - TEMP_ROOM_C)
                * TEMP_SENSITIVITY_LSB_PER_C + TEMP_ROOM_OFFSET_LSB)
    return np.clip(c, -32768, 32767).astype(np.int16)


class SampleValidity:
    """Flags gyro samples that must not reach the estimate (the driver's sample path).

    Parameters
    ----------
    full_scale_dps : int
        The configured range (sim backend); a serial reading carries its frame's ``FS_SEL``.
    fraction : float
        An axis at or beyond ``fraction`` of the full scale is flagged (0.99: the last 1 %,
        where the sensor may already have clipped).
    """

    def __init__(self, full_scale_dps: float, fraction: float = 0.99):
        self.full_scale_dps = float(full_scale_dps)
        self.fraction = float(fraction)
        self.flagged = 0
        self.overflow = 0
        self.last_ns: int | None = None

    def flags(self, polled, samples, fault_end_ns: int | None = None) -> list:
        """Per sample: None (valid) or the rate to publish (flagged axes ``±inf``).
        ``fault_end_ns``: samples stamped before it read the full scale on every axis (an
        injected saturation, ``gyro_driver`` parameter ``fault_full_scale_s``)."""
        out = []
        for reading, (t_ns, omega, _temp) in zip(polled, samples):
            fs_sel = getattr(reading, 'fs_sel', None)
            fs = full_scale_dps(fs_sel) if fs_sel is not None else self.full_scale_dps
            w = np.array(omega, dtype=float)
            if fault_end_ns is not None and t_ns < fault_end_ns:
                w = np.where(w < 0, -1.0, 1.0) * float(
                    rate_rad_s_from_counts(32767, fs_sel_from_dps(int(fs))))
            mask = np.abs(w) >= self.fraction * fs * math.pi / 180.0
            if int(getattr(reading, 'flags', 0)) & GYRO_FLAG_FIFO_OVERFLOW:
                mask[:] = True
                self.overflow += 1
            if mask.any():
                w[mask] = np.copysign(np.inf, w[mask])
                self.flagged += 1
                self.last_ns = int(t_ns)
                out.append(w)
            else:
                out.append(None)
        return out

    def message(self) -> str:
        return (f'{self.flagged} samples flagged at full scale or invalid (last stamped '
                f'{self.last_ns} ns): published as +-inf, the estimate on them is invalid')

    def status(self) -> dict:
        return {'flagged_samples': self.flagged, 'fifo_overflow_samples': self.overflow}
