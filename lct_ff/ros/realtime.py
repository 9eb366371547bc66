"""The real-time parameters of the gyro-to-FSM chain's nodes, and their wiring to the process.

Every chain node (gyro_driver, gyro_calibrator, attitude_propagator, fsm_commander,
optical_head, pat) and adcs_source (its updates reset the propagator; in simulation its truth
stream is the plant) declares :data:`REALTIME_PARAMS` (read-only, like ros2_control's
controller manager): ``thread_priority`` (default 50: ``SCHED_FIFO``), ``lock_memory`` (default
true: ``mlockall``), ``cpu_affinity`` (default empty: no pinning). :func:`start_realtime`
(called by the runner once the nodes and the executor exist, from the thread that will spin
them) makes that thread and the nodes' ticker / reader threads real-time
(:mod:`lct_ff.realtime`: per thread), and of Fast DDS's threads the two the chain waits on: the
user-data reception (it hands each sample to the executor) and, one priority below, the
timed-events thread (it holds a reliable writer's lock while it sends heartbeats: at normal
priority, preempted by other load while holding it, it stalled the publishing callbacks for
15-35 ms). It logs one WARN line when the host refuses and one INFO line with what it got, and
puts the state on ``/diagnostics`` (:func:`realtime_status`: key ``realtime``; ERROR for good
once the watchdog has dropped the threads to normal scheduling). Several nodes in one process
(composed) share one policy: the highest priority asked for, the memory locked if any asks, the
first affinity given.
"""
from __future__ import annotations

from dataclasses import replace
import os

from diagnostic_msgs.msg import KeyValue

from lct_ff.errors import LctFfError
from lct_ff.realtime import (
    PROCESS,
    RealtimeConfig,
    fastdds_event_threads,
    fastdds_user_data_threads,
    parse_cpu_list,
)
from lct_ff.ros.diagnostics import ERROR
from lct_ff.ros.params import Param, ParameterStartupError

#: default SCHED_FIFO priority of the chain's callback threads (ros2_control's default too);
#: below the kernel's own threaded interrupts (50 with PREEMPT_RT) is not needed on a
#: non-RT kernel, and it leaves 51..99 to anything more urgent on the host
DEFAULT_THREAD_PRIORITY = 50

def realtime_params(priority: int = DEFAULT_THREAD_PRIORITY, lock_memory: bool = True) -> list:
    """The three real-time parameters, with a node's own defaults."""
    return [
        Param('thread_priority', int(priority),
              'SCHED_FIFO priority of the threads that run this node\'s callbacks and produce '
              'its samples (and of the middleware\'s reception and timed-events threads, '
              'not its others); 0 = normal scheduling. Refused without CAP_SYS_NICE or an '
              'rtprio limit (one warning; the node runs on): docs/realtime.md.',
              min_value=0, max_value=99, read_only=True),
        Param('lock_memory', bool(lock_memory),
              'Lock the process memory (mlockall MCL_CURRENT|MCL_FUTURE|MCL_ONFAULT): no page '
              'fault or swap-in in a callback. Refused without CAP_IPC_LOCK or an unlimited '
              'memlock limit.', read_only=True),
        Param('cpu_affinity', '',
              'CPUs of the real-time threads ("1", "0,2-3"); empty = no pinning (the process '
              'mask).', read_only=True),
    ]


#: the chain's nodes and adcs_source
REALTIME_PARAMS = realtime_params()

#: the recorder: below the chain (it never delays a chain thread), but not at normal
#: priority, where a recorder preempted by other load while it holds a shared-memory port's
#: lock stalled the chain's writers (14-30 % of the commands withheld beside two CPU hogs,
#: none without the recorder); its memory is not locked (its buffers come and go)
OBSERVER_REALTIME_PARAMS = realtime_params(DEFAULT_THREAD_PRIORITY - 10, lock_memory=False)

REALTIME_NAMES = frozenset(p.name for p in REALTIME_PARAMS)


def realtime_config(nodes) -> RealtimeConfig | None:
    """The process's :class:`RealtimeConfig` from the nodes that declare the parameters
    (None: none does). A bad ``cpu_affinity`` raises :class:`ParameterStartupError`."""
    asking = [n for n in nodes if n.has_parameter('thread_priority')]
    if not asking:
        return None
    prio = max(int(n.get_parameter('thread_priority').value) for n in asking)
    lock = any(bool(n.get_parameter('lock_memory').value) for n in asking)
    affinity: tuple[int, ...] = ()
    for n in asking:
        try:
            cpus = parse_cpu_list(n.get_parameter('cpu_affinity').value,
                                  f"parameter 'cpu_affinity' of {n.get_name()}")
        except LctFfError as exc:
            raise ParameterStartupError(str(exc)) from None
        affinity = affinity or cpus
    try:
        return RealtimeConfig(thread_priority=prio, lock_memory=lock, cpu_affinity=affinity)
    except LctFfError as exc:
        raise ParameterStartupError(str(exc)) from None


def start_realtime(nodes, context, config: RealtimeConfig | None = None,
                   force_exit: bool = True) -> str | None:
    """Apply the nodes' real-time parameters to this process (see the module docstring).

    Call from the thread that spins the executor, after the nodes and the executor exist (the
    middleware's threads are all started by then and keep normal scheduling). Returns the
    process's report, or None when no node asks for real time.
    """
    config = config if config is not None else realtime_config(nodes)
    if config is None:
        return None
    if not force_exit:
        # a process with an observer (the recorder closing its bag): no forced end, which
        # could cut the bag's summary short
        config = replace(config, exit_deadline_s=0.0)
    logger = nodes[0].get_logger()
    asking = [n for n in nodes if n.has_parameter('thread_priority')]

    def on_demote(text: str) -> None:
        logger.error(f'real-time watchdog: {text}; its threads now run with normal '
                     f'scheduling (the chain may miss deadlines: find the busy callback)')

    PROCESS.adopt_current_thread('executor')
    # the thread that receives the chain's samples and hands them to the executor (Fast DDS's
    # user-data reception; not its discovery, event, writer or watchdog threads)
    for tid in fastdds_user_data_threads(domain_id()):
        PROCESS.adopt(tid, 'dds-user-data-receive')
    # one below the chain: it holds a reliable writer's lock while it sends heartbeats; at
    # normal priority, preempted by other load while holding it, it stalled the callbacks
    # that publish (priority inversion: docs/realtime.md)
    for tid in fastdds_event_threads():
        PROCESS.adopt(tid, 'dds-timed-events', below=1)
    try:
        warning = PROCESS.configure(config, running=context.ok, on_demote=on_demote)
    except LctFfError as exc:
        raise ParameterStartupError(str(exc)) from None
    if warning:
        logger.warning(warning)
    for n in asking:
        n.realtime_status = realtime_status
    report = PROCESS.report()
    logger.info(f'real time: {report}')
    return report


def domain_id() -> int:
    """This process's ROS domain (``ROS_DOMAIN_ID``, 0 when unset)."""
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    return int(text) if text.isdigit() else 0


def realtime_status(level, message: str, kv: list):
    """Merge the process's real-time state into a node's ``/diagnostics`` status: key
    ``realtime``; ERROR (for good) once the watchdog dropped the threads to normal
    scheduling."""
    kv.append(KeyValue(key='realtime', value=PROCESS.report()))
    kv.append(KeyValue(key='realtime/peak_core_share', value=f'{PROCESS.peak_share:.3f}'))
    if PROCESS.demoted:
        return ERROR, (f'real-time watchdog: {PROCESS.demoted}; dropped to normal scheduling; '
                       f'{message}')
    return level, message
