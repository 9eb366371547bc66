"""Every node: an invalid parameter stops it at start-up naming the parameter (exit 2), a bad
change at run time is refused (range, read-only, combination) and a good one is accepted, and
SIGINT / SIGTERM stop it cleanly (exit 0)."""
import signal
import subprocess
import sys

import pytest
from ros_helpers import ROOT, NodeProcess, RosTestContext, write_params

pytestmark = pytest.mark.ros

# (module, parameter overrides, text the error must contain)
BAD_STARTUP = [
    ('adcs_source', {'adcs_rate_hz': 20.0}, "'adcs_rate_hz'"),
    ('adcs_source', {'scenario': 'loop'}, "'scenario'"),
    ('adcs_source', {'scenario': 'file', 'scenario_file': '/nonexistent.yaml'},
     'scenario_file'),
    ('gyro_driver', {'rate_hz': 5000.0}, "'rate_hz'"),
    ('gyro_driver', {'backend': 'usb'}, "'backend'"),
    ('gyro_calibrator', {'static_c': [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]},
     'static_c'),
    ('gyro_calibrator', {'mode': 'offline'}, "'mode'"),
    ('gyro_calibrator', {'static_b_rad_s': [0.0, 0.0]}, "'static_b_rad_s'"),
    ('attitude_propagator', {'method': 'rk4'}, "'method'"),
    ('attitude_propagator', {'adcs_max_age_s': -1.0}, 'adcs_max_age_s'),
    ('attitude_propagator', {'gyro_max_gap_s': 1}, 'gyro_max_gap_s'),  # integer, not float
    ('attitude_propagator', {'gyro_max_bridge_s': 0.01}, 'must be >= gyro_max_gap_s'),
    ('attitude_propagator', {'method': 'mekf', 'mekf_adcs_latency_s': 3.0}, 'history_s'),
    ('attitude_propagator', {'method': 'mekf_harmonic', 'mekf_harmonic_band_hz': [0.7, 0.25]},
     'harmonic_band_hz'),
    ('fsm_commander', {'magnification': -1.0}, 'magnification'),
    ('fsm_commander', {'dac_coeffs_x': [0.0, 1.0, 0.0, -1.0e9]}, 'dac_coeffs_x'),
    ('fsm_commander', {'target_attitude': [0.0, 0.0, 0.0, 0.0]}, 'target_attitude'),
    ('fsm_commander', {'output': 'laser'}, "'output'"),
    ('fsm_commander', {'max_command_age_s': 0.0}, 'max_command_age_s'),
    ('optical_head', {'fov_half_angle_deg': -1.0}, 'fov_half_angle_deg'),
    ('optical_head', {'mirror_damping': float('nan')}, 'mirror_damping'),
    ('optical_head', {'mirror_bandwidth_hz': float('inf')}, 'mirror_bandwidth_hz'),
    ('optical_head', {'tracking_threshold': 1.0}, 'tracking_threshold'),
    ('optical_head', {'beacon_lab': [float('nan'), 0.0, 0.0]}, 'beacon_lab'),
    ('optical_head', {'plant_file': 'test/data/plant_nan.yaml'},
     'dac_coeffs_x.nominal must be finite'),
    ('optical_head', {'plant_file': 'test/data/plant_bad_stops.yaml'}, 'stop_deg y'),
    ('optical_head', {'plant_file': '/nonexistent/plant.yaml'}, 'cannot read plant file'),
    ('optical_head', {'scenario': 'loop'}, "'scenario'"),
]


def _command(module, overrides):
    cmd = [sys.executable, '-m', f'lct_ff.nodes.{module}', '--ros-args']
    for k, v in overrides.items():
        if isinstance(v, list):
            v = '[' + ','.join(repr(x) for x in v) + ']'
        cmd += ['-p', f'{k}:={v}']
    return cmd


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('params_probe')
    yield ctx
    ctx.close()


NODE_CLASSES = {'adcs_source': 'AdcsSourceNode', 'gyro_driver': 'GyroDriverNode',
                'gyro_calibrator': 'GyroCalibratorNode',
                'attitude_propagator': 'AttitudePropagatorNode',
                'fsm_commander': 'FsmCommanderNode', 'optical_head': 'OpticalHeadNode'}


@pytest.mark.parametrize('module, overrides, needle', BAD_STARTUP,
                         ids=[f'{m}-{next(iter(o))}' for m, o, _ in BAD_STARTUP])
def test_bad_parameter_refused_at_construction(ros, module, overrides, needle):
    # the node class in this process: the same ParameterSet path as a node process, without
    # paying a Python + rclpy start-up per case
    import importlib

    from rclpy.parameter import Parameter

    from lct_ff.ros.params import ParameterStartupError
    cls = getattr(importlib.import_module(f'lct_ff.nodes.{module}'), NODE_CLASSES[module])
    with pytest.raises(ParameterStartupError) as info:
        cls(context=ros.context,
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    assert needle in str(info.value)


@pytest.fixture(scope='module')
def startup_results():
    """One bad start-up per node, all at once, each its own process."""
    first = {}
    for m, o, needle in BAD_STARTUP:
        first.setdefault(m, (o, needle))
    procs = {m: subprocess.Popen(_command(m, o), stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, cwd=ROOT)
             for m, (o, _) in first.items()}
    out = {}
    for m, p in procs.items():
        try:
            _, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            err = 'did not exit: ' + err
        out[m] = (p.returncode, err, first[m][1])
    return out


@pytest.mark.parametrize('module', list(NODE_CLASSES))
def test_bad_parameter_stops_node_process_with_status_2(startup_results, module):
    returncode, stderr, needle = startup_results[module]
    assert returncode == 2, (returncode, stderr[-2000:])
    assert needle in stderr, stderr[-2000:]
    assert f'{module}: error: invalid parameter' in stderr


# (module, refused changes (one at a time), accepted change, params file content)
RUNTIME = [
    ('adcs_source', [{'adcs_rate_hz': 50.0}, {'backend': 'hexapod'}, {'scenario': 'hold'}],
     {'knowledge_noise_rad': 1e-5}),
    ('gyro_driver', [{'rate_hz': 100.0}, {'temperature_rate_hz': -1.0}], None),
    ('gyro_calibrator', [{'mode': 'static'},
                         {'static_c': [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1e-9]}],
     {'static_b_rad_s': [1e-4, 0.0, 0.0]}),
    ('attitude_propagator', [{'method': 'linear'}, {'adcs_max_age_s': 0.0}],
     {'adcs_max_age_s': 3.0}),
    ('fsm_commander', [{'magnification': 2.0}, {'target_attitude': [0.0, 0.0, 0.0, 2.0]}],
     {'target_attitude': [0.0, 0.0, 0.70710678118, 0.70710678118]}),
]


@pytest.mark.parametrize('module, refused, accepted', RUNTIME, ids=[r[0] for r in RUNTIME])
def test_bad_change_at_run_time_is_refused(ros, tmp_path, module, refused, accepted):
    # the hold scenario keeps the sources quiet; 'scenario' itself is read-only
    params = write_params(tmp_path, {'/**': {'scenario': 'hold'}})
    node = NodeProcess(module, [params], log_dir=tmp_path)
    try:
        for change in refused:
            res = ros.set_parameters(module, change, timeout_s=30.0)
            assert not res[0].successful, (change, res[0].reason)
            name = next(iter(change))
            assert name in res[0].reason or 'read-only' in res[0].reason.lower() \
                or 'read only' in res[0].reason.lower(), res[0].reason
        if accepted is not None:
            res = ros.set_parameters(module, accepted, timeout_s=30.0)
            assert res[0].successful, res[0].reason
        assert node.proc.poll() is None, node.output()
    finally:
        assert node.stop(signal.SIGINT) == 0, node.output()


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_shuts_node_down_cleanly(ros, tmp_path, sig):
    node = NodeProcess('attitude_propagator', log_dir=tmp_path)
    ros.wait(lambda: 'attitude_propagator' in ros.node.get_node_names(), 30.0,
             'the propagator to join the graph')
    assert node.stop(sig) == 0, node.output()
    assert 'Traceback' not in node.output()
