"""The display frame tree (lct_ff.core.frames) against the chain it draws.

The beam frame must turn the way the FSM chain compensates: with a perfect estimate, no
pattern and no limit acting, the beam's direction in the reference stays where the target
puts it while the body turns (exact for a single-axis error, second order for a mixed one).
"""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lct_ff.core import frames
from lct_ff.core.fsm import PAPER_AXIS_MAP, FsmChainConfig, FsmFeedForward
from lct_ff.errors import LctFfError

CFG = FsmChainConfig(slew_rate_max_rad_s=1e6)     # no slew limit in one step from rest
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def _beam_in_reference(q_body, mech):
    return frames.beam_direction_reference(q_body, frames.fsm_in_body(CFG.axis_map),
                                           frames.beam_from_mech(mech, CFG))


def test_fsm_frame_points_the_rest_beam_along_minus_body_x():
    q = frames.fsm_in_body(PAPER_AXIS_MAP)
    r = Rotation.from_quat(q)
    np.testing.assert_allclose(r.apply([0, 0, 1]), [-1, 0, 0], atol=1e-15)   # FSM z = −x
    np.testing.assert_allclose(r.apply([1, 0, 0]), [0, 0, 1], atol=1e-15)    # FSM x = z
    # v_fsm = T v_body (Eq 10)
    v = np.array([0.3, -0.2, 0.9])
    np.testing.assert_allclose(r.inv().apply(v), np.asarray(PAPER_AXIS_MAP, float) @ v,
                               atol=1e-15)


@pytest.mark.parametrize('rotvec, tol', [
    ([1e-3, 0, 0], 1e-15),          # roll about the beam: no pointing change, no command
    ([0, 1e-3, 0], 1e-15),
    ([0, 0, 1e-3], 1e-15),
    ([0, -2e-3, 0], 1e-15),
    ([2e-3, -1e-3, 3e-3], 2e-5),    # mixed: second-order terms (~|θ|²)
    ([0, 5e-3, -4e-3], 5e-5),
])
def test_compensated_beam_stays_on_the_target_in_the_reference(rotvec, tol):
    target_beam = _beam_in_reference(IDENTITY, [0.0, 0.0])
    q_body = Rotation.from_rotvec(rotvec).as_quat()
    cmd = FsmFeedForward(CFG).step(0.0, q_body, IDENTITY)
    assert not cmd.saturated
    compensated = _beam_in_reference(q_body, cmd.theta_mech_rad)
    uncompensated = _beam_in_reference(q_body, [0.0, 0.0])
    assert np.linalg.norm(compensated - target_beam) <= tol
    moved = math.hypot(rotvec[1], rotvec[2])        # what a body error does to the LOS
    assert np.linalg.norm(uncompensated - target_beam) == pytest.approx(moved, rel=1e-3,
                                                                        abs=1e-15)


def test_beam_batch_equals_per_sample():
    rng = np.random.default_rng(3)
    th = rng.uniform(-0.02, 0.02, (7, 2))
    batch = frames.beam_in_fsm(th)
    for k in range(7):
        np.testing.assert_allclose(batch[k], frames.beam_in_fsm(th[k]), atol=0)
    assert frames.beam_in_fsm([0.0, 0.0]) == pytest.approx(IDENTITY)


@pytest.mark.parametrize('bad', [
    [[1, 0, 0], [0, 1, 0], [0, 0, -1]],      # a reflection
    [[1, 0, 0], [0, 1, 0], [0, 1, 0]],       # not a rotation
])
def test_fsm_frame_refuses_an_axis_map_that_is_not_a_rotation(bad):
    with pytest.raises(LctFfError, match='not a proper rotation'):
        frames.fsm_in_body(bad)


@pytest.mark.parametrize('bad', [[math.nan, 0.0], [0.0, 0.0, 0.0], [math.inf, 1.0]])
def test_beam_refuses_bad_angles(bad):
    with pytest.raises(LctFfError, match='optical angles'):
        frames.beam_in_fsm(bad)


def test_body_frame_is_the_attitude_itself():
    q = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_quat()
    np.testing.assert_allclose(frames.body_in_reference(q), q, atol=1e-15)
    # Λ(q) (Eq 8) maps reference vectors into the body: body axes in the reference = Λᵀ
    lam = Rotation.from_quat(q).as_matrix().T
    np.testing.assert_allclose(Rotation.from_quat(frames.body_in_reference(q)).as_matrix(),
                               lam.T, atol=1e-15)
