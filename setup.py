"""ament_python package lct_ff: feed-forward pointing compensation for laser terminals."""
from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'lct_ff'

# One console entry point per ROS node (installed to lib/lct_ff for `ros2 run`), plus the CLI.
NODES = [
    # 'node_name = lct_ff.nodes.node_module:main',  (added as the nodes land)
    'recorder = lct_ff.nodes.recorder:main',
    'player = lct_ff.nodes.player:main',
    'adcs_source = lct_ff.nodes.adcs_source:main',
    'gyro_driver = lct_ff.nodes.gyro_driver:main',
    'gyro_calibrator = lct_ff.nodes.gyro_calibrator:main',
    'attitude_propagator = lct_ff.nodes.attitude_propagator:main',
    'fsm_commander = lct_ff.nodes.fsm_commander:main',
    'live_bridge = lct_ff.nodes.live_bridge:main',
    'optical_head = lct_ff.nodes.optical_head:main',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['data/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'config', 'scenarios'),
         glob('config/scenarios/*.yaml')),
        (os.path.join('share', package_name, 'config', 'campaigns'),
         glob('config/campaigns/*.yaml')),
        (os.path.join('share', package_name, 'config', 'foxglove'),
         glob('config/foxglove/*.json')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='lct_ff developers',
    maintainer_email='lct-ff@example.org',
    description='Gyro-propagated ADCS attitude and feed-forward FSM commands for laser '
                'communication terminals (ROS 2 Jazzy, rclpy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': ['lct-ff = lct_ff.cli:main'] + NODES,
    },
)
