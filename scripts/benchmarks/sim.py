#!/usr/bin/env python3
"""Benchmark of the Section IV.A simulation (the 800 s paper run on the 1e-4 s truth grid).

Prints per-stage wall times (best and median of ``--repeat`` runs), the CPU time of the whole
run, and the peak memory (tracemalloc peak of one extra run, and the process's max RSS).
Goal: total <= 1.5 s wall on the 2-core machine, peak < 2 GiB.

    .venv/bin/python scripts/benchmark.py sim [--repeat 5] [--duration 800]

The machine is shared: the load average at the start is printed, and the CPU time of the
process is given next to the wall time (wall >> CPU means other processes held the cores).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import resource
import statistics
import sys
import time
import tracemalloc

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.env import apply_safe_defaults  # noqa: E402


def main(argv=None) -> int:
    apply_safe_defaults()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--duration', type=float, default=800.0)
    args = ap.parse_args(argv)

    import dataclasses

    from lct_ff.sim.paper import PaperScenario, run_paper
    # the goal is for the paper's two estimators; the MEKF is timed on its own
    PAPER_METHODS = ('linear', 'quaternion')

    sc = PaperScenario()
    if args.duration != sc.duration_s:
        sc = dataclasses.replace(sc, duration_s=args.duration,
                                 windows_s={'full': (0.0, args.duration)})
    print(f'paper run: {sc.duration_s:g} s, truth step {sc.dt_truth_s:g} s = '
          f'{sc.n_blocks * sc.block_steps:,} grid points; load average at start '
          f'{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores')
    run_paper(sc, methods=PAPER_METHODS)                     # warm-up (imports, caches)
    stages, stages_cpu, walls, cpus = {}, {}, [], []
    for _ in range(args.repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        res = run_paper(sc, methods=PAPER_METHODS)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        for k, v in res['timing_s'].items():
            stages.setdefault(k, []).append(v)
        for k, v in res['cpu_s'].items():
            stages_cpu.setdefault(k, []).append(v)
    print(f'{"stage":<22}{"wall best":>10}{"median":>9}{"CPU best":>10}{"median":>9}')
    for k, v in stages.items():
        c = stages_cpu[k]
        print(f'{k:<22}{min(v):>10.3f}{statistics.median(v):>9.3f}'
              f'{min(c):>10.3f}{statistics.median(c):>9.3f}')
    print(f'{"whole call":<22}{min(walls):>10.3f}{statistics.median(walls):>9.3f}'
          f'{min(cpus):>10.3f}{statistics.median(cpus):>9.3f}')
    tracemalloc.start()
    run_paper(sc, methods=PAPER_METHODS)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'peak traced memory {peak / 2**20:.1f} MiB; process max RSS {rss:.1f} MiB')
    q = res['methods']['quaternion']['rmse_eps_deg']
    print('quaternion ||RMSE_eps|| (deg): '
          + ', '.join(f'{k} {v:.4f}' for k, v in q.items()))
    ok = min(walls) <= 1.5 and peak < 2 * 2**30
    print('goal (best wall <= 1.5 s, peak < 2 GiB): ' + ('met' if ok else 'NOT met')
          + f'; best CPU time {min(cpus):.3f} s (the run is single-threaded, so on an idle '
          f'core its wall time is its CPU time; load average now {os.getloadavg()[0]:.2f})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
