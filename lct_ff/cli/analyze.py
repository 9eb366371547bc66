"""``lct-ff analyze BAG [--json OUT] [--plot DIR] [--window NAME:START:END ...]``.

Table-2 metrics (``‖RMSE_ε‖``, ``RMSE_α``, Eq 20-22) of the recorded LCT attitude against the
reference topic per window, Table-4 Euler-error statistics (Eq 9), per-topic rates, gaps and
latencies, FSM saturation; ``--plot`` writes PNGs (error over time, FSM command and
saturation, bias estimate). Windows are seconds from the first reference stamp, e.g.
``--window dynamic:0:400 --window tracking:400:800`` for the paper's scenario.
"""
from __future__ import annotations

import json
from pathlib import Path


def run(args) -> int:
    # lazy: lct_ff.bag.analysis loads mcap, numpy, yaml at import; only run() needs it
    from lct_ff.bag.analysis import (
        AnalysisConfig,
        Window,
        analyze,
        format_report,
        plot_report,
        strip_private,
    )
    windows = tuple(Window.parse(w) for w in args.window) or (Window('full'),)
    cfg = AnalysisConfig(estimate_topic=args.estimate, reference_topic=args.reference,
                         windows=windows)
    report = analyze(args.bag, cfg, progress=not args.quiet)
    print(format_report(report))
    if args.plot is not None:
        for f in plot_report(report, args.plot):
            print(f'figure: {f}')
    if args.json is not None:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(strip_private(report), indent=2))
        print(f'report written to {args.json}')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser('analyze', help='offline metrics and figures of a recorded bag',
                              description=__doc__.split('\n\n')[1])
    p.add_argument('bag', help='bag directory or .mcap file')
    p.add_argument('--json', type=Path, help='write the report as JSON')
    p.add_argument('--plot', type=Path, metavar='DIR', help='write PNG figures into DIR')
    p.add_argument('--window', action='append', default=[], metavar='NAME:START:END',
                   help='evaluation window, s from the first reference stamp (repeatable; '
                        'default one window "full")')
    p.add_argument('--estimate', default='/lct/attitude', help='estimate topic')
    p.add_argument('--reference', default='/truth/attitude', help='reference topic')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(func=run)
