"""Attitude- and pointing-error metrics of Section IV.A (Eq 20-22), RMSE over time windows.

For an estimate ``q̂`` and the truth ``q`` (scalar-last unit quaternions):

- ``ε = [Λ̃23, Λ̃31, Λ̃12]`` with ``Λ̃ = Λ(q̂) Λ(q)ᵀ = Λ(δq)``, ``δq = q̂ ⊗ q*`` (Eq 20).
- ``α = acos(u_trueᵀ û)``, ``u_true = Λ(q) r``, ``û = Λ(q̂) r`` (Eq 21-22), computed without
  ``acos`` (which loses half the digits near 0): with ``v`` the vector part of ``δq``,
  ``u_trueᵀ û = 1 − 2 |v × u_true|²``, hence ``α = 2 asin(|v × u_true|)``, exact at every
  angle (``|v × u|`` has no cancellation, unlike ``|v|² − (v·u)²``).
- ``RMSE_ε,i = √mean(ε_i²)``, ``‖RMSE_ε‖ = √Σ_i RMSE_ε,i²``, ``RMSE_α = √mean(α²)`` over each
  window ``[start, end)`` (s) of the truth grid.

Evaluation as in ``docs/reproduction-notes.md#table-2-modelling-choices``: the estimates are held
(zero-order hold: the latest estimate at or before each truth time) onto the truth grid, and every
truth point counts. The work is done chunk by chunk (:class:`ErrorAccumulator`), so memory stays
small for the 8 M point paper run. Results are in radians; :meth:`WindowErrors.to_dict` gives
degrees.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math

import numpy as np

from lct_ff.core.quaternion import as_quaternion
from lct_ff.errors import LctFfError

__all__ = ['ErrorAccumulator', 'WindowErrors', 'check_windows', 'error_vectors', 'evaluate',
           'hold_indices']

_CHUNK = 1 << 16
#: below this sin(α/2) the asin series to x⁹ is exact in float64 (next term < 1e-19 relative)
_ASIN_SERIES_MAX = 0.02


def check_windows(windows) -> dict[str, tuple[float, float]]:
    """Validate ``{name: (start_s, end_s)}`` (finite, start < end); return a plain dict."""
    if not isinstance(windows, Mapping) or not windows:
        raise LctFfError(f'windows must be a non-empty mapping name -> [start_s, end_s], '
                         f'got {windows!r}')
    out = {}
    for name, w in windows.items():
        try:
            a, b = (float(x) for x in w)
        except (TypeError, ValueError):
            raise LctFfError(f'window {name!r} must be [start_s, end_s], got {w!r}') from None
        if not (math.isfinite(a) and math.isfinite(b) and a < b):
            raise LctFfError(f'window {name!r} must have finite start < end, got {w!r}')
        out[str(name)] = (a, b)
    return out


@dataclass(frozen=True)
class WindowErrors:
    """RMSE of ε (per component and norm) and of α over one window, in radians."""

    start_s: float
    end_s: float
    n: int
    rmse_eps_rad: tuple
    rmse_eps_norm_rad: float
    rmse_alpha_rad: float

    def to_dict(self) -> dict:
        """Degrees, as the paper's Table 2."""
        d = math.degrees
        return {'start_s': self.start_s, 'end_s': self.end_s, 'n': self.n,
                'rmse_eps_deg': [d(x) for x in self.rmse_eps_rad],
                'rmse_eps_norm_deg': d(self.rmse_eps_norm_rad),
                'rmse_alpha_deg': d(self.rmse_alpha_rad)}


def _soa(q: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(q.T)


def _boresight(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``u = Λ(q) r`` (Eq 21) for component-first q (4, C); (3, C)."""
    q1, q2, q3, q4 = q
    if r[0] == 0.0 and r[1] == 0.0 and r[2] == 1.0:        # the paper's r = [0, 0, 1]
        return np.stack([2.0 * (q1 * q3 - q2 * q4), 2.0 * (q2 * q3 + q1 * q4),
                         q3 * q3 + q4 * q4 - q1 * q1 - q2 * q2])
    x, y, z = r
    # Eq 8 rows times r
    return np.stack([
        (q1 * q1 - q2 * q2 - q3 * q3 + q4 * q4) * x + 2 * (q1 * q2 + q3 * q4) * y
        + 2 * (q1 * q3 - q2 * q4) * z,
        2 * (q2 * q1 - q3 * q4) * x + (-q1 * q1 + q2 * q2 - q3 * q3 + q4 * q4) * y
        + 2 * (q2 * q3 + q1 * q4) * z,
        2 * (q3 * q1 + q2 * q4) * x + 2 * (q3 * q2 - q1 * q4) * y
        + (-q1 * q1 - q2 * q2 + q3 * q3 + q4 * q4) * z])


def _errors_soa(qe: np.ndarray, qt: np.ndarray, u: np.ndarray):
    """ε (3, C) and sin²(α/2) (C,) from component-first estimate, truth and ``u_true``."""
    e1, e2, e3, e4 = qe
    t1, t2, t3, t4 = qt
    # δq = q̂ ⊗ q* (Eq 27a with p = q*): vector q4·p + p4·q − q × p, scalar q4 p4 − q·p
    d1 = t4 * e1 - e4 * t1 + (e2 * t3 - e3 * t2)
    d2 = t4 * e2 - e4 * t2 + (e3 * t1 - e1 * t3)
    d3 = t4 * e3 - e4 * t3 + (e1 * t2 - e2 * t1)
    d4 = e4 * t4 + (e1 * t1 + e2 * t2 + e3 * t3)
    eps = np.stack([2.0 * (d2 * d3 + d1 * d4), 2.0 * (d3 * d1 + d2 * d4),
                    2.0 * (d1 * d2 + d3 * d4)])                # Eq 20
    # sin²(α/2) = |v|² − (v·u)² = |v × u|² (the cross form has no cancellation), Eq 21-22
    c1 = d2 * u[2] - d3 * u[1]
    c2 = d3 * u[0] - d1 * u[2]
    c3 = d1 * u[1] - d2 * u[0]
    return eps, c1 * c1 + c2 * c2 + c3 * c3


def _alpha_from_s2(s2: np.ndarray) -> np.ndarray:
    """``α = 2 asin(√s2)`` (rad); a series for small angles avoids the slow arcsin."""
    s = np.sqrt(s2)
    if s.size and s.max() < _ASIN_SERIES_MAX:
        # asin x = x (1 + x²/6 + 3x⁴/40 + 5x⁶/112 + 35x⁸/1152)
        poly = 35.0 / 1152.0
        for c in (5.0 / 112.0, 3.0 / 40.0, 1.0 / 6.0, 1.0):
            poly = poly * s2 + c
        return 2.0 * s * poly
    return 2.0 * np.arcsin(np.minimum(s, 1.0))


def error_vectors(q_est, q_true, r=(0.0, 0.0, 1.0)):
    """Per-sample ``ε`` (N, 3) and ``α`` (N,) in radians (Eq 20-22)."""
    qe = as_quaternion(q_est, 'q_est')
    qt = as_quaternion(q_true, 'q_true')
    qe, qt = np.broadcast_arrays(np.atleast_2d(qe), np.atleast_2d(qt))
    rr = _unit_r(r)
    qt_s = _soa(qt)
    eps, s2 = _errors_soa(_soa(qe), qt_s, _boresight(qt_s, rr))
    return eps.T, _alpha_from_s2(s2)


def _unit_r(r) -> np.ndarray:
    rr = np.asarray(r, dtype=float)
    if rr.shape != (3,) or not np.all(np.isfinite(rr)) or np.linalg.norm(rr) < 1e-12:
        raise LctFfError(f'boresight r must be a finite non-zero 3-vector, got {r!r}')
    return rr / np.linalg.norm(rr)


class ErrorAccumulator:
    """Running sums of ε² and α² per window; feed truth and held estimates chunk by chunk.

    Parameters
    ----------
    windows : mapping name -> (start_s, end_s)
        Half-open windows ``[start, end)`` of truth time (s).
    r : 3 floats
        Inertial reference direction of Eq 21 (the paper's ``[0, 0, 1]``).
    """

    def __init__(self, windows, r=(0.0, 0.0, 1.0)):
        self.windows = check_windows(windows)
        self.r = _unit_r(r)
        self._sum_eps = {k: np.zeros(3) for k in self.windows}
        self._sum_alpha = dict.fromkeys(self.windows, 0.0)
        self._n = dict.fromkeys(self.windows, 0)

    def add_soa(self, t_s: np.ndarray, q_true: np.ndarray, q_est: np.ndarray,
                u_true: np.ndarray | None = None) -> None:
        """Add a chunk: times (C,) increasing, component-first quaternions (4, C).

        ``u_true`` (3, C), the boresight of the truth, may be passed when several estimators
        are scored against the same truth chunk (it is then computed once).
        """
        if not np.all(np.isfinite(t_s)):
            raise LctFfError('ErrorAccumulator: t_s must be finite')
        if u_true is None:
            u_true = _boresight(q_true, self.r)
        eps, s2 = _errors_soa(q_est, q_true, u_true)
        alpha = _alpha_from_s2(s2)
        for k, (a, b) in self.windows.items():
            i0, i1 = np.searchsorted(t_s, [a, b], side='left')
            if i1 <= i0:
                continue
            e = eps[:, i0:i1]
            self._sum_eps[k] += np.einsum('ij,ij->i', e, e)
            al = alpha[i0:i1]
            self._sum_alpha[k] += float(al @ al)
            self._n[k] += int(i1 - i0)

    def add(self, t_s, q_true, q_est) -> None:
        """Add a chunk of truth times (C,), truth (C, 4) and held estimates (C, 4)."""
        t = np.asarray(t_s, dtype=float)
        qt = as_quaternion(q_true, 'q_true')
        qe = as_quaternion(q_est, 'q_est')
        if qt.shape != (t.size, 4) or qe.shape != (t.size, 4):
            raise LctFfError(f'q_true and q_est must have shape ({t.size}, 4), '
                             f'got {qt.shape} and {qe.shape}')
        self.add_soa(t, _soa(qt), _soa(qe))

    def result(self) -> dict[str, WindowErrors]:
        """The RMSEs per window (windows without samples raise LctFfError)."""
        out = {}
        for k, (a, b) in self.windows.items():
            n = self._n[k]
            if n == 0:
                raise LctFfError(f'window {k!r} [{a}, {b}) s holds no truth sample')
            rmse = np.sqrt(self._sum_eps[k] / n)
            out[k] = WindowErrors(start_s=a, end_s=b, n=n,
                                  rmse_eps_rad=tuple(float(x) for x in rmse),
                                  rmse_eps_norm_rad=float(np.sqrt(np.sum(rmse ** 2))),
                                  rmse_alpha_rad=float(np.sqrt(self._sum_alpha[k] / n)))
        return out


def hold_indices(t_est_s: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Zero-order hold: index of the latest estimate at or before each time (−1: none)."""
    return np.searchsorted(t_est_s, t_s, side='right') - 1


def evaluate(t_truth_s, q_truth, t_est_s, q_est, windows, r=(0.0, 0.0, 1.0),
             chunk: int = _CHUNK) -> dict[str, WindowErrors]:
    """Table 2 metrics of estimates ``(t_est_s, q_est)`` against the truth, per window.

    The estimates are held onto the truth grid (zero-order hold); truth points before the
    first estimate or where the estimate is NaN are left out (and so not counted).
    """
    t = np.asarray(t_truth_s, dtype=float)
    qt = as_quaternion(q_truth, 'q_truth')
    te = np.asarray(t_est_s, dtype=float)
    qe = np.asarray(q_est, dtype=float)
    if qt.shape != (t.size, 4):
        raise LctFfError(f'q_truth must have shape ({t.size}, 4), got {qt.shape}')
    if qe.shape != (te.size, 4):
        raise LctFfError(f'q_est must have shape ({te.size}, 4), got {qe.shape}')
    if te.size > 1 and np.any(np.diff(te) < 0):
        raise LctFfError('t_est_s must be non-decreasing')
    good = np.all(np.isfinite(qe), axis=1)
    if not good.all():
        as_quaternion(qe[good], 'q_est')
    else:
        as_quaternion(qe, 'q_est')
    qe_soa = _soa(qe)
    acc = ErrorAccumulator(windows, r)
    for a in range(0, t.size, chunk):
        b = min(t.size, a + chunk)
        j = hold_indices(te, t[a:b])
        keep = j >= 0
        keep[keep] &= good[j[keep]]
        if not keep.any():
            continue
        tt = t[a:b][keep]
        acc.add_soa(tt, _soa(qt[a:b][keep]), qe_soa[:, j[keep]])
    return acc.result()
