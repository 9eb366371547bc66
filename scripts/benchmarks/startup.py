#!/usr/bin/env python3
"""Start-up cost: import time of every node module, and `lct-ff simulate` against its own work.

Prints, each figure as median and spread (min-max) over ``--repeat`` fresh interpreters run
round-robin (so a change of load hits every case alike):

- ``python -c pass``: the bare interpreter, the baseline every figure below sits on;
- per node module of ``setup.py`` NODES: the time ``import lct_ff.nodes.<module>`` takes inside
  a fresh interpreter (measured there, wall and CPU), with `numpy` and `rclpy` as references;
- ``lct-ff simulate --scenario paper --full-reading 800``: the whole process (wall and CPU,
  user + sys, of the child) against its own in-process computation, the ``total W/C`` stage
  timing it prints, per run; the median of the per-run ratios is the figure the goal (<= 1.3)
  is about. The same run timed a second time in a warm process (every module imported, the
  run done once before) shows whether an import hides inside the computation: then the cold
  computation would cost clearly more than the warm one.

CPU time is the figure to trust on a shared machine: wall times there grow with the other
load, CPU times far less. On an idle machine the two agree (all of this is single-threaded).

Goals: every node module imports in under 0.5 s; ratio <= 1.3.

    .venv/bin/python scripts/benchmark.py startup [--repeat 7] [--skip-simulate]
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

ROOT = Path(__file__).resolve().parents[2]
SIMULATE_ARGV = ['simulate', '--scenario', 'paper', '--full-reading', '800']
NODE_GOAL_S = 0.5
RATIO_GOAL = 1.3

_IMPORT_PROBE = ('import time; t0, c0 = time.perf_counter(), time.process_time(); '
                 'import {module}; print(time.perf_counter() - t0, time.process_time() - c0)')
#: reference imports measured the same way: what every node and command pays at least
REFERENCES = ['numpy', 'rclpy']

# a warm process: import the CLI and run the command once, then time a second identical run
_WARM_PROBE = '''
import contextlib, io, sys, time
from lct_ff.cli import main
argv = {argv!r}
with contextlib.redirect_stdout(io.StringIO()):
    main(argv)
    t0, c0 = time.perf_counter(), time.process_time()
    rc = main(argv)
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
print(dt, dc)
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


def _run(code_or_argv, env) -> tuple[float, float, str]:
    """Wall time and CPU time (user + sys) of one fresh interpreter, and its stdout."""
    argv = ([sys.executable, '-c', code_or_argv] if isinstance(code_or_argv, str)
            else [sys.executable, *code_or_argv])
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    out, err = proc.stdout.read(), proc.stderr.read()
    proc.stdout.close()
    proc.stderr.close()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f'{argv[1:]} failed ({proc.returncode}):\n{err[-2000:]}')
    return wall, usage.ru_utime + usage.ru_stime, out


def _last(out: str) -> tuple[float, float]:
    wall, cpu = out.strip().splitlines()[-1].split()
    return float(wall), float(cpu)


def _fmt(values) -> str:
    return (f'{statistics.median(values):6.3f} s ({min(values):.3f}-{max(values):.3f})')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=7, help='fresh interpreters per case')
    parser.add_argument('--skip-simulate', action='store_true', help='node imports only')
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f'--repeat must be >= 1, got {args.repeat}')
    env = _env()
    modules = REFERENCES + node_modules()
    base, base_cpu = [], []
    imp = {m: ([], []) for m in modules}                  # (wall, cpu) inside the interpreter
    sim = {k: [] for k in ('wall', 'cpu', 'warm_wall', 'warm_cpu', 'own_wall', 'own_cpu')}
    load0 = os.getloadavg()
    for _ in range(args.repeat):
        wall, cpu, _ = _run('pass', env)
        base.append(wall)
        base_cpu.append(cpu)
        for m in modules:
            w, c = _last(_run(_IMPORT_PROBE.format(module=m), env)[2])
            imp[m][0].append(w)
            imp[m][1].append(c)
        if not args.skip_simulate:
            wall, cpu, out = _run(['-m', 'lct_ff.cli', *SIMULATE_ARGV], env)
            sim['wall'].append(wall)
            sim['cpu'].append(cpu)
            total = re.search(r'total ([0-9.]+)/([0-9.]+)', out)
            if not total:
                raise SystemExit(f'no "total W/C" timing line in the simulate output:\n{out}')
            sim['own_wall'].append(float(total.group(1)))
            sim['own_cpu'].append(float(total.group(2)))
            w, c = _last(_run(_WARM_PROBE.format(argv=SIMULATE_ARGV), env)[2])
            sim['warm_wall'].append(w)
            sim['warm_cpu'].append(c)
    load1 = os.getloadavg()
    med = statistics.median
    print(f'{sys.executable}, {os.cpu_count()} CPUs, load average {load0[0]:.2f} at start, '
          f'{load1[0]:.2f} at end; {args.repeat} fresh interpreters per case, round-robin; '
          'median (min-max)')
    print(f'\nbaseline: python -c pass    wall {_fmt(base)}   CPU {_fmt(base_cpu)}')
    print(f'\nimport inside a fresh interpreter (goal: every node module < {NODE_GOAL_S} s)')
    print(f'  {"module":<34} {"wall":<22} {"CPU":<22}')
    worst_wall = worst_cpu = 0.0
    for m in modules:
        w, c = imp[m]
        if m not in REFERENCES:
            worst_wall, worst_cpu = max(worst_wall, med(w)), max(worst_cpu, med(c))
        label = f'{m} (reference)' if m in REFERENCES else m
        print(f'  {label:<34} {_fmt(w):<22} {_fmt(c):<22}')
    print(f'  slowest node module: wall {worst_wall:.3f} s, CPU {worst_cpu:.3f} s '
          f'(goal < {NODE_GOAL_S} s: wall {"met" if worst_wall < NODE_GOAL_S else "NOT met"}, '
          f'CPU {"met" if worst_cpu < NODE_GOAL_S else "NOT met"})')
    if not args.skip_simulate:
        print(f'\nlct-ff {" ".join(SIMULATE_ARGV)}')
        print(f'  whole process                      wall {_fmt(sim["wall"])}   '
              f'CPU {_fmt(sim["cpu"])}')
        print(f'  its own computation (printed)      wall {_fmt(sim["own_wall"])}   '
              f'CPU {_fmt(sim["own_cpu"])}')
        print(f'  the same run in a warm process     wall {_fmt(sim["warm_wall"])}   '
              f'CPU {_fmt(sim["warm_cpu"])}')
        for kind, whole, comp in (('wall', 'wall', 'own_wall'), ('CPU', 'cpu', 'own_cpu')):
            ratios = [w / c for w, c in zip(sim[whole], sim[comp])]
            ratio = med(ratios)
            print(f'  whole / own computation, {kind:<4}     {ratio:.2f} ({min(ratios):.2f}-'
                  f'{max(ratios):.2f}; goal <= {RATIO_GOAL}: '
                  f'{"met" if ratio <= RATIO_GOAL else "NOT met"}); start-up '
                  f'{med(w - c for w, c in zip(sim[whole], sim[comp])):.3f} s')
        cold = med(w / c for w, c in zip(sim['own_cpu'], sim['warm_cpu']))
        print(f'  cold / warm computation CPU        {cold:.2f} (nothing heavy is imported '
              'inside the run when this is near 1)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
