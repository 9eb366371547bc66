#!/usr/bin/env python3
"""Benchmark of ``lct-ff allan``: one hour of 200 Hz gyro data, three axes (goal: <= 10 s).

Times :func:`lct_ff.core.allan.allan_deviation` (the overlapping Allan deviation of each axis by
``allantools.oadev`` on octave-spaced tau, and the noise-term fit) on a simulated static
recording, ``--repeat`` times, and prints wall and CPU seconds (best, median, spread) with the
load average. As a baseline measured in the same process the script also times a single
``numpy.cumsum`` pass over the same three axes (the least any Allan computation must do), so
the ratio is comparable between a busy and an idle machine.

    .venv/bin/python scripts/benchmark.py allan [--repeat 5] [--hours 1]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

from lct_ff.env import apply_safe_defaults  # noqa: E402


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main(argv=None) -> int:
    apply_safe_defaults()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeat', type=int, default=5)
    ap.add_argument('--hours', type=float, default=1.0)
    args = ap.parse_args(argv)
    from lct_ff.core.allan import allan_deviation
    from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro

    fs = 200.0
    n = int(args.hours * 3600 * fs)
    print(f'load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)')
    cfg = GyroModelConfig(bias_instability_dps=0.005)
    (t, w), sw, sc = _timed(lambda: simulate_gyro(np.arange(n) / fs, np.zeros((n, 3)), cfg,
                                                  np.random.default_rng(0)))
    print(f'simulated {n} samples x 3 axes ({args.hours:g} h at {fs:g} Hz) in {sw:.2f} s wall')
    walls, cpus, base = [], [], []
    res = None
    for _ in range(args.repeat):
        _, bw, _ = _timed(lambda: np.cumsum(w, axis=0))
        res, ww, cc = _timed(lambda: allan_deviation(t, w, nominal_rate_hz=fs))
        walls.append(ww)
        cpus.append(cc)
        base.append(bw)
    print(f'allan_deviation: wall best {min(walls):.2f} s, median {statistics.median(walls):.2f} '
          f's, max {max(walls):.2f} s; CPU best {min(cpus):.2f} s, median '
          f'{statistics.median(cpus):.2f} s (goal: <= 10 s)')
    ratio = [a / b for a, b in zip(walls, base)]
    print(f'ratio to one cumsum pass over the same data: median {statistics.median(ratio):.0f}x '
          f'(range {min(ratio):.0f}-{max(ratio):.0f}x)')
    print(f'load average at end: {os.getloadavg()[0]:.1f}')
    deg = 180 / np.pi
    print('fit: ARW deg/sqrt(s) ' + ' '.join(f'{v * deg:.4f}' for v in res.arw_rad_per_sqrt_s)
          + '; B deg/s ' + ' '.join(f'{v * deg:.5f}' for v in res.bias_instability_rad_s)
          + ' (simulated: 0.02 and 0.005)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
