"""Mutations of the commander's side are caught by the as-built plant (offline twin of the bench).

Each mutation changes one thing the commander believes (a sign in its mounting, x and y swapped,
the telescope magnification, the DAC's linear coefficient, the mounting matrix transposed); the
optical head's plant does not follow, so the pointing residual of the default bench scenario
must get at least 1.5 times worse. A plant that shared the commander's parameters would forgive
the magnification and DAC mutations (the previous optical head scored 367.9 µrad for a 5.5
magnification against 367.4 for the right one).
"""
import numpy as np
import pytest
import yaml

from lct_ff.bench.config import config_dir
from lct_ff.bench.twin import bench_parameters, offline_twin
from lct_ff.errors import LctFfError

DURATION_S = 30.0
LATENCY_S = 0.002


def _calibrated_mounting() -> np.ndarray:
    cal = yaml.safe_load((config_dir() / 'bench_calibration.yaml').read_text())
    return np.array(cal['fsm_commander']['ros__parameters']['fsm_from_body']).reshape(3, 3)


def _flip_x(m):
    return np.diag([-1.0, 1.0, -1.0]) @ m           # det stays +1: x error sign flipped


def _swap_xy(m):
    return np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]) @ m


def _fsm(values):
    return {'fsm_commander': values}


def _dac_x110():
    fsm = yaml.safe_load((config_dir() / 'fsm.yaml').read_text())['fsm_commander'][
        'ros__parameters']
    out = {}
    for k in ('dac_coeffs_x', 'dac_coeffs_y'):
        c = list(fsm[k])
        c[1] *= 1.10
        out[k] = c
    return out


def _mounting(fn):
    """A mutation of the calibrated mounting (applied after the calibration file)."""
    return lambda: {'fsm_from_body': fn(_calibrated_mounting()).ravel().tolist()}


MUTATIONS = {
    'sign flipped (x of the mounting)': _mounting(_flip_x),
    'x/y swapped': _mounting(_swap_xy),
    'magnification x 1.10': lambda: {'magnification': 5.5},
    'DAC linear coefficient x 1.10': _dac_x110,
    'mounting rotation transposed': _mounting(lambda m: m.T),
}


@pytest.fixture(scope='module')
def estimate():
    """The offline estimate of the default bench: the mutations change only the commander."""
    from lct_ff.sim.offline import offline_pipeline
    return offline_pipeline(bench_parameters(), [0.0, DURATION_S])


def _twin(fsm_overrides: dict | None, estimate) -> dict:
    params = bench_parameters()
    if fsm_overrides:
        params['fsm_commander'].update(fsm_overrides)   # after the calibration file
    return offline_twin(params, DURATION_S, LATENCY_S, estimate=estimate)


@pytest.fixture(scope='module')
def baseline(estimate):
    return _twin(None, estimate)


def test_baseline_is_the_paper_like_headline(baseline):
    # the default bench with its calibration: residual RMS of a few hundred µrad (the
    # estimate's error dominates), in FOV roughly as often as the paper's 63 %
    assert 200.0 < baseline['residual_rms_urad'] < 600.0
    assert 0.3 < baseline['in_fov_fraction'] < 0.9


@pytest.mark.parametrize('name', list(MUTATIONS))
def test_each_mutation_is_caught(baseline, estimate, name):
    got = _twin(MUTATIONS[name](), estimate)
    ratio = got['residual_rms_urad'] / baseline['residual_rms_urad']
    assert ratio >= 1.5, f'{name}: residual {got["residual_rms_urad"]} µrad, only {ratio:.2f}x'
    assert got['in_fov_fraction'] < baseline['in_fov_fraction']


def test_a_mutated_mounting_that_is_no_rotation_is_refused():
    # mirrored instead of rotated (det -1): refused by the commander's validation
    from lct_ff.bench.pointing import head_configs
    params = bench_parameters()
    params['fsm_commander']['fsm_from_body'] = (
        np.diag([-1.0, 1.0, 1.0]) @ _calibrated_mounting()).ravel().tolist()
    with pytest.raises(LctFfError, match='fsm_from_body must be a proper rotation'):
        head_configs(params)
