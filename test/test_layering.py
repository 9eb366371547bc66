"""The pure packages never import ROS: checked statically and at run time, package by package.

core, sim, drivers and bag run in processes without rclpy (offline tools, the emulators, the
bag reader). Only the node glue of a package may reach ROS, and only lazily: those modules are
listed in ``GLUE`` and left out of both checks.
"""
import ast
import inspect
import json
from pathlib import Path
import subprocess
import sys

import pytest

PKG = Path(__file__).resolve().parents[1] / 'lct_ff'
PURE_PACKAGES = ['core', 'sim', 'drivers', 'bag']
# drivers.node_backends registers the hardware backends with the nodes; it is imported only
# inside a node process (drivers.hil reads ROS messages too, but through lct_ff.nodes, lazily)
GLUE = {'drivers/node_backends.py'}
ROS_PREFIXES = ('rclpy', 'rosidl', 'rcl_interfaces', 'builtin_interfaces', 'rosgraph_msgs',
                'ament_index_python', 'launch', 'rmw')


def _is_ros_module(name: str) -> bool:
    top = name.split('.')[0]
    return top.startswith(ROS_PREFIXES) or top.endswith('_msgs') or top.endswith('_srvs')


def _pure_files(package: str) -> list[Path]:
    return [p for p in sorted((PKG / package).rglob('*.py'))
            if p.relative_to(PKG).as_posix() not in GLUE]


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix('').as_posix().replace('/', '.')
    return rel.removesuffix('.__init__')


# Imports the modules one by one in a fresh interpreter and prints, as JSON, every ROS module
# that got loaded and, for each top-level one, the chain of lct_ff imports (module:line, outer
# first) that was running when it was first asked for: the culprit, even when it is reached
# through another package.
_PROBE = '''
import importlib, json, sys
ROS_PREFIXES = {prefixes!r}
{detector}
culprits = {{}}

class Spy:
    def find_spec(self, name, path=None, target=None):
        if _is_ros_module(name) and name.split('.')[0] not in culprits:
            chain, f = [], sys._getframe(1)
            while f is not None:
                if f.f_globals.get('__name__', '').startswith('lct_ff'):
                    chain.insert(0, f'{{f.f_globals["__name__"]}}:{{f.f_lineno}}')
                f = f.f_back
            culprits[name.split('.')[0]] = ' -> '.join(chain) or '?'
        return None

sys.meta_path.insert(0, Spy())
for m in {modules!r}:
    importlib.import_module(m)
print(json.dumps({{'loaded': sorted(m for m in sys.modules if _is_ros_module(m)),
                  'culprits': culprits}}))
'''


@pytest.mark.parametrize('path', [p for pkg in PURE_PACKAGES for p in _pure_files(pkg)],
                         ids=lambda p: str(p.relative_to(PKG)))
def test_pure_module_has_no_ros_import(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            assert not _is_ros_module(name), f'{path}:{node.lineno} imports {name}'


@pytest.mark.parametrize('package', PURE_PACKAGES, ids=lambda p: f'lct_ff.{p}')
def test_importing_pure_package_loads_no_ros_module(package):
    modules = [_module_name(p) for p in _pure_files(package)]
    code = _PROBE.format(prefixes=ROS_PREFIXES, detector=inspect.getsource(_is_ros_module),
                         modules=modules)
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=PKG.parent)
    assert proc.returncode == 0, f'importing lct_ff.{package} failed:\n{proc.stderr}'
    report = json.loads(proc.stdout.splitlines()[-1])
    assert not report['loaded'], (
        f'lct_ff.{package} pulled in ROS modules: '
        + ', '.join(f'{ros} (first imported from {where})'
                    for ros, where in sorted(report['culprits'].items()))
        + f'; all loaded: {report["loaded"]}')


def test_every_pure_module_is_checked():
    modules = {_module_name(p) for pkg in PURE_PACKAGES for p in _pure_files(pkg)}
    assert {'lct_ff.core', 'lct_ff.core.quaternion', 'lct_ff.sim.truth', 'lct_ff.drivers',
            'lct_ff.drivers.frames', 'lct_ff.drivers.hil', 'lct_ff.drivers.emulators',
            'lct_ff.bag.reader'} <= modules
    assert 'lct_ff.drivers.node_backends' not in modules
    assert all((PKG / g).is_file() for g in GLUE)


def test_detector_recognises_ros_modules():
    assert _is_ros_module('rclpy.node')
    assert _is_ros_module('geometry_msgs.msg')
    assert _is_ros_module('std_srvs.srv')
    assert not _is_ros_module('numpy')
    assert not _is_ros_module('scipy.signal')
    assert not _is_ros_module('mcap_ros2.decoder')      # the pure-Python MCAP decoder
