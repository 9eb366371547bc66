"""Mounting reconstruction between the FSM frame and the gyro frame (Section IV.B.1, Eq 24-26).

Model
-----
The (statically pre-calibrated) gyro sees the body rotation in its own frame, the FSM measures
the two components of the same rotation about its tip and tilt axes:

``ω_gyro = R_gyro_from_fsm ω_fsm3``, ``ω_fsm3 = [ω_fsm,x, ω_fsm,y, ω_fsm,z]``, with
``R_gyro_from_fsm`` a proper rotation. The FSM cannot sense ``ω_fsm,z`` (rotation about the
beam), so only the first two columns are observable: ``ω_gyro = R_est ω_fsm`` (Eq 24) with
``R_est = R_gyro_from_fsm[:, :2]`` (3×2), fitted by least squares. Eq 26 completes the third
column as ``R_est,1 × R_est,2``; the completed matrix is projected onto the nearest rotation
(:func:`scipy.linalg.orthogonal_procrustes`) because noise leaves the fitted columns slightly
non-unit and non-orthogonal (the paper's Eq 25 columns have norms 0.961 and 0.995).

Sense of the matrix (the same as Λ of Eq 8)
--------------------------------------------
``R_gyro_from_fsm`` maps the *coordinates* of a vector in the FSM frame to its coordinates in
the gyro frame, ``v_gyro = R_gyro_from_fsm v_fsm``. That is the sense of the attitude matrix
``Λ(q)`` of :mod:`lct_ff.core.quaternion` (reference-frame coordinates into body-frame
coordinates), with the FSM frame as the reference and the gyro frame as the body:
``R_gyro_from_fsm = Λ(q_gyro_from_fsm)`` for the quaternion
:attr:`MountingResult.q_gyro_from_fsm`, and the maps compose by plain products in either form,
``Λ_gyro←ref = R_gyro_from_fsm Λ_fsm←ref`` ⇔ ``q_gyro←ref = q_gyro_from_fsm ⊗ q_fsm←ref``
(Markley's product, ``Λ(q ⊗ p) = Λ(q) Λ(p)``). The trap this naming avoids: as a scipy
:class:`~scipy.spatial.transform.Rotation`, ``Rotation.from_matrix(R_gyro_from_fsm)`` is the
*inverse* of ``Rotation.from_quat(q_gyro_from_fsm)`` (``Λ(q) = from_quat(q).as_matrix().T``),
so a quaternion taken with ``Rotation.from_matrix(R).as_quat()`` must not be fed to Λ.

Euler angles
------------
``R_gyro_from_fsm = Rx(α) Ry(β) Rz(γ)`` — rotation matrices about x, y and z *in this order*
(intrinsic x-y'-z'', scipy ``'XYZ'``), the order Table 3 lists α, β, γ: the FSM axes are the
gyro axes turned by α about x, then β about the new y, then γ about the newest z. The
sequence is singular at ``β = ±90°``; near it the α and γ errors are amplified by about
``1/cos β`` (3.9× at the Table 3 value β = 75°), see :func:`gimbal_amplification`.

Reflection
----------
``det[a, b, a × b] = |a × b|² ≥ 0``: the cross-product completion always yields a right-handed
matrix, so a handedness flip between the gyro and the FSM frame (the paper's Eq 23 has
``det C < 0``) is *unobservable* from two FSM axes and would silently give a wrong third column
and wrong angles. It must come from the static calibration
(:func:`lct_ff.core.calibration.handedness_split`): pass the sign convention as ``axis_signs``
and the reconstruction runs on ``S ω_gyro`` (a right-handed frame), returning the proper
rotation ``R_gyro_from_fsm`` and the full map ``S R_gyro_from_fsm``
(:attr:`MountingResult.map_raw_gyro_from_fsm`) with ``reflection = True``.
"""
from __future__ import annotations

from dataclasses import dataclass
import warnings

import numpy as np
from scipy.linalg import orthogonal_procrustes
from scipy.spatial.transform import Rotation

from lct_ff.core.quaternion import quat_from_attitude_matrix
from lct_ff.errors import LctFfError

DEG = np.pi / 180.0

#: Euler sequence of :attr:`MountingResult.angles_deg` (scipy notation, intrinsic)
EULER_SEQUENCE = 'XYZ'


def rotation_gyro_from_fsm(angles_deg) -> np.ndarray:
    """``R_gyro_from_fsm = Rx(α) Ry(β) Rz(γ)`` for ``[α, β, γ]`` (deg): ``v_gyro = R v_fsm``."""
    a = np.asarray(angles_deg, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise LctFfError(f'angles_deg must be 3 finite angles [alpha, beta, gamma] (deg), '
                         f'got {angles_deg!r}')
    return Rotation.from_euler(EULER_SEQUENCE, a, degrees=True).as_matrix()


def angles_of_gyro_from_fsm(R_gyro_from_fsm) -> np.ndarray:
    """``[α, β, γ]`` (deg) of a proper rotation, inverse of :func:`rotation_gyro_from_fsm`.

    scipy's ``Rotation.from_matrix(R).as_euler('XYZ')``: ``β`` in ``[-90°, 90°]``, ``α`` and
    ``γ`` in ``(-180°, 180°]``. At gimbal lock (``|β| = 90°``) only ``α ± γ`` is defined; then
    ``γ = 0`` and the rotation about the common axis is reported in ``α`` (scipy's warning is
    silenced here: :func:`gimbal_amplification` reports the condition).
    """
    r = np.asarray(R_gyro_from_fsm, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise LctFfError(f'R_gyro_from_fsm must be a finite 3x3 matrix, got shape {r.shape}')
    try:
        rot = Rotation.from_matrix(r)
    except ValueError as exc:       # det <= 0: a reflection or a singular matrix
        raise LctFfError(f'R_gyro_from_fsm must be a proper rotation: {exc}') from None
    with warnings.catch_warnings():
        warnings.filterwarnings('ignore', message='Gimbal lock detected', category=UserWarning)
        return rot.as_euler(EULER_SEQUENCE, degrees=True)


def gimbal_amplification(beta_deg: float) -> float:
    """``1/|cos β|``: how much a small rotation error is amplified in α and γ near gimbal lock."""
    return float(1.0 / max(abs(np.cos(np.radians(beta_deg))), 1e-12))


def nearest_rotation(M) -> np.ndarray:
    """The proper rotation closest to ``M`` in the Frobenius norm (orthogonal Procrustes).

    ``M`` must have ``det M > 0``: then the nearest orthogonal matrix
    (:func:`scipy.linalg.orthogonal_procrustes`, ``U Vᵀ`` of the SVD) is the nearest proper
    rotation. A matrix with ``det M < 0`` holds a reflection, which must be separated first
    (``axis_signs``, module docstring), so it is refused rather than silently turned into a
    rotation; the Eq 26 completion always has ``det >= 0``.
    """
    m = np.asarray(M, dtype=float)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise LctFfError(f'M must be a finite 3x3 matrix, got shape {m.shape}')
    s = np.linalg.svd(m, compute_uv=False)
    if s[-1] <= 1e-12 * s[0]:
        raise LctFfError(f'cannot project a rank-deficient matrix (singular values {s}) onto '
                         f'a rotation')
    det = float(np.linalg.det(m))
    if det < 0.0:
        raise LctFfError(f'M has det {det:.6g} < 0: it contains a reflection; separate it with '
                         f'an axis sign convention (axis_signs) before projecting')
    rot, _ = orthogonal_procrustes(np.eye(3), m)
    return rot


@dataclass(frozen=True)
class MountingResult:
    """Outcome of :func:`reconstruct_mounting`.

    Attributes
    ----------
    R_est : ndarray (3, 2)
        Least-squares fit of Eq 24 (in the sign-corrected gyro frame ``S ω_gyro``).
    R_completed : ndarray (3, 3)
        ``[R_est,1, R_est,2, R_est,1 × R_est,2]`` of Eq 26, before projection.
    R_gyro_from_fsm : ndarray (3, 3)
        Nearest proper rotation to ``R_completed``: ``v_gyro = R_gyro_from_fsm v_fsm`` into the
        (sign-corrected) gyro frame; the sense of Λ (module docstring).
    axis_signs : ndarray (3,)
        The sign convention ``S = diag(axis_signs)`` applied to the gyro data.
    reflection : bool
        ``det S < 0``: the full FSM → raw gyro map ``S R_gyro_from_fsm``
        (:attr:`map_raw_gyro_from_fsm`) is a reflection.
    angles_deg : ndarray (3,)
        ``[α, β, γ]`` of ``R_gyro_from_fsm = Rx(α) Ry(β) Rz(γ)`` (deg).
    residual_rms_rad_s : ndarray (3,)
        RMS residual of Eq 24 per gyro axis (rad/s).
    column_norms : ndarray (2,)
        Norms of the fitted columns (1 for a perfect rotation).
    column_angle_deg : float
        Angle between the fitted columns (90° for a perfect rotation).
    gimbal_amplification : float
        ``1/|cos β|``, the error amplification of α and γ.
    """

    R_est: np.ndarray
    R_completed: np.ndarray
    R_gyro_from_fsm: np.ndarray
    axis_signs: np.ndarray
    reflection: bool
    angles_deg: np.ndarray
    residual_rms_rad_s: np.ndarray
    column_norms: np.ndarray
    column_angle_deg: float
    gimbal_amplification: float

    @property
    def map_raw_gyro_from_fsm(self) -> np.ndarray:
        """``S R_gyro_from_fsm``: FSM-frame rates into the raw (maybe left-handed) gyro frame."""
        return np.diag(self.axis_signs) @ self.R_gyro_from_fsm

    @property
    def q_gyro_from_fsm(self) -> np.ndarray:
        """Scalar-last quaternion with ``Λ(q) = R_gyro_from_fsm`` (Eq 8), ``w >= 0``.

        Composes with attitudes in Markley's product: ``q_gyro←ref = q_gyro_from_fsm ⊗
        q_fsm←ref``. Not ``Rotation.from_matrix(R_gyro_from_fsm).as_quat()``, which is its
        conjugate (module docstring).
        """
        return quat_from_attitude_matrix(self.R_gyro_from_fsm)

    def to_json_dict(self) -> dict:
        """``{"R_est": 3x2, "R": 3x3, "angles_deg": [α, β, γ], ...}`` as plain lists."""
        return {'R_est': self.R_est.tolist(), 'R': self.R_gyro_from_fsm.tolist(),
                'angles_deg': [float(a) for a in self.angles_deg],
                'euler_sequence': 'R = Rx(alpha) Ry(beta) Rz(gamma) (intrinsic XYZ), '
                                  'FSM frame -> gyro frame',
                'R_sense': 'v_gyro = R v_fsm (coordinates; the sense of Lambda(q), Eq 8)',
                'q_gyro_from_fsm': [float(v) for v in self.q_gyro_from_fsm],
                'R_completed': self.R_completed.tolist(),
                'axis_signs': self.axis_signs.tolist(), 'reflection': bool(self.reflection),
                'residual_rms_rad_s': self.residual_rms_rad_s.tolist(),
                'column_norms': self.column_norms.tolist(),
                'column_angle_deg': float(self.column_angle_deg),
                'gimbal_amplification': float(self.gimbal_amplification)}

    def summary_lines(self) -> list[str]:
        """Printable R_est, completed R and the angles."""
        def rows(m):
            return ['  [' + ', '.join(f'{v:+.6f}' for v in row) + ']' for row in m]
        out = ['R_est (Eq 24, 3x2):', *rows(self.R_est),
               'R_est,3D completed with R_est,1 x R_est,2 (Eq 26):', *rows(self.R_completed),
               'R (nearest proper rotation, v_gyro = R v_fsm):', *rows(self.R_gyro_from_fsm),
               'angles (R = Rx(alpha) Ry(beta) Rz(gamma)): alpha {:.4f}  beta {:.4f}  '
               'gamma {:.4f} deg'.format(*self.angles_deg),
               f'column norms {self.column_norms[0]:.5f}, {self.column_norms[1]:.5f}; '
               f'angle between columns {self.column_angle_deg:.4f} deg; '
               f'gimbal amplification 1/cos(beta) = {self.gimbal_amplification:.2f}',
               'residual RMS (deg/s): ' + ', '.join(f'{v / DEG:.5f}'
                                                    for v in self.residual_rms_rad_s)]
        if self.reflection:
            out.append(f'NOTE: axis signs {self.axis_signs.tolist()} applied: the FSM -> gyro '
                       f'map is the reflection S R (det -1)')
        return out


def fit_r_est(omega_fsm_rad_s, omega_gyro_rad_s) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of Eq 24: ``ω_gyro ≈ R_est ω_fsm``; returns ``(R_est (3, 2), residuals)``."""
    f = np.asarray(omega_fsm_rad_s, dtype=float)
    g = np.asarray(omega_gyro_rad_s, dtype=float)
    if f.ndim != 2 or f.shape[1] != 2 or g.ndim != 2 or g.shape[1] != 3 or len(f) != len(g):
        raise LctFfError(f'omega_fsm_rad_s must be (N, 2) and omega_gyro_rad_s (N, 3) with the '
                         f'same N, got {f.shape} and {g.shape}')
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
        raise LctFfError('FSM and gyro rates must be finite')
    if len(f) < 10:
        raise LctFfError(f'need at least 10 samples, got {len(f)}')
    sv = np.linalg.svd(f, compute_uv=False)
    if sv[-1] < 1e-6 * sv[0] or sv[0] == 0.0:
        raise LctFfError(f'the FSM rates do not excite both FSM axes independently (singular '
                         f'values {sv}); move about x and y')
    sol, *_ = np.linalg.lstsq(f, g, rcond=None)     # g = f @ R_estᵀ
    return sol.T, g - f @ sol


def reconstruct_mounting(omega_fsm_rad_s, omega_gyro_rad_s, *,
                         axis_signs=(1.0, 1.0, 1.0)) -> MountingResult:
    """Eq 24-26: fit ``R_est``, complete with the cross product, project, extract angles.

    Parameters
    ----------
    omega_fsm_rad_s : array_like (N, 2)
        Rates about the FSM x and y axes (rad/s).
    omega_gyro_rad_s : array_like (N, 3)
        Pre-calibrated gyro rates (rad/s) at the same instants.
    axis_signs : array_like (3,) of ±1
        Sign convention of the gyro axes (from the static calibration's
        :func:`~lct_ff.core.calibration.handedness_split`); an odd number of -1 marks a
        reflection, which two FSM axes cannot reveal (module docstring).

    Returns
    -------
    MountingResult
    """
    s = np.asarray(axis_signs, dtype=float)
    if s.shape != (3,) or not np.all(np.isin(s, (-1.0, 1.0))):
        raise LctFfError(f'axis_signs must be three values of +1 or -1, got {axis_signs!r}')
    g = np.asarray(omega_gyro_rad_s, dtype=float)
    if g.ndim == 2 and g.shape[1] == 3:
        g = g * s
    r_est, resid = fit_r_est(omega_fsm_rad_s, g)
    c1, c2 = r_est[:, 0], r_est[:, 1]
    completed = np.column_stack([c1, c2, np.cross(c1, c2)])     # Eq 26
    rot = nearest_rotation(completed)
    angles = angles_of_gyro_from_fsm(rot)
    norms = np.linalg.norm(r_est, axis=0)
    cosang = np.clip(c1 @ c2 / max(norms[0] * norms[1], 1e-300), -1.0, 1.0)
    return MountingResult(
        R_est=r_est, R_completed=completed, R_gyro_from_fsm=rot, axis_signs=s,
        reflection=bool(np.prod(s) < 0), angles_deg=angles,
        residual_rms_rad_s=np.sqrt(np.mean(resid ** 2, axis=0)), column_norms=norms,
        column_angle_deg=float(np.degrees(np.arccos(cosang))),
        gimbal_amplification=gimbal_amplification(angles[1]))


def angle_errors_deg(estimated_deg, true_deg) -> np.ndarray:
    """``estimated - true`` (deg), wrapped to ``(-180, 180]``."""
    d = np.asarray(estimated_deg, dtype=float) - np.asarray(true_deg, dtype=float)
    return (d + 180.0) % 360.0 - 180.0
