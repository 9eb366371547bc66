"""Quadrant photodiode emulation: the four quadrant signals of a spot at a given offset.

The optical head (:mod:`lct_ff.sim.optical_head`) gives the spot offset on the QPD (the beacon
seen from the steered line of sight, ex-aperture rad) and the received power as the normalised
sum envelope ``S(ρ)`` (Gaussian fall-off, zero outside the field of view). This module splits
that power over the four quadrants A (+x, +y), B (−x, +y), C (−x, −y), D (+x, −y) as a
Gaussian spot of angular width ``spot_sigma_rad`` would fall on them (the fractions separate:
``P(x > 0) = Φ(x/σ)``), and adds independent noise to each quadrant, ``qpd_noise / 2`` per
quadrant so that the sum carries ``qpd_noise`` (the sum-signal noise of the acquisition
Monte-Carlo and the optical head). What a tracking controller gets is then what a real QPD
gives: the sum and the normalised differences (:func:`lct_ff.core.qpd.normalised_differences`),
whose noise grows as the power falls.

A blocked beacon (a fault the bench injects) is a received power of zero: the quadrants carry
noise only.

The true spot width is this module's; the tracking controller's read-out uses its own
calibrated value (:func:`lct_ff.core.qpd.offset_from_differences`), so a mismatch shows as a
loop-gain error rather than cancelling.
"""
from __future__ import annotations

import math

import numpy as np

from lct_ff.core.qpd import normalised_differences
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError
from lct_ff.sim.optical_head import qpd_noise_at, qpd_sum

#: true spot width as a fraction of the FOV half-angle (default of the emulated QPD)
SPOT_SIGMA_FOV_FRACTION = 0.4


def _phi(x):
    # lazy: scipy is slow to import; only _phi() needs it
    from scipy.special import ndtr
    return ndtr(x)


def quadrant_signals(offset_rad, power, spot_sigma_rad: float, qpd_noise: float = 0.0,
                     noise=None) -> np.ndarray:
    """Quadrant signals (N, 4), order A, B, C, D.

    Parameters
    ----------
    offset_rad : (N, 2) spot offsets (rad); non-finite rows give zero power.
    power : (N,) received power (normalised, the noise-free sum), >= 0.
    spot_sigma_rad : the spot's angular width (rad), > 0.
    qpd_noise : standard deviation of the sum noise (normalised); each quadrant gets half.
    noise : (N, 4) standard normals, a :class:`numpy.random.Generator`, or None (no noise).
    """
    sigma = finite_float('spot_sigma_rad', spot_sigma_rad, positive=True)
    sn = finite_float('qpd_noise', qpd_noise)
    if sn < 0:
        raise LctFfError(f'qpd_noise must be >= 0, got {qpd_noise!r}')
    off = np.asarray(offset_rad, float).reshape(-1, 2)
    p = np.broadcast_to(np.asarray(power, float), off.shape[:1]).copy()
    bad = ~np.all(np.isfinite(off), axis=1) | ~np.isfinite(p)
    p[bad] = 0.0
    off = np.where(bad[:, None], 0.0, off)
    fx, fy = _phi(off[:, 0] / sigma), _phi(off[:, 1] / sigma)
    q = p[:, None] * np.stack([fx * fy, (1 - fx) * fy, (1 - fx) * (1 - fy), fx * (1 - fy)], -1)
    if sn > 0 and noise is not None:
        z = noise.standard_normal(q.shape) if isinstance(noise, np.random.Generator) \
            else np.asarray(noise, float).reshape(q.shape)
        q = q + 0.5 * sn * z
    return q


#: an orthonormal basis (4, 3) of the quadrant noises that leave the sum unchanged (Helmert)
_ZERO_SUM_BASIS = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [0.0, -2.0, 1.0],
                            [0.0, 0.0, -3.0]]) / np.array([math.sqrt(2.0), math.sqrt(6.0),
                                                            math.sqrt(12.0)])


def quadrants_with_sum_noise(offset_rad, power, spot_sigma_rad: float, qpd_noise: float,
                             sum_normals, zero_sum_normals) -> np.ndarray:
    """Quadrant signals (N, 4) whose sum is exactly ``power + qpd_noise · sum_normals``.

    The optical head already draws the sum-signal noise (one standard normal per reading,
    :func:`lct_ff.sim.optical_head.qpd_noise_at`); the quadrants split it evenly and add three
    zero-sum components (``zero_sum_normals`` (N, 3)) so that each quadrant carries
    ``qpd_noise / 2``, as in :func:`quadrant_signals`, and the published sum is unchanged.
    """
    q = quadrant_signals(offset_rad, power, spot_sigma_rad)
    sn = float(qpd_noise)
    z_s = np.asarray(sum_normals, float).reshape(-1)
    z_o = np.asarray(zero_sum_normals, float).reshape(-1, 3)
    return q + sn * (0.25 * z_s[:, None] + 0.5 * z_o @ _ZERO_SUM_BASIS.T)


def zero_sum_normals_at(seed: int, k) -> np.ndarray:
    """Standard normals (N, 3) for grid indices ``k``, deterministic in ``k`` (blocks of 1000
    from ``(seed, 'quadrants', k // 1000)``), so a node and its offline twin draw the same."""
    k = np.atleast_1d(np.asarray(k, np.int64))
    out = np.empty((k.size, 3))
    for b in np.unique(k // 1000):
        z = np.random.default_rng([int(seed), 4, int(b)]).standard_normal((1000, 3))
        m = (k // 1000) == b
        out[m] = z[k[m] % 1000]
    return out


def qpd_readout(offset_rad, residual_rad, valid, blocked, k, head, noise_seed: int,
                spot_sigma_rad: float) -> dict:
    """What the optical head's QPD gives for a batch of readings (the node's read-out).

    ``offset_rad`` (N, 2), ``residual_rad`` (N,), ``valid`` (N,) from the optical head's
    readings at grid indices ``k`` (N,); ``blocked`` (N,) bool: the beacon is blocked (no
    light). ``head`` the :class:`lct_ff.sim.optical_head.OpticalHeadConfig` (FOV, threshold,
    noise). The sum noise is the optical head's own draw for that grid index
    (:func:`lct_ff.sim.optical_head.qpd_noise_at`), so an unblocked sum equals the head's
    reading. Returns ``sum`` (N,), ``diff`` (N, 2) normalised differences (0 where the sum is
    not positive or the reading invalid: a read-out has numbers, and the topic's input gate
    refuses NaN), ``in_fov`` (N,) bool (valid and sum >= threshold).
    """
    k = np.atleast_1d(np.asarray(k, np.int64))
    valid = np.asarray(valid, bool).reshape(-1)
    blocked = np.asarray(blocked, bool).reshape(-1)
    rho = np.where(valid, np.asarray(residual_rad, float).reshape(-1), 0.0)
    power = np.where(valid & ~blocked, qpd_sum(rho, head), 0.0)
    off = np.where(valid[:, None], np.asarray(offset_rad, float).reshape(-1, 2), 0.0)
    if head.qpd_noise > 0:
        z_s, z_o = qpd_noise_at(noise_seed, k), zero_sum_normals_at(noise_seed, k)
    else:
        z_s, z_o = np.zeros(k.size), np.zeros((k.size, 3))
    q = quadrants_with_sum_noise(off, power, spot_sigma_rad, head.qpd_noise, z_s, z_o)
    diff, s = normalised_differences(q)
    s = np.where(valid, s, 0.0)
    diff = np.where(valid[:, None] & np.isfinite(diff), diff, 0.0)
    return {'sum': s, 'diff': diff, 'in_fov': valid & (s >= head.tracking_threshold)}
