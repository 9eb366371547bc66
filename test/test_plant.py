"""The as-built optical plant (lct_ff.sim.plant) against the commander's chain (lct_ff.core.fsm).

Two derivations of the same optics: with every true value at its nominal one they must agree to
a DAC code's rounding over the whole mechanical range; with the default tolerances they differ by
what the tolerances predict to first order. The plant may not import the commander's code.
"""
import ast
import copy
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
import yaml

from lct_ff.core import fsm as F
from lct_ff.errors import LctFfError
from lct_ff.sim import plant as P

ROOT = Path(__file__).resolve().parents[1]
#: the plant's code, and the optical head that runs it (emulator core and node): none of it may
#: reach the commander's chain
PLANT_MODULES = ('lct_ff/sim/plant.py', 'lct_ff/sim/optical_head.py', 'lct_ff/sim/qpd.py',
                 'lct_ff/nodes/optical_head.py')


@pytest.fixture(scope='module')
def spec():
    return P.load_plant()


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f'{node.module}.{a.name}' for a in node.names)
    return out


@pytest.mark.parametrize('rel', PLANT_MODULES)
def test_plant_code_imports_nothing_from_the_commander(rel):
    bad = {m for m in _imports(ROOT / rel) if m == 'lct_ff.core.fsm'
           or m.startswith('lct_ff.core.fsm.')}
    assert not bad, f'{rel} imports the commander chain: {sorted(bad)}'


@pytest.mark.parametrize('module', ['lct_ff.sim.plant', 'lct_ff.sim.optical_head',
                                    'lct_ff.nodes.optical_head'])
def test_importing_the_plant_loads_no_commander_module(module):
    # also through what they import (the transitive closure a reader of one file cannot see)
    code = (f'import sys, {module}; '
            'print(sorted(m for m in sys.modules if m.startswith("lct_ff.core.fsm")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=ROOT, env={'PYTHONPATH': str(ROOT), 'PATH': '/usr/bin:/bin'},
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '[]'


def test_plant_nominal_is_the_commanders_nominal(spec):
    """config/plant.yaml's nominal values are config/fsm.yaml's (the commander's knowledge)."""
    fsm = yaml.safe_load((ROOT / 'config' / 'fsm.yaml').read_text())['fsm_commander'][
        'ros__parameters']
    for k, v in spec.nominal_chain_params().items():
        assert np.allclose(v, fsm[k], rtol=0, atol=1e-9), k


def _exa_grid(n=81):
    g = np.linspace(-0.06, 0.06, n)    # beyond the ±5 deg mechanical range: clamped commands
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


@pytest.mark.parametrize('dac_round, tol', [(False, 1e-13), (True, 1e-6)])
def test_ideal_plant_agrees_with_the_chain_over_the_whole_range(spec, dac_round, tol):
    cfg = F.FsmChainConfig(dac_round=dac_round)
    mech, _ = F.optical_exa_to_mech(_exa_grid(), cfg)
    dac, mech, _ = F._dac_stage(mech, cfg)
    assert np.isclose(np.abs(mech).max(), cfg.theta_mech_max_rad)   # the range is covered
    ideal = spec.ideal()
    got = P.optical_angles(ideal, P.mech_from_codes(ideal, dac))
    want = F.mech_to_optical_exa(mech, cfg)
    # rounding to a whole code: at most half a code through the steepest gain (2/M, x axis)
    assert np.abs(got - want).max() <= tol
    if dac_round:
        assert np.abs(got - want).max() > 1e-8       # the rounding shows: the test can fail


def test_ideal_plant_points_at_the_beacon_with_ideal_knowledge(spec):
    """Pitch and yaw of the FSM frame (no roll about the beam): the chain nulls the error."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(3)
    rv = rng.uniform(-1, 1, (3000, 3)) * math.radians(1.2)
    rv[:, 0] = 0.0                              # body x is the beam axis of the Eq 10 map
    q = Rotation.from_rotvec(rv).as_quat()
    cfg = F.FsmChainConfig()
    cmd = F.feed_forward_batch(cfg, np.arange(q.shape[0]) * 1.0, q, F.np.array(
        [0.0, 0.0, 0.0, 1.0]))
    assert not np.any(cmd.limits)
    assert np.abs(cmd.theta_mech_rad).max() > math.radians(4.0)
    ideal = spec.ideal()
    mech = P.mech_from_codes(ideal, cmd.dac)
    res = P.residual_rad(ideal, q, mech, P.rest_beacon_lab(ideal))
    assert res.max() <= 1e-6
    off = P.spot_offset(ideal, q, mech, P.rest_beacon_lab(ideal))
    assert np.allclose(np.hypot(off[:, 0], off[:, 1]), res, atol=1e-9)


def _first_order(spec, true, dac):
    """Predicted ex-aperture change (true − nominal, relative to the rest codes) from the DAC
    polynomial, magnification and distortion tolerances, by first-order formulas."""
    cfg = F.FsmChainConfig(dac_round=False)
    nom = spec.nominal
    c_nom = np.array([nom['dac_coeffs_x'], nom['dac_coeffs_y']])
    dc = true.coeffs - c_nom
    th = F.mech_from_dac(dac, c_nom, math.radians(5.3))
    dp = dc[:, 0] + th * (dc[:, 1] + th * (dc[:, 2] + th * dc[:, 3]))
    slope = c_nom[:, 1] + th * (2 * c_nom[:, 2] + 3 * c_nom[:, 3] * th)
    dth = -dp / slope                          # p_true(θ + δθ) = code
    h = 1e-7
    jac = np.stack([(F.mech_to_optical_exa(th + h * np.eye(2)[j], cfg)
                     - F.mech_to_optical_exa(th - h * np.eye(2)[j], cfg)) / (2 * h)
                    for j in range(2)], -1)    # (N, 2 out, 2 in)
    phi = F.mech_to_optical_exa(th, cfg)
    m_nom = float(nom['magnification'])
    d_mech = np.einsum('nij,nj->ni', jac, dth)
    d_mag = -phi * (true.magnification - m_nom) / m_nom
    d_dist = phi * true.distortion_per_rad2 * np.sum((m_nom * phi) ** 2, -1, keepdims=True)
    return d_mech + d_mag + d_dist


def test_as_built_plant_differs_by_what_the_tolerances_predict(spec):
    only = copy.deepcopy(dict(spec.fixed))
    for k in ('mounting_deg', 'fold_angle_deg', 'non_orthogonality_deg', 'stop_deg'):
        only[k] = spec.nominal[k]              # the geometric terms apart (tested below)
    partial = P.PlantSpec(spec.nominal, spec.tolerance, only, spec.exact).draw()
    cfg = F.FsmChainConfig(dac_round=False)
    mech, _ = F.optical_exa_to_mech(_exa_grid(41), cfg)
    dac = F.dac_from_mech(mech, cfg.dac_coeffs)
    rest = np.array(partial.rest_codes)
    got = (P.optical_angles(partial, P.mech_from_codes(partial, dac))
           - P.optical_angles(partial, P.mech_from_codes(partial, rest))
           - F.mech_to_optical_exa(mech, cfg))
    want = _first_order(spec, partial, dac) - _first_order(spec, partial, rest[None])
    scale = np.abs(want).max()
    assert scale > 20e-6                        # the tolerances matter at the 10 µrad level
    assert np.abs(got - want).max() <= 0.03 * scale
    # the geometric terms of the full draw: the y hinge's lean ε turns a y deflection into an
    # x one, δφx = (2/M) ε δy to first order; the fold angle's error δs changes the y gain by
    # δs·tan s (and tilts the beam, which the rest alignment removes)
    true = spec.draw()
    full = (P.optical_angles(true, P.mech_from_codes(true, dac))
            - P.optical_angles(true, P.mech_from_codes(true, rest))
            - F.mech_to_optical_exa(mech, cfg))
    geo = full - got
    th = P.mech_from_codes(true, dac)
    pred_x = 2.0 / true.magnification * true.non_orthogonality_rad * th[:, 1]
    assert np.abs(pred_x).max() > 1e-6
    assert np.abs(geo[:, 0] - pred_x).max() <= 0.05 * np.abs(pred_x).max()
    ds = true.fold_angle_rad - true.fold_angle_nominal_rad
    phi_y = np.abs(F.mech_to_optical_exa(mech, cfg)[:, 1]).max()
    assert np.abs(geo[:, 1]).max() <= 4 * abs(ds) * phi_y


def test_mounting_misalignment_is_a_rotation_of_the_optical_frame(spec):
    """A mounting R_mis sees the lab as the ideal mount would at the attitude turned by it."""
    from lct_ff.core.quaternion import attitude_matrix, quat_from_attitude_matrix
    true = spec.draw()
    ideal = true.with_(mounting_rad=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(5)
    from scipy.spatial.transform import Rotation
    q = Rotation.from_rotvec(rng.normal(size=(50, 3)) * 0.01).as_quat()
    mech = rng.uniform(-0.05, 0.05, (50, 2))
    b = P.rest_beacon_lab(true)
    t = np.asarray(true.axis_map, float)
    r_mis = true.opt_from_body @ t.T
    lam2 = t.T @ r_mis @ t @ attitude_matrix(q)
    q2 = quat_from_attitude_matrix(lam2)
    assert np.allclose(P.spot_offset(true, q, mech, b), P.spot_offset(ideal, q2, mech, b),
                       atol=1e-13)
    assert np.degrees(np.abs(true.mounting_rad)).max() > 0.05     # a real misalignment


def test_mech_from_codes_clips_at_the_stops(spec):
    p = spec.draw()
    got = P.mech_from_codes(p, np.array([[0.0, 65535.0], [-1e9, 1e9]]))
    assert np.allclose(np.abs(got), np.array([p.stop_rad, p.stop_rad]), atol=0)


def test_the_draw_is_deterministic_and_seeded(spec):
    assert spec.draw() == P.load_plant().draw()
    other = P.PlantSpec(spec.nominal, spec.tolerance, spec.fixed, {**spec.exact, 'seed': 21})
    assert other.draw() != spec.draw()
    assert other.draw().fingerprint() != spec.draw().fingerprint()


def _plant_block():
    return yaml.safe_load((ROOT / 'config' / 'plant.yaml').read_text())['plant']


@pytest.mark.parametrize('edit, needle', [
    (lambda b: b['dac_coeffs_x'].__setitem__('nominal', [32768.0, float('nan'), 0, 0]),
     'dac_coeffs_x.nominal must be finite'),
    (lambda b: b['magnification'].__setitem__('tolerance', float('inf')),
     'magnification.tolerance must be finite'),
    (lambda b: b['dac_coeffs_y'].__setitem__('nominal', [32768.0, 343774.677, 0.0, -3e7]),
     'dac_coeffs_y'),
    (lambda b: b['dac_coeffs_x'].__setitem__('tolerance', [20.0, 1031.3, 2000.0, 2.5e7]),
     'non-monotonic'),
    (lambda b: b['stop_deg'].__setitem__('tolerance', [0.5, 0.05]),
     'stop_deg x'),
    (lambda b: b['stop_deg'].__setitem__('nominal', [5.3, 4.9]), 'stop_deg y'),
    (lambda b: b['mounting_deg'].__setitem__('tolerance', [0.2, -0.1, 0.2]),
     'mounting_deg.tolerance must be >= 0'),
    (lambda b: b.pop('fold_angle_deg'), 'missing plant parameter(s) fold_angle_deg'),
    (lambda b: b.__setitem__('magnificaton', 5.0), 'unknown plant parameter(s) magnificaton'),
    (lambda b: b.__setitem__('axis_map', [1, 0, 0, 0, 1, 0, 0, 0, -1]), 'axis_map'),
    (lambda b: b['dac_coeffs_x'].__setitem__('nominal', [62768.0, 343774.677, 0.0, -1.5e6]),
     'outside the DAC range'),
])
def test_bad_plant_files_name_the_parameter(edit, needle):
    block = _plant_block()
    edit(block)
    with pytest.raises(LctFfError, match=None) as exc:
        P.plant_spec_from_dict(block, 'test.yaml')
    assert needle in str(exc.value), str(exc.value)
