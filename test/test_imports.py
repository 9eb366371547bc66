"""Function-local imports only where they are needed, each with its reason beside it.

An ``import`` inside a function hides a dependency from the top of the module. The package
keeps one only where importing at the top would cost start-up time a process does not need
(scipy, matplotlib, rclpy in a CLI command that may not use it, ...), where the dependency is
optional, or where a name would clash; and then says so in a ``# lazy: <why>`` comment on the
import's line or the line above (``# lazy: scipy is slow to import; only fit() needs it``). Any
other comment there is not a reason: it is usually the tail of a comment about the code that
follows, which would let an import nobody justified pass. Everything else belongs at the top
of the module. The checker is a plain function so it can list them:

    python test/test_imports.py          # every function-local import, with its reason
"""
import ast
import io
from pathlib import Path
import sys
import textwrap
import tokenize

PKG = Path(__file__).resolve().parents[1] / 'lct_ff'
#: the marker of a function-local import's reason
LAZY = 'lazy:'


def local_imports(text: str, filename: str = '<text>') -> list[tuple[int, str, str | None]]:
    """(line, import statement, reason comment or None) of every import inside a function."""
    lines = text.splitlines()
    comments = {tok.start[0]: tok.string
                for tok in tokenize.generate_tokens(io.StringIO(text).readline)
                if tok.type == tokenize.COMMENT and LAZY in tok.string}
    out, seen = [], set()
    for fn in ast.walk(ast.parse(text, filename=filename)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and node.lineno not in seen:
                seen.add(node.lineno)
                above = node.lineno - 1
                reason = comments.get(node.lineno) or (
                    comments.get(above) if above >= 1
                    and lines[above - 1].lstrip().startswith('#') else None)
                out.append((node.lineno, ast.unparse(node), reason))
    return sorted(out)


def unexplained(root: Path = PKG) -> list[str]:
    """``file:line: statement`` of every function-local import under ``root`` with no reason."""
    return [f'{p.relative_to(root.parent)}:{line}: {stmt}'
            for p in sorted(root.rglob('*.py'))
            for line, stmt, reason in local_imports(p.read_text(), str(p)) if reason is None]


def test_every_function_local_import_says_why():
    missing = unexplained()
    assert not missing, ('function-local imports without a reason (move them to the top of '
                         'the module, or say on the line or above why they are lazy):\n'
                         + '\n'.join(missing))


def test_checker_sees_a_planted_import_without_reason(tmp_path):
    pkg = tmp_path / 'lct_ff'
    (pkg / 'core').mkdir(parents=True)
    (pkg / 'core' / 'ok.py').write_text(textwrap.dedent('''\
        import json


        def f():
            # lazy: scipy is slow to import; only f() needs it
            import scipy.signal
            from matplotlib import pyplot  # lazy: only the figure needs it
            return json, scipy.signal, pyplot
        '''))
    assert unexplained(pkg) == []
    (pkg / 'core' / 'bad.py').write_text(textwrap.dedent('''\
        """A module."""
        # lazy: a comment two lines above is no reason


        class A:
            def method(self):
                x = 1
                import math
                if x:
                    # the tail of a comment about the code below is no reason either
                    from os import path as p
                import json  # noqa: F401 - nor is a comment without the marker
                return math, p
        '''))
    assert unexplained(pkg) == ['lct_ff/core/bad.py:8: import math',
                                'lct_ff/core/bad.py:11: from os import path as p',
                                'lct_ff/core/bad.py:12: import json']


def test_checker_finds_imports_in_nested_and_async_functions():
    text = textwrap.dedent('''\
        async def outer():
            def inner():
                import re
            import time  # lazy: reason
        ''')
    assert local_imports(text) == [(3, 'import re', None), (4, 'import time', '# lazy: reason')]


if __name__ == '__main__':
    n = 0
    for p in sorted(PKG.rglob('*.py')):
        for line, stmt, reason in local_imports(p.read_text(), str(p)):
            n += 1
            print(f'{p.relative_to(PKG.parent)}:{line}: {stmt}  {reason or "NO REASON"}')
    print(f'{n} function-local imports, {len(unexplained())} without a reason', file=sys.stderr)
