"""Mutations of the commander's side are caught by the as-built plant (offline twin of the bench).

Each mutation (:func:`lct_ff.bench.twin.commander_mutations`) changes one thing the commander
believes: a sign in its mounting, x and y swapped, the telescope magnification, the DAC's linear
coefficient, the mounting matrix transposed. The optical head's plant does not follow, so the
pointing residual of the default bench scenario must get at least 1.5 times worse. A plant that
shared the commander's parameters would forgive the magnification and DAC mutations (the same
residual for a 5.5 magnification as for the right one). Two plant draws kept aside (seeds 21,
22 of config/plant.yaml, each calibrated on its own) must give the same verdicts.
"""
from pathlib import Path

import numpy as np
import pytest
import yaml

from lct_ff.bench.config import config_dir
from lct_ff.bench.twin import (
    COMMANDER_MUTATIONS,
    bench_parameters,
    commander_mutations,
    offline_twin,
)
from lct_ff.errors import LctFfError

DURATION_S = 30.0
LATENCY_S = 0.002


@pytest.fixture(scope='module')
def estimate():
    """The offline estimate of the default bench: the mutations change only the commander."""
    from lct_ff.sim.offline import offline_pipeline
    return offline_pipeline(bench_parameters(), [0.0, DURATION_S])


def _twin(params, overrides, estimate) -> dict:
    p = {k: dict(v) for k, v in params.items()}
    p['fsm_commander'].update(overrides)          # after the calibration file
    return offline_twin(p, DURATION_S, LATENCY_S, estimate=estimate)


@pytest.fixture(scope='module')
def default():
    return bench_parameters()


@pytest.fixture(scope='module')
def baseline(default, estimate):
    return _twin(default, {}, estimate)


def test_baseline_is_the_paper_like_headline(baseline):
    # the default bench with its calibration: residual RMS of a few hundred µrad (the
    # estimate's error dominates), in FOV roughly as often as the paper's 63 %
    assert 200.0 < baseline['residual_rms_urad'] < 600.0
    assert 0.3 < baseline['in_fov_fraction'] < 0.9


@pytest.mark.parametrize('name', COMMANDER_MUTATIONS)
def test_each_mutation_is_caught(default, baseline, estimate, name):
    got = _twin(default, commander_mutations(default)[name], estimate)
    ratio = got['residual_rms_urad'] / baseline['residual_rms_urad']
    assert ratio >= 1.5, f'{name}: residual {got["residual_rms_urad"]} µrad, only {ratio:.2f}x'
    assert got['in_fov_fraction'] < baseline['in_fov_fraction']


def test_a_mutated_mounting_that_is_no_rotation_is_refused(default):
    # mirrored instead of rotated (det -1): refused by the commander's validation
    from lct_ff.bench.pointing import head_configs
    p = {k: dict(v) for k, v in default.items()}
    m = np.reshape(p['fsm_commander']['fsm_from_body'], (3, 3))
    p['fsm_commander']['fsm_from_body'] = (np.diag([-1.0, 1.0, 1.0]) @ m).ravel().tolist()
    with pytest.raises(LctFfError, match='fsm_from_body must be a proper rotation'):
        head_configs(p)


@pytest.mark.parametrize('seed', [21, 22])
def test_held_out_plant_draws_give_the_same_verdicts(tmp_path, estimate, seed):
    """Another as-built plant, calibrated on its own (lct-ff calibrate bench's steps): the
    calibration recovers its mounting to Table 3 size and the mutations are caught."""
    from lct_ff.bench.calibration import make_calibration, write_calibration
    plant = yaml.safe_load((config_dir() / 'plant.yaml').read_text())
    plant['plant']['seed'] = seed
    (tmp_path / 'plant.yaml').write_text(yaml.safe_dump(plant))
    bench = (config_dir() / 'bench.yaml').read_text().replace(
        'calibration_file: bench_calibration.yaml', f'calibration_file: {tmp_path}/cal.yaml')
    bench += ('optical_head:\n  ros__parameters:\n'
              f'    plant_file: {tmp_path / "plant.yaml"}\n')
    cfg = Path(tmp_path / 'bench.yaml')
    cfg.write_text(bench)
    from lct_ff.bench.config import GRAPH, merged_parameters
    cal = make_calibration(merged_parameters(cfg, GRAPH))
    write_calibration(cal, tmp_path / 'cal.yaml', 'test')
    assert cal.report['mounting']['error_mdeg'] < 40.0
    assert cal.report['mounting']['error_mdeg'] < 0.25 * cal.report['mounting'][
        'misalignment_mdeg']
    params = bench_parameters(cfg)
    # the same gyro, hence the same static calibration and estimate as the default bench
    assert params['gyro_calibrator']['static_c'] == bench_parameters()['gyro_calibrator'][
        'static_c']
    base = _twin(params, {}, estimate)
    assert 200.0 < base['residual_rms_urad'] < 600.0
    for name in ('magnification x 1.10', 'mounting rotation transposed'):
        got = _twin(params, commander_mutations(params)[name], estimate)
        assert got['residual_rms_urad'] >= 1.5 * base['residual_rms_urad'], name
