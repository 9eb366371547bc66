#!/usr/bin/env python3
"""Choose the online-limited rate-change threshold (Fig 3 gate) by simulation.

Runs the Table 4 scenarios (Case 1 tracking-like, Case 2 dynamic bursts) for several seeds at
each threshold, plus the unlimited online estimator (threshold = inf), and reports the mean
absolute Euler-angle error of the online-limited propagation. Writes a PNG and prints a table.

    .venv/bin/python scripts/study.py sweep_bias_threshold [--seeds 3] [--out docs/img/...png]
    .venv/bin/python scripts/study.py sweep_bias_threshold --latency-sweep   # gate gain vs latency

The default in lct_ff.core.online_bias is the threshold with the lowest error summed over both
cases, each normalised by its unlimited-online error (docs/calibration.md).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.env import apply_safe_defaults  # noqa: E402

apply_safe_defaults()

import matplotlib  # noqa: E402

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lct_ff.env import progress_bar as tqdm  # noqa: E402  (a bar only on a terminal)
from lct_ff.sim.table4 import DEG, Table4Config, run_table4  # noqa: E402

THRESHOLDS_DEG_S = (0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, np.inf)


def latency_sweep(seeds: int) -> None:
    """Case 2: online-limited / online mean-error ratio vs ADCS latency and window."""
    from dataclasses import replace

    from lct_ff.sim.cases import BenchConfig
    lat = (0.0, 0.1, 0.2, 0.3)
    windows = (3, 10)
    jobs = [(w, la, s) for w in windows for la in lat for s in range(seeds)]
    ratio = {}
    for w, la, s in tqdm(jobs, desc='latency sweep'):
        r = run_table4(Table4Config(case='case2', seed=s, window_updates=w,
                                    bench=replace(BenchConfig(), adcs_latency_s=la)))
        m = r.methods
        ratio.setdefault((w, la), []).append(
            (m['quaternion_online_limited']['mean_deg'] / m['quaternion_online']['mean_deg'],
             m['quaternion_online_limited']['mean_deg'] / m['linear']['mean_deg']))
    print(f'Case 2, seeds 0..{seeds - 1}, jitter U(0, 0.05 s): online-limited / online '
          f'(min..max) and online-limited / linear (mean)')
    print('| window | latency (s) | limited / online | limited / linear |')
    print('|---|---|---|---|')
    for (w, la), v in ratio.items():
        v = np.array(v)
        print(f'| {w} | {la:g} | {v[:, 0].min():.3f}..{v[:, 0].max():.3f} | '
              f'{v[:, 1].mean():.3f} |')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--window', type=int, default=Table4Config().window_updates)
    ap.add_argument('--out', default='docs/img/bias_threshold_sweep.png')
    ap.add_argument('--latency-sweep', action='store_true',
                    help='instead: the gate gain in Case 2 vs ADCS latency and window')
    args = ap.parse_args(argv)
    if args.latency_sweep:
        latency_sweep(args.seeds)
        return 0
    cases = ('case1', 'case2')
    res = np.zeros((len(cases), len(THRESHOLDS_DEG_S), args.seeds))
    acc = np.zeros_like(res)
    lin = np.zeros((len(cases), args.seeds))
    jobs = [(c, i, s) for c in range(len(cases)) for i in range(len(THRESHOLDS_DEG_S))
            for s in range(args.seeds)]
    for c, i, s in tqdm(jobs, desc='threshold sweep'):
        thr = THRESHOLDS_DEG_S[i]
        cfg = Table4Config(case=cases[c], seed=s, window_updates=args.window,
                           rate_change_threshold_rad_s=(1e6 if np.isinf(thr) else thr * DEG))
        r = run_table4(cfg)
        res[c, i, s] = r.methods['quaternion_online_limited']['mean_deg']
        acc[c, i, s] = r.accepted['quaternion_online_limited']
        lin[c, s] = r.methods['linear']['mean_deg']
    mean = res.mean(axis=2)
    score = (mean / mean[:, -1:]).sum(axis=0)
    best = int(np.argmin(score[:-1]))
    print(f'window_updates = {args.window}, seeds 0..{args.seeds - 1}; mean |Euler error| (deg) '
          f'of online-limited propagation; last row = unlimited online')
    print(f'{"threshold deg/s":>16s} {"case1":>9s} {"case2":>9s} {"acc1":>6s} {"acc2":>6s} '
          f'{"score":>7s}')
    for i, thr in enumerate(THRESHOLDS_DEG_S):
        print(f'{thr:16g} {mean[0, i]:9.5f} {mean[1, i]:9.5f} {acc[0, i].mean():6.0f} '
              f'{acc[1, i].mean():6.0f} {score[i]:7.4f}')
    print(f'linear extrapolation: case1 {lin[0].mean():.5f}, case2 {lin[1].mean():.5f}')
    print(f'best finite threshold: {THRESHOLDS_DEG_S[best]:g} deg/s (score {score[best]:.4f} '
          f'vs {score[-1]:.4f} unlimited)')
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    x = np.array([t if np.isfinite(t) else 0.5 for t in THRESHOLDS_DEG_S])
    for c, ax in enumerate(axes):
        ax.errorbar(x[:-1], mean[c, :-1], yerr=res[c, :-1].std(axis=1), marker='o',
                    label='online-limited')
        ax.axhline(mean[c, -1], color='C1', ls='--', label='online (no gate)')
        ax.axhline(lin[c].mean(), color='C2', ls=':', label='linear extrapolation')
        ax.axvline(THRESHOLDS_DEG_S[best], color='k', lw=0.8, alpha=0.5)
        ax.set_xscale('log')
        ax.set_xlabel('rate-change threshold (deg/s)')
        ax.set_ylabel('mean |Euler error| (deg)')
        ax.set_title(f'{cases[c]} ({args.seeds} seeds, window {args.window})')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
