"""The load benchmark: CPU-bound processes beside the bench, and the quiet/loaded comparison.

``lct-ff bench --competing-load N`` runs the default bench twice, quiet and then with N
processes that spin on the CPU at normal priority (:class:`CompetingLoad`: the bench's own
niceness, no pinning, so the scheduler spreads them over every core, the chain's included),
and prints withheld commands, latency p50/p99, time in the FOV and node health of both runs
side by side with the load average (:func:`format_load_comparison`). The processes are bounded
twice: each ends on its own after its time limit, and the kernel ends it when the bench dies
(``PR_SET_PDEATHSIG``); :meth:`CompetingLoad.stop` ends them when the run is over.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys

from lct_ff.bench.proc import stop_all
from lct_ff.errors import LctFfError

__all__ = ['CompetingLoad', 'format_load_comparison', 'load_figures']

#: each competing process: die with the bench, spin until its deadline
_HOG = '''
import ctypes, os, signal, sys, time
ctypes.CDLL(None).prctl(1, int(signal.SIGKILL), 0, 0, 0)      # PR_SET_PDEATHSIG
if os.getppid() != int(sys.argv[2]):
    sys.exit(0)
end = time.monotonic() + float(sys.argv[1])
x = 0
while time.monotonic() < end:
    for _ in range(10000):
        x += 1
'''


class CompetingLoad:
    """``n`` CPU-bound processes at this process's priority, for at most ``limit_s`` seconds."""

    def __init__(self, n: int, limit_s: float):
        if not 0 <= int(n) <= 64:
            raise LctFfError(f'--competing-load must be within 0..64 processes, got {n}')
        self.n = int(n)
        self.limit_s = float(limit_s)
        self.procs: list[subprocess.Popen] = []

    def start(self) -> CompetingLoad:
        for _ in range(self.n):
            self.procs.append(subprocess.Popen(
                [sys.executable, '-c', _HOG, str(self.limit_s), str(os.getpid())],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        return self

    def running(self) -> int:
        return sum(p.poll() is None for p in self.procs)

    def stop(self) -> None:
        stop_all(self.procs, signal.SIGTERM, timeout_s=2.0)
        self.procs = []

    def __enter__(self) -> CompetingLoad:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def loadavg() -> str:
    """The first three fields of ``/proc/loadavg`` ("1.93 1.41 0.88"), or "n/a"."""
    try:
        with open('/proc/loadavg') as f:
            return ' '.join(f.read().split()[:3])
    except OSError:
        return 'n/a'


def load_figures(summary: dict) -> dict:
    """The figures the load benchmark compares, from a :func:`lct_ff.bench.run.run_bench`
    summary."""
    lat = summary.get('latency_ms') or {}
    computed = summary.get('fsm_commands') or 0        # by the commander, withheld included
    withheld = summary.get('stale_commands_withheld') or 0
    point = summary.get('pointing') or {}
    nodes = summary.get('nodes') or {}
    return {
        'fsm_commands': computed,
        'withheld': withheld,
        'withheld_percent': 100.0 * withheld / max(1, computed),
        'latency_p50_ms': lat.get('median'),
        'latency_p99_ms': lat.get('p99'),
        'in_fov_percent': _in_fov(point),
        # the longest gap between two gyro samples the propagator saw (s)
        'gyro_gap_max_s': _float(nodes.get('attitude_propagator', {}).get('values', {})
                                 .get('gyro_gap_max_s')),
        'nodes_not_ok': {n: f'{d["level"]} ({d["message"]})' for n, d in nodes.items()
                         if d.get('level') != 'OK'},
        'realtime': {n: d.get('values', {}).get('realtime') for n, d in nodes.items()
                     if d.get('values', {}).get('realtime')},
        'exit_codes': summary.get('exit_codes'),
        'loadavg': summary.get('loadavg'),
    }


def _float(text):
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _in_fov(point: dict):
    """Time in the QPD FOV (%) with the feed-forward, from the pointing hook's figures."""
    frac = point.get('in_fov_fraction')
    return None if frac is None else 100.0 * frac


def format_load_comparison(quiet: dict, loaded: dict, n: int) -> str:
    """The quiet and the loaded run side by side (figures of :func:`load_figures`)."""
    def f(v, fmt):
        return '-' if v is None else format(v, fmt)
    rows = [('FSM commands computed', 'fsm_commands', 'd'),
            ('withheld as stale', 'withheld', 'd'),
            ('withheld %', 'withheld_percent', '.3f'),
            ('latency p50 ms', 'latency_p50_ms', '.2f'),
            ('latency p99 ms', 'latency_p99_ms', '.2f'), ('in FOV %', 'in_fov_percent', '.2f'),
            ('longest gyro gap s', 'gyro_gap_max_s', '.3f')]
    lines = [f'load benchmark: the default bench quiet and beside {n} CPU-bound process(es) at '
             f'normal priority', f'{"":<22} {"quiet":>12} {"loaded":>12}']
    for label, key, fmt in rows:
        lines.append(f'{label:<22} {f(quiet.get(key), fmt):>12} {f(loaded.get(key), fmt):>12}')
    lines.append(f'{"load average (1 5 15)":<22} {quiet.get("loadavg") or "-":>12} '
                 f'{loaded.get("loadavg") or "-":>12}')
    for name, fig in (('quiet', quiet), ('loaded', loaded)):
        bad = fig.get('nodes_not_ok') or {}
        lines.append(f'node health ({name}): ' + ('every node OK' if not bad else
                                                   ', '.join(f'{k} {v}' for k, v in bad.items())))
    rt = loaded.get('realtime') or {}
    if rt:
        lines.append('real time (loaded run): ' + '; '.join(f'{k}: {v}' for k, v in
                                                           sorted(rt.items())))
    q, lo = quiet.get('in_fov_percent'), loaded.get('in_fov_percent')
    p99 = loaded.get('latency_p99_ms')
    goal = [f'withheld {f(loaded.get("withheld_percent"), ".3f")} % (goal < 0.1)',
            f'p99 {f(p99, ".2f")} ms (goal <= 5)']
    if q is not None and lo is not None:
        goal.append(f'in FOV {lo - q:+.2f} points vs quiet (goal within 1)')
    lines.append('goals: ' + ', '.join(goal))
    return '\n'.join(lines)
