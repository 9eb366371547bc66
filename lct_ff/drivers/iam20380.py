"""IAM-20380 register scaling used on the wire (TDK InvenSense datasheet DS-000195, ref. [24]).

- Rate: ``GYRO_[XYZ]OUT`` are signed 16-bit counts; the sensitivity depends on ``FS_SEL``
  (0..3: ±250, ±500, ±1000, ±2000 dps at 131, 65.5, 32.8, 16.4 LSB/dps). The conversion itself
  is the sensor model's (:func:`lct_ff.sim.gyro_model.rate_from_counts` /
  :func:`~lct_ff.sim.gyro_model.counts_from_rate`), so the emulator and the driver quantise
  exactly as the simulation does.
- Temperature: ``TEMP_OUT`` signed 16-bit, ``T = (TEMP_OUT - RoomTemp_Offset) / 326.8 + 25`` °C
  with ``RoomTemp_Offset = 0`` LSB (datasheet typical values).
"""
from __future__ import annotations

import numpy as np

from lct_ff.errors import LctFfError
from lct_ff.sim import gyro_model

#: FS_SEL -> full-scale range (deg/s)
FS_SEL_DPS = (250, 500, 1000, 2000)
TEMP_SENSITIVITY_LSB_PER_C = 326.8
TEMP_ROOM_OFFSET_LSB = 0.0
TEMP_ROOM_C = 25.0


def full_scale_dps(fs_sel: int) -> int:
    if int(fs_sel) not in (0, 1, 2, 3):
        raise LctFfError(f'FS_SEL must be 0..3, got {fs_sel!r}')
    return FS_SEL_DPS[int(fs_sel)]


def fs_sel_from_dps(dps: int) -> int:
    if int(dps) not in FS_SEL_DPS:
        raise LctFfError(f'full-scale range must be one of {FS_SEL_DPS} dps, got {dps!r}')
    return FS_SEL_DPS.index(int(dps))


def rate_rad_s_from_counts(counts, fs_sel: int) -> np.ndarray:
    """Rate counts -> rad/s for the frame's FS_SEL."""
    return gyro_model.rate_from_counts(counts, full_scale_dps(fs_sel))


def counts_from_rate_rad_s(omega_rad_s, fs_sel: int) -> np.ndarray:
    """rad/s -> rate counts (rounded, clipped to int16) for FS_SEL."""
    return gyro_model.counts_from_rate(omega_rad_s, full_scale_dps(fs_sel))


def temperature_c_from_counts(temp_counts):
    """``TEMP_OUT`` counts -> °C."""
    return ((np.asarray(temp_counts, dtype=float) - TEMP_ROOM_OFFSET_LSB)
            / TEMP_SENSITIVITY_LSB_PER_C + TEMP_ROOM_C)


def temp_counts_from_c(temperature_c) -> np.ndarray:
    """°C -> ``TEMP_OUT`` counts (rounded, clipped to int16)."""
    c = np.rint((np.asarray(temperature_c, dtype=float) - TEMP_ROOM_C)
                * TEMP_SENSITIVITY_LSB_PER_C + TEMP_ROOM_OFFSET_LSB)
    return np.clip(c, -32768, 32767).astype(np.int16)
