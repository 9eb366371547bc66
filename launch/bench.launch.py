# ruff: noqa: I001  (ruff takes the launch/ directory for the first-party launch package)
"""The simulated bench graph on a full ROS 2 install: ``ros2 launch lct_ff bench.launch.py``.

Starts the same six nodes as ``lct-ff bench`` (each its own process; the optical head emulator
with its own FSM chain defaults, config/fsm.yaml's, where ``lct-ff bench`` copies the
commander's) with the same parameter files: ``config/<node>.yaml`` of each node, then
``config/bench.yaml`` (shared values and per-node overrides), then the common epoch. Arguments:

- ``epoch_ns``: the common epoch of the simulated motion shared by ``adcs_source`` and
  ``gyro_driver`` (default: the next whole second at least 5 s after launch, computed here, so
  that the nodes have started and discovered each other before the first sample);
- ``rate_hz``: gyro and reference rate (default 200.0);
- ``use_sim_time``: follow ``/clock`` (replay).

The list below must match ``lct_ff.bench.GRAPH`` (a test checks it).
"""
import os
import time

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

#: (executable, parameter files under config/), in data-flow order, as lct_ff.bench.GRAPH
NODES = [
    ('adcs_source', ['adcs_source.yaml']),
    ('gyro_driver', ['gyro_driver.yaml']),
    ('gyro_calibrator', ['calibration.yaml', 'gyro_calibrator.yaml']),
    ('attitude_propagator', ['attitude_propagator.yaml']),
    ('fsm_commander', ['fsm.yaml', 'fsm_commander.yaml']),
    ('optical_head', ['optical_head.yaml']),
]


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
    nodes = []
    for name, files in NODES:
        params = [os.path.join(config, f) for f in files]
        params.append(os.path.join(config, 'bench.yaml'))
        extra = {'epoch_ns': epoch, 'use_sim_time': sim_time}
        if name in ('gyro_driver', 'optical_head'):
            extra['rate_hz'] = rate
        if name == 'adcs_source':
            extra['reference_rate_hz'] = rate
        params.append(extra)
        nodes.append(Node(package='lct_ff', executable=name, name=name, output='screen',
                          parameters=params, emulate_tty=True))
    return LaunchDescription(args + nodes)
