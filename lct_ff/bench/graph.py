"""The bench run: node processes launched and placed, the monitor spun, the common epoch set.

:class:`BenchOptions` says what was asked for; :class:`BenchGraph` merges the parameters
(:mod:`lct_ff.bench.config`), starts every node of the graph as its own process (or all in one,
``composed``) with the chain's processes on their CPUs (:func:`placement`), waits until the graph
has formed, brings the managed (lifecycle) nodes up through configure and activate, sets the
common epoch on the sources, runs, drains, and stops every process with SIGINT.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import gc
import importlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time

from lct_ff.bench.config import (
    GRAPH,
    GRAPH_ENDPOINTS,
    NODE_ENDPOINTS,
    SOURCES,
    config_dir,
    declared_only,
    graph_endpoints,
    merged_parameters,
    reference_rate_for,
    write_ros_yaml,
)
from lct_ff.bench.load import CompetingLoad
from lct_ff.bench.monitor import Monitor
from lct_ff.bench.proc import stop_all
from lct_ff.env import apply_safe_defaults
from lct_ff.errors import LctFfError
from lct_ff.realtime import RealtimeConfig, RealtimeProcess, fastdds_user_data_threads
from lct_ff.ros.runner import (
    OBSERVER_NODES,
    PARENT_PID_ENV,
    CpuWakeupLatency,
    available_cpus,
    pin_process,
)
from lct_ff.ros.topics import normalize_namespace

__all__ = ['CHAIN_ONE_CORE_MAX_HZ', 'BenchGraph', 'BenchOptions', 'placement']


@dataclass
class BenchOptions:
    """What ``lct-ff bench`` was asked for (None: take it from the config file)."""

    config: Path | None = None
    duration_s: float | None = None
    rate_hz: float | None = None
    composed: bool = False
    executor: str = 'events'
    #: the chain nodes' ``thread_priority`` parameter (NodeSpec.chain: SCHED_FIFO of the
    #: threads that run their callbacks, lct_ff.ros.realtime); 0 = normal scheduling; None =
    #: the nodes' default (50) or the config file's
    rt_priority: int | None = None
    #: CPU-bound processes at normal priority run beside the graph for the run (the load
    #: benchmark, :class:`lct_ff.bench.load.CompetingLoad`); 0 = none
    competing_load: int = 0
    #: CPUs of the chain's processes: 'auto' (see :func:`placement`), 'none', or a list
    #: such as '1' or '2-3'; the other nodes get the remaining allowed CPUs
    chain_cpus: str = 'auto'
    #: CPU wake-up latency limit (us) the bench holds while it runs (Linux PM QoS,
    #: :class:`lct_ff.ros.runner.CpuWakeupLatency`; 0: idle CPUs poll); None: no request
    cpu_wakeup_latency_us: int | None = 0
    #: the chain's nodes yield the CPU after each sample they pass on
    #: (:func:`lct_ff.ros.timing.hand_off`); False starts them with ``--no-handoff``
    handoff: bool = True
    lead_s: float | None = None
    startup_timeout_s: float = 90.0
    run_dir: Path | None = None
    #: ROS namespace of every node and topic of the run (``/`` = the root); two benches in
    #: one domain need two namespaces
    namespace: str = '/'
    offline: bool = True
    specs: list = field(default_factory=lambda: list(GRAPH))
    extra_overrides: dict = field(default_factory=dict)
    quiet: bool = False
    #: topics the bench process watches (None: all); fewer leave more CPU to the graph
    monitor_topics: tuple | None = None
    #: bench hooks by summary key (e.g. ``{'hil': lct_ff.bench.hil.HilEmulation()}``): objects
    #: with ``prepare(params, duration_s, run_dir)`` (before the nodes start; may edit the node
    #: parameters in place), ``set_epoch(epoch_ns)``, ``stop() -> dict`` (after the nodes) and
    #: ``summarise(msgs, t0_ns, t1_ns) -> dict`` (stored under the key); an optional
    #: ``LEAD_S`` lengthens the time from fixing the epoch to the epoch
    hooks: dict = field(default_factory=dict)


def _log(opts: BenchOptions, text: str) -> None:
    if not opts.quiet:
        print(text, file=sys.stderr, flush=True)


def _child_env(domain_id: int | None) -> dict:
    env = apply_safe_defaults(os.environ.copy())
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env[PARENT_PID_ENV] = str(os.getpid())       # the nodes end if this process dies
    return env


class BenchInterrupted(LctFfError):
    """SIGINT or SIGTERM reached the bench process: the nodes were stopped, nothing summarised."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        #: exit status of every node process once stopped (:meth:`BenchGraph.__exit__`)
        self.exit_codes: dict = {}
        super().__init__(f'interrupted by {signal.Signals(self.signum).name}: the nodes were '
                         f'stopped')

    def stopped(self, exit_codes: dict) -> None:
        """The nodes' exit codes, once they are known, into the message."""
        self.exit_codes = dict(exit_codes)
        bad = {n: c for n, c in self.exit_codes.items() if c != 0}
        self.args = (f'{self.args[0]} ({len(self.exit_codes)} processes, '
                     + (f'not all cleanly: {bad})' if bad else 'every one exited 0)'),)


def _commands(opts: BenchOptions, params_file: Path,
              rate_hz: float) -> list[tuple[str, list[str]]]:
    ros = ['--ros-args', '--params-file', str(params_file)]
    if opts.namespace.strip('/'):
        ros[1:1] = ['-r', f'__ns:={opts.namespace}']
    exe = ['--executor', opts.executor]
    # options of the chain's processes only (their real-time policy is a node parameter)
    chain_opts = [] if opts.handoff else ['--no-handoff']
    chain_cpus, other_cpus = placement(opts.chain_cpus, opts.composed, rate_hz)
    on_chain = ['--cpus', _cpu_list(chain_cpus)] if chain_cpus else []
    elsewhere = ['--cpus', _cpu_list(other_cpus)] if other_cpus else []
    if opts.composed:
        names = ','.join(f'{s.module}:{s.class_name}' for s in opts.specs)
        return [('composed', [sys.executable, '-m', 'lct_ff.nodes.composed', '--nodes', names,
                              *exe, *chain_opts, *on_chain, *ros])]
    return [(s.name, [sys.executable, '-m', s.module, *exe,
                      *((chain_opts + on_chain) if s.chain else elsewhere), *ros])
            for s in opts.specs]


#: multi-process chains at or below this gyro rate fit on one core (~27 % of it at 200 Hz;
#: at 1 kHz they need ~110 % and are left to the scheduler)
CHAIN_ONE_CORE_MAX_HZ = 250.0


#: an observer node's thread_priority below the chain's (lct_ff.ros.realtime)
OBSERVER_BELOW_CHAIN = 10


def realtime_specs(specs) -> list:
    """The nodes of ``specs`` that declare the real-time parameters (``thread_priority``:
    the chain's, and the sources that feed it; not the recorder)."""
    out = []
    for s in specs:
        params = getattr(importlib.import_module(s.module), 'PARAMS', ())
        if any(p.name == 'thread_priority' for p in params):
            out.append(s)
    return out


def _noise_hold_on_grid(gyro: dict, rate_hz: float) -> None:
    """``--rate-hz``: the gyro model's noise hold time must be a whole number of sample
    periods (0.005 s is one at 200 Hz, five at 1 kHz, none at 50 Hz); one that is not becomes
    the nearest whole number of them, at least one (the noise PSD, hence its density, stays:
    :class:`lct_ff.sim.gyro_model.GyroModelConfig`)."""
    # lazy: lct_ff.sim.gyro_model loads numpy at import; only _noise_hold_on_grid() needs it
    from lct_ff.sim.gyro_model import GyroModelConfig
    ts = float(gyro.get('noise_ts_s', GyroModelConfig.noise_ts_s))
    n = ts * rate_hz
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        gyro['noise_ts_s'] = max(1, round(n)) / rate_hz


def placement(chain_cpus: str, composed: bool, rate_hz: float) -> tuple[set, set]:
    """``(CPUs of the chain's processes, CPUs of the other nodes)``; empty sets: no pinning.

    ``'auto'``: with two or more CPUs allowed, the chain gets the last one and the other nodes
    the rest, when the chain fits on one core (composed, or multi-process at up to
    :data:`CHAIN_ONE_CORE_MAX_HZ`); otherwise nothing is pinned. ``'none'``: nothing is
    pinned. A list (``'1'``, ``'2-3'``): the chain gets those CPUs, the other nodes the rest.
    Measured on 2 cores at 200 Hz (docs/latency.md): median 1.03-1.32 ms, p99 2.3-3.9 ms (10 of
    14 runs <= 3 ms), 26.5-32 % CPU pinned, against 1.25-1.45 ms, 2.5-4.1 ms (3 of 8) and
    31-36 % unpinned. The bench process itself moves to the other CPUs while it watches.
    """
    allowed = set(os.sched_getaffinity(0))
    if chain_cpus == 'none':
        return set(), set()
    if chain_cpus == 'auto':
        if len(allowed) < 2 or (not composed and rate_hz > CHAIN_ONE_CORE_MAX_HZ):
            return set(), set()
        chain = {max(allowed)}
    else:
        chain = available_cpus(chain_cpus, '--chain-cpus')
    return chain, allowed - chain


def _cpu_list(cpus: set) -> str:
    return ','.join(map(str, sorted(cpus)))


class BenchGraph:
    """The running graph of one bench run: node processes, the monitor, the common epoch.

    Use as a context manager (``with BenchGraph(opts) as g: g.run_until(...)``); leaving it
    stops every process with SIGINT (bounded wait) and shuts the monitor down. Tests use
    :meth:`kill` / :meth:`start` to restart one node mid-run.
    """

    #: seconds a node has after SIGINT before it is killed (and reported as killed); a chain
    #: node ends itself 1.5 s after the request at the latest (lct_ff.realtime's deadline)
    stop_timeout_s = 5.0

    def __init__(self, opts: BenchOptions):
        apply_safe_defaults(observer=True)      # this process monitors; its nodes are chain's
        self.opts = opts
        bench_file = Path(opts.config) if opts.config else config_dir() / 'bench.yaml'
        if not bench_file.is_file():
            raise LctFfError(f'bench config {bench_file} does not exist')
        overrides: dict = {k: dict(v) for k, v in opts.extra_overrides.items()}
        if opts.rate_hz is not None:
            if not 10.0 <= opts.rate_hz <= 1000.0:
                raise LctFfError(f'--rate-hz must be within 10..1000 Hz, got {opts.rate_hz}')
            overrides.setdefault('gyro_driver', {})['rate_hz'] = float(opts.rate_hz)
            overrides.setdefault('adcs_source', {})['reference_rate_hz'] = \
                reference_rate_for(float(opts.rate_hz))
        if opts.rt_priority is not None:
            if not 0 <= opts.rt_priority <= 99:
                raise LctFfError(f'--rt-priority must be within 0..99 (0 = off), got '
                                 f'{opts.rt_priority}')
            for spec in realtime_specs(opts.specs):
                # the same parameter a user sets with ros2 run -p; an observer (the recorder)
                # keeps its place below the chain
                below = OBSERVER_BELOW_CHAIN if spec.name in OBSERVER_NODES else 0
                overrides.setdefault(spec.name, {})['thread_priority'] = (
                    max(1, int(opts.rt_priority) - below) if opts.rt_priority else 0)
        if not 0 <= opts.competing_load <= 64:
            raise LctFfError(f'--competing-load must be within 0..64 processes, got '
                             f'{opts.competing_load}')
        self.wakeup = None
        if opts.cpu_wakeup_latency_us is not None:
            self.wakeup = CpuWakeupLatency(opts.cpu_wakeup_latency_us)
        self.wakeup_report = 'CPU wake-up latency: kernel default (no request)'
        self.wakeup_held = False
        self.params = merged_parameters(bench_file, opts.specs, overrides)
        if opts.rate_hz is not None:
            _noise_hold_on_grid(self.params.get('gyro_driver', {}), float(opts.rate_hz))
        # lazy: lct_ff.bench.pointing loads numpy at import; only __init__() needs it
        from lct_ff.bench.pointing import link_parameters
        link_parameters(self.params)         # the optical head's reading grid
        # lazy: lct_ff.bench.calibration loads numpy at import; only __init__() needs it
        from lct_ff.bench.calibration import apply_calibration
        # the commander's mounting and the gyro's static calibration: from the bench's
        # calibration file (made by lct-ff calibrate bench on these devices), never the truth
        self.calibration = apply_calibration(self.params, bench_file)
        bench = self.params.pop('bench')
        self.rate_hz = float(self.params.get('gyro_driver', {}).get('rate_hz', 200.0))
        # checked now: a bad --chain-cpus must fail before any process starts
        self.placement = placement(opts.chain_cpus, opts.composed, self.rate_hz)
        self._own_mask: set | None = None  # this process's CPUs while it watches elsewhere
        self.duration_s = float(opts.duration_s if opts.duration_s is not None
                                else bench.get('duration_s', 45.0))
        if not 1.0 <= self.duration_s <= 24 * 3600:
            raise LctFfError(f'duration must be within 1 s .. 24 h, got {self.duration_s}')
        self.lead_s = float(opts.lead_s if opts.lead_s is not None else bench.get('lead_s', 1.0))
        self.lead_s = max([self.lead_s] + [float(getattr(h, 'LEAD_S', 0.0))
                                           for h in opts.hooks.values()])
        opts.namespace = normalize_namespace(opts.namespace)
        self.run_dir = Path(opts.run_dir or tempfile.mkdtemp(prefix='lct_ff_bench_'))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict = {}
        self.load = None            # the competing load (opts.competing_load)
        self.exit_codes: dict = {}

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> BenchGraph:
        # lazy: rclpy is slow to import; only __enter__() needs it
        import rclpy

        # lazy: rclpy is slow to import; only __enter__() needs it
        from rclpy.experimental import EventsExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        # SIGINT/SIGTERM end the run in order (spin_until raises BenchInterrupted, __exit__
        # stops the nodes), also when the shell started the bench with SIGINT ignored (a
        # background job): installed after rclpy's, which would only shut the context down
        self.signalled = None
        self._old_handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._on_signal)
        names = {spec.name for spec in self.opts.specs}
        # the optical head's topics only when it runs (else they would count as lost)
        absent = [t for n, extra in NODE_ENDPOINTS.items() if n not in names for t in extra
                  if t not in GRAPH_ENDPOINTS]
        self.monitor = Monitor(self.context, self.opts.monitor_topics, self.opts.namespace,
                               exclude=absent)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.monitor.node)
        self._monitor_rt = None              # real-time for the run: _monitor_realtime
        self.epoch_ns = self.end_ns = None
        self.foreign: dict[str, set] = {}
        self.hook_stats: dict = {}
        self._hooks_started: list = []
        _log(self.opts, f'bench: run dir {self.run_dir}; '
                        f'{"composed" if self.opts.composed else "multi-process"}, '
                        f'{self.duration_s:g} s')
        try:
            if self.wakeup is not None:
                # for the whole run, start-up included; released in __exit__
                self.wakeup_report = self.wakeup.acquire()
                self.wakeup_held = self.wakeup.held
                _log(self.opts, f'bench: {self.wakeup_report}')
            if self.opts.competing_load:
                # running before the first node starts, as a build the bench shares a host
                # with would be; bounded by the longest the run can take
                limit = self.opts.startup_timeout_s + self.lead_s + self.duration_s + 180.0
                self.load = CompetingLoad(self.opts.competing_load, limit).start()
                _log(self.opts, f'bench: {self.opts.competing_load} CPU-bound process(es) '
                                f'running beside the graph (at most {limit:g} s)')
            for key, hook in self.opts.hooks.items():
                self._hooks_started.append(key)
                hook.prepare(self.params, self.duration_s, self.run_dir)
            # the sources wait (epoch -1) until every node has joined the graph: set_epoch
            for name in self.params:
                self.params[name]['epoch_ns'] = -1
            self.params_file = write_ros_yaml(self.run_dir / 'params.yaml',
                                              declared_only(self.params, self.opts.specs),
                                              self.opts.namespace)
            self.env = _child_env(None)
            managed = [s.name for s in self.opts.specs if s.managed]
            for name, cmd in _commands(self.opts, self.params_file, self.rate_hz):
                # the managed nodes wait unconfigured (bring_up); a restart later (start())
                # takes its autostart default and comes up at once, as before
                wait = name in managed or (name == 'composed' and managed)
                self.start(name, cmd + (['-p', 'autostart:=false'] if wait else []))
            self.wait_ready(self.opts.startup_timeout_s)
            self.bring_up(managed)
            if self.placement[1]:
                # the monitor (this process) with the other nodes, off the chain's core; the
                # node processes are started, so they did not inherit this mask
                self._own_mask = os.sched_getaffinity(0)
                pin_process(self.placement[1])
            self.set_epoch(time.time_ns() + int(self.lead_s * 1e9))
        except BaseException as err:
            self.__exit__(type(err), err, err.__traceback__)
            raise
        return self

    def wait_ready(self, timeout_s: float) -> None:
        """Spin until every topic of the graph has its publishers and subscribers."""
        node = self.monitor.node

        watched = set(self.monitor.subs)
        names = {spec.name for spec in self.opts.specs}

        # composed nodes reach each other's topics directly (lct_ff.ros.inprocess): only
        # the subscribers of topics published outside the process are visible on DDS
        direct = self.opts.composed
        endpoints = graph_endpoints(names)

        ns = self.opts.namespace

        def rel(t):           # the graph's topics in the bench's namespace
            return t.lstrip('/')

        def ready():
            mine = {n for n, n_ns in node.get_node_names_and_namespaces() if n_ns == ns}
            return names <= mine and all(
                node.count_publishers(rel(t)) >= pubs
                and node.count_subscribers(rel(t)) >= (0 if direct and pubs else subs)
                + (t in watched)
                for t, (pubs, subs) in endpoints.items())
        t0 = time.monotonic()
        if not self.spin_until(ready, timeout_s):
            state = {t: (node.count_publishers(rel(t)), node.count_subscribers(rel(t)))
                     for t in endpoints}
            raise LctFfError(f'the graph did not form within {timeout_s:g} s; (publishers, '
                             f'subscribers) per topic: {state}')
        _log(self.opts, f'bench: graph formed in {time.monotonic() - t0:.1f} s')
        self.check_foreign_publishers()

    def bring_up(self, names: list[str]) -> None:
        """The managed nodes ``names`` through ``configure`` (all of them: every device
        checked before anything moves), then ``activate``, with their lifecycle services
        (:mod:`lct_ff.ros.lifecycle`). A refused transition raises :class:`LctFfError`
        with the node's log, which says why (a device absent)."""
        # lazy: rclpy is slow to import; only bring_up() needs it
        from lifecycle_msgs.msg import State, Transition

        # lazy: rclpy is slow to import; only bring_up() needs it
        from lifecycle_msgs.srv import ChangeState, GetState
        node = self.monitor.node
        clients = {n: node.create_client(ChangeState, f'{n}/change_state') for n in names}
        states = {n: node.create_client(GetState, f'{n}/get_state') for n in names}
        try:
            for label, tid, goal in (
                    ('configure', Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
                    ('activate', Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE)):
                for name, client in clients.items():
                    if not self.spin_until(client.service_is_ready, 30.0):
                        raise LctFfError(f'{name} offers no lifecycle service ({name}/'
                                         'change_state)')
                    answer, _ = self.call(client, lambda t=tid: ChangeState.Request(
                        transition=Transition(id=t)), f'{name} ({label} request)')
                    if answer.success:
                        continue
                    # a re-sent request finds the transition made (the first answer lost)
                    if self.spin_until(states[name].service_is_ready, 30.0):
                        now, _ = self.call(states[name], GetState.Request,
                                           f'{name} (state request)')
                        if now.current_state.id == goal:
                            continue
                    raise LctFfError(f'{name} refused to {label}; its log ends:\n'
                                     + self.log_text(name))
        finally:
            for client in [*clients.values(), *states.values()]:
                node.destroy_client(client)
        if names:
            _log(self.opts, f'bench: {", ".join(names)} configured and active')

    def foreign_publishers(self) -> dict[str, list[str]]:
        """Publishers of the graph's own topics that are not the graph's nodes.

        ``{topic: ['/ns/node', ...]}``: another graph on this ROS domain (a second bench in
        the same namespace, a node left running), whose samples the nodes and the monitor
        would take as this graph's. Topics no node of the graph publishes (a target set by
        hand) are not checked; a fault hook's injector is not a foreign publisher.
        """
        node = self.monitor.node
        names = {spec.name for spec in self.opts.specs}
        ns = self.opts.namespace
        allowed = {node.get_name()}          # the bench process itself (fault injectors)
        out = {}
        for t, (pubs, _subs) in graph_endpoints(names).items():
            if not pubs:
                continue
            others = sorted(
                f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                for i in node.get_publishers_info_by_topic(t.lstrip('/'))
                if not (i.node_namespace == ns and i.node_name in names | allowed))
            if others:
                out[t] = others
        return out

    def check_foreign_publishers(self) -> None:
        """Record (``self.foreign``) and report publishers of the graph's topics from outside."""
        found = self.foreign_publishers()
        for t, who in found.items():
            self.foreign.setdefault(t, set()).update(who)
        if found:
            print(f'bench: WARNING: other publishers on this graph\'s topics (ROS_DOMAIN_ID '
                  f'{self.env.get("ROS_DOMAIN_ID", "0")}, namespace {self.opts.namespace}): '
                  f'{found}; their samples mix with this run\'s. Stop them, or run with '
                  f'--namespace or another ROS_DOMAIN_ID', file=sys.stderr)

    def set_epoch(self, t_ns: int) -> None:
        """Give the sources their common epoch (a whole millisecond at or after ``t_ns``)."""
        # a whole millisecond, so every grid stamp is an exact integer of ns up to 1 kHz
        self.epoch_ns = -(-int(t_ns) // 1_000_000) * 1_000_000
        self.end_ns = self.epoch_ns + int(self.duration_s * 1e9)
        for name in self.params:
            self.params[name]['epoch_ns'] = self.epoch_ns
        names = {spec.name for spec in self.opts.specs}
        for source in (s for s in SOURCES if s in names):
            # relative: the source of this bench's namespace
            self.set_parameters(source, {'epoch_ns': self.epoch_ns}, 'the epoch request')
        for hook in self.opts.hooks.values():
            hook.set_epoch(self.epoch_ns)

    #: a request not answered within this is sent again (see :meth:`call`)
    RESEND_S = 2.0

    def call(self, client, make_request, what: str, timeout_s: float = 30.0):
        """Call the service of ``client`` with ``make_request()``; ``(answer, host ns of its
        arrival)``, or :class:`LctFfError` naming ``what`` after ``timeout_s``.

        The request is sent again every :attr:`RESEND_S` until one is answered: a server's
        answer to a client it has not yet matched is dropped (Fast DDS waits ~100 ms for the
        client's reply reader, and a loaded host can take longer to discover it), so only
        requests that are harmless twice (a parameter set to one value, a state query, a
        lifecycle transition checked by state) go through here.
        """
        futures = []
        deadline = time.monotonic() + timeout_s
        while True:
            futures.append(client.call_async(make_request()))
            wait = min(self.RESEND_S, deadline - time.monotonic())
            if self.spin_until(lambda: any(f.done() for f in futures), max(wait, 0.0)):
                answer = next(f.result() for f in futures if f.done())
                for f in futures:
                    if not f.done():
                        client.remove_pending_request(f)
                return answer, time.time_ns()
            if time.monotonic() >= deadline:
                for f in futures:
                    client.remove_pending_request(f)
                raise LctFfError(f'{what} was not answered within {timeout_s:g} s '
                                 f'({len(futures)} requests sent)')

    def set_parameters(self, name: str, params: dict, what: str | None = None,
                       timeout_s: float = 30.0, client=None) -> int:
        """Set parameters of the graph node ``name`` (relative: this bench's namespace);
        the host time (ns) the answer arrived. A refusal raises :class:`LctFfError` with the
        node's reason. ``client`` (a ``SetParameters`` client of ``name``) is reused when
        given, else made and destroyed here."""
        # lazy: rclpy is slow to import; only set_parameters() needs it
        from rcl_interfaces.srv import SetParameters

        # lazy: lct_ff.ros loads rclpy at import; only set_parameters() needs it
        from lct_ff.ros import convert
        node = self.monitor.node
        own = client is None
        if own:
            client = node.create_client(SetParameters, f'{name}/set_parameters')
        try:
            if not self.spin_until(client.service_is_ready, 30.0):
                raise LctFfError(f'{name} offers no parameter service')
            answer, t_ns = self.call(client, lambda: convert.set_parameters_request(params),
                                     f'{name} ({what or "a parameter request"})', timeout_s)
            for r in answer.results:
                if not r.successful:
                    raise LctFfError(f'{name} refused {sorted(params)}: {r.reason}')
            return t_ns
        finally:
            if own:
                node.destroy_client(client)

    def start(self, name: str, cmd: list[str] | None = None) -> None:
        """Start (or restart) the process ``name`` (its command from the graph by default)."""
        if cmd is None:
            cmd = dict(_commands(self.opts, self.params_file, self.rate_hz))[name]
        log = open(self.run_dir / f'{name}.log', 'a')
        self._logs[name] = log
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                            env=self.env)

    def kill(self, name: str, sig=signal.SIGKILL) -> int:
        """Send ``sig`` to ``name`` and wait for it (bounded)."""
        p = self.procs[name]
        p.send_signal(sig)
        return p.wait(timeout=10.0)

    def log_text(self, name: str) -> str:
        return self.log_text_full(name)[-3000:]

    def log_text_full(self, name: str) -> str:
        """The whole log of ``name`` so far (every run of it: a restart appends)."""
        log = self._logs.get(name)
        if log is not None and not log.closed:
            log.flush()
        path = self.run_dir / f'{name}.log'
        return path.read_text() if path.is_file() else ''

    def check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise LctFfError(f'node process {name} exited with status {p.returncode}; '
                                 f'its log ({self.run_dir / (name + ".log")}) ends:\n'
                                 + self.log_text(name))

    def _on_signal(self, signum, _frame) -> None:
        self.signalled = signum

    def spin_until(self, cond, timeout_s: float, check: bool = True) -> bool:
        """Spin the monitor until ``cond()`` or the timeout; True if the condition held.

        Raises :class:`BenchInterrupted` once SIGINT or SIGTERM has reached the process.
        """
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.signalled is not None:
                raise BenchInterrupted(self.signalled)
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
            if check:
                self.check_alive()
        return True

    def __exit__(self, *exc) -> None:
        self._end_monitor_realtime()
        if self._own_mask:
            pin_process(self._own_mask)
            self._own_mask = None
        self.exit_codes = _stop(list(self.procs.items()), self._logs, self.stop_timeout_s)
        if exc and isinstance(exc[1], BenchInterrupted):
            exc[1].stopped(self.exit_codes)
        if self.load is not None:
            self.load.stop()
            self.load = None
        for sig, old in getattr(self, '_old_handlers', {}).items():
            signal.signal(sig, old)
        self._old_handlers = {}
        for key in self._hooks_started:
            try:
                self.hook_stats[key] = self.opts.hooks[key].stop()
            except Exception as err:  # noqa: BLE001 - one hook must not keep the rest running
                self.hook_stats[key] = {'stop_error': repr(err)}
        if self.wakeup is not None:
            self.wakeup.release()
        self.executor.shutdown(timeout_sec=1.0)
        self.monitor.node.destroy_node()
        # lazy: rclpy is slow to import; only __exit__() needs it
        import rclpy
        rclpy.try_shutdown(context=self.context)

    # ------------------------------------------------------------------ the standard run
    def run(self) -> dict:
        """Wait for the epoch, run for the duration, drain; returns CPU per process (%)."""
        # lazy: psutil is slow to import; only run() needs it
        import psutil
        self.spin_until(lambda: time.time_ns() >= self.epoch_ns, self.lead_s + 60.0)
        ps = {name: psutil.Process(p.pid) for name, p in self.procs.items()}
        cpu0 = {name: _cpu_s(pp) for name, pp in ps.items()}
        wall0 = time.monotonic()
        last_print = [time.monotonic()]

        def progress():
            if time.monotonic() - last_print[0] > 10.0:
                last_print[0] = time.monotonic()
                done = max(0.0, (time.time_ns() - self.epoch_ns) * 1e-9)
                _log(self.opts, f'bench: {done:5.1f} / {self.duration_s:g} s, '
                                f'{len(self.monitor.msgs.get("/fsm/command", []))} FSM '
                                f'commands')
            return time.time_ns() >= self.end_ns

        # the monitor keeps every message (no reference cycles): no collector pauses meanwhile
        # the collection at normal priority: at the monitor's real-time priority it kept the
        # monitor's own reception from draining its shared-memory queue for that long, and the
        # chain's writers, which push into it, stalled (hundreds of commands withheld at the
        # start of a loaded run)
        self._end_monitor_realtime()
        gc.collect()
        gc.freeze()
        gc.disable()
        self._monitor_rt = self._monitor_realtime()
        try:
            self.spin_until(progress, self.duration_s + 60.0)
        finally:
            gc.enable()
        cpu = {name: 100.0 * (_cpu_s(pp) - cpu0[name]) / (time.monotonic() - wall0)
               for name, pp in ps.items()}
        self.drain()
        self._end_monitor_realtime()         # what follows (the offline twin) is heavy
        self.check_foreign_publishers()      # one that joined during the run
        return cpu

    def _end_monitor_realtime(self) -> None:
        rt, self._monitor_rt = getattr(self, '_monitor_rt', None), None
        if rt is not None:
            rt.demote_quietly()
            rt.stop_watchdog()

    #: the monitor's SCHED_FIFO priority below the chain's: it never delays a chain thread
    MONITOR_PRIORITY_BELOW_CHAIN = 10

    def _monitor_realtime(self):
        """Make this process's monitor real-time for the run (its executor thread and Fast
        DDS's user-data reception), below the chain's priority and off the chain's CPU.

        The monitor is the instrument: the time in the FOV counts the optical head's readings
        *as received here*, so a monitor starved by the load it measures (the competing
        processes, other users of the host) reports readings it never got as time out of the
        FOV. Below the chain, it never delays a chain thread; its watchdog (the same as the
        nodes': lct_ff.realtime) drops it to normal scheduling if it ever runs away. Returns
        the state to undo after the run, or None (no real time asked for, or refused).
        """
        # lazy: lct_ff.ros.realtime loads rclpy at import; only _monitor_realtime() needs it
        from lct_ff.ros.realtime import DEFAULT_THREAD_PRIORITY, domain_id
        prio = max((int(self.params.get(s.name, {}).get('thread_priority',
                                                         DEFAULT_THREAD_PRIORITY))
                    for s in realtime_specs(self.opts.specs)), default=0)
        if prio <= self.MONITOR_PRIORITY_BELOW_CHAIN:
            return None
        rt = RealtimeProcess()
        rt.adopt_current_thread('bench-monitor')
        for tid in fastdds_user_data_threads(domain_id()):
            rt.adopt(tid, 'dds-user-data-receive')
        refused = rt.configure(RealtimeConfig(
            thread_priority=prio - self.MONITOR_PRIORITY_BELOW_CHAIN, lock_memory=False,
            exit_deadline_s=0.0))
        if refused:
            _log(self.opts, f'bench: monitor: {refused}')
            return None
        return rt

    def drain(self, timeout_s: float = 4.0) -> None:
        """Spin until the last command of the window has arrived and every node has reported
        on /diagnostics after the end of the run (its counters then cover the whole window),
        or ``timeout_s``."""
        # lazy: lct_ff.ros loads numpy, rclpy at import; only drain() needs it
        from lct_ff.ros import convert
        last_ns = self.end_ns - int(0.2 * 1e9)
        box = self.monitor.msgs.get('/fsm/dac') or self.monitor.msgs['/fsm/command']
        names = [s.name for s in self.opts.specs]
        at = self.monitor.diagnostics_at

        def done():
            return (bool(box) and convert.stamp_to_ns(box[-1].header.stamp) >= last_ns
                    and all(at.get(n, 0) > self.end_ns for n in names))
        self.spin_until(done, timeout_s, check=False)


def _cpu_s(proc) -> float:
    try:
        t = proc.cpu_times()
        return t.user + t.system
    except Exception:  # noqa: BLE001 - a process that is gone used no more CPU
        return 0.0


def _stop(procs, logs: dict, timeout_s: float = 10.0) -> dict:
    procs = list(procs)
    codes = dict(zip((name for name, _ in procs),
                     stop_all((p for _, p in procs), timeout_s=timeout_s)))
    killed = [n for n, c in codes.items() if isinstance(c, str)]
    if killed:
        # said at once, by name: a node that ignores SIGINT is a fault of its own
        print(f'bench: WARNING: {", ".join(killed)} did not end within {timeout_s:g} s of '
              f'SIGINT and {"was" if len(killed) == 1 else "were"} killed', file=sys.stderr,
              flush=True)
    for log in logs.values():
        log.close()
    return codes
