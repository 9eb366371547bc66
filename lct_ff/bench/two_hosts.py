"""The bench split over two hosts, emulated by two network namespaces (:mod:`.netns`).

The split a hardware bench uses: the **bench PC** runs the ADCS/hexapod bridge
(``adcs_source``), the gyro driver (``gyro_driver``, the MCU's serial link) and the recorder;
the **terminal PC** runs ``gyro_calibrator``, ``attitude_propagator`` and ``fsm_commander``.
Every sample crosses the wire twice: /gyro/rate_raw and /adcs/attitude go to the terminal, the
terminal's outputs come back to the recorder.

Discovery uses only what two real PCs would: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no
multicast; each participant announces itself to 127.0.0.1) plus ``ROS_STATIC_PEERS`` = the
other PC's address (rmw_fastrtps adds it to the initial peers and announces there by unicast).
A capture in each namespace and one on the machine's own interfaces check that nothing is
multicast or broadcast, nothing but RTPS over unicast IPv4 crosses the veth, and nothing with
the veth's addresses appears on the machine's interfaces.

:func:`run_two_hosts` makes the namespaces, runs the graph (:class:`lct_ff.bench.BenchGraph`,
its monitor inside the terminal namespace) and returns rates, losses, latencies, the
recorder's bag as read back by ``rosbags``, and the capture summaries; with ``baseline`` it
first runs the same graph with every node on the terminal host, as the yardstick of the same
machine at the same time. The namespaces are deleted even when a run fails.

    sudo .venv/bin/python scripts/two_hosts.py --duration 30
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from lct_ff.bench import GRAPH, RECORDER, BenchGraph, BenchOptions, summarise
from lct_ff.bench.netns import Capture, HostPair, remove_stale, summarise_capture
from lct_ff.bench.proc import wait_or_kill
from lct_ff.env import CHECKOUT_DIR, apply_safe_defaults
from lct_ff.errors import LctFfError

#: the nodes of each PC; the optical head (the optical GSE and QPD of the bench, standing in
#: for the mirror driver's wire too) is bench-side equipment: the DAC codes cross back to it
BENCH_PC = ('adcs_source', 'gyro_driver', 'recorder', 'optical_head')
TERMINAL_PC = ('gyro_calibrator', 'attitude_propagator', 'fsm_commander')


def split_hosts(names) -> dict[str, str]:
    """``{node: 'bench' | 'terminal'}`` for the graph's node names; a node that belongs to
    neither PC is refused by name (a new node must be placed, not guessed)."""
    unknown = [n for n in names if n not in BENCH_PC + TERMINAL_PC]
    if unknown:
        raise LctFfError(f'nodes {unknown} are on neither PC of the split: add them to '
                         f'BENCH_PC {BENCH_PC} or TERMINAL_PC {TERMINAL_PC}')
    return {n: 'bench' if n in BENCH_PC else 'terminal' for n in names}
#: the domain inside the namespaces (isolated from the machine's own, so any id is private)
DOMAIN_ID = 46
#: topics the recorder on the bench PC must hold in full (streams at the gyro rate)
RECORDED_STREAMS = ('/gyro/rate_raw', '/gyro/rate', '/lct/attitude', '/fsm/command',
                    '/fsm/dac')


# --------------------------------------------------------------------------------------------
# inside the terminal namespace: the graph, with the bench PC's nodes started over there
# --------------------------------------------------------------------------------------------
def _split_graph_class():

    class SplitGraph(BenchGraph):
        """A bench graph whose nodes start on the host given by ``host_of`` (a command
        prefix and the environment additions of each host)."""

        #: a node stopping across the veth had not exited 10 s after SIGINT in 1 of about 5
        #: quiet runs (cause not established); it gets longer before it is killed
        stop_timeout_s = 30.0

        def __init__(self, opts, host_of: dict, prefix: dict, env_add: dict):
            super().__init__(opts)
            self.host_of, self.prefix, self.env_add = host_of, prefix, env_add

        def start(self, name: str, cmd: list[str] | None = None) -> None:
            if cmd is None:
                raise LctFfError(f'{name}: a node of the split graph is started with its '
                                 'command')
            role = self.host_of[name]
            env = self.env
            self.env = {**env, **self.env_add[role]}
            try:
                super().start(name, self.prefix[role] + list(cmd))
            finally:
                self.env = env

    return SplitGraph


def _inner(spec: dict) -> dict:
    """Run the graph as ``spec`` says (in the terminal namespace) and summarise it."""
    run_dir = Path(spec['run_dir'])
    bag = run_dir / 'bag'
    opts = BenchOptions(duration_s=spec['duration_s'], rate_hz=spec['rate_hz'], offline=False,
                        quiet=True, run_dir=run_dir, specs=graph_specs(),
                        extra_overrides={'recorder': {'output': str(bag)}},
                        chain_cpus=spec['chain_cpus'])
    graph = _split_graph_class()(opts, spec['host_of'], spec['prefix'], spec['env_add'])
    with graph as g:
        cpu = g.run()
    s = summarise(g.monitor, g.params, g.epoch_ns, g.duration_s)
    out = {'topics': s['topics'], 'chain_lost': s['chain_lost'],
           'latency_ms': s['latency_ms'], 'rmse_alpha_deg': s['rmse_alpha_deg'],
           # with their counters (rejections, gaps, skipped samples): a loss explains itself
           'nodes': {n: {'level': d['level'], 'message': d['message'], 'values': d['values']}
                     for n, d in s['nodes'].items()},
           'exit_codes': g.exit_codes, 'epoch_ns': g.epoch_ns,
           'window_s': s['window_s'], 'rate_hz': g.rate_hz,
           'cpu_percent_of_one_core': {k: round(v, 2) for k, v in cpu.items()},
           'host_of': spec['host_of']}
    # lazy: lct_ff.ros loads rclpy at import; only _inner() needs it
    from lct_ff.ros import convert
    seen = {t: {convert.stamp_to_ns(m.header.stamp) for m in g.monitor.msgs.get(t, [])}
            for t in RECORDED_STREAMS}
    out['recorder'] = bag_check(bag, g.epoch_ns, s['window_s'], seen)
    return out


def graph_specs() -> list:
    """The bench graph and the recorder."""
    return [*GRAPH, RECORDER]


def bag_check(bag: Path, epoch_ns: int, window_s, published: dict) -> dict:
    """Count the recorder's streams with ``rosbags`` (an independent reader): messages in the
    window, those of ``published`` (``{topic: stamps}``, what the monitor received; the
    commander withholds stale commands from /fsm/dac, so the grid is not the reference)
    missing from the bag, and the age of each at the recorder (log time minus stamp: for the
    terminal's topics, the hop back to the bench PC)."""
    # lazy: rosbags is slow to import; only bag_check() needs it
    from rosbags.highlevel import AnyReader

    # lazy: rosbags is slow to import; only bag_check() needs it
    from rosbags.typesys import Stores, get_typestore

    t0 = epoch_ns + int(window_s[0] * 1e9)
    t1 = epoch_ns + int(window_s[1] * 1e9)
    stamps: dict[str, list] = {t: [] for t in RECORDED_STREAMS}
    ages: dict[str, list] = {t: [] for t in RECORDED_STREAMS}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic in stamps]
        for conn, log_ns, raw in r.messages(connections=conns):
            msg = r.deserialize(raw, conn.msgtype)
            t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            stamps[conn.topic].append(t)
            ages[conn.topic].append(log_ns - t)
    out = {}
    for topic in RECORDED_STREAMS:
        t = np.asarray(stamps[topic], np.int64)
        a = np.asarray(ages[topic], np.int64)
        sel = (t >= t0) & (t <= t1)
        ref = np.array(sorted(published.get(topic, ())), np.int64)
        ref = ref[(ref >= t0) & (ref <= t1)]
        expected, missing = int(ref.size), int(np.setdiff1d(ref, t[sel]).size)
        age = a[sel] * 1e-6
        out[topic] = {'count': int(sel.sum()), 'expected': expected, 'lost': missing,
                      'age_ms': ({'median': round(float(np.median(age)), 3),
                                  'p99': round(float(np.percentile(age, 99)), 3)}
                                 if age.size else {})}
    return out


def _child_base_env() -> dict:
    """This process's environment with the safe defaults, and this checkout first on
    PYTHONPATH (the processes in the namespaces import the same lct_ff as the caller)."""
    env = apply_safe_defaults(os.environ.copy())
    if CHECKOUT_DIR is not None:
        env['PYTHONPATH'] = os.pathsep.join([str(CHECKOUT_DIR)] + [
            p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    return env


def _probe(role: str, seconds: float) -> int:
    """A bare publisher (``pub``) or subscriber (``sub``) of /lct_ff_probe for ``seconds``;
    the subscriber returns how many messages it received."""
    apply_safe_defaults()
    # lazy: rclpy is slow to import; only _probe() needs it
    import rclpy

    # lazy: rclpy is slow to import; only _probe() needs it
    from std_msgs.msg import UInt32
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f'lct_ff_probe_{role}', context=ctx)
    got = [0]
    if role == 'pub':
        pub = node.create_publisher(UInt32, '/lct_ff_probe', 10)
        node.create_timer(0.01, lambda: pub.publish(UInt32(data=1)))
    else:
        node.create_subscription(UInt32, '/lct_ff_probe',
                                 lambda _m: got.__setitem__(0, got[0] + 1), 10)
    # lazy: rclpy is slow to import; only _probe() needs it
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return got[0]


def probe_discovery(pair: HostPair, static_peers: bool, seconds: float = 6.0) -> int:
    """Messages a subscriber on the terminal host gets in ``seconds`` from a publisher on the
    bench host, both with LOCALHOST discovery, with or without ROS_STATIC_PEERS."""
    base = _child_base_env()
    procs = {}
    for role, kind in (('bench', 'pub'), ('terminal', 'sub')):
        env = pair.ros_env(role, base, DOMAIN_ID)
        if not static_peers:
            env.pop('ROS_STATIC_PEERS')
        procs[kind] = pair.popen(role, [sys.executable, '-m', 'lct_ff.bench.two_hosts', '--probe',
                                        kind, '--duration', str(seconds + (kind == 'pub'))],
                                 env=env, stdout=subprocess.PIPE, text=True)
    out, _ = procs['sub'].communicate(timeout=seconds + 60.0)
    procs['pub'].communicate(timeout=60.0)
    if procs['sub'].returncode != 0:
        raise LctFfError(f'the probe subscriber failed ({procs["sub"].returncode}): {out}')
    return int(out.strip().splitlines()[-1])


# --------------------------------------------------------------------------------------------
# the machine's side: namespaces, captures, the runs
# --------------------------------------------------------------------------------------------
def _run_inner(pair: HostPair, spec: dict, timeout_s: float) -> dict:
    run_dir = Path(spec['run_dir'])
    run_dir.mkdir(parents=True, exist_ok=True)
    out_json = run_dir / 'summary.json'
    spec = {**spec, 'out': str(out_json)}
    spec_file = run_dir / 'spec.json'
    spec_file.write_text(json.dumps(spec))
    env = {**_child_base_env(), **spec['env_add']['terminal']}
    load0 = os.getloadavg()[0]
    with open(run_dir / 'inner.log', 'w') as log:
        p = pair.popen('terminal', [sys.executable, '-m', 'lct_ff.bench.two_hosts', '--inner',
                                    str(spec_file)], env=env, stdout=log,
                       stderr=subprocess.STDOUT)
        code = wait_or_kill(p, timeout_s)
    if code != 0 or not out_json.is_file():
        raise LctFfError(f'the graph in the namespaces failed ({code}); its log '
                         f'({run_dir / "inner.log"}) ends:\n'
                         + (run_dir / 'inner.log').read_text()[-3000:])
    out = json.loads(out_json.read_text())
    # the machine's 1-minute load average before and after the run (timings move with it)
    out['load_avg'] = [round(load0, 2), round(os.getloadavg()[0], 2)]
    return out


def run_two_hosts(duration_s: float = 30.0, rate_hz: float = 200.0,
                  work_dir: Path | None = None, baseline: bool = True,
                  subnet: str = '10.77.0.0/24', chain_cpus: str = 'none') -> dict:
    """Run the split graph (and, with ``baseline``, first the same graph on one host).

    Returns ``{'split': summary, 'one_host': summary or None, 'captures': {...},
    'namespaces_left': [...], 'addresses': {...}}``; each summary has the per-topic
    rates/losses/ages seen on the terminal PC, the chain losses, the commander's latency, the
    recorder's bag check and the exit codes. ``chain_cpus`` is ``lct-ff bench --chain-cpus``;
    the default ``none`` leaves placement to the scheduler, as two PCs would have their own
    cores (``auto`` would put the chain of both hosts on one CPU).
    """
    if not 10.0 <= rate_hz <= 1000.0:
        raise LctFfError(f'rate must be within 10..1000 Hz, got {rate_hz:g}')
    if not 3.0 <= duration_s <= 3600.0:
        raise LctFfError(f'duration must be within 3..3600 s, got {duration_s:g}')
    work = Path(work_dir or tempfile.mkdtemp(prefix='lct_ff_two_hosts_'))
    work.mkdir(parents=True, exist_ok=True)
    removed = remove_stale()
    result: dict = {'stale_namespaces_removed': removed, 'rate_hz': rate_hz,
                    'duration_s': duration_s}
    timeout_s = duration_s + 180.0
    pair = HostPair(('bench', 'terminal'), subnet)
    try:
        with pair:
            env_add = {role: {k: v for k, v in pair.ros_env(role, {}, DOMAIN_ID).items()}
                       for role in pair.roles}
            prefix = {'bench': pair.exec_prefix('bench'), 'terminal': []}
            result['addresses'] = dict(pair.addr)
            result['namespaces'] = dict(pair.ns)
            result['discovery'] = env_add
            result['interfaces'] = {role: pair.interfaces(role) for role in pair.roles}
            allowed = set(pair.addr.values())
            if baseline:
                spec = {'duration_s': duration_s, 'rate_hz': rate_hz,
                        'run_dir': str(work / 'one_host'), 'prefix': prefix,
                        'env_add': env_add, 'chain_cpus': chain_cpus,
                        'host_of': {s.name: 'terminal' for s in graph_specs()}}
                result['one_host'] = _run_inner(pair, spec, timeout_s)
            host_of = split_hosts([s.name for s in graph_specs()])
            spec = {'duration_s': duration_s, 'rate_hz': rate_hz,
                    'run_dir': str(work / 'split'), 'prefix': prefix, 'env_add': env_add,
                    'host_of': host_of, 'chain_cpus': chain_cpus}
            caps = {role: Capture(work / f'{role}.pcap', pair, role) for role in pair.roles}
            caps['machine'] = Capture(work / 'machine.pcap', bpf=f'net {pair.subnet}')
            for c in caps.values():
                c.__enter__()
            t0 = time.monotonic()
            try:
                result['split'] = _run_inner(pair, spec, timeout_s)
            finally:
                for c in caps.values():
                    c.stop()
            result['split_wall_s'] = round(time.monotonic() - t0, 1)
            result['captures'] = {
                role: summarise_capture(caps[role].path, allowed,
                                        pair.ifindex(role) if role in pair.ns else None)
                for role in caps}
    finally:
        result['namespaces_left'] = [r for r, there in pair.exists().items() if there]
    return result


def format_result(r: dict) -> str:
    lines = [f'lct_ff bench split over two hosts (network namespaces, veth '
             f'{r["addresses"]["bench"]} <-> {r["addresses"]["terminal"]}), '
             f'{r["rate_hz"]:g} Hz, {r["duration_s"]:g} s',
             f'discovery: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_STATIC_PEERS '
             f'bench={r["discovery"]["bench"]["ROS_STATIC_PEERS"]} '
             f'terminal={r["discovery"]["terminal"]["ROS_STATIC_PEERS"]}', '']
    runs = [('split', r['split'])] + ([('one host', r['one_host'])] if r.get('one_host') else [])
    lines.append(f'{"topic (seen on the terminal PC)":<34} ' + ' '.join(
        f'{name + " rate/lost/age p50,p99 ms":>38}' for name, _ in runs))
    for topic in r['split']['topics']:
        cells = []
        for _, s in runs:
            e = s['topics'][topic]
            age = e.get('latency_ms') or {}
            cells.append(f'{e["rate_hz"]:>9.2f} {e.get("lost", "-")!s:>4} '
                         f'{age.get("median", float("nan")):>6.2f},'
                         f'{age.get("p99", float("nan")):<6.2f}')
        lines.append(f'{topic:<34} ' + ' '.join(f'{c:>38}' for c in cells))
    for name, s in runs:
        lat = s['latency_ms'] or {}
        lines.append(f'{name}: load average {s.get("load_avg")}; chain losses '
                     f'{s["chain_lost"]}; gyro stamp -> FSM command '
                     f'(commander) median {lat.get("median", float("nan")):.2f} ms, p99 '
                     f'{lat.get("p99", float("nan")):.2f} ms, max '
                     f'{lat.get("max", float("nan")):.2f} ms; exit codes {s["exit_codes"]}')
        rec = s['recorder']
        lines.append('  recorder (bench PC, read back by rosbags): ' + ', '.join(
            f'{t} {e["count"]}/{e["expected"]} lost {e["lost"]} age p50 '
            f'{e["age_ms"].get("median", float("nan")):.2f} ms' for t, e in rec.items()))
    lines.append('')
    for role, c in r.get('captures', {}).items():
        lines.append(f'capture {role}: {c["packets"]} packets, multicast {c["multicast"]}, '
                     f'broadcast {c["broadcast"]}, not IPv4 {c["not_ipv4"]}, foreign '
                     f'{c["foreign"]}; RTPS {c["rtps"]}, ICMP port unreachable '
                     f'{c["icmp_port_unreachable"]}, IP fragments {c["ip_fragments"]}, other '
                     f'{c["other"]}; veth unicast '
                     f'{c["veth_unicast"]}, loopback {c["loopback"]}')
    lines.append(f'namespaces left after the run: {r["namespaces_left"] or "none"}')
    return '\n'.join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description='the bench split over two network namespaces')
    p.add_argument('--inner', type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument('--probe', choices=('pub', 'sub'), default=None, help=argparse.SUPPRESS)
    p.add_argument('--duration', type=float, default=30.0)
    p.add_argument('--rate-hz', type=float, default=200.0)
    p.add_argument('--no-baseline', action='store_true')
    p.add_argument('--work-dir', type=Path, default=None)
    p.add_argument('--chain-cpus', default='none', metavar='auto|none|LIST')
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args(argv)
    if args.probe is not None:
        print(_probe(args.probe, args.duration))
        return 0
    if args.inner is not None:
        spec = json.loads(args.inner.read_text())
        out = _inner(spec)
        Path(spec['out']).write_text(json.dumps(out, indent=1, default=str))
        return 0
    r = run_two_hosts(args.duration, args.rate_hz, args.work_dir, not args.no_baseline,
                      chain_cpus=args.chain_cpus)
    print(format_result(r))
    if args.json:
        args.json.write_text(json.dumps(r, indent=1, default=str) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
