"""Real-time scheduling of chosen threads of a process (Linux): policy, memory locking, a watchdog.

No ROS here: the node framework reads its parameters (``thread_priority``, ``lock_memory``,
``cpu_affinity``) and hands them to :meth:`RealtimeProcess.configure`; the HIL emulator uses it
directly. docs/realtime.md is the user's side (permissions, what is real-time and why).

- Per thread, never per process: only the threads that *adopt* the policy
  (:meth:`RealtimeProcess.adopt_current_thread`, or :meth:`~RealtimeProcess.adopt` with a
  native thread id) run ``SCHED_FIFO``: the executor thread that runs a node's callbacks, the
  ticker / reader threads that produce its samples, and of the middleware's only the two a
  sample or its publisher waits on (``lct_ff.ros.realtime``: Fast DDS's user-data reception
  and, one priority below, its timed-events thread, which holds a reliable writer's lock while
  it sends heartbeats). Fast DDS's asynchronous writer, discovery and shared-memory watchdog
  threads keep normal scheduling: the writer thread inheriting ``SCHED_FIFO`` from a
  whole-process policy once spun on the chain's core for minutes and starved the node of its
  own shutdown. The policy is set with ``SCHED_RESET_ON_FORK``: a thread an adopted one
  creates later (rclpy's, a library's) starts with normal scheduling instead of inheriting it.
- Refusal is not fatal: without ``CAP_SYS_NICE`` (and an ``RLIMIT_RTPRIO`` below the priority)
  or without the right to lock the memory, :meth:`RealtimeProcess.configure` returns one line
  saying what was refused and how to allow it, and everything runs on with normal scheduling.
- ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)`` only where it cannot fail later: with
  ``CAP_IPC_LOCK`` or an unlimited ``RLIMIT_MEMLOCK``. With a finite limit ``MCL_FUTURE``
  makes every later allocation beyond it fail (``mmap`` returns EAGAIN), which would crash a
  node long after start-up; that case is refused up front.
- A watchdog thread (``SCHED_FIFO`` one above the adopted threads, so a runaway cannot starve
  it; asleep between checks) samples the CPU time of the adopted threads every
  :data:`WATCHDOG_PERIOD_S`: when together they ran more than ``max_share`` (80 %) of a core
  over the last ``window_s`` (2 s) it drops them to ``SCHED_OTHER`` for good and reports it
  (:attr:`RealtimeProcess.demoted`). Linux's own guard (``kernel.sched_rt_runtime_us``) is off
  on some hosts (1000000 here), so this is the one that keeps a busy loop from owning a core.
- The stop deadline: the same thread watches ``running()`` (the ROS context); once it turns
  false, if the process still exists ``exit_deadline_s`` later, it dumps every thread's Python
  stack to stderr and ends the process (``os._exit(1)``): SIGINT ends a node within 2 s
  whatever its callbacks do. The threads keep their policy until then (the teardown runs in
  the executor thread; at normal priority on a loaded host it outlasted the deadline).
"""
from __future__ import annotations

from dataclasses import dataclass
import faulthandler
import os
import resource
import sys
import threading
import time

from lct_ff.errors import LctFfError

__all__ = ['CAP_IPC_LOCK', 'CAP_SYS_NICE', 'RealtimeConfig', 'RealtimeProcess', 'PROCESS',
           'fastdds_event_threads', 'fastdds_user_data_threads', 'has_capability',
           'parse_cpu_list', 'thread_names', 'thread_policy']

CAP_IPC_LOCK = 14
CAP_SYS_NICE = 23

#: SCHED_FIFO, not inherited by the threads (or processes) the thread creates
FIFO_NO_INHERIT = os.SCHED_FIFO | getattr(os, 'SCHED_RESET_ON_FORK', 0) \
    if hasattr(os, 'SCHED_FIFO') else 0

#: the watchdog's sampling period (s)
WATCHDOG_PERIOD_S = 0.1

POLICY_NAMES = {0: 'SCHED_OTHER', 1: 'SCHED_FIFO', 2: 'SCHED_RR', 3: 'SCHED_BATCH',
                5: 'SCHED_IDLE', 6: 'SCHED_DEADLINE', 7: 'SCHED_EXT'}

#: how to allow what was refused (one line, in the refusal's text)
HOW_TO_ALLOW = ("To allow it: 'USER - rtprio 99' and 'USER - memlock unlimited' in "
                "/etc/security/limits.conf (then log in again), or a container run with "
                "--cap-add=sys_nice --cap-add=ipc_lock (or --ulimit rtprio=99 --ulimit "
                "memlock=-1); to silence it: thread_priority:=0 lock_memory:=false")


def parse_cpu_list(text: str, what: str = 'cpu_affinity') -> tuple[int, ...]:
    """``""`` -> ``()`` (no pinning); ``"1"``, ``"0,2-3"`` -> ``(1,)``, ``(0, 2, 3)``.

    Raises :class:`LctFfError` naming ``what`` and the text when it is not such a list.
    """
    text = str(text).strip()
    if not text:
        return ()
    cpus: set[int] = set()
    try:
        for part in text.split(','):
            lo, dash, hi = part.strip().partition('-')
            if dash and not hi:
                raise ValueError(part)
            lo_i, hi_i = int(lo), int(hi or lo)
            if lo_i < 0 or hi_i < lo_i:
                raise ValueError(part)
            cpus.update(range(lo_i, hi_i + 1))
    except ValueError:
        raise LctFfError(f'{what} must be empty (no pinning) or a CPU list like "1" or '
                         f'"0,2-3", got {text!r}') from None
    return tuple(sorted(cpus))


@dataclass(frozen=True)
class RealtimeConfig:
    """What a process asks for.

    Parameters
    ----------
    thread_priority : int
        ``SCHED_FIFO`` priority of the adopted threads, 1..99; 0 = normal scheduling.
    lock_memory : bool
        ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page of the process is swapped or
        reclaimed under it (a page fault in a callback costs milliseconds).
    cpu_affinity : tuple of int
        CPUs of the adopted threads (empty: the process's own mask).
    max_share : float
        Watchdog: the adopted threads together may use at most this fraction of one core...
    window_s : float
        ...over this window (s) before they are dropped to normal scheduling.
    exit_deadline_s : float
        Seconds from the shutdown request to the forced end of the process (0: none).
    """

    thread_priority: int = 0
    lock_memory: bool = False
    cpu_affinity: tuple[int, ...] = ()
    max_share: float = 0.8
    window_s: float = 2.0
    exit_deadline_s: float = 1.5

    def __post_init__(self):
        if isinstance(self.thread_priority, bool) or not isinstance(self.thread_priority, int) \
                or not 0 <= self.thread_priority <= 99:
            raise LctFfError(f'thread_priority must be an integer 0..99 (0 = normal '
                             f'scheduling), got {self.thread_priority!r}')
        if not 0.0 < self.max_share <= 1.0:
            raise LctFfError(f'max_share must be within (0, 1], got {self.max_share}')
        if not WATCHDOG_PERIOD_S < self.window_s <= 60.0:
            raise LctFfError(f'window_s must be within {WATCHDOG_PERIOD_S}..60 s, got '
                             f'{self.window_s}')
        if not 0.0 <= self.exit_deadline_s <= 60.0:
            raise LctFfError(f'exit_deadline_s must be within 0..60 s, got '
                             f'{self.exit_deadline_s}')
        if any(c < 0 for c in self.cpu_affinity):
            raise LctFfError(f'cpu_affinity must name CPUs >= 0, got {self.cpu_affinity}')


def has_capability(cap: int) -> bool:
    """Is ``cap`` in this process's effective set (``/proc/self/status`` CapEff)?"""
    try:
        with open('/proc/self/status') as f:
            for line in f:
                if line.startswith('CapEff:'):
                    return bool(int(line.split()[1], 16) >> cap & 1)
    except (OSError, ValueError, IndexError):
        pass
    return False


def _stat_fields(tid: int, pid: int | str = 'self') -> list[str] | None:
    """Fields of ``/proc/<pid>/task/<tid>/stat`` after the command name (field 3 first)."""
    try:
        with open(f'/proc/{pid}/task/{tid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return None


def thread_policy(tid: int, pid: int | str = 'self') -> tuple[str, int] | None:
    """``(policy name, real-time priority)`` of a thread (``('SCHED_FIFO', 50)``), from
    ``/proc`` (fields 40 and 41 of ``stat``); None when the thread is gone."""
    fields = _stat_fields(tid, pid)
    if fields is None:
        return None
    policy, prio = int(fields[38]), int(fields[37])
    return POLICY_NAMES.get(policy, str(policy)), prio


def thread_names(pid: int | str = 'self') -> dict[int, str]:
    """``{tid: name}`` of every thread of a process (``/proc/<pid>/task/*/comm``)."""
    out = {}
    try:
        tids = os.listdir(f'/proc/{pid}/task')
    except OSError:
        return out
    for t in tids:
        try:
            with open(f'/proc/{pid}/task/{t}/comm') as f:
                out[int(t)] = f.read().strip()
        except OSError:
            pass
    return out


#: Fast DDS's default port mapping (RTPS: PB + DG * domain + d1/d3 + PG * participant id)
RTPS_PORT_BASE, RTPS_DOMAIN_GAIN, RTPS_PARTICIPANT_GAIN = 7400, 250, 2
RTPS_META_UNICAST_OFFSET, RTPS_USER_UNICAST_OFFSET = 10, 11


def fastdds_user_data_threads(domain_id: int, pid: int | str = 'self') -> list[int]:
    """Threads of a process that receive Fast DDS *user data* (the topics' samples).

    Fast DDS names each reception thread after its port (``dds.udp.18411``, ``dds.shm.18411``).
    With the default port mapping a participant's user-data unicast port is
    ``7400 + 250 * domain + 11 + 2 * participant_id`` and its discovery (metatraffic) port the
    even one below it; only the former carry samples. Every other Fast DDS thread (discovery
    reception, ``dds.ev`` timed events, ``dds.asyn`` writer, ``dds.shm.wdog``) is left out; a
    profile with other port parameters matches nothing (the executor is still real-time).
    """
    base = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * int(domain_id) + RTPS_USER_UNICAST_OFFSET
    out = []
    for tid, name in thread_names(pid).items():
        kind, _, port = name.rpartition('.')
        if kind in ('dds.udp', 'dds.shm') and port.isdigit():
            offset = int(port) - base
            if offset >= 0 and offset % RTPS_PARTICIPANT_GAIN == 0 and offset < 2 * 120:
                out.append(tid)
    return sorted(out)


def fastdds_event_threads(pid: int | str = 'self') -> list[int]:
    """Fast DDS's timed-events threads (``dds.ev.<n>``) of a process."""
    return sorted(t for t, n in thread_names(pid).items() if n.startswith('dds.ev.'))


def thread_cpu_ns(tid: int) -> int | None:
    """Nanoseconds thread ``tid`` of this process has run (``schedstat``; ``stat`` ticks as a
    fallback); None when it is gone."""
    try:
        with open(f'/proc/self/task/{tid}/schedstat') as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        fields = _stat_fields(tid)
        if fields is None:
            return None
        return (int(fields[11]) + int(fields[12])) * 1_000_000_000 // os.sysconf('SC_CLK_TCK')


#: mlockall flags (linux/mman.h)
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
#: glibc mallopt parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4


def _mlockall() -> None:
    """Lock every page of the process, now and later, as it is touched (``MCL_ONFAULT``).

    Without ``MCL_ONFAULT`` the kernel also populates every mapping at once: a node's resident
    memory went from 72 to 298 MB (thread stacks, Fast DDS's preallocated pools, Python's
    arenas; six such processes on a bench), for pages no callback ever touches. With it, what
    the node has touched stays resident and is never reclaimed or swapped; a page first touched
    later costs one minor fault. Kernels before 4.4 refuse the flag (EINVAL): then the plain
    form.
    """
    # lazy: ctypes takes ~5 ms to import; only _mlockall() needs it
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) != 0 and not (
            ctypes.get_errno() == 22 and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0):
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))
    # glibc: memory freed stays in the heap (never trimmed back to the kernel) and no block
    # is served by its own mmap, so once the node has warmed up an allocation in a callback
    # (numpy's arrays) reuses locked pages instead of faulting in fresh ones, each of which
    # may wait for the kernel to reclaim memory (the usual real-time Linux recipe)
    mallopt = getattr(libc, 'mallopt', None)
    if mallopt is not None:
        mallopt(M_TRIM_THRESHOLD, -1)
        mallopt(M_MMAP_MAX, 0)


def _set_thread_name(name: str) -> None:
    """The calling thread's kernel name (``comm``, 15 bytes; Linux ``PR_SET_NAME``)."""
    try:
        # lazy: ctypes takes ~5 ms to import; only _set_thread_name() needs it
        import ctypes
        ctypes.CDLL(None).prctl(15, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _limit_text(value: int) -> str:
    return 'unlimited' if value == resource.RLIM_INFINITY else str(value)


class RealtimeProcess:
    """The real-time state of this process: which threads adopted the policy, the watchdog.

    One per process (:data:`PROCESS`). Threads adopt the policy whenever they start
    (before or after :meth:`configure`); :meth:`configure` applies it to those already there
    and to those that come later, locks the memory and starts the watchdog.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self.config: RealtimeConfig | None = None
        #: adopted threads: ``{tid: role}``
        self.threads: dict[int, str] = {}
        self._below: dict[int, int] = {}
        #: the policy is in force for adopted threads (configured, allowed, not demoted)
        self.active = False
        self.refused: list[str] = []
        self.locked_memory = False
        #: the watchdog's reason when it dropped the threads to normal scheduling
        self.demoted: str | None = None
        self.peak_share = 0.0
        self._watchdog: threading.Thread | None = None
        self._running = None
        self._stop = threading.Event()
        self._on_demote = None
        self._stop_requested_at: float | None = None

    # ------------------------------------------------------------------ threads
    def adopt_current_thread(self, role: str) -> None:
        """The calling thread runs the process's real-time work (callbacks, samples)."""
        self.adopt(threading.get_native_id(), role)

    def adopt(self, tid: int, role: str, below: int = 0) -> None:
        """Thread ``tid`` runs real-time work: ``below`` priority levels under the
        configured one (at least 1)."""
        with self._lock:
            self.threads[int(tid)] = role
            self._below[int(tid)] = int(below)
            if self.active:
                self._apply(int(tid))

    def _apply(self, tid: int) -> None:
        cfg = self.config
        prio = max(1, cfg.thread_priority - self._below.get(tid, 0))
        try:
            if cfg.cpu_affinity:
                os.sched_setaffinity(tid, cfg.cpu_affinity)
            # RESET_ON_FORK: a thread this one creates later (rclpy's, Fast DDS's, a
            # library's) starts with normal scheduling instead of inheriting SCHED_FIFO
            os.sched_setscheduler(tid, FIFO_NO_INHERIT, os.sched_param(prio))
        except ProcessLookupError:             # a thread that ended meanwhile
            pass

    def _normal(self, tid: int) -> None:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass

    def live_threads(self) -> dict[int, str]:
        """The adopted threads still running."""
        names = thread_names()
        with self._lock:
            return {t: r for t, r in self.threads.items() if t in names}

    # ------------------------------------------------------------------ set-up
    def configure(self, config: RealtimeConfig, running=None, on_demote=None) -> str | None:
        """Apply ``config``; returns None when all of it was granted, else one line saying
        what was refused and how to allow it (the caller logs it as a warning).

        ``running``: a callable that turns False once the process is asked to stop (the stop
        deadline; None: no deadline). ``on_demote(text)`` is called (from the watchdog thread)
        when the watchdog drops the threads to normal scheduling.
        """
        with self._lock:
            self.config = config
            self._running = running
            self._on_demote = on_demote
            refused = []
            if config.cpu_affinity:
                allowed = os.sched_getaffinity(0)
                if not set(config.cpu_affinity) <= allowed:
                    raise LctFfError(
                        f'cpu_affinity {",".join(map(str, config.cpu_affinity))}: CPU(s) '
                        f'{sorted(set(config.cpu_affinity) - allowed)} are not available to '
                        f'this process (allowed: {sorted(allowed)})')
            if config.lock_memory:
                soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
                if not (has_capability(CAP_IPC_LOCK) or soft == resource.RLIM_INFINITY):
                    refused.append(f'mlockall (no CAP_IPC_LOCK and RLIMIT_MEMLOCK '
                                   f'{_limit_text(soft)} bytes, not unlimited)')
                else:
                    try:
                        _mlockall()
                        self.locked_memory = True
                    except OSError as exc:
                        refused.append(f'mlockall ({exc.strerror})')
            if config.thread_priority:
                tid = threading.get_native_id()
                try:
                    # probe on the calling thread, then put its policy back
                    before = os.sched_getscheduler(tid), os.sched_getparam(tid)
                    os.sched_setscheduler(tid, os.SCHED_FIFO,
                                          os.sched_param(config.thread_priority))
                    os.sched_setscheduler(tid, *before)
                    self.active = True
                except (PermissionError, OSError) as exc:
                    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
                    refused.append(f'SCHED_FIFO priority {config.thread_priority} '
                                   f'({exc.strerror or exc}: no CAP_SYS_NICE and '
                                   f'RLIMIT_RTPRIO {_limit_text(soft)})')
            if self.active:
                for t in list(self.threads):
                    self._apply(t)
            elif config.cpu_affinity:
                for t in list(self.threads):
                    try:
                        os.sched_setaffinity(t, config.cpu_affinity)
                    except ProcessLookupError:
                        pass
            self.refused = refused
        if self.active or running is not None:
            self._start_watchdog()
        if not refused:
            return None
        return (f'real time refused: {"; ".join(refused)}; running with '
                f'{"normal scheduling" if not self.active else "the rest granted"}. '
                f'{HOW_TO_ALLOW}')

    def report(self) -> str:
        """One phrase for ``/diagnostics`` and logs."""
        cfg = self.config
        if cfg is None or (not cfg.thread_priority and not cfg.lock_memory):
            return 'off (normal scheduling)'
        parts = []
        if self.demoted:
            parts.append(f'dropped to SCHED_OTHER by the watchdog ({self.demoted})')
        elif self.active:
            roles = sorted(set(self.live_threads().values()))
            parts.append(f'SCHED_FIFO {cfg.thread_priority} on {", ".join(roles) or "no"} '
                         f'thread(s)')
        elif cfg.thread_priority:
            parts.append('SCHED_FIFO refused')
        if cfg.lock_memory:
            parts.append('memory locked' if self.locked_memory else 'memory lock refused')
        return '; '.join(parts)

    # ------------------------------------------------------------------ watchdog
    def demote(self, reason: str) -> None:
        """Drop every adopted thread to ``SCHED_OTHER`` (for good: later ones stay normal)."""
        with self._lock:
            was = self.active
            self.active = False
            if self.demoted is None:
                self.demoted = reason
            for t in list(self.threads):
                self._normal(t)
        if was and self._on_demote is not None:
            try:
                self._on_demote(reason)
            except Exception:  # noqa: BLE001 - reporting must not stop the watchdog
                pass

    def _start_watchdog(self) -> None:
        if self._watchdog is not None:
            return
        self._watchdog = threading.Thread(target=self._watch, name='rt-watchdog', daemon=True)
        self._watchdog.start()

    def _watch(self) -> None:
        cfg = self.config
        _set_thread_name('rt-watchdog')           # as top -H and /proc show it
        if self.active:
            try:                                   # above the threads it watches
                os.sched_setscheduler(0, FIFO_NO_INHERIT,
                                      os.sched_param(min(99, cfg.thread_priority + 1)))
            except OSError:
                pass
        n_window = max(1, round(cfg.window_s / WATCHDOG_PERIOD_S))
        history: list[tuple[float, int]] = []       # (monotonic s, CPU ns of the threads)
        stop_at = None
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += WATCHDOG_PERIOD_S
            self._stop.wait(max(0.0, next_t - time.monotonic()))
            now = time.monotonic()
            requested = self._stop_requested_at
            if stop_at is None and requested is not None and cfg.exit_deadline_s:
                stop_at = requested + cfg.exit_deadline_s        # from the signal itself
            if stop_at is None and self._running is not None and not self._running():
                # the stop: the process has exit_deadline_s to end on its own. Its threads
                # keep their policy meanwhile: the teardown (destroying the node's entities)
                # runs in the executor thread and, at normal priority on a loaded host, took
                # longer than the deadline
                stop_at = now + cfg.exit_deadline_s if cfg.exit_deadline_s else None
                if stop_at is None:
                    return
            if stop_at is not None:
                if now >= stop_at:
                    self._force_exit()
                continue
            if not self.active:
                history.clear()
                continue
            with self._lock:
                tids = list(self.threads)
            total = sum(ns for ns in map(thread_cpu_ns, tids) if ns is not None)
            history.append((now, total))
            if len(history) > n_window + 1:
                del history[0]
            if len(history) == n_window + 1:
                (t0, c0), (t1, c1) = history[0], history[-1]
                share = (c1 - c0) * 1e-9 / max(t1 - t0, 1e-9)
                self.peak_share = max(self.peak_share, share)
                if share > cfg.max_share:
                    self.demote(f'its real-time threads used {100 * share:.0f} % of a core '
                                f'for {t1 - t0:.1f} s, limit {100 * cfg.max_share:.0f} %')
                    history.clear()

    def request_stop(self) -> None:
        """The process was asked to stop (SIGINT): the stop deadline runs from now, even
        before the ROS context is shut down (rclpy does that in a thread of normal priority,
        which a loaded host can hold up). Safe to call from a signal handler."""
        if self._stop_requested_at is None:
            self._stop_requested_at = time.monotonic()

    def demote_quietly(self) -> None:
        """At shutdown: every adopted thread to normal scheduling (no report)."""
        with self._lock:
            self.active = False
            for t in list(self.threads):
                self._normal(t)

    def _force_exit(self) -> None:
        print(f'{os.path.basename(sys.argv[0] or "node")} (pid {os.getpid()}): did not end '
              f'within {self.config.exit_deadline_s:g} s of the shutdown request; ending it '
              f'now (exit status 1). Stacks of its threads:', file=sys.stderr, flush=True)
        try:
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        finally:
            os._exit(1)

    def stop_watchdog(self) -> None:
        """End the watchdog (the process ends normally)."""
        self._stop.set()


#: this process's real-time state
PROCESS = RealtimeProcess()
