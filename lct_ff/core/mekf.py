"""Multiplicative extended Kalman filter (MEKF) with gyro-bias states.

Beyond the paper: instead of restarting from every ADCS quaternion (Section III.B) and learning
the bias from a gated rate difference (Eq 3), the MEKF of Lefferts, Markley and Shuster (1982;
Markley & Crassidis, ref. [22], Sec. 6.2) fuses the 1 Hz ADCS attitude with the gyro and keeps
a covariance, so the output says how far it can be trusted.

Model (conventions of :mod:`lct_ff.core.quaternion`: scalar-last, Markley's product)
-------------------------------------------------------------------------------------
- Gyro: ``ω̃ = (I + diag(s)) ω + β + η_v``, ``β̇ = η_u`` (``η_v`` white with PSD ``σ_v²``, the
  angle random walk; ``η_u`` white with PSD ``σ_u²``, the rate random walk that stands for
  the bias instability and the temperature drift). The bias ``β`` is *measured minus true*,
  so the corrected rate is ``ω̂ = (ω̃ − β̂) ⊘ (1 + ŝ)``; note the opposite sign of
  :attr:`lct_ff.core.online_bias.OnlineBiasEstimator.bias_rad_s`, which is *added*.
  The scale-factor states ``s`` are optional (:attr:`MekfConfig.estimate_scale`).
- Kinematics (Eq 6): ``q(t+Δt) = exp(ω̄ Δt) ⊗ q(t)`` with ``ω̄`` the mean of the corrected
  rates of the two samples that bound the step (trapezoid: at a sample the filter already has
  that sample, so this is causal, and it halves the lag of Eq 6's forward Euler).
- Error state ``x = [δθ, δβ, (δs)]`` with ``q_true = exp(δθ) ⊗ q̂`` (body-frame error);
  ``δθ̇ = −[ω̂×] δθ − δβ − diag(ω̂) δs − η_v``. Per step ``P ← Φ P Φᵀ + Q`` with
  ``Φ_θθ = Λ(exp(ω̄ Δt))`` (Eq 8), ``Φ_θβ = −Δt I``, ``Φ_θs = −Δt diag(ω̄)`` and the
  discrete noise of Farrenkopf's model: ``Q_θθ = (σ_v² Δt + σ_u² Δt³/3) I``,
  ``Q_θβ = −σ_u² Δt²/2 I``, ``Q_ββ = σ_u² Δt I``, ``Q_ss = σ_s² Δt I``.
- ADCS update: ``z = rotvec(q_adcs ⊗ q̂⁻¹)`` (the Eq 20 error rotation), ``H = [I 0]``,
  ``R = σ_a² I + σ_j² ω̂ ω̂ᵀ`` (knowledge noise plus the attitude change during the unknown
  part ``σ_j`` of the latency), Joseph-form covariance update, then the reset
  ``q̂ ← exp(δθ̂) ⊗ q̂``, ``β̂ += δβ̂``. An innovation whose NIS ``zᵀ S⁻¹ z`` exceeds
  :attr:`MekfConfig.innovation_gate` is rejected and counted.
- Latency: an ADCS quaternion stamped ``t`` is the attitude at ``t − adcs_latency_s``. The
  filter keeps its states of the last ``history_s``; an update is applied at its validity time
  (an out-of-sequence measurement: the gyro rate is interpolated there) and the gyro samples
  after it are propagated again to "now". The result depends only on the time stamps and on
  which samples had arrived when the update came.

Rate model (``MekfConfig.rate_states``; beyond the paper and the classic MEKF)
-----------------------------------------------------------------------------
The classic MEKF integrates the measured rate, so the white rate noise integrated since the
last ADCS fix (the ARW) is an error it cannot remove. The rate model adds the body rate to the
state, with a motion model, and makes the gyro a *measurement*:

- states ``x = [δθ, δω, δβ]``; ``ω̇ = η_α`` (white angular acceleration, PSD ``q_α``),
  ``β̇ = η_u``; kinematics ``q(t+Δt) = exp(ω̂ Δt) ⊗ q(t)`` (Eq 6 with the rate state);
  ``Φ_θθ = Λ(exp(ω̂ Δt))``, ``Φ_θω = Δt I``; ``Q_θθ = q_α Δt³/3``, ``Q_θω = q_α Δt²/2``,
  ``Q_ωω = q_α Δt``, ``Q_ββ = σ_u² Δt`` (per axis);
- every gyro sample: ``z = ω̃ − (ω̂ + β̂)``, ``H = [0 I I]``, ``R = σ_v²/T I`` (``T`` the
  sample interval: the variance of one sample of a white noise of PSD ``σ_v²``);
- the ADCS update, its latency and the re-propagation are those of the classic filter
  (``H = [I 0 0]``, ``R = σ_a² I + σ_j² ω̂ω̂ᵀ`` with the rate state).

With a small ``q_α`` the rate is smoothed over many samples and tied to the ADCS attitude
history; with a large one the filter follows the gyro and tends to the classic MEKF.
:func:`angular_accel_psd_for` sets ``q_α`` from the motion's acceleration statistics.

Harmonic rate model (``MekfConfig.rate_model = 'harmonic'``; method ``mekf_harmonic``)
-------------------------------------------------------------------------------------
The rate states become up to two damped rotating oscillators per axis
(:mod:`lct_ff.core.harmonic`: 12 oscillator states, error state ``[δθ, δh, δβ]``) on the
lines the filter finds in its own sliding window of gyro samples:

- at every ADCS update (only samples already received: causal, per-sample = batch) the last
  ``harmonic_window_s`` are searched for *significant* lines inside ``harmonic_band_hz``
  (:func:`lct_ff.core.spectral.significant_lines`); an axis with two lines runs two
  oscillators, with one a line beside a random walk, with none the rate-state model's walk
  (so without a line this filter is the rate-state filter); a line already followed is kept
  while its peak stays above :data:`KEEP_LINE_FRACTION` of the threshold; with
  ``identify_online`` the walk's ``q_α`` and the oscillators' spread come from the same
  window (:func:`lct_ff.core.spectral.motion_statistics`), and when it shows no motion above
  the gyro noise ``q_α`` and the attitude jitter from the window's ADCS fixes
  (:func:`lct_ff.core.tuning.motion_from_attitudes`; also for the rate-state model);
- until the window is full, the walk with the configured ``q_α`` (:attr:`Mekf.identification`
  says so);
- a consistency monitor: while a line is followed, the last ``consistency_window`` ADCS NIS
  values are summed and tested against their χ² quantile; beyond it every axis falls back to
  the walk for a window (:attr:`Mekf.fallbacks`);
- kinematics ``q ← exp(ω̄ Δt) ⊗ q`` with ``ω̄`` the mean rate before and after the
  oscillators' step (trapezoid), ``Φ_θh = Δt (C + C Φ_hh)/2``; gyro and ADCS updates,
  latency and re-propagation as for the rate model.

Every model: after ``recover_after_rejections`` updates in a row refused by the innovation
gate the next one is taken with the attitude covariance widened by its innovation
(:attr:`Mekf.recoveries`), so a filter that lost the attitude comes back. A filter lost again
before ``recover_after_rejections`` updates were accepted after such a recovery has a wrong
rate, not only a wrong attitude (a bias estimate pulled off by a bad first update keeps
turning the attitude away from every later one): its recovery also re-opens the bias
covariance to ``initial_bias_sigma_rad_s`` with its correlations cut
(:attr:`Mekf.bias_reopenings`), so the following updates learn the bias again.

The MEKF is split by job: this module is the filter (its states, propagation, updates, latency
and re-propagation) and :func:`covariance_in_reference_axes`, the frame of its output
covariance; its settings are :class:`lct_ff.core.mekf_config.MekfConfig`; the batch run over a
whole record and the consistency metric are :mod:`lct_ff.core.mekf_batch`; the oscillator
model is :mod:`lct_ff.core.harmonic`, the line search and motion statistics
:mod:`lct_ff.core.spectral`, the rules that turn data into settings :mod:`lct_ff.core.tuning`.

:class:`Mekf` is the per-sample form (nodes); :func:`lct_ff.core.mekf_batch.mekf_batch` runs
whole records through the same object (offline runs) and agrees with it exactly (tested).

Why this file is longer than 250 lines: :class:`Mekf` is one stateful object whose parts share
the history, the pending updates and the counters: the three rate models' steps
(``_step``, ``_step_rate``, ``_step_harmonic``), the ADCS update with its gate and recovery
(``_apply``), the out-of-sequence application and re-propagation (``_apply_at``,
``_replay``), the online identification (``_retune``) and the read-out properties. Split into
several modules they would reach into each other's private state; the model equations they
implement are stated once, above, and cited at the lines that implement them.
"""
from __future__ import annotations

from collections import deque
import math

import numpy as np

from lct_ff.core import harmonic as _hm
from lct_ff.core.mekf_config import DEG, MekfConfig
from lct_ff.core.quaternion import as_quaternion, as_vector3
from lct_ff.core.spectral import motion_statistics, significant_lines
from lct_ff.core.tuning import FROM_FIXES_NOTE, angular_accel_psd_for, motion_from_attitudes
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

__all__ = ['KEEP_LINE_FRACTION', 'MIN_FIXES', 'Mekf', 'covariance_in_reference_axes']

#: a line the harmonic model follows is kept while its peak ratio stays above this fraction
#: of the detection threshold (hysteresis of :meth:`Mekf._retune`)
KEEP_LINE_FRACTION = 0.5

#: fewest ADCS fixes in the window from which the online identification takes ``q_α`` and the
#: attitude jitter when the gyro shows no motion (what :func:`motion_from_attitudes` needs)
MIN_FIXES = 8


# --------------------------------------------------------------------------------------------
# scalar helpers: the per-sample path is dominated by call overhead, so the 4-vectors and
# 3x3 rotations are computed on Python floats (same arithmetic in both forms). They are the
# hot-path twins of lct_ff.core.quaternion's quat_from_rotvec, quat_multiply, quat_normalize,
# attitude_matrix and quat_to_rotvec, which check and broadcast (..., 4) arrays and cost
# several times more per call on one sample. Same conventions (Markley's product, Eq 8), not
# the same floating-point operations (e.g. the cosine's series near zero here), so swapping
# them would change the filter's output in the last bits
# --------------------------------------------------------------------------------------------
def _exp_rotvec(p1, p2, p3):
    a2 = p1 * p1 + p2 * p2 + p3 * p3
    a = math.sqrt(a2)
    if a < 1e-6:
        k, c = 0.5 - a2 / 48.0, 1.0 - a2 / 8.0
    else:
        k, c = math.sin(0.5 * a) / a, math.cos(0.5 * a)
    return p1 * k, p2 * k, p3 * k, c


def _qmul(p, x):
    """Markley's ``p ⊗ x`` (Eq 27a/28) on 4-tuples."""
    p1, p2, p3, p4 = p
    x1, x2, x3, x4 = x
    return (p4 * x1 + p3 * x2 - p2 * x3 + p1 * x4,
            -p3 * x1 + p4 * x2 + p1 * x3 + p2 * x4,
            p2 * x1 - p1 * x2 + p4 * x3 + p3 * x4,
            -p1 * x1 - p2 * x2 - p3 * x3 + p4 * x4)


def _unit4(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q[0] / n, q[1] / n, q[2] / n, q[3] / n


def _attitude_matrix(q) -> np.ndarray:
    q1, q2, q3, q4 = q          # Eq 8
    s1, s2, s3, s4 = q1 * q1, q2 * q2, q3 * q3, q4 * q4
    return np.array([
        [s1 - s2 - s3 + s4, 2 * (q1 * q2 + q3 * q4), 2 * (q1 * q3 - q2 * q4)],
        [2 * (q2 * q1 - q3 * q4), -s1 + s2 - s3 + s4, 2 * (q2 * q3 + q1 * q4)],
        [2 * (q3 * q1 + q2 * q4), 2 * (q3 * q2 - q1 * q4), -s1 - s2 + s3 + s4]])


def _inv3_sym(S: np.ndarray, add: float = 0.0) -> np.ndarray:
    """Inverse of ``S + add I`` for a symmetric positive-definite 3x3 ``S`` (adjugate;
    ``np.linalg.inv`` costs more than the rest of a gyro update at this size)."""
    (a, b, c), (_, d, e), (_, _, f) = S.tolist()
    a, d, f = a + add, d + add, f + add
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * A + b * B + c * C
    if not det > 0.0:
        raise np.linalg.LinAlgError('innovation covariance not positive definite')
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    r = 1.0 / det
    return np.array(((A * r, B * r, C * r), (B * r, D * r, E * r), (C * r, E * r, F * r)))


def _rotvec(q):
    """Rotation vector of the 4-tuple ``q`` (sign-aligned, angle in [0, π])."""
    q1, q2, q3, q4 = q
    if q4 < 0:
        q1, q2, q3, q4 = -q1, -q2, -q3, -q4
    s = math.sqrt(q1 * q1 + q2 * q2 + q3 * q3)
    k = 2.0 / q4 if s < 1e-12 else 2.0 * math.atan2(s, q4) / s
    return np.array([q1 * k, q2 * k, q3 * k])


class _State:
    """Filter state at one instant (mean and covariance); ``w`` is the rate estimate of the
    rate model (None without rate states), ``h`` the harmonic model's 12 oscillator states."""

    __slots__ = ('q', 'b', 's', 'P', 'w', 'h')

    def __init__(self, q, b, s, P, w=None, h=None):
        self.q, self.b, self.s, self.P, self.w, self.h = q, b, s, P, w, h

    def copy(self) -> _State:
        return _State(self.q, self.b.copy(), None if self.s is None else self.s.copy(),
                      self.P.copy(), self.w, None if self.h is None else self.h.copy())


class _Node:
    """A point of the history: a gyro sample (or an update instant) and the state after it.

    ``rg`` is the variance (rad²/s²) of the sample's white noise per axis, used by the rate
    model's gyro update; None for an update instant between samples (no gyro measurement).
    """

    __slots__ = ('t', 'w', 'meas', 'state', 'rg')

    def __init__(self, t, w, meas=None, state=None, rg=None):
        self.t, self.w, self.meas, self.state, self.rg = t, w, meas, state, rg


class Mekf:
    """Per-sample MEKF (see the module docstring).

    Call :meth:`propagate` with every raw-but-statically-calibrated gyro sample and
    :meth:`update` with every ADCS quaternion, each with its stamp (s). Before the first
    update :meth:`propagate` returns None (the samples are kept for the first update).

    Counters: ``updates``, ``rejected_updates`` (innovation gate), ``stale_updates`` (older
    than the history, or not newer than the previous stamp), ``stale_samples`` (older than
    the newest sample), ``replayed_samples``, ``gaps``, ``not_positive_definite`` (the
    covariance failed its Cholesky check after an update; it is then symmetrised and its
    eigenvalues floored, and :attr:`covariance_ok` stays False until the next good update).
    """

    def __init__(self, config: MekfConfig = MekfConfig()):
        if not isinstance(config, MekfConfig):
            raise LctFfError(f'config must be a MekfConfig, got {type(config).__name__}')
        self.config = config
        c = config
        self._n = c.n_states
        self._qv, self._qu, self._qs = (c.arw_rad_per_sqrt_s ** 2, c.bias_rw_rad_per_s_sqrt_s ** 2,
                                        c.scale_rw_per_sqrt_s ** 2)
        # an ADCS attitude differs from the attitude the model follows by its knowledge noise
        # and by the motion the model does not follow (attitude_jitter_rad): self._ra, self._jit
        self._set_jitter(c.attitude_jitter_rad ** 2)
        self._rj = c.adcs_latency_jitter_s ** 2
        self._rate = c.rate_states
        self._qa = c.angular_accel_psd_rad2_s3
        self._bs = c.bias_slice
        self._harm = c.harmonic
        # online identification from a sliding window of gyro samples: the harmonic model's
        # lines and spreads, and (identify_online) the rate model's q_α
        self._ident = self._harm or (self._rate and c.identify_online)
        self.retunes = 0
        self.identification = 'insufficient data (0 s)' if self._ident else 'off'
        if self._ident:
            self._gt: deque = deque()          # the gyro record the settings come from
            self._gw: deque = deque()
            self._g_first = None
            # the ADCS fixes (validity time, unit attitude) of the same window: the q_α and
            # jitter when the gyro shows no motion above its noise (motion_from_attitudes)
            self._ft: deque = deque()
            self._fq: deque = deque()
        if self._harm:
            # no line before the window is full: the walk fallback (the rate-state model)
            self._freqs = np.zeros((3, 2))
            self._modes = [[_hm.WALK, _hm.OFF] for _ in range(3)]
            self._sigma_h = c.harmonic_rate_sigma_rad_s
            self._harm_dirty = True
            self._C = _hm.rate_pick()
            self._nis_win: deque = deque(maxlen=c.consistency_window)
            # lazy: scipy is slow to import; only __init__() needs it
            from scipy.stats import chi2
            self._nis_limit = float(chi2.ppf(1.0 - c.consistency_false_alarm,
                                             3 * c.consistency_window))
            self._cool_until = -math.inf
            self.fallbacks = 0
        self._rejected_row = 0
        self._accepted_since_recovery = None   # None: no recovery yet
        self.bias_reopenings = 0
        self._bias_seed = None           # seed_bias: (β̂, P_ββ, t) for the first update
        self.recoveries = 0
        self._rg_last = None            # the last regular sample's noise variance
        self._last_sample_t = None
        self._I3 = np.eye(3)
        self._eye = np.eye(self._n)
        self._F = np.eye(self._n)      # Φ, rewritten in place each step (matmul copies it)
        self._dt = None
        self._Q = None
        self._hist: deque[_Node] = deque()
        self._pending: deque = deque()   # updates valid after the newest sample: (t_m, q)
        self._last_stamp = None
        self.covariance_ok = True
        self.last_nis = None
        self.updates = self.rejected_updates = self.stale_updates = 0
        self.stale_samples = self.replayed_samples = self.gaps = 0
        self.not_positive_definite = 0

    # ------------------------------------------------------------------ properties
    @property
    def ready(self) -> bool:
        return bool(self._hist) and self._hist[-1].state is not None

    def _now(self) -> _State | None:
        return self._hist[-1].state if self.ready else None

    @property
    def time_s(self) -> float | None:
        return self._hist[-1].t if self._hist else None

    @property
    def attitude(self) -> np.ndarray | None:
        """Current estimate ``q̂`` (scalar-last), None before the first update."""
        st = self._now()
        return None if st is None else np.array(st.q)

    def attitudes_at(self, times_s) -> list[np.ndarray | None]:
        """The estimate ``q̂`` (scalar-last) at each gyro-sample time of ``times_s`` (s).

        A re-propagation after an update keeps the state of every sample still in the
        history, so a caller can publish each of them (e.g. the samples received before the
        first update reached it). None for a time that is not a sample of the history, or
        that has no state yet (before the first update's validity instant). The times are
        compared exactly: pass the same floats given to :meth:`propagate`.
        """
        at = {n.t: n.state.q for n in self._hist if n.state is not None}
        out = []
        for t in times_s:
            q = at.get(float(t))
            out.append(None if q is None else np.array(q))
        return out

    @property
    def bias_rad_s(self) -> np.ndarray | None:
        """Current bias estimate ``β̂`` (measured minus true, rad/s)."""
        st = self._now()
        return None if st is None else st.b.copy()

    def bias_state(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(β̂, P_ββ, t)``: the newest bias estimate (rad/s), its 3x3 covariance
        ((rad/s)²) and the time (s) of the state they belong to; None before the first
        update. What :meth:`seed_bias` of a new filter takes across a re-initialisation."""
        st = self._now()
        if st is None:
            return None
        bs = self._bs
        return st.b.copy(), st.P[bs, bs].copy(), float(self._hist[-1].t)

    def seed_bias(self, bias_rad_s, cov_rad2_s2, t_s: float) -> None:
        """Start this (not yet initialised) filter from a known bias instead of
        ``initial_bias_rad_s`` / ``initial_bias_sigma_rad_s``: a re-initialisation on a new
        time base (a clock step of an input) changes the attitude's time line, not the
        gyro's bias. At the first update (time ``t_m``) the bias block of ``P₀`` is
        ``cov_rad2_s2 + σ_u² (t_m − t_s) I`` (the bias random walk of the process model over
        the time no sample was propagated; ``t_s`` on this filter's time base) and its
        cross-covariances are zero: the new attitude comes from the ADCS, independent of the
        old attitude error the bias was correlated with. Raises :class:`LctFfError` on a
        filter already initialised or a non-finite / not symmetric positive semi-definite
        covariance."""
        if self.ready:
            raise LctFfError('seed_bias: the filter is already initialised')
        b = np.asarray(bias_rad_s, dtype=float).reshape(-1)
        P = np.asarray(cov_rad2_s2, dtype=float)
        t = finite_float('t_s', t_s)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise LctFfError(f'seed_bias: bias_rad_s must be 3 finite values, got {b!r}')
        if P.shape != (3, 3) or not np.all(np.isfinite(P)) or not np.allclose(P, P.T) \
                or np.linalg.eigvalsh(0.5 * (P + P.T)).min() < 0.0:
            raise LctFfError('seed_bias: cov_rad2_s2 must be a finite symmetric positive '
                             f'semi-definite 3x3 matrix, got {P!r}')
        self._bias_seed = (b.copy(), 0.5 * (P + P.T), t)

    @property
    def rate_rad_s(self) -> np.ndarray | None:
        """The rate model's angular-rate estimate (body, rad/s); without rate states the last
        bias-corrected gyro rate. None before the first update."""
        st = self._now()
        if st is None:
            return None
        return np.array(st.w if st.w is not None else self._corrected(st, self._hist[-1].w))

    @property
    def scale(self) -> np.ndarray | None:
        st = self._now()
        return None if st is None or st.s is None else st.s.copy()

    @property
    def covariance(self) -> np.ndarray | None:
        """Full error-state covariance (rad², (rad/s)², …), None before the first update."""
        st = self._now()
        return None if st is None else st.P.copy()

    @property
    def attitude_covariance_rad2(self) -> np.ndarray | None:
        """Covariance of ``δθ`` about the body axes (rad²), 3x3: the filter's, plus the
        variance of the motion it does not follow (:attr:`MekfConfig.attitude_jitter_rad`)."""
        st = self._now()
        return None if st is None else self._attitude_cov(st.P)

    def _attitude_cov(self, P: np.ndarray) -> np.ndarray:
        """The published attitude covariance (rad², a new 3x3) of the state covariance ``P``:
        its attitude block plus the jitter variance."""
        return P[:3, :3] + self._jit * self._I3 if self._jit else P[:3, :3].copy()

    # ------------------------------------------------------------------ arithmetic
    def _corrected(self, st: _State, w) -> tuple:
        if st.s is None:
            return (w[0] - st.b[0], w[1] - st.b[1], w[2] - st.b[2])
        return ((w[0] - st.b[0]) / (1.0 + st.s[0]), (w[1] - st.b[1]) / (1.0 + st.s[1]),
                (w[2] - st.b[2]) / (1.0 + st.s[2]))

    def _set_dt(self, dt: float) -> None:
        """Φ's constant blocks and the discrete process noise ``Q`` for a step ``dt``."""
        n = self._n
        Q = np.zeros((n, n))
        if self._rate:
            # rate model: ω̇ = η_α (PSD q_α), β̇ = η_u; δθ̇ ≈ δω over the step
            qa = self._qa
            for i in range(3):
                Q[i, i] = qa * dt ** 3 / 3.0
                Q[i, i + 3] = Q[i + 3, i] = 0.5 * qa * dt * dt
                Q[i + 3, i + 3] = qa * dt
                Q[i + 6, i + 6] = self._qu * dt
            self._Q = Q
            self._dt = dt
            return
        qa = self._qv * dt + self._qu * dt ** 3 / 3.0                  # Farrenkopf
        qab = -0.5 * self._qu * dt * dt
        for i in range(3):
            Q[i, i] = qa
            Q[i, i + 3] = Q[i + 3, i] = qab
            Q[i + 3, i + 3] = self._qu * dt
            if n == 9:
                Q[i + 6, i + 6] = self._qs * dt
        self._Q = Q
        self._dt = dt

    def _set_harmonic(self, dt: float) -> None:
        """The harmonic model's ``Φ`` blocks and ``Q`` for a step ``dt`` at the current
        frequencies and modes (:mod:`lct_ff.core.harmonic`)."""
        c = self.config
        Fh = _hm.transition(self._freqs, self._modes, dt, c.harmonic_coherence_s)
        C = self._C
        F = np.eye(18)
        F[3:15, 3:15] = Fh
        F[:3, 3:15] = 0.5 * dt * (C + C @ Fh)        # δθ += Δt (δω_k + δω_k+1) / 2
        Q = np.zeros((18, 18))
        Q[range(3, 15), range(3, 15)] = _hm.process_noise(
            self._modes, dt, c.harmonic_coherence_s, self._sigma_h, self._qa)
        for i in range(15, 18):
            Q[i, i] = self._qu * dt
        for a in range(3):
            for j in range(2):
                if self._modes[a][j] == _hm.WALK:  # the rate model's attitude terms
                    i = 3 + 4 * a + 2 * j
                    Q[a, a] = self._qa * dt ** 3 / 3.0
                    Q[a, i] = Q[i, a] = 0.5 * self._qa * dt * dt
        self._F, self._Fh, self._Q, self._dt = F, Fh, Q, dt
        self._harm_dirty = False

    def _step_harmonic(self, st: _State, w1, dt: float, count: bool, rg) -> _State:
        """The harmonic model's step: the oscillators rotate, the attitude follows the mean
        rate (trapezoid), then the gyro update ``z = ω̃ − (ω̂ + β̂)``, ``R = rg I``."""
        P, q, h = st.P, st.q, st.h
        if dt > 0.0:
            if count and dt > self.config.gap_s:
                self.gaps += 1
            if self._harm_dirty or self._dt is None or abs(dt - self._dt) > 1e-9 * dt:
                self._set_harmonic(dt)
            h1 = self._Fh @ h
            m0, m1 = _hm.harmonic_rate(h), _hm.harmonic_rate(h1)
            e = _exp_rotvec(0.5 * (m0[0] + m1[0]) * dt, 0.5 * (m0[1] + m1[1]) * dt,
                            0.5 * (m0[2] + m1[2]) * dt)
            q = _unit4(_qmul(e, q))                                   # Eq 6 with ω̄
            F = self._F
            F[:3, :3] = _attitude_matrix(e)
            P = F @ P @ F.T
            P += self._Q
            h = h1
        elif rg is None:
            return st.copy()
        b = st.b
        if rg is not None:
            ph = P[:, (3, 7, 11)] + P[:, (5, 9, 13)] + P[:, 15:18]    # P Hᵀ
            K = ph @ _inv3_sym(ph[(3, 7, 11), :] + ph[(5, 9, 13), :] + ph[15:18], rg)
            m = _hm.harmonic_rate(h)
            b0, b1, b2 = b.tolist()
            dxa = K @ np.array((w1[0] - m[0] - b0, w1[1] - m[1] - b1, w1[2] - m[2] - b2))
            P = P - K @ ph.T
            P += P.T
            P *= 0.5
            q = _unit4(_qmul(_exp_rotvec(float(dxa[0]), float(dxa[1]), float(dxa[2])), q))
            h = h + dxa[3:15]
            b = b + dxa[15:18]
        return _State(q, b, None, P, _hm.harmonic_rate(h), h)

    def _retune(self):
        """Identify the motion-dependent settings from the last ``harmonic_window_s`` of gyro
        samples (at every ADCS update; only samples already received, so causal).

        - too little data (the window not yet full): the walk fallback, said in
          :attr:`identification`;
        - ``identify_online``: ``q_α`` and the oscillators' spread from the window's motion
          statistics (:func:`lct_ff.core.spectral.motion_statistics`); when the gyro shows no
          motion above its noise and the window holds at least :data:`MIN_FIXES` ADCS fixes,
          ``q_α`` and the attitude jitter from the fixes
          (:func:`lct_ff.core.tuning.motion_from_attitudes`, the offline rule of
          :func:`lct_ff.core.tuning.identify_estimator`); the jitter is the configured
          :attr:`MekfConfig.attitude_jitter_rad` whenever the fixes do not set it;
        - harmonic model: the consistency monitor first (the last ``consistency_window``
          ADCS NIS summed beyond their χ² quantile while lines are on: the lines stop
          explaining the data, every axis falls back to the walk for a window), then the
          significant lines of the window (:func:`significant_lines`): two, one or none per
          axis (none: the walk); each oscillator keeps the nearer new line.

        Returns the mode change ``(T, add)`` of :func:`lct_ff.core.harmonic.mode_change` to
        apply to the state at the update, or None.
        """
        c = self.config
        gt = self._gt
        self.retunes += 1
        span = (gt[-1] - self._g_first) if gt else 0.0
        old = [list(m) for m in self._modes] if self._harm else None
        if self._harm and (len(self._nis_win) == self._nis_win.maxlen
                           and sum(self._nis_win) > self._nis_limit
                           and any(_hm.LINE in m for m in self._modes)):
            self.fallbacks += 1
            self._cool_until = gt[-1] + c.harmonic_window_s
            self._nis_win.clear()
        if len(gt) < 64 or span < c.harmonic_window_s:
            self.identification = (f'insufficient data ({span:.1f} of '
                                   f'{c.harmonic_window_s:g} s): rate-state model')
            new = [[_hm.WALK, _hm.OFF] for _ in range(3)] if self._harm else None
        else:
            dt = (gt[-1] - gt[0]) / (len(gt) - 1)
            w = np.array(self._gw)
            note = 'identified'
            if c.identify_online:
                st = motion_statistics(w, dt)
                jit = c.attitude_jitter_rad ** 2
                if st.accel_rms_rad_s2 > 0 and st.jerk_rms_rad_s3 > 0:
                    self._qa = angular_accel_psd_for(st.accel_rms_rad_s2, st.jerk_rms_rad_s3)
                    self._sigma_h = max(st.rate_rms_rad_s, 1e-3 * DEG)
                    self._dt = None                  # Q again at the next step
                    self._harm_dirty = True
                elif not st.accel_rms_rad_s2 > 0:
                    note, fix_jit = self._from_fixes(gt[0])
                    if fix_jit is not None:
                        jit = fix_jit
                self._set_jitter(jit)
            if not self._harm:
                self.identification = note
                return None
            ls = significant_lines(w, dt, c.harmonic_band_hz)
            new = []
            for a in range(3):
                # hysteresis: a line the axis follows is kept while its peak stays above
                # KEEP_LINE_FRACTION of the threshold (a new one must pass it whole), so a
                # line near the threshold does not restart the axis every other second
                had = sum(m == _hm.LINE for m in self._modes[a])
                r = ls.ratio[a]
                n = int(np.sum(np.isfinite(ls.frequencies_hz[a])))
                keep = int(np.sum(np.nan_to_num(r[:had], nan=0.0)
                                  > KEEP_LINE_FRACTION * ls.threshold))
                if keep == had and n < had:
                    n = had
                f = ls.candidates_hz[a]
                if n == 2:
                    o = self._freqs[a]
                    if (self._modes[a] == [_hm.LINE, _hm.LINE]
                            and abs(f[0] - o[1]) + abs(f[1] - o[0])
                            < abs(f[0] - o[0]) + abs(f[1] - o[1])):
                        f = f[::-1]
                    self._freqs[a] = f
                    new.append([_hm.LINE, _hm.LINE])
                elif n == 1:
                    self._freqs[a] = (f[0], 0.0)
                    new.append([_hm.LINE, _hm.WALK])     # the walk takes the rest
                else:
                    self._freqs[a] = (0.0, 0.0)
                    new.append([_hm.WALK, _hm.OFF])
            if gt[-1] < self._cool_until:
                new = [[_hm.WALK, _hm.OFF] for _ in range(3)]
                self._freqs[:] = 0.0
                self.identification = ('inconsistent: the lines stopped explaining the data, '
                                       'rate-state model')
            elif ls.any:
                self.identification = 'lines ' + '; '.join(
                    ' '.join(f'{x:.3f}' for x in row if np.isfinite(x)) or '-'
                    for row in ls.frequencies_hz) + ' Hz'
            else:
                self.identification = 'no significant line: rate-state model'
            if note != 'identified':
                self.identification += f'; walk {note}'
            self._harm_dirty = True
        if not self._harm or new == old:
            return None
        if not any(_hm.LINE in m for m in old):
            self._nis_win.clear()             # the lines are judged from when they start
        self._modes = new
        self._harm_dirty = True
        return _hm.mode_change(old, new, self._sigma_h)

    def _from_fixes(self, t0: float) -> tuple[str, float | None]:
        """The gyro shows no motion above its noise: ``q_α`` (set here) and the jitter
        variance (rad², returned) from the ADCS fixes valid from ``t0`` (the window's first
        gyro sample) on. Returns the note for :attr:`identification` and the variance, None
        when the fixes set nothing (too few, or no motion above their own errors)."""
        c = self.config
        ft, fq = self._ft, self._fq
        while ft and ft[0] < t0:
            ft.popleft()
            fq.popleft()
        if len(ft) < MIN_FIXES:
            return (f'no motion above the gyro noise, {len(ft)} of {MIN_FIXES} ADCS fixes: '
                    'q_alpha kept'), None
        qa, jit = motion_from_attitudes(np.array(ft), np.array(fq), c.adcs_noise_rad,
                                        c.adcs_latency_jitter_s)
        if not qa > 0:
            return 'no motion above the gyro or the ADCS noise: q_alpha kept', None
        self._qa = qa
        self._dt = None                              # Q again at the next step
        self._harm_dirty = True
        return FROM_FIXES_NOTE, jit

    def _set_jitter(self, var_rad2: float) -> None:
        """Use the attitude jitter variance ``var_rad2`` (rad²) in the ADCS ``R`` and in the
        published covariance."""
        self._jit = var_rad2
        self._ra = self.config.adcs_noise_rad ** 2 + var_rad2

    def _keep_fix(self, t_m: float, q: tuple) -> None:
        """Hold the ADCS fix valid at ``t_m`` for the identification (the last
        ``harmonic_window_s`` of them: bounded by the window and the ADCS rate)."""
        ft, fq = self._ft, self._fq
        if ft and t_m <= ft[-1]:
            return                 # stamps that differ by less than the float spacing
        ft.append(t_m)
        fq.append(q)
        while ft[0] < t_m - self.config.harmonic_window_s:
            ft.popleft()
            fq.popleft()

    def _lines_on(self) -> bool:
        """Whether any oscillator follows a line (the monitor judges only the lines)."""
        return any(_hm.LINE in m for m in self._modes)

    def _transform(self, st: _State, tr) -> _State:
        """The state after the oscillator mode change ``tr = (T, add)``."""
        T, add = tr
        M = np.eye(18)
        M[3:15, 3:15] = T
        P = M @ st.P @ M.T
        P[range(3, 15), range(3, 15)] += add
        h = T @ st.h
        return _State(st.q, st.b.copy(), None, 0.5 * (P + P.T), _hm.harmonic_rate(h), h)

    @property
    def modes(self) -> list | None:
        """The harmonic model's oscillator modes (3 axes × 2 of line / walk / off)."""
        return [list(m) for m in self._modes] if self._harm else None

    @property
    def angular_accel_psd_rad2_s3(self) -> float:
        """The ``q_α`` in use (identified online when ``identify_online``)."""
        return self._qa

    @property
    def attitude_jitter_rad(self) -> float:
        """The attitude jitter ``σ_w`` in use (rad, 1-σ per axis): identified online from the
        ADCS fixes when the gyro shows no motion, else :attr:`MekfConfig.attitude_jitter_rad`."""
        return math.sqrt(self._jit)

    @property
    def frequencies_hz(self) -> np.ndarray | None:
        """The harmonic model's oscillator frequencies (3 axes × 2, Hz; NaN where an
        oscillator is not on a line); None otherwise."""
        if not self._harm:
            return None
        on = np.array([[m == _hm.LINE for m in row] for row in self._modes])
        return np.where(on, self._freqs, np.nan)

    def _step(self, st: _State, w0, w1, dt: float, count: bool = True, rg=None) -> _State:
        """Propagate ``st`` over ``dt`` between samples ``w0`` and ``w1`` (new state).

        The rate model propagates with its rate state and then, when ``rg`` is given (``w1``
        is a gyro sample), fuses ``w1`` as a measurement of ``ω + β``.
        """
        if self._harm:
            return self._step_harmonic(st, w1, dt, count, rg)
        if self._rate:
            return self._step_rate(st, w1, dt, count, rg)
        if dt <= 0.0:
            return st.copy()
        if count and dt > self.config.gap_s:
            self.gaps += 1
        a, b = self._corrected(st, w0), self._corrected(st, w1)
        m = (0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]), 0.5 * (a[2] + b[2]))
        e = _exp_rotvec(m[0] * dt, m[1] * dt, m[2] * dt)
        q = _unit4(_qmul(e, st.q))                                    # Eq 6, exact step
        F = self._F
        F[:3, :3] = _attitude_matrix(e)                               # Λ(exp(ω̄ Δt))
        F[0, 3] = F[1, 4] = F[2, 5] = -dt
        if self._dt is None or abs(dt - self._dt) > 1e-9 * dt:       # stamps carry rounding
            self._set_dt(dt)
        if self._n == 9:
            F[0, 6], F[1, 7], F[2, 8] = -dt * m[0], -dt * m[1], -dt * m[2]
        P = F @ st.P @ F.T
        P += self._Q
        return _State(q, st.b, st.s, P)

    def _step_rate(self, st: _State, w1, dt: float, count: bool, rg) -> _State:
        """The rate model's step: constant-rate kinematics (Eq 6 with ``ω̂``), then the gyro
        update ``z = ω̃ − (ω̂ + β̂)``, ``H = [0 I I]``, ``R = rg I``."""
        P = st.P
        q = st.q
        m = st.w
        if dt > 0.0:
            if count and dt > self.config.gap_s:
                self.gaps += 1
            e = _exp_rotvec(m[0] * dt, m[1] * dt, m[2] * dt)
            q = _unit4(_qmul(e, q))                                   # Eq 6 with ω̂
            F = self._F
            F[:3, :3] = _attitude_matrix(e)
            F[0, 3] = F[1, 4] = F[2, 5] = dt
            if self._dt is None or abs(dt - self._dt) > 1e-9 * dt:
                self._set_dt(dt)
            P = F @ P @ F.T
            P += self._Q
        elif rg is None:
            return st.copy()
        b = st.b
        if rg is not None:
            ph = P[:, 3:6] + P[:, 6:9]                                # P Hᵀ
            K = ph @ _inv3_sym(ph[3:6] + ph[6:9], rg)                 # S = H P Hᵀ + R
            b0, b1, b2 = b.tolist()
            dxa = K @ np.array((w1[0] - m[0] - b0, w1[1] - m[1] - b1, w1[2] - m[2] - b2))
            P = P - K @ ph.T
            P += P.T                                                  # symmetrise
            P *= 0.5
            dx = dxa.tolist()
            q = _unit4(_qmul(_exp_rotvec(dx[0], dx[1], dx[2]), q))
            m = (m[0] + dx[3], m[1] + dx[4], m[2] + dx[5])
            b = b + dxa[6:9]
        return _State(q, b, None, P, m)

    def _apply(self, st: _State, meas, count: bool = True) -> _State:
        """ADCS update of ``st`` with ``meas = (q_adcs tuple, w_meas)`` (new state).

        ``count`` is False when a stored update is applied again after a replay.
        """
        q_m, w = meas[0], meas[1]
        force = meas[2] if len(meas) > 2 else 0       # 0, 1: attitude, 2: and the bias
        c = st.w if self._rate else self._corrected(st, w)
        z = _rotvec(_qmul(q_m, (-st.q[0], -st.q[1], -st.q[2], st.q[3])))
        R = self._ra * np.eye(3)
        if self._rj > 0.0:
            wv = np.array(c)
            R += self._rj * np.outer(wv, wv)
        P = st.P
        gate = self.config.innovation_gate
        if force:
            # updates rejected in a row: the attitude is lost, not the measurement wrong;
            # widen the attitude covariance by the innovation so this one is taken
            # (uncorrelated with the other states, so the jump does not leak into the bias or
            # the rate)
            P = P.copy()
            P[:3, 3:] = 0.0
            P[3:, :3] = 0.0
            P[:3, :3] += np.outer(z, z) + R
            self.recoveries += count
            if force >= 2:
                # lost again right after a recovery: the rate is wrong too; the bias back to
                # its prior, uncorrelated, so the next updates estimate it afresh
                bs = self._bs
                P[bs, :] = 0.0
                P[:, bs] = 0.0
                P[bs, bs] = self.config.initial_bias_sigma_rad_s ** 2 * self._I3
                self.bias_reopenings += count
        S = P[:3, :3] + R
        try:
            s_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self._rejected(count, gate)
            return st
        nis = float(z @ s_inv @ z)
        if count:
            self.last_nis = nis
        if not nis <= gate:
            self._rejected(count, gate)
            return st
        if count:
            self._rejected_row = 0
            if force:
                self._accepted_since_recovery = 0
            elif self._accepted_since_recovery is not None:
                self._accepted_since_recovery += 1
            if self._harm and self._lines_on():
                self._nis_win.append(nis)
        K = P[:, :3] @ s_inv
        dx = K @ z
        ikh = self._eye.copy()
        ikh[:, :3] -= K
        P = ikh @ P @ ikh.T + K @ R @ K.T                              # Joseph form
        P = 0.5 * (P + P.T)
        # (the harmonic model's oscillators that are off hold exactly zero rows: checked on
        # the states in use)
        on = np.nonzero(np.diag(P) > 0.0)[0] if self._harm else slice(None)
        Pa = P[np.ix_(on, on)] if self._harm else P
        try:
            np.linalg.cholesky(Pa)
            self.covariance_ok = True
        except np.linalg.LinAlgError:
            self.not_positive_definite += count
            self.covariance_ok = False
            vals, vecs = np.linalg.eigh(Pa)
            Pa = (vecs * np.maximum(vals, 1e-12 * float(np.max(np.abs(vals))))) @ vecs.T
            Pa = 0.5 * (Pa + Pa.T)
            if self._harm:
                P = P.copy()
                P[np.ix_(on, on)] = Pa
            else:
                P = Pa
        q = _unit4(_qmul(_exp_rotvec(dx[0], dx[1], dx[2]), st.q))      # reset
        b = st.b + dx[self._bs]
        if self._harm:
            self.updates += count
            h = st.h + dx[3:15]
            return _State(q, b, None, P, _hm.harmonic_rate(h), h)
        if self._rate:
            self.updates += count
            return _State(q, b, None, P, (st.w[0] + dx[3], st.w[1] + dx[4], st.w[2] + dx[5]))
        s = None if st.s is None else st.s + dx[6:9]
        self.updates += count
        return _State(q, b, s, P)

    def _rejected(self, count: bool, gate: float) -> None:
        if count:
            self.rejected_updates += 1
            self._rejected_row += 1
            if self._harm and self._lines_on():
                self._nis_win.append(gate)

    # ------------------------------------------------------------------ public per-sample API
    def propagate(self, t_s, omega_meas_rad_s) -> np.ndarray | None:
        """Take the gyro sample ``ω̃`` (rad/s, statically calibrated) stamped ``t_s``.

        Returns the estimate at ``t_s`` (None before the first update). A non-finite or
        malformed sample raises :class:`LctFfError`; one older than the newest sample is
        ignored and counted in ``stale_samples``.
        """
        t = finite_float('t_s', t_s)
        w = as_vector3(omega_meas_rad_s, 'omega_meas_rad_s')
        if w.shape != (3,):
            raise LctFfError(f'omega_meas_rad_s must have shape (3,), got {w.shape}')
        return self._propagate(t, (float(w[0]), float(w[1]), float(w[2])))

    def _propagate(self, t: float, w: tuple) -> np.ndarray | None:
        """:meth:`propagate` without the input checks (the batch form checks whole arrays)."""
        if self._hist and t < self._hist[-1].t:
            self.stale_samples += 1
            return self.attitude
        last = self._hist[-1] if self._hist else None
        node = _Node(t, w, rg=self._sample_variance(t))
        if self._ident:
            self._gt.append(t)
            self._gw.append(w)
            if self._g_first is None:
                self._g_first = t
            while self._gt[0] < t - self.config.harmonic_window_s:
                self._gt.popleft()
                self._gw.popleft()
        if last is not None and last.state is not None:
            node.state = self._step(last.state, last.w, w, t - last.t, rg=node.rg)
        self._hist.append(node)
        while self._pending and self._pending[0][0] <= t:
            t_m, q = self._pending.popleft()
            self._apply_at(t_m, q)
        self._prune(t)
        node = self._hist[-1]
        return None if node.state is None else np.array(node.state.q)

    def _sample_variance(self, t: float) -> float | None:
        """Variance of one gyro sample's white noise, ``σ_v² / T`` with ``T`` the sample
        interval (the rate model's gyro ``R``); an interval longer than ``gap_s`` (lost samples,
        not a longer average) keeps the previous value."""
        if not self._rate:
            return None
        prev = self._last_sample_t
        self._last_sample_t = t
        if prev is not None and 0.0 < t - prev <= self.config.gap_s:
            self._rg_last = self._qv / (t - prev)
        return self._rg_last if self._rg_last is not None else self._qv / self.config.gap_s

    def update(self, t_stamp_s, q_adcs) -> bool:
        """Fuse the ADCS quaternion ``q_adcs`` stamped ``t_stamp_s`` (s).

        It is applied at ``t_stamp_s − adcs_latency_s`` and the newer gyro samples are
        propagated again; an update valid after the newest sample waits for the sample that
        reaches its time (True is returned, the counters move when it is applied). Returns
        False when it was not used: not newer than the previous stamp, older than the
        history, or rejected by the gate. Non-finite input raises
        :class:`LctFfError`.
        """
        t_stamp = finite_float('t_stamp_s', t_stamp_s)
        q = as_quaternion(q_adcs, 'q_adcs')
        if q.shape != (4,):
            raise LctFfError(f'q_adcs must have shape (4,), got {q.shape}')
        q = _unit4(tuple(float(x) for x in q))
        if self._last_stamp is not None and t_stamp <= self._last_stamp:
            self.stale_updates += 1
            return False
        t_m = t_stamp - self.config.adcs_latency_s
        self._last_stamp = t_stamp
        if not self._hist or t_m > self._hist[-1].t:
            # valid after the newest sample: applied when a sample reaches t_m, with the rate
            # interpolated there (so the result does not depend on which came first)
            self._pending.append((t_m, q))
            return True
        return self._apply_at(t_m, q)

    def _apply_at(self, t_m: float, q: tuple) -> bool:
        """Apply the update valid at ``t_m`` (within the history) and re-propagate."""
        hist = self._hist
        if not self.ready:
            if self._ident:
                self._keep_fix(t_m, q)
            return self._initialise(t_m, q)
        # latest node at or before t_m
        j = len(hist) - 1
        while j >= 0 and hist[j].t > t_m:
            j -= 1
        if j < 0 or hist[j].state is None:
            self.stale_updates += 1
            return False
        if self._ident:
            self._keep_fix(t_m, q)
        before = self.updates
        n_rec = self.config.recover_after_rejections
        force = int(self._rejected_row >= n_rec)
        if force and self._accepted_since_recovery is not None \
                and self._accepted_since_recovery < n_rec:
            force = 2                         # lost again soon after a recovery: the bias too
        if hist[j].t == t_m and hist[j].meas is None:
            # a gyro sample at the validity instant: update its (propagated) state
            k = j
            hist[k].meas = (q, hist[k].w, force)
            hist[k].state = self._apply(hist[k].state, hist[k].meas)
        else:
            a = hist[j]
            if j + 1 < len(hist):
                b = hist[j + 1]
                f = (t_m - a.t) / (b.t - a.t)
                w_m = tuple(a.w[i] + f * (b.w[i] - a.w[i]) for i in range(3))
            else:
                w_m = a.w
            node = _Node(t_m, w_m, meas=(q, w_m, force))
            node.state = self._apply(self._step(a.state, a.w, w_m, t_m - a.t), node.meas)
            hist.insert(j + 1, node)
            k = j + 1
        if self._ident:
            tr = self._retune()               # the steps after the update use the new model
            if tr is not None:
                hist[k].state = self._transform(hist[k].state, tr)
        self._replay(k)
        return self.updates > before

    # ------------------------------------------------------------------ internals
    def _initialise(self, t_m, q) -> bool:
        hist = self._hist
        c = self.config
        # the rate at t_m: interpolated between the samples around it (held at the ends)
        j = len(hist) - 1
        while j >= 0 and hist[j].t > t_m:
            j -= 1
        if j < 0:
            w_m = hist[0].w
        elif j + 1 < len(hist):
            a, b = hist[j], hist[j + 1]
            f = (t_m - a.t) / (b.t - a.t)
            w_m = tuple(a.w[i] + f * (b.w[i] - a.w[i]) for i in range(3))
        else:
            w_m = hist[j].w
        while hist and hist[0].t <= t_m:
            hist.popleft()
        P0 = c.initial_covariance()
        b0 = np.array(c.initial_bias_rad_s, dtype=float)
        seed = self._bias_seed
        if seed is not None:
            # a bias carried across a re-initialisation (seed_bias): its covariance grown
            # by the bias random walk over the time nothing was propagated
            b0, P_bb, t_seed = seed
            bs = self._bs
            P0[bs, bs] = P_bb + self._qu * max(t_m - t_seed, 0.0) * self._I3
            self._bias_seed = None
        if self._harm:                    # the walk fallback: the measured rate on oscillator 0
            h0 = np.zeros(12)
            h0[[0, 4, 8]] = np.asarray(w_m) - b0
            st = _State(q, b0, None, P0, _hm.harmonic_rate(h0), h0)
        else:
            st = _State(q, b0, np.zeros(3) if c.estimate_scale else None, P0,
                        (w_m[0] - b0[0], w_m[1] - b0[1], w_m[2] - b0[2]) if self._rate
                        else None)
        node = _Node(t_m, w_m, meas=(q, w_m))
        node.state = self._apply(st, node.meas)
        hist.appendleft(node)
        self._replay(0)
        return True

    def _replay(self, k: int) -> None:
        """Recompute the states after node ``k`` (re-applying any update stored there)."""
        hist = self._hist
        prev = hist[k]
        for i in range(k + 1, len(hist)):
            node = hist[i]
            st = self._step(prev.state, prev.w, node.w, node.t - prev.t, count=False,
                            rg=node.rg)
            if node.meas is not None:
                st = self._apply(st, node.meas, count=False)
            else:
                self.replayed_samples += 1
            node.state = st
            prev = node

    def _prune(self, t: float) -> None:
        cutoff = t - self.config.history_s
        hist = self._hist
        while len(hist) > 1 and hist[1].t <= cutoff:
            hist.popleft()


def covariance_in_reference_axes(q, cov_body_rad2) -> np.ndarray:
    """The attitude-error covariance about the reference (fixed) axes, ``Λ(q)ᵀ P Λ(q)``.

    The MEKF's ``δθ`` is about the body axes (``q_true = exp(δθ) ⊗ q̂``); the same rotation
    about the reference axes is ``Λ(q̂)ᵀ δθ`` (Eq 8), which is what
    ``geometry_msgs/PoseWithCovariance`` expects ("fixed-axis representation").
    """
    lam = _attitude_matrix(tuple(float(x) for x in np.asarray(q, dtype=float)))
    return lam.T @ np.asarray(cov_body_rad2, dtype=float) @ lam
