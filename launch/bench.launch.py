# ruff: noqa: I001  (ruff takes the launch/ directory for the first-party launch package)
"""The simulated bench graph on a full ROS 2 install: ``ros2 launch lct_ff bench.launch.py``.

Starts the same six nodes as ``lct-ff bench`` (each its own process; the optical head emulator
runs the as-built plant of config/plant.yaml and reads none of the commander's parameters, as
in ``lct-ff bench``) with the same parameter files: ``config/<node>.yaml`` of each node, then
``config/bench.yaml`` (shared values and per-node overrides), then the calibration that
``bench: calibration_file`` names (config/bench_calibration.yaml: the gyro's static ``static_c``,
``static_b_rad_s`` and the commander's ``fsm_from_body``, fitted by ``lct-ff calibrate bench``),
then the common epoch. This file reads the calibration itself, as YAML, because the launch
process need not be able to import lct_ff; ``lct-ff bench`` also checks that the file was made
for these devices (the launch does not), and both stop when it is missing. Arguments:

- ``epoch_ns``: the common epoch of the simulated motion shared by ``adcs_source`` and
  ``gyro_driver`` (default: the next whole second at least 5 s after launch, computed here, so
  that the nodes have started and discovered each other before the first sample);
- ``rate_hz``: gyro and reference rate (default 200.0);
- ``use_sim_time``: follow ``/clock`` (replay).

The managed (lifecycle) nodes, :data:`MANAGED`, start with ``autostart`` false and are brought
up here as ``lct-ff bench`` does: each is configured as soon as its lifecycle service answers,
and activated once that configure has succeeded (a failed configure, a device absent, leaves it
unconfigured, saying why in its log). A later ``ros2 lifecycle set /fsm_commander deactivate``
stays in force: only the first configure triggers an activation.

The list below must match ``lct_ff.bench.GRAPH`` (a test checks it).
"""
import os
import time

import yaml

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue
from lifecycle_msgs.msg import Transition

#: (executable, parameter files under config/), in data-flow order, as lct_ff.bench.GRAPH
NODES = [
    ('adcs_source', ['adcs_source.yaml']),
    ('gyro_driver', ['gyro_driver.yaml']),
    ('gyro_calibrator', ['calibration.yaml', 'gyro_calibrator.yaml']),
    ('attitude_propagator', ['attitude_propagator.yaml']),
    ('fsm_commander', ['fsm.yaml', 'fsm_commander.yaml']),
    ('optical_head', ['optical_head.yaml']),
]

#: the nodes that declare ``epoch_ns`` (the simulated motion's time origin)
EPOCH_NODES = ('adcs_source', 'gyro_driver', 'optical_head')

#: the lifecycle nodes of NODES (lct_ff.bench.GRAPH's ``managed``)
MANAGED = ('adcs_source', 'gyro_driver', 'fsm_commander')

#: the nodes a bench calibration file configures, and what it sets in each
#: (lct_ff.bench.calibration.CALIBRATED; a test checks it)
CALIBRATED = {'gyro_calibrator': ('static_c', 'static_b_rad_s'),
              'fsm_commander': ('fsm_from_body',)}


def _calibration(config: str) -> dict:
    """``{node: {param: value}}`` of the calibration file ``bench.yaml`` names."""
    with open(os.path.join(config, 'bench.yaml')) as f:
        bench = (yaml.safe_load(f).get('bench') or {}).get('ros__parameters') or {}
    name = bench.get('calibration_file')
    if not name:
        return {}
    path = name if os.path.isabs(name) else os.path.join(config, name)
    if not os.path.isfile(path):
        raise RuntimeError(f'calibration file {path} (bench.yaml: calibration_file) does not '
                           'exist: make it with `lct-ff calibrate bench`')
    with open(path) as f:
        data = yaml.safe_load(f) or {}
    out = {}
    for node, keys in CALIBRATED.items():
        got = (data.get(node) or {}).get('ros__parameters') or {}
        missing = [k for k in keys if k not in got]
        if missing:
            raise RuntimeError(f'calibration file {path}: {node} lacks {", ".join(missing)}')
        out[node] = {k: got[k] for k in keys}
    return out


def _change(node, transition_id):
    return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                       transition_id=transition_id))


def generate_launch_description():
    config = os.path.join(get_package_share_directory('lct_ff'), 'config')
    default_epoch = (time.time_ns() // 1_000_000_000 + 6) * 1_000_000_000
    args = [
        DeclareLaunchArgument('epoch_ns', default_value=str(default_epoch),
                              description='common epoch of the simulated motion (ns)'),
        DeclareLaunchArgument('rate_hz', default_value='200.0',
                              description='gyro and reference rate (Hz)'),
        DeclareLaunchArgument('use_sim_time', default_value='false'),
    ]
    epoch = ParameterValue(LaunchConfiguration('epoch_ns'), value_type=int)
    rate = ParameterValue(LaunchConfiguration('rate_hz'), value_type=float)
    sim_time = ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool)
    calibration = _calibration(config)
    nodes = []
    for name, files in NODES:
        params = [os.path.join(config, f) for f in files]
        params.append(os.path.join(config, 'bench.yaml'))
        if name in calibration:
            params.append(calibration[name])
        extra = {'use_sim_time': sim_time}
        if name in EPOCH_NODES:
            extra['epoch_ns'] = epoch
        if name in ('gyro_driver', 'optical_head'):
            extra['rate_hz'] = rate
        if name == 'adcs_source':
            extra['reference_rate_hz'] = rate
        if name not in MANAGED:
            params.append(extra)
            nodes.append(Node(package='lct_ff', executable=name, name=name, output='screen',
                              parameters=params, emulate_tty=True))
            continue
        extra['autostart'] = False
        params.append(extra)
        node = LifecycleNode(package='lct_ff', executable=name, name=name, namespace='',
                             output='screen', parameters=params, emulate_tty=True)
        nodes += [
            node,
            # activate after the first successful configure only (handle_once): a user's
            # later deactivate / cleanup + configure is not undone
            RegisterEventHandler(OnStateTransition(
                target_lifecycle_node=node, start_state='configuring', goal_state='inactive',
                entities=[_change(node, Transition.TRANSITION_ACTIVATE)], handle_once=True)),
            _change(node, Transition.TRANSITION_CONFIGURE),
        ]
    return LaunchDescription(args + nodes)
