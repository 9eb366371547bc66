"""gyro_calibrator: a static calibration replaced at run time also replaces the saved bias's key
and restarts the averaging windows, so the bias saved afterwards belongs to the new calibration
(and is restored for it, not for the old one)."""
import json

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_helpers import RosTestContext

from lct_ff.nodes.gyro_calibrator import BiasState, GyroCalibratorNode

pytestmark = pytest.mark.ros

C_OLD = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
C_NEW = [1.002, 0.001, 0.0, -0.001, 0.998, 0.0, 0.0, 0.0, 1.0]
B_NEW = [1e-4, -2e-4, 3e-4]


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('calibrator_runtime_probe')
    yield ctx
    ctx.close()


def _node(ros, state, c, b=(0.0, 0.0, 0.0)):
    return GyroCalibratorNode(context=ros.context, parameter_overrides=[
        Parameter('state_file', value=str(state)), Parameter('static_c', value=list(c)),
        Parameter('static_b_rad_s', value=list(b)), Parameter('mode', value='online')])


def _key(c, b):
    return {'mode': 'online', 'static_c': list(c), 'static_b_rad_s': list(b)}


def test_runtime_calibration_change_rekeys_the_saved_bias(ros, tmp_path):
    state = tmp_path / 'bias.json'
    b_old = np.array([5e-4, 6e-4, -7e-4])
    BiasState(str(state), _key(C_OLD, [0.0] * 3)).save(b_old, 1)
    node = _node(ros, state, C_OLD)
    try:
        assert node.restored and np.array_equal(node.estimator.bias_rad_s, b_old)
        old_estimator = node.estimator
        result = node.set_parameters([Parameter('static_c', value=C_NEW),
                                      Parameter('static_b_rad_s', value=B_NEW)])
        assert all(r.successful for r in result)
        # the windows restarted (a new estimator) from the initial bias, not the old one
        assert node.estimator is not old_estimator
        assert np.array_equal(node.estimator.bias_rad_s, np.zeros(3))
        assert node.state.key == _key(C_NEW, B_NEW)
        np.testing.assert_allclose(node.calibration.C, np.reshape(C_NEW, (3, 3)), rtol=0,
                                   atol=0)
        # a bias learned after the change is saved under the new calibration
        b_new = np.array([1.5e-4, -2.5e-4, 3.5e-5])
        node._new_arc(bias_rad_s=b_new)
        node._save(2)
        saved = json.loads(state.read_text())
        assert saved['key'] == _key(C_NEW, B_NEW)
        assert saved['bias_rad_s'] == b_new.tolist()
    finally:
        node.destroy_node()
    # restored for the new calibration, exactly; not for the old one
    again = _node(ros, state, C_NEW, B_NEW)
    try:
        assert again.restored and np.array_equal(again.estimator.bias_rad_s, b_new)
    finally:
        again.destroy_node()
    old = _node(ros, state, C_OLD)
    try:
        assert not old.restored and np.array_equal(old.estimator.bias_rad_s, np.zeros(3))
    finally:
        old.destroy_node()


def test_changing_back_restores_nothing_stale(ros, tmp_path):
    # the old calibration's file is superseded once a bias is saved for the new one: changing
    # back starts from the initial bias rather than the other calibration's bias
    state = tmp_path / 'bias.json'
    node = _node(ros, state, C_OLD)
    try:
        node._new_arc(bias_rad_s=np.array([1e-3, 0.0, 0.0]))
        node._save(1)
        node.set_parameters([Parameter('static_c', value=C_NEW)])
        node._new_arc(bias_rad_s=np.array([0.0, 2e-3, 0.0]))
        node._save(2)
        node.set_parameters([Parameter('static_c', value=C_OLD)])
        assert not node.restored
        assert np.array_equal(node.estimator.bias_rad_s, np.zeros(3))
        assert json.loads(state.read_text())['key']['static_c'] == C_NEW
    finally:
        node.destroy_node()
