"""The simulated bench: start the whole node graph, run it, stop it, summarise it.

``lct-ff bench`` (:mod:`lct_ff.cli.bench`) calls :func:`run_bench`. The graph is a list of
:class:`NodeSpec` (:data:`GRAPH`); each runs as its own process, as on the hardware bench, or
all in one process on one executor (``composed``). The bench process itself runs a monitor
node that subscribes to every topic and, after the run, computes per-topic rates by stamps and
losses against the nominal sample grid, the propagator's pointing error against the reference
(RMSE α) and its offline twin, FSM saturation and the gyro-stamp to FSM-command latency (from
the commander's diagnostics), and the CPU used by each process.

Common epoch
------------
The simulated ADCS source and gyro driver share the motion through a common epoch. The bench
starts every node with ``epoch_ns: -1`` (wait), waits until the graph has formed (every topic
has its publishers and subscribers, :data:`GRAPH_ENDPOINTS`), then sets ``epoch_ns`` (``lead_s``
ahead, a whole millisecond) on both sources through their parameter services. Scenario time is
``(stamp - epoch_ns) / 1e9`` in both and every stamp is ``epoch_ns + k * period``: all topics
share one sample grid, and no sample is published before its subscribers are matched.

Extending the graph
-------------------
Pass ``BenchOptions(specs=GRAPH + [NodeSpec(...)])`` (``lct-ff bench`` appends the recorder
this way); the extra node's parameters come from the merged parameter file like the others',
and the epoch is set only once every node of ``specs`` has joined the graph.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

from lct_ff.env import CHECKOUT_DIR, apply_safe_defaults
from lct_ff.errors import LctFfError


@dataclass(frozen=True)
class NodeSpec:
    """One node of the bench graph.

    Parameters
    ----------
    name : str
        Node name (the block in the parameter files).
    module : str
        Python module with ``main()`` and a node class (``python -m <module>``).
    class_name : str
        The node class in ``module`` (for ``--composed``).
    config : tuple of str
        Parameter files under ``config/`` merged, in order, under the bench file.
    chain : bool
        On the gyro-to-FSM chain: placed on the chain's CPUs (``BenchOptions.chain_cpus``) and
        run SCHED_FIFO when the bench is given ``rt_priority``.
    """

    name: str
    module: str
    class_name: str
    config: tuple[str, ...] = ()
    chain: bool = False


#: the simulated bench graph, in data-flow order
GRAPH: list[NodeSpec] = [
    NodeSpec('adcs_source', 'lct_ff.nodes.adcs_source', 'AdcsSourceNode', ('adcs_source.yaml',)),
    NodeSpec('gyro_driver', 'lct_ff.nodes.gyro_driver', 'GyroDriverNode', ('gyro_driver.yaml',),
             chain=True),
    NodeSpec('gyro_calibrator', 'lct_ff.nodes.gyro_calibrator', 'GyroCalibratorNode',
             ('calibration.yaml', 'gyro_calibrator.yaml'), chain=True),
    NodeSpec('attitude_propagator', 'lct_ff.nodes.attitude_propagator',
             'AttitudePropagatorNode', ('attitude_propagator.yaml',), chain=True),
    NodeSpec('fsm_commander', 'lct_ff.nodes.fsm_commander', 'FsmCommanderNode',
             ('fsm.yaml', 'fsm_commander.yaml'), chain=True),
]

#: the MCAP recorder, appended to the graph by ``lct-ff bench`` unless ``--no-record``
RECORDER = NodeSpec('recorder', 'lct_ff.nodes.recorder', 'RecorderNode', ('recorder.yaml',))

#: stream topics, the node publishing them and the parameter that sets their rate
STREAMS = {
    '/truth/attitude': ('adcs_source', 'reference_rate_hz'),
    '/adcs/attitude': ('adcs_source', 'adcs_rate_hz'),
    '/gyro/rate_raw': ('gyro_driver', 'rate_hz'),
    '/gyro/rate': ('gyro_driver', 'rate_hz'),
    '/lct/attitude': ('gyro_driver', 'rate_hz'),
    '/fsm/command': ('gyro_driver', 'rate_hz'),
    '/fsm/dac': ('gyro_driver', 'rate_hz'),
    '/gyro/bias': ('adcs_source', 'adcs_rate_hz'),
}
#: the nodes that take the common epoch
SOURCES = ('adcs_source', 'gyro_driver')
#: (publishers, subscribers) of each topic among the graph's nodes (the monitor's own
#: subscriptions come on top); all must be there before the epoch is set
GRAPH_ENDPOINTS = {
    '/adcs/attitude': (1, 2), '/truth/attitude': (1, 0), '/gyro/rate_raw': (1, 1),
    '/gyro/rate': (1, 1), '/gyro/bias': (1, 0), '/lct/attitude': (1, 1), '/fsm/command': (1, 0),
    '/fsm/dac': (1, 0), '/lct/target_attitude': (0, 1),
}
#: per-sample chain whose hops must lose nothing (upstream, downstream)
CHAIN = [('/gyro/rate_raw', '/gyro/rate'), ('/gyro/rate', '/lct/attitude'),
         ('/lct/attitude', '/fsm/command'), ('/fsm/command', '/fsm/dac')]


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------
def config_dir() -> Path:
    """``config/`` of the checkout, else the installed ``share/lct_ff/config``."""
    if CHECKOUT_DIR is not None and (CHECKOUT_DIR / 'config' / 'bench.yaml').is_file():
        return CHECKOUT_DIR / 'config'
    apply_safe_defaults()
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('lct_ff')) / 'config'


def _read_ros_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise LctFfError(f'cannot read parameter file {path}: {exc}') from None
    if not isinstance(data, dict):
        raise LctFfError(f'{path}: expected a mapping of node names, got {type(data).__name__}')
    out = {}
    for node, block in data.items():
        if not isinstance(block, dict) or 'ros__parameters' not in block:
            raise LctFfError(f'{path}: block {node!r} needs a ros__parameters mapping')
        out[str(node)] = dict(block['ros__parameters'] or {})
    return out


def merged_parameters(bench_file: Path, specs, overrides: dict | None = None) -> dict:
    """``{node: {param: value}}`` for every spec: node files, then bench ``/**``, bench node
    blocks, then ``overrides`` (same shape; ``'/**'`` applies to every node)."""
    bench = _read_ros_yaml(bench_file)
    cdir = Path(bench_file).parent
    overrides = overrides or {}
    out = {}
    for spec in specs:
        params: dict = {}
        for name in spec.config:
            path = cdir / name
            if not path.is_file():
                path = config_dir() / name
            if path.is_file():
                blocks = _read_ros_yaml(path)
                params.update(blocks.get('/**', {}))
                params.update(blocks.get(spec.name, {}))
        for source in (bench, overrides):
            params.update(source.get('/**', {}))
            params.update(source.get(spec.name, {}))
        out[spec.name] = params
    out['bench'] = {**bench.get('bench', {}), **overrides.get('bench', {})}
    return out


def write_ros_yaml(path: Path, params: dict) -> Path:
    path.write_text(yaml.safe_dump({n: {'ros__parameters': p} for n, p in params.items()},
                                   sort_keys=False))
    return path


def reference_rate_for(gyro_rate_hz: float) -> float:
    """The truth rate the bench pairs with a gyro rate (the error is evaluated on common stamps).

    200 Hz (the minimum) when the two grids nest: below 200 Hz when 200 is a multiple of the
    gyro rate, above when the gyro rate is a multiple of 200 (at 1 kHz this saves 800 truth
    messages a second); otherwise the gyro rate itself.
    """
    r = float(gyro_rate_hz)
    if (r <= 200.0 and (200.0 / r).is_integer()) or (r >= 200.0 and (r / 200.0).is_integer()):
        return 200.0
    return max(r, 200.0)


# --------------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------------
@dataclass
class BenchOptions:
    """What ``lct-ff bench`` was asked for (None: take it from the config file)."""

    config: Path | None = None
    duration_s: float | None = None
    rate_hz: float | None = None
    composed: bool = False
    executor: str = 'events'
    #: SCHED_FIFO priority of the chain's processes (NodeSpec.chain; the whole process
    #: when composed); 0 = normal scheduling
    rt_priority: int = 0
    #: CPUs of the chain's processes: 'auto' (see :func:`placement`), 'none', or a list
    #: such as '1' or '2-3'; the other nodes get the remaining allowed CPUs
    chain_cpus: str = 'auto'
    #: CPU wake-up latency limit (us) the bench holds while it runs (Linux PM QoS,
    #: :class:`lct_ff.nodes.runner.CpuWakeupLatency`; 0: idle CPUs poll); None: no request
    cpu_wakeup_latency_us: int | None = 0
    #: the chain's nodes yield the CPU after each sample they pass on
    #: (:func:`lct_ff.nodes.base.hand_off`); False starts them with ``--no-handoff``
    handoff: bool = True
    lead_s: float | None = None
    startup_timeout_s: float = 90.0
    run_dir: Path | None = None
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


class _Monitor:
    """The bench's observer node: one subscription per topic, raw messages kept for analysis."""

    def __init__(self, context, topics=None):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
        import rclpy

        from lct_ff.nodes.base import ADCS_QOS, STREAM_QOS

        self.node = rclpy.create_node('lct_ff_bench_monitor', context=context)
        types = {'/truth/attitude': QuaternionStamped, '/adcs/attitude': QuaternionStamped,
                 '/lct/attitude': QuaternionStamped, '/gyro/rate_raw': Vector3Stamped,
                 '/gyro/rate': Vector3Stamped, '/fsm/command': Vector3Stamped,
                 '/fsm/dac': Vector3Stamped, '/gyro/bias': Vector3Stamped}
        if topics is not None:
            unknown = set(topics) - set(types)
            if unknown:
                raise LctFfError(f'the monitor cannot watch {sorted(unknown)}')
            types = {t: m for t, m in types.items() if t in topics}
        self.msgs: dict[str, list] = {t: [] for t in types}
        self.recv_ns: dict[str, list] = {t: [] for t in types}
        self.subs = {}
        for topic, mtype in types.items():
            qos = ADCS_QOS if topic in ('/adcs/attitude', '/gyro/bias') else STREAM_QOS
            self.subs[topic] = self.node.create_subscription(
                mtype, topic, self._make_cb(topic), qos)
        self.diagnostics: dict[str, object] = {}
        self.diagnostics_at: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _make_cb(self, topic):
        box, recv = self.msgs[topic], self.recv_ns[topic]
        now = time.time_ns

        def cb(msg):
            recv.append(now())
            box.append(msg)
        return cb

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            self.diagnostics[st.name] = st
            self.diagnostics_at[st.name] = time.time_ns()

    def matched(self) -> dict[str, int]:
        return {t: s.get_publisher_count() for t, s in self.subs.items()}


def _child_env(domain_id: int | None) -> dict:
    env = apply_safe_defaults(os.environ.copy())
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


def _commands(opts: BenchOptions, params_file: Path,
              rate_hz: float) -> list[tuple[str, list[str]]]:
    ros = ['--ros-args', '--params-file', str(params_file)]
    exe = ['--executor', opts.executor]
    # options of the chain's processes only
    chain_opts = ['--rt-priority', str(opts.rt_priority)] if opts.rt_priority else []
    chain_opts += [] if opts.handoff else ['--no-handoff']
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


def placement(chain_cpus: str, composed: bool, rate_hz: float) -> tuple[set, set]:
    """``(CPUs of the chain's processes, CPUs of the other nodes)``; empty sets: no pinning.

    ``'auto'``: with two or more CPUs allowed, the chain gets the last one and the other nodes
    the rest, when the chain fits on one core (composed, or multi-process at up to
    :data:`CHAIN_ONE_CORE_MAX_HZ`); otherwise nothing is pinned. ``'none'``: nothing is
    pinned. A list (``'1'``, ``'2-3'``): the chain gets those CPUs, the other nodes the rest.
    Measured on 2 cores at 200 Hz (docs/nodes.md): median 1.03-1.32 ms, p99 2.3-3.9 ms (10 of
    14 runs <= 3 ms), 26.5-32 % CPU pinned, against 1.25-1.45 ms, 2.5-4.1 ms (3 of 8) and
    31-36 % unpinned. The bench process itself moves to the other CPUs while it watches.
    """
    from lct_ff.nodes.runner import available_cpus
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

    def __init__(self, opts: BenchOptions):
        apply_safe_defaults()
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
        if not 0 <= opts.rt_priority <= 99:
            raise LctFfError(f'--rt-priority must be within 0..99 (0 = off), got '
                             f'{opts.rt_priority}')
        self.wakeup = None
        if opts.cpu_wakeup_latency_us is not None:
            from lct_ff.nodes.runner import CpuWakeupLatency
            self.wakeup = CpuWakeupLatency(opts.cpu_wakeup_latency_us)
        self.wakeup_report = 'CPU wake-up latency: kernel default (no request)'
        self.wakeup_held = False
        self.params = merged_parameters(bench_file, opts.specs, overrides)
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
        self.run_dir = Path(opts.run_dir or tempfile.mkdtemp(prefix='lct_ff_bench_'))
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict = {}
        self.exit_codes: dict = {}

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> BenchGraph:
        import rclpy
        from rclpy.experimental import EventsExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.monitor = _Monitor(self.context, self.opts.monitor_topics)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.monitor.node)
        self.epoch_ns = self.end_ns = None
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
            for key, hook in self.opts.hooks.items():
                self._hooks_started.append(key)
                hook.prepare(self.params, self.duration_s, self.run_dir)
            # the sources wait (epoch -1) until every node has joined the graph: set_epoch
            for name in self.params:
                self.params[name]['epoch_ns'] = -1
            self.params_file = write_ros_yaml(self.run_dir / 'params.yaml', self.params)
            self.env = _child_env(None)
            for name, cmd in _commands(self.opts, self.params_file, self.rate_hz):
                self.start(name, cmd)
            self.wait_ready(self.opts.startup_timeout_s)
            if self.placement[1]:
                # the monitor (this process) with the other nodes, off the chain's core; the
                # node processes are started, so they did not inherit this mask
                from lct_ff.nodes.runner import pin_process
                self._own_mask = os.sched_getaffinity(0)
                pin_process(self.placement[1])
            self.set_epoch(time.time_ns() + int(self.lead_s * 1e9))
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def wait_ready(self, timeout_s: float) -> None:
        """Spin until every topic of the graph has its publishers and subscribers."""
        node = self.monitor.node

        watched = set(self.monitor.subs)
        names = {spec.name for spec in self.opts.specs}

        # composed nodes reach each other's topics directly (lct_ff.nodes.inprocess): only
        # the subscribers of topics published outside the process are visible on DDS
        direct = self.opts.composed

        def ready():
            return names <= set(node.get_node_names()) and all(
                node.count_publishers(t) >= pubs
                and node.count_subscribers(t) >= (0 if direct and pubs else subs)
                + (t in watched)
                for t, (pubs, subs) in GRAPH_ENDPOINTS.items())
        t0 = time.monotonic()
        if not self.spin_until(ready, timeout_s):
            state = {t: (node.count_publishers(t), node.count_subscribers(t))
                     for t in GRAPH_ENDPOINTS}
            raise LctFfError(f'the graph did not form within {timeout_s:g} s; (publishers, '
                             f'subscribers) per topic: {state}')
        _log(self.opts, f'bench: graph formed in {time.monotonic() - t0:.1f} s')

    def set_epoch(self, t_ns: int) -> None:
        """Give the sources their common epoch (a whole millisecond at or after ``t_ns``)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        # a whole millisecond, so every grid stamp is an exact integer of ns up to 1 kHz
        self.epoch_ns = -(-int(t_ns) // 1_000_000) * 1_000_000
        self.end_ns = self.epoch_ns + int(self.duration_s * 1e9)
        for name in self.params:
            self.params[name]['epoch_ns'] = self.epoch_ns
        for source in SOURCES:
            client = self.monitor.node.create_client(SetParameters,
                                                     f'/{source}/set_parameters')
            if not self.spin_until(client.service_is_ready, 30.0):
                raise LctFfError(f'{source} offers no parameter service')
            req = SetParameters.Request(parameters=[
                Parameter('epoch_ns', value=self.epoch_ns).to_parameter_msg()])
            future = client.call_async(req)
            if not self.spin_until(future.done, 30.0):
                raise LctFfError(f'{source} did not answer the epoch request')
            result = future.result().results[0]
            if not result.successful:
                raise LctFfError(f'{source} refused the epoch: {result.reason}')
            self.monitor.node.destroy_client(client)
        for hook in self.opts.hooks.values():
            hook.set_epoch(self.epoch_ns)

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
        path = self.run_dir / f'{name}.log'
        return path.read_text()[-3000:] if path.is_file() else ''

    def check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                raise LctFfError(f'node process {name} exited with status {p.returncode}; '
                                 f'its log ({self.run_dir / (name + ".log")}) ends:\n'
                                 + self.log_text(name))

    def spin_until(self, cond, timeout_s: float, check: bool = True) -> bool:
        """Spin the monitor until ``cond()`` or the timeout; True if the condition held."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
            if check:
                self.check_alive()
        return True

    def __exit__(self, *exc) -> None:
        if self._own_mask:
            from lct_ff.nodes.runner import pin_process
            pin_process(self._own_mask)
            self._own_mask = None
        self.exit_codes = _stop(list(self.procs.items()), self._logs)
        for key in self._hooks_started:
            try:
                self.hook_stats[key] = self.opts.hooks[key].stop()
            except Exception as err:  # noqa: BLE001 - one hook must not keep the rest running
                self.hook_stats[key] = {'stop_error': repr(err)}
        if self.wakeup is not None:
            self.wakeup.release()
        self.executor.shutdown(timeout_sec=1.0)
        self.monitor.node.destroy_node()
        import rclpy
        rclpy.try_shutdown(context=self.context)

    # ------------------------------------------------------------------ the standard run
    def run(self) -> dict:
        """Wait for the epoch, run for the duration, drain; returns CPU per process (%)."""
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
        import gc
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            self.spin_until(progress, self.duration_s + 60.0)
        finally:
            gc.enable()
        cpu = {name: 100.0 * (_cpu_s(pp) - cpu0[name]) / (time.monotonic() - wall0)
               for name, pp in ps.items()}
        self.drain()
        return cpu

    def drain(self, timeout_s: float = 4.0) -> None:
        """Spin until the last command of the window has arrived and every node has reported
        on /diagnostics after the end of the run (its counters then cover the whole window),
        or ``timeout_s``."""
        from lct_ff.nodes import convert
        last_ns = self.end_ns - int(0.2 * 1e9)
        box = self.monitor.msgs.get('/fsm/dac') or self.monitor.msgs['/fsm/command']
        names = [s.name for s in self.opts.specs]
        at = self.monitor.diagnostics_at

        def done():
            return (bool(box) and convert.stamp_to_ns(box[-1].header.stamp) >= last_ns
                    and all(at.get(n, 0) > self.end_ns for n in names))
        self.spin_until(done, timeout_s, check=False)


def run_bench(opts: BenchOptions) -> dict:
    """Run the simulated bench and return the summary (see :func:`summarise`)."""
    with BenchGraph(opts) as g:
        cpu = g.run()
    summary = summarise(g.monitor, g.params, g.epoch_ns, g.duration_s)
    summary['cpu_percent_of_one_core'] = {k: round(v, 2) for k, v in cpu.items()}
    summary['cpu_percent_total'] = round(sum(cpu.values()), 2)
    summary['exit_codes'] = g.exit_codes
    summary['mode'] = 'composed' if opts.composed else 'multi-process'
    summary['executor'] = opts.executor
    chain, other = g.placement
    summary['placement'] = {'chain_cpus': sorted(chain), 'other_cpus': sorted(other),
                            'rt_priority': opts.rt_priority, 'handoff': opts.handoff,
                            'cpu_wakeup_latency_us': (opts.cpu_wakeup_latency_us
                                                      if g.wakeup_held else None),
                            'cpu_wakeup_latency': g.wakeup_report}
    summary['run_dir'] = str(g.run_dir)
    t1_ns = g.epoch_ns + int(summary['window_s'][1] * 1e9)
    for key, hook in opts.hooks.items():
        summary[key] = hook.summarise(g.monitor.msgs, g.epoch_ns, t1_ns)
    if opts.offline:
        off = offline_reference(g.params, summary['window_s'])
        summary['rmse_alpha_offline_deg'] = off['rmse_alpha_deg']
        summary['offline'] = {k: v for k, v in off.items() if k not in ('t_ns', 'q')}
        summary['offline_match'] = compare_with_offline(g.monitor, g.epoch_ns, off)
    return summary


def compare_with_offline(monitor, epoch_ns: int, off: dict) -> dict:
    """Per-sample agreement of /lct/attitude with the offline estimate at the same stamps.

    Returns the number of common samples, the fraction equal within 1e-9 rad (the graph runs
    the same arithmetic on the same samples; only an ADCS update overtaken by a gyro sample of
    its own time differs) and the largest angle between the two (deg).
    """
    from lct_ff.core.quaternion import quat_angle
    from lct_ff.nodes import convert
    t_l, q_l = convert.quaternion_batch(monitor.msgs.get('/lct/attitude', []))
    t_o = epoch_ns + np.asarray(off['t_ns'], np.int64)
    common, il, io = np.intersect1d(t_l, t_o, return_indices=True)
    if common.size == 0:
        return {'samples': 0}
    ang = quat_angle(q_l[il] / np.linalg.norm(q_l[il], axis=1, keepdims=True), off['q'][io])
    return {'samples': int(common.size),
            'fraction_equal_1e-9_rad': round(float(np.mean(ang <= 1e-9)), 6),
            'max_difference_deg': float(np.degrees(ang.max()))}


def _cpu_s(proc) -> float:
    try:
        t = proc.cpu_times()
        return t.user + t.system
    except Exception:  # noqa: BLE001 - a process that is gone used no more CPU
        return 0.0


def _stop(procs, logs: dict, timeout_s: float = 10.0) -> dict:
    for _, p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    codes = {}
    for name, p in procs:
        try:
            codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = f'killed (no exit {timeout_s:g} s after SIGINT): {p.wait()}'
    for log in logs.values():
        log.close()
    return codes


# --------------------------------------------------------------------------------------------
# analysis
# --------------------------------------------------------------------------------------------
def grid_losses(t_ns: np.ndarray, epoch_ns: int, period_ns: float, t0_ns: int,
                t1_ns: int) -> tuple[int, int]:
    """``(expected, missing)`` samples of the grid ``epoch + k period`` within [t0, t1]."""
    k0 = math.ceil((t0_ns - epoch_ns) / period_ns - 1e-9)
    k1 = math.floor((t1_ns - epoch_ns) / period_ns + 1e-9)
    expected = max(0, k1 - k0 + 1)
    ks = np.rint((np.asarray(t_ns, np.int64) - epoch_ns) / period_ns).astype(np.int64)
    have = np.unique(ks[(ks >= k0) & (ks <= k1)]).size
    return expected, expected - have


def summarise(monitor, params: dict, epoch_ns: int, duration_s: float) -> dict:
    """Per-topic rates/losses, chain losses, RMSE α, latency and node health of one run.

    The analysis window starts at the epoch and ends 0.2 s before the run ends (samples still
    in flight when the nodes are stopped are not losses).
    """
    from lct_ff.core.quaternion import pointing_error_angle
    from lct_ff.nodes import convert
    from lct_ff.nodes.diagnostics import status_to_dict

    t0 = epoch_ns
    t1 = epoch_ns + int((duration_s - 0.2) * 1e9)
    topics = {}
    stamps = {}
    for topic, msgs in monitor.msgs.items():
        t_ns = np.array([convert.stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)
        recv = np.asarray(monitor.recv_ns[topic], dtype=np.int64)
        sel = (t_ns >= t0) & (t_ns <= t1)
        stamps[topic] = t_ns[sel]
        node, rate_param = STREAMS[topic]
        nominal = float(params.get(node, {}).get(rate_param, 0.0)) or None
        entry = {'count': int(sel.sum()), 'nominal_hz': nominal}
        ts = t_ns[sel]
        entry['rate_hz'] = (round((ts.size - 1) * 1e9 / float(ts[-1] - ts[0]), 3)
                            if ts.size > 1 and ts[-1] > ts[0] else 0.0)
        if nominal:
            expected, missing = grid_losses(ts, epoch_ns, 1e9 / nominal, t0, t1)
            entry['expected'] = expected
            entry['lost'] = missing
        entry['duplicates'] = int(ts.size - np.unique(ts).size)
        if ts.size:
            # stamp (sample time) -> receipt by the monitor, host clock
            entry['latency_ms'] = _percentiles((recv[sel] - ts) * 1e-6)
        topics[topic] = entry
    chain = {}
    for up, down in CHAIN:
        if up not in stamps or down not in stamps:
            continue
        missing = np.setdiff1d(stamps[up], stamps[down]).size
        chain[f'{up} -> {down}'] = int(missing)
    # RMSE of the pointing error α (Eq 21-22) of /lct/attitude against /truth/attitude
    t_l, q_l = convert.quaternion_batch(monitor.msgs.get('/lct/attitude', []))
    t_r, q_r = convert.quaternion_batch(monitor.msgs.get('/truth/attitude', []))
    common, il, ir = np.intersect1d(t_l, t_r, return_indices=True)
    keep = (common >= t0) & (common <= t1)
    il, ir = il[keep], ir[keep]
    rmse = None
    if il.size:
        alpha = pointing_error_angle(q_l[il] / np.linalg.norm(q_l[il], axis=1, keepdims=True),
                                     q_r[ir] / np.linalg.norm(q_r[ir], axis=1, keepdims=True))
        rmse = float(np.degrees(np.sqrt(np.mean(alpha ** 2))))
    nodes = {name: status_to_dict(st) for name, st in monitor.diagnostics.items()}
    fsm = nodes.get('fsm_commander', {}).get('values', {})
    return {
        'topics': topics,
        'chain_lost': chain,
        'rmse_alpha_deg': rmse,
        'rmse_alpha_samples': int(il.size),
        'fsm_saturated': _int(fsm.get('saturated')),
        'fsm_commands': _int(fsm.get('commands')),
        # measured by the commander as each command is sent (gyro stamp -> /fsm/command)
        'latency_ms': {k.split('/')[1]: _num(v) for k, v in fsm.items()
                       if k.startswith('latency_ms/')} or None,
        'nodes': nodes,
        'epoch_ns': epoch_ns,
        'duration_s': duration_s,
        'window_s': [0.0, (t1 - t0) * 1e-9],
        'parameters': params,
    }


def _num(v):
    try:
        return round(float(v), 3)
    except (TypeError, ValueError):
        return None


def _int(v):
    try:
        return int(v)
    except (TypeError, ValueError):
        return None


def _percentiles(x_ms: np.ndarray) -> dict:
    if x_ms.size == 0:
        return {}
    return {'median': round(float(np.median(x_ms)), 3),
            'p99': round(float(np.percentile(x_ms, 99)), 3),
            'max': round(float(np.max(x_ms)), 3), 'n': int(x_ms.size)}


def offline_reference(params: dict, window_s) -> dict:
    """RMSE α of the offline simulation of the same scenario, seed and rates (batch code)."""
    from lct_ff.sim.offline import offline_pipeline
    return offline_pipeline(params, window_s)


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
def format_summary(s: dict) -> str:
    """A readable table of a :func:`run_bench` summary."""
    place = s.get('placement') or {}
    where = (f', chain on CPU {",".join(map(str, place["chain_cpus"]))}'
             if place.get('chain_cpus') else '')
    where += f', SCHED_FIFO {place["rt_priority"]}' if place.get('rt_priority') else ''
    where += ', no hand-off' if place.get('handoff') is False else ''
    if place.get('cpu_wakeup_latency_us') is not None:
        where += f', CPU wake-up latency ≤ {place["cpu_wakeup_latency_us"]} µs'
    lines = [f'lct_ff simulated bench — {s.get("mode")} ({s.get("executor")} executor{where}), '
             f'{s["duration_s"]:g} s',
             '',
             f'{"topic":<18} {"nominal Hz":>10} {"rate Hz":>9} {"count":>7} {"lost":>5} '
             f'{"dup":>4} {"age p50/p99 ms":>16}',
             '-' * 75]
    for topic, e in s['topics'].items():
        nominal = f'{e["nominal_hz"]:g}' if e.get('nominal_hz') else '-'
        lat = e.get('latency_ms') or {}
        age = f'{lat["median"]:.2f}/{lat["p99"]:.2f}' if lat else '-'
        lines.append(f'{topic:<18} {nominal:>10} {e["rate_hz"]:>9.2f} {e["count"]:>7} '
                     f'{e.get("lost", "-")!s:>5} {e["duplicates"]:>4} {age:>16}')
    lines += ['', 'lost between nodes: ' + ', '.join(
        f'{k}: {v}' for k, v in s['chain_lost'].items())]
    rmse = s.get('rmse_alpha_deg')
    off = s.get('rmse_alpha_offline_deg')
    lines.append('pointing error RMSE α (/lct/attitude vs /truth/attitude): '
                 + (f'{rmse:.6f} deg' if rmse is not None else 'n/a')
                 + f' over {s.get("rmse_alpha_samples")} samples'
                 + (f'; offline simulation of the same scenario/seed: {off:.6f} deg'
                    if off is not None else ''))
    match = s.get('offline_match') or {}
    if match.get('samples'):
        lines.append(f'per-sample agreement with the offline estimate: '
                     f'{100 * match["fraction_equal_1e-9_rad"]:.2f} % of {match["samples"]} '
                     f'samples within 1e-9 rad, largest difference '
                     f'{match["max_difference_deg"]:.2e} deg')
    lines.append(f'FSM commands (whole run, by the commander): {s.get("fsm_commands")}, '
                 f'saturated (a limit shaped the command): {s.get("fsm_saturated")}')
    lat = s.get('latency_ms') or {}
    if lat:
        lines.append(f'latency gyro stamp -> FSM command sent (in fsm_commander): median '
                     f'{lat["median"]:.2f} ms, p99 {lat["p99"]:.2f} ms, max {lat["max"]:.2f} ms'
                     f' over {int(lat.get("n") or 0)} commands')
    cpu = s.get('cpu_percent_of_one_core') or {}
    if cpu:
        lines.append('CPU (% of one core): ' + ', '.join(f'{k} {v:.1f}' for k, v in cpu.items())
                     + f'; total {s.get("cpu_percent_total", 0):.1f}')
    lines.append('node health: ' + ', '.join(
        f'{n} {d["level"]} ({d["message"]})' for n, d in sorted(s.get('nodes', {}).items())))
    return '\n'.join(lines)


def write_json(summary: dict, path: Path) -> None:
    Path(path).write_text(json.dumps(summary, indent=2, sort_keys=False, default=str) + '\n')
