"""``lct-ff pat``: the PAT figures of ``lct-ff bench --pat`` from the offline loop alone.

``lct-ff pat [--trials N] [--fou-deg F] [--pattern P] [--seed S] [--drift D] [--hil-runs K]
[--json OUT]`` runs the Monte-Carlo's trials (search, track, a 2 s beacon block) through the
offline loop on the as-built plant with and without the feed-forward, and the HIL manoeuvre
tracked with/without the feed-forward and the loop (:func:`lct_ff.bench.pat.offline_pat`;
docs/pat.md); no ROS. Prints the table; ``--json`` writes it (key ``pat``).
"""
from __future__ import annotations

import json
from pathlib import Path


def _run(args) -> int:
    # lazy: lct_ff.bench.pat loads numpy, yaml at import; only _run() needs it
    from lct_ff.bench.pat import PatOptions, format_pat, offline_pat
    kw = {'n_trials': args.trials, 'seed': args.seed, 'fou_half_angle_deg': args.fou_deg,
          'pattern': args.pattern, 'drift_model': args.drift, 'hil_runs': args.hil_runs}
    pat = PatOptions(**{k: v for k, v in kw.items() if v is not None})
    out = offline_pat(pat, quiet=args.quiet)
    print(format_pat(out))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({'pat': out}, indent=2, default=str))
        print(f'written to {path}')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'pat', help='PAT figures (acquisition, tracking, re-acquisition) from the offline loop',
        description=__doc__.split('\n\n')[1] if __doc__ else None)
    p.add_argument('--trials', type=int, default=None, metavar='N',
                   help='trials (default 10)')
    p.add_argument('--fou-deg', type=float, default=None, metavar='F',
                   help='field of uncertainty half-angle, deg (default 0.2)')
    p.add_argument('--pattern', choices=('spiral', 'grid'), default=None)
    p.add_argument('--seed', type=int, default=None, metavar='S')
    p.add_argument('--drift', choices=('sinusoid', 'constant'), default=None)
    p.add_argument('--hil-runs', type=int, default=None, metavar='K',
                   help='20 s HIL-manoeuvre tracking runs (default 3; 0: none)')
    p.add_argument('--json', default=None, metavar='OUT', help='write the figures here')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.set_defaults(func=_run)
