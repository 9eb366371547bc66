"""Online gyro bias estimation from ADCS updates (Section III.A.2, Eq 3, Fig 3).

At each ADCS update ``k`` (time ``t_k``) the two most recent ADCS quaternions give the mean body
rate over the interval ``[t_{k-1}, t_k]``:

``ω_ADCS,k = rotvec(q_k ⊗ q_{k-1}⁻¹) / (t_k - t_{k-1})``

(:func:`~lct_ff.core.quaternion.error_quaternion` and
:func:`~lct_ff.core.quaternion.quat_to_rotvec`; ``q_k = exp(ω dt) ⊗ q_{k-1}`` in Markley's
product is the body-rate kinematics of Eq 6 integrated over the interval). Eq 3 compares it with
the mean *statically calibrated* gyro rate over *the same* interval,

``b_k = ω_ADCS,k - mean(ω̂_gyro over [t_{k-1}, t_k])``   (Eq 3),

and the estimate is the mean of the last ``window_updates`` accepted samples.

Sign convention: :attr:`OnlineBiasEstimator.bias_rad_s` is **added** to the statically
calibrated rate, ``ω_corrected = ω̂ + b`` (Eq 3 defines ``b`` as "reference minus gyro"). It acts
in the calibrated (body) frame, after ``C`` of Eq 2; it is *not* the ``b`` inside Eq 2.

Interval alignment
------------------
The gyro mean is the exact time average over ``[t_{k-1}, t_k]`` of the piecewise-linear
interpolant of the gyro samples (samples straddling the ends are interpolated to the ends), so
both sides of Eq 3 describe the same interval. A node usually receives the ADCS message stamped
``t_k`` before every gyro sample up to ``t_k``: the update then waits (is *pending*) and is
computed by the first :meth:`~OnlineBiasEstimator.add_gyro` call whose sample time reaches
``t_k``. Comparing the ADCS rate of one interval with the gyro mean of the next (the naive
causal pairing) would instead turn every rate change into a bias sample.

Online-limited (Fig 3, saturation block)
----------------------------------------
In ``online_limited`` mode a sample is discarded when the ADCS rate changed by more than
``rate_change_threshold_rad_s`` (Euclidean norm) between the previous and the current interval:
under strong accelerations the bias samples are corrupted by anything that is not perfectly
synchronous between the ADCS time tags and the gyro clock (latency, jitter, gyro group delay).
The default threshold comes from ``scripts/study.py sweep_bias_threshold`` (docs/calibration.md).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from lct_ff.core.quaternion import as_quaternion, as_vector3, error_quaternion, quat_to_rotvec
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

DEG = np.pi / 180.0

MODES = ('static', 'online', 'online_limited')

#: rejection reasons (also the codes of :attr:`BiasTrack.reason`)
ACCEPTED = 'accepted'
REJECT_FIRST = 'first interval: no previous ADCS rate to judge the rate change'
REJECT_RATE_CHANGE = 'ADCS rate change between consecutive intervals above threshold'
REJECT_GAP = 'gyro samples do not cover the ADCS interval'
REJECT_INTERVAL = 'ADCS interval outside (0, max_interval_s]'
REJECT_TIME = 'ADCS time not increasing'
REASONS = (ACCEPTED, REJECT_FIRST, REJECT_RATE_CHANGE, REJECT_GAP, REJECT_INTERVAL,
           REJECT_TIME)

#: default gating threshold (rad/s): 0.02 deg/s rate change per ADCS interval, from the sweep
#: of scripts/study.py sweep_bias_threshold (docs/calibration.md, "Choosing the threshold")
DEFAULT_RATE_CHANGE_THRESHOLD_RAD_S = 0.02 * DEG


@dataclass(frozen=True)
class OnlineBiasConfig:
    """Settings of :class:`OnlineBiasEstimator`.

    Parameters
    ----------
    mode : {'static', 'online', 'online_limited'}
        ``static``: never update (bias stays ``initial_bias_rad_s``); ``online``: Eq 3 at
        every update; ``online_limited``: Eq 3 with the rate-change gate of Fig 3.
    window_updates : int
        Number of accepted bias samples averaged (>= 1).
    rate_change_threshold_rad_s : float
        Gate of ``online_limited`` (rad/s): maximum norm of the change of the ADCS rate between
        consecutive intervals.
    max_gap_s : float
        Largest allowed gap (s) between gyro samples inside an interval, and between an
        interval end and the nearest sample; a larger gap rejects the sample.
    max_interval_s : float
        Longest ADCS interval (s) used; a longer one (an ADCS dropout) is rejected.
    max_pending_updates : int
        ADCS intervals that may wait for a lagging gyro stream (per-sample form only).
    initial_bias_rad_s : array_like (3,)
        Bias (rad/s) before the first accepted sample.
    """

    mode: str = 'online_limited'
    window_updates: int = 10
    rate_change_threshold_rad_s: float = DEFAULT_RATE_CHANGE_THRESHOLD_RAD_S
    max_gap_s: float = 0.05
    max_interval_s: float = 5.0
    max_pending_updates: int = 8
    initial_bias_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if self.mode not in MODES:
            raise LctFfError(f'mode must be one of {MODES}, got {self.mode!r}')
        if isinstance(self.window_updates, bool) or int(self.window_updates) != \
                self.window_updates or self.window_updates < 1:
            raise LctFfError(f'window_updates must be an integer >= 1, got '
                             f'{self.window_updates!r}')
        if isinstance(self.max_pending_updates, bool) or int(self.max_pending_updates) != \
                self.max_pending_updates or self.max_pending_updates < 1:
            raise LctFfError(f'max_pending_updates must be an integer >= 1, got '
                             f'{self.max_pending_updates!r}')
        object.__setattr__(self, 'max_pending_updates', int(self.max_pending_updates))
        for name in ('rate_change_threshold_rad_s', 'max_gap_s', 'max_interval_s'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
                raise LctFfError(f'OnlineBiasConfig.{name} must be a positive finite number, '
                                 f'got {v!r}')
        b = as_vector3(self.initial_bias_rad_s, 'initial_bias_rad_s')
        if b.shape != (3,):
            raise LctFfError(f'initial_bias_rad_s must have shape (3,), got {b.shape}')
        b = np.array(b, dtype=float)
        b.setflags(write=False)
        object.__setattr__(self, 'window_updates', int(self.window_updates))
        object.__setattr__(self, 'initial_bias_rad_s', b)


# --------------------------------------------------------------------------------------------
# pure helpers (shared by the per-sample and the batch form)
# --------------------------------------------------------------------------------------------
def adcs_interval_rates(t_adcs_s, q_adcs) -> np.ndarray:
    """Mean body rate (rad/s) over each ADCS interval, shape ``(K-1, 3)``.

    ``rotvec(q_k ⊗ q_{k-1}⁻¹) / (t_k - t_{k-1})`` (exact for a constant rate over the interval).
    """
    t = np.asarray(t_adcs_s, dtype=float)
    q = as_quaternion(q_adcs, 'q_adcs')
    dt = np.diff(t)
    return quat_to_rotvec(error_quaternion(q[1:], q[:-1])) / dt[:, None]


def _gyro_integral_at(t_s: np.ndarray, omega: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """∫ of the piecewise-linear interpolant of ``omega(t_s)`` from ``t_s[0]`` to each ``tq``.

    Held flat outside ``[t_s[0], t_s[-1]]`` (like :func:`numpy.interp`), exact in between.
    A single sample is a flat interpolant (an ADCS interval shorter than the gyro period,
    e.g. two polled hexapod readings a few ms apart, can hold just one).
    """
    if len(t_s) == 1:
        return omega[0] * (tq - t_s[0])[:, None]
    dt = np.diff(t_s)
    cum = np.concatenate([np.zeros((1, 3)),
                          np.cumsum(0.5 * (omega[1:] + omega[:-1]) * dt[:, None], axis=0)])
    j = np.clip(np.searchsorted(t_s, tq, side='right') - 1, 0, len(t_s) - 2)
    tc = np.clip(tq, t_s[0], t_s[-1])
    h = tc - t_s[j]
    w0, w1 = omega[j], omega[j + 1]
    slope = (w1 - w0) / dt[j][:, None]
    val = cum[j] + w0 * h[:, None] + 0.5 * slope * (h * h)[:, None]
    # flat hold outside the sample range
    val = val + np.where((tq < t_s[0])[:, None], omega[0] * (tq - t_s[0])[:, None], 0.0)
    return val + np.where((tq > t_s[-1])[:, None], omega[-1] * (tq - t_s[-1])[:, None], 0.0)


def _coverage_ok(t_s: np.ndarray, t0: float, t1: float, max_gap_s: float) -> bool:
    if t_s.size == 0 or t_s[0] > t0 + max_gap_s or t_s[-1] < t1 - max_gap_s:
        return False
    i0 = max(int(np.searchsorted(t_s, t0, side='right')) - 1, 0)
    i1 = min(int(np.searchsorted(t_s, t1, side='left')) + 1, t_s.size)
    inside = t_s[i0:i1]
    return inside.size < 2 or float(np.max(np.diff(inside))) <= max_gap_s


def gyro_interval_means(t_gyro_s, omega_cal_rad_s, t_adcs_s) -> np.ndarray:
    """Time average (rad/s) of the gyro over each ADCS interval, shape ``(K-1, 3)``.

    Exact mean of the piecewise-linear interpolant of the samples (held flat outside them).
    """
    t = np.asarray(t_gyro_s, dtype=float)
    w = as_vector3(omega_cal_rad_s, 'omega_cal_rad_s')
    ta = np.asarray(t_adcs_s, dtype=float)
    if t.ndim != 1 or w.shape != (t.size, 3) or t.size < 2:
        raise LctFfError(f'need t_gyro_s (N,) and omega_cal_rad_s (N, 3) with N >= 2, got '
                         f'{t.shape} and {w.shape}')
    if np.any(np.diff(t) <= 0):
        raise LctFfError('t_gyro_s must be strictly increasing')
    f = _gyro_integral_at(t, w, ta)
    return np.diff(f, axis=0) / np.diff(ta)[:, None]


# --------------------------------------------------------------------------------------------
# per-sample form (what the calibrator node calls)
# --------------------------------------------------------------------------------------------
class OnlineBiasEstimator:
    """Per-sample Eq 3 estimator; see the module docstring for conventions.

    Call :meth:`add_gyro` for every statically calibrated gyro sample and :meth:`on_adcs` at
    each ADCS update, both with their measurement times (s). Either may complete an update and
    return the new bias; otherwise they return ``None``.
    """

    def __init__(self, config: OnlineBiasConfig = OnlineBiasConfig()):
        if not isinstance(config, OnlineBiasConfig):
            raise LctFfError(f'config must be an OnlineBiasConfig, got {type(config).__name__}')
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget every sample and return to ``initial_bias_rad_s``."""
        self._t: deque = deque()
        self._w: deque = deque()
        self._samples: deque = deque(maxlen=self.config.window_updates)
        self._bias = np.array(self.config.initial_bias_rad_s, dtype=float)
        self._last_adcs: tuple[float, np.ndarray] | None = None
        # ADCS intervals waiting for gyro samples to reach their end, oldest first
        self._pending: deque = deque()
        self._prev_rate: np.ndarray | None = None
        self._prev_end_s: float | None = None
        self.accepted = 0
        self.rejected = 0
        self.ignored = 0
        self.last_reason: str | None = None
        self.last_sample_rad_s: np.ndarray | None = None
        self.last_rate_change_rad_s: float | None = None

    def new_time_base(self) -> None:
        """Forget the time line but keep the window: after a clock step of an input.

        The buffered gyro samples, the last ADCS update, the intervals waiting for gyro
        samples and the previous interval's rate belong to the old time line and go; the
        window of accepted Eq 3 samples (and so the bias, their mean) stays, since each is a
        measurement of the gyro's bias, which does not change with a clock. The next update
        starts the first interval on the new time line. (A fresh estimator started from the
        bias instead would replace it by the mean of one sample at the first interval: the
        noise of one interval, ``sqrt(window_updates)`` times that of the window.)
        """
        self._t.clear()
        self._w.clear()
        self._last_adcs = None
        self._pending.clear()
        self._prev_rate, self._prev_end_s = None, None

    @property
    def bias_rad_s(self) -> np.ndarray:
        """Current bias estimate (rad/s) to **add** to the calibrated rate."""
        return self._bias.copy()

    def correct(self, omega_cal_rad_s) -> np.ndarray:
        """``ω̂ + b``: a calibrated rate with the current online bias applied."""
        return as_vector3(omega_cal_rad_s, 'omega_cal_rad_s') + self._bias

    # ------------------------------------------------------------------
    def add_gyro(self, t_s: float, omega_cal_rad_s) -> np.ndarray | None:
        """Record one statically calibrated gyro sample (rad/s) taken at ``t_s``.

        Samples must arrive in time order; an out-of-order, malformed or non-finite sample is
        ignored and counted in :attr:`ignored`. Returns the new bias when the sample completes
        a pending ADCS update, else ``None``. The buffer never holds more than
        ``2 max_interval_s`` of samples (without ADCS updates the old ones cannot be used: a
        longer interval is rejected anyway), so a node without ADCS input does not grow.
        """
        try:
            t = float(t_s)
            w = np.asarray(omega_cal_rad_s, dtype=float)
        except (TypeError, ValueError):
            self.ignored += 1
            return None
        if w.shape != (3,) or not np.all(np.isfinite(w)) or not np.isfinite(t) or (
                self._t and t <= self._t[-1]):
            self.ignored += 1
            return None
        self._t.append(t)
        self._w.append(w)
        cutoff = t - 2.0 * self.config.max_interval_s
        while len(self._t) > 1 and self._t[1] <= cutoff:
            self._t.popleft()
            self._w.popleft()
        return self._drain()

    def on_adcs(self, t_s: float, q) -> np.ndarray | None:
        """Handle an ADCS quaternion (scalar-last, unit) valid at ``t_s``.

        Returns the new bias if the interval since the previous update can be evaluated now
        (gyro samples already reach ``t_s``), else ``None`` (pending, or rejected: see
        :attr:`last_reason`). A time that is not a finite number raises :class:`LctFfError`
        and leaves the state unchanged. Up to ``max_pending_updates`` intervals wait for a
        lagging gyro stream (a driver that buffers samples); beyond that the oldest is
        rejected.
        """
        t = finite_float('t_s', t_s)     # a NaN kept as the last time would refuse every later one
        q = np.array(as_quaternion(q, 'q'), dtype=float)
        if self._last_adcs is not None and not t > self._last_adcs[0]:
            self._reject(REJECT_TIME)
            return None
        prev, self._last_adcs = self._last_adcs, (t, q)
        if prev is None:
            return None
        self._pending.append((prev[0], prev[1], t, q))
        while len(self._pending) > self.config.max_pending_updates:
            self._pending.popleft()          # its gyro samples never came
            self._prev_rate, self._prev_end_s = None, None
            self._reject(REJECT_GAP)
        return self._drain()

    def _drain(self) -> np.ndarray | None:
        """Process every pending interval the gyro samples now cover; the last new bias."""
        bias = None
        while self._pending and self._t and self._t[-1] >= self._pending[0][2]:
            b = self._process(self._pending.popleft())
            if b is not None:
                bias = b
        return bias

    # ------------------------------------------------------------------
    def _reject(self, reason: str) -> None:
        self.rejected += 1
        self.last_reason = reason

    def _process(self, interval) -> np.ndarray | None:
        t0, q0, t1, q1 = interval
        cfg = self.config
        dt = t1 - t0
        ts = np.fromiter(self._t, float, len(self._t))
        ws = np.array(self._w)
        # keep the sample just before t1 onwards: the next interval starts at t1
        keep = max(int(np.searchsorted(ts, t1, side='right')) - 1, 0)
        for _ in range(keep):
            self._t.popleft()
            self._w.popleft()
        contiguous = self._prev_end_s is not None and self._prev_end_s == t0
        if dt > cfg.max_interval_s:
            self._prev_rate, self._prev_end_s = None, t1
            self._reject(REJECT_INTERVAL)
            return None
        rate = adcs_interval_rates([t0, t1], np.stack([q0, q1]))[0]
        prev_rate = self._prev_rate if contiguous else None
        self._prev_rate, self._prev_end_s = rate, t1
        if not _coverage_ok(ts, t0, t1, cfg.max_gap_s):
            self._reject(REJECT_GAP)
            return None
        f = _gyro_integral_at(ts, ws, np.array([t0, t1]))
        sample = rate - (f[1] - f[0]) / dt                     # Eq 3
        self.last_sample_rad_s = sample
        self.last_rate_change_rad_s = (None if prev_rate is None
                                       else float(np.linalg.norm(rate - prev_rate)))
        if cfg.mode == 'static':
            self.last_reason = 'static mode: no online update'
            return None
        if cfg.mode == 'online_limited':
            if prev_rate is None:
                self._reject(REJECT_FIRST)
                return None
            if self.last_rate_change_rad_s > cfg.rate_change_threshold_rad_s:
                self._reject(REJECT_RATE_CHANGE)
                return None
        self._samples.append(sample)
        self._bias = np.mean(np.array(self._samples), axis=0)
        self.accepted += 1
        self.last_reason = ACCEPTED
        return self._bias.copy()


# --------------------------------------------------------------------------------------------
# batch form (offline runs); tested to agree with the per-sample form
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BiasTrack:
    """Result of :func:`estimate_bias_batch`, one row per ADCS interval ``[t_{k-1}, t_k]``.

    Attributes
    ----------
    t_update_s : ndarray (K-1,)
        ``t_k``: the time from which the updated bias applies.
    bias_rad_s : ndarray (K-1, 3)
        Bias estimate after the update (to add to the calibrated rate).
    sample_rad_s : ndarray (K-1, 3)
        Eq 3 sample of the interval (NaN where it could not be computed).
    adcs_rate_rad_s : ndarray (K-1, 3)
        ADCS mean rate of the interval.
    accepted : ndarray (K-1,) of bool
    reason : list of str
    initial_bias_rad_s : ndarray (3,)
    """

    t_update_s: np.ndarray
    bias_rad_s: np.ndarray
    sample_rad_s: np.ndarray
    adcs_rate_rad_s: np.ndarray
    accepted: np.ndarray
    reason: list
    initial_bias_rad_s: np.ndarray

    def bias_at(self, t_s) -> np.ndarray:
        """Bias in effect at each time ``t_s`` (s): that of the latest update with ``t_k < t``.

        The estimate of the interval ending at ``t_k`` needs the gyro sample at ``t_k``, so it
        corrects the samples *after* ``t_k``: a node then publishes each sample corrected with
        the bias known before it, whichever of the two streams reached it first.
        """
        t = np.asarray(t_s, dtype=float)
        if not np.all(np.isfinite(t)):
            raise LctFfError('bias_at: t_s must be finite')
        i = np.searchsorted(self.t_update_s, t, side='left') - 1
        table = np.vstack([self.initial_bias_rad_s[None, :], self.bias_rad_s])
        return table[i + 1]


def estimate_bias_batch(t_gyro_s, omega_cal_rad_s, t_adcs_s, q_adcs,
                        config: OnlineBiasConfig = OnlineBiasConfig()) -> BiasTrack:
    """Offline form of :class:`OnlineBiasEstimator` over whole records (same results).

    Parameters
    ----------
    t_gyro_s : array_like (N,)
        Gyro sample times (s), strictly increasing.
    omega_cal_rad_s : array_like (N, 3)
        Statically calibrated gyro rates (rad/s).
    t_adcs_s : array_like (K,)
        ADCS update times (s), strictly increasing.
    q_adcs : array_like (K, 4)
        ADCS quaternions (scalar-last).
    config : OnlineBiasConfig
    """
    t = np.asarray(t_gyro_s, dtype=float)
    w = as_vector3(omega_cal_rad_s, 'omega_cal_rad_s')
    ta = np.asarray(t_adcs_s, dtype=float)
    q = as_quaternion(q_adcs, 'q_adcs')
    if ta.ndim != 1 or q.shape != (ta.size, 4) or ta.size < 2:
        raise LctFfError(f'need t_adcs_s (K,) and q_adcs (K, 4) with K >= 2, got {ta.shape} '
                         f'and {q.shape}')
    if np.any(np.diff(ta) <= 0):
        raise LctFfError('t_adcs_s must be strictly increasing')
    rates = adcs_interval_rates(ta, q)
    means = gyro_interval_means(t, w, ta)
    samples = rates - means                                   # Eq 3, every interval at once
    k = ta.size - 1
    bias = np.empty((k, 3))
    accepted = np.zeros(k, dtype=bool)
    reasons = []
    window: deque = deque(maxlen=config.window_updates)
    current = np.array(config.initial_bias_rad_s, dtype=float)
    prev_rate = None
    for i in range(k):
        t0, t1 = ta[i], ta[i + 1]
        reason = ACCEPTED
        if t1 - t0 > config.max_interval_s:
            reason, samples[i], pr = REJECT_INTERVAL, np.nan, None
        else:
            pr = rates[i]
            if not _coverage_ok(t, t0, t1, config.max_gap_s):
                reason, samples[i] = REJECT_GAP, np.nan
            elif config.mode == 'static':
                reason = 'static mode: no online update'
            elif config.mode == 'online_limited':
                if prev_rate is None:
                    reason = REJECT_FIRST
                elif np.linalg.norm(rates[i] - prev_rate) > config.rate_change_threshold_rad_s:
                    reason = REJECT_RATE_CHANGE
        prev_rate = pr
        if reason == ACCEPTED:
            window.append(samples[i])
            current = np.mean(np.array(window), axis=0)
            accepted[i] = True
        bias[i] = current
        reasons.append(reason)
    return BiasTrack(t_update_s=ta[1:].copy(), bias_rad_s=bias, sample_rad_s=samples,
                     adcs_rate_rad_s=rates, accepted=accepted, reason=reasons,
                     initial_bias_rad_s=np.array(config.initial_bias_rad_s, dtype=float))
