"""The latency plumbing of the nodes: direct in-process delivery between composed nodes
(``lct_ff.ros.inprocess.link_local``), the sources' GridTicker thread, and the chain nodes'
``thread_priority`` parameter. Real rclpy (Fast DDS) in the test process; real node processes for
the command-line checks."""
import os
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import pytest
from ros_helpers import (
    ROOT,
    RosTestContext,
    holds_wakeup_request,
    other_wakeup_request_held,
    wait_until,
    wakeup_limit_in_force_us,
)

from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.inprocess import CALLBACK_LOCK, link_local
from lct_ff.ros.node import LctNode
from lct_ff.ros.qos import STREAM_QOS
from lct_ff.ros.timing import GridTicker

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000


class _Pub(LctNode):
    NODE_NAME = 'inproc_pub'

    def __init__(self, **kw):
        super().__init__(**kw)
        self.pub = self.create_publisher(Vector3Stamped, '/inproc/x', STREAM_QOS)


class _Sub(LctNode):
    NODE_NAME = 'inproc_sub'

    def __init__(self, **kw):
        super().__init__(**kw)
        self.got, self.threads, self.lock_held = [], [], []
        self.create_subscription(Vector3Stamped, '/inproc/x', self.on_x, STREAM_QOS)
        # a topic without a local publisher stays on DDS
        self.create_subscription(QuaternionStamped, '/inproc/only_remote', self.on_q, 10)
        self.q = []

    def on_x(self, msg):
        self.got.append(convert.stamp_to_ns(msg.header.stamp))
        self.threads.append(threading.get_ident())
        # the guard holds the process's callback lock around every callback
        self.lock_held.append(CALLBACK_LOCK._is_owned())

    def on_q(self, msg):
        self.q.append(msg)


@pytest.fixture()
def ros():
    ctx = RosTestContext('inproc_probe', executor='events')
    yield ctx
    ctx.close()


def test_linked_topic_is_delivered_in_the_publishing_thread_and_to_outside_subscribers(ros):
    pub_node, sub_node = _Pub(context=ros.context), _Sub(context=ros.context)
    try:
        assert link_local([pub_node, sub_node]) == {'/inproc/x': 1}
        names = {s.topic_name for s in sub_node.subscriptions}
        assert '/inproc/x' not in names and '/inproc/only_remote' in names
        w = convert.Vector3StampedWriter('f')
        # no outside subscriber: delivered directly, synchronously, nothing sent to DDS
        assert pub_node.pub.get_subscription_count() == 0
        for k in range(5):
            pub_node.pub.publish(w.fill(T0 + k, (k, 0.0, 0.0)))
        assert sub_node.got == [T0 + k for k in range(5)]
        assert set(sub_node.threads) == {threading.get_ident()}
        assert all(sub_node.lock_held)
        # an outside subscriber (the probe node is not linked) gets the DDS copy as well
        ros.subscribe(Vector3Stamped, '/inproc/x')
        wait_until(lambda: pub_node.pub.get_subscription_count() == 1, 15.0, ros.spin,
                   'the outside subscriber to match')
        for k in range(5, 10):
            pub_node.pub.publish(w.fill(T0 + k, (k, 0.0, 0.0)))
        assert sub_node.got == [T0 + k for k in range(10)]          # each sample once
        ros.wait(lambda: len(ros.received['/inproc/x']) == 5, 15.0, 'five DDS copies')
        assert [convert.stamp_to_ns(m.header.stamp) for m in ros.received['/inproc/x']] == \
            [T0 + k for k in range(5, 10)]
    finally:
        pub_node.destroy_node()
        sub_node.destroy_node()


def test_topics_without_a_local_publisher_are_not_linked(ros):
    sub_node = _Sub(context=ros.context)
    try:
        assert link_local([sub_node]) == {}
        other = LctNode(context=ros.context)
        other.create_publisher(Vector3Stamped, '/inproc/elsewhere', 10)
        assert link_local([other, sub_node]) == {}
        assert '/inproc/x' in {s.topic_name for s in sub_node.subscriptions}
        other.destroy_node()
    finally:
        sub_node.destroy_node()


class _Ticking(LctNode):
    NODE_NAME = 'inproc_ticker'

    def __init__(self, **kw):
        super().__init__(**kw)
        self.ticks, self.fail_at = [], set()

    def on_tick(self):
        self.ticks.append(time.time_ns())
        if len(self.ticks) in self.fail_at:
            raise RuntimeError(f'tick {len(self.ticks)} fails')


def test_grid_ticker_is_never_early_never_drifts_survives_a_fault_and_stops(ros):
    node = _Ticking(context=ros.context)
    node.fail_at = {3, 4}
    period, offset = 10_000_000, 100_000
    epoch = (time.time_ns() // 1_000_000 + 20) * 1_000_000          # a whole ms, 20 ms ahead
    ticker = GridTicker(node, period, epoch, node.on_tick, offset)
    try:
        wait_until(lambda: len(node.ticks) >= 40, 10.0, what='40 ticks')
    finally:
        ticker.cancel()
        ticker.join(2.0)
    assert not ticker._thread.is_alive()
    n_stopped = len(node.ticks)
    ks = [(t - epoch - offset) // period for t in node.ticks]
    phases_ms = sorted(((t - epoch - offset) % period) * 1e-6 for t in node.ticks)
    # never before its grid point (phase >= 0 by construction of ks), one tick per grid slot
    # (a late wake-up may skip slots under load, never repeat one), from the first slot on
    assert ks[0] == 0 and all(b > a for a, b in zip(ks, ks[1:]))
    assert all(t >= epoch + offset + k * period for t, k in zip(node.ticks, ks))
    # clock_nanosleep wakes ~0.1 ms late here; 1 ms (a tenth of the period) leaves room for load
    assert phases_ms[len(phases_ms) // 2] < 1.0
    # the two faulty ticks were counted by the guard and the ticker went on
    assert node.callback_errors.total == 2
    # nothing after cancel: the thread has ended
    assert len(node.ticks) == n_stopped
    node.destroy_node()


def _python(code: str) -> list[str]:
    """Run ``code`` in a fresh interpreter (scheduling state must not leak into pytest);
    its stdout lines."""
    res = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    return res.stdout.splitlines()


def _run(args, env=None, timeout=60):
    return subprocess.run([sys.executable, '-m', 'lct_ff.nodes.gyro_calibrator', *args],
                          cwd=ROOT, env={**os.environ, **(env or {})}, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize('value', ['150', '-3'])
def test_thread_priority_out_of_range_exits_2_naming_the_parameter(value):
    """The real-time policy is a node parameter (lct_ff.ros.realtime), range-checked like
    any other."""
    res = _run(['--ros-args', '-p', f'thread_priority:={value}'])
    assert res.returncode == 2, res.stderr
    assert "'thread_priority'" in res.stderr and value in res.stderr


def test_composed_node_process_reports_its_direct_topics():
    """The composed runner links the graph's own topics (and leaves the target on DDS)."""
    env = {'LCT_FF_EXECUTOR': 'events'}
    proc = subprocess.Popen([sys.executable, '-m', 'lct_ff.nodes.composed', '--ros-args',
                             '-p', 'epoch_ns:=-1'], cwd=ROOT, env={**os.environ, **env},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if 'direct in-process delivery' in line:
                break
        proc.send_signal(2)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    text = ''.join(lines)
    for topic, n in (('/adcs/attitude', 2), ('/gyro/rate_raw', 1), ('/gyro/rate', 1),
                     ('/lct/attitude', 1)):
        assert f'{topic} ({n} local subscribers)' in text, text
    assert '/lct/target_attitude' not in text.split('direct in-process delivery')[-1]


@pytest.mark.parametrize('text', ['x', '1-', '', '3,a'])
def test_bad_cpus_exit_2_naming_the_option(text):
    res = _run(['--cpus', text] if text else ['--cpus', ','])
    assert res.returncode == 2, res.stderr
    assert '--cpus' in res.stderr


def test_cpus_outside_the_allowed_set_exit_2_naming_them():
    bad = max(os.sched_getaffinity(0)) + 1
    res = _run(['--cpus', str(bad)])
    assert res.returncode == 2 and f'[{bad}] are not available' in res.stderr, res.stderr


def test_set_cpus_pins_existing_and_later_threads():
    cpu = max(os.sched_getaffinity(0))
    code = ('import os, threading\n'
            'import numpy  # starts its BLAS threads at import\n'
            'from lct_ff.ros.runner import set_cpus\n'
            f'print(set_cpus("{cpu}"))\n'
            'out = []\n'
            't = threading.Thread(target=lambda: out.append(os.sched_getaffinity(0)))\n'
            't.start(); t.join()\n'
            'tasks = [os.sched_getaffinity(int(t)) for t in os.listdir("/proc/self/task")]\n'
            'print(sorted(out[0]), sorted(set().union(*tasks)))\n')
    report, state = _python(code)
    assert report == f'pinned to CPU(s) {cpu}' and state == f'[{cpu}] [{cpu}]'


def test_bench_placement_rule():
    from lct_ff.bench import CHAIN_ONE_CORE_MAX_HZ, placement
    from lct_ff.errors import LctFfError
    allowed = set(os.sched_getaffinity(0))
    last = max(allowed)
    if len(allowed) >= 2:
        assert placement('auto', False, 200.0) == ({last}, allowed - {last})
        assert placement('auto', True, 1000.0) == ({last}, allowed - {last})
    else:
        assert placement('auto', False, 200.0) == (set(), set())
    # a multi-process chain above one core's worth is left to the scheduler
    assert placement('auto', False, CHAIN_ONE_CORE_MAX_HZ + 1) == (set(), set())
    assert placement('none', True, 200.0) == (set(), set())
    assert placement(str(last), False, 1000.0) == ({last}, allowed - {last})
    with pytest.raises(LctFfError, match=r'--chain-cpus .* not available'):
        placement(str(last + 1), False, 200.0)
    with pytest.raises(LctFfError, match='--cpus must be a list'):
        placement('one', False, 200.0)


@pytest.mark.parametrize('enabled', [True, False])
def test_chain_nodes_hand_off_once_per_sample_they_pass_on(ros, monkeypatch, enabled):
    """Calibrator and propagator yield right after each sample they publish, only then."""
    from lct_ff.nodes.attitude_propagator import AttitudePropagatorNode
    from lct_ff.nodes.gyro_calibrator import GyroCalibratorNode
    from lct_ff.ros import timing
    yields = []
    monkeypatch.setattr(os, 'sched_yield', lambda: yields.append(time.monotonic_ns()))
    timing.set_handoff(enabled)
    nodes = []
    try:
        cal = GyroCalibratorNode(context=ros.context)
        nodes.append(cal)
        published = []
        real_publish = cal.pub_rate.publish
        monkeypatch.setattr(cal.pub_rate, 'publish',
                            lambda m: (published.append(time.monotonic_ns()), real_publish(m)))
        w = convert.Vector3StampedWriter('gyro')
        for k in range(5):
            cal.on_raw(bytes(w.fill(T0 + k * 5_000_000, (0.01, 0.0, 0.0))))
        cal.on_raw(bytes(w.fill(T0 + 2 * 5_000_000, (0.01, 0.0, 0.0))))   # backwards: dropped
        n_cal = len(yields)
        assert len(published) == 5
        prop = AttitudePropagatorNode(context=ros.context)
        nodes.append(prop)
        adcs = QuaternionStamped()
        adcs.header.stamp = convert.ns_to_stamp(T0)
        adcs.header.frame_id = 'hexapod'              # the frames the nodes expect
        adcs.quaternion.w = 1.0
        prop.on_adcs(adcs)
        w_body = convert.Vector3StampedWriter('lct_body')
        for k in range(4):
            prop.on_gyro(bytes(w_body.fill(T0 + k * 5_000_000, (0.01, 0.0, 0.0))))
        n_prop = len(yields) - n_cal
    finally:
        timing.set_handoff(True)
        for n in nodes:
            n.close()
            n.destroy_node()
    if enabled:
        # one yield per sample passed on, each after its publish
        assert (n_cal, n_prop) == (5, 4)
        assert all(p < y for p, y in zip(published, yields[:5]))
    else:
        assert yields == []


def test_no_handoff_option_and_environment():
    from lct_ff.ros.runner import _parse
    assert _parse(['n'], 'n').no_handoff is False
    assert _parse(['n', '--no-handoff'], 'n').no_handoff is True
    os.environ['LCT_FF_HANDOFF'] = '0'
    try:
        assert _parse(['n'], 'n').no_handoff is True
    finally:
        del os.environ['LCT_FF_HANDOFF']


def test_cpu_wakeup_latency_is_in_force_while_held_and_gone_after_release():
    from lct_ff.ros.runner import CpuWakeupLatency
    assert not holds_wakeup_request()
    w = CpuWakeupLatency(0)
    report = w.acquire()
    if not w.held:                             # no privilege: refused, and said so
        assert report.startswith('CPU wake-up latency limit 0 us refused'), report
        return
    try:
        assert report == ('CPU wake-up latency limit 0 us held (/dev/cpu_dma_latency; '
                          'idle CPUs poll)')
        assert wakeup_limit_in_force_us() == 0 and holds_wakeup_request()
        assert w.acquire() == report           # idempotent: still one request
    finally:
        w.release()
    assert not w.held and w.report() == 'CPU wake-up latency: kernel default'
    # released: this process holds no request (the limit in force is the minimum over every
    # process's, so another test run's bench on the host may still hold one)
    assert not holds_wakeup_request()
    limit = wakeup_limit_in_force_us()
    assert limit in (None, 2_000_000_000) or other_wakeup_request_held(), limit


@pytest.mark.parametrize('value', [-1, 2_000_000_001, 1.5, '0'])
def test_cpu_wakeup_latency_refuses_bad_limits_naming_them(value):
    from lct_ff.ros.runner import CpuWakeupLatency
    with pytest.raises(LctFfError, match=f'0..2000000000 us, got {value!r}'):
        CpuWakeupLatency(value)


def test_cpu_wakeup_latency_option_out_of_range_exits_2_naming_the_option():
    res = _run(['--cpu-wakeup-latency-us', '-4'])
    assert res.returncode == 2, res.stderr
    assert '--cpu-wakeup-latency-us: CPU wake-up latency limit must be' in res.stderr
    assert 'got -4' in res.stderr
