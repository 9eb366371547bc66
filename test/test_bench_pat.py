"""``lct-ff bench --pat``: the PAT node, fsm_commander (offset_source pat) and the optical head
in the live graph, one trial searched, tracked, blocked and re-acquired; bad input exits 2."""
from __future__ import annotations

import json

import pytest
from ros_helpers import run_cli


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('pat')
    out = tmp / 'summary.json'
    r = run_cli('bench', '--pat', '--trials', '1', '--fou-deg', '0.1', '--no-ff-off-run',
                '--no-offline', '--json', str(out), '--run-dir', str(tmp / 'run'),
                '--no-record', '--quiet', timeout=400)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'PAT through the live graph' in r.stdout
    return json.loads(out.read_text())


def test_the_live_loop_searches_and_tracks(summary):
    p = summary['pat']
    assert set(p['live']) == {'ff'}
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert summary['nodes']['pat']['level'] in ('OK', 'WARN')
    assert summary['topics']['/pat/offset']['count'] > 0
    withheld = summary['stale_commands_withheld']
    lost = summary['topics']['/gyro/rate_raw']['lost']
    if withheld or lost or p['control_late']['ff']:
        pytest.skip(f'the host stalled the graph ({withheld} commands withheld as stale, '
                    f'{lost} gyro samples lost): the run measured the host, not the loop')
    # the PAT offsets reached the monitor at the reading rate (one per QPD reading)
    assert summary['topics']['/pat/offset']['count'] > 0.8 * 200 * (3.2 + 6.0)
    ff = p['live']['ff']
    # trial 0 at ±0.1 deg: its beacon is found within the 3.2 s period (offline 0.78 s)
    assert ff['acquired_fraction'] == 1.0
    # tracked through the loop: in FOV, the residual well inside the 19.4 mdeg radius
    assert ff['time_in_fov_fraction'] >= 0.99
    assert ff['tracking_residual_rms_urad'] < 200.0


@pytest.mark.xfail(strict=False, reason='open defect: through the live graph the 2 s beacon '
                   'block (optical_head block_windows_s) takes the link down in some runs and '
                   'not in others (0 losses, no re-acquisition measured; the offline twin '
                   're-acquires every time); reported as XFAIL/XPASS until it is fixed')
def test_the_live_loop_reacquires_after_the_block(summary):
    p = summary['pat']
    ff = p['live']['ff']
    # the 2 s block: lost, then re-acquired within one pattern period
    assert ff['reacquisition_time_s']['n'] == 1
    assert ff['reacquisition_time_s']['max'] <= p['config']['period_s']


@pytest.mark.parametrize('args, match', [
    (['--pat', '--acquire'], '--pat and --acquire are two different runs'),
    (['--pat', '--duration', '5'], '--pat cannot be combined with --duration'),
])
def test_bad_pat_input_exits_2_naming_it(args, match, tmp_path):
    r = run_cli('bench', *args, '--run-dir', str(tmp_path / 'run'), '--no-record', '--quiet',
                timeout=60)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert match in r.stderr, r.stderr[-2000:]
