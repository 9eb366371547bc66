"""``lct-ff bench --acquire``: acquisition trials through the live node processes and the
optical head emulator, against ``lct-ff acquire``'s Monte-Carlo of the same trials; bad input."""
from __future__ import annotations

import json

import pytest
from ros_helpers import run_cli

N_TRIALS = 8


#: fewest trials the host must leave alone for the comparison to be made
MIN_CLEAN = 5


def _disturbed(summary) -> set:
    a = summary['acquisition']
    return set(a['trials_disturbed_by_the_host']) | set(a['control_late'])


def _run(tmp, name):
    out = tmp / f'{name}.json'
    r = run_cli('bench', '--acquire', '--trials', str(N_TRIALS), '--json', str(out),
                '--run-dir', str(tmp / name), '--no-record', '--quiet', timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'acquisition through the live graph' in r.stdout
    assert 'acquisition probability' in r.stdout
    return json.loads(out.read_text())


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    """One bench run; a second one when the host disturbed more than N_TRIALS - MIN_CLEAN
    trials of the first (see _comparison), with the disturbed trials of every run made."""
    tmp = tmp_path_factory.mktemp('acquire')
    s = _run(tmp, 'run1')
    s['disturbed_per_run'] = [sorted(_disturbed(s))]
    if N_TRIALS - len(_disturbed(s)) < MIN_CLEAN:
        again = _run(tmp, 'run2')
        again['disturbed_per_run'] = s['disturbed_per_run'] + [sorted(_disturbed(again))]
        s = again
    return s


def _comparison(summary):
    """The comparison over every trial, or, when the host stalled the graph in some windows
    (readings missing or invalid, commands withheld as stale: the mirror held) or a trial's
    target and pattern were set late, over the trials it left alone (a stall is independent of
    the trial's geometry, so both columns lose the same trials without bias). Fewer than
    MIN_CLEAN left in every run made: the run measured the host, not the loop, and the test
    fails with the figures rather than passing by not running."""
    a = summary['acquisition']
    bad = _disturbed(summary)
    if not bad:
        return a['comparison']
    if N_TRIALS - len(bad) < MIN_CLEAN:
        with open('/proc/loadavg') as f:
            load = ' '.join(f.read().split()[:3])
        pytest.fail(f'host stalled the graph in each of {len(summary["disturbed_per_run"])} '
                    f'runs (trials disturbed or set late per run: '
                    f'{summary["disturbed_per_run"]}; fewer than {MIN_CLEAN} of {N_TRIALS} '
                    f'left; load average {load}): the live-vs-Monte-Carlo comparison was not '
                    f'made. Last run: {a["comparison"]}')
    return a['comparison_undisturbed']


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(450)
def test_live_acquisition_agrees_with_the_monte_carlo(summary):
    a = summary['acquisition']
    c = a['config']
    assert (c['n_trials'], c['seed'], c['pattern'], c['fou_half_angle_deg']) == \
        (N_TRIALS, 0, 'spiral', 0.1)
    assert len(a['trials']) == N_TRIALS
    assert a['lct_ff_acquire']['n_trials'] == N_TRIALS
    # the offline column is lct-ff acquire's own p_acquire (window = one period)
    assert a['offline']['acquisition_probability'] == a['lct_ff_acquire']['p_acquire']
    cmp = _comparison(summary)
    # the criterion, within one Monte-Carlo standard error of the difference: both
    # columns are Monte-Carlo estimates with their own knowledge-error and QPD-noise draws
    # (the estimator's error, ~0.019 deg RMS in both, is as large as the 0.019 deg detection
    # radius, so single trials differ: one spiral arm more or less), and the shared beacons and
    # drifts make the independent-estimates SE an upper bound. The graph's noise is seeded
    # (gyro, ADCS, QPD by grid index), so the outcome for this seed is reproducible, not a coin
    # flip per run (three 8-trial runs: per-trial times equal within 15 ms);
    # test_acquisition_trials shows the loop itself reproduces the Monte-Carlo trial by trial
    # when knowledge and noise are ideal.
    assert abs(cmp['probability_difference']) <= cmp['probability_se'] + 1e-12, cmp
    assert cmp['time_se_s'] is not None
    assert abs(cmp['time_difference_s']) <= cmp['time_se_s'], cmp
    assert cmp['agree']
    # the loop ran as designed: the mirror was not saturated (pattern ±0.1° plus compensation
    # stay far inside the range), and the bench set each trial before its window unless it
    # said so
    assert summary['fsm_saturated'] == 0
    assert (a['control_lead_ms_min'] > 0) == (not a['control_late'])


@pytest.mark.parametrize('args, match', [
    (['--acquire', '--trials', '0'], '--trials must be an integer >= 1, got 0'),
    (['--acquire', '--trials', '-3'], '--trials must be an integer >= 1, got -3'),
    (['--acquire', '--trials', '2.5'], "argument --trials: invalid int value: '2.5'"),
    (['--acquire', '--trials', 'many'], "argument --trials: invalid int value: 'many'"),
    (['--acquire', '--trial-periods', '0'], '--trial-periods must be an integer within 1..10'),
    (['--acquire', '--fou-deg', 'nan'], '--fou-deg must be within (0, 1] deg, got nan'),
    (['--acquire', '--duration', '5'], '--acquire cannot be combined with --duration'),
    (['--acquire', '--ff-off'], '--acquire cannot be combined with --ff-off'),
    (['--acquire', '--hil-emulated'], '--acquire cannot be combined with --hil-emulated'),
    (['--acquire', '--static'], '--acquire cannot be combined with --static'),
    (['--trials', '5'], '--trials only with --acquire'),
    (['--pattern', 'grid', '--seed', '3'], '--pattern, --seed only with --acquire'),
])
def test_bad_acquire_input_exits_2_naming_it(args, match, tmp_path):
    r = run_cli('bench', *args, '--run-dir', str(tmp_path / 'run'), '--no-record', '--quiet',
                timeout=60)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert match in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / 'run').exists()        # refused before anything started
