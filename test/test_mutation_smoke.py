"""scripts/mutation_smoke.py: each kind of mutant changes exactly the one site it names."""
from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location('mutation_smoke',
                                               ROOT / 'scripts' / 'mutation_smoke.py')
ms = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ms)

SOURCE = '''
"""Doc."""
def f(a, b):
    if a < b:
        return a * 2 + b
    a += 1
    return None
'''


def _kinds():
    return [kind for _, kind in ms._candidates(ast.parse(SOURCE))]


def test_sites_cover_each_kind_and_skip_docstrings_and_none():
    # ast.walk order (breadth first): a fixed order for a given text, so an index is a site
    assert _kinds() == ['Add=->Sub=', 'Lt->LtE', 'return x->return -x', '1->1+1',
                        'Add->Sub', 'Mult->Div', '2->2+1']


@pytest.mark.parametrize('index, want', [
    (0, 'a -= 1'),
    (1, 'if a <= b:'),
    (2, 'return -(a * 2 + b)'),
    (3, 'a += 2'),
    (4, 'return a * 2 - b'),
    (5, 'return a / 2 + b'),
    (6, 'return a * 3 + b'),
])
def test_each_mutant_changes_one_site(index, want):
    out = ms.mutate(SOURCE, index)
    assert want in out
    # every other line as it was (compared through ast.unparse, which drops comments)
    before = ast.unparse(ast.parse(SOURCE)).splitlines()
    after = out.splitlines()
    assert len(before) == len(after)
    assert sum(a != b for a, b in zip(before, after)) == 1


def test_every_core_module_has_tests_listed():
    modules = {p.stem for p in (ROOT / 'lct_ff' / 'core').glob('*.py') if p.stem != '__init__'}
    assert modules == set(ms.TESTS)
    for args in ms.TESTS.values():
        for a in args:
            if a.endswith('.py'):
                assert (ROOT / a).is_file(), a
