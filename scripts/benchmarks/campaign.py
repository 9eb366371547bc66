#!/usr/bin/env python3
"""Benchmark of ``lct-ff campaign``: the same campaign on 1 and on 2 local Dask workers.

A 2-cell x 20-trial acquisition campaign (FOU ±0.1 and ±0.2 deg, the default gyro knowledge,
one seed) runs as a whole ``lct-ff campaign`` process with ``--workers 1`` and with
``--workers 2``, alternated ``--repeat`` times, each into a fresh folder. The script checks
the two tables are identical, then prints per run the whole-process wall time and the time the
cells took once the cluster was up (as the command prints it), their
medians and ranges, the ratio 2 workers / 1 worker per pair and the load average before and
after. Goal: 2 workers <= 0.6x the time of 1 worker. The machine is shared: a busy core makes
the 2-worker run wait for it, so read the ratio with the load average beside it.

    .venv/bin/python scripts/benchmark.py campaign [--repeat 3] [--trials 20] [--json OUT]

``--json OUT`` also writes the figures (per-run wall and cells times, the ratios per pair,
the phase medians, the load averages) for ``lct-ff report``.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[2]

SPEC = """experiment: acquisition
trials: {trials}
seeds: [0]
fixed: {{pattern: spiral, knowledge: gyro}}
grid: {{fou_half_angle_deg: [0.1, 0.2]}}
"""


def _run(spec: Path, out: Path, workers: int, env: dict) -> tuple:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, '-m', 'lct_ff.cli', 'campaign', str(spec), '--out',
                        str(out), '--workers', str(workers), '--no-progress'], env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f'campaign failed ({workers} workers): {r.stderr.strip()}')
    m = re.search(r'cells ([0-9.]+) s\)', r.stdout)
    per_worker = {}
    for line in (out / 'cells.jsonl').read_text().splitlines():
        rec = json.loads(line)
        if 'parts' in rec:              # a split cell: its part lines were counted
            continue
        per_worker[rec['pid']] = per_worker.get(rec['pid'], 0.0) + rec['cpu_s']
    phases = _phases(r.stdout)
    # what the command's own clock does not see: interpreter start and imports before it
    # runs (its start-up, read from /proc), and its exit
    outside = wall - float(re.search(r'run in ([0-9.]+) s', r.stdout).group(1)) \
        - phases['spec'] - phases['table + plots']
    phases['exit'] = outside - phases['start-up']
    return wall, float(m.group(1)), sum(per_worker.values()), max(per_worker.values()), phases


#: the phases of the command's "timing:" line, in its order
PHASES = ('start-up', 'spec', 'dask import', 'cluster start', 'worker check', 'cells',
          'cluster close', 'table + plots')


def _phases(stdout: str) -> dict:
    line = next(x for x in stdout.splitlines() if x.startswith('timing: '))
    return {name: float(re.search(re.escape(name) + r' ([0-9.]+) s', line).group(1))
            for name in PHASES}


def _spread(xs) -> str:
    return f'{statistics.median(xs):.2f} ({min(xs):.2f}-{max(xs):.2f})'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeat', type=int, default=3, help='alternated pairs (3)')
    ap.add_argument('--trials', type=int, default=20, help='trials per cell (20)')
    ap.add_argument('--json', help='also write the figures here')
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='bench_campaign_'))
    spec = tmp / 'spec.yaml'
    spec.write_text(SPEC.format(trials=args.trials))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    load0 = Path('/proc/loadavg').read_text().split()[:3]
    print(f'2 cells x {args.trials} trials, {args.repeat} alternated pairs on '
          f'{os.cpu_count()} cores; load average at start {" ".join(load0)}')
    res = {1: [], 2: []}
    for i in range(args.repeat):
        for n in ((1, 2) if i % 2 == 0 else (2, 1)):
            res[n].append(_run(spec, tmp / f'r{i}w{n}', n, env))
            w, c, cpu, busiest, ph = res[n][-1]
            print(f'  pair {i}: {n} worker(s): whole process {w:.2f} s, cells {c:.2f} s; '
                  f'CPU of the cells {cpu:.2f} s, of the busiest worker {busiest:.2f} s',
                  flush=True)
            print('    ' + ', '.join(f'{k} {v:.2f}' for k, v in ph.items()), flush=True)
        a = (tmp / f'r{i}w1' / 'results.csv').read_text()
        b = (tmp / f'r{i}w2' / 'results.csv').read_text()
        if a != b:
            print('the 1- and 2-worker tables differ: no timing is reported')
            return 1
    load1 = Path('/proc/loadavg').read_text().split()[:3]
    print('tables identical for 1 and 2 workers in every pair')
    for j, what in ((0, 'whole process'), (1, 'cells (cluster up -> last result)')):
        one = [r[j] for r in res[1]]
        two = [r[j] for r in res[2]]
        ratio = [b / a for a, b in zip(one, two)]
        print(f'{what}: 1 worker {_spread(one)} s, 2 workers {_spread(two)} s; ratio '
              f'2/1 median {statistics.median(ratio):.3f} (range {min(ratio):.3f}-'
              f'{max(ratio):.3f})')
    print('where the time goes (median s, 1 worker / 2 workers; "start-up": interpreter '
          'start and imports until the command runs; "exit": from its last line to the end '
          'of the process):')
    for k in res[1][0][4]:
        a = statistics.median(r[4][k] for r in res[1])
        b = statistics.median(r[4][k] for r in res[2])
        print(f'  {k:14s} {a:6.2f} / {b:6.2f}')
    ratio = [b[0] / a[0] for a, b in zip(res[1], res[2])]
    cpu_ratio = [b[3] / a[3] for a, b in zip(res[1], res[2])]
    print(f'CPU of the busiest worker, 2 workers / 1 worker: median '
          f'{statistics.median(cpu_ratio):.3f} (the wall-time ratio cores to spare would give '
          f'for the cells)')
    print(f'load average at end {" ".join(load1)}')
    ag = Path('/proc/self/autogroup')
    if ag.is_file():
        print(f'scheduler autogroup of this session: {ag.read_text().strip()} (with '
              f'autogroups on, a session gets one fair share of the CPU however many '
              f'processes it runs)')
    print('goal (whole process, 2 workers <= 0.6x 1 worker, median): '
          + ('met' if statistics.median(ratio) <= 0.6 else 'NOT met'))
    if args.json:
        phases = {n: {k: statistics.median(r[4][k] for r in res[n]) for k in res[n][0][4]}
                  for n in (1, 2)}
        Path(args.json).write_text(json.dumps({
            'trials': args.trials, 'repeat': args.repeat, 'cores': os.cpu_count(),
            'wall_s': {str(n): [r[0] for r in res[n]] for n in (1, 2)},
            'cells_s': {str(n): [r[1] for r in res[n]] for n in (1, 2)},
            'wall_ratio': ratio, 'cells_ratio': [b[1] / a[1] for a, b in zip(res[1], res[2])],
            'busiest_worker_cpu_ratio': cpu_ratio,
            'phases_median_s': {str(n): v for n, v in phases.items()},
            'load_average': {'start': load0, 'end': load1}}, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
