"""What every lct_ff node shares: QoS profiles, topic names, input gating, the node base class.

Topic names are relative to the node's namespace (:class:`Topics`); below they are shown as
they resolve in the root namespace.

QoS (why)
---------
- Sensor and estimate streams (``/gyro/*``, ``/lct/attitude``, ``/fsm/*``, ``/truth/attitude``)
  are RELIABLE, KEEP_LAST with a depth of :data:`STREAM_DEPTH` samples, VOLATILE: the bench
  requires that no sample is lost between nodes, and a queue of two seconds at 1 kHz absorbs a
  stalled subscriber without unbounded memory. A best-effort subscriber can still connect
  (reliable publishers serve best-effort readers).
- The chain nodes *subscribe* to the control streams with short queues, so that no
  backlog of stale samples can build (a flood of bad messages, a stalled node):
  ``fsm_commander`` takes ``/lct/attitude`` with :data:`CONTROL_DEPTH` samples
  (:data:`CONTROL_QOS`: 0.5 s at 1 kHz; a command computed from a sample older than
  ``max_command_age_s`` never reaches the mirror, for which a stale sample is worse than a
  lost one); the estimators take ``/gyro/rate_raw`` and ``/gyro/rate`` with
  :data:`ESTIMATOR_DEPTH` (:data:`ESTIMATOR_QOS`), enough for the bursts a source
  publishes after a late tick (every gyro sample carries information the integration
  needs) but bounded. The publishers keep :data:`STREAM_DEPTH`, so other readers (the
  recorder, a monitor) still get every sample through their own deep queues. Reliable,
  so nothing is lost while a node keeps up; the reject path is cheap so that it does.
- ``/adcs/attitude`` is published RELIABLE, KEEP_LAST 10, TRANSIENT_LOCAL (:data:`ADCS_QOS`,
  1 Hz; losing an ADCS update costs a whole second of propagation): a restarted
  ``attitude_propagator`` takes the latest update from the publisher's history at once
  (:data:`BOOTSTRAP_ADCS_QOS`) instead of waiting up to a second for the next one. ``/gyro/rate``
  is published TRANSIENT_LOCAL too (:data:`HISTORY_STREAM_QOS`), so the restarted propagator can
  re-propagate from that update to now (docs/nodes.md, "Restarts"). The nodes subscribe both
  topics VOLATILE for the live data, which matches any publisher (a volatile one too: a bag
  recorded before, ``ros2 topic pub``).
- The nodes' own subscriptions to the 1 Hz and latched inputs are deep (:data:`ADCS_SUB_QOS`,
  :data:`TARGET_SUB_QOS`: :data:`LOW_RATE_SUB_DEPTH`): a flood of bad messages is queued and
  counted one by one instead of overwriting a short queue before the node sees it. This keeps
  the latest-value meaning: the node takes every message in order, so the newest valid one wins;
  a backlog of *valid* messages cannot build on a 1 Hz topic, and the reject path is cheap.
- ``/lct/target_attitude`` is RELIABLE, TRANSIENT_LOCAL, depth 1 (latched, :data:`LATCHED_QOS`):
  a commander that starts after the planner still receives the current target (the history a
  late joiner gets is the publisher's: one message, whatever the subscriber's depth).
- ``/diagnostics`` uses the ROS default (reliable, depth 10).

Callback guard
--------------
:class:`LctNode` wraps every subscription and timer callback in :func:`guarded`: an unexpected
exception (a bug, a numpy error, a driver fault) is counted, logged and reported on
``/diagnostics`` instead of ending the process; the next message or tick is handled normally.
"""
from __future__ import annotations

import functools
import inspect
import os
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lct_ff.errors import LctFfError
from lct_ff.nodes.convert import frame_id_bytes
from lct_ff.nodes.diagnostics import OK, WARN, CallbackErrors
from lct_ff.nodes.inprocess import CALLBACK_LOCK
from lct_ff.realtime import PROCESS

#: samples kept per stream topic: 2 s at the highest supported rate (1 kHz)
STREAM_DEPTH = 2000

STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: queue of the commander's subscription to ``/lct/attitude`` (0.5 s at 1 kHz): bounded, and a
#: command from a sample that waited too long is withheld from the mirror anyway
#: (``max_command_age_s``)
CONTROL_DEPTH = 500

#: queue of an estimator's subscription to the gyro stream (``/gyro/rate_raw``, ``/gyro/rate``)
ESTIMATOR_DEPTH = 500

ESTIMATOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=ESTIMATOR_DEPTH,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=CONTROL_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: publishers of ``/adcs/attitude`` and ``/gyro/bias``: 10 updates kept, for late joiners too
ADCS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: the publisher of ``/gyro/rate`` (the calibrator): a stream that keeps its history for late
#: joiners (a restarted propagator re-propagates from the last ADCS update with it)
HISTORY_STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: queue of a node's subscription to a 1 Hz or latched input (``/adcs/attitude``,
#: ``/lct/target_attitude``): a flood is counted message by message (module docstring)
LOW_RATE_SUB_DEPTH = 500
ADCS_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
TARGET_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: the restarted propagator's one-off look into the publishers' histories (docs/nodes.md,
#: "Restarts"): the latest ADCS updates (the histories of every publisher of the topic share
#: the reader's queue: a second publisher's ten must not push out the source's), and the gyro
#: samples since
BOOTSTRAP_ADCS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LOW_RATE_SUB_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
BOOTSTRAP_GYRO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Topics:
    """Topic names of the graph (docs/nodes.md holds the full contract).

    Relative names: each resolves against the node's namespace, so ``--ros-args -r __ns:=/bench``
    moves a node together with its topics (``/bench/gyro/rate``) and two terminals can share one
    graph in one domain. ``/diagnostics`` stays absolute, as the ROS convention expects (one
    aggregated health topic per graph; each status names its node). :func:`resolved` gives the
    absolute name of a topic in a namespace.
    """

    ADCS = 'adcs/attitude'
    TRUTH = 'truth/attitude'
    GYRO_RAW = 'gyro/rate_raw'
    GYRO_TEMPERATURE = 'gyro/temperature'
    GYRO_RATE = 'gyro/rate'
    GYRO_BIAS = 'gyro/bias'
    LCT_ATTITUDE = 'lct/attitude'
    LCT_ATTITUDE_COVARIANCE = 'lct/attitude_covariance'
    TARGET = 'lct/target_attitude'
    FSM_COMMAND = 'fsm/command'
    FSM_DAC = 'fsm/dac'
    DIAGNOSTICS = '/diagnostics'


def normalize_namespace(namespace: str) -> str:
    """``''``, ``'/'``, ``'bench'`` or ``'/bench/'`` as a ROS namespace (``'/'``, ``'/bench'``).

    Raises :class:`LctFfError` naming the value if it is not a valid ROS namespace (tokens of
    letters, digits and underscores, not starting with a digit), or contains ``__``: rmw
    accepts that, but the remapping ``-r __ns:=...`` that hands it to a node does not parse
    (ROS names must not repeat underscores; ``__`` starts a remapping keyword).
    """
    import re
    ns = '/' + str(namespace).strip().strip('/')
    if ns != '/' and (not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', ns) or '__' in ns):
        raise LctFfError(f'namespace {namespace!r} is not a valid ROS namespace (expected '
                         f'/name[/name...], each name of letters, digits and _, not starting '
                         f'with a digit, no repeated _)')
    return ns


def resolved(topic: str, namespace: str = '/') -> str:
    """The absolute name of ``topic`` in ``namespace`` (an absolute topic stays as it is)."""
    if topic.startswith('/'):
        return topic
    ns = normalize_namespace(namespace)
    return f'{ns.rstrip("/")}/{topic}'


#: default of every node's ``max_future_s`` parameter: a stamp further ahead of the node clock
#: is rejected (s). Stamps are sample times, never ahead of the clock of the host that made
#: them; the margin covers clock offsets between hosts (PTP/NTP: well under 10 ms) and /clock
#: published by a player ahead of its messages (10 ms at 100 Hz)
MAX_FUTURE_S = 0.1

#: consecutive "backwards" stamps, each contradicting the last accepted one, before a gate
#: re-synchronises to the input (see :class:`StampGate`)
RESYNC_AFTER = 3

#: text of the stamp-gate faults that also turn the node's level to ERROR for a while
STAMP_FAULTS = ('future', 'resync')


class StampGate:
    """Accept only strictly increasing stamps on one input, none far ahead of the node clock.

    ``check(t_ns)`` returns ``None`` if the stamp is accepted (it then advances the gate), else
    the reject reason: ``'future'`` (more than ``max_future_ns`` ahead of ``clock_ns()``),
    ``'duplicate'`` or ``'backwards'``.

    A gate cannot lock. A far-future stamp is refused, so it never becomes the "last" stamp
    that every later real one would be older than. Should the last accepted stamp still end
    up contradicted, because the clock was not valid yet when it came (``clock_ns()`` is 0
    under ``use_sim_time`` before the first ``/clock``) or because the clock went back (a
    replay restarted), then :data:`RESYNC_AFTER` consecutive backwards stamps, each at a time
    when the last accepted stamp is more than ``max_future_ns`` ahead of the evidence, make the
    gate accept the current stamp and count a re-synchronisation (``resyncs``; the node logs it,
    resets what it built on the old time line and reports ERROR for a while). The evidence is
    the node clock when it is valid, otherwise the newest stamp any other gate of the same
    ``group`` accepted (the node's other inputs).

    Without ``clock_ns`` (or with ``max_future_ns`` None) it is the plain monotonic gate.
    """

    def __init__(self, clock_ns=None, max_future_ns: int | None = None,
                 group: list | None = None, resync_after: int = RESYNC_AFTER):
        self.last_ns: int | None = None
        self.clock_ns = clock_ns
        self.max_future_ns = max_future_ns
        self.resync_after = int(resync_after)
        self.resyncs = 0
        self._run = 0
        self._group = group
        if group is not None:
            group.append(self)

    def check(self, t_ns: int) -> str | None:
        limit = self.max_future_ns
        now = self.clock_ns() if (limit is not None and self.clock_ns is not None) else 0
        if now > 0 and t_ns > now + limit:
            return 'future'
        last = self.last_ns
        if last is not None and t_ns <= last:
            if t_ns == last:
                return 'duplicate'
            if limit is not None and self._contradicted(last, now, limit):
                self._run += 1
                if self._run >= self.resync_after:
                    self._run = 0
                    self.resyncs += 1
                    self.last_ns = t_ns
                    return 'resync'
            else:
                self._run = 0
            return 'backwards'
        self._run = 0
        self.last_ns = t_ns
        return None

    def _contradicted(self, last: int, now: int, limit: int) -> bool:
        if now > 0:
            return last > now + limit
        others = [g.last_ns for g in self._group or () if g is not self and g.last_ns]
        return bool(others) and last > max(others) + limit

    def reset(self) -> None:
        self.last_ns = None
        self._run = 0


def input_params(frames: dict[str, tuple[str, str]]) -> list:
    """The input-checking parameters of a node: ``max_future_s`` and, per input, the
    expected ``frame_id`` (``frames``: parameter name -> (default, what arrives there)).

    An empty expected frame accepts any (hand-made bags); the check itself is
    :func:`accept_input`.
    """
    from lct_ff.nodes.params import Param
    out = [Param('max_future_s', MAX_FUTURE_S, 'An input stamped more than this (s) ahead of '
                 'the node clock (ROS time: /clock under use_sim_time) is rejected, counted '
                 'and reported as ERROR for a while; 0 = no limit.', min_value=0.0,
                 max_value=3600.0, read_only=True)]
    for name, (default, what) in frames.items():
        out.append(Param(name, default, f'Expected frame_id of {what}; a message with another '
                         'is rejected and counted. Empty: any frame (hand-made bags).',
                         read_only=True))
    return out


def make_gates(node, n: int) -> list[StampGate]:
    """``n`` :class:`StampGate` of one node: its clock, its ``max_future_s`` parameter (0 =
    no future check), one group (each input is evidence for the others)."""
    group: list = []
    max_future_s = node.params['max_future_s']
    limit = int(round(max_future_s * 1e9)) if max_future_s > 0 else None
    return [StampGate(node.now_ns, limit, group) for _ in range(n)]


def frame_of(expected: str) -> bytes | None:
    """An expected-frame parameter as :func:`accept_input` takes it (None: any frame)."""
    return expected.encode() if expected else None


def accept_input(diag, gate: StampGate, msg, decode, what: str, prefix: str, topic: str,
                 max_abs: float | None = None, frame: bytes | None = None,
                 on_resync=None):
    """The one path every node input takes: decode, frame, size check, stamp gate, count.

    Returns ``(t_ns, value)``, or ``None`` for a rejected message, which is counted on
    ``/diagnostics`` as ``<prefix>_malformed`` (``decode`` raised), ``<prefix>_frame`` (a
    ``frame_id`` other than ``frame``, when given), ``<prefix>_out_of_range`` (a component
    beyond ``max_abs``) or ``<prefix>_future|duplicate|backwards`` (the stamp gate), so a bad
    message never reaches (or corrupts) the estimate. A future stamp and a re-synchronisation
    of the gate are faults (the node reports ERROR for a while); after a re-synchronisation
    ``on_resync(t_ns)`` runs before the message is accepted, so the node can drop what it
    built on the old time line. The reject path is cheap (no formatting beyond the reason's
    detail, the log throttled by the node's :class:`~lct_ff.nodes.diagnostics.Diagnostics`):
    a flood of bad messages costs little more than the messages themselves.
    """
    try:
        t_ns, value = decode(msg, what)
    except LctFfError as exc:
        diag.reject(f'{prefix}_malformed', exc.args[0] if exc.args else None)
        return None
    if frame is not None and frame_id_bytes(msg) != frame:
        diag.reject(f'{prefix}_frame', frame_id_bytes(msg))
        return None
    if max_abs is not None and max(abs(value[0]), abs(value[1]), abs(value[2])) > max_abs:
        diag.reject(f'{prefix}_out_of_range', value)
        return None
    reason = gate.check(t_ns)
    if reason:
        if reason == 'resync':
            diag.fault(f'{what}: stamps went back to {t_ns} ns, contradicting the last '
                       f'accepted one; re-synchronised ({gate.resyncs} so far)',
                       f'{prefix}_resync')
            if on_resync is not None:
                on_resync(t_ns)
        else:
            if reason == 'future':
                diag.fault(f'{what} stamped {t_ns} ns, more than the allowed '
                           f'{gate.max_future_ns * 1e-9:g} s ahead of the node clock',
                           None)
            diag.reject(f'{prefix}_{reason}', t_ns)
            return None
    diag.count(topic, t_ns)
    return t_ns, value


#: a callback that keeps raising is logged again at most this often (s, per node)
CALLBACK_ERROR_LOG_PERIOD_S = 5.0

#: argument counts rclpy calls a callback with, in the order it tries them
SUBSCRIPTION_NARGS = (1, 2)     # (msg) or (msg, MessageInfo), chosen by the signature
TIMER_NARGS = (0,)


def guarded(node, name: str, fn, nargs: tuple[int, ...] | None = None):
    """``fn`` wrapped so that an unexpected exception does not leave the executor.

    An ``Exception`` raised by ``fn`` is counted in ``node.callback_errors``
    (:class:`~lct_ff.nodes.diagnostics.CallbackErrors`, under ``name``) and logged at ERROR,
    with the traceback the first time ``name`` raises and afterwards one line at most every
    :data:`CALLBACK_ERROR_LOG_PERIOD_S` per ``name``; the call then returns ``None``.
    Re-raised instead: ``BaseException`` (KeyboardInterrupt, SystemExit),
    ``ExternalShutdownException``, and anything raised once the node's context is no longer
    ok (a publish that raced the shutdown: the spin loop of :mod:`lct_ff.nodes.runner` ends
    quietly on it).

    The wrapper keeps ``fn``'s signature (``functools.wraps``: rclpy inspects it to decide
    whether a subscription callback gets the MessageInfo) and takes exactly the first count
    of ``nargs`` that signature accepts, so the success path is one call frame and a
    try block: no ``*args`` tuple, no clock read. The call holds
    :data:`lct_ff.nodes.inprocess.CALLBACK_LOCK` (ticker threads and the executor never run
    callbacks of one process at once). Coroutine functions are returned unwrapped (the executor
    awaits them; no lct_ff node has one).
    """
    if inspect.iscoroutinefunction(fn):
        return fn

    def failed(exc: Exception) -> bool:
        return _callback_failed(node, name, exc)

    n = _accepted_nargs(fn, nargs or ())
    if n == 0:
        def call():
            try:
                with CALLBACK_LOCK:
                    return fn()
            except Exception as exc:
                if failed(exc):
                    raise
    elif n == 1:
        def call(a):
            try:
                with CALLBACK_LOCK:
                    return fn(a)
            except Exception as exc:
                if failed(exc):
                    raise
    elif n == 2:
        def call(a, b):
            try:
                with CALLBACK_LOCK:
                    return fn(a, b)
            except Exception as exc:
                if failed(exc):
                    raise
    else:
        def call(*args):
            try:
                with CALLBACK_LOCK:
                    return fn(*args)
            except Exception as exc:
                if failed(exc):
                    raise
    return functools.wraps(fn)(call)


def _accepted_nargs(fn, nargs) -> int | None:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    for n in nargs:
        try:
            sig.bind(*range(n))
            return n
        except TypeError:
            pass
    return None


def _callback_failed(node, name: str, exc: Exception) -> bool:
    """The guard's error path: True if ``exc`` must propagate, else counted and logged."""
    if isinstance(exc, ExternalShutdownException) or not rclpy.ok(context=node.context):
        return True
    errors = getattr(node, 'callback_errors', None)
    if errors is None:
        errors = node.callback_errors = CallbackErrors()
    n = errors.record(name, exc)
    # throttled here, per callback name: rclpy's throttle_duration_sec would share one
    # period among all callbacks (it keys on the call site) and costs ~0.2 ms per suppressed
    # call (it inspects the caller's frame and source line even when it logs nothing)
    if not errors.log_due(name, CALLBACK_ERROR_LOG_PERIOD_S):
        return False
    if n == 1:
        tb = ''.join(traceback.format_exception(exc)).rstrip()
        node.get_logger().error(f'callback {name} raised, the node keeps running '
                                f'(counted on /diagnostics as callback_errors/{name}):\n{tb}')
    else:
        node.get_logger().error(f'callback {name} raised again ({n} times so far, logged at '
                                f'most every {CALLBACK_ERROR_LOG_PERIOD_S:g} s): {errors.last}')
    return False


def _callable_name(fn) -> str:
    return getattr(fn, '__qualname__', None) or type(fn).__name__


#: ``LCT_FF_STARTUP_TRACE=1``: every node logs its start-up events (docs/nodes.md, "Restarts")
STARTUP_TRACE_ENV = 'LCT_FF_STARTUP_TRACE'
_STARTUP_TRACE = os.environ.get(STARTUP_TRACE_ENV, '0') == '1'


def _trace_once(node, event: str):
    """A function that logs ``start-up trace: <event> <age> s`` (the process's age,
    :func:`lct_ff.nodes.runner.process_age_s`) the first time it is called, then nothing."""
    from lct_ff.nodes.runner import process_age_s
    done = []

    def mark(*_args) -> None:
        if not done:
            done.append(True)
            node.get_logger().info(f'start-up trace: {event} {process_age_s():.3f} s')
    return mark


def _traced_subscription(node, topic: str, callback, kwargs: dict):
    """The start-up trace of a subscription: its first match (rmw's matched event) and its
    first message, each logged once (opt-in: the wrapper costs a call per message)."""
    from rclpy.event_handler import SubscriptionEventCallbacks
    kwargs = dict(kwargs)
    kwargs.setdefault('event_callbacks', SubscriptionEventCallbacks(
        matched=_trace_once(node, f'subscription {topic} matched')))
    first = _trace_once(node, f'first message on {topic}')
    nargs = len(inspect.signature(callback).parameters)

    if nargs == 2:
        def traced(msg, info):
            first()
            return callback(msg, info)
    else:
        def traced(msg):
            first()
            return callback(msg)
    return traced, kwargs


class LctNode(Node):
    """Base of the lct_ff nodes: a name constant, a :meth:`close` hook for resources, and the
    callback guard: every subscription and timer callback runs inside :func:`guarded`.

    Guard names (``callback_errors/<name>`` on ``/diagnostics``): the topic as given for a
    subscription (``gyro/rate_raw``: relative, as the node gives it), ``timer/<qualname>`` for a
    timer (``timer/GyroDriverNode.on_tick``).
    """

    NODE_NAME = 'lct_node'

    def __init__(self, **kwargs):
        # before Node.__init__: it may already subscribe (/clock under use_sim_time)
        self.callback_errors = CallbackErrors()
        super().__init__(self.NODE_NAME, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        callback = guarded(self, topic, callback, SUBSCRIPTION_NARGS)
        if _STARTUP_TRACE:
            callback, kwargs = _traced_subscription(self, topic, callback, kwargs)
        return super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        if not _STARTUP_TRACE:
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        from rclpy.event_handler import PublisherEventCallbacks
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(
            matched=_trace_once(self, f'publisher {topic} matched')))
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        first, publish = _trace_once(self, f'first publish on {topic}'), pub.publish

        def traced_publish(msg):
            first()
            publish(msg)
        pub.publish = traced_publish
        return pub

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        name = f'timer/{_callable_name(callback)}'
        return super().create_timer(timer_period_sec, guarded(self, name, callback, TIMER_NARGS),
                                    *args, **kwargs)

    def now_ns(self) -> int:
        """The node clock (ROS time: ``/clock`` under ``use_sim_time``) in nanoseconds."""
        return self.get_clock().now().nanoseconds

    def close(self) -> None:
        """Release resources (backends, serial ports); called once before destruction."""


def plugin_specs(factories) -> list:
    """The parameters the registered ``factories`` declare when used (their
    ``param_specs()``), for the params-file check (:func:`lct_ff.nodes.runner.
    declared_params`)."""
    return [spec for f in factories if f is not None
            for spec in getattr(f, 'param_specs', list)()]


def frame_param_check(name: str, value: str) -> None:
    if not value or any(c.isspace() for c in value):
        raise LctFfError(f'parameter {name!r} must be a non-empty frame id without spaces, '
                         f'got {value!r}')


class TimeBase:
    """Node time in seconds relative to an origin, computed from integer-nanosecond stamps.

    Float seconds since 1970 carry only ~0.2 µs resolution, a visible fraction of a 1 ms step;
    the core receives ``(t_ns - origin_ns) * 1e-9`` instead (only differences matter to it).
    The origin is fixed by the first stamp seen unless given.
    """

    def __init__(self, origin_ns: int | None = None):
        self.origin_ns = origin_ns

    def s(self, t_ns: int) -> float:
        if self.origin_ns is None:
            self.origin_ns = int(t_ns)
        return (int(t_ns) - self.origin_ns) * 1e-9


#: a source ticks this long after each sample time: the sample is due by then, and a
#: wake-up from clock_nanosleep takes longer than this anyway (~0.1 ms here)
GRID_OFFSET_NS = 20_000


def create_grid_timer(node, period_ns: int, epoch_ns: int, callback,
                      offset_ns: int = GRID_OFFSET_NS):
    """A ticker that calls ``callback`` right after each grid point ``epoch_ns + k * period``.

    On wall-clock ROS time it is a :class:`GridTicker` thread: rcl timers under the
    EventsExecutor fire ~0.45 ms late (median; p99 ~1.8 ms) on the 2-core bench machine, which
    adds directly to the gyro-to-FSM latency, while ``clock_nanosleep`` with 1 µs timer slack
    wakes ~0.1 ms after the requested time. Under ``use_sim_time`` ticks must follow
    ``/clock``, so it is an rcl timer (which keeps the phase of its creation time; no alignment
    is attempted). Either way the result has ``cancel()``.
    """
    if node.get_parameter('use_sim_time').value:
        return node.create_timer(period_ns * 1e-9, callback)
    return GridTicker(node, period_ns, epoch_ns, callback, offset_ns)


class GridTicker:
    """Call ``callback()`` ``offset_ns`` after every grid point ``epoch_ns + k * period_ns``.

    A daemon thread sleeps to the next grid point (absolute wall-clock targets, so it never
    drifts; a late wake-up is followed by the next grid point, and the source's catch-up
    publishes every sample that became due meanwhile). The callback runs in this thread through
    the node's callback guard (:func:`guarded`: it holds the process's callback lock, and an
    exception is counted on ``/diagnostics`` while the ticker keeps running); rclpy publishers
    are thread-safe. :meth:`cancel` stops it within one period.
    """

    #: timer slack (ns) requested for the ticker thread (Linux prctl PR_SET_TIMERSLACK)
    TIMER_SLACK_NS = 1000

    def __init__(self, node, period_ns: int, epoch_ns: int, callback,
                 offset_ns: int = GRID_OFFSET_NS):
        import threading
        self._callback = guarded(node, f'ticker/{_callable_name(callback)}', callback,
                                 TIMER_NARGS)
        self.period_ns, self.epoch_ns, self.offset_ns = int(period_ns), int(epoch_ns), \
            int(offset_ns)
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=f'{node.get_name()}-ticker',
                                        daemon=True)
        self._thread.start()

    @classmethod
    def _set_timer_slack(cls) -> None:
        try:
            import ctypes
            ctypes.CDLL(None).prctl(29, cls.TIMER_SLACK_NS, 0, 0, 0)  # PR_SET_TIMERSLACK
        except (OSError, AttributeError):  # not Linux: the default slack (50 µs) is fine
            pass

    def _run(self) -> None:
        import time as _time
        self._set_timer_slack()
        PROCESS.adopt_current_thread('ticker')      # it produces the samples: real-time
        period, base = self.period_ns, self.epoch_ns + self.offset_ns

        def next_due() -> int:               # index of the first grid point not yet passed
            return -(-(_time.time_ns() - base) // period)
        k = max(0, next_due())
        while not self._stop:
            # sleep measures a relative (monotonic) interval: re-check against the wall clock
            # the samples are stamped with, so that a tick never runs before its grid point
            while (wait_ns := base + k * period - _time.time_ns()) > 0 and not self._stop:
                _time.sleep(wait_ns * 1e-9)
            if self._stop:
                break
            try:
                self._callback()          # guarded: counted, logged, and the ticker goes on
            except Exception:             # re-raised by the guard only after shutdown
                break
            # the next grid point still ahead (a late wake-up skips the missed ticks)
            k = max(k + 1, next_due())

    def cancel(self) -> None:
        self._stop = True

    def join(self, timeout_s: float = 1.0) -> None:
        self._thread.join(timeout_s)


#: a DataTicker's callback also runs after this long without data (s): the link's state
DATA_TICKER_TIMEOUT_S = 0.05


class DataTicker:
    """Call ``callback()`` as soon as ``wait_for_data(timeout_s)`` reports new input.

    The ticker of a source whose samples arrive on their own clock (the serial gyro: the
    MCU samples on its crystal, the link's reader thread queues each frame as it lands). A
    grid timer at the nominal rate would sit between the frame and its publication for up
    to one period (uniform: 2.5 ms mean, 5 ms worst at 200 Hz) because the two clocks have an
    arbitrary phase; this thread instead wakes when the reader thread signals a frame. With no
    data for ``timeout_s`` the callback still runs (diagnostics, the link's fault state). The
    callback runs through the node's callback guard, as :class:`GridTicker`'s does.
    """

    def __init__(self, node, wait_for_data, callback, timeout_s: float):
        import threading
        self._callback = guarded(node, f'ticker/{_callable_name(callback)}', callback,
                                 TIMER_NARGS)
        self._wait = wait_for_data
        self.timeout_s = float(timeout_s)
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=f'{node.get_name()}-data',
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        PROCESS.adopt_current_thread('ticker')      # it produces the samples: real-time
        while not self._stop:
            self._wait(self.timeout_s)
            if self._stop:
                break
            try:
                self._callback()
            except Exception:             # re-raised by the guard only after shutdown
                break

    def cancel(self) -> None:
        self._stop = True

    def join(self, timeout_s: float = 1.0) -> None:
        self._thread.join(timeout_s)


# --------------------------------------------------------------------------------------------
# hand-off: a sample goes down the chain before the publisher does anything else
# --------------------------------------------------------------------------------------------
_HANDOFF = [hasattr(os, 'sched_yield')]


def set_handoff(enabled: bool) -> None:
    """Turn :func:`hand_off` on or off for this process (runner: ``--no-handoff``)."""
    _HANDOFF[0] = bool(enabled) and hasattr(os, 'sched_yield')


def hand_off() -> None:
    """Yield the CPU to the subscriber that a stream ``publish()`` has just woken.

    Called by the chain's nodes (gyro driver, calibrator, propagator) right after they
    publish a sample for the next node. ``os.sched_yield()`` lets the woken subscriber
    process (Fast DDS's receive thread, then its executor) run before the rest of this
    callback and before any event already queued behind it here, so a sample travels the
    chain depth-first. Without it the scheduler often lets the publisher run on when the chain
    shares a core: at every whole second the calibrator handled the ADCS update (~0.8 ms)
    before the propagator got that second's gyro sample, whose command then took 2.6 ms
    instead of 1.1 ms (docs/nodes.md, "Latency path"). With nothing else runnable the call
    returns at once (~1 µs). Off when composed nodes are linked directly (their subscribers
    ran inside ``publish()`` already) and with ``--no-handoff``.
    """
    if _HANDOFF[0]:
        os.sched_yield()


def next_ms(t_ns: int) -> int:
    """The first whole millisecond after ``t_ns`` (an epoch on which every grid is exact)."""
    return (int(t_ns) // 1_000_000 + 1) * 1_000_000


EPOCH_DESCRIPTION = ('Common epoch of the simulated motion (ns since 1970, ROS time); sample k '
                     'is stamped epoch + k/rate. 0 = the start-up time (the first /clock '
                     'under use_sim_time); -1 = wait until it is set (the bench sets it once '
                     'every node has joined the graph). It can be set only once.')


class EpochSource:
    """Mixin of the source nodes: the backend starts at the epoch, on a grid-aligned timer.

    The node provides ``params`` (with ``backend`` and ``epoch_ns``), ``BACKENDS`` (the
    registry), ``period_ns`` and ``on_tick``; it calls :meth:`init_epoch` after declaring
    its parameters and :meth:`check_epoch_change` from its parameter validation.
    """

    def init_epoch(self) -> None:
        self.backend = None
        self.timer = None
        self.epoch_ns = None
        epoch = self.params['epoch_ns']
        if epoch == 0 and self.now_ns() > 0:
            epoch = next_ms(self.now_ns())
        if epoch > 0:
            self.start_backend(epoch)
        else:
            # waiting for /clock (epoch 0 under use_sim_time) or for the epoch to be set (-1)
            self.timer = self.create_timer(self.period_ns * 1e-9, self.on_tick)

    def start_backend(self, epoch_ns: int, skip_past: bool = True) -> None:
        """Start the backend at ``epoch_ns``. ``skip_past``: a source (re)started after its
        epoch (from its parameter file) publishes from now on; an epoch *set* at run time
        (the bench) may already have passed when the request is handled under load, and the
        samples since are then published at the first tick (catch-up), none skipped."""
        factory = self.BACKENDS[self.params['backend']]
        self.backend = factory(self, dict(self.params.values), epoch_ns)
        if skip_past and hasattr(self.backend, 'start_at'):
            self.backend.start_at(self.now_ns())
        # a simulated backend computes its first block now, before the epoch when the bench
        # set it ahead: its first-call costs (~15 ms) then delay no sample
        self.prepare_backend()
        self.epoch_ns = epoch_ns
        self._stop_timer()
        wait = getattr(self.backend, 'wait_for_data', None)
        if wait is not None and not self.get_parameter('use_sim_time').value:
            # samples on the device's own clock: publish each as it arrives (DataTicker)
            self.timer = DataTicker(self, wait, self.on_tick, DATA_TICKER_TIMEOUT_S)
        else:
            self.timer = create_grid_timer(self, self.period_ns, epoch_ns, self.on_tick)
        self.get_logger().info(f'{self.params["backend"]} backend started, epoch {epoch_ns} ns')

    def prepare_backend(self) -> None:
        """Let a backend that computes samples in blocks (the sim backends' ``prepare()``)
        compute its next one now: at start-up, and in ``on_tick`` after publishing."""
        if hasattr(self.backend, 'prepare'):
            self.backend.prepare()

    def check_epoch_change(self, values: dict) -> None:
        """Refuse a new ``epoch_ns`` once the backend runs (the motion would jump)."""
        if getattr(self, 'backend', None) is not None and values['epoch_ns'] != self.epoch_ns \
                and values['epoch_ns'] != self.params['epoch_ns']:
            raise LctFfError(f"parameter 'epoch_ns' can be set only once: the source runs "
                             f'since epoch {self.epoch_ns} ns')

    def epoch_changed(self, changed: dict) -> None:
        epoch = changed.get('epoch_ns')
        if epoch is not None and self.backend is None and epoch > 0:
            self.start_backend(int(epoch), skip_past=False)

    def backend_ready(self, now_ns: int) -> bool:
        """In ``on_tick``: start under ``use_sim_time`` at the first clock; True if running."""
        if self.backend is None and self.params['epoch_ns'] == 0 and now_ns > 0:
            self.start_backend(next_ms(now_ns))
        return self.backend is not None

    def source_status(self, values: dict):
        """``/diagnostics`` status of a source: waiting for its epoch, its backend's fault, or OK.

        ``values`` (the node's own keys) are extended with the backend's ``diagnostics()``.
        """
        if hasattr(self.backend, 'diagnostics'):
            values.update(self.backend.diagnostics())
        if self.backend is None:
            return WARN, 'waiting for the epoch (or the first /clock)', values
        if getattr(self.backend, 'fault', ''):          # hardware backends (lct_ff.drivers)
            return WARN, self.backend.fault, values
        return OK, 'publishing', values

    def _stop_timer(self) -> None:
        if isinstance(self.timer, (GridTicker, DataTicker)):
            self.timer.cancel()
            self.timer.join()
        elif self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = None

    def close(self) -> None:
        self._stop_timer()
        if self.backend is not None:
            self.backend.close()
