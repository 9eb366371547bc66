"""``lct-ff fsm``: fit-dac from a measured table, the YAML it writes, and command."""
import json
import math

import numpy as np
import pytest
import yaml

import lct_ff.cli
from lct_ff.cli import main
from lct_ff.cli.fsm import load_params
from lct_ff.core.fsm import FsmChainConfig

TRUE_X = [32000.0, 340000.0, 15000.0, -900000.0]
TRUE_Y = [33000.0, -330000.0, 0.0, 800000.0]


@pytest.fixture(autouse=True)
def _only_this_command(monkeypatch):
    """Exercise main() with just this sub-command (other modules may be mid-edit)."""
    mods = ['lct_ff.cli.acquire', 'lct_ff.cli.fsm']
    assert set(mods) <= set(lct_ff.cli.COMMAND_MODULES)   # registered
    monkeypatch.setattr(lct_ff.cli, 'COMMAND_MODULES', mods)


def _write_table(path, deg=False, noise=0.0):
    rng = np.random.default_rng(0)
    th = np.linspace(-math.radians(5.0), math.radians(5.0), 21)
    rows = ['# bench table', f'axis,{"theta_mech_deg" if deg else "theta_mech_rad"},dac']
    for axis, c in (('x', TRUE_X), ('y', TRUE_Y)):
        code = np.polynomial.polynomial.polyval(th, c) + rng.normal(0, noise, th.size)
        for a, d in zip(th, code):
            rows.append(f'{axis},{float(math.degrees(a) if deg else a)!r},{float(d)!r}')
    path.write_text('\n'.join(rows) + '\n')


@pytest.mark.parametrize('deg', [False, True])
def test_fit_dac_writes_a_loadable_parameter_file(tmp_path, capsys, deg):
    table = tmp_path / 't.csv'
    _write_table(table, deg=deg)
    out = tmp_path / 'fsm.yaml'
    assert main(['fsm', 'fit-dac', '--input', str(table), '--output', str(out),
                 '--base', 'config/fsm.yaml']) == 0
    params = load_params(out)
    # noise-free table: the least-squares cubic is the generating cubic to rounding, compared
    # as codes over the range (a zero coefficient comes back as ~1e-9, not 0)
    th = np.linspace(-math.radians(5.0), math.radians(5.0), 101)
    pv = np.polynomial.polynomial.polyval
    for key, true in (('dac_coeffs_x', TRUE_X), ('dac_coeffs_y', TRUE_Y)):
        assert np.abs(pv(th, params[key]) - pv(th, true)).max() < 1e-6
    assert params['pattern'] == 'none' and params['magnification'] == 5.0   # base file kept
    cfg = FsmChainConfig.from_params(params)
    assert cfg.dac_coeffs_x == tuple(params['dac_coeffs_x'])
    report = json.loads(capsys.readouterr().out)
    assert report['x']['rms_residual'] < 1e-6


def test_fit_dac_rejects_bad_tables(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('axis,angle,dac\nx,0.0,1\n')
    assert main(['fsm', 'fit-dac', '--input', str(bad), '--output',
                 str(tmp_path / 'o.yaml')]) == 2
    assert 'header' in capsys.readouterr().err
    bad.write_text('axis,theta_mech_rad,dac\nz,0.0,1\n')
    assert main(['fsm', 'fit-dac', '--input', str(bad), '--output',
                 str(tmp_path / 'o.yaml')]) == 2
    assert 'axis must be x or y' in capsys.readouterr().err
    # a non-monotonic fit is refused by the config validation
    th = np.linspace(-0.087, 0.087, 11)
    rows = ['axis,theta_mech_rad,dac'] + [f'{a},{float(t)!r},{float(1e7 * t * t)!r}' for a in 'xy'
                                           for t in th]
    bad.write_text('\n'.join(rows))
    assert main(['fsm', 'fit-dac', '--input', str(bad), '--output',
                 str(tmp_path / 'o.yaml')]) == 2
    assert 'monotonic' in capsys.readouterr().err


def test_fsm_command_prints_the_chain(capsys):
    assert main(['fsm', 'command', '--error-deg', '0', '0', '0.05',
                 '--config', 'config/fsm.yaml']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['theta_error_fsm_deg'][0] == pytest.approx(0.05, abs=1e-12)
    assert doc['theta_optical_deg'][0] == pytest.approx(-0.05, abs=1e-9)
    assert doc['limits'] == []


def test_shipped_yaml_is_the_default_config():
    params = yaml.safe_load(open('config/fsm.yaml'))['fsm_commander']['ros__parameters']
    assert FsmChainConfig.from_params(params) == FsmChainConfig()
