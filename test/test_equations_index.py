"""docs/equations.md: every function, test and doc section it names exists; no row is missing.

Also: no tracked text file cites a path outside the repository (the reproduction notes live in
docs/reproduction-notes.md).
"""
import ast
import dataclasses
import importlib
from pathlib import Path
import re
import subprocess

import pytest

ROOT = Path(__file__).resolve().parents[1]
INDEX = ROOT / 'docs' / 'equations.md'
COLUMNS = ['Ref', 'What', 'Function', 'Test', 'Doc']
#: rows that must be there: every equation and each reproduced table and figure
REQUIRED = ([f'Eq {n}' for n in range(1, 32)]
            + ['Table 2', 'Table 3', 'Table 4', 'Fig 1', 'Fig 6'])


def parse_index(text: str) -> list[dict]:
    """The rows of the one table in ``text`` as dicts keyed by :data:`COLUMNS`."""
    rows, header = [], None
    for line in text.splitlines():
        if not line.startswith('|'):
            continue
        cells = [c.strip() for c in re.split(r'(?<!\\)\|', line.strip())[1:-1]]
        if header is None:
            header = cells
            assert header == COLUMNS, f'index header must be {COLUMNS}, got {header}'
            continue
        if set(''.join(cells)) <= set('-: '):
            continue                                           # the |---| separator
        assert len(cells) == len(COLUMNS), f'row has {len(cells)} cells: {line}'
        rows.append(dict(zip(COLUMNS, cells)))
    return rows


def code_items(cell: str) -> list[str]:
    return re.findall(r'`([^`]+)`', cell)


def doc_links(cell: str) -> list[str]:
    return re.findall(r'\]\(([^)]+)\)', cell)


def heading_anchors(markdown: str) -> set[str]:
    """GitHub's heading anchors (lower case, punctuation dropped, spaces → '-', '-1' for
    repeats) plus explicit ``<a id=...>`` anchors."""
    out, seen, fence = set(), {}, False
    for line in markdown.splitlines():
        if line.startswith('```'):
            fence = not fence
            continue
        m = None if fence else re.match(r'^#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not m:
            continue
        text = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', m.group(1)).replace('`', '')
        slug = re.sub(r'[^\w\- ]', '', text.strip().lower()).replace(' ', '-')
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out | set(re.findall(r'<a\s+(?:id|name)="([^"]+)"', markdown))


def check_function(dotted: str) -> str | None:
    """None if ``dotted`` (module.qualname) resolves, else what is wrong."""
    parts = dotted.split('.')
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module('.'.join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for i, name in enumerate(parts[cut:]):
            if hasattr(obj, name):
                obj = getattr(obj, name)
            elif (dataclasses.is_dataclass(obj) and i == len(parts[cut:]) - 1
                  and name in {f.name for f in dataclasses.fields(obj)}):
                return None                                    # a dataclass field
            else:
                return f'{dotted}: {".".join(parts[:cut + i])} has no attribute {name!r}'
        return None
    return f'{dotted}: no importable module'


def check_test_ref(ref: str) -> str | None:
    """None if ``test/file.py::name`` (or ``::Class::name``) is defined in that file."""
    path, *names = ref.split('::')
    file = ROOT / path
    if not path.startswith('test/') or not file.is_file() or not names:
        return f'{ref}: expected test/<file>.py::<test name> of an existing file'
    scope = ast.parse(file.read_text()).body
    for name in names:
        found = [n for n in scope if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                    ast.ClassDef)) and n.name == name]
        if not found:
            return f'{ref}: {path} defines no {name!r}'
        scope = found[0].body if isinstance(found[0], ast.ClassDef) else []
    if not names[-1].startswith('test'):
        return f'{ref}: {names[-1]!r} is not a test pytest collects'
    return None


def check_doc(link: str) -> str | None:
    """None if ``file.md#anchor`` (relative to docs/) exists with that heading anchor."""
    target, _, anchor = link.partition('#')
    file = (INDEX.parent / target).resolve()
    if not file.is_file() or ROOT not in file.parents:
        return f'{link}: no such file in the repository'
    if not anchor:
        return f'{link}: needs a #section anchor'
    if anchor not in heading_anchors(file.read_text()):
        return f'{link}: {target} has no section #{anchor}'
    return None


ROWS = parse_index(INDEX.read_text())


def test_every_equation_table_and_figure_has_one_row():
    refs = [r['Ref'] for r in ROWS]
    missing = [r for r in REQUIRED if r not in refs]
    repeated = sorted({r for r in refs if refs.count(r) > 1})
    assert not missing and not repeated, f'missing {missing}, repeated {repeated}'


@pytest.mark.parametrize('row', ROWS, ids=[r['Ref'] for r in ROWS])
def test_named_functions_tests_and_sections_exist(row):
    functions, tests, docs = (code_items(row['Function']), code_items(row['Test']),
                              doc_links(row['Doc']))
    assert functions and tests and docs, f'{row["Ref"]}: every column must name something'
    problems = ([check_function(f) for f in functions] + [check_test_ref(t) for t in tests]
                + [check_doc(d) for d in docs])
    assert [p for p in problems if p] == []


def test_the_checks_catch_wrong_entries():
    # the checker must fail on what a stale index would contain
    assert check_function('lct_ff.core.quaternion.attitude_matrix') is None
    assert check_function('lct_ff.core.mounting.MountingResult.R_gyro_from_fsm') is None
    assert 'no attribute' in check_function('lct_ff.core.quaternion.no_such_function')
    assert 'no attribute' in check_function('lct_ff.core.mounting.MountingResult.R')
    assert 'no importable module' in check_function('lct_ff_missing.module.f')
    assert check_test_ref('test/test_fsm.py::test_round_trip_property') is None
    assert 'defines no' in check_test_ref('test/test_fsm.py::test_that_does_not_exist')
    assert 'existing file' in check_test_ref('test/test_missing.py::test_x')
    assert check_doc('reproduction-notes.md#eq-23-the-reflection') is None
    assert 'no section' in check_doc('reproduction-notes.md#no-such-section')
    assert 'no such file' in check_doc('missing.md#x')
    assert 'no such file' in check_doc('../../outside.md#x')
    anchors = heading_anchors('# A b\n## 2. Mounting (Eq 24-26, `R`)\n```\n# not\n```\n# A b\n')
    assert anchors == {'a-b', '2-mounting-eq-24-26-r', 'a-b-1'}
    with pytest.raises(AssertionError, match='header'):
        parse_index('| Eq | What |\n|---|---|\n')


# ------------------------------------------------------------------ the repository stands alone
#: what a citation of a path outside the repository looks like (built so this file has none)
OUTSIDE = [re.escape('paper' + '-notes'), re.escape('..' + '/shared'), re.escape('/wo' + 'rk/')]
TEXT_SUFFIXES = {'.py', '.md', '.txt', '.yaml', '.yml', '.sh', '.cfg', '.ini', '.toml', '.xml',
                 '.json', '.msg', '.launch', ''}


def tracked_text_files() -> list[Path]:
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=ROOT, capture_output=True,
                             check=True, timeout=60).stdout.decode().split('\0')
        files = [ROOT / f for f in out if f]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in ROOT.rglob('*') if '.venv' not in p.parts and '.git' not in p.parts]
    return [f for f in files if f.is_file() and f.suffix in TEXT_SUFFIXES]


def test_no_file_cites_a_path_outside_the_repository():
    pattern = re.compile('|'.join(OUTSIDE))
    hits = []
    for f in tracked_text_files():
        try:
            text = f.read_text()
        except UnicodeDecodeError:
            continue                                        # binary data, e.g. a recorded bag
        hits += [f'{f.relative_to(ROOT)}:{n}: {line.strip()}'
                 for n, line in enumerate(text.splitlines(), 1) if pattern.search(line)]
    assert hits == []
