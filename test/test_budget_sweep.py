"""Error budget (lct_ff.sim.budget) and the linear/quaternion crossover (lct_ff.sim.sweep)."""
import numpy as np
import pytest

from lct_ff.errors import LctFfError
from lct_ff.sim.budget import SOURCES, format_budget, plot_budget, run_budget
from lct_ff.sim.sweep import format_sweep, plot_sweep, run_sweep
from lct_ff.sim.table4 import Table4Config


@pytest.fixture(scope='module')
def budget():
    # Case 2 shortened to 120 s (two bursts): 16 runs of one estimator
    return run_budget('case2', base=Table4Config(case='case2', duration_s=120.0, seed=0))


def test_budget_squares_add_up_or_name_the_interaction(budget):
    rows = {r['source']: r for r in budget['rows']}
    assert set(rows) == set(SOURCES) and all(r['present'] for r in rows.values())
    # either the squares close within 10 % or some source is marked as interacting
    assert budget['closes'] or any(r['interacts'] for r in rows.values())
    assert budget['closes'] == (abs(budget['closure'] - 1.0) <= 0.10)
    # the online-limited estimator on the bench: the gyro's ARW and the ADCS latency dominate
    top = sorted(rows.values(), key=lambda r: -r['contribution2_deg2'])[:2]
    assert {r['source'] for r in top} == {'arw', 'adcs_latency'}
    # with every source off only the estimator's own discretisation is left
    assert budget['none_deg'] < 0.05 * budget['total_deg']
    text = format_budget(budget)
    assert 'ADCS latency' in text and 'ratio' in text


def test_budget_figure(budget, tmp_path):
    plot_budget(budget, tmp_path / 'b.png')
    assert (tmp_path / 'b.png').stat().st_size > 10_000


def test_budget_rejects_unknown_scenario_and_method():
    with pytest.raises(LctFfError, match='scenario'):
        run_budget('case3')
    with pytest.raises(LctFfError, match='method'):
        run_budget('case1', method='kalman')


def test_sweep_crossover_is_near_the_papers_acceleration(tmp_path):
    res = run_sweep([0.003, 0.0065, 0.012], duration_s=60.0, eval_from_s=5.0)
    lin = [r['linear'] for r in res['rows']]
    quat = [r['quaternion'] for r in res['rows']]
    # linear extrapolation's error grows with the amplitude, gyro propagation's does not
    assert lin[0] < lin[1] < lin[2] and max(quat) / min(quat) < 1.1
    c = res['crossover']
    assert c is not None and 0.003 < c['amplitude_rad_s'] < 0.012
    assert 0.025 < c['peak_accel_deg_s2'] < 0.06          # the paper: about 0.04 deg/s^2
    assert c['peak_accel_deg_s2'] == pytest.approx(np.degrees(c['amplitude_rad_s'] * 0.1))
    assert 'crossover' in format_sweep(res)
    plot_sweep(res, tmp_path / 's.png')
    assert (tmp_path / 's.png').stat().st_size > 10_000


@pytest.mark.parametrize('amps', [[0.01], [0.01, -0.02], [0.01, float('nan')]])
def test_sweep_rejects_bad_amplitudes(amps):
    with pytest.raises(LctFfError, match='amplitudes'):
        run_sweep(amps)
