"""The optical_head node over real rclpy: readings on the grid from the epoch, the same values
as the sim model fed the same commands, and missing FSM input reported and never in FOV."""
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext

from lct_ff.core.quaternion import attitude_matrix
from lct_ff.ros import convert
from lct_ff.sim.optical_head import STATUS_FSM_STALE, STATUS_NO_FSM, STATUS_OK, OpticalHeadConfig
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.truth import truth_from_motion

pytestmark = pytest.mark.ros

PERIOD_NS = 5_000_000


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('optical_head_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    ctx.subscribe(Vector3Stamped, 'optical/spot_offset')
    ctx.subscribe(Vector3Stamped, 'optical/qpd')
    yield ctx
    ctx.close()


def test_readings_follow_the_scenario_and_missing_fsm_is_not_in_fov(ros, tmp_path):
    epoch = (time.time_ns() // 1_000_000 + 8_000) * 1_000_000      # 8 s ahead: start-up
    node = NodeProcess('optical_head', ['config/optical_head.yaml'], overrides={
        'epoch_ns': epoch, 'qpd_noise': 0.0, 'fsm_timeout_s': 0.1}, log_dir=tmp_path)
    try:
        pub = ros.publisher(Vector3Stamped, 'fsm/dac')
        ros.wait_matched(pub, 1, 60.0)
        spot, qpd = ros.received['optical/spot_offset'], ros.received['optical/qpd']
        ros.wait(lambda: len(qpd) >= 20, 30.0, 'readings before any FSM command')
        # the centred mirror (DAC 32768 = 0 rad) for 2 s: the spot walks with the body
        t_end = time.time_ns() + 2_000_000_000
        while time.time_ns() < t_end:
            pub.publish(convert.vector3_stamped(time.time_ns(), (32768.0, 32768.0, 0.0),
                                                'fsm'))
            ros.spin(0.005)
        n_cmd = len(qpd)
        ros.wait(lambda: len(qpd) >= n_cmd + 60, 30.0, 'readings after the commands stop')
        n = min(len(qpd), len(spot))                        # the two topics, one reading each
        t = np.array([convert.stamp_to_ns(m.header.stamp) for m in qpd[:n]])
        assert [convert.stamp_to_ns(m.header.stamp) for m in spot[:n]] == t.tolist()
        v = convert.vector3_batch(qpd[:n])[1]
        s = convert.vector3_batch(spot[:n])[1]
        assert np.all((t - epoch) % PERIOD_NS == 0) and np.all(np.diff(t) == PERIOD_NS)
        status = v[:, 2]
        assert status[0] == STATUS_NO_FSM
        ok = status == STATUS_OK
        assert ok.sum() > 100
        assert np.all(v[~ok, 1] == 0.0)                     # never in FOV without the mirror
        assert np.all(np.isnan(s[status == STATUS_NO_FSM]))
        assert status[-1] == STATUS_FSM_STALE               # commands stopped: reported
        # the valid readings: the beacon seen from the centred mirror = the boresight angle
        # of the scenario's exact truth at the stamp
        truth = truth_from_motion(scenario_motion('hil'), (t[-1] - epoch) * 1e-9 + 1.0, 0.005)
        k = (t[ok] - epoch) // PERIOD_NS
        from lct_ff.sim.plant import load_plant
        b0 = np.asarray(OpticalHeadConfig(plant=load_plant().draw()).beacon_lab)
        bore = np.einsum('nji,j->ni', attitude_matrix(truth.q[k]), b0)
        angle = np.arccos(np.clip(bore @ b0, -1.0, 1.0))
        np.testing.assert_allclose(s[ok, 2], angle, rtol=0, atol=2e-7)
        assert np.all(v[ok, 1] == (v[ok, 0] >= 0.3))
        d = None

        def warned():
            nonlocal d
            d = ros.diagnostics('optical_head')
            return d is not None and d['level'] == 'WARN' and 'no FSM command' in d['message']
        ros.wait(warned, 10.0, 'the missing FSM input on /diagnostics')
        assert int(d['values']['missing_fsm/stale']) > 0
    finally:
        assert node.stop() == 0, node.output()


def test_dac_input_goes_through_the_gate(ros, tmp_path):
    """fsm/dac passes the common input gate: another frame_id, non-finite codes and a repeated
    stamp are rejected and counted, never applied (the readings stay 'no FSM command')."""
    epoch = (time.time_ns() // 1_000_000 + 6_000) * 1_000_000
    node = NodeProcess('optical_head', ['config/optical_head.yaml'], overrides={
        'epoch_ns': epoch, 'qpd_noise': 0.0}, log_dir=tmp_path)
    try:
        pub = ros.publisher(Vector3Stamped, 'fsm/dac')
        ros.wait_matched(pub, 1, 60.0)
        box = ros.received['optical/qpd']
        n0 = len(box)                               # an earlier test's node's readings

        def qpd():                                  # this node's readings only
            return box[n0:]
        ros.wait(lambda: len(qpd()) >= 10, 60.0, 'readings (the backend is up)')
        t = time.time_ns()
        pub.publish(convert.vector3_stamped(t, (32768.0, 32768.0, 0.0), 'lab'))   # frame
        pub.publish(convert.vector3_stamped(t + 1, (float('nan'), 32768.0, 0.0), 'fsm'))
        pub.publish(convert.vector3_stamped(t + 2, (32768.0, 32768.0, 0.0), 'fsm'))
        pub.publish(convert.vector3_stamped(t + 2, (32768.0, 32768.0, 0.0), 'fsm'))  # repeat

        def counted(d):
            v = d['values']
            return (int(v.get('rejected/dac_frame', 0)) >= 1
                    and int(v.get('rejected/dac_malformed', 0)) >= 1
                    and int(v.get('rejected/dac_duplicate', 0)) >= 1)
        d = ros.wait_diagnostics('optical_head', counted, 30.0)
        assert int(d['values']['rejected_dac']) == 3
        # the one good command (t + 2) was applied: a valid reading follows it (when it
        # arrived depends on the host), none came before the commands
        ros.wait(lambda: any(m.vector.z == STATUS_OK for m in qpd()), 30.0, 'a valid reading')
        got = qpd()
        v = convert.vector3_batch(got)[1]
        ts = np.array([convert.stamp_to_ns(m.header.stamp) for m in got])
        before = v[ts < t - 10_000_000, 2]
        assert before.size and np.all(before == STATUS_NO_FSM)
        assert ts[v[:, 2] == STATUS_OK].min() > t - 10_000_000
    finally:
        assert node.stop() == 0, node.output()
