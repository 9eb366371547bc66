"""``lct-ff sweep --amplitudes ...``: where gyro propagation starts to beat linear extrapolation.

Runs the undamped Eq 19 motion for each amplitude (:mod:`lct_ff.sim.sweep`), prints both RMSEs,
the crossover amplitude and its peak acceleration against the paper's ~0.04 deg/s².
"""
from __future__ import annotations

import json
from pathlib import Path
import sys

from lct_ff.cli.simulate import _jsonable


def _run(args) -> int:
    # lazy: lct_ff.sim.sweep loads numpy at import; only _run() needs it
    from lct_ff.sim.sweep import DEFAULT_AMPLITUDES_RAD_S, format_sweep, plot_sweep, run_sweep
    amps = args.amplitudes or list(DEFAULT_AMPLITUDES_RAD_S)
    res = run_sweep(amps, duration_s=args.duration, eval_from_s=args.eval_from,
                    seed=args.seed, metric=args.metric, progress=sys.stderr.isatty())
    print(format_sweep(res))
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(res), indent=2) + '\n')
        print(f'wrote {args.json}')
    if args.plot:
        plot_sweep(res, args.plot)
        print(f'wrote {args.plot}')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'sweep', help='linear vs quaternion RMSE over the motion amplitude (crossover)',
        description='Undamped Eq 19 motion at each amplitude G (rad/s), the paper gyro and '
                    'exact 1 Hz ADCS: RMSE of linear extrapolation and of quaternion '
                    'propagation, the crossover amplitude and its peak acceleration G*f.')
    p.add_argument('--amplitudes', type=float, nargs='+', metavar='G',
                   help='amplitudes in rad/s (default: 9 values from 0.001 to 0.05)')
    p.add_argument('--duration', type=float, default=200.0, help='run length, s (200)')
    p.add_argument('--eval-from', type=float, default=10.0,
                   help='evaluate from this time on, s (10: skips the start-up second)')
    p.add_argument('--seed', type=int, default=1, help='gyro noise seed (1)')
    p.add_argument('--metric', choices=('rmse_alpha_deg', 'rmse_eps_deg'),
                   default='rmse_alpha_deg', help='pointing error α (default) or ‖ε‖')
    p.add_argument('--json', metavar='OUT.json', help='write the sweep as JSON')
    p.add_argument('--plot', metavar='OUT.png', help='write the crossover figure')
    p.set_defaults(func=_run)
