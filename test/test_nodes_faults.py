"""Stamp gates that cannot lock and frames that are checked.

Real node processes over Fast DDS. Stamps here are near the wall clock (the nodes' clock),
because a stamp's distance from that clock is what the future check judges:

- one message stamped 2038-01-19 (the largest int32 second) on any input is rejected as
  ``future``, counted, turns the node's level to ERROR, and every later real message is
  handled as if it had never come (the output equals that of the core fed the good inputs);
- a message with a wrong ``frame_id`` is rejected and counted on every input, an empty
  expected frame accepts any;
- a gate whose last stamp is contradicted by the clock (a node on ``use_sim_time`` that
  accepted a stamp before its first ``/clock``) re-synchronises after a few messages, logs
  it and reports ERROR, and the output resumes.
"""
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext, propagator_probe, write_params

from lct_ff.core.propagation import QuaternionPropagator
from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.ros import convert
from lct_ff.ros.gates import RESYNC_AFTER
from lct_ff.ros.qos import ADCS_QOS, LATCHED_QOS

pytestmark = pytest.mark.ros

#: 2038-01-19T03:14:07Z, the largest int32 second
Y2038_NS = (2 ** 31 - 1) * 1_000_000_000
DT = 5_000_000                  # 200 Hz


def _t0() -> int:
    """A start stamp 30 s before now: every stamp of a test stays in the past."""
    return (time.time_ns() // 1_000_000_000 - 30) * 1_000_000_000


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('faults_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


def _fresh(ros, node):
    """Wait for the first report of a node just started (not the one of an earlier test)."""
    ros.received['/diagnostics'].clear()
    ros.wait_diagnostics(node, lambda d: True, 30.0)


def _was_error(ros, node, text):
    """Some report of ``node`` had level ERROR with ``text`` in its message (the level lasts
    FAULT_WINDOW_S after a fault: a loaded host may take longer to reach the next check)."""
    from lct_ff.ros.diagnostics import status_to_dict
    return any(d['level'] == 'ERROR' and text in d['message']
               for arr in ros.received['/diagnostics'] for st in arr.status
               if st.name == node for d in [status_to_dict(st)])


def _received(ros, msg_type, topic):
    """The box of ``topic``, subscribed once per module (a second subscription would append
    every message twice)."""
    if topic not in ros.received:
        ros.subscribe(msg_type, topic)
    return ros.received[topic]


def _q(rotvec):
    return quat_from_rotvec(np.asarray(rotvec, float))


def test_propagator_far_future_and_wrong_frames(ros, tmp_path):
    with propagator_probe(ros, tmp_path, {'gyro_max_gap_s': 0.05}) as (out, pub_gyro, pub_adcs):
        t0 = _t0()
        ref = QuaternionPropagator()
        expected = []
        w = np.array([0.01, -0.02, 0.03])
        q0 = _q([0.1, 0.0, 0.0])
        pub_adcs.publish(convert.quaternion_stamped(t0, q0, 'hexapod'))
        ref.reset(0.0, q0)
        # the update must be there before the gyro: wait until it was counted
        ros.wait_diagnostics('attitude_propagator',
                             lambda d: d['values'].get('pending_updates') == '1'
                             or d['values'].get('resets') == '1')
        # the stream from the update's own stamp on (an arc whose first samples the node never
        # got is not published: attitude_propagator, skipped_partial_arc)
        for k in range(0, 40):
            t = t0 + k * DT
            if k == 10:       # far future on each input, and wrong frames
                pub_gyro.publish(convert.vector3_stamped(Y2038_NS, w, 'lct_body'))
                pub_adcs.publish(convert.quaternion_stamped(Y2038_NS, q0, 'hexapod'))
                pub_gyro.publish(convert.vector3_stamped(t, w, 'gyro'))
                pub_adcs.publish(convert.quaternion_stamped(t, q0, 'lct_body'))
            pub_gyro.publish(convert.vector3_stamped(t, w, 'lct_body'))
            expected.append((t, ref.propagate((t - t0) * 1e-9, w)))
        ros.wait(lambda: len(out) >= 40, 20.0, '40 attitudes')
        assert [convert.stamp_to_ns(m.header.stamp) for m in out[:40]] == \
            [t for t, _ in expected]
        np.testing.assert_allclose(convert.quaternion_batch(out[:40])[1],
                                   [q for _, q in expected], rtol=0, atol=1e-15)
        d = ros.wait_diagnostics('attitude_propagator',
                                 lambda d: int(d['values'].get('rejected', 0)) >= 4)
        v = d['values']
        assert (v['rejected/gyro_future'], v['rejected/adcs_future'],
                v['rejected/gyro_frame'], v['rejected/adcs_frame']) == ('1', '1', '1', '1')
        assert _was_error(ros, 'attitude_propagator', 'ahead of the node clock')
        assert abs(float(v['age_s/gyro'])) < 60.0      # not -3.5e8 s
        assert 'gyro_backwards' not in str(v)


def test_calibrator_far_future_adcs_does_not_stop_the_bias_windows(ros, tmp_path):
    node = NodeProcess('gyro_calibrator', [write_params(tmp_path, {'gyro_calibrator': {
        'mode': 'online', 'window_updates': 1}})], log_dir=tmp_path)
    try:
        bias = ros.received.setdefault('/gyro/bias', [])
        ros.subscribe(Vector3Stamped, '/gyro/bias', ADCS_QOS)
        pub_raw = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        ros.wait_matched(pub_raw, 1, 30.0)
        ros.wait_matched(pub_adcs, 1, 30.0)
        rates = ros.received.setdefault('/gyro/rate', [])
        ros.subscribe(Vector3Stamped, '/gyro/rate')
        t0 = _t0()
        rate = np.array([0.0, 0.0, 0.01])           # true rate; the gyro reads 0: bias = rate
        for s in range(6):
            for i in range(1, 201) if s else ():
                pub_raw.publish(convert.vector3_stamped(t0 + (s - 1) * 10 ** 9 + i * DT,
                                                        [0.0, 0.0, 0.0], 'gyro'))
                if i % 50 == 0:     # in steps of 50: the control queue holds 100 samples
                    n = (s - 1) * 200 + i
                    ros.wait(lambda n=n: len(rates) >= n, 20.0, f'{n} rates')
            if s == 2:
                pub_adcs.publish(convert.quaternion_stamped(Y2038_NS, _q([0, 0, 0]),
                                                            'hexapod'))
                pub_raw.publish(convert.vector3_stamped(Y2038_NS, [0.0, 0.0, 0.0], 'gyro'))
                pub_raw.publish(convert.vector3_stamped(t0 + s * 10 ** 9 + 1, [0.0] * 3, 'x'))
            pub_adcs.publish(convert.quaternion_stamped(t0 + s * 10 ** 9, _q(rate * s),
                                                        'hexapod'))
            # /gyro/bias of an update goes out once the raw stream has reached its stamp (the
            # first one with the samples of the next second, each later one at once)
            if s:
                ros.wait(lambda n=s + 1: len(bias) >= n, 20.0, f'{s + 1} bias messages')
        d = ros.wait_diagnostics('gyro_calibrator',
                                 lambda d: d['values'].get('windows_accepted') == '5')
        np.testing.assert_allclose(convert.vector3_batch(bias[-1:])[1][0], rate, atol=1e-9)
        v = d['values']
        assert (v['rejected/adcs_future'], v['rejected/gyro_future'],
                v['rejected/gyro_frame']) == ('1', '1', '1')
        assert _was_error(ros, 'gyro_calibrator', 'ahead of the node clock')
    finally:
        assert node.stop() == 0, node.output()


def test_commander_target_not_locked_by_a_far_future_stamp(ros, tmp_path):
    node = NodeProcess('fsm_commander', ['config/fsm.yaml'], overrides={'pattern': 'none'},
                       log_dir=tmp_path)
    try:
        _fresh(ros, 'fsm_commander')
        pub = ros.publisher(QuaternionStamped, '/lct/attitude')
        pub_target = ros.publisher(QuaternionStamped, '/lct/target_attitude', LATCHED_QOS)
        ros.wait_matched(pub, 1, 30.0)
        ros.wait_matched(pub_target, 1, 30.0)
        t0 = _t0()
        pub_target.publish(convert.quaternion_stamped(Y2038_NS, _q([0, 0.02, 0]), 'hexapod'))
        ros.wait_diagnostics('fsm_commander',
                             lambda d: d['values'].get('rejected/target_future') == '1')
        pub_target.publish(convert.quaternion_stamped(t0, _q([0, 0.01, 0]), 'lct_body'))
        ros.wait_diagnostics('fsm_commander',
                             lambda d: d['values'].get('rejected/target_frame') == '1')
        pub_target.publish(convert.quaternion_stamped(t0, _q([0, 0.01, 0]), 'hexapod'))
        ros.wait_diagnostics('fsm_commander', lambda d: d['values']['target_source'] == 'topic')
        assert _was_error(ros, 'fsm_commander', 'target attitude stamped')
        cmds = _received(ros, Vector3Stamped, '/fsm/command')
        cmds.clear()
        pub.publish(convert.quaternion_stamped(Y2038_NS, _q([0, 0, 0]), 'lct_body'))
        pub.publish(convert.quaternion_stamped(t0 + DT, _q([0, 0, 0]), 'fsm'))
        for k in range(2, 12):
            pub.publish(convert.quaternion_stamped(t0 + k * DT, _q([0, 0, 0]), 'lct_body'))
        ros.wait(lambda: len(cmds) >= 10, 20.0, '10 commands')
        assert [convert.stamp_to_ns(m.header.stamp) for m in cmds] == \
            [t0 + k * DT for k in range(2, 12)]
        d = ros.wait_diagnostics('fsm_commander',
                                 lambda d: d['values'].get('rejected/attitude_frame') == '1')
        assert d['values']['rejected/attitude_future'] == '1'
    finally:
        assert node.stop() == 0, node.output()


def test_empty_expected_frame_accepts_any(ros, tmp_path):
    node = NodeProcess('fsm_commander', ['config/fsm.yaml', write_params(
        tmp_path, {'fsm_commander': {'pattern': 'none', 'attitude_frame_id': ''}})],
        log_dir=tmp_path)
    try:
        _fresh(ros, 'fsm_commander')
        cmds = _received(ros, Vector3Stamped, '/fsm/command')
        cmds.clear()
        pub = ros.publisher(QuaternionStamped, '/lct/attitude')
        ros.wait_matched(pub, 1, 30.0)
        t0 = _t0()
        for k, frame in enumerate(['lct_body', 'x', 'a much longer frame name', 'é']):
            pub.publish(convert.quaternion_stamped(t0 + k * DT, _q([0, 0, 0]), frame))
        ros.wait(lambda: len(cmds) >= 4, 20.0, '4 commands')
        d = ros.wait_diagnostics('fsm_commander', lambda d: d['values'].get('commands') == '4')
        assert d['values']['rejected'] == '0'
    finally:
        assert node.stop() == 0, node.output()


def test_gate_resynchronises_when_the_clock_contradicts_its_last_stamp(ros, tmp_path):
    """use_sim_time without /clock yet: the clock is not valid, so a far-future stamp cannot
    be judged and is accepted; once /clock runs, the real stamps are each contradicted by
    it, and after RESYNC_AFTER of them the gate follows them again."""
    from rosgraph_msgs.msg import Clock
    node = NodeProcess('fsm_commander', ['config/fsm.yaml'],
                       overrides={'pattern': 'none', 'use_sim_time': True}, log_dir=tmp_path)
    try:
        cmds = _received(ros, Vector3Stamped, '/fsm/command')
        cmds.clear()
        pub = ros.publisher(QuaternionStamped, '/lct/attitude')
        pub_clock = ros.publisher(Clock, '/clock', 10)
        ros.wait_matched(pub, 1, 30.0)
        ros.wait_matched(pub_clock, 1, 30.0)
        # (no /diagnostics before /clock: published again until the node has it; the
        # copies are duplicates)
        future = convert.quaternion_stamped(Y2038_NS, _q([0, 0, 0]), 'lct_body')

        def first():
            pub.publish(future)
            ros.spin(0.05)
            return len(cmds) >= 1
        ros.wait(first, 60.0, 'the command of the unjudged stamp')
        t0 = 1_000 * 10 ** 9
        clock = Clock()
        # the clock first: until a report of the node comes (its timer runs on /clock), so
        # that every real stamp below is judged against a valid clock
        ros.received['/diagnostics'].clear()

        def clock_known():
            clock.clock = convert.ns_to_stamp(t0)
            pub_clock.publish(clock)
            ros.spin(0.05)
            return ros.diagnostics('fsm_commander') is not None
        ros.wait(clock_known, 60.0, 'a report on the sim clock')
        k = 0

        def tick():
            nonlocal k
            k += 1
            clock.clock = convert.ns_to_stamp(t0 + k * DT)
            pub_clock.publish(clock)
            pub.publish(convert.quaternion_stamped(t0 + k * DT, _q([0, 0, 0]), 'lct_body'))
            ros.spin(0.01)
            return len(cmds) >= 11
        ros.wait(tick, 60.0, 'commands after the re-synchronisation')
        stamps = [convert.stamp_to_ns(m.header.stamp) for m in cmds[1:]]
        assert stamps == list(range(stamps[0], stamps[0] + DT * len(stamps), DT))
        # the first real ones were refused until the RESYNC_AFTER-th contradiction, which is
        # accepted
        refused = (stamps[0] - t0) // DT - 1
        assert refused == RESYNC_AFTER - 1
        # /diagnostics runs on the sim clock, the ERROR window on the wall clock (5 s):
        # move the clock on in big steps until the report is out
        t_clock = t0 + k * DT

        def report():
            nonlocal t_clock
            t_clock += 250_000_000
            clock.clock = convert.ns_to_stamp(t_clock)
            pub_clock.publish(clock)
            ros.spin(0.05)
            return _was_error(ros, 'fsm_commander', 're-synchronised')
        ros.wait(report, 60.0, 'an ERROR report naming the re-synchronisation')
        d = ros.diagnostics('fsm_commander')
        assert d['values']['faults/attitude_resync'] == '1'
        assert 're-synchronised' in node.output()
    finally:
        assert node.stop() == 0, node.output()


def test_commander_says_it_holds_the_last_good_command(ros, tmp_path):
    """No fresh /lct/attitude (the propagator publishes nothing while its estimate is
    invalid): the commander sends nothing, so the mirror holds the last good command, and
    /diagnostics says so (WARN 'holding the last good command ...', holding true, the hold
    counted); when attitudes come again it commands again, the hold ended and measured."""
    node = NodeProcess('fsm_commander', ['config/fsm.yaml'],
                       overrides={'pattern': 'none', 'max_command_age_s': 2.0,
                                  'hold_report_after_s': 0.2},
                       log_dir=tmp_path, ros_args=['-r', '__ns:=/hold'])
    try:
        dac = _received(ros, Vector3Stamped, '/hold/fsm/dac')
        pub = ros.publisher(QuaternionStamped, '/hold/lct/attitude')
        ros.wait_matched(pub, 1, 30.0)
        ros.wait_publishers('/hold/fsm/dac')
        name = 'hold/fsm_commander'

        def burst(n):
            t = time.time_ns()
            for k in range(n):
                pub.publish(convert.quaternion_stamped(t + k * DT, _q([0, 1e-4, 0]),
                                                       'lct_body'))
        burst(10)
        ros.wait(lambda: len(dac) >= 10, 20.0, '10 sent commands')
        # then silence: the first report more than 0.2 s after the last command says holding
        d = ros.wait_diagnostics(name, lambda d: d['values'].get('holding') == 'True', 20.0)
        assert d['level'] == 'WARN' and d['message'].startswith(
            'holding the last good command for ') and 'no fresh /lct/attitude' in d['message']
        assert d['values']['holds'] == '1' and float(d['values']['hold_s']) > 0.2
        held = float(d['values']['hold_s'])

        def streaming(d):
            # attitudes again, one per spin (<= 20 ms apart: no hold) until a report says so
            pub.publish(convert.quaternion_stamped(time.time_ns(), _q([0, 1e-4, 0]),
                                                   'lct_body'))
            return d['values'].get('holding') == 'False'
        d = ros.wait_diagnostics(name, streaming, 20.0)
        # one hold, ended by the new commands, at least as long as the report saw it
        assert d['values']['holds'] == '1' and d['message'] == 'commanding'
        assert float(d['values']['hold_last_s']) >= held
        assert float(d['values']['hold_max_s']) == float(d['values']['hold_last_s'])
    finally:
        assert node.stop() == 0, node.output()
