"""``lct-ff bench --hil-emulated``: the whole graph through the real drivers (serial pty,
hexapod TCP on 127.0.0.1) against the emulators, run as a user runs it."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from ros_helpers import run_cli

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 15.0


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('hil')
    out = tmp / 'summary.json'
    r = run_cli('bench', '--hil-emulated', '--duration', str(DURATION_S), '--json', str(out),
                '--no-ff-off-run',
                '--run-dir', str(tmp / 'run'), '--no-record', '--quiet', timeout=200)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'emulated HIL' in r.stdout
    return json.loads(out.read_text())


pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(260)]


def test_estimation_error_is_comparable_to_the_simulated_bench(summary):
    h = summary['hil']
    off = summary['rmse_alpha_offline_deg']
    # same scenario and seed as the offline simulation, but a different noise realisation,
    # hexapod readings stamped by polling (the ADCS sample is off by ~0.005 deg, up to
    # 0.013 deg seen) and gyro stamps ~0.25 ms late (the emulator's write latency): measured
    # 0.021-0.025 deg against 0.018 deg offline, 0.037 deg on a loaded machine. A broken
    # propagation would sit near the 1 Hz hold error (degrees); 2.5x keeps room for the load
    assert h['rmse_alpha_samples'] >= 0.8 * 200 * DURATION_S
    # a publisher of the graph's topics from outside it would feed the nodes a second stream
    assert summary['foreign_publishers'] == {}
    prop = summary['nodes']['attitude_propagator']['values']
    why = {k: v for k, v in h.items() if k != 'emulators'}
    why.update({k: prop.get(k) for k in ('resets', 'gyro_gaps', 'gyro_gap_max_s', 'rejected',
                                         'count/adcs/attitude', 'count/gyro/rate')})
    why['gyro_driver'] = {k: v for k, v in summary['nodes']['gyro_driver']['values'].items()
                          if k.startswith(('discarded', 'held', 'disconnect', 'rx_', 'seq'))}
    assert 0.5 * off < h['rmse_alpha_deg_vs_motion'] < 2.5 * off, (why, off)


def test_gyro_stamps_are_the_true_sample_times(summary):
    g = summary['hil']['gyro_stamp_error_us']
    # MCU clock (40 ppm off) mapped to host time: the error left is the emulator's write
    # latency + the pty; far below the 5 ms sample period
    assert g['p99_abs'] < 2000.0, g


def test_terminal_received_attitudes_and_fsm_commands(summary):
    e = summary['hil']['emulators']
    assert e['terminal_rx_bad'] == 0
    # one ADCS frame per second of the run (+ lead time), forwarded by adcs_source
    assert e['adcs_frames_received'] >= DURATION_S - 1
    # every FSM command the commander sent went out over the serial link (a command computed
    # from a sample older than max_command_age_s is withheld by design, never sent)
    withheld = int(summary['nodes']['fsm_commander']['values']['stale_commands_withheld'])
    assert e['fsm_frames_received'] >= 0.95 * (summary['fsm_commands'] - withheld)
    lo, hi = e['fsm_dac_min'], e['fsm_dac_max']
    limits = summary['parameters']['fsm_commander']
    assert min(lo) >= limits.get('dac_min', 0.0) and max(hi) <= limits.get('dac_max', 65535.0)


def test_nodes_ran_on_the_hardware_backends(summary):
    p = summary['parameters']
    assert p['gyro_driver']['backend'] == 'serial'
    assert p['adcs_source']['backend'] == 'hexapod'
    assert p['fsm_commander']['output'] == 'serial'
    nodes = summary['nodes']
    gyro = nodes['gyro_driver']['values']
    assert gyro['state'] == 'connected' and int(gyro['rx_bad']) == 0
    assert nodes['adcs_source']['values']['connected'] in ('True', True)
    assert all(int(v) == 0 for v in summary['exit_codes'].values()), summary['exit_codes']
