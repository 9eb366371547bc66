"""Health reporting on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz).

Each node owns one :class:`Diagnostics`; it counts what the node published and rejected and
publishes a ``DiagnosticStatus`` named after the node (with its namespace outside the root
namespace: ``bench/gyro_driver``) once a second. Keys are flat strings
(``rate_hz/gyro/rate``, ``rejected/nan``, ``age_s/adcs``) so a monitor can parse them.
Unexpected exceptions caught in the node's callbacks (:func:`lct_ff.ros.guard.guarded`) are
kept in the node's :class:`CallbackErrors` and merged into every report.
"""
from __future__ import annotations

from collections import Counter
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

# levels are one-byte ``bytes`` in Jazzy's Python messages (b'\x00' ...)
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def level_int(level) -> int:
    """A DiagnosticStatus level (bytes in Jazzy, int elsewhere) as an int 0..3."""
    return level[0] if isinstance(level, bytes | bytearray) else int(level)


LEVEL_NAMES = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


class RateMeter:
    """Messages per second by stamps (sample time, ns) over the last completed window.

    O(1) per message: the count and stamp span of the current window are kept; when a window
    of ``window_s`` is complete it becomes the reported one.
    """

    def __init__(self, window_s: float = 2.0):
        self._window_ns = int(window_s * 1e9)
        self.count = 0
        self._t0 = self._t_last = None
        self._n = 0
        self._rate = 0.0

    def add(self, t_ns: int) -> None:
        self.count += 1
        if self._t0 is None:
            self._t0, self._n = t_ns, 0
        self._n += 1
        self._t_last = t_ns
        if t_ns - self._t0 >= self._window_ns:
            self._rate = (self._n - 1) * 1e9 / (t_ns - self._t0)
            self._t0, self._n = t_ns, 1

    def rate_hz(self) -> float:
        if self._rate:
            return self._rate
        if self._t0 is None or self._t_last == self._t0:
            return 0.0
        return (self._n - 1) * 1e9 / (self._t_last - self._t0)


class LatencyHistogram:
    """All latencies since start in fixed 10 µs bins up to 1 s (overflow counted): exact
    counts, constant memory, quantiles to 10 µs.

    Quantiles sum only the bins up to the highest one used (a few thousand, not 100,001): a
    report costs ~20 µs instead of ~1.2 ms, which the 1 Hz ``/diagnostics`` timer would
    otherwise take from the sample it delays."""

    BIN_MS = 0.01

    def __init__(self, max_ms: float = 1000.0):
        # lazy: numpy is slow to import; only __init__() needs it
        import numpy as np
        self._np = np
        self.counts = np.zeros(int(max_ms / self.BIN_MS) + 1, dtype=np.int64)
        self.n = 0
        self.max_ms = 0.0
        self._top = 0                      # highest bin index used

    def add(self, latency_ms: float) -> None:
        i = min(int(latency_ms / self.BIN_MS) if latency_ms > 0 else 0, self.counts.size - 1)
        self.counts[i] += 1
        self.n += 1
        if i > self._top:
            self._top = i
        if latency_ms > self.max_ms:
            self.max_ms = latency_ms

    def quantiles_ms(self, qs) -> list[float]:
        """Upper edges of the bins holding the quantiles ``qs`` (each 0..1)."""
        if self.n == 0:
            return [float('nan')] * len(qs)
        c = self._np.cumsum(self.counts[:self._top + 1])
        idx = self._np.searchsorted(c, [q * self.n for q in qs])
        return [(int(i) + 1) * self.BIN_MS for i in idx]

    def quantile_ms(self, q: float) -> float:
        """Upper edge of the bin holding quantile ``q`` (0..1)."""
        return self.quantiles_ms([q])[0]

    def summary(self) -> dict:
        median, p99 = self.quantiles_ms([0.5, 0.99])
        return {'latency_ms/median': median, 'latency_ms/p99': p99,
                'latency_ms/max': self.max_ms, 'latency_ms/n': self.n}


#: a rejected input is logged at most this often (s, per node; every one is counted)
REJECT_LOG_PERIOD_S = 5.0
#: a node reports ERROR for this long (s, monotonic wall time) after an input fault
#: (:meth:`Diagnostics.fault`: a far-future stamp, a re-synchronised stamp gate)
FAULT_WINDOW_S = 5.0

#: a node reports ERROR for this long (s, monotonic wall time) after a callback raised
CALLBACK_ERROR_WINDOW_S = 5.0
#: longest exception text kept as ``last_callback_error`` (a numpy repr can be huge)
_ERROR_TEXT_MAX = 240


class CallbackErrors:
    """Unexpected exceptions caught in one node's callbacks, by callback name.

    Filled by the guard's error path only (:func:`lct_ff.ros.guard.guarded`); keeps the
    text of the last exception, never the exception (its traceback would hold the frames and
    the message alive). :meth:`apply` adds the keys to a report and sets its level:

    - ``callback_errors`` (total, always present), ``callback_errors/<name>`` per callback
      that raised, ``last_callback_error`` (``<name>: <Type>: <text>``) and
      ``last_callback_error_age_s`` once one has;
    - level ERROR while the last error is younger than :data:`CALLBACK_ERROR_WINDOW_S`,
      afterwards at least WARN (like rejected inputs); a worse level of the node is kept.
    """

    def __init__(self):
        self.counts: Counter[str] = Counter()
        self.total = 0
        self.last = ''
        self.last_s: float | None = None
        self._logged_s: dict[str, float] = {}

    def record(self, name: str, exc: BaseException) -> int:
        """Count one exception of callback ``name``; returns that callback's count."""
        self.counts[name] += 1
        self.total += 1
        text = f'{name}: {type(exc).__name__}: {exc}'
        self.last = text if len(text) <= _ERROR_TEXT_MAX else text[:_ERROR_TEXT_MAX - 3] + '...'
        self.last_s = time.monotonic()
        return self.counts[name]

    def log_due(self, name: str, period_s: float) -> bool:
        """After :meth:`record`: True (and restart the period) if ``name`` was last logged
        ``period_s`` or longer ago, or never."""
        last = self._logged_s.get(name)
        if last is not None and self.last_s - last < period_s:
            return False
        self._logged_s[name] = self.last_s
        return True

    def apply(self, level, message: str, kv: list, now_s: float | None = None):
        """Append the keys to ``kv`` (KeyValue list); return the report's ``(level, message)``."""
        kv.append(KeyValue(key='callback_errors', value=str(self.total)))
        if not self.total:
            return level, message
        kv += [KeyValue(key=f'callback_errors/{n.lstrip("/")}', value=str(c))
               for n, c in self.counts.items()]
        age = (time.monotonic() if now_s is None else now_s) - self.last_s
        kv.append(KeyValue(key='last_callback_error', value=self.last))
        kv.append(KeyValue(key='last_callback_error_age_s', value=f'{age:.3f}'))
        note = f'{self.total} callback errors, last {age:.1f} s ago ({self.last})'
        if age < CALLBACK_ERROR_WINDOW_S:
            return (level if level_int(level) > 2 else ERROR), f'{note}; {message}'
        return (level if level_int(level) > 0 else WARN), f'{message}; {note}'


class Diagnostics:
    """Counters and the 1 Hz ``/diagnostics`` publisher of one node.

    Parameters
    ----------
    node : rclpy.node.Node
    status_fn : callable() -> (level, message, dict), optional
        The node's own state (degraded, ages, ...), merged into every report.
    period_s : float
        Report period (wall/ROS clock), 1 s by default.
    """

    def __init__(self, node, status_fn=None, period_s: float = 1.0, hardware_id: str = 'sim'):
        self._node = node
        self._status_fn = status_fn
        self._hardware_id = hardware_id
        self.rates: dict[str, RateMeter] = {}
        self.rejected: Counter[str] = Counter()
        self._last_reject: tuple[str, object] | None = None
        self._reject_logged_s = -math.inf
        self.faults: Counter[str] = Counter()
        self.last_fault = ''
        self.last_fault_s: float | None = None
        self._fault_logged_s = -math.inf
        self.events: Counter[str] = Counter()
        self.last_event = ''
        self.last_event_s: float | None = None
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._timer = node.create_timer(period_s, self.publish)
        self.reports = 0

    def count(self, topic: str, t_ns: int) -> None:
        """Record one message on ``topic`` (published or received) stamped ``t_ns``."""
        meter = self.rates.get(topic)
        if meter is None:
            meter = self.rates[topic] = RateMeter()
        meter.add(t_ns)

    def reject(self, reason: str, detail=None) -> None:
        """Count one rejected input; ``reason`` is a short key (``gyro_malformed``, ...).

        The path a flood of bad messages takes, so it is cheap: ``detail`` (anything with a
        ``str``) is kept as given and formatted only when reported, and the warning is logged
        at most every :data:`REJECT_LOG_PERIOD_S` (throttled here: rclpy's own throttle
        inspects the caller's frame on every suppressed call, ~0.2 ms).
        """
        self.rejected[reason] += 1
        self._last_reject = (reason, detail)
        now = time.monotonic()
        if now - self._reject_logged_s >= REJECT_LOG_PERIOD_S:
            self._reject_logged_s = now
            self._node.get_logger().warning(
                f'rejected input ({self.last_reject}); {sum(self.rejected.values())} so far, '
                f'logged at most every {REJECT_LOG_PERIOD_S:g} s, counted on /diagnostics')

    @property
    def last_reject(self) -> str:
        if self._last_reject is None:
            return ''
        reason, detail = self._last_reject
        if detail is None:
            return reason
        if hasattr(detail, 'tolist'):
            detail = detail.tolist()
        elif isinstance(detail, bytes):
            detail = repr(detail.decode(errors='replace'))
        elif isinstance(detail, int):
            detail = f'stamp {detail} ns'
        return f'{reason}: {detail}'

    def fault(self, text: str, key: str | None = None) -> None:
        """An input fault worse than a bad message (a far-future stamp, a re-synchronised
        gate): the node reports ERROR for :data:`FAULT_WINDOW_S` after the last one, and it is
        logged at ERROR (at most every :data:`REJECT_LOG_PERIOD_S`). ``key`` counts it as
        ``faults/<key>``."""
        if key is not None:
            self.faults[key] += 1
        self.last_fault = text
        now = self.last_fault_s = time.monotonic()
        if now - self._fault_logged_s >= REJECT_LOG_PERIOD_S:
            self._fault_logged_s = now
            self._node.get_logger().error(text)

    def event(self, text: str, key: str) -> None:
        """A rare event the node handled but the operator must know of (a clock step on an
        input): logged at WARN every time, counted as ``events/<key>``, and the node reports
        WARN naming it for :data:`FAULT_WINDOW_S`."""
        self.events[key] += 1
        self.last_event = text
        self.last_event_s = time.monotonic()
        self._node.get_logger().warning(text)

    def status(self) -> DiagnosticStatus:
        level, message, values = OK, 'ok', {}
        if self._status_fn is not None:
            level, message, values = self._status_fn()
        # keys name the topic relative to the node (``rate_hz/gyro/rate``), never ``//``
        kv = [KeyValue(key=f'rate_hz/{t.lstrip("/")}', value=f'{m.rate_hz():.2f}')
              for t, m in self.rates.items()]
        kv += [KeyValue(key=f'count/{t.lstrip("/")}', value=str(m.count))
               for t, m in self.rates.items()]
        kv.append(KeyValue(key='rejected', value=str(sum(self.rejected.values()))))
        kv += [KeyValue(key=f'rejected/{r}', value=str(n)) for r, n in self.rejected.items()]
        if self._last_reject is not None:
            kv.append(KeyValue(key='last_reject', value=self.last_reject))
        kv += [KeyValue(key=f'faults/{k}', value=str(n)) for k, n in self.faults.items()]
        kv += [KeyValue(key=f'events/{k}', value=str(n)) for k, n in self.events.items()]
        kv += [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
        if self.last_event_s is not None:
            age = time.monotonic() - self.last_event_s
            kv.append(KeyValue(key='last_event', value=self.last_event))
            if age < FAULT_WINDOW_S and level_int(level) < 1:
                level, message = WARN, f'{self.last_event} ({age:.1f} s ago); {message}'
        if self.rejected and level_int(level) == 0:
            level, message = WARN, f'{message}; rejected {sum(self.rejected.values())} inputs'
        if self.last_fault_s is not None:
            age = time.monotonic() - self.last_fault_s
            kv.append(KeyValue(key='last_fault', value=self.last_fault))
            kv.append(KeyValue(key='last_fault_age_s', value=f'{age:.3f}'))
            if age < FAULT_WINDOW_S and level_int(level) < 2:
                level, message = ERROR, f'{self.last_fault} ({age:.1f} s ago); {message}'
        errors = getattr(self._node, 'callback_errors', None)    # LctNode: always present
        if errors is not None:
            level, message = errors.apply(level, message, kv)
        # a chain node: the process's real-time state (lct_ff.ros.realtime.realtime_status)
        realtime = getattr(self._node, 'realtime_status', None)
        if realtime is not None:
            level, message = realtime(level, message, kv)
        return DiagnosticStatus(level=level, name=status_name(self._node), message=message,
                                hardware_id=self._hardware_id, values=kv)

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)
        self.reports += 1


def status_name(node) -> str:
    """The name a node reports under on the (absolute, shared) ``/diagnostics``: its name in
    the root namespace (``gyro_driver``), else with its namespace (``bench/gyro_driver``), so
    two namespaced graphs in one domain stay apart."""
    ns = node.get_namespace().strip('/')
    return f'{ns}/{node.get_name()}' if ns else node.get_name()


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def status_to_dict(status: DiagnosticStatus) -> dict:
    """A received ``DiagnosticStatus`` as ``{'level', 'name', 'message', 'values': {k: v}}``."""
    level = level_int(status.level)
    return {'level': LEVEL_NAMES.get(level, str(level)),
            'name': status.name, 'message': status.message,
            'values': {kv.key: kv.value for kv in status.values}}


def wall_time_s() -> float:
    """Monotonic wall time (s) for measuring durations that are not sample times."""
    return time.monotonic()
