"""``lct-ff acquire``: the acquisition Monte-Carlo with and without feed-forward compensation.

``lct-ff acquire --json OUT [--trials N] [--fou-deg F] [--pattern spiral|grid] [--plot PNG]``
writes ``{"compensated": {"p_acquire", "mean_time_s", "time_in_fov", ...},
"uncompensated": {...}, "config": {...}}`` for one FOU and pattern. ``--table`` runs the four
cases FOU ±0.1/±0.2 deg × spiral/grid instead and writes ``{"cases": [...]}``; both print a
Markdown table. The model is documented in :mod:`lct_ff.sim.acquisition` and docs/fsm.md.
"""
from __future__ import annotations

import json
from pathlib import Path

from lct_ff.errors import LctFfError


def _run(args) -> int:
    # lazy: lct_ff.sim.acquisition loads numpy at import; only _run() needs it
    from lct_ff.sim.acquisition import (
        TABLE_CASES,
        AcquisitionConfig,
        markdown_table,
        plot_search_figure,
        run_cases,
    )
    common = dict(n_trials=args.trials, seed=args.seed, knowledge=args.knowledge,
                  drift_model=args.drift, rate_hz=args.rate_hz)
    if args.trials < 1:
        raise LctFfError(f'--trials must be >= 1, got {args.trials}')
    combos = TABLE_CASES if args.table else [(args.fou_deg, args.pattern)]
    cases, plot_details = run_cases(combos, progress=not args.quiet,
                                    keep=(args.fou_deg, args.pattern), **common)
    out = cases[0] if not args.table else {'cases': cases}
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False))
    print(markdown_table(cases))
    if args.plot:
        cfg = AcquisitionConfig(fou_half_angle_deg=args.fou_deg, pattern=args.pattern,
                                **common)
        trial = plot_search_figure(cfg, Path(args.plot), plot_details, progress=not args.quiet)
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

