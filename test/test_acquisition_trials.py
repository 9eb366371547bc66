"""The acquisition trials of the live graph (lct_ff.sim.acquisition_trials) against the
Monte-Carlo they stand for: the same draws, the same body-frame geometry, the same detection rule,
and (ideal knowledge, no noise) the same acquisition times through the optical head model."""
from dataclasses import replace
import math

import numpy as np
import pytest

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
from lct_ff.core.quaternion import IDENTITY, _attitude_matrix
from lct_ff.errors import LctFfError
from lct_ff.sim import acquisition as acq
from lct_ff.sim.acquisition_trials import AcquisitionTrials, compare_trials, trial_times
from lct_ff.sim.optical_head import OpticalHeadConfig, OpticalHeadStream
from lct_ff.sim.scenario import motion_from_file
from lct_ff.sim.truth import integrate_attitude

TRIALS = AcquisitionTrials(n_trials=6, seed=3)


def _grid(m, dt=None):
    dt = 1.0 / m.rate_hz if dt is None else dt
    return np.arange(int(round(m.duration_s / dt)) + 1) * dt


def test_draws_are_the_monte_carlos():
    """Trial i has the beacon of Monte-Carlo trial i: re-derived from the seed by hand."""
    cfg = TRIALS.config
    rng = np.random.default_rng(cfg.seed)
    n = cfg.n_trials
    r = math.radians(cfg.fou_half_angle_deg) * np.sqrt(rng.uniform(0.0, 1.0, n))
    a = rng.uniform(0.0, 2 * math.pi, n)
    assert np.array_equal(TRIALS.beacon_fsm_rad, np.stack([r * np.cos(a), r * np.sin(a)], -1))
    drift = acq.Drift.draw(rng, n, cfg)
    assert np.array_equal(TRIALS._draws[1].freq_hz, drift.freq_hz)


def test_schedule_windows_on_the_adcs_grid_with_a_gap():
    m = TRIALS
    assert m.period_s == pytest.approx(3.2)
    ws = m.window_start_s
    assert np.allclose(ws, np.round(ws))                  # 1 Hz ADCS updates
    assert np.allclose(np.diff(ws), m.spacing_s)
    assert m.gap_s >= m.min_gap_s - 1e-12
    assert ws[0] - m.gap_s >= m.lead_s - 1e-12
    assert m.duration_s == pytest.approx(ws[-1] + m.window_s)


def test_rate_is_continuous_within_the_worst_case_and_its_derivative_exact():
    m = TRIALS
    t = _grid(m, 1e-4)
    w, wd = m._omega_both(t)
    # continuous: no step between 0.1 ms samples larger than the largest acceleration allows
    assert np.abs(np.diff(w, axis=0)).max() <= np.abs(wd).max() * 1e-4 * 1.01
    los = np.hypot(w[:, 1], w[:, 2])         # across the boresight (hexapod -x)
    assert los.max() <= math.radians(0.1) * (1 + 1e-9)
    num = np.gradient(w, t, axis=0)
    assert np.abs(num - wd)[2:-2].max() < 1e-3 * np.abs(wd).max()
    assert np.all(w[t < m.gap_start_s[0]] == 0.0)


@pytest.mark.parametrize('trial', [0, 3, 5])
def test_body_frame_geometry_is_the_monte_carlo_trials(trial):
    """Rotating the lab by q0_i: attitude since the window start, the beacon in the body frame
    and the pointing error against the target q0_i are those of Monte-Carlo trial i."""
    m = TRIALS
    ws = m.window_start_s[trial]
    t = ws + np.arange(int(m.window_s * m.rate_hz)) / m.rate_hz
    w, wd = m._omega_both(t)
    q0 = m.start_attitudes[trial]
    q_live = integrate_attitude(t, w, q0, wd)
    w_mc, wd_mc = m._draws[1].omega(t - ws, trial)
    assert np.array_equal(w, w_mc)                       # past the blend: the trial's drift
    q_mc = integrate_attitude(t - ws, w_mc, IDENTITY, wd_mc)
    rel = _attitude_matrix(q_live) @ _attitude_matrix(q0).T
    assert np.abs(rel - _attitude_matrix(q_mc)).max() < 1e-12
    t_map = np.asarray(m.axis_map, float).reshape(3, 3)
    b_body = _attitude_matrix(q0) @ m.beacon_lab_at([ws])[0]
    assert np.abs(b_body - t_map.T @ acq.los_fsm(m.beacon_fsm_rad[trial])).max() < 1e-15
    # the start attitude is where the motion itself has gone (the nodes integrate the same)
    tg = _grid(m)
    w_g, wd_g = m._omega_both(tg)
    q_all = integrate_attitude(tg, w_g, IDENTITY, wd_g)
    assert np.abs(q_all[int(round(ws * m.rate_hz))] - q0).max() < 1e-12


def test_beacon_switches_half_way_through_the_gap():
    m = TRIALS
    before = m.beacon_lab_at(m.switch_s - 1e-3)
    after = m.beacon_lab_at(m.switch_s)
    assert np.allclose(before[0], [-1.0, 0.0, 0.0])      # the identity boresight, Tᵀ ẑ
    assert np.array_equal(after, m.beacons_lab)
    assert np.array_equal(before[1:], m.beacons_lab[:-1])


def test_scenario_file_builds_the_same_motion(tmp_path):
    import yaml
    path = tmp_path / 'trials.yaml'
    path.write_text(yaml.safe_dump(TRIALS.to_dict()))
    m = motion_from_file(str(path))
    assert isinstance(m, AcquisitionTrials)
    assert np.array_equal(m.start_attitudes, TRIALS.start_attitudes)


@pytest.mark.parametrize('kw, match', [
    ({'n_trials': 0}, 'n_trials'), ({'n_trials': 2.5}, 'n_trials'),
    ({'n_trials': True}, 'n_trials'), ({'trial_periods': 0}, 'trial_periods'),
    ({'blend_s': 0.3}, 'blend_s'), ({'rate_hz': 150.5}, 'rate_hz'),
    ({'lead_s': float('nan')}, 'lead_s'), ({'fou_half_angle_deg': -1.0}, 'fou_half_angle_deg'),
    ({'pattern': 'zigzag'}, 'pattern'), ({'axis_map': (1, 2)}, 'axis_map'),
])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(LctFfError, match=match):
        AcquisitionTrials(**({'n_trials': 2} | kw))


# ------------------------------------------------------------------ scoring
@pytest.mark.parametrize('flags, k_start, n_window, expected', [
    ([0, 0, 1, 1, 0, 0], [0], 6, [0.015]),           # the reading completing the run of 2
    ([1, 1, 0, 0, 0, 0], [2], 4, [math.inf]),        # in FOV only before the window
    ([0, 1, 1, 0, 0, 0], [2], 4, [math.inf]),        # a run straddling the window start
    ([0, 0, 0, 1, 1, 1], [0, 3], 3, [math.inf, 0.005]),
    ([0, 0, 1, 1], [2], 5, [0.005]),                 # window past the readings: not in FOV
])
def test_trial_times(flags, k_start, n_window, expected):
    got = trial_times(np.array(flags, bool), k_start, n_window, 200.0, 2)
    assert got.tolist() == pytest.approx(expected)


def test_compare_trials_columns_and_standard_errors():
    live = np.array([0.5, 1.0, np.inf, 2.0])
    off = np.array([0.5, 1.5, 1.0, np.inf])
    c = compare_trials(live, off, 3.2)
    assert c['live']['acquisition_probability'] == 0.75
    assert c['offline']['acquisition_probability'] == 0.75
    assert c['probability_difference'] == 0.0
    assert c['probability_se'] == pytest.approx(math.sqrt(2 * 0.75 * 0.25 / 4))
    assert c['live']['time_to_acquire_mean_s'] == pytest.approx(3.5 / 3)
    assert c['time_difference_s'] == pytest.approx(3.5 / 3 - 1.0)
    se = math.hypot(np.std([0.5, 1.0, 2.0], ddof=1) / math.sqrt(3),
                    np.std([0.5, 1.5, 1.0], ddof=1) / math.sqrt(3))
    assert c['time_se_s'] == pytest.approx(se)
    assert c['paired']['same_outcome'] == 2 and c['paired']['both_acquired'] == 2
    with pytest.raises(LctFfError, match='one length'):
        compare_trials(live, off[:2], 3.2)


# ------------------------------------------------------------------ end to end, offline
def test_trials_through_the_commander_and_optical_head_reproduce_the_monte_carlo():
    """Ideal knowledge, no QPD noise: the per-sample commander (pattern restarted and target
    set per trial as the bench does) and the optical head stream (DAC → mirror dynamics →
    QPD against the trial's beacon) acquire each trial when the Monte-Carlo does, within the
    lag of the loop (one 5 ms sample: a reading at t sees the command of t − 5 ms after the
    1 µs transport, plus the 100 Hz mirror's ~2 ms group delay). Knowledge error and noise
    are what make the live graph's trials differ from the Monte-Carlo's one by one."""
    m = AcquisitionTrials(n_trials=8, seed=0)
    chain = FsmChainConfig()
    head_cfg = OpticalHeadConfig(qpd_noise=0.0, fov_half_angle_rad=math.radians(
        m.config.qpd_fov_half_deg), tracking_threshold=m.config.qpd_threshold)   # the ideal plant
    t = _grid(m)
    w, wd = m._omega_both(t)
    q_all = integrate_attitude(t, w, IDENTITY, wd)
    period_ns = round(1e9 / m.rate_hz)
    epoch = 10 ** 18
    stream = OpticalHeadStream(head_cfg, lambda k: q_all[np.asarray(k)], epoch, period_ns,
                               eval_delay_ns=0, fsm_timeout_ns=10 ** 8,
                               beacon_at=lambda k: m.beacon_lab_at(np.asarray(k) * 1e-9
                                                                   * period_ns))
    pat = m.config.make_pattern()
    ff = FsmFeedForward(chain, pat)
    target, i = IDENTITY, 0
    in_fov = np.zeros(t.size, bool)
    for k, tk in enumerate(t):
        if i < m.n_trials and tk >= m.switch_s[i] - 1e-9:
            target, ff.t_start_s = m.start_attitudes[i], m.window_start_s[i]
            i += 1
        cmd = ff.step(tk, q_all[k], target)
        stream.apply_dac(epoch + k * period_ns + 1000, cmd.dac)
        for kk, _, r, _ in stream.poll(epoch + k * period_ns):
            in_fov[kk] = r.in_fov
    k_ws = np.rint(m.window_start_s * m.rate_hz).astype(int)
    live = trial_times(in_fov, k_ws, int(round(m.window_s * m.rate_hz)) + 1, m.rate_hz,
                       m.config.detect_samples)
    _, details = acq.run_acquisition(replace(m.config, knowledge='ideal', qpd_noise=0.0))
    off = details.time_s[True]
    hit = off <= m.window_s
    assert hit.sum() >= 4                       # the comparison has acquisitions in it
    assert np.array_equal(live <= m.window_s, hit)
    d = live[hit] - off[hit]
    assert np.all((d >= -1e-9) & (d <= 0.010 + 1e-9)), d


def test_trial_beacons_sit_at_the_monte_carlo_offset_from_the_plants_boresight():
    """On the ideal plant the optical head's trial beacons are the scenario's; on the as-built
    plant (mounting off by ~0.2 deg) each sits at the Monte-Carlo's offset from the plant's own
    rest line of sight, so a trial asks the same search of the commander."""
    from lct_ff.sim import plant as P
    from lct_ff.sim.optical_head import trial_beacon_at
    m = AcquisitionTrials(n_trials=6, seed=0)
    period = 1.0 / m.rate_hz
    k = np.rint(np.asarray(m.switch_s) / period).astype(int) + 1
    ideal = OpticalHeadConfig()
    np.testing.assert_allclose(trial_beacon_at(ideal, m, period)(k),
                               m.beacon_lab_at(k * period), rtol=0, atol=1e-12)
    drawn = OpticalHeadConfig(plant=P.load_plant().draw())
    b = trial_beacon_at(drawn, m, period)(k)
    rest = P.mech_from_codes(drawn.plant, np.array(drawn.plant.rest_codes))
    off = P.spot_offset(drawn.plant, m.start_attitudes, np.broadcast_to(rest, (6, 2)), b)
    np.testing.assert_allclose(off, m.beacon_fsm_rad, rtol=0, atol=1e-12)
    # the scenario's own (nominal-frame) beacons would be off by the misalignment
    off_nom = P.spot_offset(drawn.plant, m.start_attitudes, np.broadcast_to(rest, (6, 2)),
                            m.beacon_lab_at(k * period))
    assert np.abs(off_nom - m.beacon_fsm_rad).max() > 1e-3
    before = trial_beacon_at(drawn, m, period)(np.array([0]))
    np.testing.assert_allclose(before[0], drawn.beacon_lab, rtol=0, atol=0)
