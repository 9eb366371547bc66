"""Eq 4-7 estimators: closed forms, batch == per-sample exactly, resets, late and stale input."""
import numpy as np
import pytest

from lct_ff.core import quaternion as Q
from lct_ff.core.propagation import (
    LinearExtrapolator,
    QuaternionPropagator,
    linear_extrapolation_batch,
    quaternion_propagation_batch,
)
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import DampedSinusoid
from lct_ff.sim.truth import truth_from_motion

RNG = np.random.default_rng(20261213)


@pytest.fixture(scope='module')
def record():
    """10 s of the paper scenario: 1 Hz ADCS truth, 200 Hz noisy rates."""
    tr = truth_from_motion(DampedSinusoid(), 10.0, 1e-4)
    t_adcs = np.arange(10.0)
    t_g = np.arange(2000) * 0.005
    w = tr.omega_body_rad_s[tr.indices(t_g)] + 1e-3 * RNG.standard_normal((t_g.size, 3))
    return tr, t_adcs, tr.sample(t_adcs), t_g, w


def test_linear_extrapolation_is_eq4_eq5(record):
    tr, t_a, q_a, t_g, _ = record
    out = linear_extrapolation_batch(t_a, q_a, t_g)
    k = np.floor(t_g).astype(int)
    prev = np.maximum(k - 1, 0)                           # q_{-1} = q_0 in the first second
    raw = q_a[k] + (t_g - k)[:, None] * (q_a[k] - q_a[prev])
    np.testing.assert_allclose(out, Q.quat_normalize(raw), atol=1e-15)
    # holds q_0, and n = 0 is the reset value (renormalised on input: within 1 ulp)
    np.testing.assert_allclose(out[:200], np.tile(q_a[0], (200, 1)), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(out[::200], q_a, rtol=0, atol=2.3e-16)
    np.testing.assert_array_equal(out[:200], np.tile(out[0], (200, 1)))


def test_linear_extrapolation_ignores_the_sign_of_q(record):
    _, t_a, q_a, t_g, _ = record
    flipped = q_a * np.where(np.arange(q_a.shape[0]) % 2, -1.0, 1.0)[:, None]
    a = linear_extrapolation_batch(t_a, q_a, t_g)
    b = linear_extrapolation_batch(t_a, flipped, t_g)
    assert Q.quat_angle(a, b).max() < 1e-12


def test_propagation_is_exact_normalised_euler_for_a_constant_rate():
    # constant ω: every normalised Euler step turns by exactly 2 atan(|ω| Δt / 2) about ω
    omega = np.array([0.1, -0.15, 0.12])
    dt = 0.005
    t_g = np.arange(200) * dt
    q0 = Q.quat_from_euler_321([0.1, 0.2, 0.3])
    out = quaternion_propagation_batch([0.0], [q0], t_g, np.tile(omega, (200, 1)))
    rate = np.linalg.norm(omega)
    angle = np.arange(200) * 2 * np.arctan(rate * dt / 2)
    expected = Q.quat_multiply(Q.quat_from_rotvec(angle[:, None] * omega / rate), q0)
    assert Q.quat_angle(out, expected).max() < 1e-14


def test_quaternion_propagation_resets_and_holds_the_previous_rate(record):
    _, t_a, q_a, t_g, w = record
    out = quaternion_propagation_batch(t_a, q_a, t_g, w)
    # n = 0: the ADCS quaternion (renormalised on input: within 1 ulp)
    np.testing.assert_allclose(out[::200], q_a, rtol=0, atol=2.3e-16)
    # n = 1 after each reset: one Euler step with the rate sampled at t_k
    q1 = Q.quat_normalize(q_a + 0.5 * 0.005 * np.einsum('nij,nj->ni', Q.xi_matrix(q_a),
                                                        w[::200]))
    np.testing.assert_allclose(out[1::200], q1, atol=1e-15)


def test_quaternion_propagation_tracks_truth(record):
    tr, t_a, q_a, t_g, _ = record
    exact = tr.omega_body_rad_s[tr.indices(t_g)]
    out = quaternion_propagation_batch(t_a, q_a, t_g, exact)
    # with exact rates only the Euler error remains: |ω̇| Δt/2 per second ≈ 0.02·0.0025 rad
    assert Q.quat_angle(out, tr.sample(t_g)).max() < 1e-4
    lin = linear_extrapolation_batch(t_a, q_a, t_g)
    assert Q.quat_angle(out, tr.sample(t_g)).max() < Q.quat_angle(lin, tr.sample(t_g)).max()


def _per_sample(t_a, q_a, t_g, w, order='time'):
    prop, lin = QuaternionPropagator(), LinearExtrapolator()
    events = [(t, 0, i) for i, t in enumerate(t_a)] + [(t, 1, i) for i, t in enumerate(t_g)]
    events.sort()
    q_out = np.full((t_g.size, 4), np.nan)
    l_out = np.full((t_g.size, 4), np.nan)
    for _, kind, i in events:
        if kind == 0:
            prop.reset(t_a[i], q_a[i])
            lin.reset(t_a[i], q_a[i])
        else:
            res = prop.propagate(t_g[i], w[i])
            if res is not None:
                q_out[i] = res
                l_out[i] = lin.estimate(t_g[i])
    return q_out, l_out, prop


def test_batch_equals_per_sample_exactly(record):
    _, t_a, q_a, t_g, w = record
    q_out, l_out, _ = _per_sample(t_a, q_a, t_g, w)
    np.testing.assert_array_equal(q_out, quaternion_propagation_batch(t_a, q_a, t_g, w))
    np.testing.assert_array_equal(l_out, linear_extrapolation_batch(t_a, q_a, t_g))


def test_batch_equals_per_sample_with_irregular_timing():
    # jittered gyro clock, dropped samples, ADCS not aligned with gyro samples, gyro starting
    # before the first ADCS update
    t_g = np.sort(np.cumsum(RNG.uniform(0.002, 0.008, 1500)) - 0.3)
    w = 0.1 * RNG.standard_normal((t_g.size, 3))
    t_a = np.array([0.0, 1.0013, 1.9, 3.2, 4.05, 5.5])
    q_a = Q.quat_normalize(RNG.standard_normal((t_a.size, 4)))
    q_out, _, prop = _per_sample(t_a, q_a, t_g, w)
    batch = quaternion_propagation_batch(t_a, q_a, t_g, w)
    np.testing.assert_array_equal(q_out, batch)
    assert np.isnan(batch[t_g < 0]).all() and not np.isnan(batch[t_g >= 0]).any()
    assert prop.time_since_reset_s == pytest.approx(t_g[-1] - 5.5)


def test_late_adcs_update_is_applied_at_its_own_time(record):
    # ADCS messages arrive 0.3 s late: the propagator re-runs the buffered samples and
    # returns exactly what the timestamp-ordered batch gives
    _, t_a, q_a, t_g, w = record
    prop = QuaternionPropagator(history_s=1.0)
    k = 0
    for i, t in enumerate(t_g):
        while k < t_a.size and t_a[k] + 0.3 <= t:
            assert prop.reset(t_a[k], q_a[k])
            k += 1
        prop.propagate(t, w[i])
    batch = quaternion_propagation_batch(t_a, q_a, t_g, w)
    np.testing.assert_array_equal(prop.attitude, batch[-1])
    assert prop.replayed_samples == 10 * 60               # 60 samples re-run per late update
    # the last reset's re-propagated estimates are the batch's at the samples after it
    t_k, est = prop.reset_time_s, prop.replayed
    after = np.nonzero(t_g >= t_k)[0][:len(est)]
    assert len(est) == 60
    np.testing.assert_array_equal(np.array(est), batch[after])


def test_stale_input_is_ignored_and_counted():
    prop = QuaternionPropagator()
    assert prop.propagate(0.0, [0.1, 0.0, 0.0]) is None   # no ADCS yet
    assert prop.reset(1.0, Q.IDENTITY)
    q = prop.propagate(1.005, [0.1, 0.0, 0.0])
    assert prop.propagate(1.001, [9.0, 9.0, 9.0]) is not None and prop.stale_samples == 1
    np.testing.assert_array_equal(prop.attitude, q)
    assert not prop.reset(0.5, Q.IDENTITY) and prop.stale_resets == 1
    assert prop.time_s == 1.005 and prop.time_since_reset_s == pytest.approx(0.005)
    assert prop.gaps == 0
    prop.propagate(1.5, [0.1, 0.0, 0.0])                   # a 0.495 s gyro outage
    assert prop.gaps == 1
    lin = LinearExtrapolator()
    assert lin.reset(1.0, Q.IDENTITY) and not lin.reset(1.0, Q.IDENTITY)
    assert lin.stale_resets == 1 and lin.time_since_reset_s(1.25) == 0.25


@pytest.mark.parametrize('call,match', [
    (lambda: linear_extrapolation_batch([1.0, 0.5], [Q.IDENTITY] * 2, [1.0]), 'increasing'),
    (lambda: linear_extrapolation_batch([0.0], [[0.0, 0.0, 0.0, 2.0]], [1.0]), 'unit'),
    (lambda: quaternion_propagation_batch([0.0], [Q.IDENTITY], [0.0, 0.1], np.zeros((3, 3))),
     'shape'),
    (lambda: quaternion_propagation_batch([0.0], [Q.IDENTITY], [0.1, 0.0], np.zeros((2, 3))),
     'non-decreasing'),
    (lambda: QuaternionPropagator().propagate(0.0, [np.nan, 0.0, 0.0]), 'finite'),
    (lambda: QuaternionPropagator().reset(float('inf'), Q.IDENTITY), 'finite'),
    (lambda: LinearExtrapolator().estimate(0.0), 'no ADCS update'),
])
def test_bad_input_raises_named_errors(call, match):
    with pytest.raises(LctFfError, match=match):
        call()


@pytest.mark.parametrize('first_sample_after_update_s, complete', [
    (-0.2, True),       # the stream was running before the update
    (0.0, True),        # a sample at the update itself
    (0.005, False),     # one period late: the sample of the update itself is missing
    (0.2, False),       # joined 0.2 s into the arc: the samples since the update are missing
])
def test_an_arc_joined_in_its_middle_is_not_complete(first_sample_after_update_s, complete):
    p = QuaternionPropagator(history_s=2.0, gap_s=0.05)
    w = np.array([0.0, 0.0, 0.1])
    t0 = 10.0 + first_sample_after_update_s
    p.propagate(t0, w)
    p.reset(10.0, [0.0, 0.0, 0.0, 1.0])
    assert p.arc_complete is complete
    p.propagate(t0 + 0.005, w)
    assert p.arc_complete is complete
    # the next update finds the stream running: complete whatever the first arc was
    p.reset(11.0, [0.0, 0.0, 0.0, 1.0])
    assert p.arc_complete


def test_no_arc_before_the_first_update_or_sample():
    p = QuaternionPropagator()
    assert not p.arc_complete
    p.reset(1.0, [0.0, 0.0, 0.0, 1.0])
    assert not p.arc_complete           # no sample yet: nothing taken from this arc
    p.propagate(1.0, [0.0, 0.0, 0.0])
    assert p.arc_complete
