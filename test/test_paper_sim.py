"""Section IV.A experiment: Table 2 bounds, fused pipeline == reference pipeline, settings."""
import dataclasses

import numpy as np
import pytest

from lct_ff.core.metrics import evaluate
from lct_ff.core.propagation import linear_extrapolation_batch, quaternion_propagation_batch
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import GyroSensor
from lct_ff.sim.paper import PAPER_TABLE2, PaperScenario, format_table2, run_paper
from lct_ff.sim.truth import truth_from_motion

#: the brief's bounds on |measured / paper - 1| (noise-seed spread of quaternion propagation
#: is 1-2 %, see docs/paper-reproduction.md)
BOUND = {'linear': 0.03, 'quaternion': 0.06}


@pytest.fixture(scope='module')
def paper_result():
    # one 1000 s run holds the 800 s run exactly (same seed, noise drawn in time order), so
    # it gives the Dynamic, Tracking, Full = [0, 800) s and the 1000 s reading at once
    sc = PaperScenario()
    sc = dataclasses.replace(sc, duration_s=1000.0,
                             windows_s={**sc.windows_s, 'full_1000s': (0.0, 1000.0)})
    # the two estimators of Table 2 only: the three MEKFs (per-sample Python, 94 % of the run's
    # time) are not read here and are tested on their own (test_mekf.py, test_cli_simulate)
    return run_paper(sc, methods=('linear', 'quaternion'))


@pytest.mark.slow
@pytest.mark.parametrize('method', ['linear', 'quaternion'])
@pytest.mark.parametrize('metric', ['rmse_eps_deg', 'rmse_alpha_deg'])
@pytest.mark.parametrize('window,paper_window', [('dynamic', 'dynamic'),
                                                 ('tracking', 'tracking'),
                                                 ('full_1000s', 'full')])
def test_table2_cells_within_bounds(paper_result, method, metric, window, paper_window):
    measured = paper_result['methods'][method][metric][window]
    paper = PAPER_TABLE2[method][metric][paper_window]
    assert abs(measured / paper - 1.0) < BOUND[method], (measured, paper)


@pytest.mark.slow
def test_full_column_is_only_consistent_with_the_1000s_reading(paper_result):
    lin = paper_result['methods']['linear']['rmse_eps_deg']
    # the 800 s reading is ~12 % above the printed value, the 1000 s reading matches and
    # equals √0.4 × Dynamic (the tracking part adds almost nothing)
    assert lin['full'] / PAPER_TABLE2['linear']['rmse_eps_deg']['full'] > 1.10
    assert lin['full_1000s'] == pytest.approx(np.sqrt(0.4) * lin['dynamic'], rel=2e-3)
    assert paper_result['truth_max_norm_error'] < 1e-14
    text = format_table2(paper_result)
    assert 'Full (1000 s)' in text and 'ratio' in text


@pytest.mark.parametrize('r', [(0.0, 0.0, 1.0), (1.0, 2.0, -0.5)])
def test_fused_pipeline_equals_the_reference_pipeline(r):
    # the same experiment through the public building blocks (stepwise truth, batch gyro,
    # batch estimators, chunked metrics); only truth rounding (~1e-14 rad) differs
    sc = PaperScenario(duration_s=30.0, seed=7,
                       windows_s={'full': (0.0, 30.0), 'a': (0.0, 12.3456), 'b': (12.3456, 30.0)})
    fast = run_paper(sc, r=r, methods=('linear', 'quaternion'))
    tr = truth_from_motion(sc.motion, sc.duration_s, sc.dt_truth_s)
    t_g, w_g = GyroSensor(sc.gyro, np.random.default_rng(sc.seed)).step(
        tr.t_s, tr.omega_body_rad_s)
    t_a = np.arange(30.0)
    q_a = tr.sample(t_a)
    est = {'linear': linear_extrapolation_batch(t_a, q_a, t_g),
           'quaternion': quaternion_propagation_batch(t_a, q_a, t_g, w_g)}
    for m, q in est.items():
        ref = evaluate(tr.t_s, tr.q, t_g, q, sc.windows_s, r=r)
        for k, w in ref.items():
            got = fast['methods'][m]['windows'][k]
            assert got['n'] == w.n
            np.testing.assert_allclose(got['rmse_eps_deg'], np.degrees(w.rmse_eps_rad),
                                       rtol=1e-8)
            assert got['rmse_alpha_deg'] == pytest.approx(np.degrees(w.rmse_alpha_rad),
                                                          rel=1e-8)


def test_same_seed_same_result_other_seed_other_noise():
    sc = PaperScenario(duration_s=20.0, windows_s={'full': (0.0, 20.0)})
    q = ('quaternion',)           # the estimator read here (the MEKFs: test_scenario_overrides)
    a = run_paper(sc, methods=q)['methods']['quaternion']['rmse_eps_deg']['full']
    b = run_paper(sc, methods=q)['methods']['quaternion']['rmse_eps_deg']['full']
    c = run_paper(dataclasses.replace(sc, seed=2), methods=q)['methods']['quaternion'][
        'rmse_eps_deg']
    assert a == b and c['full'] != a


def test_scenario_overrides_and_series():
    sc = PaperScenario.from_mapping({'amplitude_rad_s': 0.1, 'phase_rad': [0.0, 1.0, 2.0],
                                     'duration_s': 10.0, 'seed': 3})
    assert sc.motion.amplitude_rad_s == 0.1 and sc.motion.phase_rad == (0.0, 1.0, 2.0)
    # windows are clipped to the shorter run
    assert sc.windows_s == {'full': (0.0, 10.0), 'dynamic': (0.0, 10.0)}
    res = run_paper(sc, series=True)           # every method, the MEKFs too
    assert set(res['methods']) == {'linear', 'quaternion', 'mekf', 'mekf_rate', 'mekf_harmonic'}
    assert res['series']['t_s'].shape == (10,)
    assert res['series']['linear']['alpha_deg'].shape == (10,)
    assert res['scenario']['seed'] == 3


@pytest.mark.parametrize('values,match', [
    ({'amplitude': 0.1}, "unknown scenario key.*'amplitude'"),
    ({'phase_rad': [0.0, 1.0]}, 'phase_rad'),
    ({'duration_s': -5.0}, 'duration_s'),
    ({'seed': -1}, 'seed'),
    ({'windows_s': {'full': [0.0, 900.0]}}, "window 'full'"),
    ({'windows_s': {'full': [0.0]}}, 'windows_s.full'),
    ({'gyro': {'noise': 1.0}}, "unknown gyro key.*'noise'"),
    ({'gyro': {'lowpass_hz': -1.0}}, 'lowpass_hz'),
    ({'dt_truth_s': 3e-4}, 'dt_truth_s'),
    ({'adcs_period_s': 0.0033}, 'adcs_period_s'),
])
def test_bad_scenario_values_are_named(values, match):
    with pytest.raises(LctFfError, match=match):
        PaperScenario.from_mapping(values)


def test_threaded_scoring_equals_single_thread():
    sc = PaperScenario(duration_s=60.0, windows_s={'full': (0.0, 60.0), 'a': (10.0, 33.3)})
    # the scoring is the same code for every method's estimate: the two of Table 2
    one = run_paper(sc, workers=1, methods=('linear', 'quaternion'))['methods']
    two = run_paper(sc, workers=3, methods=('linear', 'quaternion'))['methods']
    assert set(one) == {'linear', 'quaternion'}
    for m in one:
        for k in ('full', 'a'):
            # the partial sums are added in another order: agreement to rounding
            assert two[m]['rmse_eps_deg'][k] == pytest.approx(one[m]['rmse_eps_deg'][k],
                                                              rel=1e-12)
            assert two[m]['windows'][k]['n'] == one[m]['windows'][k]['n']
