"""``lct-ff simulate --methods``: the paper run's estimators; the MEKF family on request only."""
import json

import pytest
import yaml

from lct_ff.cli import main

SHORT = {'scenario': {'duration_s': 20.0, 'seed': 5,
                      'windows_s': {'full': [0.0, 20.0]}}}


@pytest.fixture
def short(tmp_path):
    p = tmp_path / 'sc.yaml'
    p.write_text(yaml.safe_dump(SHORT))
    return p


def _methods(tmp_path, short, *extra):
    out = tmp_path / 'out.json'
    assert main(['simulate', '--scenario-file', str(short), '--no-progress', '--json',
                 str(out), *extra]) == 0
    res = json.loads(out.read_text())
    return list(res['methods']), res['timing_s']


def test_default_is_the_two_estimators_of_table2(tmp_path, short):
    names, timing = _methods(tmp_path, short)
    assert names == ['linear', 'quaternion']
    assert not {'mekf', 'mekf_rate', 'mekf_harmonic'} & set(timing)     # none of them ran


@pytest.mark.parametrize('args,expected', [
    (['--methods', 'quaternion', 'mekf'], ['quaternion', 'mekf']),
    (['--methods', 'linear,mekf_rate'], ['linear', 'mekf_rate']),
    (['--methods', 'all'], ['linear', 'quaternion', 'mekf', 'mekf_rate', 'mekf_harmonic']),
])
def test_methods_on_request(tmp_path, short, args, expected):
    names, timing = _methods(tmp_path, short, *args)
    assert names == expected
    assert {m for m in expected if m.startswith('mekf')} <= set(timing)


def test_the_same_numbers_with_or_without_the_mekfs(tmp_path, short):
    out = {}
    for tag, extra in (('two', []), ('all', ['--methods', 'all'])):
        p = tmp_path / f'{tag}.json'
        assert main(['simulate', '--scenario-file', str(short), '--no-progress', '--json',
                     str(p), *extra]) == 0
        out[tag] = json.loads(p.read_text())['methods']
    for m in ('linear', 'quaternion'):
        assert out['two'][m] == out['all'][m]


@pytest.mark.parametrize('args,match', [
    (['--methods', 'kalman'], "unknown method(s) ['kalman'] for paper"),
    (['--methods', 'linear,'], None),
    (['--scenario', 'case1', '--methods', 'mekf_typo'], "unknown method(s) ['mekf_typo'] for "
                                                         'case1'),
])
def test_unknown_methods_exit_2_naming_them(tmp_path, short, capsys, args, match):
    rc = main(['simulate', '--no-progress', *args] + ([] if '--scenario' in args else
                                                      ['--scenario-file', str(short)]))
    if match is None:                  # a trailing comma is just a separator
        assert rc == 0
        return
    assert rc == 2
    err = capsys.readouterr().err
    assert 'lct-ff simulate: error:' in err and match in err, err
