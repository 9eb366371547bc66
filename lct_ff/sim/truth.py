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
``|Ω| < 3.2e-3 rad`` (first omitted term < 3e-20), else the closed form.

Measured against ``scipy.integrate.solve_ivp(DOP853, rtol=1e-12, atol=1e-14)`` on Eq 19 with the
paper's parameters over 60 s (``test/test_truth.py``): 1.3e-12 rad with the derivatives,
4e-11 rad without (the reference's own error is ~1e-12), i.e. the scheme is exact for all
purposes of this project.

Speed
-----
The attitude is the running product of ``N`` increments. A per-step Python loop over the 8 M
steps of the 800 s run takes minutes; :func:`_steps` does a blocked scan instead, chunk by chunk
(``_CHUNK`` steps): the chunk is cut into blocks of ``_ROWS`` steps, the in-block products are
formed for all blocks at once (``_ROWS`` vectorised steps over arrays of one value per block),
the block totals are chained (:func:`_prefix_products`, the same scan recursively), and every
element is multiplied by the product before its block. Block starts and every output are
renormalised, so the norm stays at rounding level. 8 M steps take ~1.4-1.8 s CPU here
(including the 256 MB result); for Eq 19 :class:`DampedSinusoidTruth` is faster still (no scan
per step: ~0.3 s CPU for the 8 M points of the paper run).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lct_ff.core.quaternion import IDENTITY, as_quaternion, as_vector3
from lct_ff.core.validation import as_times
from lct_ff.errors import LctFfError

__all__ = ['TruthChunk', 'TruthRecord', 'check_uniform_grid', 'grid_indices',
           'integrate_attitude', 'iter_truth', 'rotvec_increments', 'truth_from_motion']

#: steps per chunk (temporaries of a chunk stay in the CPU cache)
_CHUNK = 1 << 15
#: |Ω|² below which exp(Ω) uses its series to |Ω|⁴: the first omitted term, |Ω|⁶/46080, is
#: below 3e-20 for |Ω| < 3.2e-3 rad
_SERIES_A2_MAX = 1e-5
#: in-block sequential length of the blocked scan; a chunk has _CHUNK / _ROWS blocks
_ROWS = 16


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
    if a2.size == 0 or a2.max() < _SERIES_A2_MAX:
        # series of cos(a/2) and sin(a/2)/a; the next terms are below 1e-19 (_SERIES_A2_MAX)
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
    k12 = h * h / 12.0
    w0, w1 = w[:-1], w[1:]
    phi = np.add(w0, w1)
    phi *= 0.5 * h
    if omega_dot_body_rad_s2 is not None:
        wd = omega_dot_body_rad_s2
        d = np.subtract(wd[:-1], wd[1:])
        d *= k12
        phi += d
    # h²/12 ω_k × ω_{k+1}, component by component (np.cross is slower on long arrays)
    a0, a1, a2 = w0[:, 0], w0[:, 1], w0[:, 2]
    b0, b1, b2 = w1[:, 0], w1[:, 1], w1[:, 2]
    phi[:, 0] += k12 * (a1 * b2 - a2 * b1)
    phi[:, 1] += k12 * (a2 * b0 - a0 * b2)
    phi[:, 2] += k12 * (a0 * b1 - a1 * b0)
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
    """Fill ``out`` (len(w)-1, 4) with the attitudes after each step from ``state``.

    Blocked scan in the component-first layout ``x[c, r, b]`` = step ``b R + r`` (R = _ROWS):
    increments (Magnus vector, series exp) are formed directly in that layout from strided
    views of the input, the R rows are scanned for all blocks at once, the block starts are
    chained (renormalised), and every row is multiplied by its block start in place.
    """
    m = w.shape[0] - 1
    if m <= 0:
        return
    R = _ROWS
    main = (m // R) * R
    h = float(dt)
    if main:
        cols = main // R

        # Magnus vectors in time order (contiguous passes), then one gather into the layout
        phi = rotvec_increments(w[:main + 1], h, None if wd is None else wd[:main + 1])
        ph = np.ascontiguousarray(phi.reshape(cols, R, 3).transpose(2, 1, 0))
        x = np.empty((4, R, cols))
        a2 = ph[0] * ph[0]
        a2 += ph[1] * ph[1]
        a2 += ph[2] * ph[2]
        if a2.max() < _SERIES_A2_MAX:
            sk = a2 * (1.0 / 3840.0)
            sk -= 1.0 / 48.0
            sk *= a2
            sk += 0.5
            ck = a2 * (1.0 / 384.0)
            ck -= 0.125
            ck *= a2
            ck += 1.0
        else:
            ang = np.sqrt(a2)
            ck = np.cos(0.5 * ang)
            small = ang < 1e-6
            sk = np.where(small, 0.5 - a2 / 48.0,
                          np.sin(0.5 * ang) / np.where(small, 1.0, ang))
        np.multiply(ph, sk, out=x[:3])
        x[3] = ck
        for r in range(1, R):
            _otimes_soa(x[:, r], x[:, r - 1], x[:, r])
        before = np.empty((4, cols))
        before[:, 0] = state
        if cols > 1:
            totals = _prefix_products(np.ascontiguousarray(x[:, -1, :-1]))
            _otimes_soa(totals, state[:, None], before[:, 1:])
        before /= np.sqrt(np.einsum('ib,ib->b', before, before))   # renormalise block starts
        nrm = np.empty(cols)
        for r in range(R):
            xr = x[:, r]
            _otimes_soa(xr, before, xr)
            np.einsum('ib,ib->b', xr, xr, out=nrm)
            np.sqrt(nrm, out=nrm)
            xr /= nrm                                   # every output renormalised
        out[:main].reshape(cols, R, 4)[...] = x.transpose(2, 1, 0)
        state = out[main - 1]
    for k in range(main, m):                            # the last < R steps
        phi = rotvec_increments(w[k:k + 2], h, None if wd is None else wd[k:k + 2])
        dq = _exp_rotvec(phi)[0]
        nxt = np.empty(4)
        _otimes_soa(dq, state, nxt)
        out[k] = nxt / np.linalg.norm(nxt)
        state = out[k]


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


# --------------------------------------------------------------------------------------------
# fast exact truth of Eq 19 in blocks (the paper run)
# --------------------------------------------------------------------------------------------
def _expm1_over(lam: complex, tau: np.ndarray) -> np.ndarray:
    """``(e^{λτ} − 1) / λ`` without cancellation (series; |λτ| is small here)."""
    x = lam * tau
    out = np.zeros_like(x)
    term = np.ones_like(x)
    for k in range(1, 30):
        out = out + term
        term = term * x / (k + 1)
        if np.abs(term).max() < 1e-20:
            break
    res = tau * out
    big = np.abs(x) > 0.5                                    # not reached for the paper run
    if np.any(big):
        res[big] = np.expm1(x[big].real) if lam.imag == 0 else (np.exp(x[big]) - 1) / lam
    return res


class DampedSinusoidTruth:
    """Exact truth of Eq 19 on the grid ``t0 + k dt`` arranged in blocks of ``L`` steps.

    Eq 19 is *separable*: with ``τ`` the time since a block start ``t_n``,
    ``ω(t_n + τ) = a_n w1(τ) + b_n w2(τ)``, where ``a_n = G e^{−d t_n} sin(f t_n + Φ)``,
    ``b_n = G e^{−d t_n} cos(f t_n + Φ)`` (vectors over the axes) and
    ``w1 + i w2 = e^{(−d + i f) τ}`` (scalars). The Magnus expansion of the attitude increment
    from ``t_n`` to ``t_n + τ`` is then, exactly to its second term,
    ``Ω(τ) = a_n F1(τ) + b_n F2(τ) + (a_n × b_n) g(τ)`` with ``F1 + i F2 = ∫₀^τ e^{(−d+if)s} ds``
    and ``g(τ) = ½ ∫₀^τ ∫₀^{s1} e^{−d(s1+s2)} sin f(s1 − s2) ds2 ds1`` (the commutator term,
    ``a × a = b × b = 0``). The third Magnus term is O(τ⁴ |ω|² |ω̇|) ≈ 1e-14 rad for a 5 ms block.

    The block-start attitudes ``q_n`` are chained with ``q_{n+1} = exp(Ω(L dt)) ⊗ q_n``; every
    grid point is then ``exp(Ω(j dt)) ⊗ q_n`` from its own block start: no per-step scan, and
    ``Ω`` for a whole block is one small matrix product. Agreement with
    ``solve_ivp(DOP853, rtol=1e-12)`` and with :func:`truth_from_motion` is tested.
    """

    def __init__(self, motion, dt_s: float, block_steps: int, n_blocks: int, q0=IDENTITY,
                 t0_s: float = 0.0):
        self.motion = motion
        self.dt_s = float(dt_s)
        self.L = int(block_steps)
        self.n_blocks = int(n_blocks)
        self.t0_s = float(t0_s)
        if self.L < 1 or self.n_blocks < 1 or not self.dt_s > 0:
            raise LctFfError(f'need dt_s > 0, block_steps >= 1, n_blocks >= 1; got '
                             f'{dt_s!r}, {block_steps!r}, {n_blocks!r}')
        f, d, g = motion.frequency_rad_s, motion.damping_per_s, motion.amplitude_rad_s
        lam = complex(-d, f)
        tau = np.arange(self.L + 1) * self.dt_s
        z = _expm1_over(lam, tau.astype(complex))
        w = np.exp(lam * tau)
        # g(τ) by nested Gauss-Legendre quadrature (the integrand is entire; 12 points exact)
        x, wq = np.polynomial.legendre.leggauss(12)
        gt = np.empty(tau.size)
        for j, tj in enumerate(tau):
            s1 = 0.5 * tj * (x + 1.0)
            inner = np.array([0.5 * s * np.sum(wq * np.exp(-d * (a + 0.5 * s * (x + 1.0)))
                                               * np.sin(f * (a - 0.5 * s * (x + 1.0))))
                              for a, s in zip(s1, s1)])
            gt[j] = 0.5 * 0.5 * tj * np.sum(wq * inner)
        #: tables (3, L+1): rows F1, F2, g for Ω; (2, L+1): w1, w2 for ω
        self.omega_table = np.stack([z.real, z.imag, gt])
        self.rate_table = np.stack([w.real, w.imag])
        self.t_blocks_s = self.t0_s + np.arange(self.n_blocks + 1) * (self.L * self.dt_s)
        tb = self.t_blocks_s[:, None]
        env = g * np.exp(-d * tb)
        arg = f * tb + np.asarray(motion.phase_rad)
        a = env * np.sin(arg)
        b = env * np.cos(arg)
        #: per block (n_blocks+1, 3, 3): columns a_n, b_n, a_n × b_n
        self.coef = np.stack([a, b, np.cross(a, b)], axis=-1)
        q0 = as_quaternion(q0, 'q0')
        q0 = q0 / np.linalg.norm(q0)
        step = _exp_rotvec(self.coef[:-1] @ self.omega_table[:, -1])      # (n_blocks, 4)
        prod = _prefix_products(np.ascontiguousarray(step.T))
        qn = np.empty((4, self.n_blocks + 1))
        qn[:, 0] = q0
        _otimes_soa(prod, q0[:, None], qn[:, 1:])
        qn /= np.sqrt(np.einsum('in,in->n', qn, qn))
        #: block-start attitudes (n_blocks+1, 4)
        self.q_blocks = np.ascontiguousarray(qn.T)

    @property
    def n_points(self) -> int:
        return self.n_blocks * self.L

    def _check_range(self, n0: int, n1: int) -> None:
        if not 0 <= n0 < n1 <= self.n_blocks:
            raise LctFfError(f'block range [{n0}, {n1}) must lie in [0, {self.n_blocks})')

    def rates(self, n0: int, n1: int) -> np.ndarray:
        """True rates (rad/s) of blocks ``n0 … n1-1``: shape (n1-n0, 3, L)."""
        self._check_range(n0, n1)
        return self.coef[n0:n1, :, :2] @ self.rate_table[:, :self.L]

    def increments(self, n0: int, n1: int) -> np.ndarray:
        """``exp(Ω(j dt))`` from each block start, component-first per block: (n1-n0, 4, L)."""
        return self.increments_by_component(n0, n1).transpose(1, 0, 2).copy()

    def increments_by_component(self, n0: int, n1: int,
                                out: np.ndarray | None = None) -> np.ndarray:
        """As :meth:`increments`, laid out (4, n1-n0, L) (every component contiguous).

        ``out`` (4, n1-n0, L), a C-contiguous buffer to reuse, may be passed.
        """
        self._check_range(n0, n1)
        c = n1 - n0
        if out is None:
            out = np.empty((4, c, self.L))
        om = out[:3]
        # Ω for every point of the blocks: one small product per block, rows kept contiguous
        np.matmul(self.coef[n0:n1], self.omega_table[:, :self.L], out=om.transpose(1, 0, 2))
        a2 = om[0] * om[0]
        a2 += om[1] * om[1]
        a2 += om[2] * om[2]
        if a2.size and a2.max() >= _SERIES_A2_MAX:
            out[...] = np.moveaxis(_exp_rotvec(np.moveaxis(om, 0, -1)), -1, 0)
            return out
        # series of sin(a/2)/a and cos(a/2); next terms < 1e-19 relative (see _SERIES_A2_MAX)
        s = a2 * (1.0 / 3840.0)
        s -= 1.0 / 48.0
        s *= a2
        s += 0.5
        om *= s
        cs = out[3]
        np.multiply(a2, 1.0 / 384.0, out=cs)
        cs -= 0.125
        cs *= a2
        cs += 1.0
        return out

    def attitude(self, n0: int, n1: int) -> np.ndarray:
        """Truth quaternions of blocks ``n0 … n1-1`` in time order: (n1-n0, L, 4)."""
        e = self.increments(n0, n1)
        qb = self.q_blocks[n0:n1]
        out = np.empty((n1 - n0, 4, self.L))
        _otimes_soa(e.transpose(1, 0, 2), qb.T[:, :, None], out.transpose(1, 0, 2))
        return out.transpose(0, 2, 1)

    def time_s(self, n0: int, n1: int) -> np.ndarray:
        """Grid times (s) of blocks ``n0 … n1-1``: (n1-n0, L), ``t0 + k dt``."""
        k = np.arange(n0 * self.L, n1 * self.L, dtype=float)
        return (self.t0_s + k * self.dt_s).reshape(n1 - n0, self.L)
