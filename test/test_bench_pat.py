"""``lct-ff bench --pat``: the PAT node, fsm_commander (offset_source pat) and the optical head
in the live graph, one trial searched, tracked, blocked and re-acquired; bad input exits 2."""
from __future__ import annotations

import json

import pytest
from ros_helpers import run_again_if_stalled, run_cli

from lct_ff.bench.pat import PatOptions, offline_pat


def _stalls(summary) -> tuple:
    """(commands withheld as stale, gyro samples lost, trials whose parameter request came
    late) of one run: the host stalled the graph, and the run measured the host."""
    return (summary['stale_commands_withheld'] or 0,
            summary['topics']['/gyro/rate_raw']['lost'],
            len(summary['pat']['control_late']['ff']))


def _run(tmp, name):
    out = tmp / f'{name}.json'
    r = run_cli('bench', '--pat', '--trials', '1', '--fou-deg', '0.1', '--no-ff-off-run',
                '--no-offline', '--json', str(out), '--run-dir', str(tmp / name),
                '--no-record', '--quiet', timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'PAT through the live graph' in r.stdout
    return json.loads(out.read_text())


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    """One run; a second one when the host stalled the first; the stalls of each run."""
    return run_again_if_stalled(_run, _stalls, tmp_path_factory.mktemp('pat'))


@pytest.fixture(scope='module')
def twin():
    """The offline twin of the same trial (no ROS): the same PAT settings and draws."""
    return offline_pat(PatOptions(n_trials=1, fou_half_angle_deg=0.1, hil_runs=0),
                       columns=(True,))['offline']['ff']


def _clean(summary):
    """Fail (not skip) when the host stalled the graph in every run made."""
    if any(summary['stalls_per_run'][-1]):
        with open('/proc/loadavg') as f:
            load = ' '.join(f.read().split()[:3])
        pytest.fail(f'the host stalled the graph in each of {len(summary["stalls_per_run"])} '
                    f'runs ((withheld, gyro lost, late trials) per run: '
                    f'{summary["stalls_per_run"]}; load average {load}): the loop was not '
                    'measured')


def test_the_live_loop_searches_and_tracks(summary, twin):
    p = summary['pat']
    assert set(p['live']) == {'ff'}
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert summary['nodes']['pat']['level'] in ('OK', 'WARN')
    _clean(summary)
    # the PAT offsets reached the monitor at the reading rate (one per QPD reading)
    assert summary['topics']['/pat/offset']['count'] > 0.8 * 200 * (3.2 + 6.0)
    ff = p['live']['ff']
    # trial 0 at ±0.1 deg: found within the 3.2 s period, when the offline twin finds it
    # (1.185 s): the search starts from the FOU centre at the window start, whatever the last
    # trial left, and the target's step is commanded, not left out as a knowledge jump. Two
    # readings (10 ms) apart at most: the live loop's delay is not the twin's whole samples
    assert ff['acquired_fraction'] == 1.0
    assert twin['acquired_fraction'] == 1.0
    assert abs(ff['times_s'][0] - twin['times_s'][0]) <= 0.010 + 1e-9, (ff['times_s'],
                                                                      twin['times_s'])
    # tracked through the loop: in FOV, the residual well inside the 19.4 mdeg radius
    assert ff['time_in_fov_fraction'] >= 0.99
    assert ff['tracking_residual_rms_urad'] < 200.0


def test_the_live_loop_reacquires_after_the_block(summary):
    _clean(summary)
    p = summary['pat']
    ff = p['live']['ff']
    # the 2 s block takes the link down; re-acquired within one pattern period
    assert ff['reacquisition_time_s']['n'] == 1
    assert ff['reacquisition_time_s']['max'] <= p['config']['period_s']
    assert ff['link_losses'] == 0            # no loss but the block's


@pytest.mark.parametrize('args, match', [
    (['--pat', '--acquire'], '--pat and --acquire are two different runs'),
    (['--pat', '--duration', '5'], '--pat cannot be combined with --duration'),
])
def test_bad_pat_input_exits_2_naming_it(args, match, tmp_path):
    r = run_cli('bench', *args, '--run-dir', str(tmp_path / 'run'), '--no-record', '--quiet',
                timeout=60)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert match in r.stderr, r.stderr[-2000:]
