#!/usr/bin/env python3
"""Start-up cost: import time of every node module, and `lct-ff simulate` against its own work.

Prints, each figure as median and spread (min-max) over ``--repeat`` fresh interpreters run
round-robin (so a change of load hits every case alike):

- ``python -c pass``: the bare interpreter, the baseline every figure below sits on;
- per node module of ``setup.py`` NODES: the time ``import lct_ff.nodes.<module>`` takes inside
  a fresh interpreter (measured there with ``time.perf_counter``), and that process's wall time;
- ``lct-ff simulate --scenario paper --full-reading 800``: the whole process's wall time against
  its in-process computation time. The computation is timed in a warm process (every module
  already imported, the same run done once before), so an import deferred into the run is
  counted as start-up, not as computation. The ratio of the two medians is the figure the goal
  (<= 1.3) is about; the process's own printed stage total is shown beside it.

Goals (issue 12): every node module imports in under 0.5 s; ratio <= 1.3.

    .venv/bin/python scripts/benchmark_startup.py [--repeat 7] [--skip-simulate]
"""
from __future__ import annotations

import argparse
import ast
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import time

ROOT = Path(__file__).resolve().parents[1]
SIMULATE_ARGV = ['simulate', '--scenario', 'paper', '--full-reading', '800']
NODE_GOAL_S = 0.5
RATIO_GOAL = 1.3

_IMPORT_PROBE = ('import time; t0 = time.perf_counter(); import {module}; '
                 'print(time.perf_counter() - t0)')

# a warm process: import the CLI and run the command once, then time a second identical run
_WARM_PROBE = '''
import contextlib, io, sys, time
from lct_ff.cli import main
argv = {argv!r}
with contextlib.redirect_stdout(io.StringIO()):
    main(argv)
    t0 = time.perf_counter()
    rc = main(argv)
    dt = time.perf_counter() - t0
print(dt)
sys.exit(rc)
'''


def node_modules() -> list[str]:
    """The node modules of ``setup.py`` NODES (``name = module:main``), in their order."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == 'NODES'
                                                for t in node.targets):
            entries = ast.literal_eval(node.value)
            return [e.split('=')[1].split(':')[0].strip() for e in entries]
    raise SystemExit('setup.py has no NODES list')


def _env() -> dict:
    env = dict(os.environ)
    env['PYTHONPATH'] = str(ROOT) + os.pathsep + env.get('PYTHONPATH', '')
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', '42')
    return env


def _run(code_or_argv, env) -> tuple[float, str]:
    """Wall time of one fresh interpreter and its stdout."""
    argv = ([sys.executable, '-c', code_or_argv] if isinstance(code_or_argv, str)
            else [sys.executable, *code_or_argv])
    t0 = time.perf_counter()
    out = subprocess.run(argv, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f'{argv[1:]} failed ({out.returncode}):\n{out.stderr[-2000:]}')
    return wall, out.stdout


def _fmt(values) -> str:
    return (f'{statistics.median(values):6.3f} s  ({min(values):.3f}-{max(values):.3f}, '
            f'n={len(values)})')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=7, help='fresh interpreters per case')
    parser.add_argument('--skip-simulate', action='store_true', help='node imports only')
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f'--repeat must be >= 1, got {args.repeat}')
    env = _env()
    modules = node_modules()
    base, imports, walls = [], {m: [] for m in modules}, {m: [] for m in modules}
    sim_whole, sim_printed, sim_warm = [], [], []
    load0 = os.getloadavg()
    for _ in range(args.repeat):
        base.append(_run('pass', env)[0])
        for m in modules:
            wall, out = _run(_IMPORT_PROBE.format(module=m), env)
            imports[m].append(float(out.strip().splitlines()[-1]))
            walls[m].append(wall)
        if not args.skip_simulate:
            wall, out = _run(['-m', 'lct_ff.cli', *SIMULATE_ARGV], env)
            sim_whole.append(wall)
            total = re.search(r'total ([0-9.]+)/', out)
            if total:
                sim_printed.append(float(total.group(1)))
            sim_warm.append(float(_run(_WARM_PROBE.format(argv=SIMULATE_ARGV), env)[1]
                                  .strip().splitlines()[-1]))
    load1 = os.getloadavg()
    print(f'{sys.executable}, {os.cpu_count()} CPUs, load average {load0[0]:.2f} at start, '
          f'{load1[0]:.2f} at end; {args.repeat} fresh interpreters per case, round-robin')
    print(f'\nbaseline  python -c pass (wall)            {_fmt(base)}')
    print(f'\nnode module import (in a fresh interpreter; goal < {NODE_GOAL_S} s)   '
          f'process wall')
    worst = 0.0
    for m in modules:
        med = statistics.median(imports[m])
        worst = max(worst, med)
        print(f'  {m:<36} {_fmt(imports[m])}   {statistics.median(walls[m]):.3f} s')
    print(f'  slowest median {worst:.3f} s: {"met" if worst < NODE_GOAL_S else "NOT met"}')
    if not args.skip_simulate:
        ratio = statistics.median(sim_whole) / statistics.median(sim_warm)
        print(f'\nlct-ff {" ".join(SIMULATE_ARGV)}')
        print(f'  whole process (wall)                   {_fmt(sim_whole)}')
        print(f'  in-process computation (warm, wall)    {_fmt(sim_warm)}')
        if sim_printed:
            print(f'  its own printed stage total (cold)     {_fmt(sim_printed)}')
        print(f'  ratio whole / computation              {ratio:.2f} '
              f'(goal <= {RATIO_GOAL}: {"met" if ratio <= RATIO_GOAL else "NOT met"}); '
              f'start-up {statistics.median(sim_whole) - statistics.median(sim_warm):.3f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
