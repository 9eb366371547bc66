"""Restarts into a running graph: the propagator resumes from the publishers' histories, and a
restarted simulated gyro resumes from now.

A propagator started after its inputs (a crash, SIGKILL, restart) takes the latest ADCS update
and the gyro samples since it from the transient-local histories of their publishers (the
adcs_source's ``/adcs/attitude`` and the calibrator's ``/gyro/rate`` publish that way), so its
first live output does not wait for the next 1 Hz update, equals what an uninterrupted
propagator computes, and no estimate of a history sample is published.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext, write_params

from lct_ff.core.propagation import QuaternionPropagator
from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.ros import convert
from lct_ff.ros.qos import ADCS_QOS, HISTORY_STREAM_QOS, STREAM_QOS

T0 = 1_000_000_000_000          # synthetic stamps (1000 s), far from the wall clock
DT = 5_000_000                  # 200 Hz


def _rate(k: int) -> np.ndarray:
    # a rate that changes every sample: the held rate of the first step after the update
    # (the sample before it) matters, as does every replayed sample
    return np.array([0.01 + 1e-3 * k, -0.02 + 5e-4 * k, 0.03 - 2e-4 * k])


def _q(rotvec):
    return quat_from_rotvec(np.asarray(rotvec, float))


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('restart_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


def poll_every(fn, period_s):
    """``fn()`` at most every ``period_s`` (s of the monotonic clock); False in between."""
    now = time.monotonic()
    if now < poll_every.next:
        return False
    poll_every.next = now + period_s
    return fn()


poll_every.next = 0.0


def _diag(ros, name, cond, timeout_s=20.0):
    box = {}

    def ok():
        box['d'] = ros.diagnostics(name)
        return box['d'] is not None and cond(box['d']['values'])
    ros.wait(ok, timeout_s, f'propagator diagnostics ({box.get("d")})')
    return box['d']['values']


@pytest.mark.ros
@pytest.mark.parametrize('history_depth, resumes', [(STREAM_QOS.depth, True), (3, False)])
def test_propagator_started_into_a_running_graph_resumes_from_the_histories(
        ros, tmp_path, history_depth, resumes):
    """Samples 0..N-1 and the update at sample 5 were published before the node existed.

    With the full history it rebuilds its state from them and publishes one estimate per live
    sample after that, equal to the uninterrupted propagation (the update's reset replayed with
    the held rate of sample 4); with a history of 3 samples (it does not reach back to the
    update) it does not use it and publishes nothing until the next update, as a node without
    histories.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    topic_ns = f'/r{history_depth}'
    name = f'{topic_ns[1:]}/attitude_propagator'
    gyro_qos = HISTORY_STREAM_QOS if history_depth == STREAM_QOS.depth else QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=history_depth,
        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub_gyro = ros.publisher(Vector3Stamped, f'{topic_ns}/gyro/rate', gyro_qos)
    pub_adcs = ros.publisher(QuaternionStamped, f'{topic_ns}/adcs/attitude', ADCS_QOS)
    ref = QuaternionPropagator()

    def t_s(k):
        return k * DT * 1e-9

    n_hist, k_adcs = 60, 5
    q_adcs = _q([0.1, 0.2, -0.3])
    expected = {}
    for k in range(n_hist):
        pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, _rate(k), 'lct_body'))
        if k == k_adcs:
            pub_adcs.publish(convert.quaternion_stamped(T0 + k_adcs * DT, q_adcs, 'hexapod'))
        ref.propagate(t_s(k), _rate(k))
    ref.reset(t_s(k_adcs), q_adcs)          # what an uninterrupted node did at the update
    out = ros.received.setdefault(f'{topic_ns}/lct/attitude', [])
    ros.subscribe(QuaternionStamped, f'{topic_ns}/lct/attitude')
    params = write_params(tmp_path, {'attitude_propagator': {}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path,
                       ros_args=['-r', f'__ns:={topic_ns}'])
    try:
        ros.wait_matched(pub_gyro, 2, 30.0)          # its live and its history subscription
        ros.wait_matched(pub_adcs, 2, 30.0)
        n_live = 40

        def live(k):
            pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, _rate(k), 'lct_body'))
            expected[T0 + k * DT] = ref.propagate(t_s(k), _rate(k))
        # the first live sample: the node rebuilds its state from the histories once they
        # cover it (or, without a usable history, gives up 2 s later)
        live(n_hist)
        k = n_hist + 1
        if resumes:
            v = _diag(ros, name, lambda v: v.get('restart/state', '').startswith('resumed'))
            for k in range(n_hist + 1, n_hist + n_live):
                live(k)
            ros.wait(lambda: len(out) >= n_live - 1, 30.0, f'{n_live - 1} estimates ({len(out)})')
            stamps, q = convert.quaternion_batch(out)
            # one estimate per live sample after the rebuild (the one received before it is
            # not published), none for the history
            assert stamps.tolist() == sorted(expected)[1:]
            np.testing.assert_allclose(q, np.array([expected[t] for t in stamps.tolist()]),
                                       rtol=0, atol=1e-15)
            assert int(v['restart/replayed_samples']) == n_hist
            assert float(v['restart/adcs_age_s']) == pytest.approx(
                (n_hist - k_adcs) * DT * 1e-9, abs=1e-12)
        else:
            # live samples keep coming (every 20 ms) until the node gives up on the history
            def given_up():
                nonlocal k
                live(k)
                k += 1
                d = ros.diagnostics(name)
                return d is not None and d['values'].get('restart/state', '').startswith(
                    'no usable history')
            ros.wait(lambda: poll_every(given_up, 0.02), 30.0, 'the node gives up the history')
            state = ros.diagnostics(name)['values']['restart/state']
            assert 'are not covered by the gyro history' in state, state
            assert out == []
            # the next update starts it, as for a node without histories
            k1 = k
            q1 = _q([0.1, 0.21, -0.29])
            pub_adcs.publish(convert.quaternion_stamped(T0 + k1 * DT, q1, 'hexapod'))
            _diag(ros, name, lambda v: v.get('pending_updates') == '1')
            for k in range(k1, k1 + 5):
                pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, _rate(k), 'lct_body'))
            ros.wait(lambda: len(out) >= 5, 30.0, f'5 estimates ({len(out)})')
            assert [convert.stamp_to_ns(m.header.stamp) for m in out] == [
                T0 + k * DT for k in range(k1, k1 + 5)]
        assert node.proc.poll() is None
    finally:
        assert node.stop() == 0, node.output()



@pytest.mark.ros
def test_adcs_history_after_the_first_live_sample_resumes_from_its_newest_update(ros, tmp_path):
    """The ADCS publisher is matched after the gyro stream (discovery orders nothing): its
    history of three updates arrives once the node looks into the histories, one message per
    callback. The rebuild waits for the burst to settle and starts from the newest update;
    it used to start from the first one received and propagate on it across the later updates
    (a constant 0.04 deg off the offline twin for a whole arc on the bench)."""
    topic_ns = '/rlate'
    name = f'{topic_ns[1:]}/attitude_propagator'
    pub_gyro = ros.publisher(Vector3Stamped, f'{topic_ns}/gyro/rate', HISTORY_STREAM_QOS)
    ref = QuaternionPropagator()
    n_hist, k_updates = 60, (5, 25, 45)
    q_updates = [_q([0.1, 0.2, -0.3]), _q([0.12, 0.19, -0.31]), _q([0.13, 0.18, -0.33])]
    for k in range(n_hist):
        pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, _rate(k), 'lct_body'))
        ref.propagate(k * DT * 1e-9, _rate(k))
    out = ros.received.setdefault(f'{topic_ns}/lct/attitude', [])
    ros.subscribe(QuaternionStamped, f'{topic_ns}/lct/attitude')
    params = write_params(tmp_path, {'attitude_propagator': {}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path,
                       ros_args=['-r', f'__ns:={topic_ns}'])
    expected = {}

    def live(k):
        pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, _rate(k), 'lct_body'))
        expected[T0 + k * DT] = ref.propagate(k * DT * 1e-9, _rate(k))
    try:
        ros.wait_matched(pub_gyro, 2, 30.0)
        live(n_hist)
        _diag(ros, name, lambda v: v.get('restart/state') == 'looking into the histories')
        # published at once: before the node's readers match, so history only
        pub_adcs = ros.publisher(QuaternionStamped, f'{topic_ns}/adcs/attitude', ADCS_QOS)
        for k, q in zip(k_updates, q_updates):
            pub_adcs.publish(convert.quaternion_stamped(T0 + k * DT, q, 'hexapod'))
            ref.reset(k * DT * 1e-9, q)   # replays the samples after it, as the node does
        expected.clear()      # the first live sample's estimate is not published
        v = _diag(ros, name, lambda v: v.get('restart/state', '').startswith('resumed'))
        assert float(v['restart/adcs_age_s']) == pytest.approx(
            (n_hist - k_updates[-1]) * DT * 1e-9, abs=1e-12), v['restart/state']
        for k in range(n_hist + 1, n_hist + 40):
            live(k)
        ros.wait(lambda: len(out) >= 39, 30.0, f'39 estimates ({len(out)})')
        stamps, q = convert.quaternion_batch(out)
        assert stamps.tolist() == sorted(expected)
        np.testing.assert_allclose(q, np.array([expected[t] for t in stamps.tolist()]),
                                   rtol=0, atol=1e-15)
        assert int(v['restart/replayed_samples']) == n_hist
        assert node.proc.poll() is None
    finally:
        assert node.stop() == 0, node.output()


def test_restarted_sim_gyro_resumes_from_now_not_from_the_epoch():
    """A driver restarted 10 min after the epoch models the sensor from now: its first samples
    are the next grid stamps after now, the model starts there (nothing computed for the past),
    and without noise they equal an uninterrupted driver's within the filter's start-up
    transient (the model starts in steady state for the current rate)."""
    from lct_ff.nodes.gyro_driver import PARAMS
    from lct_ff.sim.streams import SimGyroBackend
    params = {p.name: p.default for p in PARAMS}
    params.update(noise_psd_dps2_per_hz=0.0, quantise=False)
    epoch = 10 ** 18
    now = epoch + 600 * 10 ** 9 + 1_234_567
    restarted = SimGyroBackend(params, epoch)
    restarted.start_at(now)
    samples = restarted.poll(now + 50 * restarted.period_ns)
    stamps = [t for t, _, _ in samples]
    first = epoch + ((now - epoch) // restarted.period_ns + 1) * restarted.period_ns
    assert stamps == [first + i * restarted.period_ns for i in range(len(stamps))]
    assert len(stamps) == 50
    # the model's fine grid starts at the first released sample, not at the epoch
    assert restarted.sensor._dt is not None
    assert restarted._k_fine * restarted.fine_step_s * 1e9 >= first - epoch
    # an uninterrupted driver, run from the epoch, gives the same samples after the transient
    ref = SimGyroBackend(params, epoch)
    ref.poll(now)
    ref_samples = {t: w for t, w, _ in ref.poll(now + 50 * ref.period_ns)}
    diff = np.array([np.abs(w - ref_samples[t]).max() for t, w, _ in samples])
    rate = np.abs(np.array([w for _, w, _ in samples])).max()
    # the steady-state start follows the slowly varying paper motion closely from the start
    assert diff.max() <= 1e-3 * max(rate, 1e-3), (diff.max(), rate)


@pytest.mark.ros
def test_settle_timer_handed_out_after_the_start_up_ended_is_harmless(ros):
    """The executor can hand out the history-settle timer in the same wait as the timer that
    ends the start-up and destroys it: its callback then runs on a destroyed timer. It used to
    call ``cancel()`` on it and raise (InvalidHandle, a callback error, ERROR on /diagnostics
    for 5 s; seen on a loaded host); now it returns."""
    from lct_ff.nodes.attitude_propagator import AttitudePropagatorNode
    node = AttitudePropagatorNode(context=ros.context)
    try:
        boot = node.boot
        boot.end('ended by the test')
        boot._drop_history_subscriptions()      # what the 0 s timer does next
        boot._on_settled()                     # the settle timer's callback, handed out late
        assert not boot.active and boot.subs == []
    finally:
        node.destroy_node()
