"""The MEKF (lct_ff.core.mekf): latency handling, truth, consistency (per sample and batch
against an independent filter: test_mekf_independent.py)."""
from estimator_drive import drive
import numpy as np
import pytest

from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_batch import mekf_batch, nees
from lct_ff.core.mekf_config import MekfConfig, config_from_parameters
from lct_ff.core.quaternion import (
    error_quaternion,
    quat_angle,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotvec,
)
from lct_ff.core.spectral import spectral_lines
from lct_ff.core.tuning import angular_accel_psd_for, bias_walk_from_instability
from lct_ff.errors import LctFfError
from lct_ff.sim.truth import integrate_attitude

DEG = np.pi / 180.0
FS = 200.0


def _record(duration_s=60.0, *, bias_deg_s=(0.05, -0.03, 0.02), arw_deg=0.02, adcs_deg=0.0005,
            latency_s=0.0, scale=(0.0, 0.0, 0.0), amp_deg_s=2.0, seed=0, q0=None):
    """Truth on the 200 Hz grid, an ideal gyro with bias, scale and white noise, 1 Hz ADCS."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS) + 1
    t = np.arange(n) / FS
    w = amp_deg_s * DEG * np.column_stack([np.sin(0.3 * t), np.cos(0.2 * t + 1.0),
                                           np.sin(0.25 * t + 2.0)])
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]) if q0 is None else q0)
    meas = (w * (1.0 + np.asarray(scale)) + np.asarray(bias_deg_s) * DEG
            + rng.normal(0.0, arw_deg * DEG * np.sqrt(FS), (n, 3)))
    t_adcs = np.arange(1.0, duration_s, 1.0)
    k_valid = np.round((t_adcs - latency_s) * FS).astype(int)
    q_adcs = quat_multiply(quat_from_rotvec(rng.normal(0, adcs_deg * DEG, (t_adcs.size, 3))),
                           q[k_valid])
    return t, q, meas, t_adcs, q_adcs


def _config(**kw):
    base = dict(arw_rad_per_sqrt_s=0.02 * DEG, bias_rw_rad_per_s_sqrt_s=1e-5 * DEG,
                adcs_noise_rad=0.0005 * DEG, initial_bias_sigma_rad_s=0.2 * DEG)
    base.update(kw)
    return MekfConfig(**base)


# ------------------------------------------------------------------------------ configuration
@pytest.mark.parametrize('kw, match', [
    ({'arw_rad_per_sqrt_s': 0.0}, 'arw_rad_per_sqrt_s'),
    ({'arw_rad_per_sqrt_s': float('nan')}, 'arw_rad_per_sqrt_s'),
    ({'bias_rw_rad_per_s_sqrt_s': -1.0}, 'bias_rw'),
    ({'adcs_latency_s': 3.0}, 'history_s'),
    ({'initial_bias_rad_s': (1.0, 2.0)}, 'initial_bias'),
    ({'estimate_scale': 'yes'}, 'estimate_scale'),
    ({'innovation_gate': 0}, 'innovation_gate'),
    ({'rate_states': True, 'estimate_scale': True}, 'rate_states and estimate_scale'),
    ({'rate_states': 1}, 'rate_states'),
    ({'rate_states': True, 'angular_accel_psd_rad2_s3': 0.0}, 'angular_accel_psd'),
    ({'angular_accel_psd_rad2_s3': float('inf')}, 'angular_accel_psd'),
    ({'rate_model': 'spline'}, 'rate_model'),
    ({'rate_model': 'harmonic'}, 'needs rate_states'),
    ({'rate_states': True, 'rate_model': 'harmonic', 'harmonic_band_hz': (0.7, 0.25)},
     'harmonic_band_hz'),
    ({'rate_states': True, 'rate_model': 'harmonic', 'harmonic_band_hz': 0.5},
     'harmonic_band_hz'),
    ({'rate_states': True, 'rate_model': 'harmonic', 'harmonic_window_s': 3.0},
     'harmonic_window_s must be >= 4 s'),
    ({'consistency_window': 1}, 'consistency_window'),
    ({'recover_after_rejections': 0}, 'recover_after_rejections'),
    ({'identify_online': 'yes'}, 'identify_online'),
    ({'rate_states': True, 'rate_model': 'harmonic', 'harmonic_coherence_s': 0.0},
     'harmonic_coherence_s'),
])
def test_config_rejects_bad_values(kw, match):
    with pytest.raises(LctFfError, match=match):
        MekfConfig(**kw)


def test_bias_walk_from_instability_meets_the_floor():
    k = bias_walk_from_instability(1e-4, 100.0)
    assert k * np.sqrt(100.0 / 3.0) == pytest.approx(1e-4, rel=1e-12)
    with pytest.raises(LctFfError):
        bias_walk_from_instability(-1.0, 100.0)


def test_angular_accel_psd_for_a_sinusoid():
    """q_α = 2 σ_α² τ_c with τ_c = 1/(2π f) for a sinusoidal acceleration of frequency f."""
    from lct_ff.sim.scenario import ConstantRate, acceleration_statistics
    f, a = 0.5, 0.01
    assert angular_accel_psd_for(a, 2 * np.pi * f * a) == pytest.approx(
        2 * a * a / (2 * np.pi * f), rel=1e-12)

    class Sine:
        def omega_body_rad_s(self, t):
            t = np.asarray(t, dtype=float)[:, None]
            return np.hstack([a / (2 * np.pi * f) * np.sin(2 * np.pi * f * t)] * 3)
    st = acceleration_statistics(Sine(), 0.0, 100.0, 0.001)
    assert st['accel_rms_rad_s2'] == pytest.approx(a / np.sqrt(2), rel=1e-4)
    assert st['jerk_rms_rad_s3'] == pytest.approx(2 * np.pi * f * a / np.sqrt(2), rel=1e-3)
    assert st['angular_accel_psd_rad2_s3'] == pytest.approx(
        2 * (a / np.sqrt(2)) ** 2 / (2 * np.pi * f), rel=2e-3)
    for bad in ((0.0, 1.0), (1.0, 0.0), (np.nan, 1.0)):
        with pytest.raises(LctFfError):
            angular_accel_psd_for(*bad)
    with pytest.raises(LctFfError, match='accel_rms'):        # a motion without acceleration
        acceleration_statistics(ConstantRate((0.0, 0.0, 0.0)), 0.0, 10.0)


def test_node_parameters_select_the_rate_model():
    cfg = config_from_parameters({'method': 'mekf_rate', 'mekf_angular_accel_psd_rad2_s3': 2e-6})
    assert cfg.rate_states and cfg.angular_accel_psd_rad2_s3 == 2e-6 and cfg.n_states == 9
    assert not config_from_parameters({'method': 'mekf'}).rate_states
    # without the parameter the core takes the node's default (the offline twin of a bench
    # that does not set it runs the filter the node runs)
    from lct_ff.nodes.attitude_propagator import PARAMS
    default = {p.name: p.default for p in PARAMS}['mekf_angular_accel_psd_rad2_s3']
    assert config_from_parameters({'method': 'mekf_rate'}).angular_accel_psd_rad2_s3 == default


# ------------------------------------------------------------------------------ forms agree
def _per_sample(t, w, ta, qa, cfg):
    f = Mekf(cfg)
    cov = np.full((t.size, 3, 3), np.nan)

    def keep_cov(i):
        cov[i] = f.attitude_covariance_rad2
    return drive(f, t, w, ta, qa, keep_cov), cov, f


def _rate_config(amp_deg_s=2.0, **kw):
    # the _record motion: sinusoidal rates of amplitude amp_deg_s at about 0.25 rad/s
    return _config(rate_states=True, angular_accel_psd_rad2_s3=angular_accel_psd_for(
        amp_deg_s * DEG * 0.25 / np.sqrt(2), amp_deg_s * DEG * 0.25 ** 2 / np.sqrt(2)), **kw)


@pytest.mark.parametrize('rate', [False, True])
def test_late_update_equals_an_update_at_its_validity_time(rate):
    """An update stamped t + L with latency L lands where an on-time one (latency 0) does."""
    t, _, w, ta, qa = _record(10.0, seed=4)
    # with the rate model an update applied 2e-15 s late (the rounding of (t + 0.2) - 0.2)
    # already moves the result by 1e-11 rad through its ill-conditioned covariance; 0.25 s
    # is exact in binary, so both filters see the same instants
    lat = 0.25 if rate else 0.2
    make = _rate_config if rate else _config
    a = Mekf(make(adcs_latency_s=lat))
    b = Mekf(make())
    ka = kb = 0
    for i in range(t.size):
        while kb < ta.size and ta[kb] <= t[i]:
            b.update(ta[kb], qa[kb])
            kb += 1
        while ka < ta.size and ta[ka] + lat <= t[i]:
            a.update(ta[ka] + lat, qa[ka])
            ka += 1
        a.propagate(t[i], w[i])
        b.propagate(t[i], w[i])
    assert quat_angle(a.attitude, b.attitude) < 1e-12
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(a.bias_rad_s, b.bias_rad_s, rtol=0, atol=1e-14)


# ------------------------------------------------------------------------------ against truth
def test_estimates_bias_and_attitude_against_truth():
    bias = np.array([0.05, -0.03, 0.02])
    t, q, w, ta, qa = _record(300.0, bias_deg_s=bias, latency_s=0.2, seed=1)
    tr = mekf_batch(t, w, ta, qa, _config(adcs_latency_s=0.2))
    late = t > 100.0
    b_err = tr.bias_rad_s[late] - bias * DEG
    sigma = np.sqrt(tr.bias_var_rad2_s2[late])
    # the bias is found within 3 σ of the filter's own uncertainty, and that is < 2 mdeg/s
    assert np.mean(np.abs(b_err) < 3 * sigma) > 0.99
    assert np.sqrt(np.mean(b_err ** 2)) < 2e-3 * DEG
    # attitude: the ARW floor of a 1.2 s propagation from a 0.2 s old fix is
    # 0.02 deg/sqrt(s) * sqrt(1.2) = 0.022 deg (1σ per axis); the error stays below that in RMS
    err = quat_to_rotvec(error_quaternion(q[late], tr.q[late]))
    assert np.sqrt(np.mean(err ** 2)) < 0.02 * np.sqrt(1.2) * DEG
    # and it is consistent with the covariance the filter reports
    n = nees(err, tr.attitude_cov_rad2[late])
    assert 2.5 < np.mean(n) < 3.5


def test_rate_model_against_truth():
    """With the rate states the gyro's white noise is averaged against the ADCS history: the
    attitude error falls below the classic MEKF's (the ARW floor of integrating the raw rate),
    the rate estimate is much closer to the truth than one gyro sample, the bias is found and
    the covariance is consistent."""
    bias = np.array([0.05, -0.03, 0.02])
    amp = 0.1                                   # deg/s: the slow motion of Table 4 case 1
    t, q, w, ta, qa = _record(300.0, bias_deg_s=bias, latency_s=0.2, seed=1, amp_deg_s=amp)
    truth_rate = amp * DEG * np.column_stack([np.sin(0.3 * t), np.cos(0.2 * t + 1.0),
                                              np.sin(0.25 * t + 2.0)])
    f = Mekf(_rate_config(amp, adcs_latency_s=0.2))
    tr = mekf_batch(t, w, ta, qa, f.config)
    classic = mekf_batch(t, w, ta, qa, _config(adcs_latency_s=0.2))
    late = t > 100.0
    err = quat_to_rotvec(error_quaternion(q[late], tr.q[late]))
    err_c = quat_to_rotvec(error_quaternion(q[late], classic.q[late]))
    rms, rms_c = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(err_c ** 2))
    assert rms < 0.8 * rms_c, (rms / DEG, rms_c / DEG)     # 0.70 on this seed
    b_err = tr.bias_rad_s[late] - bias * DEG
    assert np.sqrt(np.mean(b_err ** 2)) < 2e-3 * DEG
    assert np.mean(np.abs(b_err) < 3 * np.sqrt(tr.bias_var_rad2_s2[late])) > 0.99
    # never over-confident: at most the nominal 2.5 % of the NEES above the two-sided 95 %
    # band; the random-walk rate over-bounds a sinusoid's rate change, so the covariance is
    # conservative (mean NEES 2.1 here, 1.7-1.9 on the Table 4 case 1 sinusoids)
    n = nees(err, tr.attitude_cov_rad2[late])
    assert np.mean(n > 9.3484036) < 0.025
    assert 1.5 < np.mean(n) < 3.5
    # the rate state: one gyro sample has σ = 0.02 deg/s * sqrt(200) = 0.28 deg/s; smoothed
    # against the motion model it is below a tenth of that (0.022 deg/s RMS here)
    k, rate_err = 0, []
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            k += 1
        f.propagate(t[i], w[i])
        if late[i]:
            rate_err.append(f.rate_rad_s - truth_rate[i])
    rate_rms = np.sqrt(np.mean(np.square(rate_err)))
    assert rate_rms < 0.028 * DEG, rate_rms / DEG


def test_scale_factor_states_recover_a_scale_error():
    scale = np.array([0.01, -0.008, 0.005])
    t, q, w, ta, qa = _record(400.0, scale=scale, amp_deg_s=20.0, seed=2)
    tr_s = mekf_batch(t, w, ta, qa, _config(estimate_scale=True, initial_scale_sigma=0.02))
    f = Mekf(_config(estimate_scale=True, initial_scale_sigma=0.02))
    _, _, f = _per_sample(t[:4001], w[:4001], ta[ta <= t[4000]], qa[ta <= t[4000]],
                          _config(estimate_scale=True, initial_scale_sigma=0.02))
    assert f.scale is not None
    tr_n = mekf_batch(t, w, ta, qa, _config())
    late = t > 200.0
    e_s = quat_to_rotvec(error_quaternion(q[late], tr_s.q[late]))
    e_n = quat_to_rotvec(error_quaternion(q[late], tr_n.q[late]))
    # with the scale states the 1 % scale error (0.2 deg/s at 20 deg/s) stops costing accuracy
    assert np.sqrt(np.mean(e_s ** 2)) < 0.8 * np.sqrt(np.mean(e_n ** 2))


@pytest.mark.parametrize('q0', [
    np.array([0.0, 0.0, 0.0, 1.0]),                         # identity
    np.array([1.0, 0.0, 0.0, 0.0]),                         # 180 deg about x
    np.array([0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)]),       # 90 deg pitch (gimbal lock of 3-2-1)
])
def test_edge_attitudes_and_zero_rate(q0):
    t, q, w, ta, qa = _record(30.0, q0=q0, amp_deg_s=0.0, bias_deg_s=(0, 0, 0), seed=5)
    # the ADCS may send either sign of the quaternion
    qa = qa * np.where(np.arange(ta.size) % 2 == 0, 1.0, -1.0)[:, None]
    tr = mekf_batch(t, w, ta, qa, _config())
    ok = t >= 1.0
    assert np.all(np.isfinite(tr.q[ok]))
    assert np.max(quat_angle(tr.q[ok], q[ok])) < 0.1 * DEG


# ------------------------------------------------------------------------------ bad input
def test_rejects_non_finite_and_malformed_input():
    f = Mekf(_config())
    with pytest.raises(LctFfError, match='finite'):
        f.propagate(0.0, [np.nan, 0.0, 0.0])
    with pytest.raises(LctFfError, match='t_s'):
        f.propagate(float('inf'), [0.0, 0.0, 0.0])
    with pytest.raises(LctFfError, match='shape'):
        f.propagate(0.0, [0.0, 0.0])
    assert f.propagate(0.0, [0.0, 0.0, 0.0]) is None             # before the first update
    with pytest.raises(LctFfError, match='q_adcs'):
        f.update(0.1, [np.nan, 0, 0, 1])
    with pytest.raises(LctFfError, match='q_adcs'):
        f.update(0.1, [0, 0, 0, 2.0])                            # not a unit quaternion
    assert f.update(0.1, [0, 0, 0, 1.0])
    assert not f.update(0.1, [0, 0, 0, 1.0])                     # not newer
    assert f.stale_updates == 1
    f.propagate(0.2, [0.0, 0.0, 0.0])
    assert f.propagate(0.15, [0.0, 0.0, 0.0]) is not None       # stale sample: ignored
    assert f.stale_samples == 1


def test_update_older_than_the_history_is_refused():
    f = Mekf(_config(history_s=0.5))
    f.propagate(0.0, [0, 0, 0])
    f.update(0.0, [0, 0, 0, 1.0])
    for i in range(1, 400):
        f.propagate(i / FS, [0, 0, 0])
    # validity 0.05 s: 1.95 s before the newest sample, beyond the 0.5 s history
    assert not f.update(0.05, [0, 0, 0, 1.0])
    assert f.stale_updates == 1


def test_innovation_gate_rejects_an_outlier():
    f = Mekf(_config())
    for i in range(201):
        f.propagate(i / FS, [0, 0, 0])
        if i == 0:
            f.update(0.0, [0, 0, 0, 1.0])
    assert not f.update(1.0, quat_from_rotvec([0.0, 0.0, 5 * DEG]))   # 5 deg jump: ~10^5 σ
    assert f.rejected_updates == 1 and f.last_nis > 100


def test_covariance_that_stops_being_positive_definite_is_reported():
    f = Mekf(_config())
    f.propagate(0.0, [0, 0, 0])
    f.update(0.0, [0, 0, 0, 1.0])
    f.propagate(0.005, [0, 0, 0])
    st = f._hist[-1].state
    st.P[3:, 3:] = -np.eye(3) * 1e-6                 # corrupted (e.g. by a bad model)
    assert f.update(0.01, [0, 0, 0, 1.0])            # valid after the newest sample: queued
    assert f.updates == 1
    f.propagate(0.01, [0, 0, 0])                     # ... and applied when a sample reaches it
    assert f.updates == 2
    assert f.not_positive_definite == 1 and not f.covariance_ok
    np.linalg.cholesky(f.covariance)                             # repaired, and said so


def test_batch_checks_its_arrays():
    t = np.arange(10) / FS
    with pytest.raises(LctFfError, match='non-decreasing'):
        mekf_batch(t[::-1], np.zeros((10, 3)), [0.0], [[0, 0, 0, 1.0]])
    with pytest.raises(LctFfError, match='strictly increasing'):
        mekf_batch(t, np.zeros((10, 3)), [0.0, 0.0], [[0, 0, 0, 1.0]] * 2)
    with pytest.raises(LctFfError, match='finite'):
        mekf_batch(t, np.full((10, 3), np.nan), [0.0], [[0, 0, 0, 1.0]])


# ------------------------------------------------------------------------------ the bench
@pytest.fixture(scope='module')
def case2_seed0():
    """The 600 s Case 2 run of seed 0, every method: read by the consistency and the harmonic
    tests below (each ran it on its own; the per-sample MEKFs take most of a minute)."""
    from lct_ff.sim.table4 import Table4Config, run_table4
    return run_table4(Table4Config(case='case2', seed=0))


def test_covariance_is_consistent_on_the_case2_bench(case2_seed0):
    """NEES of the attitude error inside the two-sided 95 % χ²(3) band for >= 95 % of the
    600 s Case 2 run (the simulated bench: gyro model with drift, ADCS with 0.2-0.25 s age and
    noise), and the MEKF at least as good as the paper's best method there."""
    res = case2_seed0
    k = res.mekf
    assert k['samples'] == 116_001                       # 20 s ... 600 s at 200 Hz
    assert k['in_band'] >= 0.95, k
    assert 2.5 < k['nees_mean'] < 3.5, k                 # 3 for a consistent filter
    assert k['above'] < 0.05 and k['below'] < 0.05, k
    assert k['counters']['updates'] == 601 and k['counters']['rejected_updates'] == 0
    mekf = res.methods['mekf']['mean_deg']
    assert mekf < res.methods['quaternion_online_limited']['mean_deg']
    assert mekf < res.methods['linear']['mean_deg']
    # the rate model, q_α identified from this run's calibrated gyro record (a consistent
    # filter puts 95 % of the samples in the band on average; this draw: 94.8 %, mean NEES
    # 2.90, tails 2.5 / 2.7 %)
    r = k['rate']
    assert r['samples'] == 116_001
    assert r['in_band'] >= 0.93, r
    assert 2.5 < r['nees_mean'] < 3.5, r
    assert r['above'] < 0.05 and r['below'] < 0.05, r
    assert r['counters']['updates'] == 601 and r['counters']['rejected_updates'] == 0
    assert res.methods['mekf_rate']['mean_deg'] < 0.95 * mekf


@pytest.mark.parametrize('config, method', [('bench_mekf.yaml', 'mekf'),
                                            ('bench_mekf_rate.yaml', 'mekf_rate'),
                                            ('bench_mekf_harmonic.yaml', 'mekf_harmonic')])
def test_bench_offline_twin_runs_the_mekf(config, method):
    """lct-ff bench --config config/bench_mekf[_rate|_harmonic].yaml compares the node with
    mekf_batch."""
    from pathlib import Path

    from lct_ff.bench import GRAPH, merged_parameters
    from lct_ff.sim.offline import offline_pipeline
    cfg = Path(__file__).resolve().parents[1] / 'config' / config
    params = merged_parameters(cfg, GRAPH)
    assert params['attitude_propagator']['method'] == method
    res = offline_pipeline(params, (5.0, 20.0))
    assert res['method'] == method and res['samples'] == 3001
    # case 2 bursts: the MEKF holds the pointing error at the ARW level. The ADCS fix is
    # 0.2-1.2 s old (mean 0.7 s), so the floor of one axis is 0.02 deg/sqrt(s) * sqrt(0.7 s)
    # = 0.0167 deg; 15 fixes leave the RMS ~15 % from it (seed 1: 0.0200, 0.0206 and 0.0163
    # for mekf, mekf_rate, mekf_harmonic). Half to 1.5 times the floor: a filter that lost the
    # ADCS (the gyro's bias integrated between fixes) or one that copied the truth fails
    floor = 0.02 * np.sqrt(0.7)
    assert 0.5 * floor < res['rmse_alpha_deg'] < 1.5 * floor, res['rmse_alpha_deg']


# ------------------------------------------------------------------------------ harmonic model
#: two lines per axis inside the Case 2 band (Hz) and their amplitudes (deg/s)
LINES_HZ = np.array([[0.31, 0.52], [0.27, 0.61], [0.44, 0.66]])
LINE_AMP_DEG_S = (0.05, 0.03)


def _line_rate(t):
    ph = np.array([[0.3, 1.1], [2.0, 0.4], [4.0, 5.5]])
    return DEG * sum(LINE_AMP_DEG_S[j] * np.sin(2 * np.pi * LINES_HZ[:, j] * t[:, None]
                                                 + ph[:, j]) for j in range(2))


def _line_record(duration_s, *, latency_s=0.2, seed=0, bias_deg_s=(0.05, -0.03, 0.02)):
    """The Case 2 kind of motion: two sinusoids per axis; gyro with bias and the paper's ARW,
    1 Hz ADCS ``latency_s`` old with 0.0005 deg noise."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS) + 1
    t = np.arange(n) / FS
    w = _line_rate(t)
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]))
    meas = w + np.asarray(bias_deg_s) * DEG + rng.normal(0.0, 0.02 * DEG * np.sqrt(FS), (n, 3))
    ta = np.arange(1.0, duration_s, 1.0)
    k = np.round((ta - latency_s) * FS).astype(int)
    qa = quat_multiply(quat_from_rotvec(rng.normal(0, 0.0005 * DEG, (ta.size, 3))), q[k])
    return t, q, meas, ta, qa


def _harmonic_config(**kw):
    rms = DEG * np.sqrt(0.5 * sum(a * a for a in LINE_AMP_DEG_S))
    return _config(rate_states=True, rate_model='harmonic', harmonic_band_hz=(0.25, 0.7),
                   harmonic_rate_sigma_rad_s=rms, **kw)


def test_spectral_lines_finds_two_lines_in_gyro_noise():
    """16 s of 200 Hz samples with the paper's ARW (0.28 deg/s per sample) and two lines of
    0.05 and 0.03 deg/s per axis: both lines within 0.01 Hz (the bins are 0.0625 Hz wide)."""
    rng = np.random.default_rng(5)
    t = np.arange(int(16 * FS)) / FS
    y = _line_rate(t) + 0.3 * DEG + rng.normal(0, 0.02 * DEG * np.sqrt(FS), (t.size, 3))
    f = spectral_lines(y, 1 / FS, (0.25, 0.7), 16.0)
    np.testing.assert_allclose(np.sort(f, axis=1), LINES_HZ, atol=0.01)
    # the stronger line comes first
    np.testing.assert_allclose(f[:, 0], LINES_HZ[:, 0], atol=0.01)


@pytest.mark.parametrize('latency_s', [0.0, 0.225])
def test_harmonic_model_per_sample_equals_batch(latency_s):
    t, _, w, ta, qa = _line_record(30.0, latency_s=latency_s, seed=3)
    cfg = _harmonic_config(adcs_latency_s=latency_s, adcs_latency_jitter_s=0.01,
                           harmonic_window_s=16.0)
    q1, c1, f = _per_sample(t, w, ta, qa, cfg)
    tr = mekf_batch(t, w, ta, qa, cfg)
    np.testing.assert_array_equal(q1, tr.q)
    np.testing.assert_array_equal(c1, tr.attitude_cov_rad2)
    assert f.updates == tr.counters['updates'] == ta.size
    # the window looked at after every update but the first (which initialises); lines on
    # once it was full (from 16 s on)
    assert f.retunes == tr.counters['retunes'] == ta.size - 1
    assert np.any(np.isfinite(f.frequencies_hz))          # lines on (through mode changes)
    assert f.covariance.shape == (18, 18) and f.frequencies_hz.shape == (3, 2)
    np.testing.assert_array_equal(f.rate_rad_s, f._now().w)
    assert Mekf(_config()).frequencies_hz is None


def test_harmonic_model_against_truth():
    """On two lines per axis the harmonic model identifies the frequencies and, with the rate
    known to a fraction of one sample's noise, leaves well under the random-walk rate model's
    attitude error; the bias is found and the covariance is not over-confident."""
    bias = np.array([0.05, -0.03, 0.02])
    t, q, w, ta, qa = _line_record(150.0, bias_deg_s=bias, latency_s=0.2, seed=1)
    # lines of constant amplitude: a coherence of 20 s (the bursts' default is 2.5 s, which
    # also follows their 2 s ramps)
    f = Mekf(_harmonic_config(adcs_latency_s=0.2, harmonic_coherence_s=20.0,
                              harmonic_window_s=64.0))
    rate_err = []
    late = t > 80.0                  # the 64 s window full, lines on
    k = 0
    q_h = np.full((t.size, 4), np.nan)
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            k += 1
        q_h[i] = f.propagate(t[i], w[i])
        if late[i]:
            rate_err.append(f.rate_rad_s - _line_rate(t[i:i + 1])[0])
    rw = mekf_batch(t, w, ta, qa, _config(
        rate_states=True, adcs_latency_s=0.2, angular_accel_psd_rad2_s3=angular_accel_psd_for(
            DEG * 0.05 * 2 * np.pi * 0.45 / np.sqrt(2),
            DEG * 0.05 * (2 * np.pi * 0.45) ** 2 / np.sqrt(2))))
    err = quat_to_rotvec(error_quaternion(q[late], q_h[late]))
    err_rw = quat_to_rotvec(error_quaternion(q[late], rw.q[late]))
    rms, rms_rw = np.sqrt(np.mean(err ** 2)), np.sqrt(np.mean(err_rw ** 2))
    assert rms < 0.6 * rms_rw, (rms / DEG, rms_rw / DEG)
    np.testing.assert_allclose(np.sort(f.frequencies_hz, axis=1), LINES_HZ, atol=0.01)
    # one sample: 0.28 deg/s; the oscillators' rate is under a tenth of that (the amplitudes
    # may wander over the coherence time, which sets that floor)
    assert np.sqrt(np.mean(np.square(rate_err))) < 0.028 * DEG
    np.testing.assert_allclose(f.bias_rad_s, bias * DEG, atol=2e-3 * DEG)
    tr = mekf_batch(t, w, ta, qa, f.config)
    np.testing.assert_array_equal(tr.q[late], q_h[late])
    n = nees(err, tr.attitude_cov_rad2[late])
    assert np.mean(n > 9.3484036) < 0.05
    # on the conservative side (measured mean NEES 1.25): the spread is identified from the
    # window, and the filter knows only a stationary amplitude spread of constant lines
    assert 1.0 < np.mean(n) < 3.5


def test_node_parameters_select_the_harmonic_model():
    cfg = config_from_parameters({'method': 'mekf_harmonic',
                                  'mekf_harmonic_band_hz': [0.2, 0.8],
                                  'mekf_harmonic_window_s': 12.0})
    assert cfg.harmonic and cfg.rate_states and cfg.n_states == 18
    assert cfg.harmonic_band_hz == (0.2, 0.8) and cfg.harmonic_window_s == 12.0
    assert not config_from_parameters({'method': 'mekf_rate'}).harmonic


def test_harmonic_model_meets_the_case2_goal(case2_seed0):
    """The Case 2 goal on draw 0 (motion and noise; a draw the settings never saw: nothing
    is tuned on a draw): the identified harmonic filter's mean <= 0.75 x online-limited.
    Everything motion-dependent came from the calibrated gyro record or the filter's own
    window: the search band is the neutral one, and it found lines and used them."""
    res = case2_seed0
    m = res.methods['mekf_harmonic']['mean_deg']
    assert m <= 0.75 * res.methods['quaternion_online_limited']['mean_deg']
    assert m < res.methods['mekf_rate']['mean_deg']
    h = res.mekf['harmonic']
    assert h['samples'] == 116_001 and h['counters']['retunes'] == 600
    assert h['search_band_hz'] == [0.05, 1.0]
    assert res.mekf['identification']['note'] == 'identified'
    assert res.methods['mekf_harmonic']['nees_in_bounds_fraction'] == h['in_band'] >= 0.85, h
    # auto follows the best of its candidates within 5 %
    best = min(res.methods[k]['mean_deg'] for k in
               ('linear', 'quaternion_online_limited', 'mekf_harmonic'))
    assert res.methods['auto']['mean_deg'] <= 1.05 * best


@pytest.mark.parametrize('rate_states', [False, True])
def test_attitudes_at_gives_each_samples_estimate_after_a_late_first_update(rate_states):
    """A first update that reaches the filter after samples of its own time and later: the
    re-propagated state of each of those samples equals what the filter gives when the update
    comes in stamp order; times that are not samples, or before the update, give None."""
    cfg = MekfConfig(rate_states=rate_states)
    rng = np.random.default_rng(3)
    t = np.arange(8) * 0.005
    w = rng.normal(0.0, 0.02, (8, 3))
    q1 = quat_from_rotvec([0.1, -0.2, 0.05])
    late, on_time = Mekf(cfg), Mekf(cfg)
    for k in range(8):
        assert late.propagate(t[k], w[k]) is None
    assert late.attitudes_at(t) == [None] * 8          # no update yet
    assert late.update(t[2], q1)
    want = {}
    for k in range(8):
        q = on_time.propagate(t[k], w[k])
        if k == 2:
            assert on_time.update(t[2], q1)
            q = on_time.attitude
        want[k] = q
    got = late.attitudes_at(list(t) + [t[2] + 0.001])
    assert got[:2] == [None, None] and got[8] is None
    for k in range(2, 8):
        np.testing.assert_array_equal(got[k], want[k])


# ------------------------------------------------------------------------------ re-initialisation
def test_bias_carried_across_a_re_initialisation():
    """A clock step re-initialises the filter on a new time base; the bias did not change
    with the clock. A filter seeded with the old one's bias starts from it (its covariance
    grown by the bias random walk over the time nothing was propagated, exactly: the first
    update observes the attitude only, uncorrelated with the bias at the start), and its
    attitude stays better over the next arcs than a filter restarted from zero, which must
    learn the bias again."""
    bias = np.array([0.05, -0.03, 0.02])
    # a quiet gyro (ARW 0.002 deg/sqrt(s)), so the bias error is what shows in the attitude
    t, q, w, ta, qa = _record(140.0, bias_deg_s=bias, arw_deg=0.002, seed=3)
    cfg = _config(arw_rad_per_sqrt_s=0.002 * DEG, bias_rw_rad_per_s_sqrt_s=1e-3 * DEG)
    old = Mekf(cfg)
    cut = int(100.0 * FS)
    drive(old, t[:cut + 1], w[:cut + 1], ta[ta <= t[cut]], qa[ta <= t[cut]])
    b_old, P_old, t_old = old.bias_state()
    assert t_old == t[cut] and np.all(np.abs(b_old - bias * DEG) < 3 * np.sqrt(np.diag(P_old)))
    # the new arc: 2 s without samples (the step being confirmed), a new time base from 102 s
    k0 = int(102.0 * FS)
    origin = t[k0]
    sel = ta > t[k0]
    carried, fresh = Mekf(cfg), Mekf(cfg)
    carried.seed_bias(b_old, P_old, t_old - origin)
    first = {}

    def at_first(f):
        def cb(i):
            if f not in first:
                first[f] = f.bias_state()
        return cb

    est = {f: drive(f, t[k0:] - origin, w[k0:], ta[sel] - origin, qa[sel], at_first(f))
           for f in (carried, fresh)}
    b1, P1, t1 = first[carried]
    t_m = ta[sel][0] - origin
    assert t1 == t_m
    np.testing.assert_allclose(b1, b_old, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P1, P_old + cfg.bias_rw_rad_per_s_sqrt_s ** 2
                               * (t_m - (t_old - origin)) * np.eye(3), rtol=1e-9, atol=0)
    np.testing.assert_allclose(first[fresh][0], np.zeros(3), atol=1e-12)
    # over the first 10 s of the new arcs the carried bias keeps the attitude at the ARW
    # floor; the fresh filter integrates its 0.06 deg/s bias error until it has learned it
    k = slice(int((t_m + 0.01) * FS), int((t_m + 10.0) * FS))
    err = {f: np.degrees(quat_angle(q[k0:][k], est[f][k])) for f in est}
    # (the ARW over a 1 s arc is 0.002 deg per axis, 1 sigma: 0.012 deg is 6 sigma of it; the
    # fresh filter's first arcs are off by up to its bias error times an arc, ~0.06 deg)
    assert err[carried].max() < 0.012 and err[fresh].max() > 4 * err[carried].max()


def test_seed_bias_rejects_bad_input_and_an_initialised_filter():
    f = Mekf(_config())
    with pytest.raises(LctFfError, match='bias_rad_s must be 3 finite'):
        f.seed_bias([0.0, np.nan, 0.0], np.eye(3), 0.0)
    with pytest.raises(LctFfError, match='positive semi-definite'):
        f.seed_bias(np.zeros(3), -np.eye(3), 0.0)
    t, q, w, ta, qa = _record(3.0)
    drive(f, t, w, ta, qa)
    with pytest.raises(LctFfError, match='already initialised'):
        f.seed_bias(np.zeros(3), np.eye(3), 0.0)
