"""The pure layers (core, sim) never import ROS: checked statically and at run time."""
import ast
from pathlib import Path
import subprocess
import sys

import pytest

PKG = Path(__file__).resolve().parents[1] / 'lct_ff'
PURE_LAYERS = ['core', 'sim']
ROS_PREFIXES = ('rclpy', 'rosidl', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs',
                'ament_index_python', 'launch', 'rmw')


def _is_ros_module(name: str) -> bool:
    top = name.split('.')[0]
    return top.startswith(ROS_PREFIXES) or top.endswith('_msgs') or top.endswith('_srvs')


def _pure_files():
    for layer in PURE_LAYERS:
        yield from sorted((PKG / layer).rglob('*.py'))


@pytest.mark.parametrize('path', list(_pure_files()), ids=lambda p: str(p.relative_to(PKG)))
def test_pure_layer_has_no_ros_import(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            assert not _is_ros_module(name), f'{path}:{node.lineno} imports {name}'


def test_importing_pure_layers_loads_no_ros_module():
    modules = [f'lct_ff.{p.relative_to(PKG).with_suffix("").as_posix().replace("/", ".")}'
               for p in _pure_files()]
    modules = [m.removesuffix('.__init__') for m in modules]
    code = ('import importlib, sys\n'
            f'for m in {modules!r}: importlib.import_module(m)\n'
            'print("\\n".join(sorted(sys.modules)))')
    out = subprocess.run([sys.executable, '-c', code], check=True, capture_output=True,
                         text=True, cwd=PKG.parent).stdout.split()
    loaded = [m for m in out if _is_ros_module(m)]
    assert not loaded, f'pure layers pulled in ROS modules: {loaded}'


def test_detector_recognises_ros_modules():
    assert _is_ros_module('rclpy.node')
    assert _is_ros_module('geometry_msgs.msg')
    assert not _is_ros_module('numpy')
    assert not _is_ros_module('scipy.signal')
