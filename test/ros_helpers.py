"""Test fixtures for real rclpy graphs: node processes, an in-test probe node, bounded waits.

Everything waits for a condition with a deadline (never a bare sleep). Node processes inherit
the test run's environment (LOCALHOST discovery, a per-run ROS_DOMAIN_ID from conftest.py).
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

import yaml

from lct_ff.bench.proc import stop as stop_process

ROOT = Path(__file__).resolve().parents[1]
#: ``[sys.executable, '-c', CLI_CODE, *args]`` runs ``lct-ff *args`` from this checkout
CLI_CODE = 'import sys; from lct_ff.cli import main; sys.exit(main())'

#: the head of an inline ROS script run as a child process (``SCRIPT_HEAD + body``, then
#: ``.format(root=str(ROOT), ...)``): this checkout on sys.path, lct_ff's safe ROS environment
SCRIPT_HEAD = r'''
import sys, time
sys.path.insert(0, {root!r})
from lct_ff.env import apply_safe_defaults
apply_safe_defaults()
import rclpy
'''

#: ``wait(cond, timeout)`` for such a script: spins its ``node`` until ``cond()``, False at
#: the deadline
SCRIPT_WAIT = r'''
def wait(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        rclpy.spin_once(node, timeout_sec=0.02)
    return False
'''


def child_env() -> dict:
    """The test run's environment for a child process, with this checkout as PYTHONPATH."""
    return {**os.environ, 'PYTHONPATH': str(ROOT)}


def run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``lct-ff *args`` in a child process from the checkout; output captured as text."""
    return subprocess.run([sys.executable, '-c', CLI_CODE, *args], cwd=ROOT, env=child_env(),
                          capture_output=True, text=True, timeout=timeout)


def poll_until(pred, timeout_s: float = 5.0) -> bool:
    """Poll ``pred()`` every 10 ms until it is true or ``timeout_s`` passes; its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


def wait_until(cond, timeout_s: float, spin=None, what: str = 'condition') -> None:
    """Call ``spin()`` (or sleep 10 ms) until ``cond()``; AssertionError at the deadline."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        if spin is not None:
            spin()
        else:
            time.sleep(0.01)


def run_again_if_stalled(run, stalls, tmp) -> dict:
    """``run(tmp, 'run1')``, and ``run(tmp, 'run2')`` when ``stalls(summary)`` says the host
    stalled the first (any non-zero count); the summary of the last run made, with
    ``stalls_per_run`` (every run's counts, for the failure message when both stalled)."""
    s = run(tmp, 'run1')
    s['stalls_per_run'] = [stalls(s)]
    if any(s['stalls_per_run'][0]):
        again = run(tmp, 'run2')
        again['stalls_per_run'] = s['stalls_per_run'] + [stalls(again)]
        s = again
    return s


def write_params(tmp_path: Path, params: dict, name: str = 'params.yaml') -> Path:
    """Write ``{node_name: {param: value}}`` as a ROS parameter file."""
    path = Path(tmp_path) / name
    path.write_text(yaml.safe_dump({n: {'ros__parameters': p} for n, p in params.items()}))
    return path


class NodeProcess:
    """One node (``python -m lct_ff.nodes.<module>``, or ``python <script>``) as a child
    process."""

    def __init__(self, module: str, params_files=(), overrides: dict | None = None,
                 args=(), log_dir: Path | None = None, script: Path | None = None,
                 ros_args=()):
        entry = [str(script)] if script is not None else ['-m', f'lct_ff.nodes.{module}']
        cmd = [sys.executable, *entry, *args, '--ros-args', *ros_args]
        for f in params_files:
            cmd += ['--params-file', str(f)]
        for k, v in (overrides or {}).items():
            cmd += ['-p', f'{k}:={_ros_value(v)}']
        self.cmd = cmd
        log_dir = Path(log_dir or tempfile.mkdtemp(prefix='lct_ff_node_'))
        self.log_path = log_dir / f'{module}.{os.getpid()}.{time.monotonic_ns()}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     cwd=ROOT, env=os.environ.copy())

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def wait(self, timeout_s: float) -> int:
        return self.proc.wait(timeout=timeout_s)

    def stop(self, sig=signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Send ``sig`` and wait (bounded); SIGKILL if it does not exit in time."""
        if self.proc.poll() is None and isinstance(stop_process(self.proc, sig, timeout_s), str):
            raise AssertionError(f'{self.cmd} did not exit {timeout_s} s after {sig!r}')
        self._log.close()
        return self.proc.returncode


@contextlib.contextmanager
def propagator_probe(ros: RosTestContext, tmp_path: Path, params: dict):
    """One ``attitude_propagator`` process run with ``params`` (its section of a params
    file), fed and watched by ``ros``: yields ``(out, pub_gyro, pub_adcs)``, ``out`` the list
    that collects /lct/attitude, once both publishers have matched the node's subscriptions
    (the ADCS has two: the live one and the start-up history). On exit the node is stopped
    and its exit code 0 asserted, with its output in the message."""
    # lazy: message types load rclpy's type support, which only the ROS tests need
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

    from lct_ff.ros.qos import ADCS_QOS
    node = NodeProcess('attitude_propagator', [write_params(tmp_path, {
        'attitude_propagator': params})], log_dir=tmp_path)
    try:
        out = ros.received.setdefault('/lct/attitude', [])
        if not ros.subscriptions.get('/lct/attitude'):     # a second one would count twice
            ros.subscribe(QuaternionStamped, '/lct/attitude')
        pub_gyro = ros.publisher(Vector3Stamped, '/gyro/rate')
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        ros.wait_matched(pub_gyro, 1, 30.0)
        ros.wait_matched(pub_adcs, 2, 30.0)
        yield out, pub_gyro, pub_adcs
    finally:
        assert node.stop() == 0, node.output()


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(_ros_value(x) for x in v) + ']'
    return repr(v)


class RosTestContext:
    """rclpy context + one probe node + an executor (``single`` or ``events``, as the node
    runner offers) for the test process."""

    def __init__(self, name: str = 'lct_ff_test_probe', executor: str = 'single'):
        import rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor_kind = executor
        if executor == 'events':
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self.subscriptions: dict[str, list] = {}

    def spin(self, timeout_s: float = 0.02) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def subscribe(self, msg_type, topic: str, qos=None):
        from lct_ff.ros.qos import STREAM_QOS
        box = self.received.setdefault(topic, [])
        sub = self.node.create_subscription(msg_type, topic, box.append, qos or STREAM_QOS)
        self.subscriptions.setdefault(topic, []).append(sub)
        return sub

    def wait_publishers(self, topic: str, n: int = 1, timeout_s: float = 30.0) -> None:
        """Spin until every subscription of this context on ``topic`` has matched ``n``
        publishers. Stronger than the graph's ``count_publishers``: that sees a publisher as
        soon as its participant is announced, before its writer has matched our reader, and
        a volatile writer drops what it sends before then."""
        subs = self.subscriptions.get(topic, [])
        assert subs, f'no subscription on {topic} in this context'
        self.wait(lambda: all(s.get_publisher_count() >= n for s in subs), timeout_s,
                  f'{n} matched publisher(s) on {topic}')

    def publisher(self, msg_type, topic: str, qos=None):
        from lct_ff.ros.qos import STREAM_QOS
        return self.node.create_publisher(msg_type, topic, qos or STREAM_QOS)

    def wait(self, cond, timeout_s: float, what: str = 'condition') -> None:
        wait_until(cond, timeout_s, self.spin, what)

    def wait_matched(self, pub, n: int = 1, timeout_s: float = 15.0) -> None:
        self.wait(lambda: pub.get_subscription_count() >= n, timeout_s,
                  f'{n} subscriber(s) on {pub.topic_name}')

    def diagnostics(self, node_name: str) -> dict | None:
        """The latest ``/diagnostics`` status of ``node_name`` as a dict (needs a subscription)."""
        from lct_ff.ros.diagnostics import status_to_dict
        for arr in reversed(self.received.get('/diagnostics', [])):
            for st in arr.status:
                if st.name == node_name:
                    return status_to_dict(st)
        return None

    def wait_diagnostics(self, node_name: str, cond, timeout_s: float = 20.0) -> dict:
        """Spin until the latest ``/diagnostics`` status of ``node_name`` satisfies ``cond``;
        returns it. At the deadline the AssertionError shows the last report seen."""
        box = {}

        def ok():
            box['d'] = self.diagnostics(node_name)
            return box['d'] is not None and cond(box['d'])
        try:
            self.wait(ok, timeout_s, f'{node_name} diagnostics condition')
        except AssertionError as exc:
            raise AssertionError(f'{exc}; last report: {box.get("d")}') from None
        return box['d']

    def set_parameters(self, node_name: str, params: dict, timeout_s: float = 15.0):
        """Set parameters on a remote node; returns the list of SetParametersResult."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        client = self.node.create_client(SetParameters, f'/{node_name}/set_parameters')
        self.wait(lambda: client.service_is_ready(), timeout_s, f'{node_name} parameter service')
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        future = client.call_async(req)
        self.wait(future.done, timeout_s, 'set_parameters response')
        self.node.destroy_client(client)
        return future.result().results

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def holds_wakeup_request(pid: int | None = None) -> bool:
    """Whether process ``pid`` (default: this one) has ``/dev/cpu_dma_latency`` open: its CPU
    wake-up latency request lasts exactly that long. The limit in force is the minimum over
    every process's request, so another bench on the host (another test run) can hold it
    while this one has released its own."""
    from lct_ff.ros.runner import CPU_DMA_LATENCY
    fd_dir = f'/proc/{pid or os.getpid()}/fd'
    for fd in os.listdir(fd_dir):
        try:
            if os.readlink(os.path.join(fd_dir, fd)) == CPU_DMA_LATENCY:
                return True
        except OSError:                  # closed while listed
            continue
    return False


def other_wakeup_request_held() -> bool:
    """Whether another process (one whose descriptors this one may read) holds a CPU wake-up
    latency request (:func:`holds_wakeup_request`)."""
    for pid in os.listdir('/proc'):
        if pid.isdigit() and int(pid) != os.getpid():
            try:
                if holds_wakeup_request(int(pid)):
                    return True
            except OSError:               # gone, or not ours to read
                continue
    return False


def wakeup_limit_in_force_us():
    """The kernel's current CPU wake-up latency limit (us), or None where it cannot be read."""
    import struct

    from lct_ff.ros.runner import CPU_DMA_LATENCY
    try:
        fd = os.open(CPU_DMA_LATENCY, os.O_RDONLY)
    except OSError:
        return None
    try:
        return struct.unpack('=i', os.read(fd, 4))[0]
    finally:
        os.close(fd)
