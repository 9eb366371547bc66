"""Scenario (Eq 19) and exact truth against independent references (solve_ivp, closed forms)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from lct_ff.core import quaternion as Q
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import ConstantRate, DampedSinusoid, Motion
from lct_ff.sim.truth import (
    check_uniform_grid,
    grid_indices,
    integrate_attitude,
    iter_truth,
    truth_from_motion,
)

PAPER = DampedSinusoid()


def _dop853(motion, t_eval, q0=(0.0, 0.0, 0.0, 1.0)):
    def rhs(t, q):
        return 0.5 * Q.xi_matrix(q) @ motion.omega_body_rad_s(t)[0]     # Eq 6

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), list(q0), method='DOP853', rtol=1e-12,
                    atol=1e-14, t_eval=t_eval)
    q = sol.y.T
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_damped_sinusoid_is_eq19_with_paper_parameters():
    t = np.array([0.0, 1.0, 123.4])
    expected = 0.2 * np.exp(-0.01 * t)[:, None] * np.sin(0.1 * t[:, None] + [0.0, 5.0, -5.0])
    np.testing.assert_allclose(PAPER.omega_body_rad_s(t), expected, rtol=0, atol=1e-17)
    assert isinstance(PAPER, Motion) and isinstance(ConstantRate(), Motion)


def test_analytic_derivative_matches_finite_difference():
    t = np.linspace(0.0, 500.0, 37)
    h = 1e-4
    fd = (PAPER.omega_body_rad_s(t + h) - PAPER.omega_body_rad_s(t - h)) / (2 * h)
    # central difference error h² ω'''/6 ≈ 3e-13; rounding 1e-17/1e-4 ≈ 1e-13
    np.testing.assert_allclose(PAPER.omega_dot_body_rad_s2(t), fd, rtol=0, atol=1e-11)


@pytest.mark.parametrize('t0,n', [(0.0, 1), (0.0, 511), (3.21, 70001), (700.0, 513)])
def test_grid_fast_path_equals_direct_evaluation(t0, n):
    dt = 1e-4
    t = t0 + np.arange(n) * dt
    w, wd = PAPER.omega_on_grid(t0, dt, n, derivative=True)
    # angle-addition tables: a few ulp of the 0.2 rad/s amplitude
    np.testing.assert_allclose(w, PAPER.omega_body_rad_s(t), rtol=0, atol=2e-15)
    np.testing.assert_allclose(wd, PAPER.omega_dot_body_rad_s2(t), rtol=0, atol=2e-16)


def test_truth_matches_dop853_on_the_paper_scenario():
    # 60 s of the most dynamic part (600 k steps of 1e-4 s) against an independent solver.
    # The fourth-order scheme's truncation is ~1e-17 rad per step, so what remains is rounding
    # and the reference's own error (rtol 1e-12): both below 1e-11 rad over this span.
    tr = truth_from_motion(PAPER, 60.0, 1e-4)
    t_eval = np.arange(0.0, 60.0, 0.5)
    ang = Q.quat_angle(tr.sample(t_eval), _dop853(PAPER, t_eval))
    assert ang.max() < 1e-11, ang.max()


def test_second_order_scheme_without_derivative_is_still_close():
    tr = truth_from_motion(PAPER, 20.0, 1e-4)
    q = integrate_attitude(tr.t_s, tr.omega_body_rad_s)
    t_eval = np.arange(0.0, 20.0, 1.0)
    # trapezoid truncation h³ω̈/12 ≈ 2e-16 rad per step, 2e5 steps: < 1e-10 rad
    assert Q.quat_angle(q[tr.indices(t_eval)], _dop853(PAPER, t_eval)).max() < 1e-10


def test_constant_rate_has_closed_form_truth_from_any_start():
    rate = np.array([0.3, -0.2, 0.5])
    q0 = Rotation.from_euler('xyz', [10, 20, 30], degrees=True).as_quat()
    tr = truth_from_motion(ConstantRate(tuple(rate)), 10.0, 1e-3, q0=q0)
    # q(t) = q0 ⊗_H exp(ω t) = exp(ω t) ⊗ q0 (Markley)
    exact = Q.quat_multiply(Q.quat_from_rotvec(tr.t_s[:, None] * rate), q0)
    assert Q.quat_angle(tr.q, exact).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(tr.q, axis=1), 1.0, atol=1e-14)


def test_truth_kinematics_convention_is_body_rate():
    # a body rate about x only: the body x axis (in the reference frame) stays fixed
    tr = truth_from_motion(ConstantRate((0.5, 0.0, 0.0)), 2.0, 1e-3)
    x_ref = np.einsum('nji,j->ni', Q.attitude_matrix(tr.q), [1.0, 0.0, 0.0])  # Λᵀ e_x
    np.testing.assert_allclose(x_ref, np.tile([1.0, 0.0, 0.0], (tr.t_s.size, 1)), atol=1e-13)


@pytest.mark.parametrize('chunk', [256, 1000, 77777])
def test_streamed_truth_equals_full_record(chunk):
    tr = truth_from_motion(PAPER, 20.0, 1e-4)
    parts = list(iter_truth(PAPER, tr.t_s.size, 1e-4, chunk=chunk))
    assert [p.k0 for p in parts] == list(range(0, tr.t_s.size, parts[0].q.shape[0]))
    q = np.concatenate([p.q for p in parts])
    t = np.concatenate([p.t_s for p in parts])
    np.testing.assert_array_equal(t, tr.t_s)
    # the scan groups the products by chunk, so agreement is to rounding, not bit-exact: a
    # random walk of ~1e-16 per step over 2e5 steps is ~5e-14
    np.testing.assert_allclose(q, tr.q, rtol=0, atol=2e-13)


def test_norm_drift_stays_at_rounding_level():
    tr = truth_from_motion(PAPER, 60.0, 1e-4)
    assert np.abs(np.linalg.norm(tr.q, axis=1) - 1.0).max() < 1e-14
    # continuity in sign: consecutive quaternions never jump to -q
    assert np.einsum('ij,ij->i', tr.q[1:], tr.q[:-1]).min() > 0.99


@pytest.mark.parametrize('kwargs,match', [
    ({'amplitude_rad_s': -0.1}, 'amplitude_rad_s'),
    ({'frequency_rad_s': float('nan')}, 'frequency_rad_s'),
    ({'damping_per_s': -0.01}, 'damping_per_s'),
    ({'phase_rad': (0.0, 1.0)}, 'phase_rad'),
    ({'phase_rad': 'abc'}, 'phase_rad'),
])
def test_bad_scenario_values_are_named(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        DampedSinusoid(**kwargs)


def test_bad_grids_are_refused():
    with pytest.raises(LctFfError, match='uniform'):
        check_uniform_grid([0.0, 0.1, 0.3])
    with pytest.raises(LctFfError, match='increasing'):
        check_uniform_grid([1.0, 0.5, 0.0])
    with pytest.raises(LctFfError, match='shape'):
        integrate_attitude([0.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(LctFfError, match='duration_s'):
        truth_from_motion(PAPER, -1.0)
    with pytest.raises(LctFfError, match='not a point of the grid'):
        grid_indices(0.0, 1e-4, 100, [0.00015])
    np.testing.assert_array_equal(grid_indices(0.0, 1e-4, 100, [0.0, 0.005]), [0, 50])


@pytest.fixture(scope='module')
def block_truth():
    from lct_ff.sim.truth import DampedSinusoidTruth
    return DampedSinusoidTruth(PAPER, 1e-4, 50, 12000)          # 60 s in 5 ms blocks


def test_block_truth_matches_dop853_and_the_stepwise_truth(block_truth):
    q = block_truth.attitude(0, block_truth.n_blocks).reshape(-1, 4)
    t = block_truth.time_s(0, block_truth.n_blocks).ravel()
    tr = truth_from_motion(PAPER, 60.0, 1e-4)
    np.testing.assert_array_equal(t, tr.t_s)
    # two independent exact schemes: they differ by rounding only (measured 6e-15 rad); the
    # third Magnus term left out of the block scheme is ~1e-14 rad per 5 ms block
    assert Q.quat_angle(q, tr.q).max() < 5e-14
    t_eval = np.arange(0.0, 60.0, 0.5)
    assert Q.quat_angle(q[tr.indices(t_eval)], _dop853(PAPER, t_eval)).max() < 1e-11
    # rates from the separable tables: a few ulp of the 0.2 rad/s amplitude
    w = block_truth.rates(0, 10).transpose(0, 2, 1).reshape(-1, 3)
    np.testing.assert_allclose(w, tr.omega_body_rad_s[:500], rtol=0, atol=5e-16)


def test_block_truth_increments_are_unit_and_start_at_identity(block_truth):
    e = block_truth.increments(100, 110)
    np.testing.assert_allclose(np.einsum('nij,nij->nj', e, e), 1.0, atol=1e-15)
    np.testing.assert_array_equal(e[:, :, 0], np.tile(Q.IDENTITY, (10, 1)))
    with pytest.raises(LctFfError, match='block range'):
        block_truth.increments(0, block_truth.n_blocks + 1)


def test_block_truth_commutator_table_is_needed(block_truth):
    from lct_ff.sim.truth import DampedSinusoidTruth
    nocomm = DampedSinusoidTruth(PAPER, 1e-4, 50, 12000)
    nocomm.omega_table[2] = 0.0
    nocomm.coef[..., 2] = 0.0
    # rebuild the block starts without the second Magnus term: the error grows far above
    # the 1e-11 rad of the full scheme, so the DOP853 test above really checks that term
    from lct_ff.sim import truth as T
    step = T._exp_rotvec(nocomm.coef[:-1] @ nocomm.omega_table[:, -1])
    qn = T._prefix_products(np.ascontiguousarray(step.T)).T
    assert Q.quat_angle(qn[-1], block_truth.q_blocks[-1]) > 1e-9
