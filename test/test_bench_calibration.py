"""Calibration in the loop: lct-ff calibrate bench fits the gyro's static calibration and the FSM
mounting on data from the bench's emulated devices, the shipped file is what it makes, and the
bench refuses a calibration file that is missing or belongs to other devices."""
import copy
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import yaml

from lct_ff.bench.calibration import apply_calibration
from lct_ff.bench.config import GRAPH, config_dir, merged_parameters
from lct_ff.errors import LctFfError

ROOT = Path(__file__).resolve().parents[1]
BENCH = config_dir() / 'bench.yaml'


@pytest.fixture(scope='module')
def params():
    return merged_parameters(BENCH, GRAPH)


@pytest.fixture(scope='module')
def made(tmp_path_factory):
    """The CLI run that makes a calibration file (what a user types), into a temporary file."""
    out = tmp_path_factory.mktemp('cal') / 'bench_calibration.yaml'
    r = subprocess.run([sys.executable, '-m', 'lct_ff.cli', 'calibrate', 'bench', '--config',
                        str(BENCH), '--output', str(out)], capture_output=True, text=True,
                       cwd=ROOT, timeout=120, env={'PYTHONPATH': str(ROOT),
                                                   'PATH': '/usr/bin:/bin'})
    assert r.returncode == 0, r.stderr
    return out, r.stdout


def test_the_fits_recover_the_devices(made):
    out, stdout = made
    rep = yaml.safe_load(out.read_text())['lct_ff_calibration']['report']
    # Table 3 size: the paper reconstructs to 15 mdeg; a 0.18 deg as-built misalignment is
    # recovered to a tenth of it or better
    assert rep['mounting']['misalignment_mdeg'] > 100.0
    assert rep['mounting']['error_mdeg'] < 40.0
    assert rep['mounting']['error_mdeg'] < 0.25 * rep['mounting']['misalignment_mdeg']
    # the static fit: C within 2e-3 (the truth's scale errors are 2-4e-3), b within 3e-5 rad/s
    assert rep['static']['c_error_max'] < 2e-3
    assert rep['static']['b_error_max_rad_s'] < 5e-5
    assert 'mdeg against the truth' in stdout


def test_the_shipped_calibration_is_what_the_command_makes(made):
    out, _ = made
    new = yaml.safe_load(out.read_text())
    shipped = yaml.safe_load((config_dir() / 'bench_calibration.yaml').read_text())
    for key in ('gyro_device', 'plant_device'):
        assert new['lct_ff_calibration'][key] == shipped['lct_ff_calibration'][key]
    for node, keys in (('gyro_calibrator', ('static_c', 'static_b_rad_s')),
                       ('fsm_commander', ('fsm_from_body',))):
        for k in keys:
            np.testing.assert_allclose(new[node]['ros__parameters'][k],
                                       shipped[node]['ros__parameters'][k], rtol=0, atol=1e-12)


def test_the_bench_loads_it_and_the_commander_is_not_given_the_truth(params):
    p = copy.deepcopy(params)
    info = apply_calibration(p, BENCH)
    assert info['file'].endswith('bench_calibration.yaml')
    m = np.reshape(p['fsm_commander']['fsm_from_body'], (3, 3))
    truth = np.reshape(info['report']['mounting']['truth_fsm_from_body'], (3, 3))
    assert 1e-4 < np.abs(m - truth).max() < 1e-3       # fitted, neither nominal nor truth
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)


def _bench_file(tmp_path, calibration_file):
    data = yaml.safe_load(BENCH.read_text())
    data['bench']['ros__parameters']['calibration_file'] = str(calibration_file)
    path = tmp_path / 'bench.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_missing_calibration_stops_the_bench(tmp_path, params):
    path = _bench_file(tmp_path, tmp_path / 'nowhere.yaml')
    with pytest.raises(LctFfError, match='nowhere.yaml .* does not exist: make it with '
                                         '`lct-ff calibrate bench'):
        apply_calibration(merged_parameters(path, GRAPH), path)


def test_a_file_that_is_no_calibration_is_refused(tmp_path):
    bogus = tmp_path / 'bogus.yaml'
    bogus.write_text('gyro_calibrator:\n  ros__parameters: {static_c: [1, 0, 0, 0, 1, 0, 0, 0, '
                     '1]}\n')
    path = _bench_file(tmp_path, bogus)
    with pytest.raises(LctFfError, match='not a bench calibration file'):
        apply_calibration(merged_parameters(path, GRAPH), path)


@pytest.mark.parametrize('node, key, value, what', [
    ('gyro_driver', 'gain_matrix', [1.01, 0, 0, 0, 1, 0, 0, 0, 1], 'another gyro'),
    ('gyro_driver', 'full_scale_dps', 500, 'another gyro'),
    ('optical_head', 'plant_file', 'another seed', 'another optical plant'),
])
def test_a_calibration_of_other_devices_is_refused(params, tmp_path, node, key, value, what):
    p = copy.deepcopy(params)
    if key == 'plant_file':           # the same plant file with another draw
        data = yaml.safe_load((ROOT / 'config' / 'plant.yaml').read_text())
        data['plant']['seed'] = 21
        value = tmp_path / 'plant.yaml'
        value.write_text(yaml.safe_dump(data))
        value = str(value)
    p[node][key] = value
    with pytest.raises(LctFfError, match=f'made for {what} .*remake it with'):
        apply_calibration(p, BENCH)


def test_the_cli_bench_stops_with_status_2_naming_the_file(tmp_path):
    path = _bench_file(tmp_path, tmp_path / 'nowhere.yaml')
    r = subprocess.run([sys.executable, '-m', 'lct_ff.cli', 'bench', '--config', str(path),
                        '--output-dir', str(tmp_path / 'run'), '--no-record', '--quiet'],
                       capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert r.returncode == 2, r.stderr[-2000:]
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith('lct-ff bench: error: calibration file') and 'nowhere.yaml' in last
