"""The opt-in start-up trace (``LCT_FF_STARTUP_TRACE=1``, lct_ff.ros.node) and the restart
timeline the fault matrix builds from it (lct_ff.bench.faults.restart_timeline).

With the variable set, a node logs once per subscription its first match and its first
message, once per publisher its first match and its first publish, as the process's age; a
node without it logs none of that (the trace wraps every callback, so it is off by default).
"""
import re
import time

from geometry_msgs.msg import Vector3Stamped
import pytest
from ros_helpers import NodeProcess, RosTestContext

from lct_ff.bench import faults
from lct_ff.ros import convert
from lct_ff.ros.node import STARTUP_TRACE_ENV

pytestmark = pytest.mark.ros

TRACE = re.compile(r'start-up trace: (.+?) ([0-9.]+) s\n')


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('startup_trace_probe')
    yield ctx
    ctx.close()


def _run_calibrator(ros, tmp_path, monkeypatch, traced: bool) -> str:
    if traced:
        monkeypatch.setenv(STARTUP_TRACE_ENV, '1')
    else:
        monkeypatch.delenv(STARTUP_TRACE_ENV, raising=False)
    node = NodeProcess('gyro_calibrator', log_dir=tmp_path)
    try:
        if '/gyro/rate' not in ros.received:       # one subscription per module
            ros.subscribe(Vector3Stamped, '/gyro/rate')
        got = ros.received['/gyro/rate']
        n0 = len(got)
        pub = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        ros.wait_matched(pub, 1, 30.0)
        w = convert.Vector3StampedWriter('gyro')
        t0 = time.time_ns()
        # until the node's /gyro/rate writer has found the probe: then samples went through
        # subscription and publisher (bounded: 30 s of 20 ms waits)
        for k in range(1500):
            pub.publish(w.fill(t0 + k * 5_000_000, (0.01, 0.0, 0.0)))
            try:
                ros.wait(lambda: len(got) > n0, 0.02, '/gyro/rate back')
                break
            except AssertionError:
                continue
        assert len(got) > n0, 'no /gyro/rate came back'
        if traced:
            # the matched events are event callbacks the executor runs when it gets to them,
            # not in order with the data (seen logged after the first message, and the
            # publisher's not at all before the stop): wait for them before stopping
            want = ('subscription gyro/rate_raw matched', 'publisher gyro/rate matched')
            ros.wait(lambda: all(f'start-up trace: {e}' in node.output() for e in want), 20.0,
                     f'{want} in the log')
    finally:
        assert node.stop() == 0, node.output()
    return node.output()


def test_traced_node_logs_match_first_message_and_first_publish(ros, tmp_path, monkeypatch):
    events = dict(TRACE.findall(_run_calibrator(ros, tmp_path, monkeypatch, True)))
    ages = {k: float(v) for k, v in events.items()}
    for event in ('subscription gyro/rate_raw matched', 'first message on gyro/rate_raw',
                  'publisher gyro/rate matched', 'first publish on gyro/rate'):
        assert event in ages, (event, sorted(ages))
    # the first message before its output (one thread); a matched event is logged when its
    # callback runs, which the executor does not order with the data
    assert ages['first message on gyro/rate_raw'] <= ages['first publish on gyro/rate']
    assert all(0.0 < a < 60.0 for a in ages.values())


def test_untraced_node_logs_no_trace(ros, tmp_path, monkeypatch):
    assert TRACE.findall(_run_calibrator(ros, tmp_path, monkeypatch, False)) == []


def test_restart_timeline_reads_the_trace_and_the_startup_line():
    log = ('[INFO] [1.0] [gyro_calibrator]: start-up trace: subscription gyro/rate_raw '
           'matched 0.512 s\n'
           '[INFO] [1.0] [gyro_calibrator]: spinning 0.480 s after the process started '
           '(Python and imports 0.330 s, rclpy.init 0.010 s, nodes 0.140 s)\n'
           '[INFO] [1.0] [gyro_calibrator]: start-up trace: first message on gyro/rate_raw '
           '1.104 s\n')

    class NoOutput:
        @staticmethod
        def arrays():
            import numpy as np
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3))
    tl = faults.restart_timeline(log, NoOutput(), 0)
    assert tl['trace'] == {'subscription gyro/rate_raw matched': 0.512,
                           'first message on gyro/rate_raw': 1.104}
    assert (tl['spinning_s'], tl['imports_s'], tl['nodes_s']) == (0.48, 0.33, 0.14)
    assert tl['first_command_s'] is None
