"""``lct-ff report``: the quick run writes every section, and every figure README.md cites is a
key of the generated file (the citation syntax ``<!--result:KEY-->VALUE``, docs/testing.md)."""
from __future__ import annotations

from pathlib import Path
import re

import pytest
from ros_helpers import run_cli

from lct_ff.cli.report import (
    SECTIONS,
    check_citations,
    citations,
    merge_sections,
    result_keys,
)

ROOT = Path(__file__).resolve().parents[1]

RESULTS = """\
| key | value |
|---|---|
| `table2.quaternion.full.eps_deg` | 0.0262 |
| `bench.in_fov_ff_on` | 0.633 |
"""


def test_citations_are_found_and_checked():
    text = ('RMSE <!--result:table2.quaternion.full.eps_deg-->0.0262 deg | in FOV '
            '<!--result:bench.in_fov_ff_on-->0.612, lost <!--result:bench.lost-->0')
    assert citations(text) == [('table2.quaternion.full.eps_deg', '0.0262'),
                               ('bench.in_fov_ff_on', '0.612'), ('bench.lost', '0')]
    assert result_keys(RESULTS) == {'table2.quaternion.full.eps_deg': '0.0262',
                                    'bench.in_fov_ff_on': '0.633'}
    assert check_citations(text, RESULTS) == ['bench.lost: cited, not in the results file']
    assert check_citations(text, RESULTS, values=True) == [
        "bench.in_fov_ff_on: cited as '0.612', the results file gives '0.633'",
        'bench.lost: cited, not in the results file']
    assert check_citations('no citations here', RESULTS) == []


def _file(header: str, sections: dict[str, str]) -> str:
    return header + '\n\n' + ''.join(
        f'## {SECTIONS[k].title}\n\n{body}\n\n| `{k}.x` | {body} |\n\n'
        for k, body in sections.items())


def test_only_replaces_its_sections_and_keeps_the_rest():
    """``--only`` re-runs some sections: the others stay as the earlier file had them, in the
    registry's order, and the header says which were kept."""
    keys = list(SECTIONS)
    old = _file('# Results old', {keys[0]: '1', keys[1]: '2', keys[2]: '3'})
    new = _file('# Results new', {keys[1]: '20'})
    merged = merge_sections(old, new)
    assert merged.startswith('# Results new')
    assert result_keys(merged) == {f'{keys[0]}.x': '1', f'{keys[1]}.x': '20',
                                   f'{keys[2]}.x': '3'}
    titles = re.findall(r'^## (.*)$', merged, re.M)
    assert titles == [SECTIONS[k].title for k in keys[:3]]
    assert ('kept from the earlier file (the last line of each says when it ran): '
            f'{keys[0]}, {keys[2]}') in merged


def test_check_exits_1_naming_the_missing_key(tmp_path):
    readme = tmp_path / 'README.md'
    readme.write_text('x <!--result:bench.nothing-->1\n')
    results = tmp_path / 'results.md'
    results.write_text(RESULTS)
    r = run_cli('report', '--check', str(readme), '--output', str(results))
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'bench.nothing: cited, not in the results file' in r.stdout
    r = run_cli('report', '--check', str(readme), '--output', str(tmp_path / 'none.md'))
    assert r.returncode == 2 and 'run lct-ff report first' in r.stderr
    r = run_cli('report', '--only', 'tables', '--output', str(results))
    assert r.returncode == 2 and "unknown section 'tables'" in r.stderr


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_quick_report_holds_every_figure_the_readme_cites(tmp_path):
    out = tmp_path / 'docs' / 'results.md'
    r = run_cli('report', '--quick', '--output', str(out), '--quiet', timeout=1400)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    text = out.read_text()
    # the header says where and when it was made
    for field in ('| date |', '| git describe |', '| machine |', '| load average (1, 5, 15 min)',
                  '| mode | quick'):
        assert field in text, field
    keys = result_keys(text)
    for name in SECTIONS:
        assert f'## {SECTIONS[name].title}' in text
        assert any(k.startswith(f'{name}.') for k in keys), name
    # each section says when it ran, from which tree, on what load (kept when merged)
    stamps = re.findall(r'^_\d+ s; run \d{4}-\d\d-\d\d \d\d:\d\d UTC from \S+, load average '
                        r'[\d.]+ [\d.]+ [\d.]+ at its start_$', text, re.M)
    assert len(stamps) == len(SECTIONS), stamps
    # the figures it links exist
    for link in re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text):
        assert (out.parent / link).is_file(), link
    # every figure the README cites is a key of the generated file
    assert check_citations((ROOT / 'README.md').read_text(), text) == []
