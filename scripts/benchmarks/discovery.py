#!/usr/bin/env python3
"""Where a restarted node's first seconds go: start-up and Fast DDS discovery, per profile.

A running graph is stood in for by one long-lived process (``old``): it publishes
``/bench_discovery/in`` at 200 Hz (RELIABLE, VOLATILE, depth 10, serialized
``Vector3Stamped``, as lct_ff's streams) and subscribes ``/bench_discovery/out``. A node
restarted into it (``new``, a fresh interpreter each time, started ``--repeat`` times) imports
rclpy and numpy, initialises, builds its node, subscribes ``in`` and republishes every sample
on ``out``: it needs both directions of discovery, as a chain node does. Each run SIGKILLs the
previous new process and starts the next one at once (the fault matrix's restart). Printed per
Fast DDS profile, as median and range over the repeats, seconds after the spawn of the new
process:

- ``imported``, ``init``, ``node``, ``spinning``: the process's own start-up;
- ``sub matched`` / ``pub matched``: rmw's matched events of the new process's subscription
  and publisher (discovery done, in each direction);
- ``first in``: the first sample received; ``first out at old``: the first republished sample
  received back by the old process (the figure a restart's recovery is made of).

Profiles (``--profiles``, default ``previous shipped``): ``shipped`` is
``lct_ff/data/fastdds_profile.xml`` (user data on UDPv4, announcements every 0.2 s);
``previous`` the profile before that change (user data on shared memory, announcements every
1 s); ``default`` is Fast DDS's own settings; variants of the shipped one, joined with ``+``:
``shm`` (user data on shared memory), ``announce_<s>`` (the periodic participant announcement
every <s> s), ``udp`` and ``shm_check_<s>`` (a UDPv4 transport on 127.0.0.1, or a
shared-memory one with a port health-check timeout of <s> s; NB under
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps appends its own shared-memory and
UDPv4 transports, so neither removes rmw's shared memory). Suffixes: ``/be`` (the new process
subscribes best effort), ``/hold`` (the new process's participant takes another participant
id), ``/fresh`` (the new process takes a participant id, so port numbers, no earlier process
of the run used), ``/ds`` (a Fast DDS discovery server, ``fast-discovery-server`` on
127.0.0.1, for every process). Every participant (old and new) uses the profile of its row.
``--stop int`` stops the previous process with SIGINT instead of SIGKILL; ``--gap-s`` waits
before the restart; ``--fastdds-log`` prints the old process's Fast DDS warnings per restart
(its shared-memory transport's, e.g.); ``--idle-cpu N`` instead measures the CPU of N idle
participants per profile (what the periodic announcements cost). Only 127.0.0.1 is used for
discovery (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).

    .venv/bin/python scripts/benchmark.py discovery [--repeat 5] [--stop kill|int]
        [--profiles previous shipped shm/fresh shipped/ds ...] [--fastdds-log] [--json OUT]
    .venv/bin/python scripts/benchmark.py discovery --idle-cpu 8 --profiles previous shipped
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import queue
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.bench.proc import stop, stop_all  # noqa: E402

TOPIC_IN, TOPIC_OUT = '/bench_discovery/in', '/bench_discovery/out'
EVENTS = ('imported', 'init', 'node', 'spinning', 'sub matched', 'pub matched', 'first in',
          'first out at old')


def _profile_text(name: str) -> str:
    """The XML of profile ``name``: ``shipped``, ``default`` or the shipped one changed by
    ``+``-joined variants (``announce_<s>``, ``shm``, ``previous``, ``udp``, ``shm_check_0.1``)."""
    text = (ROOT / 'lct_ff' / 'data' / 'fastdds_profile.xml').read_text()
    for part in name.split('+'):
        text = _variant(text, part)
    return text


_LOCATORS = re.compile(r'<defaultUnicastLocatorList>.*?</defaultUnicastLocatorList>', re.S)
_ANNOUNCE = re.compile(r'<leaseAnnouncement>.*?</leaseAnnouncement>', re.S)


def _profile_file(name: str) -> str:
    """Profile ``name`` written to a temporary XML file; its path (the caller removes it)."""
    with tempfile.NamedTemporaryFile('w', suffix='.xml', delete=False) as tmp:
        tmp.write(_profile_text(name))
    return tmp.name


def _variant(shipped: str, name: str) -> str:
    if name == 'shipped':
        return shipped
    if name == 'default':
        return ('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns='
                '"http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><participant '
                'profile_name="p" is_default_profile="true"><rtps/></participant></profiles>\n')
    if name == 'previous':       # the profile before user data moved to UDP (h14e)
        return _variant(_variant(shipped, 'shm'), 'announce_1')
    if name == 'shm':            # user data on shared memory (Fast DDS's default locators)
        return _LOCATORS.sub('', shipped)
    if name.startswith('announce_'):
        period_ns = round(float(name.split('_', 1)[1]) * 1e9)
        return _ANNOUNCE.sub(f'<leaseAnnouncement><sec>{period_ns // 10**9}</sec><nanosec>'
                             f'{period_ns % 10**9}</nanosec></leaseAnnouncement>', shipped)
    if name == 'udp' or name.startswith('shm_check_'):
        # NB: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps appends its own SHM
        # and UDPv4 transports to these, so neither removes or replaces rmw's shared memory
        desc = ('<transport_descriptor><transport_id>t</transport_id><type>UDPv4</type>'
                '<interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>'
                '</transport_descriptor>' if name == 'udp' else
                '<transport_descriptor><transport_id>t</transport_id><type>SHM</type>'
                f'<healthy_check_timeout_ms>{_check_ms(name)}</healthy_check_timeout_ms>'
                '</transport_descriptor><transport_descriptor><transport_id>u</transport_id>'
                '<type>UDPv4</type></transport_descriptor>')
        ids = '<transport_id>t</transport_id>' + (
            '<transport_id>u</transport_id>' if name != 'udp' else '')
        out = shipped.replace('<profiles xmlns="http://www.eprosima.com/XMLSchemas/'
                              'fastRTPS_Profiles">',
                              '<profiles xmlns="http://www.eprosima.com/XMLSchemas/'
                              f'fastRTPS_Profiles"><transport_descriptors>{desc}'
                              '</transport_descriptors>')
        return out.replace('<rtps>', f'<rtps><userTransports>{ids}</userTransports>'
                           '<useBuiltinTransports>false</useBuiltinTransports>')
    raise SystemExit(f'unknown profile {name!r} (shipped, default, previous, shm, '
                     'announce_<s>, udp, shm_check_<s>)')


def _discovery_server(env: dict):
    """``fast-discovery-server`` (shipped with the Fast DDS wheels) on 127.0.0.1, port
    11811 + the domain id; returns (process, the ROS_DISCOVERY_SERVER value)."""
    port = 11811 + int(env.get('ROS_DOMAIN_ID', '0'))
    venv = Path(sys.prefix)
    libs = [str(venv / 'lib'), *map(str, (venv / 'lib').glob('python3*/site-packages/'
                                                              'ros_rmw_fastrtps_cpp.libs'))]
    server_env = dict(env, LD_LIBRARY_PATH=':'.join(libs))
    proc = subprocess.Popen([str(venv / 'bin' / 'fast-discovery-server'), '-i', '0', '-l',
                             '127.0.0.1', '-p', str(port)], env=server_env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    return proc, f'127.0.0.1:{port}'


def _check_ms(name: str) -> int:
    return round(float(name.rsplit('_', 1)[1]) * 1000) if name.startswith('shm_check_') else 0


def _qos(reader: bool = False):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    best_effort = reader and os.environ.get('BENCH_DISCOVERY_READER') == 'best_effort'
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                      else ReliabilityPolicy.RELIABLE)


def _fastdds_warnings_to_stdout() -> None:
    """Fast DDS's log at Warning verbosity (its default is Error) on this process's stdout:
    the shared-memory transport reports there when it finds a port it writes to dead
    (``SHM Port <n> failure: the port is marked as not ok!``)."""
    import ctypes
    lib = ctypes.CDLL('libfastrtps.so.2.14', mode=ctypes.RTLD_GLOBAL)
    lib._ZN8eprosima7fastdds3dds3Log12SetVerbosityENS2_4KindE(1)      # Log::Kind::Warning


def role_old() -> int:
    """Publish ``in`` at 200 Hz; print ``echo <run> <wall ns>`` at the first sample of every
    run id on ``out`` (the run id travels in ``vector.x``)."""
    from geometry_msgs.msg import Vector3Stamped
    import rclpy

    from lct_ff.ros import convert
    rclpy.init()
    if os.environ.get('BENCH_DISCOVERY_FASTDDS_LOG') == '1':
        _fastdds_warnings_to_stdout()
    node = rclpy.create_node('bench_discovery_old')
    pub = node.create_publisher(Vector3Stamped, TOPIC_IN, _qos())
    writer = convert.Vector3StampedWriter('bench')
    seen = set()

    def on_out(msg: bytes) -> None:
        run = int(convert.vector3_from_msg(msg)[1][0])
        if run not in seen:
            seen.add(run)
            print(f'echo {run} {time.time_ns()}', flush=True)
    node.create_subscription(Vector3Stamped, TOPIC_OUT, on_out, _qos(), raw=True)
    node.create_timer(0.005, lambda: pub.publish(writer.fill(time.time_ns(), (0, 0, 0))))
    return _serve(rclpy, node)


def _serve(rclpy, node) -> int:
    """Say ``ready`` to the parent, then spin ``node`` until the parent stops this process."""
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, Exception):  # noqa: BLE001 - stopped by the parent
        pass
    return 0


def role_new(run: int) -> int:
    """The restarted node: prints one JSON line of event wall times (ns) and exits."""
    t = {'imported': 0}
    if os.environ.get('BENCH_DISCOVERY_FRESH_ID') == '1':
        # a participant id (hence UDP and shared-memory port numbers) no earlier process of
        # this benchmark used: the killed process's ports are not reused
        path = Path(os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'])
        fresh = path.with_name(f'{path.stem}_run{run}.xml')
        fresh.write_text(path.read_text().replace(
            '<rtps>', f'<rtps><participantID>{2 + run}</participantID>', 1))
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(fresh)
    from geometry_msgs.msg import Vector3Stamped
    import numpy  # noqa: F401 - what every lct_ff node imports
    import rclpy
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    from lct_ff.ros import convert
    t['imported'] = time.time_ns()
    if os.environ.get('BENCH_DISCOVERY_HOLD_ID') == '1':
        # a participant made first takes the killed process's participant id (its ports):
        # the measured one then has another
        hold = rclpy.Context()
        rclpy.init(context=hold)
        rclpy.create_node('bench_discovery_hold', context=hold)
    rclpy.init()
    t['init'] = time.time_ns()
    node = rclpy.create_node(f'bench_discovery_new_{run}')
    writer = convert.Vector3StampedWriter('bench')

    def mark(name):
        return lambda *_: t.setdefault(name, time.time_ns())
    pub = node.create_publisher(Vector3Stamped, TOPIC_OUT, _qos(),
                                event_callbacks=PublisherEventCallbacks(
                                    matched=mark('pub matched')))

    def on_in(msg: bytes) -> None:
        t.setdefault('first in', time.time_ns())
        pub.publish(writer.fill(time.time_ns(), (run, 0, 0)))
    node.create_subscription(Vector3Stamped, TOPIC_IN, on_in, _qos(True), raw=True,
                             event_callbacks=SubscriptionEventCallbacks(
                                 matched=mark('sub matched')))
    t['node'] = time.time_ns()
    t['spinning'] = time.time_ns()
    printed = False
    try:
        while True:          # as a node: until stopped (SIGKILL by the parent, the restart)
            rclpy.spin_once(node, timeout_sec=0.05)
            if not printed and 'first in' in t and time.time_ns() - t['first in'] > 0.3e9:
                print(json.dumps(t), flush=True)
                printed = True
    except (KeyboardInterrupt, Exception):  # noqa: BLE001 - stopped by the parent
        return 0


def role_idle() -> int:
    """A participant with one node and nothing else, spinning until stopped."""
    import rclpy
    rclpy.init()
    node = rclpy.create_node(f'bench_discovery_idle_{os.getpid()}')
    return _serve(rclpy, node)


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (``/proc/<pid>/stat``)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def idle_cpu(profile: str, n: int, seconds: float, env: dict) -> float:
    """CPU per idle participant (ms per s) over ``seconds``, ``n`` of them on ``profile``,
    measured after their initial announcements are over: what the periodic discovery
    traffic costs."""
    env = dict(env)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = path = _profile_file(profile)
    me = [sys.executable, str(Path(__file__).resolve())]
    procs = [subprocess.Popen(me + ['--role', 'idle'], stdout=subprocess.PIPE, text=True,
                              env=env) for _ in range(n)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == 'ready'
        time.sleep(3.0)          # initial announcements (20 x 0.1 s) over
        c0 = [_cpu_s(p.pid) for p in procs]
        time.sleep(seconds)
        c1 = [_cpu_s(p.pid) for p in procs]
    finally:
        stop_all(procs)
        os.unlink(path)
    return statistics.mean(b - a for a, b in zip(c0, c1)) / seconds * 1e3


def measure(profile: str, repeat: int, env: dict, gap_s: float = 0.0,
            stop_signal=signal.SIGKILL) -> list[dict]:
    env = dict(env)
    if profile.endswith('/be'):      # the new process's subscription best effort
        profile = profile[:-3]
        env['BENCH_DISCOVERY_READER'] = 'best_effort'
    if profile.endswith('/hold'):    # the new process's participant on another id
        profile = profile[:-5]
        env['BENCH_DISCOVERY_HOLD_ID'] = '1'
    if profile.endswith('/fresh'):   # the new process never reuses a killed one's ports
        profile = profile[:-6]
        env['BENCH_DISCOVERY_FRESH_ID'] = '1'
    server = None
    if profile.endswith('/ds'):      # Fast DDS discovery server on 127.0.0.1
        profile = profile[:-3]
        server, env['ROS_DISCOVERY_SERVER'] = _discovery_server(env)
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = path = _profile_file(profile)
    me = [sys.executable, str(Path(__file__).resolve())]
    old = subprocess.Popen(me + ['--role', 'old'], stdout=subprocess.PIPE, text=True, env=env)
    echoes: queue.Queue = queue.Queue()
    fastdds_log = []            # (wall ns at receipt, line): the old process's Fast DDS log

    def read_old():
        for raw in old.stdout:
            if raw.startswith(('echo', 'ready')):
                echoes.put(raw.split())
            elif raw.strip():
                fastdds_log.append((time.time_ns(), raw.strip()))
    threading.Thread(target=read_old, daemon=True).start()
    rows = []
    new = None
    try:
        assert echoes.get(timeout=60) == ['ready']
        time.sleep(3.0)          # past the old participant's initial announcements
        for run in range(repeat + 1):
            if new is not None:  # the restart: SIGKILL and start again (at once by default)
                stop(new, stop_signal, timeout_s=10.0)
                time.sleep(gap_s)
            t_spawn = time.time_ns()
            new = subprocess.Popen(me + ['--role', 'new', '--run', str(run)], env=env,
                                   stdout=subprocess.PIPE, text=True)
            ev = json.loads(new.stdout.readline())
            line = echoes.get(timeout=60)             # the old process's echo of this run
            if line[:2] == ['echo', str(run)]:
                ev['first out at old'] = int(line[2])
            if run:              # run 0 is the first start, not a restart
                log = [(round((t - t_spawn) * 1e-9, 3), text) for t, text in fastdds_log
                       if t >= t_spawn]
                fastdds_log.clear()
                rows.append({k: (v - t_spawn) * 1e-9 for k, v in ev.items()}
                            | {'spawn_wall_s': t_spawn * 1e-9, 'pid': new.pid,
                               'fastdds_log_at_old': log})
            fastdds_log.clear()
    finally:
        stop_all([p for p in (new, old, server) if p is not None], signal.SIGTERM)
        for f in Path(path).parent.glob(Path(path).stem + '*.xml'):   # and /fresh's copies
            f.unlink()
    return rows


def _collapse_log(log: list) -> dict:
    """Fast DDS log lines without colours and their own timestamp, each distinct text with
    the times (s after the spawn) it was printed at."""
    out: dict = {}
    for t_s, text in log:
        text = re.sub(r'\x1b\[[0-9;]*m', '', text)
        text = re.sub(r'^\d{4}-\d\d-\d\d [\d:.]+ ', '', text)
        out.setdefault(text, []).append(t_s)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--role', choices=('old', 'new', 'idle'), help=argparse.SUPPRESS)
    ap.add_argument('--run', type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--profiles', nargs='+', default=['previous', 'shipped'])
    ap.add_argument('--gap-s', type=float, default=0.0,
                    help='wait this long between the SIGKILL and the restart')
    ap.add_argument('--stop', choices=('kill', 'int'), default='kill',
                    help='how the previous new process is stopped: SIGKILL (a crash) or '
                    'SIGINT (an orderly stop)')
    ap.add_argument('--fastdds-log', action='store_true',
                    help="print the old process's Fast DDS warnings per restart (s after the "
                    'spawn), e.g. when its shared-memory transport finds a port dead')
    ap.add_argument('--idle-cpu', type=int, metavar='N', default=0,
                    help='instead: CPU (ms/s) per idle participant, N of them, per profile')
    ap.add_argument('--idle-s', type=float, default=10.0,
                    help='how long --idle-cpu measures')
    ap.add_argument('--json', type=Path)
    a = ap.parse_args()
    from lct_ff.env import apply_safe_defaults
    if a.role == 'old':
        apply_safe_defaults()
        return role_old()
    if a.role == 'new':
        apply_safe_defaults()
        return role_new(a.run)
    if a.role == 'idle':
        apply_safe_defaults()
        return role_idle()
    env = apply_safe_defaults(dict(os.environ))
    if a.idle_cpu:
        print(f'load average {os.getloadavg()}')
        for profile in a.profiles:
            print(f'{profile}: {idle_cpu(profile, a.idle_cpu, a.idle_s, env):.2f} ms CPU per s '
                  f'per idle participant ({a.idle_cpu} participants)', flush=True)
        print(f'load average {os.getloadavg()}')
        return 0
    if a.fastdds_log:
        env['BENCH_DISCOVERY_FASTDDS_LOG'] = '1'
    result = {'load_before': os.getloadavg()}
    print(f'load average {os.getloadavg()}')
    print('| profile | ' + ' | '.join(EVENTS) + ' |')
    print('|---' * (len(EVENTS) + 1) + '|')
    for profile in a.profiles:
        rows = measure(profile, a.repeat, env, a.gap_s,
                       signal.SIGKILL if a.stop == 'kill' else signal.SIGINT)
        result[profile] = rows
        cells = []
        for e in EVENTS:
            v = [r[e] for r in rows if e in r]
            cells.append(f'{statistics.median(v):.3f} ({min(v):.2f}-{max(v):.2f})' if v
                         else '-')
        print(f'| {profile} | ' + ' | '.join(cells) + ' |', flush=True)
        if a.fastdds_log:
            for i, r in enumerate(rows, 1):
                for text, times in _collapse_log(r['fastdds_log_at_old']).items():
                    print(f'  restart {i}: {len(times)} x from {times[0]:.3f} to '
                          f'{times[-1]:.3f} s: {text}')
    result['load_after'] = os.getloadavg()
    print(f'load average {os.getloadavg()}')
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
