"""The drivers layer imports no ROS (only the node glue may, and only lazily)."""
from __future__ import annotations

import subprocess
import sys

from test_layering import PKG, _is_ros_module

# node_backends registers with the nodes (imported inside node processes only); hil scores a
# bench run from ROS messages inside functions
GLUE = {'node_backends'}


def test_importing_drivers_loads_no_ros_module():
    modules = sorted(f'lct_ff.drivers.{p.stem}' for p in (PKG / 'drivers').glob('*.py')
                     if p.stem not in GLUE and p.stem != '__init__')
    assert 'lct_ff.drivers.frames' in modules and 'lct_ff.drivers.hil' in modules
    code = ('import importlib, sys\n'
            f'for m in {modules!r}: importlib.import_module(m)\n'
            'print("\\n".join(sorted(sys.modules)))')
    out = subprocess.run([sys.executable, '-c', code], check=True, capture_output=True,
                         text=True, cwd=PKG.parent).stdout.split()
    loaded = [m for m in out if _is_ros_module(m)]
    assert not loaded, f'drivers pulled in ROS modules: {loaded}'
