"""Start-up: no node module loads scipy at import (figures: scripts/benchmark.py startup).

scipy.signal drags in scipy.stats, interpolate and optimize (about 1 s), any other scipy
subpackage its array-API layer (about 0.5 s); the code that needs them imports them on first
use, and the default gyro model needs no scipy package import at all. Each module is imported in a
fresh interpreter, so nothing imported by another test can hide or fake the result.
"""
import ast
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _node_modules():
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == 'NODES'
                                                for t in node.targets):
            return [e.split('=')[1].split(':')[0].strip() for e in ast.literal_eval(node.value)]
    raise AssertionError('setup.py has no NODES list')


def _heavy_modules_after_import(module):
    code = (f'import sys; import {module}; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] == "scipy"))')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def test_every_node_module_is_listed():
    assert 'lct_ff.nodes.gyro_driver' in _node_modules() and len(_node_modules()) >= 7


@pytest.mark.parametrize('module', _node_modules() + ['lct_ff.cli', 'lct_ff.sim.gyro_model',
                                                      'lct_ff.core.frames'])
def test_import_loads_no_scipy_module(module):
    # scipy.signal ~1 s, scipy.spatial.transform ~0.5 s of CPU: loaded where they are used
    assert _heavy_modules_after_import(module) == []


def _scipy_modules_after(code):
    out = subprocess.run([sys.executable, '-c', code + '; import sys; print(sorted(m for m in '
                          'sys.modules if m.startswith("scipy")))'], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def test_the_default_gyro_model_filters_without_scipy_signal():
    # stored discretisations + lfilter's compiled core: nothing of scipy's package imports
    run = ('import numpy as np; from lct_ff.sim.gyro_model import GyroModelConfig, GyroSensor; '
           's = GyroSensor(GyroModelConfig(), np.random.default_rng(0)); '
           't = np.arange(2000) * 1e-4; s.step(t, np.ones((t.size, 3)))')
    assert _scipy_modules_after(run) == ['scipy.signal._sigtools']
    # another model computes its filters with scipy.signal
    other = run.replace('GyroModelConfig()', 'GyroModelConfig(lowpass_hz=100.0)')
    assert 'scipy.signal' in _scipy_modules_after(other)


def test_the_paper_run_needs_no_scipy_package_import():
    # the paper's two estimators, what `lct-ff simulate --scenario paper` runs by default (the
    # MEKF family comes with --methods; its consistency monitor takes scipy.stats)
    run = ('from dataclasses import replace; from lct_ff.sim.paper import PaperScenario, '
           'run_paper; run_paper(replace(PaperScenario(), duration_s=20.0, '
           'windows_s={"full": (0.0, 20.0)}), methods=("linear", "quaternion"))')
    assert _scipy_modules_after(run) == ['scipy.signal._sigtools']


def test_an_acquisition_campaign_cell_needs_no_scipy_package_import():
    # the gyro knowledge model on the Monte-Carlo's 1 ms grid: a campaign worker would pay
    # the scipy.signal import (about 1 s) on its first cell, once per worker
    run = ('from lct_ff.sim.campaign import parse_spec, run_cell; '
           'c = parse_spec({"experiment": "acquisition", "trials": 1, "fixed": {"hold_s": 1.0}, '
           '"grid": {"fou_half_angle_deg": [0.1]}}).cells()[0]; '
           'r = run_cell(c.to_dict()); assert r["metrics"]["period_s"] > 0, r')
    assert _scipy_modules_after(run) == ['scipy.signal._sigtools']
