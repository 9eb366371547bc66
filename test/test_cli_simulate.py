"""``lct-ff simulate``: JSON schema, scenario-file overrides, figure, bad files -> exit 2."""
import json

import pytest
import yaml

from lct_ff.cli import main
from lct_ff.cli.simulate import PAPER_YAML, SCENARIOS, load_scenario_file
from lct_ff.sim.paper import SCENARIO_KEYS

SHORT = {'duration_s': 20.0, 'seed': 5, 'amplitude_rad_s': 0.15,
         'windows_s': {'full': [0.0, 20.0], 'dynamic': [0.0, 8.0], 'tracking': [8.0, 20.0]}}


def _write(tmp_path, doc, name='sc.yaml'):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


def test_json_schema_and_overrides(tmp_path, capsys):
    f = _write(tmp_path, {'scenario': SHORT})
    out = tmp_path / 'res.json'
    png = tmp_path / 'fig.png'
    rc = main(['simulate', '--scenario', 'paper', '--scenario-file', str(f), '--json', str(out),
               '--plot', str(png), '--no-progress'])
    assert rc == 0
    text = capsys.readouterr().out
    assert 'Linear extrapolation' in text and 'Quaternion propagation' in text
    assert 'ratio' in text and 'Full (1000 s)' not in text    # file sets windows: 800 reading
    res = json.loads(out.read_text())
    assert set(res) >= {'methods', 'scenario', 'timing_s'}
    for m in ('linear', 'quaternion'):
        for metric in ('rmse_eps_deg', 'rmse_alpha_deg'):
            cells = res['methods'][m][metric]
            assert set(cells) == {'full', 'dynamic', 'tracking'}
            assert all(isinstance(v, float) and v > 0 for v in cells.values())
    # the linear extrapolation error decays with the motion; the gyro's does not
    lin = res['methods']['linear']['rmse_eps_deg']
    assert lin['dynamic'] > lin['tracking']
    sc = res['scenario']
    assert sc['seed'] == 5 and sc['amplitude_rad_s'] == 0.15 and sc['duration_s'] == 20.0
    assert sc['windows_s']['tracking'] == [8.0, 20.0]
    assert set(res['timing_s']) >= {'gyro', 'estimators', 'metrics', 'total'}
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_seed_option_overrides_the_file(tmp_path):
    f = _write(tmp_path, {'scenario': SHORT})
    outs = []
    for seed in ('1', '2'):
        out = tmp_path / f'{seed}.json'
        assert main(['simulate', '--scenario-file', str(f), '--seed', seed, '--json', str(out),
                     '--no-progress']) == 0
        outs.append(json.loads(out.read_text()))
    assert [o['scenario']['seed'] for o in outs] == [1, 2]
    q = [o['methods']['quaternion']['rmse_eps_deg']['full'] for o in outs]
    assert q[0] != q[1]


def test_shipped_paper_yaml_lists_every_key():
    values = load_scenario_file(PAPER_YAML)
    assert set(values) == set(SCENARIO_KEYS)
    assert values['phase_rad'] == [0.0, 5.0, -5.0] and values['duration_s'] == 800.0


@pytest.mark.parametrize('doc,match', [
    ({'scenario': {'amplitud_rad_s': 0.1}}, 'amplitud_rad_s'),
    ({'scenario': {'phase_rad': [0.0, 5.0]}}, 'phase_rad'),
    ({'scenario': {'phase_rad': 5.0}}, 'phase_rad'),
    ({'scenario': {'duration_s': -10.0}}, 'duration_s'),
    ({'scenario': {'duration_s': 'long'}}, 'duration_s'),
    ({'scenario': {'windows_s': {'full': [0.0, 10.0, 20.0]}}}, 'windows_s.full'),
    ({'scenario': {'windows_s': {'dynamic': [300.0, 200.0]}}}, "'dynamic'"),
    ({'scenario': {'seed': 1.5}}, 'seed'),
    ({'scenario': {'gyro': {'full_scale_dps': 300}}}, 'full_scale_dps'),
    ({'scenarios': {}}, 'scenario'),
    ({'scenario': {}, 'extra': 1}, 'extra'),
    ([1, 2, 3], 'scenario'),
])
def test_bad_scenario_files_exit_2_naming_the_key(tmp_path, capsys, doc, match):
    f = _write(tmp_path, doc)
    rc = main(['simulate', '--scenario', 'paper', '--scenario-file', str(f), '--no-progress'])
    assert rc == 2
    err = capsys.readouterr().err
    assert 'lct-ff simulate: error:' in err
    assert match.strip("'") in err, err


def test_missing_or_invalid_files_and_unknown_scenario(tmp_path, capsys):
    assert main(['simulate', '--scenario-file', str(tmp_path / 'nope.yaml')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text('scenario: [unclosed\n')
    assert main(['simulate', '--scenario-file', str(bad)]) == 2
    assert 'not valid YAML' in capsys.readouterr().err
    assert main(['simulate', '--scenario', 'nonsense']) == 2
    assert 'unknown scenario' in capsys.readouterr().err
    assert 'paper' in SCENARIOS
