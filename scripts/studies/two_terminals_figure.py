"""Two terminals acquiring each other, one trial with and without the feed-forward.

The offline two-terminal model (:mod:`lct_ff.sim.two_terminals`, the settings of
``lct-ff pat --two-terminals``): A (T-PAT) searches with the spiral, B (T-DAT) with the grid,
each QPD sees the other's Gaussian beam only when both point. Columns: with the feed-forward,
without. Rows: A's QPD sum and B's with the acquisition and loss thresholds, both PAT states,
and each terminal's pointing residual (its line of sight to the other: its beam's too). Each
column ends when its run did (both tracking plus ``--after-s``, or the run's end).

    .venv/bin/python scripts/study.py two_terminals_figure docs/img/two_terminals.png
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('png', type=Path, help='output PNG')
    ap.add_argument('--fou-deg', type=float, default=0.2)
    ap.add_argument('--divergence-deg', type=float, default=0.05)
    ap.add_argument('--trial', type=int, default=1,
                    help='trial index (default 1: at ±0.2°, seed 0, both track at 37 s with '
                         'the feed-forward)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--after-s', type=float, default=2.0,
                    help='run on this long after both track')
    args = ap.parse_args(argv)
    # lazy: matplotlib is slow to import; only main() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only main() needs it
    import matplotlib.pyplot as plt

    # lazy: the sim loads numpy and yaml; only main() needs it
    from lct_ff.core.pat import PatState

    # lazy: the sim loads numpy and yaml; only main() needs it
    from lct_ff.sim.two_terminals import NAMES, TwoTerminalConfig, two_terminal_trial

    cfg = TwoTerminalConfig(fou_deg=args.fou_deg, divergence_deg=args.divergence_deg,
                            after_s=args.after_s)
    runs = two_terminal_trial(cfg, args.seed, args.trial)
    st = cfg.settings(0)
    fig, ax = plt.subplots(4, 2, figsize=(13, 9), sharex='col',
                           gridspec_kw={'height_ratios': [2, 2, 1.2, 1.6]})
    names = [s.label for s in PatState]
    colours = {'A': 'tab:blue', 'B': 'tab:orange'}
    for j, ff in enumerate((True, False)):
        r = runs[ff]
        t = r['t_s']
        for i, name in enumerate(NAMES):
            a = ax[i, j]
            a.plot(t, r[name]['sum'], lw=0.6, color=colours[name])
            a.axhline(st.acquire_threshold, color='r', ls='--', lw=0.8,
                      label=f'acquire {st.acquire_threshold:g}')
            a.axhline(st.loss_threshold, color='m', ls=':', lw=0.8,
                      label=f'loss {st.loss_threshold:g}')
            role = 'T-PAT, spiral' if name == 'A' else 'T-DAT, grid'
            a.set_ylabel(f'{name} ({role})\nQPD sum')
            a.set_ylim(-0.1, 1.1)
        a = ax[2, j]
        for k, name in enumerate(NAMES):
            a.step(t, r[name]['state'] + (0.08 if k else -0.08), where='post',
                   color=colours[name], lw=0.9, label=name)
        a.set_yticks(range(4), names)
        a = ax[3, j]
        for name in NAMES:
            a.plot(t, np.degrees(r[name]['rho_rad']) * 1e3, lw=0.6, color=colours[name],
                   label=f'{name}: residual to the partner')
        a.axhline(cfg.sim.fov_half_angle_deg * 1e3, color='k', ls=':', lw=0.8,
                  label='QPD field')
        a.axhline(cfg.divergence_deg * 1e3, color='g', ls='--', lw=0.8,
                  label='beam 1/e² half-angle')
        a.set_yscale('log')
        a.set_ylim(1, 2e3 * cfg.fou_deg)
        a.set_ylabel('residual (mdeg)')
        a.set_xlabel('time from the start of both searches (s)')
        tb = r['time_both_track_s']
        for row in ax[:, j]:
            if cfg.period_s(1) <= t[-1]:
                row.axvline(cfg.period_s(1), color='0.5', ls='--', lw=0.6)
            if math.isfinite(tb):
                row.axvline(tb, color='g', lw=0.8)
        ax[0, j].set_title(f'{"with" if ff else "without"} feed-forward: '
                           + (f'both track at {tb:.2f} s' if math.isfinite(tb)
                              else f'not both tracking within {cfg.duration_s:.1f} s'),
                           fontsize=9)
    ax[0, 0].legend(fontsize=7, loc='upper left')
    ax[2, 0].legend(fontsize=7, loc='upper left')
    ax[3, 0].legend(fontsize=7, loc='lower left')
    fig.suptitle(f'Two terminals offline, trial {args.trial} (seed {args.seed}), '
                 f'±{cfg.fou_deg:g}° FOU each: spiral {cfg.period_s(0):g} s, grid '
                 f'{cfg.period_s(1):g} s (grey dashed: its end), beams '
                 f'{cfg.divergence_deg:g}° (1/e²); green: both track',
                 fontsize=10)
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=110)
    tf, tn = (runs[ff]['time_both_track_s'] for ff in (True, False))
    print(f'{args.png}: trial {args.trial}, both track at {tf:.3f} s (FF), {tn:.3f} s (no FF)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
