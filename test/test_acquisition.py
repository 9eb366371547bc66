"""Acquisition Monte-Carlo: model pieces against ground truth, then seeded end-to-end claims."""
from dataclasses import replace
import math

import numpy as np
import pytest

from lct_ff.core.fsm import FsmChainConfig, feed_forward_batch
from lct_ff.core.quaternion import IDENTITY, small_angle_error_vector
from lct_ff.errors import LctFfError
from lct_ff.sim import acquisition as acq
from lct_ff.sim.acquisition import AcquisitionConfig, run_acquisition
from lct_ff.sim.truth import integrate_attitude

# the 'arw' stand-in keeps the Monte-Carlo tests fast; the gyro chain is tested against it below
FAST = AcquisitionConfig(fou_half_angle_deg=0.1, n_trials=20, n_periods=2, hold_s=5.0,
                         knowledge='arw')


# ------------------------------------------------------------------ pieces
@pytest.mark.parametrize('above, k, expected', [
    ([0, 0, 1, 1, 0], 1, 2),
    ([0, 0, 1, 1, 0], 2, 3),
    ([1, 0, 1, 0, 1], 2, -1),
    ([0, 0, 0, 0, 0], 1, -1),
    ([1, 1, 1, 1, 1], 3, 2),
    ([0, 1, 0, 1, 1], 2, 4),
])
def test_first_detection(above, k, expected):
    col = np.array(above, bool)[:, None]
    assert acq.first_detection(col, k)[0] == expected


@pytest.mark.parametrize('k, n, lo, hi', [(0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634),
                                          (10, 10, 0.7225, 1.0)])
def test_wilson_interval_textbook_values(k, n, lo, hi):
    got = acq.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-4)


def test_los_angles_round_trip_and_boresight():
    rng = np.random.default_rng(0)
    phi = rng.uniform(-0.05, 0.05, (1000, 2))
    assert np.abs(acq.angles_from_los_fsm(acq.los_fsm(phi)) - phi).max() < 1e-15
    # the nominal line of sight is FSM +z = hexapod -x (Eq 10 map)
    b = acq.beam_inertial(IDENTITY, [0.0, 0.0], FsmChainConfig().axis_map)
    assert b == pytest.approx([-1.0, 0.0, 0.0], abs=1e-15)


def test_drift_respects_the_worst_case_rate_and_acceleration():
    cfg = AcquisitionConfig(n_trials=50)
    drift = acq.Drift.draw(np.random.default_rng(1), 50, cfg)
    t = np.arange(0, 60, 0.01)
    lim = math.radians(cfg.drift_rate_deg_s)
    peak_rate = peak_acc = 0.0
    for k in range(50):
        w, wd = drift.omega(t, k)
        # line-of-sight rate: components across the boresight (hexapod y, z)
        peak_rate = max(peak_rate, np.hypot(w[:, 1], w[:, 2]).max())
        peak_acc = max(peak_acc, np.hypot(wd[:, 1], wd[:, 2]).max())
    assert peak_rate <= lim * (1 + 1e-12)
    assert peak_rate > 0.6 * lim          # and reaches a sizeable part of the worst case
    assert peak_acc <= math.radians(0.4)  # HIL manoeuvre bound (Section IV.C)
    const = acq.Drift.draw(np.random.default_rng(1), 5, replace(cfg, drift_model='constant'))
    w, _ = const.omega(t, 0)
    assert np.hypot(w[:, 1], w[:, 2]) == pytest.approx(np.full(t.size, lim), rel=1e-12)


def test_knowledge_error_resets_at_adcs_updates_and_grows_as_arw():
    cfg = AcquisitionConfig(adcs_sigma_deg=0.0, gyro_arw_deg_rt_s=0.02)
    t = np.arange(400) / 200.0          # two ADCS intervals
    e = acq.knowledge_error_rotvec(np.random.default_rng(2), t, 3000, cfg)
    assert np.all(e[0] == 0.0) and np.all(e[200] == 0.0)     # reset to the (exact) ADCS value
    arw = math.radians(0.02)
    # after 199 steps of 5 ms the random walk has std arw * sqrt(0.995 s); 9000 samples give
    # the std to ±0.75 % (1σ), so 4 % is > 5σ
    assert np.std(e[199]) == pytest.approx(arw * math.sqrt(199 * 0.005), rel=0.04)
    cfg2 = replace(cfg, adcs_sigma_deg=0.01, gyro_arw_deg_rt_s=0.0)
    e2 = acq.knowledge_error_rotvec(np.random.default_rng(3), t, 3000, cfg2)
    assert np.all(e2[:200] == e2[0]) and not np.allclose(e2[0], e2[200])
    assert np.std(e2[0]) == pytest.approx(math.radians(0.01), rel=0.04)
    ideal = acq.knowledge_error_rotvec(None, t, 4, replace(cfg, knowledge='ideal'))
    assert not ideal.any()


def test_gyro_estimator_chain_error_matches_the_arw_budget():
    # the real chain (IAM-20380 model + Eq 6-7 propagation, 1 Hz ADCS) against the statistical
    # stand-in: per-axis error std over the 1 s segments should be arw * sqrt(mean t) ≈
    # 0.02°·√0.5 plus the ADCS term. 12 trials x 10 s x 200 Hz x 2 transverse axes give the
    # std to a few percent (correlated samples: ~240 independent segments), so ±25 % is loose
    # enough for quantisation/filter effects yet fails for a wrong ARW (x2) or a missing reset.
    cfg = AcquisitionConfig(n_trials=12, adcs_sigma_deg=0.001)
    t = np.arange(2000) / 200.0
    drift = acq.Drift.draw(np.random.default_rng(5), 12, cfg)
    errs = []
    for k in range(12):
        w, wd = drift.omega(t, k)
        q = integrate_attitude(t, w, IDENTITY, wd)
        q_hat = acq.gyro_propagated_estimate(cfg, t, q, drift, k, np.random.default_rng(k))
        errs.append(small_angle_error_vector(q_hat, q)[:, 1:])
    std = np.degrees(np.std(np.concatenate(errs)))
    expected = math.sqrt(0.02 ** 2 * 0.5 + 0.001 ** 2)
    assert std == pytest.approx(expected, rel=0.25)


def test_compensation_keeps_the_pattern_undistorted_in_the_inertial_frame():
    # end to end through the full Eq 8-18 chain and the exact mirror: with ideal knowledge the
    # inertial line of sight follows the pattern up to second-order terms (drift angle × pattern
    # angle ≤ 0.3° × 0.1° ≈ 1e-5 rad); without compensation the drift shows up in full.
    cfg = AcquisitionConfig(fou_half_angle_deg=0.1, n_trials=3, knowledge='ideal')
    pattern = cfg.make_pattern()
    t = np.arange(int(3.2 * 200)) / 200.0
    drift = acq.Drift.draw(np.random.default_rng(4), 3, cfg)
    w, wd = drift.omega(t, 0)
    q = integrate_attitude(t, w, IDENTITY, wd)
    pat = pattern.offset_rad(t)
    for comp, bound in ((True, 1e-5), (False, None)):
        cmd = feed_forward_batch(cfg.fsm, t, q, IDENTITY, pat, compensate=comp)
        beam = acq.beam_inertial(q, cmd.theta_optical_rad, cfg.fsm.axis_map)
        seen = acq.angles_from_los_fsm(np.einsum('ij,tj->ti', cfg.fsm.axis_matrix, beam))
        dev = np.abs(seen - pat).max()
        if comp:
            assert dev < bound
        else:
            assert dev > 1e-4


# ------------------------------------------------------------------ Monte-Carlo
def test_seeded_and_reproducible():
    a, _ = run_acquisition(FAST)
    b, _ = run_acquisition(FAST)
    c, _ = run_acquisition(replace(FAST, seed=1))
    assert a == b
    assert a['compensated'] != c['compensated'] or a['uncompensated'] != c['uncompensated']


def test_results_do_not_depend_on_how_trials_are_chunked(monkeypatch):
    cfg = replace(FAST, n_trials=7)
    whole, d1 = run_acquisition(cfg)
    monkeypatch.setattr(acq, 'MAX_CHUNK_TRIALS', 3)
    parts, d2 = run_acquisition(cfg)
    assert whole == parts
    assert np.array_equal(d1.time_s[True], d2.time_s[True])


def test_ideal_knowledge_acquires_every_trial_within_one_period():
    # spiral pitch < 2 x detection radius and an undistorted inertial pattern: every beacon
    # in the FOU is passed within the detection radius, so p = 1 exactly (no QPD noise)
    cfg = replace(FAST, knowledge='ideal', qpd_noise=0.0, fou_half_angle_deg=0.2, n_trials=30)
    res, det = run_acquisition(cfg)
    assert res['compensated']['p_acquire'] == 1.0
    assert res['compensated']['time_in_fov'] == 1.0
    assert np.all(det.time_s[True] <= det.period_s)


def test_compensation_raises_p_acquire_and_lowers_time_under_worst_case_drift():
    # constant 0.1 deg/s drift at ±0.2 deg FOU (the paper's 'drops drastically' case): with 40
    # trials a true difference of 0.5 in p has a standard error of ~0.1, so a margin of 0.4
    # sits several sigma inside. Time: a uniform beacon in the disk is reached at a uniform time
    # over the constant-area-rate spiral, so the compensated mean is ~period/2; uncompensated
    # trials mostly fail and count as the one-period horizon.
    cfg = replace(FAST, fou_half_angle_deg=0.2, drift_model='constant', n_trials=40,
                  n_periods=1)
    res, _ = run_acquisition(cfg)
    on, off = res['compensated'], res['uncompensated']
    assert on['p_acquire'] - off['p_acquire'] >= 0.4
    assert on['p_acquire_ci95'][0] > off['p_acquire_ci95'][1]   # the 95 % intervals separate
    period = res['config']['period_s']
    assert on['restricted_mean_time_s'] < 0.6 * period
    assert off['restricted_mean_time_s'] > 0.75 * period
    assert on['time_in_fov'] > off['time_in_fov'] + 0.3


def test_hold_time_in_fov_is_higher_with_compensation():
    res, det = run_acquisition(replace(FAST, n_trials=30))
    on, off = res['compensated']['time_in_fov'], res['uncompensated']['time_in_fov']
    # per-trial paired comparison: compensation wins in (almost) every trial
    assert np.mean(det.in_fov[True] > det.in_fov[False]) >= 0.9
    assert on > off + 0.3


def test_result_structure():
    res, _ = run_acquisition(FAST)
    for key in ('compensated', 'uncompensated'):
        assert {'p_acquire', 'mean_time_s', 'time_in_fov', 'p_acquire_ci95',
                'restricted_mean_time_s', 'n_acquired_horizon'} <= set(res[key])
        assert 0.0 <= res[key]['p_acquire'] <= 1.0
    assert res['config']['period_s'] == pytest.approx(3.2)


@pytest.mark.parametrize('kwargs, msg', [
    ({'n_trials': 0}, 'n_trials'),
    ({'n_trials': 2.5}, 'n_trials'),
    ({'fou_half_angle_deg': -0.1}, 'fou_half_angle_deg'),
    ({'pattern': 'zigzag'}, 'pattern'),
    ({'knowledge': 'oracle'}, 'knowledge'),
    ({'drift_model': 'chaos'}, 'drift_model'),
    ({'qpd_threshold': 1.5}, 'qpd_threshold'),
    ({'drift_freq_hz': (0.5, 0.1)}, 'drift_freq_hz'),
    ({'gyro_arw_deg_rt_s': -1.0}, 'gyro_arw_deg_rt_s'),
    ({'fsm': {}}, 'fsm'),
])
def test_bad_config_raises(kwargs, msg):
    with pytest.raises(LctFfError, match=msg):
        AcquisitionConfig(**kwargs)
