"""Start, spin and stop lct_ff nodes (one per process, or several composed in one process).

- Params files: before anything parses the ROS arguments, every ``--params-file`` is checked
  against the declared parameters (:func:`check_params`): a bad value, a missing or broken
  file exits 2 with one line naming the file; an undeclared name warns with the closest
  declared one (``--strict-params``: exit 2). A bad ROS argument exits 2 with one line.
- Start-up: :func:`lct_ff.env.apply_safe_defaults` first, then ``rclpy.init``; a node whose
  parameters are invalid raises :class:`~lct_ff.ros.params.ParameterStartupError` in its
  constructor, which is printed (naming the parameter) and turned into exit status 2.
- Spin: ``rclpy.experimental.EventsExecutor`` by default (about twice as fast as the
  SingleThreadedExecutor here), spun in one-second slices
  (``spin_until_future_complete(Future(), timeout_sec=1.0)`` while ``rclpy.ok()``): each slice
  dispatches all events in C++, and a signal or the context shutdown ends it at once.
  ``--executor single`` (or ``LCT_FF_EXECUTOR=single``) selects the SingleThreadedExecutor. An
  exception in a callback is caught by the node's guard (:func:`lct_ff.ros.guard.guarded`);
  one that raced the shutdown is dropped there, and the loop ends on the shut-down context.
- Composed (several nodes in one process): topics published and subscribed inside the process
  are delivered directly (:mod:`lct_ff.ros.inprocess`); ``--dds-only`` turns that off.
- Placement: ``--cpus LIST`` (env ``LCT_FF_CPUS``) pins every thread of the process to those
  CPUs (:func:`set_cpus`); ``lct-ff bench`` uses it to give the gyro-to-FSM chain a core.
- Hand-off: after publishing a sample for the next node of the chain, a node yields its CPU
  (:func:`lct_ff.ros.timing.hand_off`), so the sample goes down the chain first;
  ``--no-handoff`` (env ``LCT_FF_HANDOFF=0``) turns it off; composed nodes linked directly
  do not need it.
- CPU wake-up latency: ``--cpu-wakeup-latency-us N`` (env ``LCT_FF_CPU_WAKEUP_LATENCY_US``)
  holds a Linux PM QoS limit while the process runs (:class:`CpuWakeupLatency`; 0 = idle
  CPUs poll instead of halting); ``lct-ff bench`` holds 0 itself for its run by default.
- Real time: a process whose nodes declare ``thread_priority`` (the chain's, adcs_source, the
  recorder) makes the thread that spins the executor and the nodes' ticker / reader threads
  SCHED_FIFO once the nodes and the executor exist (:func:`lct_ff.ros.realtime.start_realtime`;
  of the middleware's threads, started by then, only the user-data reception and the timed
  events), locks its memory, and runs the real-time watchdog and the stop deadline
  (:mod:`lct_ff.realtime`: a shutdown request ends the process within 2 s even if a callback
  never returns; not a process with an observer). docs/realtime.md.
- Start-up: once spinning, the process logs one INFO line with its age (from the kernel's
  process start time) split into Python start and imports, ``rclpy.init`` and node construction
  (:func:`process_age_s`): a restarted node's own share of a recovery time.
- Latency: after start-up the heap is collected once and frozen (``gc.freeze()``), so the
  collector never rescans the ~80k start-up objects (a ~20 ms pause) while samples flow.
- Stop: rclpy's signal handlers (SIGINT and SIGTERM) shut the context down; the loop ends, every
  node's :meth:`LctNode.close` releases its resources, nodes are destroyed and
  ``rclpy.try_shutdown()`` runs; further SIGINT/SIGTERM (launch and the terminal both send
  one) are then ignored (:func:`_ignore_late_signals`). Exit status 0, no FATAL and no
  traceback: a callback that raced the shutdown is dropped by the guard.
"""
from __future__ import annotations

import argparse
import gc
import os
import re
import signal
import struct
import sys
import threading

from lct_ff.env import (  # noqa: F401
    PARENT_PID_ENV,
    apply_safe_defaults,
    die_with_parent,
    process_age_s,
)
from lct_ff.errors import LctFfError
from lct_ff.realtime import PROCESS
from lct_ff.ros.inprocess import link_local

EXECUTORS = ('events', 'single')

#: nodes that only observe the graph: a process of these alone takes the observer Fast DDS
#: profile (user data over shared memory: a stalled recorder loses nothing; lct_ff.env)
OBSERVER_NODES = frozenset({'recorder', 'live_bridge'})


def _parse(argv: list[str], prog: str):
    # lazy: rclpy is slow to import; only _parse() needs it
    from rclpy.utilities import remove_ros_args
    parser = argparse.ArgumentParser(prog=prog, description=f'lct_ff ROS 2 node(s) {prog}')
    parser.add_argument('--nodes', help=argparse.SUPPRESS)  # consumed by lct_ff.nodes.composed
    parser.add_argument('--dds-only', action='store_true',
                        help='composed nodes talk over DDS only (no direct in-process '
                             'delivery; see lct_ff.ros.inprocess)')
    parser.add_argument('--cpus', default=os.environ.get('LCT_FF_CPUS', ''),
                        help='pin every thread of the process to these CPUs ("1", "0,2-3"; '
                             'default: no pinning; env LCT_FF_CPUS)')
    parser.add_argument('--cpu-wakeup-latency-us', type=int, metavar='N',
                        default=os.environ.get('LCT_FF_CPU_WAKEUP_LATENCY_US') or None,
                        help='hold a system-wide limit on CPU wake-up latency while the '
                             'process runs (Linux PM QoS; 0 = idle CPUs poll; default: no '
                             'request; env LCT_FF_CPU_WAKEUP_LATENCY_US)')
    parser.add_argument('--no-handoff', action='store_true',
                        default=os.environ.get('LCT_FF_HANDOFF', '1') == '0',
                        help='do not yield the CPU after publishing a chain sample '
                             '(lct_ff.ros.timing.hand_off; env LCT_FF_HANDOFF=0)')
    parser.add_argument('--strict-params', action='store_true',
                        default=os.environ.get('LCT_FF_STRICT_PARAMS', '0') == '1',
                        help='a name in a params file that the node does not declare is an '
                             'error (exit 2), not a warning (env LCT_FF_STRICT_PARAMS=1)')
    parser.add_argument('--executor', choices=EXECUTORS,
                        default=os.environ.get('LCT_FF_EXECUTOR', 'events'),
                        help='rclpy executor (default events, env LCT_FF_EXECUTOR)')
    return parser.parse_args(remove_ros_args(argv)[1:])


def make_executor(kind: str):
    if kind == 'events':
        # lazy: rclpy is slow to import; only make_executor() needs it
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    # lazy: rclpy is slow to import; only make_executor() needs it
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def run_nodes(node_classes, argv: list[str] | None = None, prog: str | None = None) -> int:
    """Construct ``node_classes`` in one process, spin them on one executor until shutdown.

    Returns the process exit status: 0 after a clean shutdown, 2 if a node refused its
    parameters at start-up.
    """
    try:
        return _run_nodes(node_classes, argv, prog)
    except KeyboardInterrupt:
        # SIGINT before rclpy's handler was installed (while checking the files or
        # importing): the process had not started, so it simply ends
        return 0


def _run_nodes(node_classes, argv: list[str] | None, prog: str | None) -> int:
    # first: a SIGINT from here to rclpy.init (whose handler takes over) is kept and honoured
    # once the context exists, not lost (a node stopped while it checked its params files
    # used to spin on) nor a KeyboardInterrupt in the middle of the set-up
    _EARLY_SIGINT.clear()
    _quiet_python_sigint()
    # a process of observers only (the recorder, the Foxglove bridge) keeps shared memory
    apply_safe_defaults(observer=all(c.NODE_NAME in OBSERVER_NODES for c in node_classes))
    die_with_parent()
    argv = list(sys.argv if argv is None else argv)
    prog = prog or '+'.join(c.NODE_NAME for c in node_classes)
    # before anything parses the ROS arguments: rcl would raise on a missing or broken file
    strict = '--strict-params' in argv or os.environ.get('LCT_FF_STRICT_PARAMS', '0') == '1'
    status = check_params(node_classes, argv, prog, strict)
    if status:
        return status
    try:
        opts = _parse(argv, prog)
    except Exception as exc:  # noqa: BLE001 - rclpy's RCLInvalidROSArgsError has no public base
        return _ros_args_error(exc, prog)
    # before rclpy.init: the DDS and ticker threads created later inherit the mask (the
    # real-time policy is set per thread later: lct_ff.ros.realtime.start_realtime)
    wakeup = None
    try:
        if opts.cpus:
            print(f'{prog}: {set_cpus(opts.cpus)}', file=sys.stderr)
        if opts.cpu_wakeup_latency_us is not None:
            wakeup = CpuWakeupLatency(opts.cpu_wakeup_latency_us)
            print(f'{prog}: {wakeup.acquire()}', file=sys.stderr)
    except LctFfError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    try:
        return _run(node_classes, argv, opts)
    finally:
        if wakeup is not None:
            wakeup.release()


def _ros_args_error(exc: Exception, prog: str) -> int:
    """rcl refused the ROS arguments (``-p name:=`` without a value, ...): one line, exit 2;
    anything else is re-raised."""
    if type(exc).__name__ != 'RCLInvalidROSArgsError':
        raise exc
    text = str(exc).splitlines()[0].split(', at /')[0]
    print(f'{prog}: error: {text}', file=sys.stderr)
    return 2


def declared_params(cls) -> list:
    """Every parameter a node class may declare: its module's ``PARAMS`` and those of its
    registered backends / outputs (``cls.plugin_params()``, when the class has it)."""
    specs = list(getattr(sys.modules[cls.__module__], 'PARAMS', ()))
    plugins = getattr(cls, 'plugin_params', None)
    if plugins is not None:
        specs += plugins()
    return specs


def check_params(node_classes, argv: list[str], prog: str, strict: bool) -> int:
    """The params files checked before rclpy reads them (:func:`lct_ff.ros.params.
    check_params_files`): warnings printed, 2 after the one-line error, else 0."""
    # lazy: lct_ff.ros.params loads rclpy at import; only check_params() needs it
    from lct_ff.ros.params import ParamsFileError, check_params_files
    try:
        nodes = [(cls.NODE_NAME, declared_params(cls)) for cls in node_classes]
        for warning in check_params_files(argv, nodes, strict):
            print(f'{prog}: warning: {warning}', file=sys.stderr)
    except ParamsFileError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        return 2
    return 0


def _files_setting(argv: list[str], text: str) -> str:
    """``; set in FILE`` for the params files that set a parameter named in ``text``."""

    # lazy: lct_ff.ros.params loads rclpy at import; only _files_setting() needs it
    from lct_ff.ros.params import params_files
    names = set(re.findall(r"'([A-Za-z_][A-Za-z0-9_.]*)'", text))
    files = []
    for path in params_files(argv):
        try:
            with open(path, encoding='utf-8') as f:
                body = f.read()
        except OSError:
            continue
        if any(re.search(rf'^\s*{re.escape(n)}\s*:', body, re.M) for n in names):
            files.append(path)
    return f' (set in {", ".join(files)})' if files else ''


def _run(node_classes, argv: list[str], opts) -> int:
    """:func:`run_nodes` once the process is placed: construct, link, spin, tear down."""
    # lazy: rclpy is slow to import; only _run() needs it
    import rclpy

    # lazy: rclpy is slow to import; only _run() needs it
    from rclpy.executors import ExternalShutdownException

    # lazy: lct_ff.ros.params loads rclpy at import; only _run() needs it
    from lct_ff.ros.params import ParameterStartupError

    # lazy: lct_ff.ros.realtime loads rclpy at import; only _run() needs it
    from lct_ff.ros.realtime import realtime_config, start_realtime

    t_imported = process_age_s()
    try:
        rclpy.init(args=argv)
    except Exception as exc:  # noqa: BLE001 - rclpy's RCLInvalidROSArgsError has no public base
        return _ros_args_error(exc, '+'.join(c.NODE_NAME for c in node_classes))
    if _EARLY_SIGINT:
        # SIGINT before rclpy's handler was in place: the orderly stop, now
        rclpy.try_shutdown()
        _ignore_late_signals()
        return 0
    t_init = process_age_s()
    nodes = []
    try:
        for cls in node_classes:
            nodes.append(cls())
        rt_config = realtime_config(nodes)      # a bad cpu_affinity: exit 2 like any parameter
    except ParameterStartupError as exc:
        name = cls.NODE_NAME
        print(f'{name}: error: invalid parameter: {exc}{_files_setting(argv, str(exc))}',
              file=sys.stderr)
        _teardown(nodes)
        return 2
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT / SIGTERM while a node was being built (rclpy's handler shut the context
        # down under it): the orderly stop, not a traceback
        _teardown(nodes)
        _ignore_late_signals()
        return 0
    # lazy: lct_ff.ros.timing loads rclpy at import; only _run() needs it
    from lct_ff.ros.timing import set_handoff
    set_handoff(not opts.no_handoff)
    if len(nodes) > 1 and not opts.dds_only:
        linked = link_local(nodes)
        nodes[0].get_logger().info('direct in-process delivery: ' + (', '.join(
            f'{t} ({n} local subscribers)' for t, n in sorted(linked.items())) or 'none'))
        if linked:
            set_handoff(False)      # the subscribers ran inside publish() already
    executor = make_executor(opts.executor)
    for node in nodes:
        executor.add_node(node)
    if rt_config is not None:
        # now: every middleware thread exists (and stays SCHED_OTHER); this thread spins the
        # executor (the callbacks), the tickers adopt the policy when they start. This also
        # arms the stop deadline: once the context is shut down (SIGINT/SIGTERM) the process
        # has 1.5 s to end before lct_ff.realtime ends it (a callback that never returns;
        # not a process with an observer, whose bag must be closed whatever it takes)
        try:
            start_realtime(nodes, nodes[0].context, rt_config, force_exit=not any(
                n.NODE_NAME in OBSERVER_NODES for n in nodes))
        except ParameterStartupError as exc:
            print(f'{nodes[0].get_name()}: error: invalid parameter: {exc}', file=sys.stderr)
            _teardown(nodes)
            return 2
    # a full garbage collection of a node process (~80k objects: rclpy, numpy, scipy) takes
    # ~20 ms, a stall of four 200 Hz samples; freezing what start-up created leaves the
    # collector only the objects made while running (messages are freed by refcount)
    gc.collect()
    gc.freeze()
    t_ready = process_age_s()
    if None not in (t_imported, t_init, t_ready):
        nodes[0].get_logger().info(
            f'spinning {t_ready:.3f} s after the process started (Python and imports '
            f'{t_imported:.3f} s, rclpy.init {t_init - t_imported:.3f} s, nodes '
            f'{t_ready - t_init:.3f} s)')
    try:
        while rclpy.ok():
            try:
                _spin_slice(executor, opts.executor)
            except Exception:
                # a callback that raced the shutdown (publisher's context already invalid):
                # the callback guard lets exactly these through
                if rclpy.ok():
                    raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # the teardown under normal scheduling: with the executor and ticker threads still
        # SCHED_FIFO, rclpy's shutdown of a loaded process corrupted its heap now and then
        # (glibc aborted in malloc_consolidate, 1-3 % of stops beside CPU hogs; none in 48
        # stops without the real-time policy); the stop deadline keeps running
        PROCESS.demote_quietly()
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001 - a failing executor shutdown must not skip cleanup
            pass
        _teardown(nodes)
        _ignore_late_signals()
    return 0


def _ignore_late_signals() -> None:
    """After the orderly stop: a further SIGINT or SIGTERM changes nothing, so ignore them.

    ``ros2 launch`` and a terminal's Ctrl-C both signal the node (the terminal the whole
    process group, launch each child again), so a second SIGINT often arrives a few ms after
    the first, while Python is exiting. rclpy's handler stays installed after
    ``try_shutdown`` (only ``rclpy.shutdown`` of the default context removes it), but
    Python's finalisation resets to SIG_DFL every signal that has a Python-level handler
    (SIGINT: :func:`_quiet_python_sigint`'s), and that second SIGINT then killed the process
    ("process has died ... exit code -2" in launch, 6 of 24 exits over 4 runs). An ignored
    signal is left ignored by the finalisation. Only here, once every node is torn down, so
    the stop itself still goes through rclpy (SIGKILL still ends a process that hangs).
    """
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


def parse_cpus(text: str) -> set[int]:
    """``"1"``, ``"0,2-3"`` -> ``{1}``, ``{0, 2, 3}``; an :class:`LctFfError` names bad text."""
    cpus: set[int] = set()
    try:
        for part in text.split(','):
            lo, dash, hi = part.strip().partition('-')
            if dash and not hi:
                raise ValueError(part)
            cpus.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise LctFfError(f'--cpus must be a list like "1" or "0,2-3", got {text!r}') from None
    if not cpus:
        raise LctFfError(f'--cpus must name at least one CPU, got {text!r}')
    return cpus


def available_cpus(text: str, option: str) -> set[int]:
    """:func:`parse_cpus`, and each CPU must be one this process may use; an
    :class:`LctFfError` names ``option``, the text and the CPUs that are not."""
    cpus = parse_cpus(text)
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise LctFfError(f'{option} {text!r}: CPU(s) {sorted(cpus - allowed)} are not '
                         f'available to this process (allowed: {sorted(allowed)})')
    return cpus


def set_cpus(text: str) -> str:
    """Pin the calling thread (and the threads it creates later) to the CPUs in ``text``.

    On the 2-core bench machine the gyro-to-FSM chain on one core of its own is faster and
    cheaper than spread over both: a node woken by the previous stage runs on the core that
    stage just left, without an inter-processor wake-up of an idle virtual CPU, and with warm
    caches (docs/latency.md). Returns a one-line report; CPUs this process may not use raise
    :class:`LctFfError` naming them.
    """
    cpus = available_cpus(text, '--cpus')
    pin_process(cpus)
    return f'pinned to CPU(s) {",".join(map(str, sorted(cpus)))}'


def pin_process(cpus: set[int]) -> None:
    """Set the CPU mask of every thread of this process (numpy's BLAS pool is started at
    import) and of the calling one, whose mask the threads created later inherit."""
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = []
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cpus)
        except OSError:              # a thread that ended meanwhile
            pass
    os.sched_setaffinity(0, cpus)


#: Linux PM QoS: a system-wide CPU wake-up latency limit, in force while the file is open
CPU_DMA_LATENCY = '/dev/cpu_dma_latency'


class CpuWakeupLatency:
    """Hold a limit on how long an idle CPU may take to wake up (Linux PM QoS).

    While held, the kernel keeps every CPU in idle states whose exit latency is at most
    ``limit_us`` (``/dev/cpu_dma_latency``: the request lasts while the file is open and ends
    when it is closed or the process exits, as ``cyclictest`` does it). With 0 an idle CPU
    polls instead of halting: it wakes at once, at the price of a busy core while idle (power,
    and on a VM host CPU). On the 2-core bench VM a sleeping thread woke more than 0.5 ms late
    in 0.7-0.9 % of wake-ups with the kernel's default idle states and in 0.04-0.34 % with a
    0 us limit (``scripts/benchmark.py wakeup``, idle machine); in paired bench runs the
    200 Hz graph's p99 fell from 3.4-3.8 to 2.1-2.7 ms and its CPU from 43-44 to 32-34 % of a
    core (the halt/wake path is charged to the process that wakes: docs/latency.md).
    :meth:`acquire` returns a one-line report; without the privilege (the device is root's)
    the request is refused with a note and the kernel's default stays.
    """

    MAX_US = 2_000_000_000

    def __init__(self, limit_us: int, option: str = '--cpu-wakeup-latency-us'):
        if not isinstance(limit_us, int) or not 0 <= limit_us <= self.MAX_US:
            raise LctFfError(f'{option}: CPU wake-up latency limit must be an integer within '
                             f'0..{self.MAX_US} us, got {limit_us!r}')
        self.limit_us = limit_us
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> str:
        if self._fd is not None:
            return self.report()
        try:
            fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY)
        except OSError as exc:
            return f'CPU wake-up latency limit {self.limit_us} us refused ({exc}); kernel default'
        try:
            os.write(fd, struct.pack('=i', self.limit_us))
        except OSError as exc:
            os.close(fd)
            return f'CPU wake-up latency limit {self.limit_us} us refused ({exc}); kernel default'
        self._fd = fd
        return self.report()

    def report(self) -> str:
        if self._fd is None:
            return 'CPU wake-up latency: kernel default'
        return (f'CPU wake-up latency limit {self.limit_us} us held ({CPU_DMA_LATENCY}'
                + ('; idle CPUs poll)' if self.limit_us == 0 else ')'))

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _spin_slice(executor, kind: str, slice_s: float = 1.0) -> None:
    """Spin ``executor`` for up to ``slice_s`` seconds (less at shutdown).

    The EventsExecutor dispatches every event of a slice inside C++: its
    ``spin_until_future_complete`` on a future that never completes is asio's
    ``io_context.run_for``, which a signal or the context shutdown stops. A ``spin_once`` per
    event costs a Python round trip per message instead (~25 % more CPU per received message
    at 200 Hz; docs/latency.md). The SingleThreadedExecutor's loop is Python anyway.
    """
    if kind == 'events':
        # lazy: rclpy is slow to import; only _spin_slice() needs it
        from rclpy.task import Future
        executor.spin_until_future_complete(Future(), timeout_sec=slice_s)
    else:
        executor.spin_once(timeout_sec=0.1)


def _quiet_python_sigint() -> None:
    """Let SIGINT stop a node only through rclpy's context shutdown, never mid-statement.

    rclpy's handler (installed by ``rclpy.init``) shuts the context down, which ends the spin
    loop, and then calls the Python handler that was in place before it. Python's default
    raises KeyboardInterrupt at whatever line runs at that moment, e.g. between a bag write
    and the writer's bookkeeping, and the summary the recorder then writes points at the wrong
    offsets (seen once: a bag whose summary read fine but whose messages hit EndOfFile). With a
    quiet previous handler the stop is always the orderly one. Installed at the start of the
    set-up, before ``rclpy.init``: a SIGINT then is kept (``_EARLY_SIGINT``) and stops the
    process once the context exists.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_quiet_sigint)


def _on_quiet_sigint(signum, _frame) -> None:
    _EARLY_SIGINT.append(signum)
    # the real-time stop deadline runs from the signal (lct_ff.realtime.RealtimeProcess.
    # request_stop): a no-op in a process that did not configure real time
    PROCESS.request_stop()


#: SIGINTs the quiet handler took (:func:`_quiet_python_sigint`): one that came before
#: ``rclpy.init`` installed its own handler stops the process once the context exists
_EARLY_SIGINT: list[int] = []


def _teardown(nodes) -> None:
    # lazy: rclpy is slow to import; only _teardown() needs it
    import rclpy
    for node in nodes:
        try:
            node.close()
        finally:
            node.destroy_node()
    rclpy.try_shutdown()


def main_for(node_cls):
    """A console-script ``main`` for one node class."""
    def main(argv: list[str] | None = None) -> int:
        return run_nodes([node_cls], argv)
    main.__doc__ = f'Run the {node_cls.NODE_NAME} node (``ros2 run lct_ff {node_cls.NODE_NAME}``).'
    return main
