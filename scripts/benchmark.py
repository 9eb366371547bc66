#!/usr/bin/env python3
"""Run one of the benchmarks of scripts/benchmarks/ by name, with that benchmark's own flags.

    .venv/bin/python scripts/benchmark.py --list
    .venv/bin/python scripts/benchmark.py latency --rates 200 --duration 45
    .venv/bin/python scripts/benchmark.py mekf --help

Each benchmark prints its figures (timings as ratios against a baseline run in the same
process, with the load average beside them); ``<name> --help`` lists its flags. The child
processes every benchmark starts are stopped by lct_ff.bench.proc (SIGINT, bounded wait,
SIGKILL).
"""
from __future__ import annotations

import ast
from pathlib import Path
import runpy
import sys

HERE = Path(__file__).resolve().parent / 'benchmarks'


def benchmarks(here: Path = HERE) -> dict[str, str]:
    """name -> first line of the docstring, for every script in ``here``."""
    out = {}
    for p in sorted(here.glob('*.py')):
        if p.name.startswith('_'):
            continue
        doc = ast.get_docstring(ast.parse(p.read_text())) or ''
        out[p.stem] = doc.strip().splitlines()[0] if doc.strip() else ''
    return out


def main(argv=None, here: Path = HERE, doc: str = __doc__, what: str = 'benchmark') -> int:
    """Run the script ``argv[0]`` of ``here`` with the rest of ``argv`` as its own; ``--list``
    (or nothing) prints ``doc``'s first paragraph and every script's first line. Also the
    runner of scripts/study.py (``here`` = scripts/studies)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    names = benchmarks(here)
    if not argv or argv[0] in ('-h', '--help', '--list'):
        print(doc.split('\n\n')[0])
        for name, line in names.items():
            print(f'  {name:22s} {line}')
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in names:
        print(f'{what}: unknown {what} {name!r}; expected one of {", ".join(names)}',
              file=sys.stderr)
        return 2
    path = here / f'{name}.py'
    sys.argv = [str(path), *rest]
    try:
        runpy.run_path(str(path), run_name='__main__')
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
