#!/usr/bin/env python3
"""Benchmark of the whole offline paper run against a straightforward numpy run of it.

Times two whole processes, alternated ``--repeat`` times on the same machine:

- **lct-ff**: ``python -m lct_ff.cli simulate --scenario paper --full-reading 800`` (the
  command a user types; by default the paper's two estimators, the MEKFs being opt-in with
  ``--methods``);
- **baseline**: the same experiment written the straightforward way with the project's public
  numpy building blocks (this script with ``--baseline-child``): the whole 800 s truth on the
  1e-4 s grid (``truth_from_motion``), the gyro model over all of it (``GyroSensor.step``), the
  two batch estimators, and the Table 2 metrics of the held estimates
  (``lct_ff.core.metrics.evaluate``), i.e. the reference pipeline of
  ``test/test_paper_sim.py::test_fused_pipeline_equals_the_reference_pipeline``.

Both write their RMSEs as JSON; the script checks they agree (relative 1e-8, the truth's
rounding) before printing anything about speed, so the two runs are the same run. It prints
the wall and CPU time of each process (median, min-max over the repeats), the ratio
lct-ff / baseline per repeat pair (median and spread) and the load average before and after.
Goal: ratio <= 0.2.

    .venv/bin/python scripts/benchmark.py offline [--repeat 5] [--mekf]

``--mekf`` also times ``--methods all`` once (the MEKF family on request).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import resource
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

METHODS = ('linear', 'quaternion')


def baseline(out_json: str) -> None:
    """The straightforward run: every stage on whole arrays, then the metrics."""
    import numpy as np

    from lct_ff.core.metrics import evaluate
    from lct_ff.core.propagation import (
        linear_extrapolation_batch,
        quaternion_propagation_batch,
    )
    from lct_ff.sim.gyro_model import GyroSensor
    from lct_ff.sim.paper import DEFAULT_WINDOWS, PaperScenario
    from lct_ff.sim.truth import truth_from_motion

    sc = PaperScenario()
    tr = truth_from_motion(sc.motion, sc.duration_s, sc.dt_truth_s)
    t_g, w_g = GyroSensor(sc.gyro, np.random.default_rng(sc.seed)).step(
        tr.t_s, tr.omega_body_rad_s)
    t_a = np.arange(0.0, sc.duration_s, sc.adcs_period_s)
    q_a = tr.sample(t_a)
    est = {'linear': linear_extrapolation_batch(t_a, q_a, t_g),
           'quaternion': quaternion_propagation_batch(t_a, q_a, t_g, w_g)}
    out = {}
    for m, q in est.items():
        res = evaluate(tr.t_s, tr.q, t_g, q, DEFAULT_WINDOWS)
        out[m] = {'rmse_eps_deg': {k: float(np.degrees(w.rmse_eps_norm_rad))
                                   for k, w in res.items()},
                  'rmse_alpha_deg': {k: float(np.degrees(w.rmse_alpha_rad))
                                     for k, w in res.items()}}
    Path(out_json).write_text(json.dumps({'methods': out}))


def _timed(cmd: list[str], env: dict) -> tuple[float, float]:
    """Wall and CPU (user + system of the child) seconds of one whole process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    w0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - w0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def _agree(a: dict, b: dict) -> float:
    """Largest relative difference of the two runs' RMSEs (raises when a cell is missing)."""
    worst = 0.0
    for m in METHODS:
        for metric in ('rmse_eps_deg', 'rmse_alpha_deg'):
            for k, v in b['methods'][m][metric].items():
                worst = max(worst, abs(a['methods'][m][metric][k] / v - 1.0))
    return worst


def _spread(xs: list[float]) -> str:
    return f'{statistics.median(xs):.3f} (min {min(xs):.3f}, max {max(xs):.3f})'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeat', type=int, default=5, help='alternated pairs of runs (5)')
    ap.add_argument('--mekf', action='store_true', help='also time --methods all once')
    ap.add_argument('--json', metavar='OUT', type=Path,
                    help='also write the figures (walls, CPU, ratios, load) as JSON')
    ap.add_argument('--baseline-child', metavar='OUT.json', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.baseline_child:
        baseline(args.baseline_child)
        return 0
    if args.repeat < 1:
        ap.error(f'--repeat must be >= 1, got {args.repeat}')
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    py = sys.executable
    tmp = Path(tempfile.mkdtemp(prefix='bench_offline_'))
    ours_json, base_json = tmp / 'ours.json', tmp / 'base.json'
    ours = [py, '-m', 'lct_ff.cli', 'simulate', '--scenario', 'paper', '--full-reading', '800',
            '--no-progress', '--json', str(ours_json)]
    base = [py, str(Path(__file__).resolve()), '--baseline-child', str(base_json)]
    load0 = Path('/proc/loadavg').read_text().split()[:3]
    print(f'whole-process timing, {args.repeat} alternated pairs on {os.cpu_count()} cores; '
          f'load average at start {" ".join(load0)}')
    print('lct-ff:   ' + ' '.join(ours[1:]))
    print('baseline: ' + ' '.join(base[1:2]) + ' --baseline-child (straightforward numpy)')
    walls = {'ours': [], 'base': []}
    cpus = {'ours': [], 'base': []}
    ratios, cpu_ratios = [], []
    for i in range(args.repeat):
        order = (('ours', ours), ('base', base)) if i % 2 == 0 else (('base', base),
                                                                        ('ours', ours))
        got = {}
        for name, cmd in order:
            got[name] = _timed(cmd, env)
            walls[name].append(got[name][0])
            cpus[name].append(got[name][1])
        ratios.append(got['ours'][0] / got['base'][0])
        cpu_ratios.append(got['ours'][1] / got['base'][1])
        if i == 0:
            diff = _agree(json.loads(ours_json.read_text()), json.loads(base_json.read_text()))
            print(f'same run: largest relative difference of the 12 RMSEs {diff:.1e}')
            if diff > 1e-8:
                print('the two runs disagree: no timing is reported')
                return 1
    load1 = Path('/proc/loadavg').read_text().split()[:3]
    print(f'{"process":<10}{"wall s, median (min, max)":>36}{"CPU s, median (min, max)":>36}')
    for name, label in (('ours', 'lct-ff'), ('base', 'baseline')):
        print(f'{label:<10}{_spread(walls[name]):>36}{_spread(cpus[name]):>36}')
    print(f'ratio lct-ff / baseline, wall: {_spread(ratios)}; CPU: {_spread(cpu_ratios)}')
    print(f'load average at end {" ".join(load1)}')
    ok = statistics.median(ratios) <= 0.2
    print('goal (median wall ratio <= 0.2): ' + ('met' if ok else 'NOT met'))
    figures = {'repeat': args.repeat, 'wall_s': walls, 'cpu_s': cpus, 'wall_ratio': ratios,
               'cpu_ratio': cpu_ratios, 'loadavg_start': load0, 'loadavg_end': load1,
               'largest_rmse_difference': diff}
    if args.mekf:
        w, c = _timed(ours + ['--methods', 'all'], env)
        print(f'--methods all (the MEKF family too), once: wall {w:.2f} s, CPU {c:.2f} s '
              f'({w / statistics.median(walls["ours"]):.1f}x the default)')
        figures['methods_all'] = {'wall_s': w, 'cpu_s': c}
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=1))
        print(f'figures written to {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
