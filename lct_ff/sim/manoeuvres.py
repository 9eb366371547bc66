"""Point-to-point manoeuvres: random moves between attitudes, each a rate trapezoid.

One generator serves both hexapod motions of the paper's Section IV.C: the Case 2 moves of
Table 4 (:class:`lct_ff.sim.cases.HexapodManoeuvre`: bounds per axis, targets in a cube) and
the HIL experiment of Fig 7 (:class:`lct_ff.sim.hil_experiment.HilManoeuvre`: bounds on the
vector rate and acceleration, targets in a ball). The two differ only in the norm that the
bounds apply to and in how a target outside the region is pulled back.
"""
from __future__ import annotations

import numpy as np

DEG = np.pi / 180.0


def _max_norm(v) -> float:
    return float(np.max(np.abs(v)))


def _l2_norm(v) -> float:
    return float(np.linalg.norm(v))


def point_to_point_knots(rng, *, duration_s: float, max_rate_deg_s: float,
                         max_accel_deg_s2: float, half_range_deg: float, step_deg,
                         pause_s, region: str, start_hold_s: float = 0.0):
    """Knots ``(t_s (K,), ω_rad_s (K, 3))`` of a piecewise-linear body rate.

    From rest at the origin (after ``start_hold_s`` still), hop to random targets until
    ``duration_s``: a random direction scaled by a length drawn uniformly from ``step_deg``,
    pulled back inside the region (``region='cube'``: clipped to ``±half_range_deg`` per axis,
    with the direction and the bounds in the max-norm; ``'ball'``: scaled onto the sphere of
    radius ``half_range_deg``, direction and bounds in the 2-norm); each move a synchronised
    trapezoid (triangle when short) whose peak rate is ``max_rate_deg_s`` and ramps
    ``max_accel_deg_s2`` in that norm, followed by a pause drawn from ``pause_s``. The
    draws are taken from ``rng`` in a fixed order, so a seed fixes the manoeuvre.
    """
    norm = {'cube': _max_norm, 'ball': _l2_norm}[region]
    v, a = max_rate_deg_s, max_accel_deg_s2
    pos = np.zeros(3)
    t = float(start_hold_s)
    t_knots, w_knots = [0.0], [np.zeros(3)]
    if t > 0:
        t_knots.append(t)
        w_knots.append(np.zeros(3))
    while t < duration_s:
        direction = rng.normal(size=3)
        direction /= norm(direction)
        target = pos + direction * rng.uniform(*step_deg)
        if region == 'cube':
            target = np.clip(target, -half_range_deg, half_range_deg)
        elif np.linalg.norm(target) > half_range_deg:
            target *= half_range_deg / np.linalg.norm(target)
        d = target - pos
        dist = norm(d)
        if dist < 1e-3:
            continue
        unit = d / dist                               # the bounding axis/norm moves at ±1
        if dist >= v * v / a:                         # trapezoid: ramp, cruise, ramp
            t_ramp, t_cruise, peak = v / a, dist / v - v / a, v
        else:                                         # triangle
            t_ramp, t_cruise, peak = float(np.sqrt(dist / a)), 0.0, float(np.sqrt(dist * a))
        for dt, w in ((t_ramp, peak), (t_cruise, peak), (t_ramp, 0.0)):
            if dt > 0:
                t += dt
                t_knots.append(t)
                w_knots.append(unit * w)
        t += float(rng.uniform(*pause_s))
        t_knots.append(t)
        w_knots.append(np.zeros(3))
        pos = target
    return np.array(t_knots), np.array(w_knots) * DEG
