"""The pat node over real rclpy: search -> acquired -> track -> lost -> search on a QPD stream
the test publishes, a stopped stream (lost, WARN, offset held, no CPU spent), the chain's
real-time policy, and bad settings (exit 2)."""
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext
from std_msgs.msg import String

from lct_ff.nodes.pat import STATE_QOS
from lct_ff.realtime import CAP_SYS_NICE, has_capability, thread_policy
from lct_ff.ros import convert

pytestmark = pytest.mark.ros
PERIOD_NS = 5_000_000


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('pat_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    ctx.subscribe(Vector3Stamped, 'pat/offset')
    ctx.subscribe(String, 'pat/state', qos=STATE_QOS)
    yield ctx
    ctx.close()


def _cpu_s(pid: int) -> float:
    """CPU time (user + system, s) of a process so far, from /proc."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _feed(ros, pub, seconds, sum_signal, diff=(0.0, 0.0)):
    """QPD signals at 200 Hz on the host clock for ``seconds``."""
    t_end = time.time_ns() + int(seconds * 1e9)
    while time.time_ns() < t_end:
        pub.publish(convert.vector3_stamped(time.time_ns(), (diff[0], diff[1], sum_signal),
                                            'qpd'))
        ros.spin(0.004)


def test_transitions_loss_reacquisition_and_stale_stream(ros, tmp_path):
    node = NodeProcess('pat', ['config/pat.yaml'], log_dir=tmp_path)
    try:
        pub = ros.publisher(Vector3Stamped, 'optical/qpd_signals')
        ros.wait_matched(pub, 1, 60.0)
        states = ros.received['pat/state']
        offsets = ros.received['pat/offset']
        # dark: searching
        _feed(ros, pub, 0.3, 0.0, (0.0, 0.0))
        ros.wait(lambda: len(offsets) > 20, 20.0, 'offsets while searching')
        v = convert.vector3_batch(offsets)[1]
        assert np.all(v[:, 2] == 0)                        # search
        assert np.ptp(v[:, 0]) > 0                         # the spiral moves
        # light, a spot a little off centre: acquired, then track, the loop integrating
        _feed(ros, pub, 0.5, 0.8, (0.05, -0.02))
        ros.wait(lambda: [m.data for m in states][-3:] == ['search', 'acquired', 'track'],
                 20.0, 'search -> acquired -> track')
        v = convert.vector3_batch(offsets)[1]
        track = v[v[:, 2] == 2]
        assert track.shape[0] > 20
        # the PI drives the offset the way the spot sits (x up, y down) while it stays lit
        assert track[-1, 0] > track[0, 0] and track[-1, 1] < track[0, 1]
        # the beacon goes dark: lost after lost_after_s, then the search from the last
        # tracked direction (the smaller spiral starts there)
        n0 = len(offsets)
        _feed(ros, pub, 0.4, 0.0, (0.0, 0.0))
        ros.wait(lambda: [m.data for m in states][-2:] == ['lost', 'search'], 20.0,
                 'track -> lost -> search')
        v = convert.vector3_batch(offsets[n0:])[1]
        lost = v[v[:, 2] == 3]
        assert lost.shape[0] >= 1 and np.ptp(lost[:, :2], axis=0).max() == 0.0   # held
        first_search = v[v[:, 2] == 0][0]
        np.testing.assert_allclose(first_search[:2], lost[-1, :2], atol=1e-6)
        # light again: re-acquired and tracking
        _feed(ros, pub, 0.5, 0.8, (0.0, 0.0))
        ros.wait(lambda: states[-1].data == 'track', 20.0, 're-acquired')
        # the stream stops: lost (stale) with a WARN; the held offset, nothing integrated
        held = convert.vector3_batch(offsets[-1:])[1][0]
        ros.wait(lambda: states[-1].data == 'lost', 10.0, 'lost on a stopped stream')
        d = ros.wait_diagnostics('pat', lambda d: d['level'] == 'WARN' and 'stale' in d['message'])
        # a loss in the dark, one on the stopped stream, each after an acquisition (a test
        # process stalled for more than stale_after_s between two readings adds a stale
        # loss and a re-acquisition: counted alike); no node errors
        v = {k: int(d['values'][k]) for k in ('stale_events', 'losses', 'acquisitions')}
        assert v['stale_events'] >= 1 and v['losses'] >= 2
        assert v['losses'] == v['acquisitions']
        assert d['values'].get('callback_errors', '0') == '0'
        v = convert.vector3_batch(offsets[-1:])[1][0]
        assert v[2] == 3 and np.array_equal(v[:2], held[:2])
        assert 'stale' in node.output()             # the WARN is in the log too
        # the chain's real-time policy (where the host grants it): the callbacks' thread
        # SCHED_FIFO 50, memory locked; and nothing spins once the stream has stopped (its
        # only timer runs at 50 Hz): well under a fifth of a core over a second
        if has_capability(CAP_SYS_NICE):
            assert 'real time: SCHED_FIFO 50' in node.output(), node.output()
            assert thread_policy(node.pid, node.pid) == ('SCHED_FIFO', 50)
        c0, t0 = _cpu_s(node.pid), time.monotonic()
        time.sleep(1.0)                 # a measuring interval, not a wait for a condition
        share = (_cpu_s(node.pid) - c0) / (time.monotonic() - t0)
        assert share < 0.2, f'pat uses {share:.0%} of a core with no input'
    finally:
        assert node.stop() == 0


@pytest.mark.parametrize('overrides, needle', [
    ({'acquire_threshold': 0.2, 'loss_threshold': 0.3}, 'thresholds out of order'),
    ({'ki_per_s': 400.0}, 'unstable for the mirror'),
    ({'kp': 0.0}, 'kp'),
])
def test_bad_settings_exit_2_naming_them(tmp_path, overrides, needle):
    node = NodeProcess('pat', ['config/pat.yaml'], overrides=overrides, log_dir=tmp_path)
    assert node.wait(60.0) == 2
    out = node.output()
    assert needle in out, out
