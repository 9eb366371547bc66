"""``lct-ff regress BAG [--tolerance NAME=VALUE ...] [--set NODE.PARAM=VALUE ...] [--live]``.

Deterministic mode (default): the recorded sensor inputs (``/gyro/rate_raw``,
``/adcs/attitude``, ``/lct/target_attitude``) are fed, in the order the recorder received them,
straight into the callbacks of the *current* ``gyro_calibrator``, ``attitude_propagator`` and
``fsm_commander`` node classes (constructed in this process with the run's parameters, never
spun: no DDS traffic, no wall-clock dependence). What they publish is captured and compared
with the outputs recorded in the bag (:mod:`lct_ff.bag.regress`) and, for the attitude, with
the reference ``/truth/attitude`` (Table-2 ``RMSE_α``). Exit status 1 with a readable report
when anything drifts beyond tolerance, 0 otherwise.

Live mode (``--live``): the inputs are replayed by the player node (with ``/clock``) through the
three nodes started as processes with ``use_sim_time:=true``, their outputs are recorded into a
new bag and compared in the same way with :meth:`Tolerances.loose` bounds.

Parameters of the run: the parameter files the recorder embedded in the bag (metadata
``lct_ff.parameters``), else ``config/bench.yaml`` merged over ``config/<node>.yaml``; then
``--params FILE`` and ``--set node.param=value`` (YAML value) on top.
"""
from __future__ import annotations

import json
from pathlib import Path


def run(args) -> int:
    # lazy: lct_ff.bag.regress loads numpy at import; only run() needs it
    from lct_ff.bag.regress import format_regression

    # lazy: lct_ff.bench.regress loads numpy, yaml at import; only run() needs it
    from lct_ff.bench.regress import regress
    result = regress(args.bag, args.params, args.set, args.tolerance, live=args.live,
                     rate=args.rate, timeout_s=args.timeout, duration_s=args.duration)
    source = result['parameters_source']
    print(format_regression(result))
    print(f'parameters: {source}')
    if args.json is not None:
        Path(args.json).write_text(json.dumps(result, indent=2, default=str))
    return 0 if result['ok'] else 1


def register(subparsers) -> None:
    p = subparsers.add_parser('regress', help='re-run a bag through the current code and '
                              'compare with its recorded outputs',
                              description=__doc__.split('\n\n')[1])
    p.add_argument('bag', help='bag directory or .mcap file')
    p.add_argument('--tolerance', action='append', default=[], metavar='NAME=VALUE',
                   help='override a bound (rate_rad_s, bias_rad_s, attitude_rad, fsm_rad, '
                        'dac_code, min_agree, min_coverage, rmse_rel)')
    p.add_argument('--params', action='append', default=[], metavar='FILE',
                   help='ROS parameter file applied over the run\'s parameters')
    p.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override one parameter (YAML value), e.g. '
                        'gyro_calibrator.static_b_rad_s=[0.001,0.0,0.0]')
    p.add_argument('--live', action='store_true',
                   help='replay through the live graph with use_sim_time (looser bounds)')
    p.add_argument('--rate', type=float, default=1.0, help='--live: playback rate')
    p.add_argument('--duration', type=float, default=0.0,
                   help='--live: replay only S s of bag time from the first input (0 = all)')
    p.add_argument('--timeout', type=float, default=300.0, help='--live: give up after S s')
    p.add_argument('--json', type=Path, help='write the comparison as JSON')
    p.set_defaults(func=run)
