"""Clock steps on an input: the stamp gate confirms a step after ``step_samples`` steady
samples on the new time line, measures it, and maps the stamps back onto the node's time
line (exact on a regular source), for steps of +-0.5 s, +-5 s and +-1 h on a 200 Hz gyro and a
1 Hz ADCS; stray stamps and bursts of old samples are no step."""
from __future__ import annotations

import numpy as np
import pytest

from lct_ff.ros.dense_steps import DENSE_WINDOW_S
from lct_ff.ros.gates import CLOCK_STEP_SAMPLES, StampGate

S = 1_000_000_000


def _gate_pair():
    """``(clock, gate, peer)``: two gates of one node's inputs (one group: a step is told
    from a lagging node by the other input), both reading ``clock[0]`` as the node's clock."""
    clock = [0]
    group: list = []
    return (clock, StampGate(lambda: clock[0], int(0.1 * S), group),
            StampGate(lambda: clock[0], int(0.1 * S), group))


def _run(period_ns: int, step_ns: int, n_before: int = 40, n_after: int = 40, seed: int = 0,
         jitter_ns: int = 2_000_000):
    """Feed a gate a source on a regular grid whose clock steps by ``step_ns`` after
    ``n_before`` samples; each sample arrives 0.2-``jitter`` ms after its true time."""
    rng = np.random.default_rng(seed)
    t0 = 1_800_000_000 * S
    # the node's other input, on the true clock (the gyro beside the ADCS)
    clock, gate, peer = _gate_pair()
    out = []
    for k in range(n_before + n_after):
        true = t0 + k * period_ns
        clock[0] = true + 100_000 + int(rng.uniform(0, jitter_ns))
        assert peer.check(true - 1_000_000 + k) is None
        clock[0] = true + 200_000 + int(rng.uniform(0, jitter_ns))
        stamp = true + (step_ns if k >= n_before else 0)
        out.append((k, true, gate.check(stamp), gate.mapped_ns))
    return gate, out


@pytest.mark.parametrize('period_ns', [5_000_000, S], ids=['gyro 200 Hz', 'ADCS 1 Hz'])
@pytest.mark.parametrize('step_s', [0.5, -0.5, 5.0, -5.0, 3600.0, -3600.0])
def test_step_is_confirmed_measured_and_mapped_exactly(period_ns, step_s):
    step = int(step_s * S)
    dense = period_ns < S
    n_before = 40
    gate, out = _run(period_ns, step, n_after=200 if dense else 40)
    reasons = [r for _, _, r, _ in out]
    assert all(r is None for r in reasons[:n_before])
    # refused until the new line confirms, that sample accepted: on the sparse ADCS the
    # step_samples-th sample (a step back shorter than its period keeps the stamps
    # increasing: they look late, are taken as late samples, and the third confirms the
    # step all the same); on the dense gyro the first once the line has run DENSE_WINDOW_S
    # (100 periods; +-1 for the arrival jitter), a step back's line held as 'step_pending'
    # once its stamps pass the old line's last one
    confirm = reasons.index('step') - n_before
    if dense:
        assert DENSE_WINDOW_S * S / period_ns <= confirm <= DENSE_WINDOW_S * S / period_ns + 1
        refused = {'future'} if step > 0 else {'backwards', 'step_pending'}
        assert set(reasons[n_before:n_before + confirm]) <= refused
    else:
        assert confirm == CLOCK_STEP_SAMPLES - 1
        refused = ('future' if step > 0 else None if -step < period_ns else 'backwards')
        assert reasons[n_before:n_before + confirm] == [refused] * confirm
    assert all(r is None for r in reasons[n_before + confirm + 1:])
    # measured exactly (the ADCS snapped to its grid, the gyro from its grid), and every
    # later stamp mapped onto the true sample time
    assert gate.steps == 1 and gate.last_step_ns == step and gate.step_ns == step
    assert gate.last_step_lost == 0
    for k, true, _r, mapped in out[n_before + confirm:]:
        assert mapped == true, (k, mapped - true)


def _bursty(step_ns: int, seed: int, stalls: bool, n_before: int = 1000,
            n_after: int = 1000, lost: int = 0, p: int = 5_000_000):
    """A 200 Hz stream through a loaded host: the node wakes every 3-8 ms (``stalls``: one
    wake in ten after a 50-300 ms stall; else every 20-150 ms) and takes every sample
    stamped before its wake minus the chain's lag (50-300 ms: a random walk), 50 us apart,
    so samples come in lagged bursts before and after the step; the 1 Hz ADCS beside it on
    the true clock. ``lost`` samples right after the step never arrive."""
    rng = np.random.default_rng(seed)
    t0 = 1_800_000_000 * S
    clock, gate, peer = _gate_pair()
    n = n_before + n_after
    wake, k, adcs, lag = t0, 0, 0, 0.1
    out = []
    while k < n:
        if stalls:
            wake += int((rng.uniform(0.05, 0.3) if rng.uniform() < 0.1
                         else rng.uniform(0.003, 0.008)) * S)
        else:
            wake += int(rng.uniform(0.02, 0.15) * S)
        lag = min(0.3, max(0.05, lag + rng.normal(0.0, 0.01)))
        i = 0
        while k < n and t0 + k * p <= wake - int(lag * S):
            true = t0 + k * p
            clock[0] = wake + i * 50_000
            i += 1
            while t0 + adcs * S + 995_000_000 <= true:
                peer.check(t0 + adcs * S + 995_000_000)
                adcs += 1
            if not n_before <= k < n_before + lost:
                stamp = true + (step_ns if k >= n_before else 0)
                out.append((k, true, clock[0], gate.check(stamp), gate.mapped_ns))
            k += 1
    return gate, out


@pytest.mark.parametrize('stalls', [True, False], ids=['paced with stalls', 'all bursts'])
@pytest.mark.parametrize('step_s', [0.5, -0.5, 5.0, -5.0, 3600.0, -3600.0])
def test_dense_step_through_lagged_bursts_is_exact(step_s, stalls):
    """The gyro's step on a loaded host (samples in bursts 50-300 ms late, before and after
    the step): measured exactly from the stamps' own grid, confirmed within a window of
    arrivals, every later stamp mapped onto its true time, none accepted unmapped. (The
    offset-based measure snapped to the 5 ms grid was off by whole tens of ms here, and a
    step back passed, unmapped, once its stamps overtook the last accepted one.)"""
    step = int(step_s * S)
    for seed in range(3):
        gate, out = _bursty(step, seed, stalls)
        assert gate.steps == 1 and gate.step_ns == step and gate.last_step_lost == 0, seed
        after = [(k, true, at, r, m) for k, true, at, r, m in out if k >= 1000]
        confirm = next(i for i, o in enumerate(after) if o[3] == 'step')
        # confirmed once the new line ran DENSE_WINDOW_S of arrivals, within the next burst
        assert DENSE_WINDOW_S * S <= after[confirm][2] - after[0][2] <= \
            (DENSE_WINDOW_S + 0.31) * S, seed
        assert all(r in ('future', 'backwards', 'step_pending') for *_, r, _ in after[:confirm])
        assert all(r is None for *_, r, _ in after[confirm + 1:]), seed
        assert all(m == true for _, true, _, _, m in after[confirm:]), seed
        assert all(m == true for _, true, _, r, m in out[:1000]) and gate.resyncs == 0


@pytest.mark.parametrize('stalls', [True, False], ids=['paced with stalls', 'all bursts'])
def test_lagged_bursts_without_a_step_are_no_step(stalls):
    for seed in range(3):
        gate, out = _bursty(0, seed, stalls)
        assert gate.steps == 0 and all(r is None for *_, r, _ in out), seed


@pytest.mark.parametrize('gap_s', [0.5, 1.0])
def test_a_gap_while_the_host_catches_up_is_no_step(gap_s):
    """Downstream of a gate that refused a step's samples (a gap of >= DENSE_WINDOW_S in the
    stream) on a host whose lag drops from 0.3 s to 0.02 s meanwhile: the stamps jump
    forward and arrive less delayed: lost samples, no step."""
    t0, p = 1_800_000_000 * S, 5_000_000
    clock = [0]
    gate = StampGate(lambda: clock[0], int(0.1 * S))
    gap = int(gap_s * S / p)
    for k in list(range(200)) + list(range(200 + gap, 600)):
        lag = 300_000_000 if k < 200 else 20_000_000
        clock[0] = t0 + k * p + lag
        assert gate.check(t0 + k * p) is None, k
    assert gate.steps == 0


def test_a_backlog_then_the_live_stream_is_no_step():
    """Ten samples 2.6 s late (a backlog after a stall), then the live ones: stamps and arrival
    offsets jump forward together, as for a step forward smaller than the lag; it is taken as
    the backlog it most likely is (taken for a step, it would map a correct stream by 2.6 s)."""
    t0, p = 1_800_000_000 * S, 5_000_000
    clock = [t0 + 2_600_000_000]
    gate = StampGate(lambda: clock[0], int(0.1 * S))
    for k in range(10):
        assert gate.check(t0 + k * p) is None
        clock[0] += 50_000
    for k in range(200):
        t = t0 + 2_600_000_000 + k * p
        clock[0] = t + 300_000
        assert gate.check(t) is None and gate.mapped_ns == t, k
    assert gate.steps == 0


def test_dense_step_with_samples_lost_across_it():
    """Samples lost right across the step (0.4 s of them, beyond the arrival jitter): the
    grid alone would take them for step; the arrival times count them (to their jitter),
    and the gate says so."""
    gate, out = _bursty(int(-5 * S), 0, True, lost=80)
    assert gate.steps == 1 and gate.last_step_lost > 0
    # good to the arrival jitter the stream showed (a lag of 50-300 ms)
    assert abs(gate.step_ns + 5 * S) <= 0.3 * S
    assert abs(gate.step_ns + 5 * S) == abs(gate.last_step_lost - 80) * 5_000_000


def test_step_and_back_again():
    """The clock corrected, then corrected back: two steps, the mapping back to zero."""
    t0, p = 1_800_000_000 * S, 5_000_000
    clock = [0]
    gate = StampGate(lambda: clock[0], int(0.1 * S))
    reasons, mapped = [], []
    for k in range(400):
        true = t0 + k * p
        clock[0] = true + 300_000
        off = -5 * S if 50 <= k < 250 else 0
        reasons.append(gate.check(true + off))
        mapped.append(gate.mapped_ns - true)
    assert reasons.count('step') == 2 and gate.step_ns == 0
    # each confirmed once the new line ran DENSE_WINDOW_S (100 samples), every accepted
    # stamp mapped onto its true time
    n = int(DENSE_WINDOW_S * S / p)
    assert [m for m, r in zip(mapped, reasons) if r in (None, 'step')] == [0] * (400 - 2 * n)


@pytest.mark.parametrize('case', ['one far-future stamp', 'a burst of old samples',
                                  'stray old stamps', 'one old stamp on the grid'])
def test_no_step_without_a_steady_new_line(case):
    t0, p = 1_800_000_000 * S, 5_000_000
    clock = [0]
    gate = StampGate(lambda: clock[0], int(0.1 * S))
    for k in range(50):
        clock[0] = t0 + k * p + 300_000
        assert gate.check(t0 + k * p) is None
    now = t0 + 50 * p + 300_000
    clock[0] = now
    if case == 'one far-future stamp':
        bad = [(2 ** 31 - 1) * S]
    elif case == 'a burst of old samples':
        # samples of 2 s ago, arriving together: their offsets from the clock differ by a
        # period each, nothing steady
        bad = [t0 + 50 * p - 2 * S + i * 50_000_000 for i in range(10)]
    elif case == 'stray old stamps':
        bad = [t0 - S * 7, t0 - S * 3, t0 - S * 11, t0 - S]
    else:
        # a repeated sample of 15 ms ago: the live stream that follows is on its grid, but
        # not its next sample (a new line of a step back would be)
        bad = [t0 + 47 * p]
    reasons = [gate.check(b) for b in bad]
    assert 'step' not in reasons and gate.steps == 0
    # and the live stream goes on as before
    clock[0] = t0 + 51 * p + 300_000
    assert gate.check(t0 + 51 * p) is None and gate.mapped_ns == t0 + 51 * p


def test_step_detection_off():
    t0, p = 1_800_000_000 * S, S
    clock = [0]
    gate = StampGate(lambda: clock[0], int(0.1 * S), step_samples=0)
    for k in range(20):
        clock[0] = t0 + k * p + 300_000
        r = gate.check(t0 + k * p - (5 * S if k >= 10 else 0))
        # refused until the shifted stamps pass the last one again (14: equal to it)
        assert r == (None if k < 10 or k >= 15 else 'duplicate' if k == 14 else 'backwards'), k
    assert gate.steps == 0


def test_a_lagging_node_is_no_clock_step():
    """A node that falls 5 s behind all its inputs (a stalled host) sees every stamp 5 s old:
    the same for both inputs, so no step, and every stamp accepted as it is."""
    t0, p = 1_800_000_000 * S, S
    clock, adcs, gyro = _gate_pair()
    for k in range(40):
        lag = 5 * S if k >= 20 else 0
        for j in range(0, 200, 20):
            t = t0 + k * p + j * 5_000_000
            clock[0] = t + 300_000 + lag
            assert gyro.check(t) is None
        clock[0] = t0 + k * p + 400_000 + lag + 995_000_000
        assert adcs.check(t0 + k * p + 995_000_000) is None, k
    assert adcs.steps == 0 and gyro.steps == 0


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_propagator_through_an_adcs_clock_step_back(tmp_path):
    """The issue's case on a real propagator process: the ADCS clock steps back 5 s and goes
    on. Before, the shifted updates passed the gate again 5 s later and reset the propagator
    to attitudes older than its gyro history. Now every published estimate equals the exact
    propagation (the gyro here is exact), the step is reported with its size, and the
    estimate resumes on the new time base."""
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import RosTestContext, propagator_probe

    from lct_ff.core.propagation import QuaternionPropagator
    from lct_ff.core.quaternion import quat_angle, quat_from_rotvec
    from lct_ff.ros import convert
    ros = RosTestContext('clock_step_probe')
    ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    dt = 5_000_000
    try:
        params = {'gyro_max_gap_s': 0.05}
        with propagator_probe(ros, tmp_path, params) as (out, pub_gyro, pub_adcs):
            import time
            # in real time (a step is told from a lagging node by the arrival times): sample k
            # is published at start + k dt, stamped 0.2 s before
            start = time.monotonic()
            t0 = (time.time_ns() // 1_000_000 - 200) * 1_000_000
            w = np.array([0.01, -0.02, 0.03])
            ref = QuaternionPropagator()
            ref.reset(0.0, quat_from_rotvec([0.1, 0.0, 0.0]))
            truth = {}
            for k in range(0, 2001):                    # 10 s at 200 Hz
                t = t0 + k * dt
                truth[t] = ref.propagate(k * dt * 1e-9, w) if k else ref.propagate(0.0, w)
            step = -5 * S
            for k in range(0, 2001):
                t = t0 + k * dt
                while time.monotonic() < start + k * dt * 1e-9:      # pacing the source
                    time.sleep(0.0005)
                if k % 200 == 0:                        # the ADCS, 1 Hz; its clock steps at 5 s
                    stamp = t + (step if k >= 1000 else 0)
                    pub_adcs.publish(convert.quaternion_stamped(stamp, truth[t], 'hexapod'))
                pub_gyro.publish(convert.vector3_stamped(t, w, 'lct_body'))
                if k % 20 == 0:
                    ros.spin(0.0)                      # the probe takes what arrived
            ros.wait(lambda: out and convert.stamp_to_ns(out[-1].header.stamp) == t0 + 2000 * dt,
                     20.0, 'the last attitude')
            d = ros.wait_diagnostics('attitude_propagator', lambda d: int(
                d['values'].get('events/adcs_clock_step', 0)) == 1)
            assert 'clock step of -5.000000 s' in d['values']['last_event']
            stamps = np.array([convert.stamp_to_ns(m.header.stamp) for m in out])
            est = convert.quaternion_batch(out)[1]
            err = quat_angle(est, np.array([truth[t] for t in stamps]))
            # every estimate published is the exact one (no reset to a 5 s old attitude)
            assert err.max() < 1e-9, np.degrees(err.max())
            # published through the step on the gyro (the stepped updates refused: older than
            # the gyro history, then backwards), re-initialised at the third stepped update (7 s),
            # which, mapped back onto the gyro's time line, starts the new arc at once: every
            # sample has its estimate
            assert np.array_equal(stamps, t0 + np.arange(2001) * dt)
            assert int(d['values']['resets']) >= 8
    finally:
        ros.close()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_mekf_keeps_its_bias_across_an_adcs_clock_step(tmp_path):
    """The MEKF propagator re-initialises on the new time base after an ADCS clock step of
    -5 s, but the gyro's bias (0.3 deg/s per axis here) did not change with the ADCS clock:
    it is carried, so the first arcs after the re-initialisation are as good as those before
    (restarted from a zero bias they would be off by 0.3 deg/s times the arc, ~0.5 deg,
    until the bias is learned again)."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import RosTestContext, propagator_probe

    from lct_ff.core.propagation import QuaternionPropagator
    from lct_ff.core.quaternion import quat_angle, quat_from_rotvec
    from lct_ff.ros import convert
    ros = RosTestContext('clock_step_mekf_probe')
    ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    dt = 5_000_000
    try:
        params = {'method': 'mekf', 'gyro_max_gap_s': 0.05}
        with propagator_probe(ros, tmp_path, params) as (out, pub_gyro, pub_adcs):
            start = time.monotonic()
            t0 = (time.time_ns() // 1_000_000 - 200) * 1_000_000
            w = np.array([0.01, -0.02, 0.03])
            bias = np.radians([0.3, 0.3, 0.3])
            ref = QuaternionPropagator()
            ref.reset(0.0, quat_from_rotvec([0.1, 0.0, 0.0]))
            n = 2601                                    # 13 s at 200 Hz; the step at 8 s
            truth = {t0 + k * dt: ref.propagate(k * dt * 1e-9, w) for k in range(n)}
            for k in range(n):
                t = t0 + k * dt
                while time.monotonic() < start + k * dt * 1e-9:
                    time.sleep(0.0005)
                if k % 200 == 0:
                    stamp = t + (-5 * S if k >= 1600 else 0)
                    pub_adcs.publish(convert.quaternion_stamped(stamp, truth[t], 'hexapod'))
                pub_gyro.publish(convert.vector3_stamped(t, w + bias, 'lct_body'))
                if k % 20 == 0:
                    ros.spin(0.0)
            last = t0 + (n - 1) * dt
            ros.wait(lambda: out and convert.stamp_to_ns(out[-1].header.stamp) == last,
                     20.0, 'the last attitude')
            d = ros.wait_diagnostics('attitude_propagator', lambda d: int(
                d['values'].get('events/adcs_clock_step', 0)) == 1)
            assert int(d['values']['mekf/bias_carried']) == 1
            stamps = np.array([convert.stamp_to_ns(m.header.stamp) for m in out])
            est = convert.quaternion_batch(out)[1]
            err = np.degrees(quat_angle(est, np.array([truth[t] for t in stamps])))
            # re-initialised at the third stepped update (10 s); the arcs before the step (from
            # 4 s: the bias learned) and those after the re-initialisation
            before = (stamps >= t0 + 4 * S) & (stamps < t0 + 8 * S)
            after = stamps > t0 + 10 * S
            assert before.sum() > 700 and after.sum() > 500
            assert err[before].max() < 0.03, err[before].max()
            assert err[after].max() < 0.03, err[after].max()
            b = np.array([float(x) for x in d['values']['mekf/bias_deg_s'].split()])
            np.testing.assert_allclose(b, np.degrees(bias), atol=0.01)
    finally:
        ros.close()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_propagator_does_not_bridge_a_long_gyro_gap(tmp_path):
    """Downstream of a gyro clock step the calibrator refuses ~0.5 s of samples while it
    confirms the step: a gap in /gyro/rate. Bridged with the last rate held, the estimate was
    off by half the angular acceleration times the gap squared (up to 0.25 deg on the bench);
    now a gap longer than gyro_max_bridge_s (0.2 s) ends the arc: nothing is published until
    the next ADCS update after it, and every estimate published is the exact propagation."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import RosTestContext, propagator_probe

    from lct_ff.core.propagation import QuaternionPropagator
    from lct_ff.core.quaternion import quat_angle, quat_from_rotvec
    from lct_ff.ros import convert
    ros = RosTestContext('gyro_gap_probe')
    ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    dt = 5_000_000
    try:
        params = {'gyro_max_gap_s': 0.05}
        with propagator_probe(ros, tmp_path, params) as (out, pub_gyro, pub_adcs):
            n, gap = 801, range(260, 360)          # 4 s at 200 Hz; 0.5 s of samples never sent
            # an angular acceleration of 0.02 rad/s^2 (held over the gap: 0.14 deg off)
            w = [np.array([0.01, -0.02, 0.03]) + 0.02 * k * dt * 1e-9 for k in range(n)]
            ref = QuaternionPropagator()
            ref.reset(0.0, quat_from_rotvec([0.1, 0.0, 0.0]))
            start = time.monotonic()
            t0 = (time.time_ns() // 1_000_000 - 200) * 1_000_000
            truth = {t0 + k * dt: ref.propagate(k * dt * 1e-9, w[k]) for k in range(n)}
            for k in range(n):
                t = t0 + k * dt
                while time.monotonic() < start + k * dt * 1e-9:      # pacing the source
                    time.sleep(0.0005)
                if k % 200 == 0:
                    pub_adcs.publish(convert.quaternion_stamped(t, truth[t], 'hexapod'))
                if k not in gap:
                    pub_gyro.publish(convert.vector3_stamped(t, w[k], 'lct_body'))
                if k % 20 == 0:
                    ros.spin(0.0)
            last = t0 + (n - 1) * dt
            ros.wait(lambda: out and convert.stamp_to_ns(out[-1].header.stamp) == last,
                     20.0, 'the last attitude')
            stamps = np.array([convert.stamp_to_ns(m.header.stamp) for m in out])
            est = convert.quaternion_batch(out)[1]
            err = quat_angle(est, np.array([truth[t] for t in stamps]))
            assert err.max() < 1e-9, np.degrees(err.max())
            # published up to the gap and again from the next update after it (2 s), not between
            assert np.array_equal(stamps, t0 + dt * np.r_[0:260, 400:n])
            d = ros.wait_diagnostics('attitude_propagator',
                                     lambda d: d['values'].get('gyro_gap_restarts') == '1')
            assert d['values']['gyro_gaps'] == '1'
    finally:
        ros.close()
