"""``lct-ff``: the command-line front end for offline work and the simulated bench.

Each sub-command lives in its own module under :mod:`lct_ff.cli` exposing
``register(subparsers)``; the module adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from lct_ff.errors import LctFfError

#: sub-command modules, in the order they appear in ``lct-ff --help``
COMMAND_MODULES: list[str] = [
    'lct_ff.cli.simulate',
    'lct_ff.cli.acquire',
    'lct_ff.cli.fsm',
    'lct_ff.cli.calibrate',
    'lct_ff.cli.bag',
    'lct_ff.cli.topic',
    'lct_ff.cli.bench',
    'lct_ff.cli.analyze',
    'lct_ff.cli.regress',
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='lct-ff',
        description='lct_ff: gyro-propagated attitude and feed-forward FSM commands for LCTs.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LctFfError as exc:
        print(f'lct-ff {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
