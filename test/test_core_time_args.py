"""Every time argument of the per-sample core estimators is checked for finiteness.

A NaN or infinite time must never become an estimator's "last time": that would make every
later, valid time look "not increasing" and lock the estimator for good (found with a first
ADCS stamp of NaN into ``OnlineBiasEstimator.on_adcs``). Each case feeds a bad time, then the
valid sequence, and checks the result equals a fresh estimator fed the valid sequence only.
"""
import math

import numpy as np
import pytest

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
from lct_ff.core.metrics import ErrorAccumulator
from lct_ff.core.online_bias import OnlineBiasConfig, OnlineBiasEstimator, estimate_bias_batch
from lct_ff.core.propagation import LinearExtrapolator, QuaternionPropagator
from lct_ff.core.quaternion import IDENTITY
from lct_ff.errors import LctFfError

BAD_TIMES = [math.nan, math.inf, -math.inf, 'soon', None]
Q1 = np.array([0.0, 0.0, np.sin(0.005), np.cos(0.005)])


def _bias_run(est, bad=None):
    """1 Hz ADCS over a constant 0.01 rad/s z rotation, gyro reading 0 (bias = +0.01)."""
    out = []
    if bad is not None:
        with pytest.raises(LctFfError, match='t_s must be'):
            est.on_adcs(bad, IDENTITY)
    for k in range(4):
        t_a = float(k)
        for i in range(1, 201):
            est.add_gyro(t_a - 1.0 + i / 200.0, np.zeros(3))
        q = np.array([0.0, 0.0, np.sin(0.005 * k), np.cos(0.005 * k)])
        out.append(est.on_adcs(t_a, q))
    return est.bias_rad_s, est.accepted, est.rejected


@pytest.mark.parametrize('bad', BAD_TIMES)
def test_online_bias_on_adcs_refuses_a_bad_time_and_stays_usable(bad):
    cfg = OnlineBiasConfig(mode='online', window_updates=1)
    b, acc, rej = _bias_run(OnlineBiasEstimator(cfg), bad)
    b0, acc0, rej0 = _bias_run(OnlineBiasEstimator(cfg))
    assert acc == acc0 == 3 and rej == rej0 == 0
    np.testing.assert_array_equal(b, b0)
    np.testing.assert_allclose(b, [0.0, 0.0, 0.01], atol=1e-9)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_online_bias_add_gyro_ignores_a_bad_time(bad):
    est = OnlineBiasEstimator(OnlineBiasConfig(mode='online', window_updates=1))
    est.add_gyro(bad, np.zeros(3))
    assert est.ignored == 1
    b, acc, _ = _bias_run(est)
    assert acc == 3
    np.testing.assert_allclose(b, [0.0, 0.0, 0.01], atol=1e-9)


def test_bias_at_refuses_nan():
    t_g = np.arange(0, 3.0001, 0.005)
    t_a = np.arange(0.0, 4.0)
    q_a = np.array([[0.0, 0.0, np.sin(0.005 * k), np.cos(0.005 * k)] for k in t_a])
    res = estimate_bias_batch(t_g, np.zeros((t_g.size, 3)), t_a, q_a,
                              OnlineBiasConfig(mode='online', window_updates=1))
    with pytest.raises(LctFfError, match='finite'):
        res.bias_at([0.5, math.nan])


@pytest.mark.parametrize('bad', BAD_TIMES)
def test_quaternion_propagator_refuses_bad_times(bad):
    p = QuaternionPropagator()
    with pytest.raises(LctFfError, match='t_s must be'):
        p.reset(bad, IDENTITY)
    with pytest.raises(LctFfError, match='t_s must be'):
        p.propagate(bad, [0.0, 0.0, 0.01])
    ref = QuaternionPropagator()
    for est in (p, ref):
        assert est.reset(0.0, IDENTITY)
    for k in range(1, 4):
        np.testing.assert_array_equal(p.propagate(0.005 * k, [0.0, 0.0, 0.01]),
                                      ref.propagate(0.005 * k, [0.0, 0.0, 0.01]))
    assert p.stale_resets == p.stale_samples == 0


@pytest.mark.parametrize('bad', BAD_TIMES)
def test_linear_extrapolator_refuses_bad_times(bad):
    e = LinearExtrapolator()
    with pytest.raises(LctFfError, match='t_s must be'):
        e.reset(bad, IDENTITY)
    assert not e.ready
    assert e.reset(0.0, IDENTITY) and e.reset(1.0, Q1)
    with pytest.raises(LctFfError, match='t_s must be'):
        e.estimate(bad)
    np.testing.assert_allclose(e.estimate(1.0), Q1, atol=1e-15)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_fsm_step_holds_on_a_bad_time_and_goes_on(bad):
    ff = FsmFeedForward(FsmChainConfig())
    ref = FsmFeedForward(FsmChainConfig())
    ff.step(0.0, IDENTITY, IDENTITY)
    ref.step(0.0, IDENTITY, IDENTITY)
    held = ff.step(bad, Q1, IDENTITY)
    assert held.limits                                 # flagged, not used as the last time
    a, b = ff.step(0.005, Q1, IDENTITY), ref.step(0.005, Q1, IDENTITY)
    np.testing.assert_array_equal(a.theta_mech_rad, b.theta_mech_rad)


@pytest.mark.parametrize('bad', [math.nan, math.inf, 'soon'])
def test_fsm_pattern_start_must_be_finite(bad):
    with pytest.raises(LctFfError, match='t_start_s'):
        FsmFeedForward(FsmChainConfig(), t_start_s=bad)


def test_error_accumulator_refuses_nan_times():
    acc = ErrorAccumulator({'all': (0.0, 10.0)})
    q = np.tile(IDENTITY, (2, 1))
    with pytest.raises(LctFfError, match='finite'):
        acc.add([0.0, math.nan], q, q)
