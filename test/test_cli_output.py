"""Output habits of ``lct-ff``: every ``--help`` shows a default once; progress bars only on a
terminal (redirected output gets no ``\\r`` frames)."""
from __future__ import annotations

import argparse
import io
import os
import pty
import re

import pytest

from lct_ff.cli import build_parser, iter_parsers
from lct_ff.env import progress_bar

PARSERS = list(iter_parsers(build_parser()))


def test_every_subcommand_is_walked():
    progs = {p.prog for p in PARSERS}
    assert {'lct-ff bench', 'lct-ff topic echo', 'lct-ff topic pub', 'lct-ff bag play',
            'lct-ff bag info'} <= progs, progs


@pytest.mark.parametrize('parser', PARSERS, ids=lambda p: p.prog)
def test_help_shows_each_default_at_most_once(parser):
    text = parser.format_help()
    assert '(default: None)' not in text and '(default: False)' not in text, text
    fmt = parser._get_formatter()
    for action in parser._actions:
        if not action.option_strings or action.help is argparse.SUPPRESS:
            continue
        rendered = fmt._expand_help(action) if fmt._get_help_string(action) else ''
        # ArgumentDefaultsHelpFormatter gave "(default: config/bench.yaml) (default: None)"
        assert rendered.count('(default') <= 1, (parser.prog, action.option_strings, rendered)
        assert 'default: None' not in rendered


def test_defaults_shown_where_they_say_something():
    by_prog = {p.prog: p.format_help() for p in PARSERS}
    echo = re.sub(r'\s+', ' ', by_prog['lct-ff topic echo'])
    assert 'after N elements (default: 128)' in echo
    bench = re.sub(r'\s+', ' ', by_prog['lct-ff bench'])
    assert bench.count('(default: config/bench.yaml)') == 1
    assert '--composed all nodes in one process on one executor -' in bench or \
        'one executor (default' not in bench


def test_progress_bar_only_on_a_terminal():
    buf = io.StringIO()                       # a redirected stream: no frames at all
    assert list(progress_bar(range(50), stream=buf, desc='x', mininterval=0)) == \
        list(range(50))
    assert buf.getvalue() == ''
    master, slave = pty.openpty()             # a real terminal (pseudo-terminal)
    try:
        with os.fdopen(slave, 'w', closefd=False) as tty:
            assert tty.isatty()
            assert sum(progress_bar(range(50), stream=tty, desc='on-tty', mininterval=0)) \
                == sum(range(50))
            tty.flush()
        import select
        out = ''
        while '50/50' not in out and select.select([master], [], [], 2.0)[0]:
            out += os.read(master, 65536).decode(errors='replace')
        assert 'on-tty' in out and '\r' in out and '50/50' in out
    finally:
        os.close(master)
        os.close(slave)
