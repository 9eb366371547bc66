"""Drive a per-sample estimator the way the attitude_propagator node does: each ADCS quaternion
once its stamp has come, then the gyro sample. Shared by the MEKF and the auto-estimator tests."""
from __future__ import annotations

import numpy as np


def drive(f, t, w, ta, qa, on_estimate=None) -> np.ndarray:
    """Run ``f`` (``update(t, q)``, ``propagate(t, w)``) over the record; the (N, 4) estimates,
    NaN where it gave none. ``on_estimate(i)`` is called after each sample with an estimate."""
    out = np.full((t.size, 4), np.nan)
    k = 0
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            k += 1
        q = f.propagate(t[i], w[i])
        if q is not None:
            out[i] = q
            if on_estimate is not None:
                on_estimate(i)
    return out
