"""scripts/study.py estimation_bound: its per-axis linear filters against the core filters and the
truth on the Table 4 Case 2 bench (seed 0), and its command line."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def bound():
    spec = importlib.util.spec_from_file_location(
        'estimation_bound', ROOT / 'scripts' / 'studies' / 'estimation_bound.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_random_walk_row_reproduces_mekf_rate(bound):
    """The script's per-axis linear filter with stochastic cloning of the delayed ADCS and
    the core mekf_rate (quaternion MEKF, re-propagation) are the same estimator: equal mean
    error on the bench to 0.5 % (0.01199 deg both, seed 0)."""
    from lct_ff.sim.table4 import Table4Config, run_table4
    lin = bound.run_row('rate random walk', 'case2', 0, bias_known=False, on_time=False)
    core = run_table4(Table4Config(case='case2', seed=0), methods=('mekf_rate',))
    assert lin['mean_deg'] == pytest.approx(core.methods['mekf_rate']['mean_deg'], rel=5e-3)
    assert lin['series_deg'].shape == (116_001, 3)


@pytest.mark.slow
def test_the_ladder_orders_as_the_knowledge(bound):
    """More knowledge of the truth, less error: the true rate leaves only the ADCS noise
    (0.0005 deg per axis, averaged: ~0.0001 deg), the clairvoyant generating model stays far
    under the goal, the stationary band-pass model above it."""
    rows = {r: bound.run_row(r, 'case2', 0, bias_known=False, on_time=False)['mean_deg']
            for r in ('band-pass rate', 'generating model', 'true rate')}
    assert rows['true rate'] < 0.0003
    assert rows['true rate'] < rows['generating model'] < 0.002
    assert bound.GOAL_DEG < rows['band-pass rate'] < 0.0122      # below the random walk


def test_plot_and_command_line_errors(bound, tmp_path):
    """The bar figure from a table, and a case the clairvoyant rows do not model refused."""
    table = {'case': 'case2', 'seeds': [0], 'goal_deg': 0.0098, 'reference': {},
             'rows': [{'row': r, 'bias_known': bk, 'adcs_on_time': ot, 'per_seed_deg': [v],
                       'mean_deg': v} for r, v in (('true rate', 1e-4),
                                                   ('generating model', 7e-4))
                      for bk, ot in bound.VARIANTS]}
    png = tmp_path / 'fig.png'
    bound.plot(table, {}, str(png))
    assert png.stat().st_size > 10_000
    with pytest.raises(SystemExit):
        bound.main(['--case', 'case1', '--rows', 'generating model'])
