#!/usr/bin/env python3
"""Recorder throughput: mixed small messages at a target rate, counted in the bag afterwards.

Starts the recorder node and a publisher in separate processes (real Fast DDS over
loopback, LOCALHOST discovery, a domain id of its own), publishes ``--rate`` messages/s for
``--duration`` s spread over four types (Vector3Stamped, QuaternionStamped, Temperature,
String) on eight topics, waits until every reliable sample is acknowledged, stops the recorder
with SIGINT and counts what the bag holds per topic. Prints the achieved rate and the loss.

    .venv/bin/python scripts/benchmark.py recorder --rate 6000 --duration 10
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

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.bench.proc import stop  # noqa: E402
from lct_ff.env import apply_safe_defaults, domain_id_for_run  # noqa: E402

PUBLISHER = r'''
import json, sys, time
sys.path.insert(0, {root!r})
from lct_ff.env import apply_safe_defaults
apply_safe_defaults()
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from geometry_msgs.msg import Vector3Stamped, QuaternionStamped
from sensor_msgs.msg import Temperature
from std_msgs.msg import String
rclpy.init()
node = Node('bench_publisher')
qos = QoSProfile(depth=5000)
kinds = [Vector3Stamped, QuaternionStamped, Temperature, String]
pubs = [node.create_publisher(kinds[i % 4], f'/bench/t{{i}}', qos) for i in range(8)]
end = time.monotonic() + 30
while time.monotonic() < end and not all(p.get_subscription_count() for p in pubs):
    rclpy.spin_once(node, timeout_sec=0.02)
msgs = []
for i, p in enumerate(pubs):
    m = kinds[i % 4]()
    if hasattr(m, 'header'):
        m.header.frame_id = 'bench'
    else:
        m.data = 'x' * 24
    msgs.append(m)
rate, duration = {rate}, {duration}
n = int(rate * duration)
t0 = time.monotonic()
sent = [0] * 8
for k in range(n):
    i = k % 8
    m = msgs[i]
    if hasattr(m, 'header'):
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
    pubs[i].publish(m)
    sent[i] += 1
    # pace in bursts of 8 so the mean rate holds without a sleep per message
    if i == 7:
        lag = (k + 1) / rate - (time.monotonic() - t0)
        if lag > 0:
            time.sleep(lag)
elapsed = time.monotonic() - t0
acked = all(p.wait_for_all_acked(rclpy.duration.Duration(seconds=30)) for p in pubs)
print(json.dumps({{'sent': sent, 'elapsed_s': elapsed, 'acked': acked}}), flush=True)
'''


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rate', type=float, default=6000.0, help='messages/s in total')
    ap.add_argument('--duration', type=float, default=10.0, help='seconds of publishing')
    ap.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    ap.add_argument('--executor', default='events', choices=('events', 'single'))
    ap.add_argument('--keep', action='store_true', help='keep the bag (path printed)')
    args = ap.parse_args()
    env = apply_safe_defaults(dict(os.environ), domain_id=domain_id_for_run())
    env['PYTHONPATH'] = str(ROOT)
    tmp = Path(tempfile.mkdtemp(prefix='lct_ff_bench_'))
    bag = tmp / 'bench'
    rec_log = tmp / 'recorder.log'
    log_file = open(rec_log, 'w')
    rec = subprocess.Popen(
        [sys.executable, '-m', 'lct_ff.nodes.recorder', '--executor', args.executor,
         '--ros-args', '-p', f'output:={bag}', '-p', 'include_regex:=/bench/.*',
         '-p', f'compression:={args.compression}', '-p', 'queue_depth:=5000'],
        env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log_file)
    try:
        code = PUBLISHER.format(root=str(ROOT), rate=args.rate, duration=args.duration)
        pub = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                             text=True, timeout=args.duration * 4 + 90)
        if pub.returncode != 0:
            print(pub.stderr, file=sys.stderr)
            return 1
        res = json.loads(pub.stdout.strip().splitlines()[-1])
    finally:
        # SIGINT (the bag closed in order), SIGKILL if it has not exited 60 s later
        stopped = stop(rec, timeout_s=60.0)
        log_file.close()
    if stopped != 0:
        print(f'recorder: {stopped}; its log: {rec_log}', file=sys.stderr)
    from lct_ff.bag import bag_info, iter_raw
    info = bag_info(bag)
    recorded = {t: s.message_count for t, s in info.topics.items()}
    sent = {f'/bench/t{i}': n for i, n in enumerate(res['sent'])}
    total_sent = sum(sent.values())
    total_rec = sum(recorded.get(t, 0) for t in sent)
    times = [m.log_time_ns for m in iter_raw(bag)]
    span = (times[-1] - times[0]) * 1e-9 if len(times) > 1 else float('nan')
    print(f'published        {total_sent} messages in {res["elapsed_s"]:.2f} s '
          f'({total_sent / res["elapsed_s"]:.0f} msg/s offered, all acked: {res["acked"]})')
    print(f'recorded         {total_rec} messages over {span:.2f} s of receive time '
          f'({total_rec / span:.0f} msg/s)')
    print(f'lost             {total_sent - total_rec} '
          f'({100.0 * (total_sent - total_rec) / max(total_sent, 1):.3f} %)')
    print(f'bag              {info.size_bytes / 1e6:.2f} MB, {info.chunk_count} chunks '
          f'({args.compression}), executor {args.executor}')
    if args.keep:
        print(f'kept             {bag}')
    else:
        import shutil
        shutil.rmtree(tmp, ignore_errors=True)
    return 0 if total_sent == total_rec else 1


if __name__ == '__main__':
    time.sleep(0)
    sys.exit(main())
