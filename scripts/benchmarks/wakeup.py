#!/usr/bin/env python3
"""How late a sleeping thread wakes on this machine, with and without a CPU wake-up latency
limit (a benchmark, not a test).

A process pinned to each CPU in turn sleeps to absolute targets 1 ms apart (``--period-ms``)
for ``--duration`` seconds and counts how late it woke; the machine is otherwise idle. Run
once with no request (the kernel's idle states: an idle vCPU halts) and once while this process
holds the Linux PM QoS limit ``--limit-us`` (``/dev/cpu_dma_latency``, what ``lct-ff bench``
holds; 0 = idle CPUs poll), it prints the median and p99 lateness and the share of wake-ups
later than 0.5, 1, 2 and 5 ms.

This is the floor under every hop of the node graph: each gyro sample wakes the driver's
ticker on an idle core, and a late wake-up there is latency the sample never recovers.

    .venv/bin/python scripts/benchmark.py wakeup                  # 20 s per CPU and mode
    .venv/bin/python scripts/benchmark.py wakeup --duration 60 --limit-us 10
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.ros.runner import CpuWakeupLatency  # noqa: E402

THRESHOLDS_MS = (0.5, 1.0, 2.0, 5.0)

_LOOP = r'''
import json, os, sys, time
cpu, duration_s, period_ns = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
os.sched_setaffinity(0, {cpu})
late = []
t = time.monotonic_ns() + period_ns
end = t + int(duration_s * 1e9)
while t < end:
    wait = t - time.monotonic_ns()
    if wait > 0:
        time.sleep(wait * 1e-9)
    now = time.monotonic_ns()
    late.append(now - t)
    t += period_ns
    if now > t:                       # a long stall: the next target still ahead
        t += (now - t) // period_ns * period_ns + period_ns
print(json.dumps(late))
'''


def run_cpu(cpu: int, duration_s: float, period_ms: float) -> list[int]:
    out = subprocess.run([sys.executable, '-c', _LOOP, str(cpu), str(duration_s),
                          str(int(period_ms * 1e6))], capture_output=True, text=True,
                         check=True, timeout=duration_s + 60)
    return json.loads(out.stdout)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--duration', type=float, default=20.0, help='s per CPU and mode')
    p.add_argument('--period-ms', type=float, default=1.0)
    p.add_argument('--limit-us', type=int, default=0,
                   help='the CPU wake-up latency limit of the second pass (us)')
    args = p.parse_args(argv)
    cpus = sorted(os.sched_getaffinity(0))
    rows = []
    for mode in ('kernel default', f'limit {args.limit_us} us'):
        hold = CpuWakeupLatency(args.limit_us) if mode.startswith('limit') else None
        note = hold.acquire() if hold else 'no request'
        if hold is not None and not hold.held:
            print(f'{note}: second pass skipped', file=sys.stderr)
            break
        try:
            for cpu in cpus:
                print(f'{mode}: CPU {cpu} for {args.duration:g} s ...', file=sys.stderr,
                      flush=True)
                late = run_cpu(cpu, args.duration, args.period_ms)
                srt = sorted(late)
                rows.append((mode, cpu, len(late), srt[len(srt) // 2] * 1e-3,
                             srt[int(0.99 * (len(srt) - 1))] * 1e-3,
                             [sum(x > th * 1e6 for x in late) for th in THRESHOLDS_MS],
                             srt[-1] * 1e-6))
        finally:
            if hold is not None:
                hold.release()
    print(f'\nwake-up lateness of a {args.period_ms:g} ms sleep loop, {args.duration:g} s per '
          f'CPU, load avg {" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    print(f'{"mode":<16} {"CPU":>3} {"wake-ups":>9} {"median us":>9} {"p99 us":>7} '
          + ' '.join(f'{">" + format(t, "g") + " ms":>10}' for t in THRESHOLDS_MS)
          + f' {"max ms":>7}')
    for mode, cpu, n, med, p99, counts, mx in rows:
        print(f'{mode:<16} {cpu:>3} {n:>9} {med:>9.1f} {p99:>7.1f} '
              + ' '.join(f'{100 * c / n:>9.3f}%' for c in counts) + f' {mx:>7.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
