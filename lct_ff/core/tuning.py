"""Rules that turn what a user has (gyro data sheet or Allan deviation, a recorded gyro stream)
into the estimators' motion-dependent settings, and the ``auto`` choice between estimators.

Why a module of its own: these are the *identification rules* (which numbers the filter gets,
and from which data), separate from the filter (:mod:`lct_ff.core.mekf`), the oscillator
model (:mod:`lct_ff.core.harmonic`) and the spectral tools (:mod:`lct_ff.core.spectral`).
Every function here takes measured data or a property of the gyro, never a description of
the motion: the simulation builds its estimators through these functions from the simulated
calibrated gyro stream, as a user builds them from a bag (``lct-ff calibrate estimator``).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math

import numpy as np

from lct_ff.core.quaternion import quat_conjugate, quat_multiply, quat_to_rotvec
from lct_ff.core.spectral import motion_statistics, significant_lines
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

__all__ = ['AUTO_CHOICES', 'DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3', 'DEFAULT_RATE_SIGMA_RAD_S',
           'FROM_FIXES_NOTE',
           'IDENTIFICATION_WINDOW_S', 'LINEAR_ACCEL_LIMIT_RAD_S2', 'SEARCH_BAND_HZ',
           'AutoSelector', 'EstimatorIdentification', 'angular_accel_psd_for',
           'motion_from_attitudes', 'auto_choice',
           'bias_walk_from_instability', 'harmonic_settings', 'identify_estimator',
           'paper_rule']

DEG = math.pi / 180.0

#: ``q_α`` (rad²/s³) before anything is identified: a conservative start, the rate may change
#: by 0.1 deg/s (the bench's whole rate range) within a second; too large only makes the rate
#: model follow the gyro more closely (towards the classic MEKF), too small would make it
#: over-confident. Replaced from the data (online window, or ``lct-ff calibrate estimator``)
DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3 = (0.1 * DEG) ** 2
#: the harmonic model's oscillator spread before anything is identified (rad/s)
DEFAULT_RATE_SIGMA_RAD_S = 0.05 * DEG
#: the gyro record (s) the harmonic model searches for lines (online, sliding)
IDENTIFICATION_WINDOW_S = 32.0
#: the band searched for lines (Hz): up to the ADCS rate (a line faster than the 1 Hz fixes
#: turns several times between two of them, and the random-walk rate with its identified
#: ``q_α`` follows it from the gyro better than an oscillator whose phase must be carried
#: over a whole interval); the low edge is raised to what the window resolves
#: (:func:`lct_ff.core.spectral.significant_lines`)
SEARCH_BAND_HZ = (0.05, 1.0)
#: the paper's rule (Section IV.C): linear extrapolation beats gyro propagation below about
#: 0.04 deg/s² of angular acceleration
LINEAR_ACCEL_LIMIT_RAD_S2 = 0.04 * DEG
#: the estimators ``auto`` chooses between
AUTO_CHOICES = ('linear', 'quaternion', 'mekf')


def harmonic_settings(band_hz, rate_rms_rad_s: float) -> dict:
    """:class:`~lct_ff.core.mekf_config.MekfConfig` fields of the harmonic rate model searching
    ``band_hz`` (Hz) with an initial oscillator spread ``rate_rms_rad_s``; the window is
    :data:`IDENTIFICATION_WINDOW_S`. Use as ``dataclasses.replace(config, **...)``."""
    lo, hi = (finite_float('band_hz', f, positive=True) for f in band_hz)
    return {'rate_states': True, 'rate_model': 'harmonic', 'harmonic_band_hz': (lo, hi),
            'harmonic_window_s': IDENTIFICATION_WINDOW_S,
            'harmonic_rate_sigma_rad_s': finite_float('rate_rms_rad_s', rate_rms_rad_s,
                                                      positive=True)}


def angular_accel_psd_for(accel_rms_rad_s2: float, jerk_rms_rad_s3: float) -> float:
    """``q_α`` (rad²/s³) of the rate model for a motion of known acceleration statistics.

    A random-walk rate ``ω̇ = η_α`` stands for an angular acceleration ``α(t)`` of variance
    ``σ_α²`` and correlation time ``τ_c``: over intervals longer than ``τ_c`` the rate change
    of both has the variance ``2 σ_α² τ_c Δt`` (the zero-frequency PSD of an exponentially
    correlated ``α``), so ``q_α = 2 σ_α² τ_c``. For a motion whose acceleration is dominated by
    one frequency ``f``, ``σ_jerk = 2π f σ_α``, and ``τ_c = σ_α / σ_jerk = 1 / (2π f)``:

        ``q_α = 2 σ_α³ / σ_jerk``

    Parameters
    ----------
    accel_rms_rad_s2 : float
        RMS angular acceleration per axis (rad/s²).
    jerk_rms_rad_s3 : float
        RMS angular jerk per axis (rad/s³), > 0.
    """
    a = finite_float('accel_rms_rad_s2', accel_rms_rad_s2)
    j = finite_float('jerk_rms_rad_s3', jerk_rms_rad_s3, positive=True)
    if a <= 0:
        raise LctFfError(f'accel_rms_rad_s2 must be > 0, got {a!r}')
    return 2.0 * a ** 3 / j


#: the identification's note when ``q_α`` and the jitter came from the ADCS fixes
FROM_FIXES_NOTE = 'identified from the ADCS attitudes (no motion above the gyro noise)'


def motion_from_attitudes(t_s, q, noise_rad: float,
                          jitter_s: float = 0.0) -> tuple[float, float]:
    """``(q_α, σ_w²)``: the rate model's ``q_α`` (rad²/s³) and the variance (rad² per axis) of
    an attitude jitter it does not follow, from a sequence of attitude fixes (the ADCS).

    With ``δ⁽ᵐ⁾_k = rotvec(q_{k+m} ⊗ q_k⁻¹)`` (the rotation over ``m`` fixes, body axes), the
    second difference ``Δ²_m θ_k = δ⁽ᵐ⁾_k − δ⁽ᵐ⁾_{k−m}`` at the spacing ``mT`` has the mean
    square (per axis, axes pooled)

        ``D_m = (2/3) q_α (mT)³ + 6 (σ_a² + σ_j² ω² + σ_w²)``

    for a random-walk rate (``ω̇ = η_α``, PSD ``q_α``) plus a white attitude jitter ``σ_w``
    (motion that is neither a walk the filter follows nor seen by the gyro: above the fixes'
    rate and below the gyro noise), and the fixes' own errors (knowledge noise ``σ_a``; an
    unknown age of 1-σ ``σ_j`` displaces a fix by ``σ_j ω``, ``ω = δ⁽¹⁾/T``). ``m = 1, 2``
    give the two unknowns: the walk grows as ``(mT)³``, the jitter not at all. A negative
    jitter term is none (``q_α`` from ``m = 1`` alone); a walk below what the fixes resolve
    (``D`` does not grow with the spacing) is taken at their resolution, the walk whose share
    of ``D_1`` is one standard error of ``D_1``. ``(0, 0)`` when the fixes show no motion above
    their own errors.

    Parameters
    ----------
    t_s : (K,) times of the fixes (s), increasing, ``K >= 8``.
    q : (K, 4) attitudes (scalar-last).
    noise_rad : 1-σ knowledge noise per axis of a fix (rad).
    jitter_s : 1-σ of the unknown part of a fix's age (s).
    """
    t = np.asarray(t_s, dtype=float)
    qq = np.asarray(q, dtype=float)
    sa = finite_float('noise_rad', noise_rad)
    sj = finite_float('jitter_s', jitter_s)
    if sa < 0 or sj < 0:
        raise LctFfError(f'noise_rad and jitter_s must be >= 0, got {sa!r}, {sj!r}')
    if t.ndim != 1 or t.size < 8 or qq.shape != (t.size, 4):
        raise LctFfError(f'need t_s (K >= 8,) and q (K, 4), got {t.shape} and {qq.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(qq))):
        raise LctFfError('the attitude fixes hold non-finite values')
    dt = np.diff(t)
    if not np.all(dt > 0):
        raise LctFfError(f'fix times must increase; step {int(np.argmin(dt))} is {dt.min()!r} s')
    T = float(np.mean(dt))
    d1 = quat_to_rotvec(quat_multiply(qq[1:], quat_conjugate(qq[:-1])))
    w2 = float(np.mean((d1 / dt[:, None]) ** 2))
    fix = 6.0 * (sa * sa + sj * sj * w2)
    D, c = [], []
    for m in (1, 2):
        d = quat_to_rotvec(quat_multiply(qq[m:], quat_conjugate(qq[:-m])))
        D.append(float(np.mean((d[m:] - d[:-m]) ** 2)))
        c.append((2.0 / 3.0) * (m * T) ** 3)
    e = [x - fix for x in D]
    if e[0] <= 0.0:
        return 0.0, 0.0
    qa = (e[1] - e[0]) / (c[1] - c[0])
    jit = (e[0] - c[0] * qa) / 6.0
    if jit <= 0.0:
        return e[0] / c[0], 0.0
    # a walk the fixes cannot resolve is taken at their resolution: the walk whose share of
    # D_1 is one standard error of D_1 (a mean of N squared, overlapping second differences
    # of white errors: D_1 √(35 / (9 N)))
    floor = D[0] * math.sqrt(35.0 / (9.0 * (t.size - 2))) / c[0]
    return max(qa, floor), jit


def bias_walk_from_instability(bias_instability_rad_s: float, tau_s: float) -> float:
    """Rate random walk ``σ_u`` (rad/s/√s) whose Allan line meets a bias-instability floor.

    The Allan deviation of a rate random walk is ``σ_u √(τ/3)``; this returns the ``σ_u`` that
    reaches ``bias_instability_rad_s`` at ``tau_s`` (the correlation time over which the bias
    is to be tracked), the usual way to turn a flicker floor into a Kalman-filter walk.
    """
    b = finite_float('bias_instability_rad_s', bias_instability_rad_s)
    t = finite_float('tau_s', tau_s, positive=True)
    if b < 0:
        raise LctFfError(f'bias_instability_rad_s must be >= 0, got {b!r}')
    return b * math.sqrt(3.0 / t)


@dataclass(frozen=True)
class EstimatorIdentification:
    """What :func:`identify_estimator` found in a gyro record.

    Attributes
    ----------
    angular_accel_psd_rad2_s3 : float
        ``q_α`` of the rate model (:func:`angular_accel_psd_for` of the measured RMS
        acceleration and jerk), or :data:`DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3` when the record
        shows no motion above the noise.
    rate_sigma_rad_s : float
        RMS rate of the motion per axis (the harmonic model's initial spread).
    accel_rms_rad_s2, jerk_rms_rad_s3, rate_rms_rad_s : float
        The measured statistics (noise removed).
    attitude_jitter_rad : float
        1-σ per axis of the attitude motion the rate model does not follow
        (:func:`motion_from_attitudes`; 0 unless the gyro shows no motion and ADCS attitudes
        were given).
    lines_hz : list
        Per axis, the significant lines of the last :data:`IDENTIFICATION_WINDOW_S` of the
        record (informational: the filter identifies its lines online).
    choice : str
        The paper's rule on the measured acceleration (:func:`paper_rule`).
    duration_s : float
    """

    angular_accel_psd_rad2_s3: float
    rate_sigma_rad_s: float
    accel_rms_rad_s2: float
    jerk_rms_rad_s3: float
    rate_rms_rad_s: float
    lines_hz: list
    choice: str
    duration_s: float
    note: str = 'identified'
    attitude_jitter_rad: float = 0.0

    def config_fields(self) -> dict:
        """The :class:`~lct_ff.core.mekf_config.MekfConfig` fields it sets."""
        a = self.accel_rms_rad_s2
        return {'angular_accel_psd_rad2_s3': self.angular_accel_psd_rad2_s3,
                'attitude_jitter_rad': self.attitude_jitter_rad,
                'initial_rate_sigma_rad_s': max(a, 1e-4) if math.isfinite(a) else 0.01,
                'harmonic_rate_sigma_rad_s': self.rate_sigma_rad_s}

    def parameters(self) -> dict:
        """The ``attitude_propagator`` parameters it sets (``lct-ff calibrate estimator``)."""
        return {'mekf_angular_accel_psd_rad2_s3': self.angular_accel_psd_rad2_s3,
                'mekf_attitude_jitter_rad': self.attitude_jitter_rad,
                'mekf_harmonic_rate_sigma_rad_s': self.rate_sigma_rad_s}


def paper_rule(accel_rms_rad_s2: float) -> str:
    """``linear`` below :data:`LINEAR_ACCEL_LIMIT_RAD_S2` of RMS angular acceleration, else
    ``mekf`` (the gyro-driven family)."""
    return 'linear' if accel_rms_rad_s2 < LINEAR_ACCEL_LIMIT_RAD_S2 else 'mekf'


def identify_estimator(t_s, omega_rad_s, *, min_duration_s: float = 2 * IDENTIFICATION_WINDOW_S,
                       strict: bool = True, attitudes=None) -> EstimatorIdentification:
    """Identify the motion-dependent estimator settings from a calibrated gyro record.

    ``t_s`` (M,) stamps (s, nearly uniform), ``omega_rad_s`` (M, 3) statically calibrated
    rates (rad/s). A record shorter than ``min_duration_s`` raises :class:`LctFfError` (too
    little data to say anything about the motion), or with ``strict=False`` gives the neutral
    defaults with a :attr:`EstimatorIdentification.note` saying so.
    """
    t = np.asarray(t_s, dtype=float)
    w = np.asarray(omega_rad_s, dtype=float)
    if t.ndim != 1 or w.shape != (t.size, 3) or t.size < 64:
        raise LctFfError(f'need t_s (M >= 64,) and omega_rad_s (M, 3), got {t.shape} and '
                         f'{w.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
        raise LctFfError('the gyro record holds non-finite values')
    span = float(t[-1] - t[0])
    if span < min_duration_s:
        if strict:
            raise LctFfError(f'the gyro record spans {span:.1f} s; identification needs at '
                             f'least {min_duration_s:g} s')
        # too little data: the neutral start, said in the result
        return EstimatorIdentification(
            angular_accel_psd_rad2_s3=DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3,
            rate_sigma_rad_s=DEFAULT_RATE_SIGMA_RAD_S, accel_rms_rad_s2=math.nan,
            jerk_rms_rad_s3=math.nan, rate_rms_rad_s=math.nan, lines_hz=[[], [], []],
            choice='mekf', duration_s=span,
            note=f'too little data ({span:.1f} of {min_duration_s:g} s): neutral settings')
    dt = span / (t.size - 1)
    st = motion_statistics(w, dt)
    note = 'identified'
    if st.accel_rms_rad_s2 > 0 and st.jerk_rms_rad_s3 > 0:
        qa = angular_accel_psd_for(st.accel_rms_rad_s2, st.jerk_rms_rad_s3)
    else:
        qa = DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3
    jitter = 0.0
    if attitudes is not None and not st.accel_rms_rad_s2 > 0:
        # the gyro sees no motion above its noise: what the ADCS attitudes show of it
        qa_fix, jit = motion_from_attitudes(*attitudes)
        if qa_fix > 0:
            qa, jitter = qa_fix, jit
            note = FROM_FIXES_NOTE
    n = int(round(IDENTIFICATION_WINDOW_S / dt))
    ls = significant_lines(w[-n:], dt, SEARCH_BAND_HZ)
    lines = [[float(f) for f in row if np.isfinite(f)] for row in ls.frequencies_hz]
    return EstimatorIdentification(
        angular_accel_psd_rad2_s3=float(qa),
        rate_sigma_rad_s=float(max(st.rate_rms_rad_s, 1e-3 * DEG)),
        accel_rms_rad_s2=st.accel_rms_rad_s2, jerk_rms_rad_s3=st.jerk_rms_rad_s3,
        rate_rms_rad_s=st.rate_rms_rad_s, lines_hz=lines, choice=paper_rule(st.accel_rms_rad_s2),
        duration_s=span, note=note, attitude_jitter_rad=math.sqrt(jitter))


def auto_choice(innovation_sq: dict, window: int = 10, prior: str = 'mekf') -> np.ndarray:
    """The ``auto`` estimator's choice after each ADCS update (batch form of
    :class:`AutoSelector`).

    ``innovation_sq`` maps each candidate to its squared attitude innovation (rad²) at every
    ADCS update ``k`` (its prediction just before the update against the ADCS attitude, NaN
    where it had none). After update ``k`` the choice is the candidate of the smallest mean
    over the last ``window`` finite values (ties: the order of the mapping); ``prior`` until
    every candidate has ``window // 2`` values. Returns the index into the mapping per update.
    """
    names = list(innovation_sq)
    x = np.array([np.asarray(innovation_sq[n], dtype=float) for n in names])
    sel = AutoSelector(names, window=window, prior=prior)
    out = np.empty(x.shape[1], dtype=int)
    for k in range(x.shape[1]):
        out[k] = names.index(sel.add(x[:, k]))
    return out


class AutoSelector:
    """Per-update form of :func:`auto_choice`: :meth:`add` the candidates' squared
    innovations of one ADCS update, get the candidate to use until the next one."""

    def __init__(self, names, window: int = 10, prior: str = 'mekf'):
        self.names = list(names)
        if prior not in self.names:
            raise LctFfError(f'prior {prior!r} is not one of the candidates {self.names}')
        if int(window) < 2:
            raise LctFfError(f'window must be >= 2 updates, got {window!r}')
        self.window = int(window)
        self._hist = [deque(maxlen=self.window) for _ in self.names]
        self.choice = prior
        self.switches = 0

    def add(self, innovation_sq) -> str:
        for h, v in zip(self._hist, innovation_sq):
            if np.isfinite(v):
                h.append(float(v))
        if all(len(h) >= self.window // 2 for h in self._hist):
            means = [sum(h) / len(h) for h in self._hist]
            new = self.names[int(np.argmin(means))]
            if new != self.choice:
                self.switches += 1
            self.choice = new
        return self.choice
