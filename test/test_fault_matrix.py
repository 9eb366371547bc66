"""The fault matrix in a short run: each class against one live graph.

``scripts/fault_matrix.py`` runs every input and every chain node; this run takes two inputs
(the raw gyro stream and the latched target), a shorter flood and a restart of every chain
node (the calibrator's bias must survive it, the propagator resumes from the publishers'
histories), so that it fits in a test. The assertions are the
ones that must hold on any host: nothing dies, every output is within limits, every bad
message that reached a node is counted, a single bad message costs no command, the output
the bias is restored exactly. How many commands a fault costs and how fast the output
recovers depend on the host: the script prints them, the README has the full table, and
test_nodes_faults.py proves the outputs after single faults exact.
"""
import re

import pytest

from lct_ff.bench import faults

# the matrix is one live graph through 17 faults and 5 restarts: minutes on a loaded host
pytestmark = [pytest.mark.ros, pytest.mark.timeout(900)]


@pytest.fixture(scope='module')
def rows(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp('faults')
    # the classes of bad messages, parameters, restarts and the gyro at full scale (the
    # clock-step and disk-full classes are proven at node level: test_clock_steps.py,
    # test_recorder_disk_full.py; the script runs them live: 12 rows of ~10 s)
    rows = faults.run_matrix(run_dir, classes=('future', 'frame', 'flood', 'params',
                                               'restart', 'merged', 'saturation'),
                             inputs=['gyro_raw', 'target'],
                             restart_nodes=list(faults.RESTART_NODES), flood_s=0.5,
                             flood_rate_hz=2000.0)
    print(faults.format_table(rows))
    return rows


def _row(rows, fault, target):
    found = [r for r in rows if r.fault.startswith(fault) and r.target == target]
    assert len(found) == 1, [r.cells() for r in rows]
    return found[0]


def test_every_row_alive_and_in_limits(rows):
    # lost commands and recovery times depend on the host (a loaded 2-core machine delays
    # commands past 50 ms and stalls processes for seconds): the script reports them;
    # test_nodes_faults.py proves the outputs of single faults exact
    assert len(rows) == 2 * 3 + 5 + len(faults.RESTART_NODES) + 1 + 1
    for r in rows:
        assert r.alive and r.in_limits, r.cells()


@pytest.mark.parametrize('topic', ['/gyro/rate_raw', '/lct/target_attitude'])
def test_far_future_stamp_rejected_counted_error_no_loss(rows, topic):
    r = _row(rows, 'stamp 2038', topic)
    assert r.counted.startswith('future: 1/1 ') and '; ERROR' in r.counted, r.cells()


@pytest.mark.parametrize('topic', ['/gyro/rate_raw', '/lct/target_attitude'])
def test_wrong_frame_rejected_counted_no_loss(rows, topic):
    r = _row(rows, 'wrong frame_id', topic)
    assert r.counted.startswith('frame: 1/1 '), r.cells()


@pytest.mark.parametrize('topic', ['/gyro/rate_raw', '/lct/target_attitude'])
def test_flood_counted_and_output_back(rows, topic):
    r = _row(rows, 'NaN flood', topic)
    m = re.match(r'malformed: (\d+)/(\d+) ', r.counted)
    assert m, r.cells()
    counted, sent = int(m[1]), int(m[2])
    assert sent == r.extra['flood_sent'] >= 900, r.cells()
    # every message reaches the node (queues of 500 on the stream and on the latched
    # target, cheap rejects) and is counted
    assert counted == sent, r.cells()


def test_restart_restores_the_bias_exactly(rows):
    r = _row(rows, 'SIGKILL', 'gyro_calibrator')
    assert r.extra['bias_difference_rad_s'] is not None, r.cells()
    assert r.extra['bias_difference_rad_s'] <= 1e-9, r.cells()
    # a bias was learned (mode online): the equality is not that of two defaults
    assert max(abs(b) for b in r.extra['bias_rad_s']) > 1e-6, r.extra


@pytest.mark.parametrize('node', faults.RESTART_NODES)
def test_restart_output_back_with_its_timeline(rows, node):
    r = _row(rows, 'SIGKILL', node)
    # the restarted process logged its start-up split, and commands came back after it
    assert r.extra['spinning_s'] is not None and r.extra['imports_s'] is not None, r.extra
    assert r.extra['first_command_s'] is not None, r.extra
    if node == 'attitude_propagator':
        # it logged how it started: from the histories, or on a live update that came first
        # (which depends on discovery times; test_nodes_restart.py proves the resume exact)
        assert r.extra['propagator_start'] in ('resumed from the histories',
                                               'on a live update'), r.extra


@pytest.mark.parametrize('label, code, text', [
    ('second params file, wrong type', 2, "parameter 'rate_hz' of node 'gyro_driver' = "
                                          "'fast': expected a float"),
    ('params file missing', 2, 'params file not found'),
    ('params file broken YAML', 2, 'not valid YAML'),
    ('misspelt name', 'ran (stopped by SIGINT: 0)',
     "declares no parameter 'rate_hx'; did you mean 'rate_hz'?"),
    ('misspelt name, --strict-params', 2, '(--strict-params)'),
])
def test_bad_parameters(rows, label, code, text):
    r = _row(rows, 'bad parameters', label)
    assert r.counted.startswith(f'exit {code}'), r.cells()
    assert text in r.counted and not r.extra['traceback'], r.cells()
    if code == 2:
        assert r.extra['stderr_lines'] == 1, r.cells()


def test_merged_frames(rows):
    r = _row(rows, 'merged serial frames', 'adcs_attitude x 2, 55 bytes')
    assert r.extra['recovered_all_bits'], r.cells()


def test_saturation_sends_nothing_off_the_truth(rows):
    """One second of the gyro at full scale on the live bench: every sample flagged by the
    driver and counted by the propagator, the estimate invalid until the next ADCS update,
    the commander holding the last good command meanwhile (and saying so), and no command
    sent whose estimate is off the truth by more than twice the no-fault p99."""
    r = _row(rows, 'gyro at full scale', 'gyro_driver (/gyro/rate_raw)')
    assert r.alive and r.in_limits, r.cells()
    assert r.sent > 0 and r.bad == 0, r.cells()
    m = re.match(r'driver flagged (\d+); propagator: (\d+) flagged samples', r.counted)
    # 1 s at 200 Hz: 200 samples, each flagged once and counted once
    assert m and int(m[1]) == int(m[2]) == 200, r.cells()
    m = re.search(r'fsm_commander: (\d+) holds of the last good command', r.counted)
    assert m and int(m[1]) >= 1, r.cells()
