"""``lct-ff``: the command-line front end for offline work and the simulated bench.

Each sub-command lives in its own module under :mod:`lct_ff.cli` exposing
``register(subparsers)``; the module adds its parser and sets ``func`` to a callable taking the
parsed arguments and returning an exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from lct_ff.env import apply_safe_defaults
from lct_ff.errors import LctFfError

#: sub-command modules, in the order they appear in ``lct-ff --help``
COMMAND_MODULES: list[str] = [
    'lct_ff.cli.simulate',
    'lct_ff.cli.sweep',
    'lct_ff.cli.allan',
    'lct_ff.cli.acquire',
    'lct_ff.cli.pat',
    'lct_ff.cli.campaign',
    'lct_ff.cli.fsm',
    'lct_ff.cli.calibrate',
    'lct_ff.cli.bag',
    'lct_ff.cli.topic',
    'lct_ff.cli.bench',
    'lct_ff.cli.live',
    'lct_ff.cli.analyze',
    'lct_ff.cli.regress',
    'lct_ff.cli.report',
]


class DefaultsOnceFormatter(argparse.HelpFormatter):
    """Help that shows each option's default exactly once: appended as ``(default: X)`` unless
    the help text already says what the default is, and never for a default that says nothing
    (``None``, ``False`` of a flag, an empty list or string)."""

    def _get_help_string(self, action):
        text = action.help or ''
        d = action.default
        if ('default' in text.lower() or d is argparse.SUPPRESS or d is None or d is False
                or d == '' or d == [] or isinstance(action, argparse._SubParsersAction)
                or not action.option_strings and action.nargs in ('?', '*')
                and d in ([], None)):
            return text
        return f'{text} (default: %(default)s)' if text else 'default: %(default)s'


def iter_parsers(parser: argparse.ArgumentParser):
    """``parser`` and every sub-command parser below it."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from iter_parsers(sub)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``lct-ff`` parser; with ``command`` (a sub-command name) only that one is registered.

    Each command module imports what its command needs (numpy, yaml, rclpy, foxglove, ...);
    registering only the command being run keeps ``lct-ff simulate`` from paying for all of
    them (``scripts/benchmark.py startup``). ``lct-ff --help`` and an unknown name get all.
    """
    parser = argparse.ArgumentParser(
        prog='lct-ff',
        description='lct_ff: gyro-propagated attitude and feed-forward FSM commands for LCTs.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    names = [m for m in COMMAND_MODULES if m.rsplit('.', 1)[1] == command] or COMMAND_MODULES
    for name in names:
        importlib.import_module(name).register(sub)
    for p in iter_parsers(parser):      # one help layout everywhere (defaults shown once)
        p.formatter_class = DefaultsOnceFormatter
    return parser


def main(argv: list[str] | None = None) -> int:
    # lct-ff observes (topic tools, the bench's monitor): the observer profile; the nodes it
    # starts get the chain's from their own apply_safe_defaults
    apply_safe_defaults(observer=True)
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except LctFfError as exc:
        print(f'lct-ff {args.command}: error: {exc}', file=sys.stderr)
        # a run stopped by a signal ends as the shell expects of one (130 SIGINT, 143 SIGTERM)
        signum = getattr(exc, 'signum', None)
        return 128 + signum if signum else 2


if __name__ == '__main__':
    sys.exit(main())
