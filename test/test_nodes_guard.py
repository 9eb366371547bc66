"""The callback guard of every lct_ff node (``lct_ff.ros.guard.guarded``, wired in by
``LctNode.create_subscription`` / ``create_timer``): an unexpected exception in a subscription
or timer callback is counted per callback, reported on /diagnostics (ERROR while recent) and
logged once with its traceback, and the node keeps handling the next messages and ticks.
KeyboardInterrupt, SystemExit and ExternalShutdownException still propagate, an exception that
raced the shutdown is dropped without a word, and the callback's signature (the
MessageInfo argument) is kept. In-process nodes run on both executors the runner offers; the
last test faults a real gyro_calibrator process."""
import inspect

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import pytest
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.subscription import Subscription
from ros_helpers import ROOT, NodeProcess, RosTestContext

from lct_ff.ros import convert
from lct_ff.ros.diagnostics import (
    CALLBACK_ERROR_WINDOW_S,
    ERROR,
    OK,
    WARN,
    CallbackErrors,
    Diagnostics,
    level_int,
)
from lct_ff.ros.guard import SUBSCRIPTION_NARGS, TIMER_NARGS, guarded
from lct_ff.ros.node import LctNode

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000          # 1000 s: synthetic stamps
DT = 5_000_000                  # 200 Hz


@pytest.fixture(scope='module', params=['single', 'events'])
def ros(request):
    ctx = RosTestContext(f'guard_probe_{request.param}', executor=request.param)
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


def _start(ros, node):
    ros.executor.add_node(node)
    return node


def _stop(ros, node):
    ros.executor.remove_node(node)
    node.destroy_node()


def _k(msg) -> int:
    return (convert.stamp_to_ns(msg.header.stamp) - T0) // DT


class SubscriberNode(LctNode):
    """Raises RuntimeError on the messages whose index is in ``fail_at``."""

    NODE_NAME = 'guard_subscriber'

    def __init__(self, topic, fail_at, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = set(fail_at)
        self.handled = []
        self.create_subscription(Vector3Stamped, topic, self.on_msg, 100)
        self.diag = Diagnostics(self, period_s=0.1)      # created after the subscription

    def on_msg(self, msg):
        k = _k(msg)
        if k in self.fail_at:
            raise RuntimeError(f'fault at message {k}')
        self.handled.append(k)


def test_subscription_keeps_handling_messages_after_exceptions(ros):
    topic = f'/guard/{ros.node.get_name()}/in'
    fail_at = {3, 4, 17}
    n = 30
    node = _start(ros, SubscriberNode(topic, fail_at, context=ros.context))
    try:
        pub = ros.publisher(Vector3Stamped, topic, 100)
        ros.wait_matched(pub)
        for k in range(n):
            pub.publish(convert.vector3_stamped(T0 + k * DT, [0.0, 0.0, 0.0], 'x'))
        ros.wait(lambda: n - 1 in node.handled, 15.0, 'the last message handled')
        assert node.handled == [k for k in range(n) if k not in fail_at]
        errors = node.callback_errors
        assert (errors.total, dict(errors.counts)) == (3, {topic: 3})
        assert errors.last == f'{topic}: RuntimeError: fault at message 17'

        d = ros.wait_diagnostics(SubscriberNode.NODE_NAME,
                                 lambda d: d['values'].get('callback_errors') == '3',
                                 timeout_s=15.0)
        v = d['values']
        assert v[f'callback_errors/{topic.lstrip("/")}'] == '3'   # no '//' in a key
        assert v['last_callback_error'] == f'{topic}: RuntimeError: fault at message 17'
        assert d['level'] == 'ERROR' and '3 callback errors' in d['message']
    finally:
        _stop(ros, node)


class TimerNode(LctNode):
    """A 100 Hz timer that raises ZeroDivisionError on the ticks in ``fail_at``."""

    NODE_NAME = 'guard_timer'

    def __init__(self, fail_at, **kwargs):
        super().__init__(**kwargs)
        self.fail_at = set(fail_at)
        self.ticks = 0
        self.handled = []
        self.create_timer(0.01, self.on_tick)
        self.diag = Diagnostics(self, period_s=0.1)

    def on_tick(self):
        self.ticks += 1
        if self.ticks in self.fail_at:
            _ = 1 / 0
        self.handled.append(self.ticks)


def test_timer_keeps_ticking_after_exceptions(ros):
    fail_at = {2, 5, 6}
    node = _start(ros, TimerNode(fail_at, context=ros.context))
    try:
        ros.wait(lambda: node.ticks >= 12, 15.0, '12 timer ticks')
        assert [t for t in node.handled if t <= 12] == [t for t in range(1, 13)
                                                         if t not in fail_at]
        name = 'timer/TimerNode.on_tick'
        assert dict(node.callback_errors.counts) == {name: 3}
        d = ros.wait_diagnostics(TimerNode.NODE_NAME,
                                 lambda d: d['values'].get('callback_errors') == '3',
                                 timeout_s=15.0)
        assert d['values'][f'callback_errors/{name}'] == '3'
        assert d['values']['last_callback_error'] == \
            f'{name}: ZeroDivisionError: division by zero'
        assert d['level'] == 'ERROR'
        # the report's own timer went on: later reports keep coming, with the same count
        reports = node.diag.reports
        ros.wait(lambda: node.diag.reports >= reports + 2, 15.0, 'two more reports')
        assert node.callback_errors.total == 3
    finally:
        _stop(ros, node)


class InfoNode(LctNode):
    """A two-argument callback: rclpy must still pass the MessageInfo."""

    NODE_NAME = 'guard_info'

    def __init__(self, topic, **kwargs):
        super().__init__(**kwargs)
        self.infos = []
        self.sub = self.create_subscription(Vector3Stamped, topic, self.on_msg, 10)

    def on_msg(self, msg, info):
        if not self.infos and _k(msg) == 0:
            self.infos.append(None)
            raise ValueError('first message refused')
        self.infos.append(info)


def test_signature_is_kept_so_a_two_argument_callback_gets_message_info(ros):
    if ros.executor_kind == 'events':
        # reproduced with a plain rclpy node and an unwrapped callback: not the guard's doing
        pytest.skip('rclpy 7.1.6 EventsExecutor raises SystemError ("null argument to '
                    'internal routine") on any (msg, info) subscription callback')
    topic = f'/guard/{ros.node.get_name()}/info'
    node = _start(ros, InfoNode(topic, context=ros.context))
    try:
        cb = node.sub.callback
        assert cb is not node.on_msg and cb.__wrapped__ == node.on_msg
        assert inspect.signature(cb) == inspect.signature(node.on_msg)
        assert cb.__name__ == 'on_msg' and cb.__qualname__ == 'InfoNode.on_msg'
        assert node.sub._callback_type is Subscription.CallbackType.WithMessageInfo
        pub = ros.publisher(Vector3Stamped, topic, 10)
        ros.wait_matched(pub)
        for k in range(3):
            pub.publish(convert.vector3_stamped(T0 + k * DT, [0.0, 0.0, 0.0], 'x'))
        ros.wait(lambda: len(node.infos) >= 3, 15.0, 'three messages')
        assert node.infos[0] is None                # the one that raised
        for info in node.infos[1:]:
            assert info['source_timestamp'] > 0 and info['received_timestamp'] > 0
        assert dict(node.callback_errors.counts) == {topic: 1}
        assert 'ValueError: first message refused' in node.callback_errors.last
    finally:
        _stop(ros, node)


def test_wrapper_takes_the_argument_count_rclpy_uses():
    def one(msg):
        return ('one', msg)

    def two(msg, info=None):
        return ('two', msg, info)

    def timer():
        return 'tick'

    node = object()             # never looked at on the success path
    assert guarded(node, 't', one, SUBSCRIPTION_NARGS)(5) == ('one', 5)
    # rclpy passes only the message to a callback that can take one argument
    g = guarded(node, 't', two, SUBSCRIPTION_NARGS)
    assert g(5) == ('two', 5, None) and inspect.signature(g) == inspect.signature(two)
    assert guarded(node, 't', timer, TIMER_NARGS)() == 'tick'
    box = []
    guarded(node, 't', box.append, SUBSCRIPTION_NARGS)(7)   # a builtin method
    assert box == [7]


@pytest.mark.parametrize('exc_type', [KeyboardInterrupt, SystemExit, ExternalShutdownException])
def test_interrupts_and_shutdown_propagate(ros, exc_type):
    node = LctNode(context=ros.context)
    try:
        def fn(_msg):
            raise exc_type('stop')
        with pytest.raises(exc_type):
            guarded(node, '/t', fn, SUBSCRIPTION_NARGS)(None)
        assert node.callback_errors.total == 0
    finally:
        node.destroy_node()


def test_an_exception_after_shutdown_is_dropped_uncounted_and_unlogged(capfd):
    # a publish that races the shutdown ("publisher's context is invalid") is the ordinary
    # stop: re-raised, the EventsExecutor would log it as FATAL with a traceback
    context = rclpy.Context()
    rclpy.init(context=context)
    node = LctNode(context=context)

    def fn():
        raise RuntimeError('publisher context is invalid')
    wrapped = guarded(node, 'timer/fn', fn, TIMER_NARGS)
    wrapped()
    assert node.callback_errors.total == 1
    capfd.readouterr()
    rclpy.shutdown(context=context)
    assert wrapped() is None
    assert node.callback_errors.total == 1
    out, err = capfd.readouterr()
    assert 'context is invalid' not in out + err and 'Traceback' not in out + err
    node.destroy_node()


def _report(errors, level, now_s):
    kv = []
    level, message = errors.apply(level, 'own', kv, now_s=now_s)
    return level_int(level), message, {k.key: k.value for k in kv}


def test_level_rule_error_while_recent_then_at_least_warn():
    errors = CallbackErrors()
    assert _report(errors, OK, 0.0) == (0, 'own', {'callback_errors': '0'})
    errors.record('/gyro/rate_raw', IndexError('index 0 is out of bounds' + 'x' * 500))
    t = errors.last_s
    level, message, v = _report(errors, OK, t + 0.5)
    assert level == level_int(ERROR) and message.startswith('1 callback errors, last 0.5 s ago')
    assert v['callback_errors'] == '1' and v['callback_errors/gyro/rate_raw'] == '1'
    assert v['last_callback_error'].startswith('/gyro/rate_raw: IndexError: index 0')
    assert len(v['last_callback_error']) == 240 and v['last_callback_error_age_s'] == '0.500'
    # after the window: the node's own level, but never OK again
    assert _report(errors, OK, t + CALLBACK_ERROR_WINDOW_S)[0] == level_int(WARN)
    assert _report(errors, ERROR, t + CALLBACK_ERROR_WINDOW_S)[0] == level_int(ERROR)
    assert _report(errors, OK, t + 60)[1].startswith('own; 1 callback errors')


def test_log_is_due_once_per_period_per_callback():
    errors = CallbackErrors()
    due = []
    for name in ('a', 'a', 'b', 'a'):
        errors.record(name, RuntimeError())
        due.append(errors.log_due(name, 5.0))
    assert due == [True, False, True, False]
    errors.last_s += 5.0
    assert errors.log_due('a', 5.0)


@pytest.fixture()
def probe():
    ctx = RosTestContext('guard_process_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


def test_real_calibrator_process_survives_a_core_fault(probe, tmp_path):
    """gyro_calibrator with OnlineBiasEstimator.correct raising on marked samples
    (test/faulty_gyro_calibrator.py): every other sample is calibrated and published, the
    faults are counted on /diagnostics, the traceback is logged once, SIGINT still exits 0."""
    from faulty_gyro_calibrator import FAULT_X
    ros = probe
    fail_at = {5, 6, 20, 33}
    n = 40
    node = NodeProcess('gyro_calibrator', log_dir=tmp_path,
                       script=ROOT / 'test' / 'faulty_gyro_calibrator.py')
    try:
        out = ros.received.setdefault('/gyro/rate', [])
        ros.subscribe(Vector3Stamped, '/gyro/rate')
        pub = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        ros.wait_matched(pub, 1, 30.0)
        for k in range(n):
            x = FAULT_X if k in fail_at else 0.01
            pub.publish(convert.vector3_stamped(T0 + k * DT, [x, -0.02, 0.03], 'gyro'))
        ros.wait(lambda: out and _k(out[-1]) == n - 1, 20.0, 'the last calibrated rate')
        assert [_k(m) for m in out] == [k for k in range(n) if k not in fail_at]
        assert node.proc.poll() is None

        d = ros.wait_diagnostics('gyro_calibrator',
                                 lambda d: d['values'].get('callback_errors') == str(len(fail_at)),
                                 timeout_s=15.0)
        v = d['values']
        assert v['callback_errors/gyro/rate_raw'] == str(len(fail_at))
        assert v['last_callback_error'].startswith(     # the node's relative topic name
            'gyro/rate_raw: RuntimeError: injected fault at omega [0.125')
        assert d['level'] == 'ERROR'
        assert v['count/gyro/rate'] == str(n - len(fail_at))
    finally:
        code = node.stop()
    assert code == 0
    log = node.output()
    assert log.count('Traceback (most recent call last)') == 1, log
    assert 'in _faulty_correct' in log and 'callback gyro/rate_raw raised' in log
    assert log.count('raised again') < len(fail_at) - 1, log
