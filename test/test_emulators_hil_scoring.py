"""The emulated bench's scorer, on synthetic messages with known errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lct_ff.bench.hil import HilEmulation
from lct_ff.core.quaternion import quat_from_rotvec, quat_multiply
from lct_ff.drivers.emulators import MotionTruth
from lct_ff.ros import convert
from lct_ff.sim.scenario import scenario_motion

EPOCH_NS = 1_800_000_000_000_000_000
RATE_HZ = 200.0


def _scorer():
    h = HilEmulation()
    h.scenario, h.scenario_file, h.rate_hz, h.epoch_ns = 'paper', '', RATE_HZ, EPOCH_NS
    return h


def _truth():
    return MotionTruth(scenario_motion('paper'), 0.0, 12.0, dt_s=1e-4)


@pytest.mark.parametrize('tilt_rad', [0.0, 1e-4, 3e-3])
def test_rmse_against_the_motion(tilt_rad):
    rng = np.random.default_rng(0)
    # estimates at irregular stamps (not on any grid), each tilted by tilt_rad about a random
    # axis: the pointing error of a tilt about a random axis is the tilt times |sin(axis, z)|
    t_s = np.sort(rng.uniform(0.5, 10.0, 400))
    t_ns = EPOCH_NS + np.round(t_s * 1e9).astype(np.int64)
    axes = rng.normal(size=(t_s.size, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    q_true = _truth().q_at_scenario((t_ns - EPOCH_NS) / 1e9)
    q_est = quat_multiply(quat_from_rotvec(axes * tilt_rad), q_true)
    msgs = {'/lct/attitude': [convert.quaternion_stamped(int(t), q, 'hexapod')
                              for t, q in zip(t_ns, q_est)]}
    out = _scorer().summarise(msgs, EPOCH_NS, EPOCH_NS + 11 * 10**9)
    # the boresight z moves by the tilt times the sine between axis and z (Eq 21-22)
    body_z = np.einsum('nij,j->ni', _attitude(q_true), [0.0, 0.0, 1.0])
    sin_axis_z = np.linalg.norm(np.cross(axes, body_z), axis=1)
    expected = math.degrees(tilt_rad * math.sqrt(np.mean(sin_axis_z ** 2)))
    # slerp truth on a 1 ms grid is exact to ~5e-9 rad; small-angle tilt to (tilt^2)
    assert out['rmse_alpha_deg_vs_motion'] == pytest.approx(expected, abs=1e-6)
    assert out['rmse_alpha_samples'] == t_s.size


def _attitude(q):
    from lct_ff.core.quaternion import attitude_matrix
    return attitude_matrix(q)


@pytest.mark.parametrize('offset_us', [0.0, 250.0, -1200.0])
def test_gyro_stamp_error(offset_us):
    n = np.arange(100, 1100)
    t_ns = EPOCH_NS + np.round(n * 1e9 / RATE_HZ + offset_us * 1e3).astype(np.int64)
    msgs = {'/gyro/rate_raw': [convert.vector3_stamped(int(t), (0.0, 0.0, 0.0), 'gyro')
                               for t in t_ns]}
    out = _scorer().summarise(msgs, EPOCH_NS, EPOCH_NS + 10 * 10**9)
    g = out['gyro_stamp_error_us']
    assert g['median'] == pytest.approx(offset_us, abs=1e-3)
    assert g['max_abs'] == pytest.approx(abs(offset_us), abs=1e-3)


def test_messages_outside_the_window_are_ignored():
    msgs = {'/lct/attitude': [convert.quaternion_stamped(EPOCH_NS - 10**9, (0, 0, 0, 1), 'h')],
            '/gyro/rate_raw': [convert.vector3_stamped(EPOCH_NS + 20 * 10**9, (0, 0, 0), 'g')]}
    out = _scorer().summarise(msgs, EPOCH_NS, EPOCH_NS + 10 * 10**9)
    assert 'rmse_alpha_deg_vs_motion' not in out and 'gyro_stamp_error_us' not in out
