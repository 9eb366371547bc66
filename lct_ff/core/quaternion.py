"""Quaternion algebra in the paper's conventions (Markley & Crassidis, ref. [22]).

Conventions (stated once, used everywhere in lct_ff)
----------------------------------------------------
- Quaternions are scalar-last, ``q = [q1, q2, q3, q4] = [x, y, z, w]`` with ``q4`` the scalar:
  the order of geometry_msgs/Quaternion and of :meth:`scipy.spatial.transform.Rotation.from_quat`.
- ``q`` and ``-q`` are the same attitude; :func:`quat_equal` and :func:`quat_angle` treat them so.
- The attitude matrix ``Λ(q)`` (Eq 8) maps reference-frame (inertial / hexapod) vectors into the
  body frame. With the same four numbers, ``Λ(q) == Rotation.from_quat(q).as_matrix().T``.
- The product ``q ⊗ p`` (Eq 27a, 28) is Markley's: ``Λ(q ⊗ p) = Λ(q) Λ(p)``. In Hamilton terms
  (ROS/tf2, scipy's ``*``) it is ``p ⊗_H q``. ``q ⊙ p = p ⊗ q`` (Eq 27b, 29).
- Kinematics (Eq 6): ``q̇ = ½ Ξ(q) ω`` with ``ω`` the body rate, i.e. ``q ⊗_H [ω, 0] / 2``.

Every function takes arrays of shape ``(..., 4)`` (quaternions) or ``(..., 3)`` (vectors) and
broadcasts, so one code path serves a single sample (node) and a whole record (batch).
Bad input (wrong shape, NaN/inf, zero or non-unit norm where a rotation is required) raises
:class:`lct_ff.errors.LctFfError`, a :class:`ValueError`, naming the value and what was expected.
"""
from __future__ import annotations

import numpy as np

from lct_ff.errors import LctFfError

#: tolerance on | ||q|| - 1 | for a quaternion to count as a rotation
UNIT_NORM_TOL = 1e-6
#: below this cos(theta_y) the 3-2-1 Euler sequence is treated as gimbal-locked
GIMBAL_LOCK_COS = 1e-9

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------
def as_vector3(v, name: str = 'v') -> np.ndarray:
    """``v`` as a float array of shape ``(..., 3)``; finite, else :class:`LctFfError`."""
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise LctFfError(f'{name} must have shape (..., 3), got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise LctFfError(f'{name} must be finite, got {arr[tuple(bad[:-1])]} '
                         f'(non-finite at index {tuple(int(i) for i in bad)})')
    return arr


def as_quaternion(q, name: str = 'q', *, unit: bool = True,
                  tol: float = UNIT_NORM_TOL) -> np.ndarray:
    """``q`` as a float array of shape ``(..., 4)``, checked.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Scalar-last quaternion(s).
    name : str
        Name used in error messages.
    unit : bool
        Require unit norm within ``tol`` (a rotation). With ``False`` only a non-zero norm is
        required (quaternion algebra on arbitrary quaternions).
    tol : float
        Allowed deviation of the norm from one.

    Raises
    ------
    LctFfError
        Wrong shape, a NaN/inf component, zero norm, or (``unit``) a norm outside ``1 ± tol``.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise LctFfError(f'{name} must have shape (..., 4) (scalar-last x, y, z, w), '
                         f'got {arr.shape}')
    finite = np.isfinite(arr)
    if not finite.all():
        idx = tuple(int(i) for i in np.argwhere(~finite)[0][:-1])
        raise LctFfError(f'{name} must be finite, got {arr[idx].tolist()}'
                         + (f' at index {idx}' if idx else ''))
    norm = np.sqrt(np.einsum('...i,...i->...', arr, arr))
    if np.any(norm < 1e-12):
        idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(norm < 1e-12))[0])
        raise LctFfError(f'{name} has zero norm' + (f' at index {idx}' if arr.ndim > 1 else ''))
    if unit:
        dev = np.abs(norm - 1.0)
        if np.any(dev > tol):
            idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(dev > tol))[0])
            val = np.atleast_1d(norm)[idx] if arr.ndim > 1 else float(norm)
            raise LctFfError(f'{name} must be a unit quaternion (|norm - 1| <= {tol:g}), '
                             f'got norm {float(val):.9g}'
                             + (f' at index {idx}' if arr.ndim > 1 else '')
                             + '; normalise it first with quat_normalize()')
    return arr


def quat_normalize(q) -> np.ndarray:
    """``q / ||q||`` (Eq 5); zero or non-finite input raises :class:`LctFfError`."""
    arr = as_quaternion(q, unit=False)
    return arr / np.linalg.norm(arr, axis=-1, keepdims=True)


def quat_canonical(q) -> np.ndarray:
    """The representative of ``±q`` with non-negative scalar part (``w >= 0``)."""
    arr = np.asarray(q, dtype=float)
    return np.where(arr[..., 3:4] < 0.0, -arr, arr)


# --------------------------------------------------------------------------------------------
# matrices of the appendix
# --------------------------------------------------------------------------------------------
def cross_matrix(v) -> np.ndarray:
    """``[v]×`` such that ``[v]× u = v × u``; shape ``(..., 3, 3)``."""
    v = as_vector3(v)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1),
                     np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], -2)


def xi_matrix(q) -> np.ndarray:
    """``Ξ(q)`` of Eq 7 / Eq 31, shape ``(..., 4, 3)``: ``q̇ = ½ Ξ(q) ω``."""
    q = as_quaternion(q, unit=False)
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([np.stack([q4, -q3, q2], -1),
                     np.stack([q3, q4, -q1], -1),
                     np.stack([-q2, q1, q4], -1),
                     np.stack([-q1, -q2, -q3], -1)], -2)


def psi_matrix(q) -> np.ndarray:
    """``Ψ(q)`` of Eq 30, shape ``(..., 4, 3)``."""
    q = as_quaternion(q, unit=False)
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([np.stack([q4, q3, -q2], -1),
                     np.stack([-q3, q4, q1], -1),
                     np.stack([q2, -q1, q4], -1),
                     np.stack([-q1, -q2, -q3], -1)], -2)


def otimes_matrix(q) -> np.ndarray:
    """``[q⊗] = [Ψ(q) q]`` of Eq 28, shape ``(..., 4, 4)``: ``q ⊗ p = [q⊗] p``."""
    q = as_quaternion(q, unit=False)
    return np.concatenate([psi_matrix(q), q[..., :, None]], axis=-1)


def odot_matrix(q) -> np.ndarray:
    """``[q⊙] = [Ξ(q) q]`` of Eq 29, shape ``(..., 4, 4)``: ``q ⊙ p = [q⊙] p``."""
    q = as_quaternion(q, unit=False)
    return np.concatenate([xi_matrix(q), q[..., :, None]], axis=-1)


# --------------------------------------------------------------------------------------------
# products (Eq 27-29), closed form so that the batch path needs no 4x4 matrices
# --------------------------------------------------------------------------------------------
def _otimes(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Unchecked ``q ⊗ p`` (Eq 27a/28) for hot batch paths; see :func:`quat_multiply`."""
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    p1, p2, p3, p4 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    # vector part: q4 p + p4 q - q × p ; scalar part: q4 p4 - q·p
    return np.stack([q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2),
                     q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3),
                     q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1),
                     q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)], axis=-1)


def quat_multiply(q, p) -> np.ndarray:
    """``q ⊗ p`` (Eq 27a, 28): the composition with ``Λ(q ⊗ p) = Λ(q) Λ(p)``.

    Equal to the Hamilton product ``p ⊗_H q`` (scipy: ``R(p) * R(q)``). Broadcasts.
    """
    return _otimes(as_quaternion(q, 'q', unit=False), as_quaternion(p, 'p', unit=False))


def quat_odot(q, p) -> np.ndarray:
    """``q ⊙ p = p ⊗ q`` (Eq 27b, 29)."""
    return _otimes(as_quaternion(p, 'p', unit=False), as_quaternion(q, 'q', unit=False))


def quat_conjugate(q) -> np.ndarray:
    """``q*``: the vector part negated (the inverse of a unit quaternion)."""
    q = as_quaternion(q, unit=False)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_inverse(q) -> np.ndarray:
    """``q⁻¹ = q* / ||q||²``."""
    q = as_quaternion(q, unit=False)
    return quat_conjugate(q) / np.einsum('...i,...i->...', q, q)[..., None]


def error_quaternion(q_est, q_ref) -> np.ndarray:
    """``δq = q̂ ⊗ q_ref⁻¹`` with ``Λ(δq) = Λ(q̂) Λ(q_ref)ᵀ`` (Eq 20).

    Both inputs must be unit quaternions; the result is canonical (``w >= 0``).
    """
    q_est = as_quaternion(q_est, 'q_est')
    q_ref = as_quaternion(q_ref, 'q_ref')
    return quat_canonical(_otimes(q_est, q_ref * np.array([-1.0, -1.0, -1.0, 1.0])))


# --------------------------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------------------------
def _attitude_matrix(q: np.ndarray) -> np.ndarray:
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # Eq 8, element by element
    return np.stack([
        np.stack([q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4, 2 * (q1 * q2 + q3 * q4),
                  2 * (q1 * q3 - q2 * q4)], -1),
        np.stack([2 * (q2 * q1 - q3 * q4), -q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4,
                  2 * (q2 * q3 + q1 * q4)], -1),
        np.stack([2 * (q3 * q1 + q2 * q4), 2 * (q3 * q2 - q1 * q4),
                  -q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4], -1)], -2)


def attitude_matrix(q) -> np.ndarray:
    """``Λ(q)`` of Eq 8, shape ``(..., 3, 3)``: reference-frame vectors into the body frame.

    Equals ``Rotation.from_quat(q).as_matrix().T``. ``q`` must be a unit quaternion.
    """
    return _attitude_matrix(as_quaternion(q))


def quat_from_attitude_matrix(m) -> np.ndarray:
    """The unit quaternion (``w >= 0``) of an attitude matrix ``Λ`` (inverse of Eq 8).

    ``m`` must be a proper rotation (orthonormal, det +1 within 1e-6): a reflection has no
    quaternion and is refused.
    """
    m = np.asarray(m, dtype=float)
    if m.shape[-2:] != (3, 3):
        raise LctFfError(f'attitude matrix must have shape (..., 3, 3), got {m.shape}')
    if not np.all(np.isfinite(m)):
        raise LctFfError('attitude matrix must be finite')
    eye = np.broadcast_to(np.eye(3), m.shape)
    orth = np.abs(np.swapaxes(m, -1, -2) @ m - eye).max()
    det = np.linalg.det(m)
    if orth > 1e-6 or np.any(np.abs(det - 1.0) > 1e-6):
        raise LctFfError(f'attitude matrix must be a proper rotation (orthonormal, det +1); '
                         f'got max|MᵀM - I| = {orth:.3g}, det = {np.ravel(det)[0]:.6g}')
    # lazy: scipy is slow to import; only quat_from_attitude_matrix() needs it
    from scipy.spatial.transform import Rotation
    flat = m.reshape(-1, 3, 3)
    q = Rotation.from_matrix(np.swapaxes(flat, -1, -2)).as_quat()
    return quat_canonical(q.reshape(m.shape[:-2] + (4,)))


def quat_from_rotvec(phi) -> np.ndarray:
    """``exp`` of a rotation vector ``φ`` (rad): ``[sin(|φ|/2) φ/|φ|, cos(|φ|/2)]``.

    As an attitude increment for body rate ``ω`` over ``dt``, ``q(t+dt) = q(t) ⊗_H exp(ω dt)``,
    i.e. ``quat_multiply(quat_from_rotvec(ω dt), q)`` in Markley's product. Exact for a rate
    constant over the step; numerically safe at ``φ → 0`` (series form).
    """
    phi = as_vector3(phi, 'phi')
    angle = np.sqrt(np.einsum('...i,...i->...', phi, phi))
    half = 0.5 * angle
    small = angle < 1e-6
    # sin(a/2)/a with its Taylor series near zero (relative error < 1e-18 there)
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - angle * angle / 48.0, np.sin(half) / safe)
    return np.concatenate([phi * k[..., None], np.cos(half)[..., None]], axis=-1)


def quat_to_rotvec(q) -> np.ndarray:
    """Rotation vector (rad) of a unit quaternion, angle in ``[0, π]`` (``±q`` agree)."""
    q = quat_canonical(as_quaternion(q))
    v = q[..., :3]
    s = np.sqrt(np.einsum('...i,...i->...', v, v))
    angle = 2.0 * np.arctan2(s, q[..., 3])
    small = s < 1e-12
    k = np.where(small, 2.0 / np.maximum(q[..., 3], 1e-300), angle / np.where(small, 1.0, s))
    return v * k[..., None]


def quat_angle(q, p) -> np.ndarray:
    """Rotation angle (rad, in ``[0, π]``) between two attitudes; ``q`` and ``-q`` are equal.

    Uses ``2 atan2(|vec(δq)|, |w(δq)|)``, accurate for tiny and for 180° differences.
    """
    d = _otimes(as_quaternion(q, 'q'), quat_conjugate(as_quaternion(p, 'p')))
    s = np.sqrt(np.einsum('...i,...i->...', d[..., :3], d[..., :3]))
    return 2.0 * np.arctan2(s, np.abs(d[..., 3]))


def quat_equal(q, p, atol: float = 1e-12) -> bool:
    """True when ``q`` and ``p`` are the same attitude within ``atol`` rad (``±q`` agree)."""
    return bool(np.all(quat_angle(q, p) <= atol))


# --------------------------------------------------------------------------------------------
# Euler angles (Eq 9)
# --------------------------------------------------------------------------------------------
def _euler_321_from_matrix(m: np.ndarray) -> np.ndarray:
    m13 = np.clip(m[..., 0, 2], -1.0, 1.0)
    cos_y = np.hypot(m[..., 0, 0], m[..., 0, 1])
    locked = cos_y < GIMBAL_LOCK_COS
    # Eq 9; at gimbal lock only θx ± θz is defined: report θz = 0 and put the rotation in θx
    theta_x = np.where(locked, np.arctan2(-m[..., 2, 1], m[..., 1, 1]),
                       np.arctan2(m[..., 1, 2], m[..., 2, 2]))
    theta_y = np.arcsin(-m13)
    theta_z = np.where(locked, 0.0, np.arctan2(m[..., 0, 1], m[..., 0, 0]))
    return np.stack([theta_x, theta_y, theta_z], axis=-1)


def euler_321_from_quat(q) -> np.ndarray:
    """The 3-2-1 Euler angles ``[θx, θy, θz]`` (rad) of Eq 9, shape ``(..., 3)``.

    ``Λ(q) = R1(θx) R2(θy) R3(θz)`` with ``θx = atan2(Λ23, Λ33)``, ``θy = asin(-Λ13)`` (argument
    clipped to [-1, 1]) and ``θz = atan2(Λ12, Λ11)``; equals scipy's
    ``as_euler('ZYX')[::-1]``. At gimbal lock (``|θy| = 90°``) only ``θx ± θz`` is defined;
    ``θz = 0`` is returned and the whole rotation is put in ``θx``.
    """
    return _euler_321_from_matrix(attitude_matrix(q))


def quat_from_euler_321(theta) -> np.ndarray:
    """Inverse of :func:`euler_321_from_quat`: unit quaternion of ``[θx, θy, θz]`` (rad)."""
    theta = as_vector3(theta, 'theta')
    hx, hy, hz = 0.5 * theta[..., 0], 0.5 * theta[..., 1], 0.5 * theta[..., 2]
    cx, sx, cy, sy, cz, sz = np.cos(hx), np.sin(hx), np.cos(hy), np.sin(hy), np.cos(hz), np.sin(hz)
    # Λ = R1(θx) R2(θy) R3(θz)  ⇔  q = q_x ⊗ q_y ⊗ q_z (Markley product)
    return quat_canonical(np.stack([sx * cy * cz - cx * sy * sz,
                                    cx * sy * cz + sx * cy * sz,
                                    cx * cy * sz - sx * sy * cz,
                                    cx * cy * cz + sx * sy * sz], axis=-1))


# --------------------------------------------------------------------------------------------
# attitude and pointing errors (Eq 20-22)
# --------------------------------------------------------------------------------------------
def attitude_error_matrix(q_est, q_true) -> np.ndarray:
    """``Λ̃ = Λ̂ Λᵀ`` of Eq 20, shape ``(..., 3, 3)``."""
    return attitude_matrix(q_est) @ np.swapaxes(attitude_matrix(q_true), -1, -2)


def _small_angle_error_from_dq(d: np.ndarray) -> np.ndarray:
    d1, d2, d3, d4 = d[..., 0], d[..., 1], d[..., 2], d[..., 3]
    # [Λ̃23, Λ̃31, Λ̃12] of Λ̃ = Λ(δq) (Eq 8 elements)
    return np.stack([2 * (d2 * d3 + d1 * d4), 2 * (d3 * d1 + d2 * d4),
                     2 * (d1 * d2 + d3 * d4)], axis=-1)


def small_angle_error_vector(q_est, q_true) -> np.ndarray:
    """``ε = [Λ̃23, Λ̃31, Λ̃12]`` (rad) of Eq 20, shape ``(..., 3)``.

    Computed from ``δq = q̂ ⊗ q⁻¹`` (``Λ̃ = Λ(δq)``) without forming 3×3 matrices; for small
    errors ``ε ≈ 2 vec(δq)``, the rotation vector from truth to estimate.
    """
    q_est = as_quaternion(q_est, 'q_est')
    q_true = as_quaternion(q_true, 'q_true')
    return _small_angle_error_from_dq(_otimes(q_est, q_true * np.array([-1., -1., -1., 1.])))


def boresight_body(q, r=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``u = Λ(q) r`` of Eq 21: a reference-frame direction ``r`` seen in the body frame."""
    r = as_vector3(r, 'r')
    norm = np.linalg.norm(r, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise LctFfError('boresight direction r must be non-zero')
    return np.einsum('...ij,...j->...i', attitude_matrix(q), r / norm)


def pointing_error_angle(q_est, q_true, r=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Pointing error ``α = acos(u_trueᵀ û)`` (rad) of Eq 21-22, argument clipped to [-1, 1].

    Accurate to about 1e-8 rad near zero (the limit of ``acos``); see
    :func:`pointing_error_angle_stable` for an ``atan2`` form exact at every angle.
    """
    dot = np.einsum('...i,...i->...', boresight_body(q_true, r), boresight_body(q_est, r))
    return np.arccos(np.clip(dot, -1.0, 1.0))


def pointing_error_angle_stable(q_est, q_true, r=(0.0, 0.0, 1.0)) -> np.ndarray:
    """The angle of Eq 22 as ``atan2(|u × û|, u · û)``: same value, full precision near 0."""
    u = boresight_body(q_true, r)
    uh = boresight_body(q_est, r)
    return np.arctan2(np.linalg.norm(np.cross(u, uh), axis=-1),
                      np.einsum('...i,...i->...', u, uh))
