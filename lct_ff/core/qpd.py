"""Quadrant photodiode (QPD) read-out: spot offset from the four quadrant signals.

A QPD has four quadrants, A (+x, +y), B (−x, +y), C (−x, −y), D (+x, −y) in the sensor's
ex-aperture axes. The tracking sensor gives, per reading, the sum ``Σ = A + B + C + D`` and the
normalised differences

    dx = (A + D − B − C) / Σ,      dy = (A + B − C − D) / Σ

which do not depend on the received power. For a Gaussian spot of angular width ``σ`` (the spot
image mapped back to the sky, ex-aperture) centred at offset ``(x, y)`` the quadrant fractions
separate, ``dx = 2Φ(x/σ) − 1 = erf(x / (√2 σ))``, so the offset is recovered exactly by

    x = √2 σ erf⁻¹(dx)                                    (and y from dy)

:func:`offset_from_differences`. ``σ`` is the sensor's *calibrated* spot width (a user measures
it by scanning the spot across the QPD); an error in it is a gain error of the tracking loop,
which the integrator tolerates. Normalised differences beyond ``±max_abs_difference`` (the spot
almost wholly on one side: the read-out saturates) are clipped before the inverse.
"""
from __future__ import annotations

import math

import numpy as np

from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

#: |normalised difference| used at most in the inverse (erf⁻¹(0.999) = 2.33: 3.3 σ)
MAX_ABS_DIFFERENCE = 0.999


def normalised_differences(quadrants) -> tuple[np.ndarray, np.ndarray]:
    """``(dx, dy)`` (N, 2) and the sum (N,) of quadrant signals (N, 4) ordered A, B, C, D.

    A sum that is not positive gives NaN differences (no light: no offset).
    """
    q = np.asarray(quadrants, float).reshape(-1, 4)
    a, b, c, d = q.T
    s = a + b + c + d
    with np.errstate(invalid='ignore', divide='ignore'):
        good = s > 0
        dx = np.where(good, (a + d - b - c) / np.where(good, s, 1.0), np.nan)
        dy = np.where(good, (a + b - c - d) / np.where(good, s, 1.0), np.nan)
    return np.stack([dx, dy], -1), s


def offset_from_differences(diff, spot_sigma_rad: float,
                            max_abs_difference: float = MAX_ABS_DIFFERENCE) -> np.ndarray:
    """Spot offset (..., 2) rad from normalised differences (..., 2): ``√2 σ erf⁻¹(d)``."""
    # lazy: scipy is slow to import; only offset_from_differences() needs it
    from scipy.special import erfinv
    sigma = finite_float('spot_sigma_rad', spot_sigma_rad, positive=True)
    m = finite_float('max_abs_difference', max_abs_difference)
    if not 0.0 < m < 1.0:
        raise LctFfError(f'max_abs_difference must be within (0, 1), got {max_abs_difference!r}')
    d = np.clip(np.asarray(diff, float), -m, m)
    return math.sqrt(2.0) * sigma * erfinv(d)
