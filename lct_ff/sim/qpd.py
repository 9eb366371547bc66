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

import numpy as np

from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

#: true spot width as a fraction of the FOV half-angle (default of the emulated QPD)
SPOT_SIGMA_FOV_FRACTION = 0.4


def _phi(x):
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
