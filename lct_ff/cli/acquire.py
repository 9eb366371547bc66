"""``lct-ff acquire``: the acquisition Monte-Carlo with and without feed-forward compensation.

``lct-ff acquire --json OUT [--trials N] [--fou-deg F] [--pattern spiral|grid] [--plot PNG]``
writes ``{"compensated": {"p_acquire", "mean_time_s", "time_in_fov", ...},
"uncompensated": {...}, "config": {...}}`` for one FOU and pattern. ``--table`` runs the four
cases FOU ±0.1/±0.2 deg × spiral/grid instead and writes ``{"cases": [...]}``; both print a
Markdown table. The model is documented in :mod:`lct_ff.sim.acquisition` and docs/fsm.md.
"""
from __future__ import annotations

from dataclasses import replace
import json
from pathlib import Path

import numpy as np

from lct_ff.errors import LctFfError

METRICS = ('p_acquire', 'mean_time_s', 'restricted_mean_time_s', 'time_in_fov')


def _fmt(v) -> str:
    return '—' if v is None else f'{v:.3f}'


def markdown_table(cases: list[dict]) -> str:
    """One row per case and compensation setting."""
    lines = ['| FOU (deg) | pattern | period (s) | feed-forward | p_acquire [95% CI] | '
             'mean_time_s | restricted mean (s) | time_in_fov |',
             '|---|---|---|---|---|---|---|---|']
    for c in cases:
        cfg = c['config']
        for name in ('compensated', 'uncompensated'):
            m = c[name]
            lo, hi = m['p_acquire_ci95']
            lines.append(f'| ±{cfg["fou_half_angle_deg"]:g} | {cfg["pattern"]} | '
                         f'{cfg["period_s"]:.1f} | {"on" if name == "compensated" else "off"} | '
                         f'{m["p_acquire"]:.3f} [{lo:.2f}, {hi:.2f}] | {_fmt(m["mean_time_s"])} '
                         f'| {_fmt(m["restricted_mean_time_s"])} | {m["time_in_fov"]:.3f} |')
    return '\n'.join(lines)


def pick_plot_trial(details) -> int:
    """First trial acquired with compensation but not without (illustrative), else 0."""
    both = details.acquired_in_period(True) & ~details.acquired_in_period(False)
    return int(np.argmax(both)) if both.any() else 0


def plot_traces(panels, cfg, path: Path, trial: int) -> None:
    """Fig 1-like figure: inertial search patterns side by side.

    ``panels`` is a list of ``(trace, compensated, title)``; each shows the line of sight in the
    inertial frame over one period (or until acquisition), the FOU, the beacon with the QPD
    FOV around it, the start (yellow circle) and the acquisition point (red circle).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    period_n = int(round(cfg.make_pattern().period_s * cfg.rate_hz))
    fou = cfg.fou_half_angle_deg
    fov = cfg.qpd_fov_half_deg
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 4.9),
                             sharex=True, sharey=True, squeeze=False)
    for ax, (trace, comp, title) in zip(axes[0], panels):
        beam = np.degrees(trace.beam_rad[comp])
        acq = trace.acquired_index[comp]
        hit = 0 <= acq < period_n
        stop = acq + 1 if hit else period_n
        ax.plot(beam[:stop, 0], beam[:stop, 1], lw=0.6, color='tab:blue',
                label='line of sight (inertial)')
        ax.add_patch(plt.Circle((0, 0), fou, fill=False, ls='--', color='grey',
                                label=f'FOU ±{fou:g}°'))
        ax.add_patch(plt.Circle(np.degrees(trace.beacon_rad), fov, fill=False,
                                color='tab:green', label=f'beacon, QPD FOV {fov * 1e3:.0f} mdeg'))
        ax.plot(*beam[0], 'o', ms=9, mfc='none', mec='gold', mew=2, label='start')
        if hit:
            ax.plot(*beam[acq], 'o', ms=9, mfc='none', mec='red', mew=2,
                    label=f'acquired at {trace.t_s[acq]:.2f} s')
        else:
            ax.plot([], [], ' ', label='not acquired in one period')
        ax.set_title(title, fontsize=9)
        ax.set_aspect('equal')
        ax.set_xlabel('inertial angle about FSM x (deg)', fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc='upper center', bbox_to_anchor=(0.5, -0.16), ncol=2)
    axes[0][0].set_ylabel('inertial angle about FSM y (deg)', fontsize=8)
    lim = 1.5 * fou
    axes[0][0].set_xlim(-lim, lim)
    axes[0][0].set_ylim(-lim, lim)
    fig.suptitle(f'{cfg.pattern} search over ±{fou:g}° FOU, {cfg.drift_model} body drift '
                 f'≤ {cfg.drift_rate_deg_s:g}°/s, trial {trial} (seed {cfg.seed})', fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _run(args) -> int:
    from lct_ff.sim.acquisition import AcquisitionConfig, run_acquisition
    common = dict(n_trials=args.trials, seed=args.seed, knowledge=args.knowledge,
                  drift_model=args.drift, rate_hz=args.rate_hz)
    if args.trials < 1:
        raise LctFfError(f'--trials must be >= 1, got {args.trials}')
    combos = ([(f, p) for p in ('spiral', 'grid') for f in (0.1, 0.2)] if args.table
              else [(args.fou_deg, args.pattern)])
    cases = []
    plot_details = None
    for fou, pat in combos:
        cfg = AcquisitionConfig(fou_half_angle_deg=fou, pattern=pat, **common)
        res, details = run_acquisition(cfg, progress=not args.quiet)
        cases.append(res)
        if (fou, pat) == (args.fou_deg, args.pattern):
            plot_details = details
    out = cases[0] if not args.table else {'cases': cases}
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False))
    print(markdown_table(cases))
    if args.plot:
        cfg = AcquisitionConfig(fou_half_angle_deg=args.fou_deg, pattern=args.pattern,
                                **common)
        if plot_details is None:
            _, plot_details = run_acquisition(cfg, progress=not args.quiet)
        trial = pick_plot_trial(plot_details)
        # the same seeded draws again, keeping the chosen trial's traces; plus ideal knowledge
        # (same beacon and drift draws) to separate drift from knowledge error
        _, details = run_acquisition(cfg, keep_trace=trial)
        _, ideal = run_acquisition(replace(cfg, knowledge='ideal'), keep_trace=trial)
        panels = [(details.trace, False, 'uncompensated (deformed)'),
                  (details.trace, True, f'compensated, {cfg.knowledge} knowledge'),
                  (ideal.trace, True, 'compensated, ideal knowledge')]
        if cfg.knowledge == 'ideal':
            panels = panels[:2]
        plot_traces(panels, cfg, Path(args.plot), trial)
        print(f'figure: {args.plot} (trial {trial})')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'acquire', help='acquisition Monte-Carlo with/without feed-forward compensation',
        description=__doc__.split('\n\n')[0])
    p.add_argument('--json', required=True, help='output JSON file')
    p.add_argument('--trials', type=int, default=200, help='Monte-Carlo trials (default 200)')
    p.add_argument('--fou-deg', type=float, default=0.2,
                   help='field of uncertainty half-angle in deg (default 0.2)')
    p.add_argument('--pattern', choices=('spiral', 'grid'), default='spiral')
    p.add_argument('--table', action='store_true',
                   help='run FOU 0.1/0.2 deg x spiral/grid instead of one case')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--knowledge', choices=('gyro', 'arw', 'ideal'), default='gyro',
                   help='LCT attitude knowledge: gyro model + Eq 6-7 propagation (default), '
                        'its statistical stand-in, or the truth')
    p.add_argument('--drift', choices=('sinusoid', 'constant'), default='sinusoid',
                   help='body-pointing disturbance model (default sinusoid)')
    p.add_argument('--rate-hz', type=float, default=200.0, help='FSM command rate (Hz)')
    p.add_argument('--plot', default=None, help='write a Fig 1-like PNG for --fou-deg/--pattern')
    p.add_argument('--quiet', action='store_true', help='no progress bars')
    p.set_defaults(func=_run)

