"""PAT state machine, tracking loop and QPD read-out (lct_ff.core.pat, core.qpd, sim.qpd)."""
import math

import numpy as np
import pytest

from lct_ff.core.pat import (
    PatMachine,
    PatSettings,
    PatState,
    QpdSample,
    TrackingController,
    TrackingLoopSettings,
    check_loop,
    design_pi,
    loop_margins,
    pi_filter_batch,
)
from lct_ff.core.qpd import normalised_differences, offset_from_differences
from lct_ff.errors import LctFfError
from lct_ff.sim.qpd import quadrant_signals

T = 0.005
MDEG = math.radians(1e-3)


def _settings(**kw):
    base = dict(acquire_threshold=0.3, loss_threshold=0.15, detect_samples=2,
                track_confirm_s=0.02, lost_after_s=0.02, lost_hold_s=0.01, stale_after_s=0.05,
                fou_half_angle_rad=math.radians(0.1), pattern_pitch_rad=math.radians(0.031),
                reacq_fou_rad=math.radians(0.05), reacq_search_s=1.0)
    base.update(kw)
    return PatSettings(**base)


def _machine(st=None):
    """A machine whose first command has reached the mirror by t = 0 (made a loop delay
    earlier), so a detection can come from the first reading."""
    st = st or _settings()
    return PatMachine(st, t0_s=-st.loop.loop_delay_s)


def _run(machine, sums, t0=0.0, offset=(0.0, 0.0)):
    """Feed readings with these sums every 5 ms; returns the states after each."""
    out = []
    for i, s in enumerate(sums):
        t = t0 + i * T
        smp = None if s is None else QpdSample(t, s, offset)
        out.append(machine.step(t, smp).state)
    return out


# ------------------------------------------------------------------------- transitions
S, A, TR, L = PatState.SEARCH, PatState.ACQUIRED, PatState.TRACK, PatState.LOST


@pytest.mark.parametrize('sums, expect_last, why', [
    ([0.0, 0.0, 0.0], S, 'dark: keeps searching'),
    ([0.31, 0.0, 0.31], S, 'one reading above is not a detection (detect_samples 2)'),
    ([0.29, 0.29, 0.29], S, 'just below the acquisition threshold'),
    ([0.31, 0.31], A, 'two consecutive readings at the threshold: acquired'),
    ([0.31, 0.31, 0.2, 0.2, 0.2, 0.2, 0.2], TR, 'between the thresholds (hysteresis): track'),
    ([0.31, 0.31, 0.1], S, 'acquired then below the loss threshold: a false detection'),
    ([0.31, 0.31] + [0.5] * 5 + [0.1] * 3, TR, 'below the loss threshold for 10 ms < 20 ms'),
    ([0.31, 0.31] + [0.5] * 5 + [0.1] * 5, L, 'below for 20 ms: lost'),
    ([0.31, 0.31] + [0.5] * 5 + [0.1] * 3 + [0.2] + [0.1] * 3, TR,
     'a reading between the thresholds restarts the loss timer'),
    ([0.31, 0.31] + [0.5] * 5 + [0.1] * 5 + [0.0] * 3, S, 'lost, held 10 ms, searches again'),
])
def test_transitions(sums, expect_last, why):
    m = _machine()
    assert _run(m, sums)[-1] == expect_last, why


def test_a_new_search_does_not_detect_on_readings_of_the_pointing_before_it():
    """A reading shows the mirror as commanded a loop delay earlier: light in the readings
    stamped before the machine's first command can have reached the mirror comes from a
    pointing commanded before this search (the last trial's hold) and is no detection."""
    st = _settings()
    m = PatMachine(st, t0_s=0.0)
    k_own = math.ceil(st.loop.loop_delay_s / T - 1e-9)     # first reading of its own pointing
    assert k_own >= 2                                      # the case is exercised
    states = _run(m, [0.9] * (k_own + st.detect_samples))
    assert states[:k_own + st.detect_samples - 1] == [S] * (k_own + st.detect_samples - 1)
    assert states[-1] == A and m.n_acquisitions == 1


def test_a_restarted_search_keeps_the_counts_but_not_the_old_link():
    old = _machine()
    _run(old, [0.31, 0.31] + [0.6] * 40, offset=(20e-6, -10e-6))
    _run(old, [0.0] * 10, t0=42 * T)
    assert old.state == S and old.reacq and old.n_losses == 1
    st = _settings()
    new = PatMachine(st, t0_s=1.0 - st.loop.loop_delay_s)
    new.carry_counts(old)
    assert (new.n_acquisitions, new.n_losses, new.n_stale) == (1, 1, 0)
    # a false detection in the new search: the full pattern from the FOU centre again, not
    # the old link's re-acquisition spiral around a direction this search never tracked
    assert _run(new, [0.31, 0.31, 0.1], t0=1.0) == [S, A, S]
    assert not new.reacq
    np.testing.assert_array_equal(new.centre, [0.0, 0.0])
    assert (new.n_acquisitions, new.n_losses) == (2, 1)


def test_full_cycle_and_reacquisition_from_the_last_direction():
    m = _machine()
    e = (20e-6, -10e-6)
    seq = [0.31, 0.31] + [0.6] * 40
    _run(m, seq, offset=e)
    assert m.state == TR
    tracked = m.last_tracked.copy()
    assert np.all(np.abs(tracked) > 0)          # the loop integrated the offset
    t = len(seq) * T
    _run(m, [0.0] * 10, t0=t)
    assert m.state == S and m.reacq
    np.testing.assert_allclose(m.centre, tracked)
    # the search restarts at the centre of the smaller spiral: the last tracked direction
    np.testing.assert_allclose(m.offset_at(m.search_start_s), tracked, atol=1e-12)
    # smaller area first: within reacq_fou (+ half a pitch) of the centre for reacq_search_s
    ts = m.search_start_s + np.linspace(0, 0.99, 200)
    r = [np.hypot(*(m.offset_at(x) - tracked)) for x in ts]
    assert max(r) <= m.s.reacq_fou_rad + 0.5 * m.s.pattern_pitch_rad + 1e-12
    assert max(r) > 0.9 * m.s.reacq_fou_rad
    # then the full pattern (reaches beyond the small area)
    ts = m.search_start_s + 1.0 + np.linspace(0, m.full.period_s * 0.99, 400)
    assert max(np.hypot(*(m.offset_at(x) - tracked)) for x in ts) > 1.5 * m.s.reacq_fou_rad
    # re-acquired: a new detection, counted
    _run(m, [0.4, 0.4], t0=ts[-1] + T)
    assert m.state == A and m.n_acquisitions == 2 and m.n_losses == 1
    labels = [(a, b) for _, a, b, _ in m.transitions]
    assert labels == [('search', 'acquired'), ('acquired', 'track'), ('track', 'lost'),
                      ('lost', 'search'), ('search', 'acquired')]


def test_search_offsets_batch_is_the_per_reading_search():
    """The batch form an offline loop predicts a search with: the first search (the full
    pattern from the FOU centre) and a re-acquisition (the smaller spiral around the last
    tracked direction for reacq_search_s, then the full pattern), times before the start
    holding the start, each element as its own reading's offset."""
    m = _machine()
    ts = np.linspace(-0.05, 2.5, 311)
    first = m.full.offset_rad(np.maximum(ts - m.search_start_s, 0.0))
    np.testing.assert_array_equal(m.search_offsets(ts), first)
    _run(m, [0.31, 0.31] + [0.6] * 40, offset=(20e-6, -10e-6))
    _run(m, [0.0] * 10, t0=42 * T)
    assert m.state == S and m.reacq
    t0 = m.search_start_s
    ts = t0 + np.linspace(-0.05, m.s.reacq_search_s + m.full.period_s, 517)
    tau = np.maximum(ts - t0, 0.0)
    small = tau < m.s.reacq_search_s
    want = np.where(small[:, None], m.small.offset_rad(tau),
                    m.full.offset_rad(np.maximum(tau - m.s.reacq_search_s, 0.0))) + m.centre
    assert 0 < small.sum() < ts.size
    np.testing.assert_allclose(m.search_offsets(ts), want, rtol=0, atol=1e-18)
    for x, w in zip(ts[::37], want[::37]):
        np.testing.assert_allclose(m.offset_at(x), w, rtol=0, atol=1e-18)


def test_handover_starts_the_loop_where_the_beam_pointed_plus_the_offset():
    st = _settings()
    m = _machine(st)
    k = 0
    while True:                                  # search for a while, then detect
        t = k * T
        if k < 100:
            m.step(t, QpdSample(t, 0.0, (0.0, 0.0)))
        else:
            m.step(t, QpdSample(t, 0.5, (5e-6, 0.0)))
            if m.state == A:
                break
        k += 1
    seen = m._applied_at(t - st.loop.loop_delay_s)
    assert np.all(np.isfinite(seen)) and np.hypot(*seen) > 0   # a point of the pattern
    # the integrator starts at the direction applied one loop delay earlier plus the offset
    np.testing.assert_allclose(m.controller.x, seen + np.array([5e-6, 0.0]), atol=1e-15)
    # and the loop runs from there on the next reading
    m.step(t + T, QpdSample(t + T, 0.5, (5e-6, 0.0)))
    lp = st.loop
    np.testing.assert_allclose(
        m.controller.u, seen + [5e-6 * (1 + lp.ki_per_s * lp.period_s + lp.kp), 0.0],
        atol=1e-15)


def test_stale_stream_goes_lost_and_holds_without_integrating():
    m = _machine()
    _run(m, [0.31, 0.31] + [0.6] * 20, offset=(30e-6, 0.0))
    assert m.state == TR
    u = m.controller.hold().copy()
    n_upd = m.controller.n_updates
    t_last = 21 * T
    # the stream stops: the timer check sees no reading
    assert m.check_stale(t_last + 0.04) is None and m.state == TR
    ev = m.check_stale(t_last + 0.06)
    assert m.state == L and m.stale and 'stale' in ev
    assert m.n_losses == 1 and m.n_stale == 1
    # invalid readings (the sensor flags them) change nothing either
    for i in range(50):
        out = m.step(t_last + 0.06 + i * T, QpdSample(0, 0.9, (1e-3, 1e-3), valid=False))
        assert out.state == L
        np.testing.assert_array_equal(out.offset_rad, u)
    assert m.controller.n_updates == n_upd
    # a stale stream while lost does not restart the search
    assert m.check_stale(t_last + 1.0) is None and m.state == L
    # readings again: hold lost_hold_s, then search from the last tracked direction
    t = t_last + 2.0
    assert m.step(t, QpdSample(t, 0.0, (0, 0))).state == L
    assert m.step(t + 0.02, QpdSample(t + 0.02, 0.0, (0, 0))).state == S


def test_saturated_tracking_command_is_clipped_and_counted():
    lp = TrackingLoopSettings(offset_limit_rad=1e-4)
    c = TrackingController(lp)
    for _ in range(200):
        u = c.update((5e-5, -1e-6))
    assert u[0] == pytest.approx(1e-4) and abs(u[1]) < 1e-4
    assert c.n_saturated > 0 and c.last_saturated
    # anti-windup: the x integrator stopped at the limit, so the output comes off the
    # limit as soon as the error reverses
    u = c.update((-5e-5, 0.0))
    assert u[0] < 1e-4


def test_batch_controller_equals_per_sample():
    lp = TrackingLoopSettings()
    e = np.random.default_rng(3).normal(0, 1e-5, (500, 2))
    c = TrackingController(lp)
    c.reset((1e-5, -2e-5))
    per = np.array([c.update(x) for x in e])
    np.testing.assert_allclose(pi_filter_batch(lp, e, (1e-5, -2e-5)), per, rtol=0,
                               atol=1e-18)


# ------------------------------------------------------------------------- bad settings
@pytest.mark.parametrize('kw, match', [
    (dict(acquire_threshold=0.2, loss_threshold=0.3), 'thresholds out of order'),
    (dict(acquire_threshold=0.3, loss_threshold=0.3), 'thresholds out of order'),
    (dict(acquire_threshold=1.2), 'thresholds out of order'),
    (dict(loss_threshold=0.0), 'thresholds out of order'),
    (dict(detect_samples=0), 'detect_samples'),
    (dict(lost_after_s=-1.0), 'lost_after_s'),
    (dict(stale_after_s=0.0), 'stale_after_s'),
    (dict(reacq_fou_rad=math.radians(0.01)), 'reacq_fou_rad'),
    (dict(pattern='zigzag'), 'pattern'),
])
def test_bad_pat_settings(kw, match):
    with pytest.raises(LctFfError, match=match):
        _settings(**kw)


@pytest.mark.parametrize('kw, match', [
    (dict(kp=0.0), 'kp'), (dict(kp=-0.1), 'kp'), (dict(ki_per_s=0.0), 'ki_per_s'),
    (dict(ki_per_s=math.nan), 'ki_per_s'), (dict(mirror_bandwidth_hz=0.0), 'mirror_bandwidth'),
    (dict(loop_delay_s=-0.01), 'loop_delay_s'),
])
def test_bad_loop_settings(kw, match):
    with pytest.raises(LctFfError, match=match):
        TrackingLoopSettings(**kw)


@pytest.mark.parametrize('kw, match', [
    # an integrator far beyond what the 15 ms loop delay allows
    (dict(ki_per_s=400.0), 'unstable for the mirror'),
    # a slow, lightly damped mirror under a fast loop
    (dict(mirror_bandwidth_hz=3.0, mirror_damping=0.1, ki_per_s=60.0), 'unstable'),
    # stable (poles within 0.94) but with 23 deg of phase margin
    (dict(ki_per_s=70.0, kp=0.1, min_phase_margin_deg=45.0), 'phase margin'),
    # 34 deg of phase margin, 3.7 dB of gain margin
    (dict(ki_per_s=60.0, kp=0.1, min_phase_margin_deg=30.0), 'gain margin'),
])
def test_controller_refused_for_the_mirror(kw, match):
    with pytest.raises(LctFfError, match=match):
        check_loop(TrackingLoopSettings(**kw))
    with pytest.raises(LctFfError, match=match):
        _settings(loop=TrackingLoopSettings(**kw))


def test_margins_of_a_known_loop():
    """Pure integrator, negligible mirror lag: crossover at ki, phase margin 90° − ω_c·delay."""
    lp = TrackingLoopSettings(kp=1e-6, ki_per_s=10.0, rate_hz=2000.0,
                              mirror_bandwidth_hz=5e4, loop_delay_s=0.01)
    m = loop_margins(lp)
    assert m.stable
    assert m.crossover_hz == pytest.approx(10.0 / (2 * math.pi), rel=0.02)
    # delay: 20 samples + the ZOH's half sample (0.25 ms) + the mirror (~6 us)
    pm = 90.0 - math.degrees(10.0 * (0.01 + 0.00025))
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.3)


def test_design_meets_its_margins_and_is_faster_with_less_delay():
    s1, m1 = design_pi(200.0, 100.0, 0.7, 0.015)
    s2, m2 = design_pi(200.0, 100.0, 0.7, 0.05)
    for s, m in ((s1, m1), (s2, m2)):
        assert m.stable and m.phase_margin_deg >= 50.0 and m.gain_margin_db >= 6.0
        check_loop(s)
    assert m1.crossover_hz > 2.0 * m2.crossover_hz


# ------------------------------------------------------------------------- QPD
def test_qpd_round_trip_and_noise():
    sigma = 0.4 * math.radians(0.025)
    off = np.random.default_rng(1).uniform(-2 * sigma, 2 * sigma, (1000, 2))
    q = quadrant_signals(off, np.full(1000, 0.8), sigma)
    d, s = normalised_differences(q)
    np.testing.assert_allclose(s, 0.8, rtol=1e-12)
    np.testing.assert_allclose(offset_from_differences(d, sigma), off, rtol=0, atol=1e-15)
    # noise: the sum carries qpd_noise; near the centre the offset noise is the linearised
    # √2σ·(√π/2)·σ_d with σ_d = qpd_noise / power (the four quadrant noises of qpd_noise/2)
    n = 20000
    rng = np.random.default_rng(2)
    q = quadrant_signals(np.zeros((n, 2)), np.full(n, 1.0), sigma, 0.02, rng)
    d, s = normalised_differences(q)
    assert np.std(s) == pytest.approx(0.02, rel=0.03)
    est = offset_from_differences(d, sigma)
    assert np.std(est[:, 0]) == pytest.approx(math.sqrt(math.pi / 2) * sigma * 0.02, rel=0.03)
    # a calibrated width 10 % wrong is a 10 % gain error near the centre
    small = np.array([[1e-6, -2e-6]])
    d, _ = normalised_differences(quadrant_signals(small, [1.0], sigma))
    np.testing.assert_allclose(offset_from_differences(d, 1.1 * sigma), 1.1 * small, rtol=1e-6)
    # no light: NaN offsets, never a number made up
    d, s = normalised_differences(np.zeros((1, 4)))
    assert s[0] == 0 and np.all(np.isnan(d))


def test_default_loop_is_the_design_for_the_default_mirror():
    d = TrackingLoopSettings()
    s, m = design_pi(d.rate_hz, d.mirror_bandwidth_hz, d.mirror_damping, d.loop_delay_s)
    assert s.kp == d.kp and s.ki_per_s == pytest.approx(d.ki_per_s, rel=0.05)
    md = check_loop(d)
    assert md.phase_margin_deg >= 50.0 and md.gain_margin_db >= 6.0


def test_jump_filter_leaves_out_knowledge_steps_only_while_engaged():
    from lct_ff.core.pat import JumpFilterSettings, KnowledgeJumpFilter
    t = np.arange(0, 5.0, 0.005)
    ramp = np.stack([1e-4 * t, -5e-5 * t], -1)             # body motion: 20 µrad/s
    steps = np.zeros_like(ramp)
    for k, t_jump in enumerate((1.0, 2.0, 3.0, 4.0)):
        steps[t >= t_jump] += np.array([3e-4, -2e-4]) * (-1) ** k
    err = ramp + steps
    f = KnowledgeJumpFilter(JumpFilterSettings(jump_rad=1e-4, leak_s=1e6, lowpass_s=0.0))
    out = np.array([f.filter(x, e, True) for x, e in zip(t, err)])
    assert f.n_jumps == 4
    # the motion goes through, the steps do not (no leak here): the output is the ramp, less
    # the one sample of motion inside each step
    n_before = np.searchsorted([1.0, 2.0, 3.0, 4.0], t + 1e-9, side='right')[:, None]
    np.testing.assert_allclose(out, ramp - n_before * np.array([1e-4, -5e-5]) * 0.005,
                               atol=1e-9)       # the 1e6 s leak: < 1e-9 over 5 s
    # not engaged: the absolute error, untouched
    g = KnowledgeJumpFilter()
    out = np.array([g.filter(x, e, False) for x, e in zip(t, err)])
    np.testing.assert_array_equal(out, err)
    assert g.n_jumps == 0
    # the leak: an absorbed step decays with leak_s (to e^-1 after leak_s)
    h = KnowledgeJumpFilter(JumpFilterSettings(jump_rad=1e-4, leak_s=2.0, lowpass_s=0.0))
    h.filter(0.0, np.zeros(2), True)
    h.filter(0.005, np.array([1e-3, 0.0]), True)
    got = h.filter(2.005, np.array([1e-3, 0.0]), False)
    assert got[0] == pytest.approx(1e-3 - 1e-3 * math.exp(-1.0), rel=1e-9)


def test_jump_filter_low_passes_the_compensation_only_while_engaged():
    from lct_ff.core.pat import JumpFilterSettings, KnowledgeJumpFilter
    tau, dt = 0.03, 0.005
    f = KnowledgeJumpFilter(JumpFilterSettings(jump_rad=1e-4, leak_s=1e6, lowpass_s=tau))
    # engaged: a 50 µrad change (motion, below jump_rad) reaches the output as a first-order
    # response, 1 - e^-1 of it after tau, exact at the sample times
    f.filter(0.0, np.zeros(2), True)
    out = [f.filter(k * dt, np.array([5e-5, 0.0]), True)[0] for k in range(1, 13)]
    want = 5e-5 * (1.0 - np.exp(-np.arange(1, 13) * dt / tau))
    np.testing.assert_allclose(out, want, rtol=1e-12)
    # disengaged: the absolute compensation at once (the search needs it unsmoothed)
    np.testing.assert_array_equal(f.filter(13 * dt, np.array([2e-5, 1e-5]), False),
                                  [2e-5, 1e-5])
    # a target step while engaged: commanded at once, not smoothed
    f.filter(14 * dt, np.array([2e-5, 1e-5]), True)
    f.new_target([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], step=True)
    np.testing.assert_array_equal(f.filter(15 * dt, np.array([1e-3, 0.0]), True), [1e-3, 0.0])
    # a noise above the loop's crossover is cut: white noise's RMS falls by about
    # sqrt(a / (2 - a)), a = 1 - e^(-dt/tau) (the first-order filter's noise gain)
    rng = np.random.default_rng(5)
    g = KnowledgeJumpFilter(JumpFilterSettings(jump_rad=1.0, leak_s=1e6, lowpass_s=tau))
    x = rng.normal(0.0, 1e-5, (20000, 2))
    y = np.array([g.filter(k * dt, v, True) for k, v in enumerate(x)])
    a = 1.0 - math.exp(-dt / tau)
    assert np.std(y[100:]) / np.std(x) == pytest.approx(math.sqrt(a / (2 - a)), rel=0.03)


@pytest.mark.parametrize('step, angle_rad, rebased', [
    (True, 0.0, True),             # a target set by hand: commanded, whatever its size
    (False, 2e-4, True),           # a topic target that jumped by more than jump_rad
    (False, 5e-5, False),          # a smoothly moving topic target: still compared
])
def test_jump_filter_commands_a_target_step(step, angle_rad, rebased):
    from lct_ff.core.pat import JumpFilterSettings, KnowledgeJumpFilter
    from lct_ff.core.quaternion import quat_from_rotvec
    f = KnowledgeJumpFilter(JumpFilterSettings(jump_rad=1e-4, leak_s=1e6, lowpass_s=0.0))
    f.filter(0.0, np.zeros(2), True)
    q0, q1 = np.array([0.0, 0.0, 0.0, 1.0]), quat_from_rotvec([0.0, angle_rad, 0.0])
    assert f.new_target(q0, q1, step) is rebased
    # the error steps by 1 mrad with the new target while the loop is engaged
    out = f.filter(0.005, np.array([1e-3, 0.0]), True)
    if rebased:                    # the target's step reaches the mirror
        np.testing.assert_array_equal(out, [1e-3, 0.0])
        assert f.n_jumps == 0
    else:                          # a step the target did not make: knowledge, left out
        np.testing.assert_allclose(out, [0.0, 0.0], atol=1e-12)
        assert f.n_jumps == 1


@pytest.mark.parametrize('kw, match', [(dict(jump_rad=0.0), 'jump_rad'),
                                       (dict(leak_s=-1.0), 'leak_s'),
                                       (dict(lowpass_s=-0.01), 'lowpass_s'),
                                       (dict(lowpass_s=float('nan')), 'lowpass_s')])
def test_bad_jump_filter_settings(kw, match):
    from lct_ff.core.pat import JumpFilterSettings
    with pytest.raises(LctFfError, match=match):
        JumpFilterSettings(**kw)


def test_feed_forward_takes_the_offset_and_the_error_filter():
    from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
    from lct_ff.core.quaternion import quat_from_rotvec
    q = quat_from_rotvec(np.array([0.0, 2e-3, -1e-3]))
    a = FsmFeedForward(FsmChainConfig()).step(0.0, q, [0, 0, 0, 1.0])
    b = FsmFeedForward(FsmChainConfig()).step(0.0, q, [0, 0, 0, 1.0], offset_rad=(1e-4, 0.0))
    c = FsmFeedForward(FsmChainConfig()).step(0.0, q, [0, 0, 0, 1.0], offset_rad=(1e-4, 0.0),
                                              error_filter=lambda e: np.zeros(2))
    np.testing.assert_allclose(b.theta_optical_requested_rad,
                               a.theta_optical_requested_rad + [1e-4, 0.0], atol=1e-15)
    # the filter changes what is compensated, not the reported error
    np.testing.assert_allclose(c.theta_optical_requested_rad, [1e-4, 0.0], atol=1e-15)
    np.testing.assert_array_equal(c.theta_error_rad, a.theta_error_rad)
    # a NaN offset counts as zero, a NaN filter output as no filter
    d = FsmFeedForward(FsmChainConfig()).step(0.0, q, [0, 0, 0, 1.0], offset_rad=(np.nan, 0),
                                              error_filter=lambda e: e * np.nan)
    np.testing.assert_array_equal(d.theta_optical_requested_rad, a.theta_optical_requested_rad)
