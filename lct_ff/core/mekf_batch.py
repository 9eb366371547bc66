"""The MEKF over a whole record (offline runs) and its consistency metric.

:func:`mekf_batch` feeds a recorded gyro stream and ADCS stream through one
:class:`lct_ff.core.mekf.Mekf` in stamp order, exactly as a node receives them, and returns
what the filter published at each gyro sample (:class:`MekfTrack`): per-sample and batch
forms agree bit for bit (tested). :func:`nees` is the normalised estimation error squared of
such a track against a truth (the filter's consistency: its mean is the state dimension when
the covariance is right).

The batch form checks the arrays once and then calls the filter's unchecked per-sample entry
(``Mekf._propagate``) and reads its newest state in place (``Mekf._hist``, ``Mekf._ident``)
instead of the copies the public properties make: it is the filter's own driver, kept in
step with it by the per-sample = batch tests of ``test/test_mekf.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.quaternion import as_quaternion, as_vector3
from lct_ff.errors import LctFfError

__all__ = ['MekfTrack', 'mekf_batch', 'nees']


@dataclass(frozen=True)
class MekfTrack:
    """Result of :func:`mekf_batch`: the output at each gyro sample, as published then.

    Attributes
    ----------
    q : ndarray (M, 4)
        Estimate at each gyro time (NaN before the first update).
    attitude_cov_rad2 : ndarray (M, 3, 3)
        Covariance of the body-frame attitude error (NaN before the first update), with
        :attr:`MekfConfig.attitude_jitter_rad` (as :attr:`Mekf.attitude_covariance_rad2`).
    bias_rad_s : ndarray (M, 3)
        Bias estimate (measured minus true).
    bias_var_rad2_s2 : ndarray (M, 3)
        Its variances (diagonal).
    counters : dict
        The filter's counters at the end.
    """

    q: np.ndarray
    attitude_cov_rad2: np.ndarray
    bias_rad_s: np.ndarray
    bias_var_rad2_s2: np.ndarray
    counters: dict


def mekf_batch(t_gyro_s, omega_meas_rad_s, t_adcs_s, q_adcs,
               config: MekfConfig = MekfConfig()) -> MekfTrack:
    """Run a whole record through :class:`Mekf` in stamp order (same results as per sample).

    An ADCS quaternion stamped ``t_k`` is taken after every gyro sample stamped before
    ``t_k`` and before those stamped at or after it (a node receives the ADCS message of an
    instant with the gyro sample of that instant still on its way).

    Parameters
    ----------
    t_gyro_s : (M,) non-decreasing gyro stamps (s).
    omega_meas_rad_s : (M, 3) statically calibrated rates (rad/s).
    t_adcs_s : (K,) strictly increasing ADCS stamps (s).
    q_adcs : (K, 4) ADCS quaternions.
    """
    t = np.asarray(t_gyro_s, dtype=float)
    w = as_vector3(omega_meas_rad_s, 'omega_meas_rad_s')
    ta = np.asarray(t_adcs_s, dtype=float)
    qa = as_quaternion(q_adcs, 'q_adcs')
    if t.ndim != 1 or w.shape != (t.size, 3):
        raise LctFfError(f'need t_gyro_s (M,) and omega_meas_rad_s (M, 3), got {t.shape} and '
                         f'{w.shape}')
    if ta.ndim != 1 or qa.shape != (ta.size, 4):
        raise LctFfError(f'need t_adcs_s (K,) and q_adcs (K, 4), got {ta.shape} and {qa.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(ta))):
        raise LctFfError('t_gyro_s and t_adcs_s must be finite')
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise LctFfError('t_gyro_s must be non-decreasing')
    if ta.size > 1 and np.any(np.diff(ta) <= 0):
        raise LctFfError('t_adcs_s must be strictly increasing')
    f = Mekf(config)
    wl = [tuple(r) for r in w.tolist()]
    m = t.size
    q_out = np.full((m, 4), np.nan)
    cov = np.full((m, 3, 3), np.nan)
    bias = np.full((m, 3), np.nan)
    bvar = np.full((m, 3), np.nan)
    bi = np.arange(config.bias_slice.start, config.bias_slice.stop)
    first = np.searchsorted(t, ta, side='left')           # update k goes before sample first[k]
    k = 0
    for i in range(m):
        while k < ta.size and first[k] <= i:
            f.update(ta[k], qa[k])
            k += 1
        q = f._propagate(float(t[i]), wl[i])
        if q is not None:
            st = f._hist[-1].state
            q_out[i] = q
            cov[i] = f._attitude_cov(st.P)    # as Mekf.attitude_covariance_rad2
            bias[i] = st.b
            bvar[i] = st.P[bi, bi]
    while k < ta.size:
        f.update(ta[k], qa[k])
        k += 1
    counters = {name: getattr(f, name) for name in (
        'updates', 'rejected_updates', 'stale_updates', 'stale_samples', 'replayed_samples',
        'gaps', 'not_positive_definite')}
    counters['recoveries'] = f.recoveries
    counters['bias_reopenings'] = f.bias_reopenings
    if f._ident:
        counters['retunes'] = f.retunes
    if config.harmonic:
        counters['fallbacks'] = f.fallbacks
    return MekfTrack(q=q_out, attitude_cov_rad2=cov, bias_rad_s=bias, bias_var_rad2_s2=bvar,
                     counters=counters)


def nees(err_rad, cov) -> np.ndarray:
    """Normalised estimation error squared ``eᵀ P⁻¹ e`` per row.

    ``err_rad`` (N, d), ``cov`` (N, d, d).

    Rows with a non-finite covariance give NaN.
    """
    e = np.asarray(err_rad, dtype=float)
    p = np.asarray(cov, dtype=float)
    out = np.full(e.shape[0], np.nan)
    ok = np.all(np.isfinite(p.reshape(p.shape[0], -1)), axis=1) & np.all(np.isfinite(e), axis=1)
    if np.any(ok):
        x = np.linalg.solve(p[ok], e[ok][..., None])[..., 0]
        out[ok] = np.einsum('ij,ij->i', e[ok], x)
    return out
