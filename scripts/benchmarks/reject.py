#!/usr/bin/env python3
"""CPU per rejected ``/adcs/attitude`` message: serialized (raw CDR) against message objects.

A flood of bad ADCS messages is handled one by one by ``gyro_calibrator`` and
``attitude_propagator``. This takes ``--n`` NaN messages from a real Fast DDS
subscription the way the executor does (``take_message``, then the node's callback) and
times the CPU (``time.process_time``) per message, for both subscription forms:

- ``raw``: the bytes (``raw=True``, what the nodes use): ``convert.quaternion_from_msg``
  unpacks them with one ``struct`` call;
- ``message``: rclpy builds a ``QuaternionStamped`` (four Python objects) and the callback
  reads its fields.

The callback is the calibrator's ``on_adcs`` (decode, frame check, count), the reject path of
the flood. Rounds alternate the two forms (``--rounds``), so a change of load hits both;
printed: median and range of µs per message, and the ratio message / raw per round.

    .venv/bin/python scripts/benchmark.py reject [--n 5000] [--rounds 5]
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=5000, help='messages per round and form')
    ap.add_argument('--rounds', type=int, default=5)
    a = ap.parse_args()
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    from geometry_msgs.msg import QuaternionStamped
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from lct_ff.nodes.gyro_calibrator import GyroCalibratorNode
    from lct_ff.ros import convert
    rclpy.init()
    cal = GyroCalibratorNode()
    probe = rclpy.create_node('benchmark_reject')
    qos = QoSProfile(depth=a.n, reliability=ReliabilityPolicy.RELIABLE)
    topic = '/benchmark_reject/adcs'
    subs = {raw: probe.create_subscription(QuaternionStamped, topic, lambda m: None, qos,
                                           raw=raw) for raw in (True, False)}
    pub = probe.create_publisher(QuaternionStamped, topic, qos)
    deadline = time.monotonic() + 20.0
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    writer = convert.QuaternionStampedWriter('hexapod')
    us = {True: [], False: []}
    print(f'load average {os.getloadavg()}')
    for _ in range(a.rounds):
        t0 = time.time_ns()
        for k in range(a.n):
            pub.publish(writer.fill(t0 + k, (math.nan, 0.0, 0.0, 1.0)))
        time.sleep(0.5)                          # every message in both queues
        for raw in (True, False):
            sub = subs[raw]
            c0, taken = time.process_time(), 0
            while True:
                got = sub.handle.take_message(QuaternionStamped, raw)
                if got is None:
                    break
                cal.on_adcs(got[0])
                taken += 1
            us[raw].append((time.process_time() - c0) / max(taken, 1) * 1e6)
            if taken != a.n:
                print(f'warning: took {taken} of {a.n} ({"raw" if raw else "message"})')
    rejected = cal.diag.rejected['adcs_malformed']
    for raw, name in ((True, 'raw'), (False, 'message')):
        v = us[raw]
        print(f'{name:8s} {statistics.median(v):7.2f} µs per message ({min(v):.2f}-{max(v):.2f})')
    ratios = [m / r for m, r in zip(us[False], us[True])]
    print(f'message / raw: {statistics.median(ratios):.2f} ({min(ratios):.2f}-{max(ratios):.2f})'
          f'; {rejected} rejected (expected {2 * a.n * a.rounds})')
    print(f'load average {os.getloadavg()}')
    cal.destroy_node()
    probe.destroy_node()
    rclpy.try_shutdown()
    return 0 if rejected == 2 * a.n * a.rounds else 1


if __name__ == '__main__':
    sys.exit(main())
