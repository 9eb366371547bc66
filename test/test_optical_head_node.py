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
        b0 = np.asarray(OpticalHeadConfig().beacon_lab)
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
