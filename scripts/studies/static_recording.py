#!/usr/bin/env python3
"""Write a simulated static gyro recording (CSV ``t,x,y,z``, s and rad/s) for ``lct-ff allan``.

The IAM-20380 model of :mod:`lct_ff.sim.gyro_model` with the paper's white noise (ARW
0.02 deg/sqrt(s)), a bias instability ``--bi-dps`` and a rate random walk ``--rrw``, the
platform still, at ``--rate-hz`` for ``--hours``.

    .venv/bin/python scripts/study.py static_recording --hours 1 --out static.csv
    .venv/bin/lct-ff allan static.csv --plot allan.png --json allan.json
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--hours', type=float, default=1.0)
    ap.add_argument('--rate-hz', type=float, default=200.0)
    ap.add_argument('--bi-dps', type=float, default=0.005, help='bias instability B, deg/s')
    ap.add_argument('--rrw', type=float, default=0.0, help='rate random walk, deg/s/sqrt(s)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', type=Path, required=True)
    args = ap.parse_args(argv)
    from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro
    fs = args.rate_hz
    cfg = GyroModelConfig(sample_rate_hz=fs, noise_ts_s=1.0 / fs,
                          bias_instability_dps=args.bi_dps,
                          rate_random_walk_dps_per_sqrt_s=args.rrw)
    n = int(args.hours * 3600 * fs)
    t, w = simulate_gyro(np.arange(n) / fs, np.zeros((n, 3)), cfg,
                         np.random.default_rng(args.seed))
    np.savetxt(args.out, np.column_stack([t, w]), delimiter=',', header='t,x,y,z',
               comments='', fmt='%.9g')
    print(f'wrote {args.out}: {n} samples at {fs:g} Hz, ARW 0.02 deg/sqrt(s), B '
          f'{args.bi_dps:g} deg/s, RRW {args.rrw:g} deg/s/sqrt(s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
