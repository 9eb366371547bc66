"""IAM-20380 register scaling used on the wire (TDK InvenSense datasheet DS-000195, ref. [24]).

The driver's own constants, from the datasheet (not from the sensor model in
:mod:`lct_ff.sim.gyro_model`, which carries the emulated device's: a test holds the two equal,
so a wrong value in either shows):

- Rate: ``GYRO_[XYZ]OUT`` are signed 16-bit counts; the sensitivity depends on ``FS_SEL``
  (0..3: ±250, ±500, ±1000, ±2000 dps at 131, 65.5, 32.8, 16.4 LSB/dps, datasheet table 1).
  Every sample frame carries the ``FS_SEL`` the device is running at; :func:`check_full_scale`
  refuses a frame whose range is not the configured one (a silent factor 2-8 otherwise).
- Temperature: ``TEMP_OUT`` signed 16-bit, ``T = (TEMP_OUT - RoomTemp_Offset) / 326.8 + 25`` °C
  with ``RoomTemp_Offset = 0`` LSB (datasheet typical values).
"""
from __future__ import annotations

import math

import numpy as np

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
