"""The default ``lct-ff bench``: the paper's HIL experiment with the optical head, its pointing
block with and without feed-forward, and the live figures against the offline model."""
from __future__ import annotations

import json

import pytest
from ros_helpers import run_again_if_stalled, run_cli

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(600)]

DURATION_S = 12.0


def _stalls(summary) -> tuple[int, int]:
    """(commands withheld as stale, readings without an FSM command) of one run."""
    return (summary.get('stale_commands_withheld') or 0,
            summary['pointing'].get('invalid_readings', 0))


def _run(tmp, name):
    out = tmp / f'{name}.json'
    r = run_cli('bench', '--duration', str(DURATION_S), '--json', str(out), '--run-dir',
                str(tmp / name), '--no-record', '--quiet', timeout=560)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'feed-forward off:' in r.stdout and 'feed-forward on:' in r.stdout
    return json.loads(out.read_text())


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    """One bench run; a second one when the host stalled the first (see _clean), and the
    stalls of every run made, for the failure message."""
    return run_again_if_stalled(_run, _stalls, tmp_path_factory.mktemp('pointing'))


def _clean(summary):
    """Fail when the host stalled the graph in every run made: commands withheld as stale, or
    readings made without an FSM command. The optical head then applies commands when its own
    (stalled) callback runs, the offline model when the monitor received them, and the two
    loops differ by the host's stalls, not by the model; the comparison is not made, and the
    run says so as a failure (with its figures) rather than passing by not running."""
    withheld, invalid = _stalls(summary)
    if withheld or invalid:
        with open('/proc/loadavg') as f:
            load = f.read().split()[:3]
        p = summary['pointing']
        off = p.get('offline') or {}
        pytest.fail(f'host stalled the graph in each of {len(summary["stalls_per_run"])} '
                    f'runs (withheld, invalid readings per run: {summary["stalls_per_run"]}; '
                    f'load average {" ".join(load)}): the live-vs-offline comparison was not '
                    f'made. Figures of the last run: residual {_f(p.get("residual_rms_urad"))} '
                    f'urad (offline {_f(off.get("residual_rms_urad"))}), in FOV '
                    f'{_f(p.get("in_fov_fraction"))} (offline {_f(off.get("in_fov_fraction"))})')


def _f(x) -> str:
    return 'n/a' if x is None else f'{x:.3g}'


def test_live_pointing_agrees_with_the_offline_model(summary):
    _clean(summary)
    p = summary['pointing']
    off = p['offline']
    # the same optical head model fed offline with the offline twin's estimates, each command
    # applied when the monitor received it: the bound is 5 % on the RMS residual. What
    # differs: the estimates of samples whose ADCS update arrived late, and the optical head's
    # own receipt time of each command against the monitor's
    assert p['residual_rms_urad'] == pytest.approx(off['residual_rms_urad'], rel=0.05)
    assert p['residual_rms_urad_ff_off'] == pytest.approx(off['residual_rms_urad_ff_off'],
                                                          rel=0.05)
    assert abs(p['in_fov_fraction'] - off['in_fov_fraction']) < 0.05


def test_feed_forward_keeps_the_spot_on_the_qpd(summary):
    p = summary['pointing']
    # the body moves up to ~1 deg (17 mrad); the feed-forward leaves the knowledge error
    assert p['residual_rms_urad'] < p['residual_rms_urad_ff_off'] / 5
    assert p['in_fov_fraction'] > p['in_fov_fraction_ff_off'] + 0.2
    assert p['readings'] >= 0.99 * p['expected_readings']


def test_the_mirror_is_not_saturated_and_the_readings_are_recorded(summary):
    # the HIL manoeuvre stays inside the FSM's field of regard: < 1 % of commands limited
    assert summary['fsm_saturated'] < 0.01 * summary['fsm_commands']
    for topic in ('/optical/spot_offset', '/optical/qpd'):
        e = summary['topics'][topic]
        assert e['lost'] == 0 and e['rate_hz'] == pytest.approx(200.0, rel=1e-6), (topic, e)
    # no node at ERROR, and the commander not warning about limited commands (on a loaded host
    # it may warn about commands withheld as stale: the stall is the host's, the rule works)
    for name, d in summary['nodes'].items():
        assert d['level'] != 'ERROR', (name, d)
    assert 'limited' not in summary['nodes']['fsm_commander']['message']


def test_latency_price_is_reported(summary):
    price = summary['pointing']['latency_price']
    by = price['ideal_knowledge']['residual_rms_urad_by_latency_ms']
    # with ideal knowledge the residual is the mirror lag and latency: it grows with latency
    assert by['0'] < by['5'] < by['20']
    assert price['measured']['residual_rms_urad'] > 0


def test_the_headline_is_scored_on_the_as_built_plant_over_a_range_of_fovs(summary):
    p = summary['pointing']
    assert p['plant'] == 'as_built'
    assert summary['calibration']['file'].endswith('bench_calibration.yaml')
    c = p['fov_curve']
    assert len(c['half_angle_mdeg']) >= 8
    assert c['half_angle_mdeg'][0] == 10.0 and c['half_angle_mdeg'][-1] == 100.0
    on, off = c['in_fov_ff_on'], c['in_fov_ff_off']
    assert all(b >= a for a, b in zip(on, on[1:])) and all(b >= a for a, b in zip(off, off[1:]))
    assert all(a >= b for a, b in zip(on, off))          # the feed-forward never loses
    # the curve's 25 mdeg point is the pointing block's FOV (noise-free test vs noisy sum)
    i = c['half_angle_mdeg'].index(25.0)
    assert abs(on[i] - p['in_fov_fraction']) < 0.05
    b = p['budget']
    assert set(b['without_urad']) == {'calibration', 'plant', 'estimation', 'latency',
                                      'mirror_dynamics', 'none'}
    # on this bench the estimate's error dominates; every source off leaves the chain's
    # small-angle geometry, far below the residual
    assert b['without_urad']['estimation'] < 0.3 * b['residual_rms_urad']
    assert b['without_urad']['none'] < b['without_urad']['estimation']


#: the mutation pair runs the default bench's length: a 10 % magnification error scales the
#: feed-forward's own amplitude, which the HIL manoeuvre builds up over its 30 s (over the
#: first 12 s it adds about a third to the residual, over 30 s it doubles it offline)
MUTATION_DURATION_S = 30.0


def _mutation_run(tmp, name, extra_yaml: str = ''):
    """One run of the config; once more when the host stalled it (as ``summary``)."""
    from lct_ff.bench.config import config_dir
    cfg = tmp / f'{name}.yaml'
    cfg.write_text((config_dir() / 'bench.yaml').read_text() + extra_yaml)
    stalls = []
    for attempt in range(2):
        out = tmp / f'{name}{attempt}.json'
        r = run_cli('bench', '--config', str(cfg), '--duration', str(MUTATION_DURATION_S),
                    '--json', str(out), '--run-dir', str(tmp / f'{name}{attempt}'),
                    '--no-record', '--quiet', '--no-ff-off-run', timeout=560)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        s = json.loads(out.read_text())
        stalls.append(_stalls(s))
        if not any(stalls[-1]):
            break
    s['stalls_per_run'] = stalls
    return s


@pytest.fixture(scope='module')
def magnification_pair(tmp_path_factory):
    """The example that must hold: config/bench.yaml as it is, and config/bench.yaml plus only
    fsm_commander magnification 5.5, each the default bench's length."""
    tmp = tmp_path_factory.mktemp('magnification')
    good = _mutation_run(tmp, 'default')
    bad = _mutation_run(tmp, 'C', 'fsm_commander:\n  ros__parameters:\n    magnification: 5.5\n')
    return good, bad


def test_a_wrong_magnification_is_caught_live(magnification_pair):
    good_run, bad_run = magnification_pair
    _clean(good_run)
    _clean(bad_run)
    good = good_run['pointing']['residual_rms_urad']
    bad = bad_run['pointing']['residual_rms_urad']
    assert bad >= 1.5 * good, (good, bad)
