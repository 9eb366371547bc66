"""``lct-ff acquire``: JSON contract, figure, seeded output, bad arguments."""
import json

import pytest

import lct_ff.cli
from lct_ff.cli import main


@pytest.fixture(autouse=True)
def _only_this_command(monkeypatch):
    """Exercise main() with just this sub-command (other modules may be mid-edit)."""
    mods = ['lct_ff.cli.acquire', 'lct_ff.cli.fsm']
    assert set(mods) <= set(lct_ff.cli.COMMAND_MODULES)   # registered
    monkeypatch.setattr(lct_ff.cli, 'COMMAND_MODULES', mods)


def test_acquire_writes_the_json_contract_and_a_png(tmp_path, capsys):
    out = tmp_path / 'acq.json'
    png = tmp_path / 'fig1.png'
    rc = main(['acquire', '--json', str(out), '--trials', '8', '--fou-deg', '0.1',
               '--pattern', 'spiral', '--plot', str(png), '--quiet'])
    assert rc == 0
    doc = json.loads(out.read_text())
    for key in ('compensated', 'uncompensated'):
        assert {'p_acquire', 'mean_time_s', 'time_in_fov'} <= set(doc[key])
        assert doc[key]['n_trials'] == 8
    assert doc['config']['fou_half_angle_deg'] == 0.1
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    table = capsys.readouterr().out
    assert '| ±0.1 | spiral |' in table and 'figure:' in table


def test_acquire_is_seeded(tmp_path):
    a, b = tmp_path / 'a.json', tmp_path / 'b.json'
    args = ['acquire', '--trials', '6', '--fou-deg', '0.1', '--pattern', 'grid', '--quiet',
            '--rate-hz', '100']
    assert main(args + ['--json', str(a)]) == 0
    assert main(args + ['--json', str(b)]) == 0
    assert json.loads(a.read_text()) == json.loads(b.read_text())


def test_bad_arguments(tmp_path, capsys):
    assert main(['acquire', '--json', str(tmp_path / 'x.json'), '--trials', '0']) == 2
    assert 'trials' in capsys.readouterr().err
    assert main(['acquire', '--json', str(tmp_path / 'x.json'), '--fou-deg', '-1',
                 '--quiet']) == 2
    with pytest.raises(SystemExit):
        main(['acquire', '--json', str(tmp_path / 'x.json'), '--pattern', 'zigzag'])
