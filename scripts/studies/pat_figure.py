"""One PAT trial with and without the feed-forward: spot offset, sum signal, state (Fig 7b-like).

The offline loop (:func:`lct_ff.sim.pat.pat_trials`: the as-built plant, the QPD's quadrant
read-out, the PAT state machine and tracking PI, the feed-forward chain), with the settings of
``lct-ff pat``, runs trial ``--trial`` of the Monte-Carlo's draws at ``--fou-deg``: one
pattern period of search from the FOU centre, then ``--track-s`` of tracking with the beacon
blocked for 2 s one second after the search period. Columns: with the feed-forward, without.
Rows: the spot offset on the QPD (the true pointing residual, mdeg), the normalised sum signal
with the acquisition and loss thresholds (as Fig 7b: the sum against the threshold), and the
PAT state.

    .venv/bin/python scripts/study.py pat_figure --fou-deg 0.2 --trial 1 docs/img/pat_trial.png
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
    ap.add_argument('--trial', type=int, default=1,
                    help='trial index (default 1: at ±0.2 deg, seed 0, the feed-forward '
                         'acquires it in 2.6 s, the bare pattern not in the period)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--track-s', type=float, default=6.0)
    ap.add_argument('--trials', type=int, default=20,
                    help='the draws of this many trials, as lct-ff pat --trials (default 20)')
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from lct_ff.bench.pat import PatOptions, make_trials, pat_parameters
    from lct_ff.core.pat import PatSettings, PatState
    from lct_ff.sim.pat import PatSimConfig, pat_trials

    # the settings of lct-ff pat / lct-ff bench --pat (the PI designed for a 25 ms loop)
    opts = PatOptions(n_trials=args.trials, seed=args.seed,
                      fou_half_angle_deg=args.fou_deg, track_s=args.track_s)
    settings = PatSettings.from_params(pat_parameters(make_trials(opts), opts, {}))
    sim = PatSimConfig(command_delay=max(0, int(round(opts.loop_delay_s * 200.0)) - 1))
    period = settings.full_pattern.period_s
    block = (period + opts.block_after_s, period + opts.block_after_s + opts.block_s)
    trial = args.trial
    runs = {}
    for ff in (True, False):
        r = pat_trials(sim, args.fou_deg, args.trials, args.seed, track_s=args.track_s,
                       block=block, settings=settings, compensate=ff, keep=trial,
                       only=(trial,))
        runs[ff] = r
    fig, ax = plt.subplots(3, 2, figsize=(12, 8), sharex=True,
                           gridspec_kw={'height_ratios': [2, 2, 1]})
    names = [s.label for s in PatState]
    for j, ff in enumerate((True, False)):
        k = runs[ff]['kept']
        t = k['t_s']
        off = np.degrees(k['offset_rad']) * 1e3
        a0, a1, a2 = ax[0, j], ax[1, j], ax[2, j]
        a0.plot(t, off[:, 0], lw=0.8, label='x')
        a0.plot(t, off[:, 1], lw=0.8, label='y')
        a0.plot(t, np.degrees(k['residual_rad']) * 1e3, 'k', lw=0.8, label='|offset|')
        fov = sim.fov_half_angle_deg * 1e3
        a0.axhline(fov, color='r', ls=':', lw=0.8, label='FOV')
        a0.set_ylim(-3 * fov, 3 * fov)
        a0.set_ylabel('spot offset (mdeg)')
        a1.plot(t, k['sum'], lw=0.6, color='tab:green', label='sum signal')
        a1.axhline(settings.acquire_threshold, color='r', ls='--', lw=0.8,
                   label=f'acquire {settings.acquire_threshold:g}')
        a1.axhline(settings.loss_threshold, color='m', ls=':', lw=0.8,
                   label=f'loss {settings.loss_threshold:g}')
        a1.set_ylabel('QPD sum (normalised)')
        a2.step(t, k['state'], where='post', color='k', lw=0.9)
        a2.set_yticks(range(4), names)
        a2.set_xlabel('time from the search start (s)')
        for a in (a0, a1, a2):
            a.axvspan(*block, color='0.85', zorder=0)
            a.axvline(period, color='0.5', ls='--', lw=0.6)
        row = runs[ff]['rows'][0]
        acq = row['acquisition_time_s']
        a0.set_title(f'{"with" if ff else "without"} feed-forward: acquired '
                     + (f'at {acq:.2f} s' if math.isfinite(acq) else 'not in the period')
                     + (f', re-acquired {row["reacquisition_time_s"]:.2f} s after the block'
                        if row['reacquisition_time_s'] is not None else ''), fontsize=9)
    ax[0, 0].legend(fontsize=7, loc='upper right')
    ax[1, 0].legend(fontsize=7, loc='upper right')
    fig.suptitle(f'PAT offline, trial {trial} (seed {args.seed}), spiral ±{args.fou_deg:g}° '
                 f'FOU, period {period:g} s; grey: beacon blocked; dashed: end of the search '
                 'period', fontsize=10)
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=110)
    print(f'{args.png}: trial {trial}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
