#!/usr/bin/env python3
"""Regenerate ``test/data/bench_bag``: the project's own simulated bench, recorded.

Runs ``lct-ff bench`` (:func:`lct_ff.bench.run_bench`, every node its own process, default
``config/bench.yaml``) with the recorder node added to the graph, for ``--duration`` seconds
from the common epoch. The recorder is started with the bench's merged parameter file, which
it embeds in the bag, so ``lct-ff regress test/data/bench_bag`` re-runs with exactly the
parameters of the recorded run.

    .venv/bin/python test/data/make_bench_bag.py --duration 20
"""
from __future__ import annotations

import argparse
from pathlib import Path
import shutil
import sys

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.env import apply_safe_defaults, domain_id_for_run  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=20.0, help='bench run length, s')
    ap.add_argument('--output', type=Path, default=Path(__file__).resolve().parent / 'bench_bag')
    args = ap.parse_args()
    apply_safe_defaults(domain_id=domain_id_for_run())
    from lct_ff.bag import bag_info
    from lct_ff.bench import GRAPH, BenchOptions, NodeSpec, format_summary, run_bench
    if args.output.exists():
        shutil.rmtree(args.output)
    recorder = NodeSpec('recorder', 'lct_ff.nodes.recorder', 'RecorderNode', ('recorder.yaml',))
    opts = BenchOptions(duration_s=args.duration, specs=list(GRAPH) + [recorder],
                        extra_overrides={'recorder': {
                            'output': str(args.output),
                            'exclude_regex': '/rosout|/parameter_events'}})
    summary = run_bench(opts)
    print(format_summary(summary))
    info = bag_info(args.output)
    print(info.format())
    return 0


if __name__ == '__main__':
    sys.exit(main())
