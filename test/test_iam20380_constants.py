"""IAM-20380: the driver's datasheet constants and the emulator's are separate and agree, and a
gyro that runs at another full-scale range than configured is refused, not mis-scaled."""
from __future__ import annotations

import ast
import math
from pathlib import Path
import time

import numpy as np
import pytest
from ros_helpers import poll_until

from lct_ff.drivers import iam20380 as iam
from lct_ff.drivers.backends import SerialGyroBackend
from lct_ff.drivers.clock_sync import ClockSyncConfig
from lct_ff.drivers.emulators import MotionTruth, TerminalEmulator, TerminalEmulatorConfig
from lct_ff.drivers.terminal_link import Backoff, LinkConfig
from lct_ff.errors import LctFfError
from lct_ff.sim import gyro_model
from lct_ff.sim.scenario import ConstantRate

ROOT = Path(__file__).resolve().parents[1]


def test_the_driver_does_not_import_the_sensor_model():
    tree = ast.parse((ROOT / 'lct_ff' / 'drivers' / 'iam20380.py').read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(m and m.startswith('lct_ff.sim') for m in mods), mods


def test_driver_and_emulator_constants_agree():
    assert iam.FS_SEL_DPS == gyro_model.FS_SEL_DPS
    assert iam.SENSITIVITY_LSB_PER_DPS == tuple(gyro_model.SENSITIVITY_LSB_PER_DPS[d]
                                                for d in gyro_model.FS_SEL_DPS)


@pytest.mark.parametrize('fs_sel', [0, 1, 2, 3])
def test_emulator_counts_read_back_by_the_driver(fs_sel):
    dps = gyro_model.FS_SEL_DPS[fs_sel]
    w = np.radians(np.linspace(-0.99 * dps, 0.99 * dps, 2001))
    counts = gyro_model.counts_from_rate(w, dps)          # what the emulator puts on the wire
    back = iam.rate_rad_s_from_counts(counts, fs_sel)     # what the driver reads
    np.testing.assert_allclose(back, gyro_model.rate_from_counts(counts, dps), rtol=1e-15,
                               atol=0)
    # within half a count of the rate it encoded
    assert np.max(np.abs(back - w)) <= 0.5 / iam.SENSITIVITY_LSB_PER_DPS[fs_sel] * math.pi / 180
    np.testing.assert_array_equal(iam.counts_from_rate_rad_s(back, fs_sel), counts)


@pytest.mark.parametrize('configured, fs_sel', [(250, 1), (500, 0), (2000, 3)])
def test_check_full_scale(configured, fs_sel):
    if configured == iam.FS_SEL_DPS[fs_sel]:
        iam.check_full_scale(configured, fs_sel)
        return
    with pytest.raises(LctFfError, match=f'reports FS_SEL={fs_sel}.*configured as '
                                         f'{configured}'):
        iam.check_full_scale(configured, fs_sel)


def _rig(tmp_path, fs_sel, full_scale_dps):
    truth = MotionTruth(ConstantRate(rate_rad_s=(0.1, -0.05, 0.02)), t_epoch_s=time.time(),
                        duration_s=30.0, dt_s=1e-3)
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth, TerminalEmulatorConfig(fs_sel=fs_sel))
    emu.start()
    be = SerialGyroBackend(LinkConfig(str(emu.port.link_path),
                                      backoff=Backoff(initial_s=0.02, max_s=0.1)),
                           ClockSyncConfig(min_latency_s=0.0), full_scale_dps=full_scale_dps)
    return emu, be


def test_a_gyro_at_another_full_scale_is_refused_not_misscaled(tmp_path):
    emu, be = _rig(tmp_path, fs_sel=1, full_scale_dps=250)     # ±500 dps device, 250 set
    got = []
    try:
        assert poll_until(lambda: got.extend(be.poll()) or be.fs_mismatch >= 200, 20.0)
    finally:
        be.close()
        emu.stop()
    assert got == []                                         # no sample mis-scaled 2x
    assert 'FS_SEL=1 (±500 dps)' in be.fs_error and 'configured as 250' in be.fs_error
    assert be.diagnostics()['fs_mismatch'] == be.fs_mismatch


def test_the_matching_full_scale_passes(tmp_path):
    emu, be = _rig(tmp_path, fs_sel=1, full_scale_dps=500)
    got = []
    try:
        assert poll_until(lambda: got.extend(be.poll()) or len(got) >= 100, 20.0)
    finally:
        be.close()
        emu.stop()
    assert be.fs_mismatch == 0 and be.fs_error == ''
    w = np.array([r.omega_sensor_rad_s for r in got])
    np.testing.assert_allclose(w.mean(0), (0.1, -0.05, 0.02), atol=0.01)


def test_the_emulated_gyro_carries_the_as_built_errors(tmp_path):
    """The terminal emulator's sensor has the gain and offset it is given (the bench passes
    gyro_driver's, so the bench calibration fits the emulated HIL gyro too)."""
    g = (1.004, 0.0015, 0.001, -0.0005, 0.997, 0.002, -0.0018, -0.0015, 1.002)
    truth = MotionTruth(ConstantRate(rate_rad_s=(0.0, 0.0, 0.0)), t_epoch_s=time.time(),
                        duration_s=5.0, dt_s=1e-3)
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth, TerminalEmulatorConfig(
        gain_matrix=g, offset_rad_s=(9e-4, -6e-4, 4e-4)))
    cfg = emu._make_sensor().config
    np.testing.assert_array_equal(np.ravel(cfg.gain_matrix), g)
    np.testing.assert_array_equal(cfg.offset_rad_s, (9e-4, -6e-4, 4e-4))
