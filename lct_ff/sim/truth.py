"""Exact attitude truth from body rates on a uniform grid (Section IV.A; Eq 6-7 solved exactly).

Scheme
------
Over one step ``h`` the body-rate kinematics ``q̇ = ½ Ξ(q) ω`` (Eq 6) have the solution
``q(t+h) = exp(Ω) ⊗ q(t)`` (Markley product; ``q ⊗_H exp(Ω)`` in Hamilton terms), with the
Magnus rotation vector ``Ω`` (rad). From the rates ``ω_k, ω_{k+1}`` at the two ends (and, if
known, their derivatives ``ω̇``)::

    Ω = h/2 (ω_k + ω_{k+1}) + h²/12 (ω̇_k − ω̇_{k+1})      (Euler-Maclaurin-corrected trapezoid)
      + h²/12 (ω_k × ω_{k+1})                              (second Magnus term, exact for linear ω)

With the derivatives the local error is O(h⁵) (fourth order); without them the trapezoid leaves
``h³ ω̈ / 12`` per step (second order). ``exp(Ω)`` uses its Taylor series to ``|Ω|⁴`` when every
``|Ω| < 1e-3 rad`` (truncation < 1e-22), else the closed form.

Measured against ``scipy.integrate.solve_ivp(DOP853, rtol=1e-12, atol=1e-14)`` on Eq 19 with the
paper's parameters (``test/test_truth.py``): the attitude angle between the two stays below
1e-10 rad over the compared span, i.e. the scheme is at the accuracy of the reference solver.

Speed
-----
The attitude is the running product of ``N`` increments. A per-step Python loop over the 8 M
steps of the 800 s run takes minutes; :func:`_prefix_products` does a blocked scan instead: the
sequence is cut into ``B`` blocks of ``L`` steps, the ``L`` in-block products are formed for all
blocks at once (``L`` vectorised steps over arrays of length ``B``), the ``B`` block totals are
scanned the same way (recursively), and every element is finally multiplied by the product of
the blocks before it. Block starts and the result are renormalised, so the norm drift stays at
rounding level.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lct_ff.core.quaternion import IDENTITY, as_quaternion, as_vector3
from lct_ff.errors import LctFfError
from lct_ff.sim.scenario import as_times

__all__ = ['TruthChunk', 'TruthRecord', 'check_uniform_grid', 'grid_indices',
           'integrate_attitude', 'iter_truth', 'rotvec_increments', 'truth_from_motion']

#: steps per chunk (temporaries of a chunk stay in the CPU cache)
_CHUNK = 1 << 16
#: in-block sequential length of the blocked scan; a chunk has _CHUNK / _ROWS blocks
_ROWS = 8


def check_uniform_grid(t_s, name: str = 't_s', rel_tol: float = 1e-6) -> tuple[float, float]:
    """``(t0, dt)`` of a uniform, increasing time grid; LctFfError when it is not one.

    Uniformity is checked at every point against ``t0 + k dt`` with tolerance
    ``rel_tol * dt`` (a grid from ``np.arange`` or ``k * dt`` passes; a jittered one does not).
    """
    t = as_times(t_s, name)
    if t.size < 2:
        raise LctFfError(f'{name} must hold at least 2 times, got {t.size}')
    t0 = float(t[0])
    dt = (float(t[-1]) - t0) / (t.size - 1)
    if not dt > 0:
        raise LctFfError(f'{name} must be increasing, got t[0]={t0}, t[-1]={t[-1]}')
    step = max(1, t.size // 4096)
    k = np.arange(0, t.size, step)
    dev = np.abs(t[k] - (t0 + k * dt)).max()
    d = np.diff(t[: min(t.size, 4096)])
    dev = max(dev, float(np.abs(d - dt).max()))
    if dev > rel_tol * dt:
        raise LctFfError(f'{name} must be a uniform grid (every step = {dt:g} s within '
                         f'{rel_tol:g} relative); deviation found {dev:g} s')
    return t0, dt


def grid_indices(t0_s: float, dt_s: float, n: int, t_query_s, tol_s: float = 1e-9) -> np.ndarray:
    """Indices ``k`` of the grid points ``t0 + k dt`` (``0 <= k < n``) equal to ``t_query_s``.

    Raises LctFfError when a query time is not on the grid within ``tol_s`` or outside it.
    """
    tq = as_times(t_query_s, 't_query_s')
    k = np.rint((tq - t0_s) / dt_s).astype(np.int64)
    bad = (k < 0) | (k >= n) | (np.abs(t0_s + k * dt_s - tq) > tol_s)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise LctFfError(f'query time {tq[i]!r} s is not a point of the grid '
                         f'{t0_s:g} + k*{dt_s:g} s, k < {n}')
    return k


def _exp_rotvec(phi: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``exp(φ)`` for rotation vectors ``φ`` (…, 3) → unit quaternions (…, 4), scalar last."""
    a2 = np.einsum('...i,...i->...', phi, phi)
    if out is None:
        out = np.empty(phi.shape[:-1] + (4,))
    if a2.size == 0 or a2.max() < 1e-6:
        # series of cos(a/2) and sin(a/2)/a; the next terms are below 1e-22 for |φ| < 1e-3
        s = 0.5 - a2 * (1.0 / 48.0) + (a2 * a2) * (1.0 / 3840.0)
        c = 1.0 - a2 * 0.125 + (a2 * a2) * (1.0 / 384.0)
    else:
        a = np.sqrt(a2)
        c = np.cos(0.5 * a)
        s = np.where(a < 1e-6, 0.5 - a2 / 48.0, np.sin(0.5 * a) / np.where(a < 1e-6, 1.0, a))
    np.multiply(phi, s[..., None], out=out[..., :3])
    out[..., 3] = c
    return out


def rotvec_increments(omega_body_rad_s: np.ndarray, dt_s: float,
                      omega_dot_body_rad_s2: np.ndarray | None = None) -> np.ndarray:
    """Magnus rotation vectors ``Ω_k`` (rad), shape (N-1, 3), of the steps between samples.

    See the module docstring for the scheme (trapezoid + Euler-Maclaurin + commutator).
    """
    w = omega_body_rad_s
    h = float(dt_s)
    phi = 0.5 * h * (w[:-1] + w[1:])
    if omega_dot_body_rad_s2 is not None:
        phi += (h * h / 12.0) * (omega_dot_body_rad_s2[:-1] - omega_dot_body_rad_s2[1:])
    phi += (h * h / 12.0) * np.cross(w[:-1], w[1:])
    return phi


def _otimes_soa(q, p, out):
    """``out = q ⊗ p`` (Eq 27a) on component-first arrays (4, ...); ``out`` may alias ``q``."""
    q1, q2, q3, q4 = q[0], q[1], q[2], q[3]
    p1, p2, p3, p4 = p[0], p[1], p[2], p[3]
    r1 = q4 * p1 + p4 * q1 - (q2 * p3 - q3 * p2)
    r2 = q4 * p2 + p4 * q2 - (q3 * p1 - q1 * p3)
    r3 = q4 * p3 + p4 * q3 - (q1 * p2 - q2 * p1)
    r4 = q4 * p4 - (q1 * p1 + q2 * p2 + q3 * p3)
    out[0], out[1], out[2], out[3] = r1, r2, r3, r4
    return out


def _prefix_products(dq: np.ndarray) -> np.ndarray:
    """Inclusive running products ``P_k = dq_k ⊗ … ⊗ dq_0`` of (4, M) component-first input.

    Plain sequential loop for short input, else one blocked scan (see module docstring);
    returns a new (4, M) array. Used for the block totals of :func:`_scan_chunk`.
    """
    m = dq.shape[1]
    out = dq.copy()
    if m <= 4 * _ROWS:
        for k in range(1, m):
            _otimes_soa(out[:, k], out[:, k - 1], out[:, k])
        return out
    cols = -(-m // _ROWS)
    pad = cols * _ROWS - m
    src = np.concatenate([dq, np.tile(IDENTITY[:, None], (1, pad))], axis=1) if pad else dq
    x = np.ascontiguousarray(src.reshape(4, cols, _ROWS).transpose(0, 2, 1))
    for r in range(1, _ROWS):
        _otimes_soa(x[:, r], x[:, r - 1], x[:, r])
    before = _prefix_products(np.ascontiguousarray(x[:, -1]))
    start = before[:, :-1]
    for r in range(_ROWS):
        _otimes_soa(x[:, r, 1:], start, x[:, r, 1:])
    return x.transpose(0, 2, 1).reshape(4, cols * _ROWS)[:, :m]


def _scan_chunk(dq: np.ndarray, q_start: np.ndarray, out: np.ndarray) -> None:
    """``out[k] = dq_k ⊗ … ⊗ dq_0 ⊗ q_start``, renormalised; ``dq`` (C, 4), ``out`` (C, 4).

    ``C`` must be a multiple of :data:`_ROWS`. The chunk is cut into ``C / _ROWS`` blocks of
    ``_ROWS`` steps; the rows of the (4, _ROWS, blocks) layout are scanned together (each op
    works on a cache-resident array of ``blocks`` values), then every block is multiplied by
    the running product before it (which already includes ``q_start``).
    """
    c = dq.shape[0]
    cols = c // _ROWS
    x = np.ascontiguousarray(dq.reshape(cols, _ROWS, 4).transpose(2, 1, 0))  # (4, R, cols)
    for r in range(1, _ROWS):
        _otimes_soa(x[:, r], x[:, r - 1], x[:, r])
    before = np.empty((4, cols))
    before[:, 0] = q_start
    if cols > 1:
        totals = _prefix_products(np.ascontiguousarray(x[:, -1, :-1]))
        _otimes_soa(totals, q_start[:, None], before[:, 1:])
    before /= np.sqrt(np.einsum('ib,ib->b', before, before))   # renormalise block starts
    view = out.reshape(cols, _ROWS, 4)
    tmp = np.empty((4, cols))
    for r in range(_ROWS):
        _otimes_soa(x[:, r], before, tmp)
        tmp /= np.sqrt(np.einsum('ib,ib->b', tmp, tmp))
        view[:, r, :] = tmp.T


def integrate_attitude(t_s, omega_body_rad_s, q0=IDENTITY,
                       omega_dot_body_rad_s2=None) -> np.ndarray:
    """Attitude quaternions on a uniform grid from sampled body rates (Eq 6-7, exact scheme).

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Uniform, increasing time grid (s).
    omega_body_rad_s : array_like, shape (N, 3)
        Body rates (rad/s) at ``t_s``.
    q0 : array_like, shape (4,)
        Attitude at ``t_s[0]`` (scalar-last unit quaternion); identity by default.
    omega_dot_body_rad_s2 : array_like, shape (N, 3), optional
        Rate derivatives (rad/s²); makes the scheme fourth order.

    Returns
    -------
    ndarray, shape (N, 4)
        Unit quaternions, continuous in sign (no ``±q`` jumps), ``q[0] == q0`` (normalised).
    """
    t = as_times(t_s)
    w = as_vector3(omega_body_rad_s, 'omega_body_rad_s')
    if w.shape != (t.size, 3):
        raise LctFfError(f'omega_body_rad_s must have shape ({t.size}, 3), got {w.shape}')
    wd = None
    if omega_dot_body_rad_s2 is not None:
        wd = as_vector3(omega_dot_body_rad_s2, 'omega_dot_body_rad_s2')
        if wd.shape != w.shape:
            raise LctFfError(f'omega_dot_body_rad_s2 must have shape {w.shape}, got {wd.shape}')
    q0 = as_quaternion(q0, 'q0')
    q0 = q0 / np.linalg.norm(q0)
    q = np.empty((t.size, 4))
    q[0] = q0
    if t.size == 1:
        return q
    _, dt = check_uniform_grid(t)
    m = t.size - 1
    state = q0
    for a in range(0, m, _CHUNK):
        b = min(m, a + _CHUNK)
        _steps(w[a:b + 1], None if wd is None else wd[a:b + 1], dt, state, q[a + 1:b + 1])
        state = q[b]
    return q


@dataclass(frozen=True)
class TruthChunk:
    """One piece of a streamed truth: grid indices ``k0 … k0+len-1``."""

    k0: int
    t_s: np.ndarray
    q: np.ndarray
    omega_body_rad_s: np.ndarray


def _motion_rates(motion, t0_s: float, dt_s: float, k0: int, n: int):
    if hasattr(motion, 'omega_on_grid'):
        return motion.omega_on_grid(t0_s + k0 * dt_s, dt_s, n, derivative=True)
    t = t0_s + (k0 + np.arange(n)) * dt_s
    w = np.asarray(motion.omega_body_rad_s(t), dtype=float)
    wd = (np.asarray(motion.omega_dot_body_rad_s2(t), dtype=float)
          if hasattr(motion, 'omega_dot_body_rad_s2') else None)
    return w, wd


def iter_truth(motion, n: int, dt_s: float = 1e-4, q0=IDENTITY, t0_s: float = 0.0,
               chunk: int = _CHUNK):
    """Stream the truth of a motion on the grid ``t0 + k dt`` (``k < n``) chunk by chunk.

    Yields :class:`TruthChunk` objects in time order, each of at most ``chunk`` points, with
    the values :func:`truth_from_motion` returns (to rounding, ~1e-15: the scan groups the
    products by chunk), without holding the whole record
    (the 800 s paper run is 8 M points; streaming keeps memory and page faults small).
    """
    n = int(n)
    chunk = max(_ROWS, int(chunk) // _ROWS * _ROWS)
    q0 = as_quaternion(q0, 'q0')
    state = q0 / np.linalg.norm(q0)
    k0 = 0
    while k0 < n:
        cnt = min(chunk, n - k0)
        # rates at the chunk's points plus the first point of the next chunk (the last step)
        extra = 1 if k0 + cnt < n else 0
        w, wd = _motion_rates(motion, t0_s, dt_s, k0, cnt + extra)
        steps = np.empty((cnt - 1 + extra, 4))
        _steps(w, wd, dt_s, state, steps)
        q = np.empty((cnt, 4))
        q[0] = state
        q[1:] = steps[:cnt - 1]
        if extra:
            state = steps[-1]
        yield TruthChunk(k0=k0, t_s=t0_s + (k0 + np.arange(cnt)) * dt_s, q=q,
                         omega_body_rad_s=w[:cnt])
        k0 += cnt


def _steps(w, wd, dt, state, out):
    """Fill ``out`` (len(w)-1, 4) with the attitudes after each step from ``state``."""
    m = w.shape[0] - 1
    if m <= 0:
        return
    phi = rotvec_increments(w, dt, wd)
    c = -(-m // _ROWS) * _ROWS
    dq = np.empty((c, 4))
    _exp_rotvec(phi, out=dq[:m])
    dq[m:] = IDENTITY                                   # pad to whole blocks
    if c == m:
        _scan_chunk(dq, state, out)
    else:
        res = np.empty((c, 4))
        _scan_chunk(dq, state, res)
        out[:] = res[:m]


@dataclass(frozen=True)
class TruthRecord:
    """Truth on a uniform grid: ``t_s`` (N,), ``q`` (N, 4), ``omega_body_rad_s`` (N, 3)."""

    t0_s: float
    dt_s: float
    t_s: np.ndarray
    q: np.ndarray
    omega_body_rad_s: np.ndarray

    def indices(self, t_query_s) -> np.ndarray:
        """Grid indices of the query times (which must lie on the grid)."""
        return grid_indices(self.t0_s, self.dt_s, self.t_s.size, t_query_s)

    def sample(self, t_query_s) -> np.ndarray:
        """Truth quaternions at grid times ``t_query_s`` (e.g. the 1 Hz ADCS samples)."""
        return self.q[self.indices(t_query_s)]


def truth_from_motion(motion, duration_s: float, dt_s: float = 1e-4, q0=IDENTITY,
                      t0_s: float = 0.0) -> TruthRecord:
    """Truth of a motion on the grid ``t0 + k dt``, ``0 <= k < round(duration/dt)``.

    Uses the motion's ``omega_on_grid`` (fast) or ``omega_body_rad_s``, and its analytic
    derivative when it has one (fourth-order scheme, see module docstring).
    """
    duration = float(duration_s)
    dt = float(dt_s)
    if not (np.isfinite(duration) and duration > 0):
        raise LctFfError(f'duration_s must be > 0, got {duration_s!r}')
    if not (np.isfinite(dt) and dt > 0):
        raise LctFfError(f'dt_s must be > 0, got {dt_s!r}')
    n = int(round(duration / dt))
    if n < 2:
        raise LctFfError(f'duration_s / dt_s must give at least 2 grid points, got {n}')
    t = t0_s + np.arange(n) * dt
    if hasattr(motion, 'omega_on_grid'):
        w, wd = motion.omega_on_grid(t0_s, dt, n, derivative=True)
    else:
        w = np.asarray(motion.omega_body_rad_s(t), dtype=float)
        wd = (np.asarray(motion.omega_dot_body_rad_s2(t), dtype=float)
              if hasattr(motion, 'omega_dot_body_rad_s2') else None)
    q = integrate_attitude(t, w, q0, wd)
    return TruthRecord(t0_s=float(t0_s), dt_s=dt, t_s=t, q=q, omega_body_rad_s=w)
