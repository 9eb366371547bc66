"""Static gyro calibration: the error model of Eq 1, its inverse Eq 2, and the least-squares fit.

Model (Section III.A, Eq 1-2)
-----------------------------
The gyro measures ``ω̃ = A ω + o + ν`` (Eq 1) with ``A`` the gain / non-orthogonality / mounting
matrix, ``o`` the offset and ``ν`` noise. The calibration applies ``ω̂ = C (ω̃ + b)`` (Eq 2) with
``C = A⁻¹`` and ``b = -o``: twelve parameters.

Units: rad/s everywhere here. The paper prints ``b`` in deg/s (Eq 23); :func:`paper_eq23`
converts (``b_rad_s = b_deg_s · π/180``).

The fit
-------
The noise is in the *gyro* (``ν`` in Eq 1), the reference (ADCS, hexapod, turntable encoder) is
taken as exact. Ordinary least squares is therefore unbiased for the forward model of Eq 1,
``ω̃_i = A_i · ω_ref + o_i`` for each gyro axis ``i`` (a 4-parameter linear regression per axis),
and the calibration follows as ``C = A⁻¹``, ``b = -o``. Regressing ``ω_ref`` on ``ω̃`` (the inverse
model directly) would put the noise in the regressor and bias ``C`` towards zero by about
``σ²/var(ω̃)`` (errors-in-variables attenuation); the forward fit avoids that.

Uncertainty: per axis ``cov(A_i, o_i) = s_i² (XᵀX)⁻¹`` with ``s_i²`` the residual variance and
``X = [ω_ref, 1]``; propagated to ``C`` through ``dC = -C dA C``. This assumes white residuals;
the 200 Hz samples of a gyro whose noise is band-limited near Nyquist are close to white, so the
printed sigmas are honest to within tens of percent (see ``docs/calibration.md``).

Refusals
--------
- data that does not excite every axis at several distinct rates (:func:`check_excitation`),
- a design matrix too ill-conditioned to separate the axes,
- a fitted ``C`` that is singular or has condition number above :data:`MAX_CONDITION_NUMBER`.

A reflection (``det C < 0``, as the paper's Eq 23: ``det C = -1.013``) is *not* refused: Eq 2
remains a valid map from gyro readings to reference-frame rates. It is reported explicitly as an
axis-handedness mismatch (:attr:`StaticCalibration.is_reflection`,
:func:`handedness_split`), because anything that extracts a mounting *rotation* from ``C`` must
separate the reflection first (``docs/reproduction-notes.md#eq-23-the-reflection``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lct_ff.core.quaternion import as_vector3
from lct_ff.errors import LctFfError

DEG = np.pi / 180.0

#: the largest condition number of ``C`` accepted. A plausible MEMS calibration is within a few
#: percent of a signed permutation (cond ≈ 1.0-1.2); cond 10 already means one axis is read
#: with a tenth of the gain of another, i.e. a broken or mis-identified sensor.
MAX_CONDITION_NUMBER = 10.0

#: the node that reads the YAML written by :meth:`StaticCalibration.to_yaml`
NODE_NAME = 'gyro_calibrator'

#: the paper's Eq 23 (HIL bench, CubeISL): C (a.u.) and b (deg/s, as printed)
EQ23_C = np.array([[1.0008, -0.0264, 0.0184],
                   [0.0256, 1.0052, -0.0111],
                   [-0.0556, -0.0481, -1.0066]])
EQ23_B_DEG_S = np.array([0.35, -2.69, 0.28])


def _as_matrix3(m, name: str) -> np.ndarray:
    arr = np.asarray(m, dtype=float)
    if arr.shape == (9,):
        arr = arr.reshape(3, 3)
    if arr.shape != (3, 3):
        raise LctFfError(f'{name} must be a 3x3 matrix (or 9 floats, row-major), '
                         f'got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise LctFfError(f'{name} must be finite, got {arr.tolist()}')
    return arr


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class StaticCalibration:
    """The twelve parameters of Eq 2: ``ω̂ = C (ω̃ + b)``.

    Parameters
    ----------
    C : array_like, shape (3, 3) or (9,) row-major
        Calibrated gain matrix (a.u.), ``C = A⁻¹`` of Eq 1. Must be finite with condition
        number at most :data:`MAX_CONDITION_NUMBER` (a singular or badly conditioned ``C`` is
        refused). ``det C < 0`` is allowed and flagged (:attr:`is_reflection`).
    b_rad_s : array_like, shape (3,)
        Calibrated offset (rad/s), ``b = -o`` of Eq 1, added to the raw reading *before* ``C``.
    """

    C: np.ndarray
    b_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        c = _as_matrix3(self.C, 'C')
        b = np.asarray(self.b_rad_s, dtype=float)
        if b.shape != (3,):
            raise LctFfError(f'b_rad_s must have shape (3,), got {b.shape}')
        if not np.all(np.isfinite(b)):
            raise LctFfError(f'b_rad_s must be finite, got {b.tolist()}')
        sv = np.linalg.svd(c, compute_uv=False)
        if sv[-1] <= 1e-12 * max(sv[0], 1e-300):
            raise LctFfError(f'C is singular (singular values {sv.tolist()}); a gain matrix '
                             f'must be invertible')
        cond = sv[0] / sv[-1]
        if cond > MAX_CONDITION_NUMBER:
            raise LctFfError(f'C is badly conditioned: cond(C) = {cond:.4g} > '
                             f'{MAX_CONDITION_NUMBER:g} (singular values {np.round(sv, 6)})')
        object.__setattr__(self, 'C', _readonly(c))
        object.__setattr__(self, 'b_rad_s', _readonly(b))

    # ---------------------------------------------------------------- constructors
    @classmethod
    def identity(cls) -> StaticCalibration:
        """``C = I``, ``b = 0``: the raw reading passes unchanged."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_error_model(cls, A, o_rad_s) -> StaticCalibration:
        """The exact inverse of the Eq 1 error model: ``C = A⁻¹``, ``b = -o``."""
        a = _as_matrix3(A, 'A')
        return cls(np.linalg.inv(a), -as_vector3(o_rad_s, 'o_rad_s'))

    # ---------------------------------------------------------------- properties
    @property
    def det(self) -> float:
        """``det C``; negative means an axis-handedness mismatch (see module docstring)."""
        return float(np.linalg.det(self.C))

    @property
    def condition_number(self) -> float:
        """2-norm condition number of ``C``."""
        return float(np.linalg.cond(self.C))

    @property
    def is_reflection(self) -> bool:
        """True when ``det C < 0``: gyro and reference axes have opposite handedness."""
        return self.det < 0.0

    @property
    def A(self) -> np.ndarray:
        """The Eq 1 gain matrix ``A = C⁻¹``."""
        return np.linalg.inv(self.C)

    @property
    def o_rad_s(self) -> np.ndarray:
        """The Eq 1 offset ``o = -b`` (rad/s)."""
        return -self.b_rad_s

    # ---------------------------------------------------------------- Eq 2
    def apply(self, omega_meas_rad_s) -> np.ndarray:
        """Eq 2: ``ω̂ = C (ω̃ + b)``, rad/s, for one sample ``(3,)`` or a batch ``(..., 3)``."""
        w = as_vector3(omega_meas_rad_s, 'omega_meas_rad_s')
        # row-vector form of C (w + b) so one line serves (3,) and (N, 3)
        return (w + self.b_rad_s) @ self.C.T

    def invert(self, omega_cal_rad_s) -> np.ndarray:
        """Inverse of Eq 2: the raw reading ``ω̃ = C⁻¹ ω̂ - b`` that calibrates to ``ω̂``."""
        w = as_vector3(omega_cal_rad_s, 'omega_cal_rad_s')
        return np.linalg.solve(self.C, w.T).T - self.b_rad_s

    # ---------------------------------------------------------------- YAML
    def to_ros_parameters(self) -> dict:
        """``{'static_c': [9 floats, row-major], 'static_b_rad_s': [3 floats]}``."""
        return {'static_c': [float(x) for x in self.C.ravel()],
                'static_b_rad_s': [float(x) for x in self.b_rad_s]}

    def to_yaml(self, path, *, comments: list[str] | None = None,
                node_name: str = NODE_NAME) -> Path:
        """Write a ROS 2 parameter file the calibrator node loads directly.

        Layout ``<node_name>: ros__parameters: {static_c, static_b_rad_s}``; every float is
        written with a decimal point and 17 significant digits (exact round trip). ``comments``
        are written as ``#`` lines at the top (fit residuals and uncertainties).
        """
        path = Path(path)
        params = self.to_ros_parameters()

        def fmt(xs):
            return '[' + ', '.join(_float_literal(x) for x in xs) + ']'
        lines = [f'# {c}' for c in (comments or [])]
        lines += [f'{node_name}:', '  ros__parameters:',
                  '    # Eq 2: omega_cal = C (omega_raw + b); C row-major, b in rad/s',
                  f'    static_c: {fmt(params["static_c"])}',
                  f'    static_b_rad_s: {fmt(params["static_b_rad_s"])}', '']
        path.write_text('\n'.join(lines))
        return path

    @classmethod
    def from_yaml(cls, path, *, node_name: str = NODE_NAME) -> StaticCalibration:
        """Read the file written by :meth:`to_yaml` (or any ROS parameter file with the keys).

        The parameters are looked up under ``<node_name>`` and then under ``/**``.
        """
        # lazy: yaml is slow to import; only from_yaml() needs it
        import yaml
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise LctFfError(f'cannot read calibration YAML {path}: {exc}') from exc
        if not isinstance(doc, dict):
            raise LctFfError(f'{path}: expected a mapping at top level, got {type(doc).__name__}')
        for key in (node_name, '/' + node_name, '/**'):
            block = (doc.get(key) or {}).get('ros__parameters') if isinstance(
                doc.get(key), dict) else None
            if isinstance(block, dict) and 'static_c' in block:
                break
        else:
            raise LctFfError(f'{path}: no {node_name}.ros__parameters.static_c found '
                             f'(top-level keys: {list(doc)})')
        if 'static_b_rad_s' not in block:
            raise LctFfError(f'{path}: static_b_rad_s missing next to static_c')
        c = np.asarray(block['static_c'], dtype=float)
        if c.shape != (9,):
            raise LctFfError(f'{path}: static_c must be 9 floats (row-major 3x3), '
                             f'got shape {c.shape}')
        return cls(c.reshape(3, 3), block['static_b_rad_s'])


def _float_literal(x: float) -> str:
    s = repr(float(x))
    return s if ('.' in s or 'e' in s or 'inf' in s or 'nan' in s) else s + '.0'


def paper_eq23() -> StaticCalibration:
    """The paper's Eq 23 calibration, ``b`` converted from deg/s to rad/s (det C = -1.013)."""
    return StaticCalibration(EQ23_C, EQ23_B_DEG_S * DEG)


def handedness_split(C) -> tuple[int | None, np.ndarray]:
    """Separate an axis reflection from a gain matrix.

    Returns ``(axis, S)`` with ``S = diag(±1)`` such that ``S C`` has ``det > 0``. For a proper
    ``C`` (``det > 0``) the result is ``(None, I)``. For a reflection, ``axis`` is the axis
    whose sign flip makes ``S C`` closest to the identity (largest trace of its polar rotation);
    any single flip removes the reflection equally well, the choice only names the axis that is
    most plausibly wired/logged with the wrong sign (for Eq 23 it is z, ``C33 ≈ -1``).
    """
    c = _as_matrix3(C, 'C')
    if np.linalg.det(c) > 0.0:
        return None, np.eye(3)
    best, best_trace = 0, -np.inf
    for k in range(3):
        s = np.eye(3)
        s[k, k] = -1.0
        u, _, vt = np.linalg.svd(s @ c)
        tr = float(np.trace(u @ vt))
        if tr > best_trace:
            best, best_trace = k, tr
    s = np.eye(3)
    s[best, best] = -1.0
    return best, s


# ============================================================================================
# excitation check
# ============================================================================================
@dataclass(frozen=True)
class ExcitationConfig:
    """What counts as "motion at various velocities and on each axis" (Section III.A.1).

    Parameters
    ----------
    min_rate_rad_s : float
        A sample excites an axis when the reference rate on it is at least this (rad/s).
    level_resolution_rad_s : float
        Rates are grouped into levels (bins) of this width (rad/s).
    min_samples_per_level : int
        A level counts when at least this many samples fall in it (ramps through a level do
        not count).
    min_levels : int
        Each axis needs at least this many distinct non-zero rate levels; with the paper's
        profile every axis has five (15, -10, 5, -2.5, 1.25 deg/s).
    max_design_condition : float
        Refuse when the (column-scaled) design matrix ``[ω_ref, 1]`` has a larger condition
        number: the axes moved together and cannot be separated.
    """

    min_rate_rad_s: float = 0.5 * DEG
    level_resolution_rad_s: float = 0.25 * DEG
    min_samples_per_level: int = 50
    min_levels: int = 3
    max_design_condition: float = 1e3

    def __post_init__(self):
        for name in ('min_rate_rad_s', 'level_resolution_rad_s', 'max_design_condition'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise LctFfError(f'ExcitationConfig.{name} must be a positive number, got {v!r}')
        for name in ('min_samples_per_level', 'min_levels'):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise LctFfError(f'ExcitationConfig.{name} must be an integer >= 1, got {v!r}')


def rate_levels(omega_ref_rad_s, config: ExcitationConfig = ExcitationConfig()) -> list[int]:
    """Distinct non-zero rate levels per reference axis (see :class:`ExcitationConfig`)."""
    w = as_vector3(omega_ref_rad_s, 'omega_ref_rad_s').reshape(-1, 3)
    out = []
    for k in range(3):
        x = w[:, k]
        x = x[np.abs(x) >= config.min_rate_rad_s]
        if x.size == 0:
            out.append(0)
            continue
        bins = np.round(x / config.level_resolution_rad_s).astype(np.int64)
        _, counts = np.unique(bins, return_counts=True)
        out.append(int(np.count_nonzero(counts >= config.min_samples_per_level)))
    return out


def check_excitation(omega_ref_rad_s, config: ExcitationConfig = ExcitationConfig()) -> list[int]:
    """Refuse reference data that cannot determine all twelve parameters.

    Returns the rate levels per axis when every axis has at least ``config.min_levels``;
    otherwise raises :class:`LctFfError` naming the axes that are missing or under-excited.
    """
    levels = rate_levels(omega_ref_rad_s, config)
    bad = [k for k in range(3) if levels[k] < config.min_levels]
    if bad:
        names = ', '.join(f'{"xyz"[k]} ({levels[k]} level{"s" if levels[k] != 1 else ""})'
                          for k in bad)
        raise LctFfError(
            f'calibration data does not excite every axis at several rates: axis {names}; '
            f'need >= {config.min_levels} distinct rate levels of |rate| >= '
            f'{config.min_rate_rad_s / DEG:g} deg/s, each held for >= '
            f'{config.min_samples_per_level} samples (levels per axis x, y, z: {levels}). '
            f'Add turntable runs about the missing axis instead of over-fitting.')
    return levels


# ============================================================================================
# least-squares fit
# ============================================================================================
@dataclass(frozen=True)
class StaticFitResult:
    """Outcome of :func:`fit_static_calibration`.

    Attributes
    ----------
    calibration : StaticCalibration
        The fitted ``C``, ``b`` (rad/s).
    sigma_C : ndarray (3, 3)
        1-σ uncertainty of each element of ``C`` (a.u.).
    sigma_b_rad_s : ndarray (3,)
        1-σ uncertainty of ``b`` (rad/s).
    covariance : ndarray (12, 12)
        Covariance of ``[C row-major (9), b (3)]``.
    residual_rms_rad_s : ndarray (3,)
        RMS per reference axis of ``ω̂ - ω_ref`` after calibration (rad/s).
    residual_max_rad_s : ndarray (3,)
        Largest absolute calibrated residual per axis (rad/s).
    n_samples : int
    rate_levels : list of int
        Distinct rate levels per axis (excitation check).
    reflection_axis : int or None
        When ``det C < 0``: the axis whose sign convention differs (see
        :func:`handedness_split`), else None.
    """

    calibration: StaticCalibration
    sigma_C: np.ndarray
    sigma_b_rad_s: np.ndarray
    covariance: np.ndarray
    residual_rms_rad_s: np.ndarray
    residual_max_rad_s: np.ndarray
    n_samples: int
    rate_levels: list
    reflection_axis: int | None

    @property
    def is_reflection(self) -> bool:
        return self.reflection_axis is not None

    @property
    def warnings(self) -> list[str]:
        """Human-readable warnings (currently: the reflection report)."""
        out = []
        if self.is_reflection:
            out.append(
                f'det C = {self.calibration.det:.4f} < 0: the gyro axes and the reference axes '
                f'have opposite handedness (axis {"xyz"[self.reflection_axis]} is the likely '
                f'sign flip). Eq 2 still maps gyro rates into the reference frame, but a '
                f'mounting rotation extracted from this C must first separate the reflection '
                f'(lct_ff.core.calibration.handedness_split).')
        return out

    def summary_lines(self) -> list[str]:
        """The fit, residuals and uncertainties as printable lines (deg/s where rates)."""
        c, sc = self.calibration.C, self.sigma_C
        lines = [f'static calibration fit (Eq 2: omega_cal = C (omega_raw + b)), '
                 f'{self.n_samples} samples, rate levels per axis {self.rate_levels}',
                 'C (± 1 sigma):']
        for i in range(3):
            lines.append('  ' + '  '.join(f'{c[i, j]:+.6f} ± {sc[i, j]:.1e}' for j in range(3)))
        lines.append('b (deg/s, ± 1 sigma): ' + '  '.join(
            f'{self.calibration.b_rad_s[i] / DEG:+.5f} ± {self.sigma_b_rad_s[i] / DEG:.1e}'
            for i in range(3)))
        lines.append(f'det C = {self.calibration.det:+.5f}, cond C = '
                     f'{self.calibration.condition_number:.4f}')
        lines.append('residual RMS (deg/s) x, y, z: ' + ', '.join(
            f'{v / DEG:.5f}' for v in self.residual_rms_rad_s)
                     + '; max: ' + ', '.join(f'{v / DEG:.4f}' for v in self.residual_max_rad_s))
        lines += [f'WARNING: {w}' for w in self.warnings]
        return lines


def fit_static_calibration(omega_ref_rad_s, omega_meas_rad_s, *,
                           excitation: ExcitationConfig | None = ExcitationConfig()
                           ) -> StaticFitResult:
    """Least-squares fit of the twelve Eq 2 parameters (Section III.A.1).

    Parameters
    ----------
    omega_ref_rad_s : array_like, shape (N, 3)
        Reference body rates (rad/s) from the ADCS / hexapod / turntable, taken as exact.
    omega_meas_rad_s : array_like, shape (N, 3)
        Raw gyro readings (rad/s) at the same instants.
    excitation : ExcitationConfig or None
        Excitation requirements; ``None`` skips the level check (the conditioning check of the
        design matrix always runs).

    Returns
    -------
    StaticFitResult

    Raises
    ------
    LctFfError
        Mismatched shapes, too few samples, insufficient excitation (naming the axis), or a
        singular / badly conditioned result.
    """
    ref = as_vector3(omega_ref_rad_s, 'omega_ref_rad_s')
    meas = as_vector3(omega_meas_rad_s, 'omega_meas_rad_s')
    if ref.ndim != 2 or meas.shape != ref.shape:
        raise LctFfError(f'omega_ref_rad_s and omega_meas_rad_s must both have shape (N, 3), '
                         f'got {ref.shape} and {meas.shape}')
    n = ref.shape[0]
    if n < 20:
        raise LctFfError(f'need at least 20 samples to fit 12 parameters, got {n}')
    levels = check_excitation(ref, excitation) if excitation is not None else rate_levels(ref)
    # Eq 1 forward model per gyro axis: meas_i = A_i · ref + o_i  (noise is in meas)
    x = np.column_stack([ref, np.ones(n)])
    scale = np.linalg.norm(x, axis=0)
    scale[scale == 0.0] = 1.0
    xs = x / scale
    cond = np.linalg.cond(xs)
    if not np.isfinite(cond) or cond > (excitation or ExcitationConfig()).max_design_condition:
        raise LctFfError(f'the reference rates cannot separate the axes (condition number of '
                         f'the scaled design matrix {cond:.3g}); rotate about each axis '
                         f'separately')
    theta_s, *_ = np.linalg.lstsq(xs, meas, rcond=None)       # (4, 3): columns = gyro axes
    theta = theta_s / scale[:, None]
    a = theta[:3].T
    o = theta[3]
    resid = meas - x @ theta
    dof = n - 4
    s2 = np.einsum('ij,ij->j', resid, resid) / dof            # residual variance per gyro axis
    xtx_inv = np.linalg.inv(xs.T @ xs) / np.outer(scale, scale)
    calib = StaticCalibration.from_error_model(a, o)
    c = calib.C
    # covariance of vec_row(A) and o; gyro axes independent (noise independent per axis)
    cov_a = np.zeros((9, 9))
    var_o = np.zeros(3)
    cov_ao = np.zeros((9, 3))
    for i in range(3):
        ci = s2[i] * xtx_inv
        cov_a[3 * i:3 * i + 3, 3 * i:3 * i + 3] = ci[:3, :3]
        var_o[i] = ci[3, 3]
        cov_ao[3 * i:3 * i + 3, i] = ci[:3, 3]
    # dC = -C dA C  =>  vec_row(dC) = -(C ⊗ Cᵀ) vec_row(dA);  db = -do
    j_c = -np.kron(c, c.T)
    cov = np.zeros((12, 12))
    cov[:9, :9] = j_c @ cov_a @ j_c.T
    cov[9:, 9:] = np.diag(var_o)
    cov[:9, 9:] = -(j_c @ cov_ao)
    cov[9:, :9] = cov[:9, 9:].T
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    cal_resid = calib.apply(meas) - ref
    axis, _ = handedness_split(c)
    return StaticFitResult(
        calibration=calib, sigma_C=_readonly(sig[:9].reshape(3, 3)),
        sigma_b_rad_s=_readonly(sig[9:]), covariance=_readonly(cov),
        residual_rms_rad_s=_readonly(np.sqrt(np.mean(cal_resid ** 2, axis=0))),
        residual_max_rad_s=_readonly(np.max(np.abs(cal_resid), axis=0)),
        n_samples=n, rate_levels=list(levels), reflection_axis=axis)


def calibration_error(estimated: StaticCalibration, truth: StaticCalibration) -> tuple[float,
                                                                                     float]:
    """Recovery error ``(max |ΔC| (a.u.), max |Δb| (rad/s))`` between two calibrations."""
    return (float(np.max(np.abs(estimated.C - truth.C))),
            float(np.max(np.abs(estimated.b_rad_s - truth.b_rad_s))))
