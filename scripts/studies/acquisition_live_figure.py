"""Acquisition through the live graph against the Monte-Carlo: a figure from a bench summary.

Reads the ``--json`` summary of ``lct-ff bench --acquire`` and draws, left, each trial's time to
acquire in the live graph against the Monte-Carlo's for the same trial (not acquired in the
window: on the dashed edge), right, the empirical distribution of the time to acquire of both
columns (a curve ending below 1: trials not acquired in the window).

    .venv/bin/lct-ff bench --acquire --trials 50 --json acq.json
    .venv/bin/python scripts/study.py acquisition_live_figure acq.json \
        docs/img/acquisition_live.png
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('summary', type=Path, help='lct-ff bench --acquire --json file')
    ap.add_argument('png', type=Path, help='output PNG')
    args = ap.parse_args(argv)
    a = json.loads(args.summary.read_text()).get('acquisition')
    if not a or 'offline' not in a:
        ap.error(f'{args.summary} has no acquisition block with an offline column '
                 '(run lct-ff bench --acquire without --no-offline)')
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    c = a['config']
    win = c['window_s']

    def times(key):
        return np.array([np.inf if t[key] is None else t[key] for t in a['trials']], float)
    live, off = times('live_time_s'), times('offline_time_s')
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.4))
    edge = 1.06 * win
    lp, op = np.where(live <= win, live, edge), np.where(off <= win, off, edge)
    same = (live <= win) == (off <= win)
    ax1.plot([0, edge], [0, edge], color='grey', lw=0.8)
    ax1.axhline(edge, ls='--', color='grey', lw=0.8)
    ax1.axvline(edge, ls='--', color='grey', lw=0.8)
    ax1.plot(op[same], lp[same], 'o', ms=4, color='tab:blue', label='same outcome')
    ax1.plot(op[~same], lp[~same], 's', ms=5, color='tab:red',
             label='acquired in one column only')
    ax1.set_xlabel('Monte-Carlo (lct-ff acquire): time to acquire (s)')
    ax1.set_ylabel('live graph: time to acquire (s)')
    ax1.set_title(f'per trial (dashed: not acquired within {win:g} s)', fontsize=9)
    ax1.set_xlim(-0.05 * win, edge * 1.04)
    ax1.set_ylim(-0.05 * win, edge * 1.04)
    ax1.set_aspect('equal')
    ax1.legend(fontsize=8, loc='center left')
    ax1.grid(alpha=0.3)
    n = live.size
    for t, label, color in ((live, 'live graph', 'tab:blue'),
                            (off, 'Monte-Carlo', 'tab:orange')):
        s = np.sort(t[t <= win])
        ax2.step(np.concatenate([[0.0], s, [win]]),
                 np.concatenate([[0.0], np.arange(1, s.size + 1) / n, [s.size / n]]),
                 where='post', color=color,
                 label=f'{label}: P = {s.size / n:.2f}, mean {s.mean():.2f} s')
    ax2.set_xlabel('time from the pattern start (s)')
    ax2.set_ylabel('fraction of trials acquired')
    ax2.set_ylim(0, 1.02)
    ax2.set_xlim(0, win)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8, loc='lower right')
    cmp = a['comparison']
    ax2.set_title(f'ΔP = {cmp["probability_difference"]:+.3f} (SE {cmp["probability_se"]:.3f}),'
                  f' Δmean = {cmp["time_difference_s"]:+.3f} s (SE {cmp["time_se_s"]:.3f} s)',
                  fontsize=9)
    fig.suptitle(f'acquisition through the live graph vs the Monte-Carlo: {n} trials, seed '
                 f'{c["seed"]}, {c["pattern"]} over ±{c["fou_half_angle_deg"]:g}° FOU, '
                 'feed-forward on', fontsize=10)
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=80)
    plt.close(fig)
    print(f'figure: {args.png}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
