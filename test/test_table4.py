"""Table 4 cases, the Fig 6 drift scenario and the simulated calibration runs (seeded truth)."""
import json

import numpy as np
import pytest

from lct_ff.core.calibration import DEG, paper_eq23
from lct_ff.core.quaternion import error_quaternion, quat_from_rotvec, quat_to_rotvec
from lct_ff.errors import LctFfError
from lct_ff.sim.cases import (
    BenchConfig,
    BurstManoeuvre,
    HexapodManoeuvre,
    SlowSinusoids,
    TemperatureProfile,
    simulate_bench,
    static_calibration_run,
    temperature_drift_run,
)
from lct_ff.sim.table4 import METHODS, Table4Config, run_table4

SEEDS = (0, 1, 2)


@pytest.fixture(scope='module')
def results():
    # 600 s per run (10 bursts in Case 2), ~1.5 s each: the full scenario, not a shortened one
    # the paper's four methods (the MEKF has its own tests in test_mekf.py)
    return {(c, s): run_table4(Table4Config(case=c, seed=s), methods=METHODS[:4]).methods
            for c in ('case1', 'case2') for s in SEEDS}


def mean(res, m):
    return res[m]['mean_deg']


@pytest.mark.parametrize('seed', SEEDS)
def test_case1_online_comparable_to_linear_and_both_beat_static(results, seed):
    r = results[('case1', seed)]
    ratio = mean(r, 'quaternion_online') / mean(r, 'linear')
    # "comparable": the paper's HIL ratio is 1.15; ours sits at 1.2-1.25 (docs); ±50 % band
    assert 0.67 < ratio < 1.5
    # "both clearly better than static": at least 30 % lower mean error
    assert mean(r, 'quaternion_online') < 0.7 * mean(r, 'quaternion_static')
    assert mean(r, 'linear') < 0.7 * mean(r, 'quaternion_static')


@pytest.mark.parametrize('seed', SEEDS)
def test_case2_online_limited_beats_linear_by_40_percent_and_beats_online(results, seed):
    r = results[('case2', seed)]
    assert mean(r, 'quaternion_online_limited') <= 0.6 * mean(r, 'linear')
    # the gate's gain is small in simulation (1-2 %, docs explain why) but of constant sign
    assert mean(r, 'quaternion_online_limited') < mean(r, 'quaternion_online')


def test_results_are_deterministic_and_json_ready():
    cfg = Table4Config(case='case2', seed=0, duration_s=60.0)
    r = run_table4(cfg)
    assert r.methods == run_table4(cfg).methods
    d = json.loads(json.dumps(r.to_json_dict()))
    assert set(d['methods']) == set(METHODS)
    assert all({'mean_deg', 'std_deg', 'max_deg'} <= set(v) for v in d['methods'].values())
    # the methods with a covariance also give the fraction of NEES samples in the 95 % band
    assert {m for m, v in d['methods'].items() if 'nees_in_bounds_fraction' in v} == {
        'mekf', 'mekf_rate', 'mekf_harmonic'}
    assert d['online']['accepted']['quaternion_online'] > \
        d['online']['accepted']['quaternion_online_limited'] > 0
    assert 'case2' in r.format_table()


def test_case_motions_respect_their_specifications():
    t = np.arange(0.0, 600.0, 1e-3)
    w = BurstManoeuvre().omega_body_rad_s(t) / DEG
    acc = np.diff(w, axis=0) / 1e-3
    assert np.max(np.abs(w)) <= 0.1 * (1 + 1e-4)            # Section IV.C: 0.1 deg/s
    assert np.max(np.abs(acc)) <= 0.4 * (1 + 1e-3)          # and 0.4 deg/s²
    angle = np.cumsum(w, axis=0) * 1e-3
    assert np.ptp(angle, axis=0).max() < 1.0                 # within 1 deg
    quiet = np.all(w == 0, axis=1)
    assert 0.05 < quiet.mean() < 0.3                         # holds for the gated estimator
    s = SlowSinusoids()
    assert np.max(s.peak_accel_deg_s2) < 0.04                # below the paper's crossover
    h = HexapodManoeuvre(duration_s=100.0)
    wh = h.omega_body_rad_s(np.arange(0, 100, 1e-3)) / DEG
    assert np.max(np.abs(wh)) <= 0.1 * (1 + 1e-9)


class _ConstantRate:
    """A body turning at a constant rate since long before the record starts."""

    W = np.array([0.2, -0.1, 0.05])        # rad/s: Eq 19's 11 deg/s class of rate

    def omega_body_rad_s(self, t_s):
        return np.broadcast_to(self.W, np.shape(t_s) + (3,)).copy()


def test_every_adcs_attitude_is_as_old_as_its_stamp_says():
    """An ADCS quaternion stamped t is the attitude of t - latency, also for the first
    updates, whose attitude is older than the record (the motion continued backwards): at a
    constant rate q(t) = exp(ω t) exactly, so the updates are known in closed form. Taking
    q(0) for them instead made the update at t = 0 wrong by ω · latency (2.6 deg here), which
    a filter that applies it at t - latency cannot explain."""
    bench = BenchConfig(adcs_latency_s=0.2, adcs_jitter_s=0.0, adcs_noise_deg=0.0)
    rec = simulate_bench(_ConstantRate(), 4.0, bench, np.random.default_rng(0))
    want = quat_from_rotvec((rec.t_adcs_s - 0.2)[:, None] * _ConstantRate.W)
    err = np.linalg.norm(quat_to_rotvec(error_quaternion(rec.q_adcs, want)), axis=1)
    assert rec.t_adcs_s[0] == 0.0
    assert np.max(err) < 1e-9                                 # rad; the grid integrates exactly


def test_the_mekfs_hold_the_eq19_rates_from_the_first_update():
    """Eq 19's family (up to 0.2 rad/s, damped) on the Table 4 bench: the MEKFs track it
    (mean error a few % of online-limited's, which resets to a 0.225 s old attitude) with
    the NEES in its 95 % band for >= 90 % of the samples (96.8-98.3 % on these draws; with
    the first update 0.2 s too young both diverged: 0.0-0.4 % in band, 1.4-1.8x
    online-limited's error)."""
    spec = {'kind': 'eq19', 'amplitude_rad_s': 0.2, 'frequency_rad_s': [0.08, 0.12],
            'damping_per_s': 0.01}
    for seed in (2, 3):
        r = run_table4(Table4Config(case='case1', seed=seed, duration_s=70.0, motion_spec=spec),
                       methods=('quaternion_online_limited', 'mekf', 'mekf_rate')).methods
        base = r['quaternion_online_limited']
        for m in ('mekf', 'mekf_rate'):
            assert r[m]['mean_deg'] < 0.05 * base['mean_deg'], (seed, m)    # 0.028-0.031
            assert r[m]['max_deg'] < 0.1 * base['max_deg'], (seed, m)       # 0.044-0.048
            assert r[m]['nees_in_bounds_fraction'] >= 0.9, (seed, m)


def test_static_calibration_run_recovers_eq23():
    """Section IV.B.1 in simulation: the gyro model with the Eq 23 unit, fitted back."""
    res = static_calibration_run(rng=np.random.default_rng(4))
    truth = paper_eq23()
    # paper noise through the full sensor model (dynamics, quantisation): sigma ≈ 2.4e-4 in
    # C and 1.2e-3 deg/s in b; allow 4 sigma
    assert np.max(np.abs(res.calibration.C - truth.C)) < 1e-3
    assert np.max(np.abs(res.calibration.b_rad_s - truth.b_rad_s)) < 5e-3 * DEG
    assert res.is_reflection and res.reflection_axis == 2


def test_temperature_drift_is_tracked():
    run = temperature_drift_run(seed=1)
    s = run.summary()
    assert 49.0 < s['peak_temperature_c'] < 53.0             # "approximately 50 °C"
    assert s['bias_change_deg_s'] > 0.1                      # the drift is large ...
    assert s['bias_error_rms_deg_s'] < 0.1 * s['bias_change_deg_s']   # ... and tracked
    # 1 s mean of the corrected rate: the 0.02 deg/s noise floor, 3x below static
    assert s['rate_online_rms_deg_s'] < 0.03
    assert s['rate_online_rms_deg_s'] < s['rate_static_rms_deg_s'] / 3


def test_temperature_profile_is_continuous():
    tp = TemperatureProfile.heat_gun()
    t = np.array([119.999, 120.0, 419.999, 420.0])
    v = tp.temperature_c(t)
    assert abs(v[1] - v[0]) < 1e-3 and abs(v[3] - v[2]) < 1e-3
    with pytest.raises(LctFfError, match='tau'):
        TemperatureProfile(25.0, ((0.0, 30.0, 0.0),))


@pytest.mark.parametrize('kwargs, match', [
    ({'case': 'case3'}, 'case'), ({'duration_s': 20.0}, 'duration'),
    ({'eval_from_s': 0.0}, 'eval_from'),
])
def test_config_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        Table4Config(**kwargs)


def test_simulate_cli_case2_json(tmp_path, capsys):
    from lct_ff.cli import main
    sf = tmp_path / 's.yaml'
    sf.write_text('scenario:\n  duration_s: 120.0\n  window_updates: 5\n')
    out = tmp_path / 'c2.json'
    assert main(['simulate', '--scenario', 'case2', '--seed', '3', '--scenario-file', str(sf),
                 '--json', str(out)]) == 0
    assert 'quaternion_online_limited' in capsys.readouterr().out
    d = json.loads(out.read_text())
    assert set(d['methods']) == set(METHODS) and d['seed'] == 3 and d['duration_s'] == 120.0
    assert d['online']['window_updates'] == 5
    ref = run_table4(Table4Config(case='case2', seed=3, duration_s=120.0, window_updates=5))
    assert d['methods'] == ref.methods
    sf.write_text('scenario:\n  speed: 1.0\n')
    assert main(['simulate', '--scenario', 'case1', '--scenario-file', str(sf)]) == 2
    assert 'unknown case1 scenario key' in capsys.readouterr().err
