"""Attitude between ADCS updates: linear extrapolation (Eq 4-5) and gyro propagation (Eq 6-7).

Both estimators restart from the ADCS quaternion at every update ``t_k`` (Section III.B):

- **Linear extrapolation** (Eq 4-5): ``q̂(t) = q_k + (t − t_k)/(t_k − t_{k−1}) (q_k − q_{k−1})``,
  renormalised. Before the second update there is no ``q_{k−1}``: ``q_{−1} = q_0`` (the
  extrapolation holds ``q_0``; see ``docs/reproduction-notes.md#table-2-modelling-choices``).
  ``q_{k−1}`` is first put in the same hemisphere as ``q_k`` (``q`` and ``−q`` are one
  attitude; without this a sign flip in the ADCS stream would extrapolate through zero).
- **Quaternion propagation** (Eq 6-7): forward Euler of ``q̇ = ½ Ξ(q) ω`` with the measured rate,
  ``q ← (q + ½ Ξ(q) ω Δt) / ‖·‖`` at every gyro sample. The step to sample ``i`` uses the rate
  held from the previous sample ``i−1`` (explicit Euler) over ``Δt = t_i − t_{i−1}``, or from the
  reset time ``t_k`` for the first sample after a reset. A sample at exactly ``t_k`` returns the
  reset quaternion (the paper's ``n = 0`` output).

Batch functions (offline runs) and per-sample classes (nodes) share the same arithmetic and agree
exactly (``test/test_propagation.py`` asserts array equality). The result at a time depends only
on timestamps: events are ordered by time, a reset before a gyro sample at the same time.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from lct_ff.core.quaternion import as_quaternion, as_vector3
from lct_ff.errors import LctFfError

__all__ = ['LinearExtrapolator', 'QuaternionPropagator', 'euler_step',
           'linear_extrapolation_batch', 'quaternion_propagation_batch']


# --------------------------------------------------------------------------------------------
# shared arithmetic (per sample and batch use exactly these operations)
# --------------------------------------------------------------------------------------------
def _normalised(n1, n2, n3, n4):
    norm = np.sqrt(n1 * n1 + n2 * n2 + n3 * n3 + n4 * n4)
    return np.stack([n1 / norm, n2 / norm, n3 / norm, n4 / norm], axis=-1)


def _renormalised(q: np.ndarray) -> np.ndarray:
    return _normalised(q[..., 0], q[..., 1], q[..., 2], q[..., 3])


def euler_step(q: np.ndarray, omega_body_rad_s: np.ndarray, dt_s) -> np.ndarray:
    """One forward-Euler step of Eq 6, renormalised: ``(q + ½ Ξ(q) ω Δt) / ‖·‖``.

    Unchecked; ``q`` (..., 4) scalar-last, ``omega_body_rad_s`` (..., 3) rad/s, ``dt_s`` (...).
    """
    q1, q2, q3, q4 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    w1, w2, w3 = omega_body_rad_s[..., 0], omega_body_rad_s[..., 1], omega_body_rad_s[..., 2]
    h = 0.5 * np.asarray(dt_s, dtype=float)
    # Eq 7 rows of Ξ(q) times ω
    return _normalised(q1 + h * (q4 * w1 - q3 * w2 + q2 * w3),
                       q2 + h * (q3 * w1 + q4 * w2 - q1 * w3),
                       q3 + h * (-q2 * w1 + q1 * w2 + q4 * w3),
                       q4 + h * (-q1 * w1 - q2 * w2 - q3 * w3))


def _extrapolate(q_prev: np.ndarray, q_k: np.ndarray, frac) -> np.ndarray:
    """Eq 4 then Eq 5: ``(q_k + frac (q_k − q_prev)) / ‖·‖`` with ``q_prev`` sign-aligned."""
    dot = np.einsum('...i,...i->...', q_prev, q_k)
    q_prev = np.where((dot < 0.0)[..., None], -q_prev, q_prev)
    frac = np.asarray(frac, dtype=float)[..., None]
    n = q_k + frac * (q_k - q_prev)
    return _normalised(n[..., 0], n[..., 1], n[..., 2], n[..., 3])


def _check_adcs(t_adcs_s, q_adcs):
    t = np.atleast_1d(np.asarray(t_adcs_s, dtype=float))
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise LctFfError(f't_adcs_s must be a non-empty 1-D array of finite times (s), '
                         f'got shape {t.shape}')
    if t.size > 1 and np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0))
        raise LctFfError(f't_adcs_s must be strictly increasing; t[{i + 1}] = {t[i + 1]!r} '
                         f'follows {t[i]!r}')
    q = as_quaternion(q_adcs, 'q_adcs')
    if q.shape != (t.size, 4):
        raise LctFfError(f'q_adcs must have shape ({t.size}, 4), got {q.shape}')
    return t, _renormalised(q)


def _check_times(t_s, name):
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise LctFfError(f'{name} must be a 1-D array of finite times (s), got shape {t.shape}')
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise LctFfError(f'{name} must be non-decreasing')
    return t


# --------------------------------------------------------------------------------------------
# batch
# --------------------------------------------------------------------------------------------
def linear_extrapolation_batch(t_adcs_s, q_adcs, t_out_s) -> np.ndarray:
    """Eq 4-5 at the output times ``t_out_s`` (s) from ADCS updates; shape (M, 4).

    Each output uses the latest update ``t_k <= t``; before the second update
    ``q_{−1} = q_0``. Outputs before the first update are NaN (no estimate exists).
    """
    t_a, q_a = _check_adcs(t_adcs_s, q_adcs)
    t = _check_times(t_out_s, 't_out_s')
    k = np.searchsorted(t_a, t, side='right') - 1
    ok = k >= 0
    kk = np.maximum(k, 0)
    kp = np.maximum(kk - 1, 0)
    span = np.where(kk > 0, t_a[kk] - t_a[kp], 1.0)
    out = _extrapolate(q_a[kp], q_a[kk], (t - t_a[kk]) / span)
    out[~ok] = np.nan
    return out


def quaternion_propagation_batch(t_adcs_s, q_adcs, t_gyro_s, omega_body_rad_s) -> np.ndarray:
    """Eq 6-7 propagation at the gyro sample times, reset at every ADCS update; shape (M, 4).

    Parameters
    ----------
    t_adcs_s : (K,) strictly increasing ADCS update times (s).
    q_adcs : (K, 4) ADCS quaternions.
    t_gyro_s : (M,) non-decreasing gyro sample times (s).
    omega_body_rad_s : (M, 3) measured (calibrated) body rates (rad/s).

    Returns
    -------
    ndarray (M, 4)
        The estimate at each gyro time; NaN before the first update.
    """
    t_a, q_a = _check_adcs(t_adcs_s, q_adcs)
    t = _check_times(t_gyro_s, 't_gyro_s')
    w = as_vector3(omega_body_rad_s, 'omega_body_rad_s')
    if w.shape != (t.size, 3):
        raise LctFfError(f'omega_body_rad_s must have shape ({t.size}, 3), got {w.shape}')
    out = np.full((t.size, 4), np.nan)
    if t.size == 0:
        return out
    seg = np.searchsorted(t_a, t, side='right') - 1
    valid = np.nonzero(seg >= 0)[0]
    if valid.size == 0:
        return out
    first = valid[0]
    s = seg[first:]
    # position of every sample within its segment (segments are contiguous in time)
    starts = np.ones(s.size, dtype=bool)
    starts[1:] = s[1:] != s[:-1]
    start_idx = np.nonzero(starts)[0]
    lengths = np.diff(np.append(start_idx, s.size))
    seg_of_start = s[start_idx]
    prev_rate_idx = np.arange(first, t.size) - 1
    prev_rate_idx[prev_rate_idx < 0] = 0                   # very first sample: its own rate
    for j in range(int(lengths.max())):
        live = lengths > j
        idx = start_idx[live] + j + first                   # absolute sample indices
        if j == 0:
            state = q_a[seg_of_start[live]]
            t_state = t_a[seg_of_start[live]]
        else:
            state = out[idx - 1]
            t_state = t[idx - 1]
        dt = t[idx] - t_state
        stepped = euler_step(state, w[prev_rate_idx[idx - first]], dt)
        out[idx] = np.where((dt > 0.0)[:, None], stepped, state)
    return out


# --------------------------------------------------------------------------------------------
# per sample (nodes)
# --------------------------------------------------------------------------------------------
def _time(t_s, name='t_s') -> float:
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be a time in seconds, got {t_s!r}') from None
    if not np.isfinite(t):
        raise LctFfError(f'{name} must be finite, got {t_s!r}')
    return t


def _unit(q) -> np.ndarray:
    q = as_quaternion(q, 'q')
    if q.shape != (4,):
        raise LctFfError(f'q must have shape (4,), got {q.shape}')
    return _renormalised(q)


class LinearExtrapolator:
    """Per-sample Eq 4-5 for a node: ``reset`` at each ADCS update, ``estimate`` at any time.

    ``stale_resets`` counts updates ignored because they were not newer than the last one.
    """

    def __init__(self):
        self._t_prev = self._q_prev = None
        self._t_k = self._q_k = None
        self.stale_resets = 0

    @property
    def ready(self) -> bool:
        return self._q_k is not None

    @property
    def reset_time_s(self) -> float | None:
        return self._t_k

    def time_since_reset_s(self, t_s) -> float:
        if self._t_k is None:
            raise LctFfError('no ADCS update received yet')
        return _time(t_s) - self._t_k

    def reset(self, t_s, q) -> bool:
        """Take the ADCS update ``q`` at ``t_s``; False (and counted) when not newer."""
        t = _time(t_s)
        q = _unit(q)
        if self._t_k is not None and t <= self._t_k:
            self.stale_resets += 1
            return False
        if self._q_k is None:
            self._t_prev, self._q_prev = t, q             # q_{-1} = q_0
        else:
            self._t_prev, self._q_prev = self._t_k, self._q_k
        self._t_k, self._q_k = t, q
        return True

    def estimate(self, t_s) -> np.ndarray:
        """Eq 4-5 at ``t_s`` (s); LctFfError before the first update."""
        if self._q_k is None:
            raise LctFfError('no ADCS update received yet')
        t = _time(t_s)
        span = self._t_k - self._t_prev if self._t_k > self._t_prev else 1.0
        return _extrapolate(self._q_prev, self._q_k, (t - self._t_k) / span)


class QuaternionPropagator:
    """Per-sample Eq 6-7 for a node: ``reset`` at ADCS updates, ``propagate`` per gyro sample.

    Parameters
    ----------
    history_s : float
        Gyro samples kept (s) so that a *late* ADCS update (one stamped before gyro samples
        already processed) is applied at its own time and the newer samples re-propagated; the
        result then depends only on timestamps and equals :func:`quaternion_propagation_batch`.

    gap_s : float
        A step longer than this (s) is counted in ``gaps``: the held rate was integrated over a
        gyro outage (the arithmetic is unchanged, so batch and per-sample still agree).

    Counters: ``stale_samples`` (gyro samples older than the current state, ignored),
    ``stale_resets`` (updates older than the previous update, ignored), ``replayed_samples``,
    ``gaps``.

    ``arc_complete`` tells whether the propagator holds the gyro stream from the current
    update on: False when its first sample came after the update (a node started, or
    restarted, in the middle of an arc). Such an arc starts with one step across samples it
    never received, with one noisy rate (at the paper's noise, 0.28 deg/s per sample: a
    millidegree over tens of ms), and is not the batch propagation of the same stamps.
    """

    def __init__(self, history_s: float = 2.0, gap_s: float = 0.05):
        h = _time(history_s, 'history_s')
        if h < 0:
            raise LctFfError(f'history_s must be >= 0, got {history_s!r}')
        g = _time(gap_s, 'gap_s')
        if g <= 0:
            raise LctFfError(f'gap_s must be > 0, got {gap_s!r}')
        self.history_s = h
        self.gap_s = g
        self.gaps = 0
        self._q = None
        self._t = None
        self._t_reset = None
        self._omega = None
        self._hist: deque = deque()
        self._dropped = None         # rate of the newest sample dropped from the history
        self.stale_samples = 0
        self.stale_resets = 0
        self.replayed_samples = 0
        #: the estimates (x, y, z, w) of the samples the last ``reset`` propagated again, in
        #: stamp order: a node that could not publish them before (no update yet) can now
        self.replayed: list[np.ndarray] = []
        self._first_sample_t = None  # time (s) of the first gyro sample this instance took

    @property
    def ready(self) -> bool:
        return self._q is not None

    @property
    def attitude(self) -> np.ndarray | None:
        """The current estimate (copy), None before the first update."""
        return None if self._q is None else self._q.copy()

    @property
    def time_s(self) -> float | None:
        """Time (s) of the current estimate."""
        return self._t

    @property
    def reset_time_s(self) -> float | None:
        return self._t_reset

    @property
    def arc_complete(self) -> bool:
        """True when a gyro sample at or before the current update was taken (see above)."""
        return (self._t_reset is not None and self._first_sample_t is not None
                and self._first_sample_t <= self._t_reset)

    @property
    def time_since_reset_s(self) -> float | None:
        """``time_s − t_k``: how long the estimate has run on the gyro alone."""
        return None if self._t is None else self._t - self._t_reset

    def reset(self, t_s, q) -> bool:
        """Restart from the ADCS quaternion ``q`` at ``t_s``; False when older than the last one.

        Buffered gyro samples stamped at or after ``t_s`` are propagated again from it; their
        estimates are in :attr:`replayed`.
        """
        t = _time(t_s)
        q = _unit(q)
        if self._t_reset is not None and t < self._t_reset:
            self.stale_resets += 1
            return False
        # the rate for the first step: the latest sample stamped before t (batch: ω[i-1])
        held = self._dropped
        replay = []
        for ts, w in self._hist:
            if ts < t:
                held = w
            else:
                replay.append((ts, w))
        self._q, self._t, self._t_reset, self._omega = q, t, t, held
        self.replayed = []
        for ts, w in replay:
            self._advance(ts, w)
            self.replayed_samples += 1
            self.replayed.append(self._q.copy())
        return True

    def propagate(self, t_s, omega_body_rad_s) -> np.ndarray | None:
        """Take the gyro sample ``omega_body_rad_s`` (rad/s) at ``t_s``; return the estimate.

        Returns None before the first ADCS update (the rate is still held for the first step).
        A sample older than the current estimate is ignored and counted in ``stale_samples``.
        """
        t = _time(t_s)
        w = as_vector3(omega_body_rad_s, 'omega_body_rad_s')
        if w.shape != (3,):
            raise LctFfError(f'omega_body_rad_s must have shape (3,), got {w.shape}')
        w = w.copy()
        if self._t is not None and t < self._t:
            self.stale_samples += 1
            return self.attitude
        self._hist.append((t, w))
        if self._first_sample_t is None:
            self._first_sample_t = t
        while len(self._hist) > 1 and self._hist[0][0] < t - self.history_s:
            self._dropped = self._hist.popleft()[1]
        if self._q is None:
            self._omega = w
            return None
        self._advance(t, w)
        return self._q.copy()

    def _advance(self, t: float, w: np.ndarray) -> None:
        dt = t - self._t
        rate = self._omega if self._omega is not None else w
        if dt > 0.0:
            if dt > self.gap_s:
                self.gaps += 1
            self._q = euler_step(self._q, rate, dt)
        self._t = t
        self._omega = w
