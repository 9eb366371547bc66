#!/usr/bin/env python3
"""The floor of one rclpy hop between two processes on this machine (a benchmark, not a test).

A publisher process sends ``Vector3Stamped`` at ``--rate-hz`` from a sleeping loop (as a source
node does) to a subscriber process on the EventsExecutor, for ``--duration`` seconds per
variant, and prints the CPU per message of each side and the hop latency (publish call ->
callback, host clock):

- ``typed, spin_once``: message objects, ``spin_once`` per event (lct_ff before 2026-12-13);
- ``typed, slices``: message objects, the runner's one-second C++ spin slices;
- ``cdr, slices``: lct_ff's stream path: the publisher packs CDR bytes
  (``convert.Vector3StampedWriter``), the subscriber is ``raw=True`` and decodes them
  (``convert.vector3_from_msg``).

    .venv/bin/python scripts/benchmark.py hop                 # 10 s per variant
    .venv/bin/python scripts/benchmark.py hop --rate-hz 1000 --duration 5
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.env import apply_safe_defaults, domain_id_for_run  # noqa: E402

VARIANTS = {'typed, spin_once': ('typed', 'once'), 'typed, slices': ('typed', 'slices'),
            'cdr, slices': ('cdr', 'slices')}
TOPIC = '/lct_ff_hop_benchmark'


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _spin_for(executor, spin: str, seconds: float) -> None:
    from rclpy.task import Future
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        if spin == 'once':
            executor.spin_once(timeout_sec=min(0.1, left))
        else:
            executor.spin_until_future_complete(Future(), timeout_sec=min(1.0, left))


def role(name: str, wire: str, spin: str, rate_hz: float, duration_s: float) -> dict:
    from geometry_msgs.msg import Vector3Stamped
    import numpy as np
    import rclpy
    from rclpy.experimental import EventsExecutor

    from lct_ff.ros import convert
    from lct_ff.ros.qos import STREAM_QOS
    rclpy.init()
    node = rclpy.create_node(f'hop_{name}')
    executor = EventsExecutor()
    executor.add_node(node)
    out = {}
    if name == 'sub':
        lat = []

        def on_msg(msg):
            now = time.time_ns()
            t_ns, _ = convert.vector3_from_msg(msg)
            lat.append(now - t_ns)
        node.create_subscription(Vector3Stamped, TOPIC, on_msg, STREAM_QOS, raw=wire == 'cdr')
        while not lat:
            executor.spin_once(timeout_sec=0.1)
        n0, c0 = len(lat), _cpu_s()
        _spin_for(executor, spin, duration_s)
        n = len(lat) - n0
        ms = np.asarray(lat[n0:], float) * 1e-6
        out = {'messages': n, 'sub_cpu_us_per_msg': 1e6 * (_cpu_s() - c0) / max(n, 1),
               'latency_ms_median': float(np.median(ms)), 'latency_ms_p99':
               float(np.percentile(ms, 99))}
    else:
        pub = node.create_publisher(Vector3Stamped, TOPIC, STREAM_QOS)
        while pub.get_subscription_count() < 1:
            executor.spin_once(timeout_sec=0.05)
        writer = convert.Vector3StampedWriter('gyro')
        period_ns = round(1e9 / rate_hz)
        end = time.time_ns() + int((duration_s + 2.0) * 1e9)
        k, c0 = 0, _cpu_s()
        t_next = time.time_ns()
        while t_next < end:
            time.sleep(max(0.0, (t_next - time.time_ns()) * 1e-9))
            now = time.time_ns()            # stamped with the publish time: the hop alone
            if wire == 'cdr':
                pub.publish(writer.fill(now, (0.0, 0.0, 0.0)))
            else:
                msg = Vector3Stamped()
                msg.header.frame_id = 'gyro'
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
                pub.publish(msg)
            k += 1
            t_next += period_ns
        out = {'pub_cpu_us_per_msg': 1e6 * (_cpu_s() - c0) / k}
    node.destroy_node()
    rclpy.try_shutdown()
    return out


def run_variant(wire: str, spin: str, rate_hz: float, duration_s: float) -> dict:
    env = apply_safe_defaults(os.environ.copy(), domain_id=domain_id_for_run())
    args = [sys.executable, __file__, '--role']
    tail = ['--wire', wire, '--spin', spin, '--rate-hz', str(rate_hz), '--duration',
            str(duration_s)]
    sub = subprocess.Popen(args + ['sub'] + tail, env=env, stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen(args + ['pub'] + tail, env=env, stdout=subprocess.PIPE, text=True)
    res = {}
    for p in (sub, pub):
        stdout, _ = p.communicate(timeout=duration_s + 60)
        if p.returncode:
            raise SystemExit(f'benchmark_hop: a {p.args[3]} process failed ({p.returncode})')
        res.update(json.loads(stdout.strip().splitlines()[-1]))
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate-hz', type=float, default=200.0)
    p.add_argument('--duration', type=float, default=10.0, help='s per variant')
    p.add_argument('--role', choices=('pub', 'sub'), help=argparse.SUPPRESS)
    p.add_argument('--wire', choices=('typed', 'cdr'), default='cdr', help=argparse.SUPPRESS)
    p.add_argument('--spin', choices=('once', 'slices'), default='slices',
                   help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role:
        apply_safe_defaults()
        print(json.dumps(role(args.role, args.wire, args.spin, args.rate_hz, args.duration)))
        return 0
    print(f'one rclpy hop, Vector3Stamped at {args.rate_hz:g} Hz, {args.duration:g} s per '
          f'variant, {os.cpu_count()} cores, load avg '
          f'{" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    print(f'{"variant":<18} {"pub CPU us/msg":>15} {"sub CPU us/msg":>15} {"median ms":>10} '
          f'{"p99 ms":>8}')
    for label, (wire, spin) in VARIANTS.items():
        r = run_variant(wire, spin, args.rate_hz, args.duration)
        print(f'{label:<18} {r["pub_cpu_us_per_msg"]:>15.0f} {r["sub_cpu_us_per_msg"]:>15.0f} '
              f'{r["latency_ms_median"]:>10.3f} {r["latency_ms_p99"]:>8.3f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
