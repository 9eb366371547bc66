#!/usr/bin/env python3
"""Samples a starved reader loses, per Fast DDS profile (a benchmark, not a test).

A writer process publishes ``--topics`` ``std_msgs/Int64`` topics at ``--rate-hz`` (RELIABLE,
keep-last 10: lct_ff's stream history) to a reader process with a RELIABLE, keep-last 500
subscription on each (a recorder). The reader is stopped with SIGSTOP ``--rounds`` times for
each ``--stops`` duration (1.5 s apart) and prints how many samples it lost (gaps in each
topic's counter). Unset, ``FASTRTPS_DEFAULT_PROFILES_FILE`` is chosen per role as lct_ff does
(``lct_ff.env``): the writer on the chain's profile, the reader on the observers' (``--reader
observer``, a recorder's) or on the chain's (``--reader chain``, a chain node's); set, it
is used by both (to compare other profiles). docs/nodes.md, "Where a restart's time goes", has
the figures.

    .venv/bin/python scripts/benchmark.py starve [--stops 0.1 0.25 0.5] [--topics 10]
        [--reader observer|chain]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.bench.proc import stop_all  # noqa: E402


def role_writer(topics: int, rate_hz: float) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int64
    rclpy.init()
    node = rclpy.create_node('starve_writer')
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(Int64, f'/bench_starve/t{i}', qos) for i in range(topics)]
    k, t0 = 0, time.monotonic()
    try:
        while True:
            for p in pubs:
                p.publish(Int64(data=k))
            k += 1
            time.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
    except KeyboardInterrupt:
        return 0


def role_reader(topics: int, seconds: float) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int64
    rclpy.init()
    node = rclpy.create_node('starve_reader')
    qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
    seen = [[] for _ in range(topics)]
    for i in range(topics):
        node.create_subscription(Int64, f'/bench_starve/t{i}',
                                 lambda m, box=seen[i]: box.append(m.data), qos)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    lost = 0
    for s in seen:
        s = sorted(set(s))
        lost += (s[-1] - s[0] + 1 - len(s)) if s else 0
    print(json.dumps({'lost': lost, 'received': sum(len(s) for s in seen)}), flush=True)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--role', choices=('writer', 'reader'), help=argparse.SUPPRESS)
    ap.add_argument('--seconds', type=float, default=0.0, help=argparse.SUPPRESS)
    ap.add_argument('--stops', type=float, nargs='+', default=[0.1, 0.25, 0.5])
    ap.add_argument('--rounds', type=int, default=3)
    ap.add_argument('--topics', type=int, default=10)
    ap.add_argument('--rate-hz', type=float, default=200.0)
    ap.add_argument('--reader', choices=('observer', 'chain'), default='observer',
                    help="the reader's role: its shipped Fast DDS profile")
    a = ap.parse_args()
    given = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE')
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults(observer=a.role == 'reader' and a.reader == 'observer')
    if a.role == 'writer':
        return role_writer(a.topics, a.rate_hz)
    if a.role == 'reader':
        return role_reader(a.topics, a.seconds)
    me = [sys.executable, str(Path(__file__).resolve()), '--topics', str(a.topics)]
    print(f'load average {os.getloadavg()}; reader {a.reader}; profile '
          f'{given or "per role (lct_ff.env)"}')
    print('| stop s | rounds | lost | received |\n|---|---|---|---|')
    for stop_s in a.stops:
        seconds = 5.0 + a.rounds * (stop_s + 1.5) + 1.0
        w = subprocess.Popen(me + ['--role', 'writer', '--rate-hz', str(a.rate_hz)])
        r = subprocess.Popen(me + ['--role', 'reader', '--seconds', str(seconds),
                                   '--reader', a.reader],
                             stdout=subprocess.PIPE, text=True)
        try:
            time.sleep(5.0)      # discovered and flowing
            for _ in range(a.rounds):
                r.send_signal(signal.SIGSTOP)
                time.sleep(stop_s)
                r.send_signal(signal.SIGCONT)
                time.sleep(1.5)
            res = json.loads(r.stdout.readline())
            print(f'| {stop_s} | {a.rounds} | {res["lost"]} | {res["received"]} |', flush=True)
        finally:
            stop_all([w, r])        # the reader ends by itself once it has printed
    print(f'load average {os.getloadavg()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
