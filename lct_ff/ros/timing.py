"""Node time and sample clocks: :class:`TimeBase` (seconds from integer-ns stamps), the
sources' tickers (:class:`GridTicker` on a wall-clock grid, :class:`DataTicker` on a
device's own clock) and the hand-off that sends a sample down the chain first."""
from __future__ import annotations

import os
import threading
import time as _time

from lct_ff.realtime import PROCESS
from lct_ff.ros.guard import TIMER_NARGS, _callable_name, guarded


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
        self._callback = guarded(node, f'ticker/{_callable_name(callback)}', callback,
                                 TIMER_NARGS)
        self._context = node.context
        self.period_ns, self.epoch_ns, self.offset_ns = int(period_ns), int(epoch_ns), \
            int(offset_ns)
        self._stop = False
        self._thread = threading.Thread(target=self._run, name=f'{node.get_name()}-ticker',
                                        daemon=True)
        self._thread.start()

    @classmethod
    def _set_timer_slack(cls) -> None:
        try:
            # lazy: ctypes takes ~5 ms to import; only _set_timer_slack() needs it
            import ctypes
            ctypes.CDLL(None).prctl(29, cls.TIMER_SLACK_NS, 0, 0, 0)  # PR_SET_TIMERSLACK
        except (OSError, AttributeError):  # not Linux: the default slack (50 µs) is fine
            pass

    def _run(self) -> None:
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
            except Exception:             # ExternalShutdownException only
                break
            if not self._context.ok():    # SIGINT/SIGTERM: the process is stopping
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
        self._callback = guarded(node, f'ticker/{_callable_name(callback)}', callback,
                                 TIMER_NARGS)
        self._context = node.context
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
            except Exception:             # ExternalShutdownException only
                break
            if not self._context.ok():    # SIGINT/SIGTERM: the process is stopping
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
    instead of 1.1 ms (docs/latency.md). With nothing else runnable the call
    returns at once (~1 µs). Off when composed nodes are linked directly (their subscribers
    ran inside ``publish()`` already) and with ``--no-handoff``.
    """
    if _HANDOFF[0]:
        os.sched_yield()


def next_ms(t_ns: int) -> int:
    """The first whole millisecond after ``t_ns`` (an epoch on which every grid is exact)."""
    return (int(t_ns) // 1_000_000 + 1) * 1_000_000
