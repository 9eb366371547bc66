"""``lct-ff pat``: the PAT figures of ``lct-ff bench --pat`` from the offline loop alone.

``lct-ff pat [--trials N] [--fou-deg F] [--pattern P] [--seed S] [--drift D] [--hil-runs K]
[--json OUT]`` runs the Monte-Carlo's trials (search, track, a 2 s beacon block) through the
offline loop on the as-built plant with and without the feed-forward, and the HIL manoeuvre
tracked with/without the feed-forward and the loop (:func:`lct_ff.bench.pat.offline_pat`;
docs/pat.md); no ROS. Prints the table; ``--json`` writes it (key ``pat``).

``lct-ff pat --two-terminals [--trials N] [--fou-deg F] [--divergence-deg D] [--seed S]
[--drift D] [--json OUT]`` runs two terminals acquiring each other instead (T-PAT's spiral
against T-DAT's grid, each seeing the other's beam, :mod:`lct_ff.sim.two_terminals`): the time
until both track, with and without the feed-forward (key ``two_terminals``).
"""
from __future__ import annotations

import math
from pathlib import Path

from lct_ff.env import progress_bar
from lct_ff.errors import LctFfError


def _positive_int(flag: str, v, hi: int = 10_000) -> None:
    if not 1 <= v <= hi:
        raise LctFfError(f'{flag} must be an integer within 1..{hi}, got {v!r}')


def _write_json(path: str, doc: dict) -> None:
    # lazy: lct_ff.bench loads numpy, yaml at import; only a --json run needs it
    from lct_ff.bench.report import write_json
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(doc, out)
    print(f'written to {out}')


def _run_two(args) -> int:
    """``--two-terminals``: the offline two-terminal trials."""
    # lazy: the sim loads numpy and yaml at import; only _run_two() needs it
    from lct_ff.sim.two_terminals import (
        TwoTerminalConfig,
        format_two_terminals,
        two_terminal_trials,
    )
    for flag, v in (('--pattern', args.pattern), ('--hil-runs', args.hil_runs)):
        if v is not None:
            raise LctFfError(f'{flag} {v} does not apply to --two-terminals (A searches the '
                             'spiral, B the grid; no HIL runs)')
    n = 40 if args.trials is None else args.trials
    _positive_int('--trials', n)
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        raise LctFfError(f'--seed must be an integer >= 0, got {seed!r}')
    fou = 0.2 if args.fou_deg is None else args.fou_deg
    if not (math.isfinite(fou) and 0.0 < fou <= 1.0):
        raise LctFfError(f'--fou-deg must be within (0, 1] deg, got {fou!r}')
    div = 0.05 if args.divergence_deg is None else args.divergence_deg
    if not (math.isfinite(div) and 0.0 < div <= 1.0):
        raise LctFfError(f'--divergence-deg must be within (0, 1] deg, got {div!r}')
    cfg = TwoTerminalConfig(fou_deg=fou, divergence_deg=div,
                            drift_model=args.drift or 'sinusoid')
    with progress_bar(total=n, desc='two terminals (FF on and off)', unit='trial',
                      disable=args.quiet) as bar:
        out = two_terminal_trials(cfg, n, seed, progress=lambda i: bar.update(1))
    print(format_two_terminals(out))
    if args.json:
        _write_json(args.json, {'two_terminals': out})
    return 0


def _run(args) -> int:
    if args.two_terminals:
        return _run_two(args)
    if args.divergence_deg is not None:
        raise LctFfError(f'--divergence-deg {args.divergence_deg} applies only with '
                         '--two-terminals')
    # lazy: lct_ff.bench.pat loads numpy, yaml at import; only _run() needs it
    from lct_ff.bench.pat import PatOptions, format_pat, offline_pat
    kw = {'n_trials': args.trials, 'seed': args.seed, 'fou_half_angle_deg': args.fou_deg,
          'pattern': args.pattern, 'drift_model': args.drift, 'hil_runs': args.hil_runs}
    pat = PatOptions(**{k: v for k, v in kw.items() if v is not None})
    out = offline_pat(pat, quiet=args.quiet)
    print(format_pat(out))
    if args.json:
        _write_json(args.json, {'pat': out})
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'pat', help='PAT figures (acquisition, tracking, re-acquisition) from the offline loop',
        description=__doc__.split('\n\n')[1] if __doc__ else None)
    p.add_argument('--trials', type=int, default=None, metavar='N',
                   help='trials (default 10; --two-terminals 40)')
    p.add_argument('--fou-deg', type=float, default=None, metavar='F',
                   help='field of uncertainty half-angle, deg (default 0.2)')
    p.add_argument('--pattern', choices=('spiral', 'grid'), default=None)
    p.add_argument('--seed', type=int, default=None, metavar='S')
    p.add_argument('--drift', choices=('sinusoid', 'constant'), default=None)
    p.add_argument('--hil-runs', type=int, default=None, metavar='K',
                   help='20 s HIL-manoeuvre tracking runs (default 3; 0: none)')
    p.add_argument('--two-terminals', action='store_true',
                   help='two terminals acquiring each other (T-PAT spiral, T-DAT grid): time '
                        'until both track, with and without feed-forward (default 40 trials)')
    p.add_argument('--divergence-deg', type=float, default=None, metavar='D',
                   help='--two-terminals: each transmit beam\'s 1/e² half-angle, deg '
                        '(default 0.05)')
    p.add_argument('--json', default=None, metavar='OUT', help='write the figures here')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.set_defaults(func=_run)
