"""Attitude error to fast-steering-mirror command: the feed-forward chain of Fig 4 (Eq 8-18).

The chain, per sample (Section III.C)::

    q_lct, q_target ─► q_err = q̂ ⊗ q_target⁻¹ (Eq 8, appendix Eq 27-28)
                    ─► θ_hxp = Eq 9 Euler angles (3-2-1) of q_err
                    ─► θ_err,fsm = T θ_hxp, T the signed axis permutation of Eq 10
                    ─► θ_exa = pattern(t) − θ_err,fsm[:2]  (compensation steers against the error)
                    ─► θ_int = M θ_exa                     (Eq 11, telescope magnification)
                    ─► θ_mech = optical→mechanical inverse of the fold mirror (Eq 12-17)
                    ─► limits: mechanical range, slew rate
                    ─► dac = a0 + a1 θ + a2 θ² + a3 θ³   (Eq 18, per axis), DAC code range

Fold-mirror geometry (exact reflection model, the reference)
------------------------------------------------------------
In the mirror frame the internal beam arrives along ``d = +z``. The mirror normal is
``n = Rx(s + δx) Ry(δy) ẑ = [sin δy, −sin(s+δx) cos δy, cos(s+δx) cos δy]`` with ``s`` the
static fold angle (45° default) and ``δx, δy`` the mechanical deflections (``θ_mech``). The
reflected beam is ``r = d − 2 (d·n) n``; at rest (``δ = 0``) it is ``r0 = [0, sin 2s, −cos 2s]``
(``+y`` at 45°). The internal optical angles are direction-cosine angles about the rest beam,
``θx,int = asin(r·ex)``, ``θy,int = asin(r·ey)`` with ``ex = −[0, cos 2s, sin 2s]``,
``ey = −x̂``; at 45° these are ``asin(−r_z)`` and ``asin(−r_x)``, the left-hand sides of
Eq 13 and 14 when Eq 13-14 take the *total* mirror angle ``s + δx`` (the printed Eq 13 and 17
lose the sign of the deflection, see
``docs/reproduction-notes.md#eq-13-15-and-17-the-fold-mirror-as-printed``). The inverse is
exact and closed form: the mirror normal bisects the incoming and reflected beams, ``n ∝ d − r``.

Closed forms (the consistent Eq 12-17, the cross-check)
-------------------------------------------------------
Forward (Eq 12-14 with the total angle, written for any static angle)::

    sin θx,int = −cos²δy sin 2δx − sin²δy sin 2s        (Eq 12; Eq 13 at s = 45°)
    sin θy,int = cos(s + δx) sin 2δy                     (Eq 14: depends on s, gain 2 cos s)

Inverse (Eq 16-17 with ``1 + sin θx,int`` replaced by ``(1 − r_z)``, equal at 45°)::

    sin δy     = sin θy,int / sqrt(2 (1 − r_z))          (Eq 16)
    cos(s+δx)  = sqrt((1 − r_z) / 2) / cos δy            (Eq 17)
    r_z        = −sin θx,int sin 2s − cos 2s sqrt(1 − sin²θx,int − sin²θy,int)

Small-signal gains at 45°: ``∂θx,int/∂δx = −2`` and ``∂θy,int/∂δy = √2``.

Everything here is pure numpy; see :class:`FsmFeedForward` for the per-sample stateful command
generator the ``fsm_commander`` node wraps, and :func:`feed_forward_batch` for the vectorised
form (tested to agree sample by sample). The per-sample path runs the ``fast_*`` functions, the
one fast path: the same stages in scalar ``math`` arithmetic, tested equal to the vectorised
stages (section "The one fast path" below).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
import enum
import functools
import math

import numpy as np

from lct_ff.core.patterns import superpose
from lct_ff.core.quaternion import (
    GIMBAL_LOCK_COS,
    _euler_321_from_matrix,
    _otimes,
    as_quaternion,
    attitude_matrix,
)
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

#: Eq 10: θx,fsm = θz,hxp, θy,fsm = θy,hxp, θz,fsm = −θx,hxp (rows: FSM axes, cols: hexapod)
PAPER_AXIS_MAP = ((0, 0, 1), (0, 1, 0), (-1, 0, 0))

#: |sin θ_int| beyond this is treated as unreachable (keeps every asin/sqrt argument valid)
_MAX_SIN_INT = math.sin(math.radians(60.0))


class Limit(enum.IntFlag):
    """Which safety limit shaped a command (bit flags, combinable)."""

    NONE = 0
    #: non-finite / zero-norm quaternion or non-finite time: the previous error was held
    INVALID_INPUT = 1
    #: the quaternion was finite but not unit-norm (renormalised)
    NON_UNIT = 2
    #: the requested optical angle was beyond the mirror's reachable optical range
    OPTICAL_RANGE = 4
    #: mechanical angle clamped to ±theta_mech_max_rad
    MECH_RANGE = 8
    #: mechanical step clamped to slew_rate_max_rad_s · Δt
    SLEW = 16
    #: DAC code clamped to [dac_min, dac_max]
    DAC_RANGE = 32
    #: the time stamp did not advance (Δt <= 0): the previous mechanical command was held
    TIME = 64


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------
def _coeffs(name: str, value) -> tuple[float, float, float, float]:
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else None
    if arr is None or arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise LctFfError(f'{name} must be 4 finite numbers [a0, a1, a2, a3] (Eq 18), '
                         f'got {value!r}')
    return tuple(float(a) for a in arr)


@dataclass(frozen=True)
class FsmChainConfig:
    """Settings of the Eq 8-18 chain and its safety limits (frozen, validated).

    Parameters
    ----------
    axis_map : 3x3 signed permutation (rows: FSM x, y, z; columns: hexapod x, y, z)
        ``θ_err,fsm = axis_map @ θ_hxp`` (Eq 10, the paper's map by default). Only the first two
        rows are used: roll about the beam (FSM z) does not move the pointing.
    magnification : float
        Telescope angular magnification ``M`` of Eq 11 (``θ_int = M θ_exa``), > 0.
    static_angle_rad : float
        Static fold angle ``s`` of the FSM mount (45° default), in (10°, 80°).
    dac_coeffs_x, dac_coeffs_y : 4 floats
        Eq 18 ``[a0, a1, a2, a3]``: DAC code = Σ a_k θ_mech^k, θ_mech in rad. Must be strictly
        monotonic over the mechanical range (checked) so that the inverse is unique.
    theta_mech_max_rad : float
        Mechanical range: ``|θ_mech| <= theta_mech_max_rad`` per axis.
    dac_min, dac_max : float
        DAC code range (e.g. 0 and 65535 for a 16-bit DAC).
    slew_rate_max_rad_s : float
        Largest mechanical angular rate per axis (rad/s).
    dac_round : bool
        Round DAC codes to integers (a real DAC takes integer codes).
    fsm_from_body : 9 floats (row-major 3x3) or None
        The calibrated mounting: a proper rotation taking body (hexapod) coordinates into FSM
        coordinates, ``θ_err,fsm = fsm_from_body @ θ_hxp`` in place of ``axis_map`` (the
        transpose of the Table 3 fit's ``R_gyro_from_fsm``, Eq 24-26, with the gyro frame the
        body frame after the static calibration). None (or all zeros): the nominal ``axis_map``.
    """

    axis_map: tuple = PAPER_AXIS_MAP
    magnification: float = 5.0
    static_angle_rad: float = math.radians(45.0)
    dac_coeffs_x: tuple = (32768.0, 343774.677, 0.0, -1.5e6)
    dac_coeffs_y: tuple = (32768.0, 343774.677, 0.0, -1.5e6)
    theta_mech_max_rad: float = math.radians(5.0)
    dac_min: float = 0.0
    dac_max: float = 65535.0
    slew_rate_max_rad_s: float = 20.0
    dac_round: bool = True
    fsm_from_body: tuple | None = None

    def __post_init__(self):
        amap = np.asarray(self.axis_map, dtype=float) if not isinstance(
            self.axis_map, str) else np.zeros(0)
        if amap.shape != (3, 3) or not np.all(np.isin(amap, (-1.0, 0.0, 1.0))) \
                or not np.all(np.abs(amap).sum(0) == 1) or not np.all(np.abs(amap).sum(1) == 1):
            raise LctFfError('axis_map must be a 3x3 signed permutation matrix (one ±1 per row '
                             f'and column, Eq 10), got {self.axis_map!r}')
        object.__setattr__(self, 'axis_map', tuple(tuple(int(v) for v in row) for row in amap))
        object.__setattr__(self, 'magnification',
                           finite_float('magnification', self.magnification, positive=True))
        s = finite_float('static_angle_rad', self.static_angle_rad)
        if not math.radians(10.0) < s < math.radians(80.0):
            raise LctFfError(f'static_angle_rad must be within (10°, 80°) (a fold mirror), got '
                             f'{s!r} rad = {math.degrees(s):.3f}°')
        object.__setattr__(self, 'static_angle_rad', s)
        mech = finite_float('theta_mech_max_rad', self.theta_mech_max_rad, positive=True)
        if mech >= min(s, math.pi / 2 - s) - math.radians(1.0) or mech > math.radians(15.0):
            raise LctFfError(f'theta_mech_max_rad = {mech!r} rad is too large for the fold '
                             f'angle {math.degrees(s):.1f}° (need < min(s, 90°-s) - 1° and '
                             '<= 15°)')
        object.__setattr__(self, 'theta_mech_max_rad', mech)
        object.__setattr__(self, 'slew_rate_max_rad_s',
                           finite_float('slew_rate_max_rad_s', self.slew_rate_max_rad_s,
                                         positive=True))
        lo = finite_float('dac_min', self.dac_min)
        hi = finite_float('dac_max', self.dac_max)
        if not lo < hi:
            raise LctFfError(f'dac_min must be < dac_max, got {lo!r} >= {hi!r}')
        object.__setattr__(self, 'dac_min', lo)
        object.__setattr__(self, 'dac_max', hi)
        object.__setattr__(self, 'dac_round', bool(self.dac_round))
        if self.fsm_from_body is not None:
            m = np.asarray(self.fsm_from_body, dtype=float) if not isinstance(
                self.fsm_from_body, str) else np.zeros(0)
            if m.size != 9 or not np.all(np.isfinite(m)):
                raise LctFfError(f'fsm_from_body must be 9 finite numbers (3x3 row-major), got '
                                 f'{self.fsm_from_body!r}')
            m = m.reshape(3, 3)
            if not np.any(m):
                object.__setattr__(self, 'fsm_from_body', None)
            else:
                err = float(np.abs(m @ m.T - np.eye(3)).max())
                if err > 1e-6 or np.linalg.det(m) < 0:
                    raise LctFfError(f'fsm_from_body must be a proper rotation (M Mᵀ = I within '
                                     f'1e-6, det +1), got {m.ravel().tolist()} '
                                     f'(|M Mᵀ − I| = {err:.2e}, det {np.linalg.det(m):+.4f})')
                object.__setattr__(self, 'fsm_from_body',
                                   tuple(tuple(float(v) for v in row) for row in m))
        for name in ('dac_coeffs_x', 'dac_coeffs_y'):
            c = _coeffs(name, getattr(self, name))
            object.__setattr__(self, name, c)
            # monotonic over the range <=> the derivative keeps one sign there (Eq 18 inverse)
            grid = np.linspace(-mech, mech, 2001)
            deriv = c[1] + 2 * c[2] * grid + 3 * c[3] * grid ** 2
            if not (np.all(deriv > 0) or np.all(deriv < 0)):
                raise LctFfError(f'{name} = {list(c)} is not strictly monotonic over the '
                                 f'mechanical range ±{mech:g} rad (dθ/dcode changes sign); '
                                 'Eq 18 would have no unique inverse')

    # ---------------------------------------------------------------- derived
    @property
    def axis_matrix(self) -> np.ndarray:
        """``axis_map`` as a float (3, 3) array (Eq 10)."""
        return np.asarray(self.axis_map, dtype=float)

    @property
    def pointing_matrix(self) -> tuple:
        """The map of Eq 10 the chain applies (3x3 float tuple): the calibrated
        ``fsm_from_body`` when given, else the nominal ``axis_map``."""
        if self.fsm_from_body is not None:
            return self.fsm_from_body
        return tuple(tuple(float(v) for v in row) for row in self.axis_map)

    @property
    def dac_coeffs(self) -> np.ndarray:
        """Eq 18 coefficients, shape (2, 4): rows x, y; columns a0..a3."""
        return np.array([self.dac_coeffs_x, self.dac_coeffs_y])

    # ---------------------------------------------------------------- parameters
    @classmethod
    def from_params(cls, params: Mapping) -> FsmChainConfig:
        """Build from a ROS-style parameter dict (the ``ros__parameters`` of config/fsm.yaml).

        Angles may be given in degrees with a ``_deg`` suffix instead of ``_rad``
        (``static_angle_deg``, ``theta_mech_max_deg``, ``slew_rate_max_deg_s``); ``axis_map``
        may be a flat list of 9 integers (ROS parameters cannot be nested lists). Unknown
        keys are ignored (the same block carries node settings such as topic names).
        """
        if not isinstance(params, Mapping):
            raise LctFfError(f'FSM parameters must be a mapping, got {type(params).__name__}')
        p = dict(params)
        for deg, rad in (('static_angle_deg', 'static_angle_rad'),
                         ('theta_mech_max_deg', 'theta_mech_max_rad'),
                         ('slew_rate_max_deg_s', 'slew_rate_max_rad_s')):
            if deg in p:
                if rad in p:
                    raise LctFfError(f'give either {deg} or {rad}, not both')
                p[rad] = math.radians(finite_float(deg, p.pop(deg)))
        if 'fsm_from_body' in p and not np.any(np.asarray(p['fsm_from_body'], float)):
            p['fsm_from_body'] = None            # all zeros (the ROS default): not calibrated
        if 'axis_map' in p:
            flat = np.asarray(p['axis_map'], dtype=float).ravel()
            if flat.size != 9:
                raise LctFfError(f'axis_map must have 9 entries (3x3), got {p["axis_map"]!r}')
            p['axis_map'] = flat.reshape(3, 3)
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in p.items() if k in names})

    def to_params(self) -> dict:
        """The inverse of :meth:`from_params` (flat ``axis_map``, angles in rad)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out['axis_map'] = [int(v) for row in self.axis_map for v in row]
        out['fsm_from_body'] = ([0.0] * 9 if self.fsm_from_body is None
                                else [float(v) for row in self.fsm_from_body for v in row])
        for key in ('dac_coeffs_x', 'dac_coeffs_y'):
            out[key] = [float(v) for v in out[key]]
        return out


# --------------------------------------------------------------------------------------------
# Eq 8-10: error quaternion -> hexapod Euler angles -> FSM frame
# --------------------------------------------------------------------------------------------
def pointing_error_hxp(q_lct, q_target) -> np.ndarray:
    """Hexapod-frame Euler angles ``θ_hxp = [θx, θy, θz]`` (rad) of the pointing error.

    ``q_err = q̂ ⊗ q_target⁻¹`` (Section III.C with the appendix product, Eq 27-28), its attitude
    matrix (Eq 8) and the 3-2-1 Euler angles of Eq 9. Expects finite unit quaternions (not
    checked here: :class:`FsmFeedForward` cleans its input, :func:`feed_forward_batch`
    validates). Broadcasts over leading dimensions.
    """
    q_err = _otimes(np.asarray(q_lct, float), np.asarray(q_target, float)
                    * np.array([-1.0, -1.0, -1.0, 1.0]))
    return _euler_321_from_matrix(attitude_matrix(q_err))


def hxp_to_fsm(theta_hxp_rad, axis_map=PAPER_AXIS_MAP) -> np.ndarray:
    """Eq 10: ``θ_fsm = T θ_hxp`` (rad), shape (..., 3); ``T`` a signed permutation."""
    return np.einsum('ij,...j->...i', np.asarray(axis_map, float),
                     np.asarray(theta_hxp_rad, float))


# --------------------------------------------------------------------------------------------
# Eq 11-17: optical <-> mechanical
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def _mirror_frame(static_angle_rad: float):
    """Rest beam ``r0`` and the optical-angle axes ``ex``, ``ey`` (mirror frame, read-only)."""
    s2 = 2.0 * static_angle_rad
    r0 = np.array([0.0, math.sin(s2), -math.cos(s2)])
    ex = -np.array([0.0, math.cos(s2), math.sin(s2)])
    ey = np.array([-1.0, 0.0, 0.0])
    for v in (r0, ex, ey):
        v.flags.writeable = False
    return r0, ex, ey


@functools.lru_cache(maxsize=16)
def _mirror_frame_tuple(static_angle_rad: float):
    """:func:`_mirror_frame` as plain float tuples (fast scalar arithmetic)."""
    return tuple(tuple(float(c) for c in v) for v in _mirror_frame(static_angle_rad))


def mirror_normal(theta_mech_rad, static_angle_rad: float = math.radians(45.0)) -> np.ndarray:
    """Unit mirror normal ``n = Rx(s + δx) Ry(δy) ẑ`` (mirror frame), shape (..., 3)."""
    th = np.asarray(theta_mech_rad, float)
    tx = static_angle_rad + th[..., 0]
    dy = th[..., 1]
    return np.stack([np.sin(dy), -np.sin(tx) * np.cos(dy), np.cos(tx) * np.cos(dy)], -1)


def reflect(d, n) -> np.ndarray:
    """Vector reflection ``r' = d − 2 (d·n) n`` off a mirror of unit normal ``n``."""
    d = np.asarray(d, float)
    n = np.asarray(n, float)
    return d - 2.0 * np.sum(d * n, axis=-1, keepdims=True) * n


def mech_to_optical_exact(theta_mech_rad,
                          static_angle_rad: float = math.radians(45.0)) -> np.ndarray:
    """Internal optical angles (rad) of the reflected beam: the exact reflection model.

    Parameters
    ----------
    theta_mech_rad : array_like, shape (..., 2)
        Mechanical mirror deflections ``[δx, δy]`` from the static position (rad).
    static_angle_rad : float
        Static fold angle ``s`` (rad).

    Returns
    -------
    ndarray, shape (..., 2)
        ``[θx,int, θy,int]``: direction-cosine angles of ``r = d − 2(d·n)n`` about the rest beam.
    """
    r0, ex, ey = _mirror_frame(static_angle_rad)
    r = reflect(np.array([0.0, 0.0, 1.0]), mirror_normal(theta_mech_rad, static_angle_rad))
    return np.arcsin(np.clip(np.stack([r @ ex, r @ ey], -1), -1.0, 1.0))


def optical_to_mech_exact(theta_int_rad,
                          static_angle_rad: float = math.radians(45.0)) -> np.ndarray:
    """Inverse of :func:`mech_to_optical_exact`: the mirror normal bisects ``d`` and ``−r``.

    The reflected beam is rebuilt from its direction cosines, ``n ∝ d − r``, and
    ``δy = asin(n_x)``, ``s + δx = atan2(−n_y, n_z)``. Exact for every reachable angle
    (``sin²θx + sin²θy < 1``; arguments are clipped).
    """
    th = np.asarray(theta_int_rad, float)
    r0, ex, ey = _mirror_frame(static_angle_rad)
    sx, sy = np.sin(th[..., 0]), np.sin(th[..., 1])
    w = np.sqrt(np.clip(1.0 - sx * sx - sy * sy, 0.0, 1.0))
    r = sx[..., None] * ex + sy[..., None] * ey + w[..., None] * r0
    n = np.array([0.0, 0.0, 1.0]) - r
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    delta_y = np.arcsin(np.clip(n[..., 0], -1.0, 1.0))
    delta_x = np.arctan2(-n[..., 1], n[..., 2]) - static_angle_rad
    return np.stack([delta_x, delta_y], -1)


def mech_to_optical_closed(theta_mech_rad,
                           static_angle_rad: float = math.radians(45.0)) -> np.ndarray:
    """Consistent closed form of Eq 12-14 (total mirror angle ``s + δx``), shape (..., 2).

    ``sin θx,int = −cos²δy sin 2δx − sin²δy sin 2s`` (= Eq 13 with the total angle at 45°),
    ``sin θy,int = cos(s + δx) sin 2δy`` (Eq 14).
    """
    th = np.asarray(theta_mech_rad, float)
    dx, dy = th[..., 0], th[..., 1]
    s = static_angle_rad
    sin_x = -np.cos(dy) ** 2 * np.sin(2 * dx) - np.sin(dy) ** 2 * math.sin(2 * s)
    sin_y = np.cos(s + dx) * np.sin(2 * dy)
    return np.arcsin(np.clip(np.stack([sin_x, sin_y], -1), -1.0, 1.0))


def optical_to_mech_closed(theta_int_rad,
                           static_angle_rad: float = math.radians(45.0)) -> np.ndarray:
    """Consistent closed form of Eq 15-17: mechanical angles from internal optical angles.

    At 45° ``1 − r_z = 1 + sin θx,int`` and this is the printed Eq 16 and Eq 17 with the
    total mirror angle (``δx = arccos(...) − 45°``, which keeps the sign Eq 17 loses).
    """
    th = np.asarray(theta_int_rad, float)
    s = static_angle_rad
    sx, sy = np.sin(th[..., 0]), np.sin(th[..., 1])
    w = np.sqrt(np.clip(1.0 - sx * sx - sy * sy, 0.0, 1.0))
    one_minus_rz = 1.0 + sx * math.sin(2 * s) + w * math.cos(2 * s)
    sin_dy = sy / np.sqrt(2.0 * one_minus_rz)                      # Eq 16
    cos_dy = np.sqrt(np.clip(1.0 - sin_dy ** 2, 0.0, 1.0))
    cos_tot = np.sqrt(0.5 * one_minus_rz) / cos_dy                 # Eq 17
    delta_x = np.arccos(np.clip(cos_tot, -1.0, 1.0)) - s
    return np.stack([delta_x, np.arcsin(np.clip(sin_dy, -1.0, 1.0))], -1)


# --------------------------------------------------------------------------------------------
# Eq 18: DAC polynomial and its inverse
# --------------------------------------------------------------------------------------------
def dac_from_mech(theta_mech_rad, coeffs) -> np.ndarray:
    """Eq 18 per axis: ``code = a0 + a1 θ + a2 θ² + a3 θ³``.

    ``theta_mech_rad`` shape (..., 2), ``coeffs`` shape (2, 4) (rows x, y). No clamping.
    """
    th = np.asarray(theta_mech_rad, float)
    c = np.asarray(coeffs, float)
    return c[:, 0] + th * (c[:, 1] + th * (c[:, 2] + th * c[:, 3]))


def mech_from_dac(dac, coeffs, theta_max_rad: float) -> np.ndarray:
    """Inverse of Eq 18 on ``[−theta_max, theta_max]`` (monotonic there; safeguarded Newton).

    Codes beyond the range's codes return the range end. Converges to machine precision in a
    few iterations (Newton from the linear estimate, kept inside a shrinking bracket).
    """
    dac = np.asarray(dac, float)
    c = np.asarray(coeffs, float)
    lo = np.broadcast_to(-float(theta_max_rad), dac.shape).astype(float)
    hi = np.broadcast_to(float(theta_max_rad), dac.shape).astype(float)
    code_lo, code_hi = dac_from_mech(lo, c), dac_from_mech(hi, c)
    # codes beyond the range's end codes map to the range end
    dac = np.clip(dac, np.minimum(code_lo, code_hi), np.maximum(code_lo, code_hi))
    f_lo = code_lo - dac
    theta = np.clip((dac - c[:, 0]) / c[:, 1], lo, hi)
    for _ in range(80):
        f = dac_from_mech(theta, c) - dac
        # keep the root bracketed: [lo, hi] shrinks using the sign of f
        same_as_lo = np.sign(f) == np.sign(f_lo)
        lo = np.where(same_as_lo, theta, lo)
        hi = np.where(same_as_lo, hi, theta)
        deriv = c[:, 1] + theta * (2 * c[:, 2] + 3 * c[:, 3] * theta)
        newton = theta - f / deriv
        new = np.where((newton >= lo) & (newton <= hi), newton, 0.5 * (lo + hi))
        done = np.all(np.abs(new - theta) <= 4e-16 * np.maximum(1.0, np.abs(theta)))
        theta = new
        if done:
            break
    return theta


def fit_dac_polynomial(theta_mech_rad, dac, degree: int = 3) -> np.ndarray:
    """Least-squares Eq 18 coefficients ``[a0, a1, a2, a3]`` from a measured table.

    Parameters
    ----------
    theta_mech_rad : array_like, shape (N,)
        Measured mechanical angles (rad) of one axis.
    dac : array_like, shape (N,)
        The DAC codes (or volts) that produced them.
    degree : int
        Polynomial order (3 in Eq 18); higher coefficients beyond ``degree`` are zero.

    Returns
    -------
    ndarray, shape (4,)
    """
    th = np.asarray(theta_mech_rad, float).ravel()
    code = np.asarray(dac, float).ravel()
    if th.shape != code.shape:
        raise LctFfError(f'angle and DAC columns differ in length: {th.size} vs {code.size}')
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(code))):
        raise LctFfError('the angle/DAC table contains NaN or inf')
    if degree not in (1, 2, 3):
        raise LctFfError(f'degree must be 1, 2 or 3 (Eq 18 is cubic), got {degree!r}')
    if np.unique(th).size < degree + 1:
        raise LctFfError(f'need at least {degree + 1} distinct angles to fit a degree-{degree} '
                         f'polynomial, got {np.unique(th).size}')
    coef = np.polynomial.polynomial.Polynomial.fit(th, code, degree).convert().coef
    out = np.zeros(4)
    out[:coef.size] = coef
    return out


# --------------------------------------------------------------------------------------------
# limits
# --------------------------------------------------------------------------------------------
def _optical_limit(theta_int: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip internal optical angles so every inverse argument is valid; flag clipped samples."""
    bound = math.asin(_MAX_SIN_INT)
    clipped = np.clip(theta_int, -bound, bound)
    s = np.sin(clipped)
    norm2 = np.sum(s * s, axis=-1, keepdims=True)
    scale = np.where(norm2 > _MAX_SIN_INT ** 2,
                     _MAX_SIN_INT / np.sqrt(np.maximum(norm2, 1e-300)), 1.0)
    over = norm2[..., 0] > _MAX_SIN_INT ** 2
    out = np.where(over[..., None], np.arcsin(np.clip(s * scale, -1.0, 1.0)), clipped)
    flag = over | np.any(np.abs(theta_int) > bound, axis=-1)
    return out, flag


def slew_limit(theta_prev_rad, theta_req_rad, dt_s: float, rate_max_rad_s: float):
    """Clamp a mechanical step to ``rate_max · dt`` per axis; returns (theta, limited)."""
    if not (math.isfinite(dt_s) and dt_s >= 0.0):
        raise LctFfError(f'slew_limit: dt_s must be a finite time >= 0 s, got {dt_s!r}')
    step_max = rate_max_rad_s * dt_s
    req = np.asarray(theta_req_rad, float)
    step = req - np.asarray(theta_prev_rad, float)
    clamped = np.clip(step, -step_max, step_max)
    hit = clamped != step
    return np.where(hit, theta_prev_rad + clamped, req), bool(np.any(hit))


# --------------------------------------------------------------------------------------------
# stateful per-sample command generator (what fsm_commander wraps)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FsmCommand:
    """One FSM command (all angles FSM frame; x, y).

    Attributes
    ----------
    t_s : float
        Sample time (s).
    theta_error_rad : ndarray (2,)
        Pointing error in the FSM frame, ex-aperture (Eq 10), rad.
    theta_pattern_rad : ndarray (2,)
        Search-pattern offset added this sample (ex-aperture, rad).
    theta_optical_rad : ndarray (2,)
        Ex-aperture optical angle the mirror actually produces after all limits (rad).
    theta_optical_requested_rad : ndarray (2,)
        Pattern minus error before limits (rad).
    theta_mech_rad : ndarray (2,)
        Mechanical mirror angles commanded (rad), inside ``±theta_mech_max_rad``.
    dac : ndarray (2,)
        DAC codes (Eq 18), inside ``[dac_min, dac_max]``.
    limits : Limit
        Which limits acted this sample.
    n_steps, n_saturated : int
        Counters since construction / :meth:`FsmFeedForward.reset`.
    """

    t_s: float
    theta_error_rad: np.ndarray
    theta_pattern_rad: np.ndarray
    theta_optical_rad: np.ndarray
    theta_optical_requested_rad: np.ndarray
    theta_mech_rad: np.ndarray
    dac: np.ndarray
    limits: Limit
    n_steps: int
    n_saturated: int

    @property
    def saturated(self) -> bool:
        """True when any range/slew/input limit shaped this command."""
        return bool(self.limits & ~Limit.NON_UNIT)


def _clean_quaternion(q) -> tuple[tuple | None, Limit]:
    """Four finite floats normalised to unit length, or None (flagged) if impossible."""
    try:
        if isinstance(q, np.ndarray):
            vals = q.reshape(4).tolist()
        else:
            vals = [float(v) for v in q]
        if len(vals) != 4:
            return None, Limit.INVALID_INPUT
        x, y, z, w = (float(v) for v in vals)
    except (TypeError, ValueError):
        return None, Limit.INVALID_INPUT
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(norm) and norm > 1e-9):
        return None, Limit.INVALID_INPUT
    flag = Limit.NON_UNIT if abs(norm - 1.0) > 1e-6 else Limit.NONE
    return (x / norm, y / norm, z / norm, w / norm), flag


def optical_exa_to_mech(theta_exa_rad, config: FsmChainConfig):
    """Ex-aperture optical angles → clamped mechanical angles; returns (mech, flags (...,)).

    Eq 11 then the exact inverse (the command path), then the mechanical range clamp.
    """
    theta_int, opt_flag = _optical_limit(config.magnification * np.asarray(theta_exa_rad, float))
    mech = optical_to_mech_exact(theta_int, config.static_angle_rad)
    m = config.theta_mech_max_rad
    mech_c = np.clip(mech, -m, m)
    flags = (np.where(opt_flag, int(Limit.OPTICAL_RANGE), 0)
             | np.where(np.any(mech_c != mech, axis=-1), int(Limit.MECH_RANGE), 0))
    return mech_c, flags


def mech_to_optical_exa(theta_mech_rad, config: FsmChainConfig) -> np.ndarray:
    """Ex-aperture optical angles a mechanical command produces (exact model, Eq 11⁻¹)."""
    return mech_to_optical_exact(theta_mech_rad, config.static_angle_rad) / config.magnification


def _dac_stage(mech: np.ndarray, config: FsmChainConfig):
    coeffs = config.dac_coeffs
    dac = dac_from_mech(mech, coeffs)
    if config.dac_round:
        dac = np.round(dac)
    dac_c = np.clip(dac, config.dac_min, config.dac_max)
    hit = np.any(dac_c != dac, axis=-1)
    # a clamped code moves the mirror elsewhere: report the angle that code really gives
    mech_out = mech
    if np.any(hit):
        mech_out = np.where(hit[..., None],
                            mech_from_dac(dac_c, coeffs, config.theta_mech_max_rad), mech)
    return dac_c, mech_out, np.where(hit, int(Limit.DAC_RANGE), 0)


# --------------------------------------------------------------------------------------------
# The one fast path: the same chain in plain-float ``math`` arithmetic for one sample.
# FsmFeedForward.step (the fsm_commander node, 200 Hz-1 kHz) runs it because a single sample
# through the vectorised forms above costs about a millisecond of small-array numpy calls, and
# this costs tens of microseconds. Each fast_* function mirrors one vectorised stage:
#   fast_pointing_error_fsm   = hxp_to_fsm(pointing_error_hxp(q, p))[:2]   (Eq 8-10)
#   fast_optical_exa_to_mech  = optical_exa_to_mech                      (Eq 11, 12-17 exact)
#   fast_mech_to_optical_exa  = mech_to_optical_exa                      (Eq 12-14 exact, 11⁻¹)
#   fast_dac_stage            = _dac_stage                               (Eq 18, DAC clamp)
# test_fsm.py::test_fast_path_equals_vector_path_over_a_seeded_sweep holds them equal to
# 1e-15 rad (flags and codes exactly); change both or neither.
# --------------------------------------------------------------------------------------------
def fast_pointing_error_fsm(q, p, axis_map) -> tuple[float, float]:
    """Fast path of Eq 8-10 for one pair of unit quaternions: FSM-frame error ``(x, y)`` (rad).

    Equals ``hxp_to_fsm(pointing_error_hxp(q, p), axis_map)[:2]``; ``q``, ``p`` are 4-tuples of
    floats (scalar-last, unit), ``axis_map`` the 3x3 tuple of :class:`FsmChainConfig`.
    """
    q1, q2, q3, q4 = q
    p1, p2, p3, p4 = -p[0], -p[1], -p[2], p[3]
    # q_err = q ⊗ p⁻¹ (Markley product, Eq 27a/28)
    e1 = q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2)
    e2 = q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3)
    e3 = q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1)
    e4 = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)
    # the Eq 8 elements Eq 9 needs
    m11 = e1 * e1 - e2 * e2 - e3 * e3 + e4 * e4
    m12 = 2 * (e1 * e2 + e3 * e4)
    m13 = 2 * (e1 * e3 - e2 * e4)
    if math.hypot(m11, m12) < GIMBAL_LOCK_COS:
        tx = math.atan2(-2 * (e3 * e2 - e1 * e4), -e1 * e1 + e2 * e2 - e3 * e3 + e4 * e4)
        tz = 0.0
    else:
        tx = math.atan2(2 * (e2 * e3 + e1 * e4), -e1 * e1 - e2 * e2 + e3 * e3 + e4 * e4)
        tz = math.atan2(m12, m11)
    ty = math.asin(-min(1.0, max(-1.0, m13)))
    theta = (tx, ty, tz)
    row_x, row_y = axis_map[0], axis_map[1]
    return (row_x[0] * theta[0] + row_x[1] * theta[1] + row_x[2] * theta[2],
            row_y[0] * theta[0] + row_y[1] * theta[1] + row_y[2] * theta[2])


def fast_optical_exa_to_mech(x: float, y: float, cfg: FsmChainConfig):
    """Fast path of :func:`optical_exa_to_mech` for one sample: ``(δx, δy, flags)`` (rad)."""
    ix, iy = cfg.magnification * x, cfg.magnification * y          # Eq 11
    bound = math.asin(_MAX_SIN_INT)
    flags = 0
    if abs(ix) > bound or abs(iy) > bound:
        flags |= Limit.OPTICAL_RANGE
    cx, cy = min(bound, max(-bound, ix)), min(bound, max(-bound, iy))
    sx, sy = math.sin(cx), math.sin(cy)
    n2 = sx * sx + sy * sy
    if n2 > _MAX_SIN_INT ** 2:
        scale = _MAX_SIN_INT / math.sqrt(n2)
        sx, sy = sx * scale, sy * scale
        flags |= Limit.OPTICAL_RANGE
    # exact inverse: the normal bisects d and -r (see optical_to_mech_exact)
    r0, ex, ey = _mirror_frame_tuple(cfg.static_angle_rad)
    w = math.sqrt(min(1.0, max(0.0, 1.0 - sx * sx - sy * sy)))
    r = (sx * ex[0] + sy * ey[0] + w * r0[0], sx * ex[1] + sy * ey[1] + w * r0[1],
         sx * ex[2] + sy * ey[2] + w * r0[2])
    n = (-r[0], -r[1], 1.0 - r[2])
    norm = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    dy = math.asin(min(1.0, max(-1.0, n[0] / norm)))
    dx = math.atan2(-n[1] / norm, n[2] / norm) - cfg.static_angle_rad
    m = cfg.theta_mech_max_rad
    cdx, cdy = min(m, max(-m, dx)), min(m, max(-m, dy))
    if cdx != dx or cdy != dy:
        flags |= Limit.MECH_RANGE
    return cdx, cdy, flags


def fast_mech_to_optical_exa(dx: float, dy: float, cfg: FsmChainConfig):
    """Fast path of :func:`mech_to_optical_exa`: ``(θx,exa, θy,exa)`` (rad) of one command."""
    tx = cfg.static_angle_rad + dx
    cdy = math.cos(dy)
    n1, n2, n3 = math.sin(dy), -math.sin(tx) * cdy, math.cos(tx) * cdy
    r = (-2.0 * n3 * n1, -2.0 * n3 * n2, 1.0 - 2.0 * n3 * n3)     # r = d − 2 (d·n) n
    _, ex, ey = _mirror_frame_tuple(cfg.static_angle_rad)
    ox = r[0] * ex[0] + r[1] * ex[1] + r[2] * ex[2]
    oy = r[0] * ey[0] + r[1] * ey[1] + r[2] * ey[2]
    return (math.asin(min(1.0, max(-1.0, ox))) / cfg.magnification,
            math.asin(min(1.0, max(-1.0, oy))) / cfg.magnification)


def fast_dac_stage(dx: float, dy: float, cfg: FsmChainConfig):
    """Fast path of the Eq 18 DAC stage with its clamp: ``(codes, (δx, δy), flags)``."""
    codes = []
    hit = False
    for th, c in ((dx, cfg.dac_coeffs_x), (dy, cfg.dac_coeffs_y)):
        code = c[0] + th * (c[1] + th * (c[2] + th * c[3]))          # Eq 18
        if cfg.dac_round:
            code = float(round(code))
        clipped = min(cfg.dac_max, max(cfg.dac_min, code))
        hit = hit or clipped != code
        codes.append(clipped)
    if not hit:
        return codes, (dx, dy), 0
    mech = mech_from_dac(np.array(codes), cfg.dac_coeffs, cfg.theta_mech_max_rad)
    return codes, (float(mech[0]), float(mech[1])), int(Limit.DAC_RANGE)


class FsmFeedForward:
    """Per-sample feed-forward FSM commander: pattern + compensation → limited DAC codes.

    ``step`` never raises for bad numbers: a non-finite or zero quaternion holds the last valid
    pointing error (flag ``INVALID_INPUT``), a non-advancing time holds the last mechanical
    command (flag ``TIME``); huge errors are clamped by the range limits. Every output is finite
    and within limits. Construction with a bad config raises :class:`LctFfError`.

    Parameters
    ----------
    config : FsmChainConfig
    pattern : object with ``offset_rad(t_s) -> (N, 2)`` or None
        Search pattern (ex-aperture, FSM frame); None for pure compensation (hold/track).
    t_start_s : float, optional
        Pattern time origin; default the time of the first step. Before it the pattern offset
        is zero (the pattern has not started).
    compensate : bool
        Add the feed-forward compensation (True) or run the bare pattern (False).
    """

    def __init__(self, config: FsmChainConfig, pattern=None, t_start_s: float | None = None,
                 compensate: bool = True):
        if not isinstance(config, FsmChainConfig):
            raise LctFfError(f'config must be an FsmChainConfig, got {type(config).__name__}')
        if pattern is not None and not callable(getattr(pattern, 'offset_rad', None)):
            raise LctFfError('pattern must provide offset_rad(t_s) -> (N, 2)')
        self.config = config
        self._pmap = config.pointing_matrix        # Eq 10 (or the calibrated mounting)
        self.pattern = pattern
        self.compensate = bool(compensate)
        self._t_start_arg = t_start_s
        self.reset(t_start_s)

    def reset(self, t_start_s: float | None = None) -> None:
        """Zero the state and counters; the pattern restarts at ``t_start_s``."""
        if t_start_s is not None:
            t_start_s = finite_float('t_start_s', t_start_s)
        self.t_start_s = t_start_s
        self._t_prev: float | None = None
        self._mech_prev = (0.0, 0.0)
        self._err_prev = (0.0, 0.0)
        self.n_steps = 0
        self.n_saturated = 0
        self.limit_counts = {flag.name: 0 for flag in Limit if flag}

    def restart_time(self) -> None:
        """Forget the time line (not the mirror position or the counters): the next step is
        the first of a new one. For a node whose input time went back (a replay restarted);
        the pattern restarts at the next step (or at the ``t_start_s`` given at
        construction)."""
        self._t_prev = None
        self.t_start_s = self._t_start_arg

    def park(self, theta_mech_rad) -> tuple[np.ndarray, np.ndarray]:
        """The mirror parked at ``theta_mech_rad`` (2,) mechanical (rad), clamped to the range:
        returns ``(mech_rad, dac)`` for that angle (Eq 18 and the DAC clamp, as every
        command). The time line restarts (:meth:`restart_time`): the next :meth:`step` is
        the first of a new one, from the parked angle, as at start-up."""
        th = np.asarray(theta_mech_rad, float).ravel()
        if th.size != 2 or not np.all(np.isfinite(th)):
            raise LctFfError(f'park angle must be 2 finite mechanical angles (rad), got '
                             f'{theta_mech_rad!r}')
        lim = self.config.theta_mech_max_rad
        mech = np.clip(th, -lim, lim)
        dac, mech_out, _flags = _dac_stage(mech, self.config)
        self._mech_prev = (float(mech_out[0]), float(mech_out[1]))
        self.restart_time()
        return np.asarray(mech_out, float), np.asarray(dac, float)

    def _pattern(self, t_s: float) -> np.ndarray:
        # before its start (a start set ahead, e.g. the next acquisition trial) the pattern
        # holds its origin: the centre of the FOU
        if self.pattern is None or self.t_start_s is None or t_s < self.t_start_s:
            return np.zeros(2)
        off = np.asarray(self.pattern.offset_rad(np.array([t_s - self.t_start_s])), float)
        off = off.reshape(-1, 2)[0]
        return off if np.all(np.isfinite(off)) else np.zeros(2)

    def step(self, t_s: float, q_lct, q_target, offset_rad=None,
             error_filter=None) -> FsmCommand:
        """One command at time ``t_s`` (s) from the LCT attitude and the target attitude.

        ``offset_rad`` (2,), when given, takes the place of the pattern in the Fig 2 sum: the
        offset of a PAT controller (:mod:`lct_ff.core.pat`: the search pattern around its
        centre, or the tracking controller's output). A non-finite offset counts as zero.
        ``error_filter(err) -> err`` (2,), when given, changes the pointing error the
        compensation uses (:class:`lct_ff.core.pat.KnowledgeJumpFilter` while tracking);
        ``theta_error_rad`` stays the chain's error.
        """
        flags = Limit.NONE
        try:
            t = float(t_s)
        except (TypeError, ValueError):
            t = math.nan
        q1, f1 = _clean_quaternion(q_lct)
        q2, f2 = _clean_quaternion(q_target)
        flags |= f1 | f2
        if q1 is None or q2 is None:
            err = self._err_prev
        else:
            err = fast_pointing_error_fsm(q1, q2, self._pmap)   # Eq 8-10
            self._err_prev = err
        time_ok = math.isfinite(t) and (self._t_prev is None or t > self._t_prev)
        if not math.isfinite(t):
            flags |= Limit.INVALID_INPUT
        if time_ok and self.t_start_s is None:
            self.t_start_s = t
        if offset_rad is not None:
            pattern = np.asarray(offset_rad, float).reshape(-1)[:2]
            if pattern.shape != (2,) or not np.all(np.isfinite(pattern)):
                pattern = np.zeros(2)
        else:
            pattern = self._pattern(t) if time_ok else np.zeros(2)
        comp = err
        if error_filter is not None and self.compensate:
            f = np.asarray(error_filter(np.array(err, float)), float).reshape(-1)
            if f.shape == (2,) and np.all(np.isfinite(f)):
                comp = (float(f[0]), float(f[1]))
        # Fig 2: pattern + compensation (= pattern − error)
        req = ((pattern[0] - comp[0], pattern[1] - comp[1]) if self.compensate
               else (float(pattern[0]), float(pattern[1])))
        mx, my, f_mech = fast_optical_exa_to_mech(req[0], req[1], self.config)
        flags |= Limit(f_mech)
        if not time_ok:
            if self._t_prev is not None:
                flags |= Limit.TIME
                mx, my = self._mech_prev
        elif self._t_prev is not None:
            step_max = self.config.slew_rate_max_rad_s * (t - self._t_prev)
            px, py = self._mech_prev
            sx = min(step_max, max(-step_max, mx - px))
            sy = min(step_max, max(-step_max, my - py))
            # an unclamped axis keeps the requested value bit for bit (as the batch form does)
            if sx != mx - px:
                flags |= Limit.SLEW
                mx = px + sx
            if sy != my - py:
                flags |= Limit.SLEW
                my = py + sy
        codes, (mx, my), f_dac = fast_dac_stage(mx, my, self.config)
        flags |= Limit(f_dac)
        mech = np.array([mx, my])
        dac = np.array(codes)
        requested = np.array(req, float)
        self._mech_prev = (mx, my)
        if time_ok:
            self._t_prev = t
        self.n_steps += 1
        cmd_limits = Limit(flags)
        if cmd_limits & ~Limit.NON_UNIT:
            self.n_saturated += 1
        for flag in Limit:
            if flag and flag in cmd_limits:
                self.limit_counts[flag.name] += 1
        return FsmCommand(t_s=t if math.isfinite(t) else (self._t_prev or 0.0),
                          theta_error_rad=np.array(err, float),
                          theta_pattern_rad=pattern,
                          theta_optical_rad=np.array(
                              fast_mech_to_optical_exa(mx, my, self.config)),
                          theta_optical_requested_rad=requested,
                          theta_mech_rad=mech, dac=dac, limits=cmd_limits,
                          n_steps=self.n_steps, n_saturated=self.n_saturated)


@dataclass(frozen=True)
class FsmBatch:
    """Vectorised commands over time (axis 0) and any trailing batch axes; see FsmCommand."""

    t_s: np.ndarray
    theta_error_rad: np.ndarray
    theta_pattern_rad: np.ndarray
    theta_optical_rad: np.ndarray
    theta_mech_rad: np.ndarray
    dac: np.ndarray
    limits: np.ndarray = field(repr=False)

    @property
    def saturated(self) -> np.ndarray:
        return (self.limits & ~int(Limit.NON_UNIT)) != 0


def feed_forward_batch(config: FsmChainConfig, t_s, q_lct, q_target, pattern_offset_rad=None,
                       compensate: bool = True) -> FsmBatch:
    """Vectorised :class:`FsmFeedForward` over a record (same results sample by sample).

    Parameters
    ----------
    config : FsmChainConfig
    t_s : array_like, shape (T,)
        Strictly increasing sample times (s).
    q_lct, q_target : array_like, shape (T, ..., 4) (``q_target`` broadcasts)
        Finite unit quaternions (checked: the batch path is for clean offline data).
    pattern_offset_rad : array_like, shape (T, ..., 2), optional
        Pattern offsets already evaluated at ``t_s`` relative to the pattern start.
    compensate : bool
        Add the compensation.

    Returns
    -------
    FsmBatch
    """
    t = np.asarray(t_s, float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise LctFfError('t_s must be a non-empty, finite, strictly increasing 1-D array')
    q1 = as_quaternion(q_lct, 'q_lct', tol=1e-6)
    q2 = as_quaternion(q_target, 'q_target', tol=1e-6)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q2 = q2 / np.linalg.norm(q2, axis=-1, keepdims=True)
    if q1.shape[0] != t.size:
        raise LctFfError(f'q_lct has {q1.shape[0]} samples, t_s has {t.size}')
    err = hxp_to_fsm(pointing_error_hxp(q1, q2), config.pointing_matrix)[..., :2]
    pat = np.zeros_like(err) if pattern_offset_rad is None else np.broadcast_to(
        np.asarray(pattern_offset_rad, float), err.shape)
    requested = superpose(pat, err, compensate)   # Fig 2
    mech_req, flags = optical_exa_to_mech(requested, config)
    dts = np.diff(t)
    step_max = (config.slew_rate_max_rad_s * dts).reshape((-1,) + (1,) * (mech_req.ndim - 1))
    slew = np.zeros(mech_req.shape[:-1], dtype=bool)
    dac_hit = np.any(np.abs(np.clip(dac_from_mech(mech_req, config.dac_coeffs),
                                    config.dac_min, config.dac_max)
                            - dac_from_mech(mech_req, config.dac_coeffs)) > 0.5)
    if not dac_hit and np.all(np.abs(np.diff(mech_req, axis=0)) <= step_max):
        mech = mech_req  # no recursion needed: the slew limit never acts
    else:
        # the slew limit is a recursion in time (vectorised over the batch axes); the DAC clamp
        # feeds back into the next step exactly as in FsmFeedForward.step
        mech = np.empty_like(mech_req)
        _, mech[0], _ = _dac_stage(mech_req[0], config)
        for k in range(1, t.size):
            step = mech_req[k] - mech[k - 1]
            clamped = np.clip(step, -step_max[k - 1], step_max[k - 1])
            slew[k] = np.any(clamped != step, axis=-1)
            limited = np.where(clamped != step, mech[k - 1] + clamped, mech_req[k])
            _, mech[k], _ = _dac_stage(limited, config)
    dac, mech, f_dac = _dac_stage(mech, config)
    flags = flags | np.where(slew, int(Limit.SLEW), 0) | f_dac
    return FsmBatch(t_s=t, theta_error_rad=err, theta_pattern_rad=pat,
                    theta_optical_rad=mech_to_optical_exa(mech, config),
                    theta_mech_rad=mech, dac=dac, limits=flags)
