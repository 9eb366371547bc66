"""The as-built optical plant: where a DAC code really points the beam (no code of the commander).

The feed-forward commander (:mod:`lct_ff.core.fsm`) turns a pointing error into DAC codes with a
*nominal* model of the terminal (Eq 10-18). This module is the terminal itself, as built: its own
derivation of the same physics, with true parameters that differ from the nominal ones by stated
tolerances (config/plant.yaml). It imports nothing from ``lct_ff.core.fsm`` (a test enforces it),
so an error in the commander's chain, its parameters or its calibration shows up as a pointing
residual instead of cancelling.

Derivation (all vectors, per sample, broadcasting over leading axes)
--------------------------------------------------------------------
1. **DAC → mechanical angle.** Each axis's actuator settles where its true polynomial
   ``p_true(θ) = a0 + a1 θ + a2 θ² + a3 θ³`` equals the code (the Eq 18 form with the as-built
   gain, offset and cubic coefficients). The plant inverts it numerically on its own: a dense
   table of ``p_true`` over the mechanical stops, linear interpolation, then Newton steps. An
   angle beyond a stop is held at the stop.
2. **Mirror normal.** The mount sets the mirror at the fold angle ``s`` about the mirror-frame x
   axis; the x actuator turns it by ``δx`` about that same (fixed) hinge; the y actuator turns it
   by ``δy`` about the mirror's own y hinge, which the x stage carries and which leans by the
   non-orthogonality ``ε`` from the ideal y axis (a rotation of the hinge by ``ε`` about the
   mirror normal at rest). Rodrigues rotations of the rest normal ``ẑ``:
   ``n = R(x̂, s + δx) R(h_y, δy) ẑ`` with ``h_y = R(ẑ, ε) ŷ``.
3. **Reflection.** The internal beam arrives along ``d = +z`` of the mirror frame and leaves as
   ``r = d − 2 (d·n) n`` (the law of reflection as a vector).
4. **Telescope.** The telescope's axis is the beam reflected by the *nominal* mount at rest,
   ``a = reflect(d, R(x̂, s_nom) ẑ)``; its y axis is antiparallel to the mirror's x hinge
   (``e_y = −x̂``) and ``e_x = e_y × a``. The internal angles are the beam's direction-cosine
   angles in that frame, ``θ_int = [asin(r·e_x), asin(r·e_y)]``; the telescope is an angular
   magnification ``M`` with a small radial distortion ``k``: the ex-aperture angles are
   ``φ = θ_int (1 + k |θ_int|²) / M``, and the line of sight leaves along
   ``ℓ = Rx(φx) Ry(φy) ẑ`` of the optical (FSM) frame — the per-axis angular magnification the
   commander's Eq 11 assumes, ex-aperture angles read as a two-axis gimbal. A fold angle off its
   nominal value tilts the beam off the telescope axis (a boresight offset).
5. **Mounting.** The optical frame is fixed to the body by ``R_opt_from_body = R_mis T`` (body
   coordinates into optical coordinates): ``T`` the nominal signed axis permutation
   (Eq 10's role), ``R_mis = Rx(α) Ry(β) Rz(γ)`` the as-built misalignment (the Table 3 angles'
   convention). The beacon, fixed in the lab, is at ``v = R_opt_from_body Λ(q_true) b_lab``.
6. **Spot.** The QPD shares the steered path: the spot offset is the beacon seen from the line of
   sight, the gimbal angles of ``R(φ)ᵀ v`` (zero when the beam points at the beacon, ``x, y`` the
   extra ex-aperture steering that would centre it); the residual is the angle between ``ℓ`` and
   ``v``, ``atan2(|ℓ × v|, ℓ·v)``.

:class:`PlantSpec` holds the nominal values and tolerances read from a plant file, and draws the
true parameters (:class:`PlantParams`) from them deterministically (uniform within ± tolerance
from ``seed``; a ``true`` entry fixes a value). :func:`load_plant` reads and validates a file; a
bad one raises :class:`lct_ff.errors.LctFfError` naming the parameter.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
import functools
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from lct_ff.core.quaternion import _attitude_matrix
from lct_ff.errors import LctFfError

__all__ = ['PLANT_KEYS', 'PlantParams', 'PlantSpec', 'beacon_optical', 'default_plant_file',
           'load_plant', 'los_optical', 'mech_from_codes', 'mirror_normal_true',
           'optical_angles', 'plant_spec_from_dict', 'residual_rad', 'rest_beacon_lab',
           'beacon_lab_at_offset', 'spot_offset']

DEG = math.pi / 180.0

#: the toleranced parameters of a plant file, in the order their deviations are drawn, with
#: their shapes and units (deg where the name says so)
PLANT_KEYS = {
    'mounting_deg': (3,),            # [α, β, γ] of R_mis, Rx Ry Rz
    'fold_angle_deg': (),
    'non_orthogonality_deg': (),
    'magnification': (),
    'distortion_per_rad2': (),
    'dac_coeffs_x': (4,),
    'dac_coeffs_y': (4,),
    'stop_deg': (2,),
}
#: the exact (untoleranced) entries of a plant file
EXACT_KEYS = ('axis_map', 'dac_min', 'dac_max', 'rated_range_deg', 'seed')


def default_plant_file() -> Path:
    """``config/plant.yaml`` of the checkout, else the installed one: ``share/lct_ff/config``
    of the prefix the package is installed in (a venv's pip install or a colcon install:
    ``<prefix>/lib/pythonX.Y/site-packages/lct_ff/sim/plant.py``)."""
    here = Path(__file__).resolve()
    checkout = here.parents[2] / 'config' / 'plant.yaml'
    if checkout.is_file():
        return checkout
    return here.parents[5] / 'share' / 'lct_ff' / 'config' / 'plant.yaml'


# --------------------------------------------------------------------------------------------
# small vector helpers (own forms: nothing shared with the commander)
# --------------------------------------------------------------------------------------------
def _rodrigues(axis, angle, v):
    """Rotate ``v`` (..., 3) by ``angle`` (...,) rad about unit ``axis`` (..., 3), right hand."""
    axis = np.asarray(axis, float)
    v = np.asarray(v, float)
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    k_dot_v = np.sum(axis * v, axis=-1, keepdims=True)
    return v * c + np.cross(axis, v) * s + axis * k_dot_v * (1.0 - c)


def _rot(axis: int, angle: float) -> np.ndarray:
    """Matrix of a right-hand rotation of a vector by ``angle`` about coordinate ``axis``."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def _gimbal_angles(w):
    """Angles ``[φx, φy]`` with ``Rx(φx) Ry(φy) ẑ = w`` (w unit, (..., 3))."""
    w = np.asarray(w, float)
    return np.stack([np.arctan2(-w[..., 1], w[..., 2]),
                     np.arcsin(np.clip(w[..., 0], -1.0, 1.0))], -1)


def _gimbal_vector(phi):
    """``Rx(φx) Ry(φy) ẑ`` for angles (..., 2)."""
    px, py = phi[..., 0], phi[..., 1]
    return np.stack([np.sin(py), -np.sin(px) * np.cos(py), np.cos(px) * np.cos(py)], -1)


def _gimbal_back(phi, v):
    """``(Rx(φx) Ry(φy))ᵀ v``: ``v`` (..., 3) in the frame steered by ``φ`` (..., 2)."""
    px, py = phi[..., 0], phi[..., 1]
    cx, sx, cy, sy = np.cos(px), np.sin(px), np.cos(py), np.sin(py)
    x1, y1, z1 = v[..., 0], cx * v[..., 1] + sx * v[..., 2], -sx * v[..., 1] + cx * v[..., 2]
    return np.stack([cy * x1 - sy * z1, y1, sy * x1 + cy * z1], -1)


# --------------------------------------------------------------------------------------------
# the true parameters
# --------------------------------------------------------------------------------------------
def _signed_permutation(name, value) -> tuple:
    try:
        m = np.asarray(value, float).reshape(3, 3)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be 9 numbers (3x3 row-major), got {value!r}') from None
    if not (np.all(np.isin(m, (-1.0, 0.0, 1.0))) and np.all(np.abs(m).sum(0) == 1)
            and np.all(np.abs(m).sum(1) == 1) and round(np.linalg.det(m)) == 1):
        raise LctFfError(f'{name} must be a proper signed permutation (one ±1 per row and '
                         f'column, det +1), got {value!r}')
    return tuple(tuple(int(v) for v in row) for row in m)


def _finite_array(name, value, shape) -> np.ndarray:
    try:
        a = np.asarray(value, float)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be numbers of shape {shape}, got {value!r}') from None
    if a.shape != shape:
        raise LctFfError(f'{name} must have shape {shape or "()"} (got {a.shape}): {value!r}')
    if not np.all(np.isfinite(a)):
        raise LctFfError(f'{name} must be finite, got {value!r}')
    return a


@dataclass(frozen=True)
class PlantParams:
    """The true as-built parameters of the optical plant (frozen, validated).

    Parameters
    ----------
    axis_map : 3x3 signed permutation
        Nominal optical-from-body axes ``T`` (rows: optical x, y, z; columns: body x, y, z).
    mounting_rad : 3 floats
        As-built misalignment ``[α, β, γ]`` of ``R_mis = Rx(α) Ry(β) Rz(γ)`` (rad).
    fold_angle_rad, fold_angle_nominal_rad : float
        True fold angle of the mirror mount, and the nominal one that sets the telescope axis.
    non_orthogonality_rad : float
        Lean ``ε`` of the y hinge from the ideal y axis (rad).
    magnification : float
        True telescope angular magnification ``M`` (> 0).
    distortion_per_rad2 : float
        Radial distortion ``k``: ``φ = θ_int (1 + k |θ_int|²) / M``.
    dac_coeffs : (2, 4)
        True polynomial ``[a0, a1, a2, a3]`` per axis (rows x, y): code = Σ a_k θ^k, θ in rad.
    dac_min, dac_max : float
        The DAC's code range.
    stop_rad : 2 floats
        Mechanical stops per axis (rad): the mirror never turns further.
    rest_codes : 2 floats
        Codes at which the mirror was aligned on the beacon (the nominal zero-angle codes): the
        default beacon is the line of sight there at the identity attitude.
    """

    axis_map: tuple = ((0, 0, 1), (0, 1, 0), (-1, 0, 0))
    mounting_rad: tuple = (0.0, 0.0, 0.0)
    fold_angle_rad: float = 45.0 * DEG
    fold_angle_nominal_rad: float = 45.0 * DEG
    non_orthogonality_rad: float = 0.0
    magnification: float = 5.0
    distortion_per_rad2: float = 0.0
    dac_coeffs: tuple = ((32768.0, 343774.677, 0.0, -1.5e6), (32768.0, 343774.677, 0.0, -1.5e6))
    dac_min: float = 0.0
    dac_max: float = 65535.0
    stop_rad: tuple = (5.3 * DEG, 5.3 * DEG)
    rest_codes: tuple = (32768.0, 32768.0)

    def __post_init__(self):
        object.__setattr__(self, 'axis_map', _signed_permutation('axis_map', self.axis_map))
        mnt = _finite_array('mounting_deg', self.mounting_rad, (3,))
        if np.any(np.abs(mnt) > 5.0 * DEG):
            raise LctFfError(f'mounting_deg must be a small misalignment (|angle| <= 5 deg), '
                             f'got {np.degrees(mnt).tolist()} deg')
        object.__setattr__(self, 'mounting_rad', tuple(float(v) for v in mnt))
        for name in ('fold_angle_rad', 'fold_angle_nominal_rad'):
            s = float(_finite_array(name.replace('_rad', '_deg'), getattr(self, name), ()))
            if not 10.0 * DEG < s < 80.0 * DEG:
                raise LctFfError(f'{name.replace("_rad", "_deg")} must be within (10, 80) deg '
                                 f'(a fold mirror), got {math.degrees(s):.4f} deg')
            object.__setattr__(self, name, s)
        eps = float(_finite_array('non_orthogonality_deg', self.non_orthogonality_rad, ()))
        if abs(eps) > 2.0 * DEG:
            raise LctFfError(f'non_orthogonality_deg must be small (|ε| <= 2 deg), got '
                             f'{math.degrees(eps):.4f} deg')
        object.__setattr__(self, 'non_orthogonality_rad', eps)
        m = float(_finite_array('magnification', self.magnification, ()))
        if m <= 0:
            raise LctFfError(f'magnification must be > 0, got {m!r}')
        object.__setattr__(self, 'magnification', m)
        k = float(_finite_array('distortion_per_rad2', self.distortion_per_rad2, ()))
        object.__setattr__(self, 'distortion_per_rad2', k)
        lo = float(_finite_array('dac_min', self.dac_min, ()))
        hi = float(_finite_array('dac_max', self.dac_max, ()))
        if not lo < hi:
            raise LctFfError(f'dac_min must be < dac_max, got {lo!r} >= {hi!r}')
        object.__setattr__(self, 'dac_min', lo)
        object.__setattr__(self, 'dac_max', hi)
        stop = _finite_array('stop_deg', self.stop_rad, (2,))
        if np.any(stop <= 0) or np.any(stop > 15.0 * DEG):
            raise LctFfError(f'stop_deg must be within (0, 15] deg per axis, got '
                             f'{np.degrees(stop).tolist()}')
        object.__setattr__(self, 'stop_rad', tuple(float(v) for v in stop))
        c = np.empty((2, 4))
        for i, name in enumerate(('dac_coeffs_x', 'dac_coeffs_y')):
            c[i] = _finite_array(name, self.dac_coeffs[i], (4,))
            grid = np.linspace(-stop[i], stop[i], 2001)
            deriv = c[i, 1] + 2 * c[i, 2] * grid + 3 * c[i, 3] * grid ** 2
            if not (np.all(deriv > 0) or np.all(deriv < 0)):
                raise LctFfError(f'{name} = {c[i].tolist()} is not strictly monotonic between '
                                 f'the stops ±{math.degrees(stop[i]):g} deg: a code would not '
                                 'give one mirror angle')
        object.__setattr__(self, 'dac_coeffs', tuple(tuple(float(v) for v in row) for row in c))
        rest = _finite_array('rest_codes', self.rest_codes, (2,))
        object.__setattr__(self, 'rest_codes', tuple(float(v) for v in rest))

    # ---------------------------------------------------------------- derived
    @property
    def opt_from_body(self) -> np.ndarray:
        """``R_opt_from_body = R_mis T`` (3, 3): body coordinates into optical coordinates."""
        return _opt_from_body(self.axis_map, self.mounting_rad)

    @property
    def coeffs(self) -> np.ndarray:
        return np.array(self.dac_coeffs)

    def with_(self, **kw) -> PlantParams:
        """A copy with some fields replaced (validated again)."""
        return replace(self, **kw)

    def fingerprint(self) -> str:
        """A short hash of every true parameter: names the device a calibration belongs to."""
        data = json.dumps({k: getattr(self, k) for k in self.__dataclass_fields__},
                          sort_keys=True, default=list)
        return hashlib.sha256(data.encode()).hexdigest()[:16]


@functools.lru_cache(maxsize=32)
def _opt_from_body(axis_map: tuple, mounting_rad: tuple) -> np.ndarray:
    a, b, g = mounting_rad
    m = _rot(0, a) @ _rot(1, b) @ _rot(2, g) @ np.asarray(axis_map, float)
    m.flags.writeable = False
    return m


# --------------------------------------------------------------------------------------------
# 1. DAC -> mechanical angle (own numerical inverse of the true polynomial)
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=32)
def _code_table(coeffs: tuple, stop_rad: tuple):
    """Per axis: angles over the stops and their codes, ordered by increasing code."""
    out = []
    for c, stop in zip(coeffs, stop_rad):
        th = np.linspace(-stop, stop, 4097)
        code = np.polynomial.polynomial.polyval(th, c)
        if code[-1] < code[0]:
            th, code = th[::-1].copy(), code[::-1].copy()
        out.append((th, code))
    return tuple(out)


def mech_from_codes(plant: PlantParams, codes) -> np.ndarray:
    """Mechanical mirror angles (..., 2) rad that DAC codes (..., 2) settle the mirror at.

    Codes outside ``[dac_min, dac_max]`` are clipped (the DAC cannot output them); an angle
    beyond a stop is the stop.
    """
    d = np.clip(np.asarray(codes, float), plant.dac_min, plant.dac_max)
    out = np.empty(d.shape)
    for i, (th, code) in enumerate(_code_table(plant.dac_coeffs, plant.stop_rad)):
        c = plant.dac_coeffs[i]
        x = np.interp(d[..., i], code, th)          # beyond the table: the stop
        inside = (d[..., i] > code[0]) & (d[..., i] < code[-1])
        for _ in range(4):                          # Newton on p(θ) = code, from the table
            f = c[0] + x * (c[1] + x * (c[2] + x * c[3])) - d[..., i]
            fp = c[1] + x * (2 * c[2] + 3 * c[3] * x)
            x = np.where(inside, x - f / fp, x)
        stop = plant.stop_rad[i]
        out[..., i] = np.clip(x, -stop, stop)
    return out


# --------------------------------------------------------------------------------------------
# 2-4. mirror, reflection, telescope
# --------------------------------------------------------------------------------------------
_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def mirror_normal_true(plant: PlantParams, theta_mech_rad) -> np.ndarray:
    """The as-built mirror normal (..., 3), mirror frame, for mechanical angles (..., 2)."""
    th = np.asarray(theta_mech_rad, float)
    eps = plant.non_orthogonality_rad
    hinge_y = np.array([-math.sin(eps), math.cos(eps), 0.0])     # R(ẑ, ε) ŷ
    n = _rodrigues(np.broadcast_to(hinge_y, th.shape[:-1] + (3,)), th[..., 1],
                   np.broadcast_to(_Z, th.shape[:-1] + (3,)))
    return _rodrigues(np.broadcast_to(_X, n.shape), plant.fold_angle_rad + th[..., 0], n)


@functools.lru_cache(maxsize=16)
def _telescope_frame(fold_nominal_rad: float):
    n0 = _rodrigues(_X, np.array(fold_nominal_rad), _Z)
    axis = _Z - 2.0 * float(_Z @ n0) * n0
    e_y = -_X
    e_x = np.cross(e_y, axis)
    return e_x, e_y, axis


def optical_angles(plant: PlantParams, theta_mech_rad) -> np.ndarray:
    """Ex-aperture angles ``φ`` (..., 2) rad of the beam for actual mechanical angles."""
    n = mirror_normal_true(plant, theta_mech_rad)
    r = _Z - 2.0 * n[..., 2:3] * n                   # d = ẑ: r = d − 2 (d·n) n
    e_x, e_y, _ = _telescope_frame(plant.fold_angle_nominal_rad)
    t_int = np.arcsin(np.clip(np.stack([r @ e_x, r @ e_y], -1), -1.0, 1.0))
    k = plant.distortion_per_rad2
    scale = (1.0 + k * np.sum(t_int * t_int, axis=-1, keepdims=True)) / plant.magnification
    return t_int * scale


def los_optical(plant: PlantParams, theta_mech_rad) -> np.ndarray:
    """Unit line of sight (..., 3) in the optical frame."""
    return _gimbal_vector(optical_angles(plant, theta_mech_rad))


# --------------------------------------------------------------------------------------------
# 5-6. beacon and spot
# --------------------------------------------------------------------------------------------
def rest_beacon_lab(plant: PlantParams) -> np.ndarray:
    """The lab direction of a beacon centred on the QPD with the mirror at ``rest_codes`` and
    the body at the identity attitude (the bench's set-up, Section IV.C)."""
    mech = mech_from_codes(plant, np.array(plant.rest_codes))
    return plant.opt_from_body.T @ los_optical(plant, mech)


def beacon_lab_at_offset(plant: PlantParams, q0, offset_rad) -> np.ndarray:
    """Lab directions (..., 3) of beacons at ex-aperture offsets ``offset_rad`` (..., 2,
    gimbal angles) from the rest line of sight, with the body at ``q0`` (..., 4): the
    as-built form of an acquisition trial's beacon (the offset is the Monte-Carlo's, the
    boresight the plant's own)."""
    mech = mech_from_codes(plant, np.array(plant.rest_codes))
    phi0 = optical_angles(plant, mech)
    off = np.asarray(offset_rad, float)
    # the offset applied in the frame steered to the rest line of sight: R(φ0) R(β) ẑ
    v_opt = _gimbal_forward(phi0, _gimbal_vector(off))
    v_body = np.einsum('ji,...j->...i', plant.opt_from_body, v_opt)
    lam = _attitude_matrix(np.asarray(q0, float))
    return np.einsum('...ji,...j->...i', lam, v_body)


def _gimbal_forward(phi, v):
    """``Rx(φx) Ry(φy) v`` (the inverse of :func:`_gimbal_back`)."""
    px, py = phi[..., 0], phi[..., 1]
    cx, sx, cy, sy = np.cos(px), np.sin(px), np.cos(py), np.sin(py)
    x1, y1, z1 = cy * v[..., 0] + sy * v[..., 2], v[..., 1], -sy * v[..., 0] + cy * v[..., 2]
    return np.stack([x1, cx * y1 - sx * z1, sx * y1 + cx * z1], -1)


def beacon_optical(plant: PlantParams, q_true, beacon_lab) -> np.ndarray:
    """Beacon direction (..., 3) in the optical frame: ``R_opt_from_body Λ(q) b``."""
    lam = _attitude_matrix(np.asarray(q_true, float))
    v_body = np.einsum('...ij,...j->...i', lam, np.asarray(beacon_lab, float))
    return np.einsum('ij,...j->...i', plant.opt_from_body, v_body)


def spot_offset(plant: PlantParams, q_true, theta_mech_rad, beacon_lab) -> np.ndarray:
    """Spot offset (..., 2) rad: the gimbal angles of the beacon seen from the line of sight."""
    phi = optical_angles(plant, theta_mech_rad)
    w = _gimbal_back(phi, beacon_optical(plant, q_true, beacon_lab))
    return _gimbal_angles(w)


def residual_rad(plant: PlantParams, q_true, theta_mech_rad, beacon_lab) -> np.ndarray:
    """Angle (...,) rad between the line of sight and the beacon (convention-free)."""
    ell = los_optical(plant, theta_mech_rad)
    v = beacon_optical(plant, q_true, beacon_lab)
    return np.arctan2(np.linalg.norm(np.cross(ell, v), axis=-1), np.sum(ell * v, axis=-1))


# --------------------------------------------------------------------------------------------
# the plant file: nominal + tolerance, drawn deterministically
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantSpec:
    """A plant file: nominal values, tolerances and the seed of the draw.

    ``nominal``, ``tolerance``: ``{key: array}`` for every :data:`PLANT_KEYS` entry (tolerance
    >= 0, the half-width of a uniform draw); ``fixed``: keys whose true value the file fixes
    (``true:``); ``exact``: ``axis_map``, ``dac_min``, ``dac_max``, ``rated_range_deg``,
    ``seed``. :meth:`draw` gives the true :class:`PlantParams`; :meth:`ideal` the plant with
    every true value at its nominal one.
    """

    nominal: Mapping
    tolerance: Mapping
    fixed: Mapping = field(default_factory=dict)
    exact: Mapping = field(default_factory=dict)
    source: str = ''

    def deviations(self) -> dict:
        """``{key: true − nominal}``: uniform in ± tolerance from ``seed``, key order fixed."""
        rng = np.random.default_rng(int(self.exact['seed']))
        out = {}
        for key, shape in PLANT_KEYS.items():
            u = rng.uniform(-1.0, 1.0, size=shape)          # drawn for every key: stable order
            if key in self.fixed:
                out[key] = np.asarray(self.fixed[key], float) - np.asarray(self.nominal[key])
            else:
                out[key] = u * np.asarray(self.tolerance[key], float)
        return out

    def values(self, scale: float = 1.0) -> dict:
        """True values: nominal + ``scale`` × deviation (``scale`` 0: the ideal plant)."""
        dev = self.deviations()
        return {k: np.asarray(self.nominal[k], float) + scale * dev[k] for k in PLANT_KEYS}

    def params(self, values: Mapping) -> PlantParams:
        ex = self.exact
        v = values
        return PlantParams(
            axis_map=ex['axis_map'], mounting_rad=tuple(np.radians(v['mounting_deg'])),
            fold_angle_rad=math.radians(float(v['fold_angle_deg'])),
            fold_angle_nominal_rad=math.radians(float(self.nominal['fold_angle_deg'])),
            non_orthogonality_rad=math.radians(float(v['non_orthogonality_deg'])),
            magnification=float(v['magnification']),
            distortion_per_rad2=float(v['distortion_per_rad2']),
            dac_coeffs=(tuple(v['dac_coeffs_x']), tuple(v['dac_coeffs_y'])),
            dac_min=ex['dac_min'], dac_max=ex['dac_max'],
            stop_rad=tuple(np.radians(v['stop_deg'])),
            rest_codes=(round(float(self.nominal['dac_coeffs_x'][0])),
                        round(float(self.nominal['dac_coeffs_y'][0]))))

    def draw(self) -> PlantParams:
        """The as-built plant (true parameters)."""
        return self.params(self.values(1.0))

    def ideal(self) -> PlantParams:
        """The plant with every true value equal to its nominal value."""
        return self.params(self.values(0.0))

    def draw_only(self, keys) -> PlantParams:
        """The as-built plant with only ``keys`` at their true values, the rest nominal (an
        error budget turns the other deviations off)."""
        full, nom = self.values(1.0), self.values(0.0)
        return self.params({k: (full[k] if k in keys else nom[k]) for k in PLANT_KEYS})

    def nominal_chain_params(self) -> dict:
        """The nominal values as fsm_commander parameters (for comparison in tests/docs)."""
        n = self.nominal
        return {'axis_map': [v for row in self.exact['axis_map'] for v in row],
                'magnification': float(n['magnification']),
                'static_angle_deg': float(n['fold_angle_deg']),
                'dac_coeffs_x': [float(v) for v in n['dac_coeffs_x']],
                'dac_coeffs_y': [float(v) for v in n['dac_coeffs_y']],
                'dac_min': float(self.exact['dac_min']), 'dac_max': float(self.exact['dac_max'])}


def plant_spec_from_dict(data, source: str = '<dict>') -> PlantSpec:
    """Validate a plant mapping (the ``plant:`` block of a plant file) into a :class:`PlantSpec`.

    Raises :class:`LctFfError` naming the parameter: a missing or unknown key, a non-finite
    value, a negative tolerance, a non-monotonic DAC polynomial, or tolerances that could put the
    mirror's stops inside its rated range.
    """
    if not isinstance(data, Mapping):
        raise LctFfError(f'{source}: the plant block must be a mapping, got '
                         f'{type(data).__name__}')
    unknown = sorted(set(data) - set(PLANT_KEYS) - set(EXACT_KEYS))
    if unknown:
        raise LctFfError(f'{source}: unknown plant parameter(s) {", ".join(unknown)} '
                         f'(expected {", ".join(list(PLANT_KEYS) + list(EXACT_KEYS))})')
    missing = [k for k in list(PLANT_KEYS) + list(EXACT_KEYS) if k not in data]
    if missing:
        raise LctFfError(f'{source}: missing plant parameter(s) {", ".join(missing)}')
    nominal, tol, fixed = {}, {}, {}
    for key, shape in PLANT_KEYS.items():
        entry = data[key]
        if not isinstance(entry, Mapping) or 'nominal' not in entry or 'tolerance' not in entry:
            raise LctFfError(f'{source}: {key} must be a mapping with nominal and tolerance '
                             f'(and optionally true), got {entry!r}')
        extra = sorted(set(entry) - {'nominal', 'tolerance', 'true'})
        if extra:
            raise LctFfError(f'{source}: {key} has unknown field(s) {", ".join(extra)}')
        nominal[key] = _finite_array(f'{key}.nominal', entry['nominal'], shape)
        tol[key] = _finite_array(f'{key}.tolerance', entry['tolerance'], shape)
        if np.any(tol[key] < 0):
            raise LctFfError(f'{source}: {key}.tolerance must be >= 0, got {entry["tolerance"]!r}')
        if 'true' in entry:
            fixed[key] = _finite_array(f'{key}.true', entry['true'], shape)
    exact = {'axis_map': _signed_permutation('axis_map', data['axis_map']),
             'dac_min': float(_finite_array('dac_min', data['dac_min'], ())),
             'dac_max': float(_finite_array('dac_max', data['dac_max'], ())),
             'rated_range_deg': float(_finite_array('rated_range_deg', data['rated_range_deg'],
                                                    ())),
             'seed': data['seed']}
    if not isinstance(exact['seed'], int) or isinstance(exact['seed'], bool) \
            or exact['seed'] < 0:
        raise LctFfError(f'{source}: seed must be an integer >= 0, got {data["seed"]!r}')
    spec = PlantSpec(nominal=nominal, tolerance=tol, fixed=fixed, exact=exact, source=source)
    _check_ranges(spec)
    try:
        spec.ideal()
        spec.draw()
    except LctFfError as exc:
        raise LctFfError(f'{source}: {exc}') from None
    return spec


def _check_ranges(spec: PlantSpec) -> None:
    """Tolerances must keep the stops outside the rated range and the polynomial monotonic."""
    rated = spec.exact['rated_range_deg']
    src = spec.source
    if not rated > 0:
        raise LctFfError(f'{src}: rated_range_deg must be > 0, got {rated!r}')
    for i, axis in enumerate('xy'):
        lo_stop = spec.nominal['stop_deg'][i] - spec.tolerance['stop_deg'][i]
        if lo_stop <= rated:
            raise LctFfError(
                f'{src}: stop_deg {axis}: nominal {spec.nominal["stop_deg"][i]:g} ± tolerance '
                f'{spec.tolerance["stop_deg"][i]:g} deg lets the stop fall to {lo_stop:g} deg, '
                f'inside the rated range ±{rated:g} deg (the mirror would sit on its stops)')
        key = f'dac_coeffs_{axis}'
        c0, tc = spec.nominal[key], spec.tolerance[key]
        # the worst corner of the tolerance box for the slope anywhere within the stops
        th = np.radians(np.linspace(-spec.nominal['stop_deg'][i] - spec.tolerance['stop_deg'][i],
                                    spec.nominal['stop_deg'][i] + spec.tolerance['stop_deg'][i],
                                    2001))
        slope_nom = c0[1] + 2 * c0[2] * th + 3 * c0[3] * th ** 2
        slope_dev = tc[1] + 2 * tc[2] * np.abs(th) + 3 * tc[3] * th ** 2
        if not (np.all(slope_nom - slope_dev > 0) or np.all(slope_nom + slope_dev < 0)):
            raise LctFfError(
                f'{src}: {key}: nominal {c0.tolist()} with tolerance {tc.tolist()} can make '
                'the DAC polynomial non-monotonic between the stops (a code would not give one '
                'mirror angle)')
        # the rated range must be reachable with codes inside the DAC range
        rated_rad = math.radians(rated)
        for sign in (-1.0, 1.0):
            th_r = sign * rated_rad
            code = np.polynomial.polynomial.polyval(th_r, c0)
            spread = float(np.polynomial.polynomial.polyval(abs(th_r), tc))
            if code - spread < spec.exact['dac_min'] or code + spread > spec.exact['dac_max']:
                raise LctFfError(
                    f'{src}: {key}: the rated angle {sign * rated:+g} deg needs codes '
                    f'{code - spread:.0f}..{code + spread:.0f}, outside the DAC range '
                    f'[{spec.exact["dac_min"]:g}, {spec.exact["dac_max"]:g}]')


def load_plant(path=None) -> PlantSpec:
    """Read and validate a plant file (default config/plant.yaml): ``{'plant': {...}}``."""
    # lazy: yaml is slow to import; only load_plant() needs it
    import yaml
    p = Path(path) if path else default_plant_file()
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise LctFfError(f'cannot read plant file {p}: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        raise LctFfError(f'plant file {p} is not valid YAML: {exc}') from None
    if not isinstance(data, Mapping) or 'plant' not in data:
        raise LctFfError(f'plant file {p}: expected a top-level "plant:" mapping')
    return plant_spec_from_dict(data['plant'], str(p))
