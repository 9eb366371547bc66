"""Estimator settings from data only: the line search's significance test, the motion
statistics, the harmonic filter's fallback and consistency monitor, the auto choice, motions as
data and the rule that nothing reaches an estimator from the motion generator."""
import json
import subprocess
import sys

from estimator_drive import drive
import numpy as np
import pytest
from scipy.signal import lfilter

from lct_ff.core.auto import AutoEstimator
from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_batch import mekf_batch, nees
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.quaternion import (
    error_quaternion,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotvec,
)
from lct_ff.core.spectral import motion_statistics, significant_lines
from lct_ff.core.tuning import AutoSelector, auto_choice, identify_estimator
from lct_ff.errors import LctFfError
from lct_ff.sim.cases import simulate_bench, static_calibration_run
from lct_ff.sim.table4 import CHI2_3_95, Table4Config, body_error_rad, estimator_configs
from lct_ff.sim.truth import integrate_attitude

DEG = np.pi / 180.0
FS = 200.0
#: the paper's gyro: 0.02 deg/sqrt(s) ARW, 0.28 deg/s per 200 Hz sample
SAMPLE_SIGMA = 0.02 * DEG * np.sqrt(FS)


def _gauss_markov(rng, n, rms_rad_s, tau_s):
    a = np.exp(-1.0 / (FS * tau_s))
    e = rng.normal(0.0, rms_rad_s * np.sqrt(1 - a * a), (n + int(5 * tau_s * FS), 3))
    return lfilter([1.0], [1.0, -a], e, axis=0)[-n:]


# ------------------------------------------------------------------------------ line search
def test_no_line_in_noise_or_a_random_walk_rate():
    """The test's false alarms stay near its 1 % per axis and window: 100 windows of 32 s of
    white gyro noise and 100 of a Gauss-Markov rate (0.05 deg/s, 1-20 s) under it, 600 axis
    searches each; at most 2 % (binomial: 1 % of 600 is 6 ± 2.4, 12 is 2.4 sigma out)."""
    rng = np.random.default_rng(11)
    n = int(32 * FS)
    white = gm = 0
    for k in range(100):
        white += significant_lines(rng.normal(0, SAMPLE_SIGMA, (n, 3)), 1 / FS,
                                   (0.05, 1.0)).counts.sum()
        y = _gauss_markov(rng, n, 0.05 * DEG, (1.0, 5.0, 20.0)[k % 3])
        gm += significant_lines(y + rng.normal(0, SAMPLE_SIGMA, (n, 3)), 1 / FS,
                                (0.05, 1.0)).counts.sum()
    assert white <= 12 and gm <= 12, (white, gm)


def test_lines_are_found_where_they_are():
    """Two lines per axis of 0.05 and 0.04 deg/s in the paper's gyro noise (32 s): both found
    within 0.01 Hz (bins of 1/32 Hz); one line: the second slot empty."""
    rng = np.random.default_rng(3)
    t = np.arange(int(32 * FS)) / FS
    f = np.array([[0.31, 0.52], [0.27, 0.61], [0.44, 0.66]])
    y = DEG * (0.05 * np.sin(2 * np.pi * f[:, 0] * t[:, None])
               + 0.04 * np.sin(2 * np.pi * f[:, 1] * t[:, None] + 1.0))
    res = significant_lines(y + rng.normal(0, SAMPLE_SIGMA, y.shape), 1 / FS, (0.05, 1.0))
    np.testing.assert_allclose(np.sort(res.frequencies_hz, axis=1), f, atol=0.01)
    assert np.all(res.ratio > res.threshold)
    one = significant_lines(DEG * 0.05 * np.sin(2 * np.pi * 0.4 * t)[:, None]
                            + rng.normal(0, SAMPLE_SIGMA, y.shape), 1 / FS, (0.05, 1.0))
    np.testing.assert_allclose(one.frequencies_hz[:, 0], 0.4, atol=0.01)
    assert np.all(np.isnan(one.frequencies_hz[:, 1]))


@pytest.mark.parametrize('y, band, match', [
    (np.zeros((10, 3)), (0.1, 1.0), 'shape'),
    (np.zeros((100, 3)), (1.0, 0.5), 'low < high'),
])
def test_line_search_rejects_bad_input(y, band, match):
    with pytest.raises(LctFfError, match=match):
        significant_lines(y, 1 / FS, band)


def test_motion_statistics_of_a_sinusoid_in_noise():
    """A 0.4 Hz sinusoid of 0.1 deg/s under the paper's noise: rate and acceleration RMS
    within 5 % of 0.0707 deg/s times (2π 0.4)^k, the jerk within 15 % (the Hann main lobe of
    the 8 s segments spans ±0.25 Hz, and the f⁴ weight of the jerk moment favours its upper
    side); the noise floor within 10 % of 2 σ²/fs."""
    rng = np.random.default_rng(4)
    t = np.arange(int(120 * FS)) / FS
    w = 0.1 * DEG * np.sin(2 * np.pi * 0.4 * t + np.array([[0.0, 1.0, 2.0]]).T).T
    st = motion_statistics(w + rng.normal(0, SAMPLE_SIGMA, w.shape), 1 / FS)
    rms = 0.1 * DEG / np.sqrt(2)
    om = 2 * np.pi * 0.4
    np.testing.assert_allclose([st.rate_rms_rad_s, st.accel_rms_rad_s2], [rms, rms * om],
                               rtol=0.05)
    np.testing.assert_allclose(st.jerk_rms_rad_s3, rms * om ** 2, rtol=0.15)
    np.testing.assert_allclose(st.noise_psd_rad2_s, 2 * SAMPLE_SIGMA ** 2 / FS, rtol=0.1)


def test_identify_estimator_needs_enough_data():
    t = np.arange(int(20 * FS)) / FS
    with pytest.raises(LctFfError, match='identification needs at least 64 s'):
        identify_estimator(t, np.zeros((t.size, 3)))


# ------------------------------------------------------------------------------ the filter
def _run(t, q, w, latency_s=0.2, adcs_sigma_deg=0.0005, seed=0, jump_at_s=None):
    rng = np.random.default_rng(seed)
    ta = np.arange(1.0, t[-1], 1.0)
    k = np.round((ta - latency_s) * FS).astype(int)
    qa = quat_multiply(quat_from_rotvec(rng.normal(0, adcs_sigma_deg * DEG, (ta.size, 3))),
                       q[k])
    if jump_at_s is not None:
        # the ADCS reference frame turns by 0.5 deg (the body rates are unchanged)
        qa[ta >= jump_at_s] = quat_multiply(qa[ta >= jump_at_s],
                                            quat_from_rotvec([0.0, 0.5 * DEG, 0.0]))
    return ta, qa


def _config(**kw):
    base = dict(arw_rad_per_sqrt_s=0.02 * DEG, bias_rw_rad_per_s_sqrt_s=1e-5 * DEG,
                adcs_noise_rad=0.0005 * DEG, initial_bias_sigma_rad_s=0.2 * DEG,
                adcs_latency_s=0.2, rate_states=True, angular_accel_psd_rad2_s3=1e-7,
                identify_online=False)
    base.update(kw)
    return MekfConfig(**base)


def _gm_record(duration_s, seed=1):
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS) + 1
    t = np.arange(n) / FS
    w = _gauss_markov(rng, n, 0.05 * DEG, 5.0)
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]))
    return t, q, w + rng.normal(0, SAMPLE_SIGMA, (n, 3))


def test_harmonic_without_a_line_is_the_rate_model():
    """A random-walk rate has no line: the harmonic filter never turns an oscillator on and
    its estimate is the rate-state filter's (same q_α) to rounding; before its window is full
    it says so."""
    t, q, w = _gm_record(60.0)
    ta, qa = _run(t, q, w)
    rate = mekf_batch(t, w, ta, qa, _config())
    f = Mekf(_config(rate_model='harmonic', harmonic_window_s=32.0))
    modes, idents = [], []
    q_h = np.full((t.size, 4), np.nan)
    k = 0
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            modes.append(f.modes)
            idents.append(f.identification)
            k += 1
        r = f.propagate(t[i], w[i])
        if r is not None:
            q_h[i] = r
    assert all(m == [['walk', 'off']] * 3 for m in modes)
    assert idents[5].startswith('insufficient data') and 'rate-state model' in idents[5]
    assert idents[-1] == 'no significant line: rate-state model'
    ok = np.all(np.isfinite(rate.q), axis=1)
    d = quat_to_rotvec(error_quaternion(rate.q[ok], q_h[ok]))
    assert np.max(np.abs(d)) < 1e-12
    # every update after the first (which initialises) looks at the window
    assert f.retunes == ta.size - 1 and f.fallbacks == 0


def _line_record(duration_s, seed=2):
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS) + 1
    t = np.arange(n) / FS
    w = DEG * (0.06 * np.sin(2 * np.pi * 0.35 * t[:, None] + np.array([0.0, 1.0, 2.0]))
               + 0.05 * np.sin(2 * np.pi * 0.55 * t[:, None] + np.array([2.0, 0.5, 4.0])))
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]))
    return t, q, w + rng.normal(0, SAMPLE_SIGMA, (n, 3))


def test_lines_come_on_and_the_monitor_drops_them_when_they_stop_explaining_the_data():
    """On two lines per axis the filter turns both oscillators on once its window is full.
    The ADCS attitudes are 0.3 s older than configured (the updates fit none of its
    predictions): the NIS window fails its χ² test while the lines are on, and the filter
    falls back to the walk (counted, said); its worst error stays within 1.2 times the
    rate-state filter's on the same data (no divergence)."""
    t, q, w = _line_record(70.0)
    cfg = _config(rate_model='harmonic', harmonic_window_s=32.0,
                  angular_accel_psd_rad2_s3=2e-6, harmonic_rate_sigma_rad_s=0.05 * DEG)
    ta, qa = _run(t, q, w, latency_s=0.5)
    f = Mekf(cfg)
    said, lines = [], []
    q_est = np.full((t.size, 4), np.nan)
    k = 0
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            said.append(f.identification.split(':')[0].split(' ')[0])
            if said[-1] == 'lines':
                lines.append(np.sort(f.frequencies_hz, axis=1))
            k += 1
        r = f.propagate(t[i], w[i])
        if r is not None:
            q_est[i] = r
    # lines first (both per axis, where they are), then the monitor's fallback
    assert said.index('lines') < said.index('inconsistent') and f.fallbacks >= 1, said
    np.testing.assert_allclose(lines[0], [[0.35, 0.55]] * 3, atol=0.01)
    rate = mekf_batch(t, w, ta, qa, _config(angular_accel_psd_rad2_s3=2e-6))
    late = t > 40

    def worst(qq):
        return np.max(np.linalg.norm(quat_to_rotvec(error_quaternion(qq[late], q[late])),
                                     axis=1))

    assert worst(q_est) < 1.2 * worst(rate.q), (worst(q_est) / DEG, worst(rate.q) / DEG)


def test_updates_rejected_in_a_row_are_recovered_from():
    """The ADCS reference frame jumps by 0.5 deg (far outside the gate): after
    ``recover_after_rejections`` rejected updates the next one is taken with a widened
    attitude covariance, and the filter follows the new reference as closely as the old."""
    t, q, w = _gm_record(40.0, seed=3)
    ta, qa = _run(t, q, w, jump_at_s=20.0)
    tr = mekf_batch(t, w, ta, qa, _config(rate_model='harmonic'))
    assert tr.counters['rejected_updates'] == 3 and tr.counters['recoveries'] == 1
    q_new = quat_multiply(q, quat_from_rotvec([0.0, 0.5 * DEG, 0.0]))

    def worst(span, ref):
        m = (t > span[0]) & (t < span[1])
        return np.max(np.linalg.norm(quat_to_rotvec(error_quaternion(tr.q[m], ref[m])), axis=1))

    # from 5 s after the jump, as close to the new reference as it was to the old before
    assert worst((28.0, 38.0), q_new) < 1.5 * worst((8.0, 18.0), q)


def test_a_filter_lost_again_after_a_recovery_learns_its_bias_again():
    """A first ADCS update 0.2 s younger than its stamp says, at Eq 19's 11-17 deg/s: the
    attitude is 3.8 deg off at the first fix, the second update (NIS 46, inside the gate)
    pulls the bias 1.8 deg/s off, and every recovery of the attitude alone is lost again
    within a second (run-long errors of 3-4 deg). Re-opening the bias when the filter is lost
    again right after a recovery brings it back: from 30 s on the mean error is that of a
    filter that never had the bad update (0.03-0.05 deg; measured 0.054 here, 3.08 deg
    without) and the NEES is in its band for >= 90 % of the samples (96.3 %; 0 % without)."""
    spec = {'kind': 'eq19', 'amplitude_rad_s': 0.2, 'frequency_rad_s': [0.08, 0.12],
            'damping_per_s': 0.01}
    cfg = Table4Config(case='case1', seed=2, duration_s=70.0, motion_spec=spec)
    rng_cal, rng_bench = (np.random.default_rng(s)
                          for s in np.random.SeedSequence(cfg.seed).spawn(2))
    calib = static_calibration_run(cfg.bench, rng_cal).calibration
    rec = simulate_bench(cfg.motion(), cfg.duration_s, cfg.bench, rng_bench, cfg.temperature)
    qa = rec.q_adcs.copy()
    qa[0] = rec.q_truth[0]           # the attitude of t = 0 stamped 0: read as 0.225 s older
    w = calib.apply(rec.omega_raw_rad_s)
    t = rec.t_gyro_s
    tr = mekf_batch(t, w, rec.t_adcs_s, qa, estimator_configs(cfg.bench, t, w)['mekf_rate'])
    assert tr.counters['recoveries'] >= 2 and tr.counters['bias_reopenings'] >= 1
    k = np.round(t / cfg.bench.truth_dt_s).astype(np.int64)
    late = t >= 30.0
    e = body_error_rad(tr.q[late], rec.q_truth[k][late])
    assert np.mean(np.linalg.norm(e, axis=1)) < 0.08 * DEG
    n = nees(e, tr.attitude_cov_rad2[late])
    assert np.mean((n >= CHI2_3_95[0]) & (n <= CHI2_3_95[1])) >= 0.9


# ------------------------------------------------------------------------------ auto
def test_auto_selector_follows_the_smallest_recent_innovations():
    sel = AutoSelector(['linear', 'quaternion', 'mekf'], window=4, prior='mekf')
    assert sel.add([1.0, 2.0, 3.0]) == 'mekf'            # too few values yet
    assert sel.add([1.0, 2.0, 3.0]) == 'linear'
    for _ in range(4):
        sel.add([5.0, 2.0, 3.0])
    assert sel.choice == 'quaternion' and sel.switches == 2
    x = {'a': [1, 1, 1, 9, 9, 9, 9], 'b': [2, 2, 2, 2, 2, 2, 2]}
    # the prior until two values each, then the smaller mean of the last four
    np.testing.assert_array_equal(auto_choice(x, window=4, prior='b'), [1, 0, 0, 1, 1, 1, 1])
    with pytest.raises(LctFfError, match='prior'):
        AutoSelector(['a'], prior='b')


def _auto(t, q, w, ta, qa):
    f = AutoEstimator(_config(rate_model='harmonic'))
    return f, drive(f, t, w, ta, qa)


def test_auto_picks_linear_when_the_terminal_barely_moves_and_the_gyro_when_it_does():
    """At a constant 0.01 deg/s (no angular acceleration) the ADCS extrapolation predicts the
    next fix better than any gyro-driven estimate (0.28 deg/s of noise per sample); on the
    two-line motion (0.4 deg/s^2 peaks) a gyro-driven one wins."""
    n = int(40 * FS) + 1
    t = np.arange(n) / FS
    w = np.tile([0.01 * DEG, 0.0, 0.0], (n, 1))
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]))
    meas = w + np.random.default_rng(6).normal(0, SAMPLE_SIGMA, (n, 3))
    f, _ = _auto(t, q, meas, *_run(t, q, meas))
    assert f.choice == 'linear'
    t, q, w = _line_record(40.0)
    f, out = _auto(t, q, w, *_run(t, q, w))
    assert f.choice in ('quaternion', 'mekf')
    # its output is the chosen candidate's
    np.testing.assert_array_equal(out[-1], getattr(f, f.choice).attitude)


# ------------------------------------------------------------------------------ simulation
def test_estimators_never_see_the_motion_generator(monkeypatch):
    """The same Table 4 run with the motion hidden behind an object that only gives its rate:
    every method's result is identical, so no estimator setting came from the generator's
    parameters; the JSON has nees_in_bounds_fraction for every method with a covariance."""
    from lct_ff.sim import table4
    cfg = table4.Table4Config(case='case2', duration_s=70.0, seed=3)
    methods = ('mekf_rate', 'mekf_harmonic', 'auto')
    a = table4.run_table4(cfg, methods=methods)

    class Opaque:
        def __init__(self, m):
            self._rate = m.omega_body_rad_s

        def omega_body_rad_s(self, t_s):
            return self._rate(t_s)

    real = table4.Table4Config.motion
    monkeypatch.setattr(table4.Table4Config, 'motion', lambda self: Opaque(real(self)))
    b = table4.run_table4(cfg, methods=methods)
    assert a.methods == b.methods
    for m in ('mekf_rate', 'mekf_harmonic'):
        assert 0.5 < a.methods[m]['nees_in_bounds_fraction'] <= 1.0
    assert 'nees_in_bounds_fraction' not in a.methods['auto']
    assert a.mekf['identification']['note'] == 'identified'
    import inspect
    assert 'motion' not in inspect.signature(table4.estimator_configs).parameters


def test_the_motion_is_drawn_per_seed():
    from lct_ff.sim.table4 import Table4Config
    tt = np.linspace(0, 100, 2001)
    a = Table4Config(case='case2', seed=1).motion().omega_body_rad_s(tt)
    b = Table4Config(case='case2', seed=2).motion().omega_body_rad_s(tt)
    c = Table4Config(case='case2', seed=2, motion_seed=1).motion().omega_body_rad_s(tt)
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, c)
    spec = {'kind': 'random_walk', 'rate_rms_deg_s': 0.05, 'corr_time_s': 5.0}
    r1 = Table4Config(case='case2', seed=1, motion_spec=spec).motion().omega_body_rad_s(tt)
    r2 = Table4Config(case='case2', seed=2, motion_spec=spec).motion().omega_body_rad_s(tt)
    assert not np.allclose(r1, r2)
    assert 0.02 < np.degrees(np.sqrt(np.mean(r1 ** 2))) < 0.08


def _simulate(tmp_path, text, *extra):
    f = tmp_path / 's.yaml'
    f.write_text(text)
    return subprocess.run([sys.executable, '-m', 'lct_ff.cli', 'simulate', '--scenario',
                           'case2', '--scenario-file', str(f), *extra],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('motion, match', [
    ({'kind': 'spiral'}, "motion kind must be one of bursts, random_walk, eq19, sinusoids, "
                         "hil, got 'spiral'"),
    ({'kind': 'bursts', 'frequency': 3}, "unknown motion key(s) ['frequency'] for kind bursts"),
    ({'kind': 'bursts', 'freq_hz': [[0.7, 0.25], [0.25, 0.7]]}, 'freq_hz needs min < max'),
    ({'kind': 'bursts', 'freq_hz': [[0.25, 0.7]]}, 'freq_hz must be two [f_min, f_max] bands'),
    ({'kind': 'bursts', 'max_rate_deg_s': -0.1}, 'max_rate_deg_s must be positive'),
    ({'kind': 'random_walk', 'rate_rms_deg_s': 0}, 'rate_rms_deg_s must be positive'),
    ({'kind': 'random_walk', 'corr_time_s': 'long'}, 'corr_time_s must be a number'),
    ({'kind': 'eq19', 'frequency_rad_s': [0.2, 0.1]}, 'frequency_rad_s needs min < max'),
    ({'kind': 'hil', 'max_accel_deg_s2': 0.0}, 'max_accel_deg_s2 must be positive'),
    ('bursts', 'scenario motion must be a mapping'),
])
def test_bad_motion_mappings_are_refused_naming_the_value(motion, match):
    from lct_ff.sim.table4 import config_from_mapping
    with pytest.raises(LctFfError) as exc:
        config_from_mapping('case2', {'duration_s': 40, 'motion': motion})
    assert match in str(exc.value)


@pytest.mark.parametrize('motion, match', [
    ('{kind: spiral}', "motion kind must be one of"),
    ('{kind: bursts, freq_hz: [[0.7, 0.25], [0.25, 0.7]]}', 'freq_hz needs min < max'),
])
def test_bad_motion_files_exit_2_with_one_line(tmp_path, motion, match):
    r = _simulate(tmp_path, f'scenario:\n  duration_s: 40\n  motion: {motion}\n')
    assert r.returncode == 2, r.stderr
    assert match in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_simulate_runs_a_motion_file_with_motion_seed(tmp_path):
    """``--scenario-file`` with a motion mapping and ``--motion-seed``: the run uses that draw
    (the JSON names it) and writes nees_in_bounds_fraction for the MEKF methods; a run too
    short to identify anything says so and runs the neutral settings."""
    out = tmp_path / 'o.json'
    r = _simulate(tmp_path, 'scenario:\n  duration_s: 30\n  eval_from_s: 5\n  motion:\n'
                            '    kind: bursts\n    seed: 7\n'
                            '    freq_hz: [[1.0, 2.0], [1.0, 2.0]]\n',
                  '--json', str(out), '--motion-seed', '4')
    assert r.returncode == 0, r.stderr
    js = json.loads(out.read_text())
    assert js['motion_seed'] == 4 and js['motion']['kind'] == 'bursts'
    for m in ('mekf', 'mekf_rate', 'mekf_harmonic'):
        assert 0.0 < js['methods'][m]['nees_in_bounds_fraction'] <= 1.0
    assert 'auto' in js['methods'] and 'mean_deg' in js['methods']['auto']
    assert js['mekf']['identification']['note'].startswith('too little data (30.0 of 64 s)')


def test_calibrate_estimator_reads_a_bag_and_writes_the_node_parameters(tmp_path, capsys):
    """``lct-ff calibrate estimator BAG -o F``: the settings identify_estimator finds in the
    same samples, as an attitude_propagator parameter file; a bag too short exits 2."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message
    import yaml

    from lct_ff.bag.writer import BagWriter
    from lct_ff.cli import main
    t, _, w = _line_record(70.0)

    def bag(path, n):
        with BagWriter(path) as wr:
            wr.add_topic('/gyro/rate', 'geometry_msgs/msg/Vector3Stamped')
            for ti, wi in zip(t[:n], w[:n]):
                m = Vector3Stamped()
                t_ns = 10**12 + int(round(ti * 1e9))
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
                m.vector.x, m.vector.y, m.vector.z = (float(x) for x in wi)
                wr.write('/gyro/rate', serialize_message(m), t_ns, t_ns)
        return path

    out = tmp_path / 'est.yaml'
    assert main(['calibrate', 'estimator', str(bag(tmp_path / 'b', t.size)), '-o',
                 str(out)]) == 0
    got = yaml.safe_load(out.read_text())['attitude_propagator']['ros__parameters']
    ref = identify_estimator(np.round(t * 1e9) * 1e-9, w)
    np.testing.assert_allclose(got['mekf_angular_accel_psd_rad2_s3'],
                               ref.angular_accel_psd_rad2_s3, rtol=1e-6)
    np.testing.assert_allclose(got['mekf_harmonic_rate_sigma_rad_s'], ref.rate_sigma_rad_s,
                               rtol=1e-6)
    assert 'lines in the last window' in out.read_text()
    assert main(['calibrate', 'estimator', str(bag(tmp_path / 'c', 4000))]) == 2
    assert 'identification needs at least 64 s' in capsys.readouterr().err
