"""The harmonic rate model: per axis, two damped rotating oscillators whose first components
add up to the body rate (the error-state blocks the MEKF's ``rate_model='harmonic'`` uses).

Why a module of its own: the oscillator model (its transition, its process noise, how its
states are dropped or restarted when the identified lines change) is a motion model that the
filter plugs in; keeping it apart from the filter's update and re-propagation logic keeps
each testable alone.

States of one oscillator ``h = (c, s)``: ``ḣ = [[−λ, −ω], [ω, −λ]] h + η``, ``λ = 1/τ``
(``τ`` the coherence time), the driving noise keeping the stationary variance ``σ_h²/2`` per
component. An oscillator is in one of three modes:

- ``LINE``: as above, at an identified frequency ``ω = 2π f``;
- ``WALK``: the rate-state model's random walk (``ċ = η_α``, PSD ``q_α``; ``s`` off), which
  each axis falls back to when no line is identified or the lines stop explaining the data;
- ``OFF``: states held at zero with zero covariance (the second oscillator of a walking
  axis). An axis with one line runs it beside a walk (``LINE``, ``WALK``), so that what the
  line does not explain still has a model.

Layout in the error state: oscillator ``j`` of axis ``a``, component ``k`` at
``3 + 4a + 2j + k``; the rate of axis ``a`` is ``h[4a] + h[4a + 2]``.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['LINE', 'OFF', 'WALK', 'harmonic_rate', 'mode_change', 'process_noise',
           'rate_pick', 'transition']

LINE, WALK, OFF = 'line', 'walk', 'off'


def harmonic_rate(h) -> tuple:
    """The body rate (3-tuple, rad/s) of the 12 oscillator states ``h``."""
    return (float(h[0] + h[2]), float(h[4] + h[6]), float(h[8] + h[10]))


def rate_pick() -> np.ndarray:
    """``C`` (3, 12): the rate of each axis from the oscillator states."""
    C = np.zeros((3, 12))
    for a in range(3):
        C[a, 4 * a] = C[a, 4 * a + 2] = 1.0
    return C


def transition(freqs_hz: np.ndarray, modes, dt_s: float, coherence_s: float) -> np.ndarray:
    """``Φ_hh`` (12, 12) for a step ``dt_s`` with the oscillators ``freqs_hz`` (3, 2) in
    ``modes`` (3 × 2 of :data:`LINE`, :data:`WALK`, :data:`OFF`)."""
    decay = math.exp(-dt_s / coherence_s)
    F = np.zeros((12, 12))
    for a in range(3):
        for j in range(2):
            i = 4 * a + 2 * j
            mode = modes[a][j]
            if mode == LINE:
                th = 2.0 * math.pi * float(freqs_hz[a, j]) * dt_s
                co, si = math.cos(th) * decay, math.sin(th) * decay
                F[i, i], F[i, i + 1], F[i + 1, i], F[i + 1, i + 1] = co, -si, si, co
            elif mode == WALK:
                F[i, i] = 1.0
    return F


def process_noise(modes, dt_s: float, coherence_s: float, rate_sigma_rad_s: float,
                  accel_psd_rad2_s3: float) -> np.ndarray:
    """Diagonal of ``Q_hh`` (12,): ``σ_h²/2 (1 − e^{−2 dt/τ})`` per component of a line
    (keeps its stationary variance), ``q_α dt`` on the rate of a walk, 0 when off."""
    decay = math.exp(-dt_s / coherence_s)
    q = np.zeros(12)
    vj = 0.5 * rate_sigma_rad_s ** 2 * (1.0 - decay * decay)
    for a in range(3):
        for j in range(2):
            i = 4 * a + 2 * j
            if modes[a][j] == LINE:
                q[i] = q[i + 1] = vj
            elif modes[a][j] == WALK:
                q[i] = accel_psd_rad2_s3 * dt_s
    return q


def mode_change(old_modes, new_modes, rate_sigma_rad_s: float):
    """The error-state map when an axis's oscillators change mode (or number of lines).

    Returns ``(T, add)``: the new oscillator states are ``T h`` (12×12), and ``add`` (12,) is
    the variance given to the components of a line that starts (``σ_h²/2`` each).
    An axis that changes keeps its rate (on its walk if it has one, else on its first
    oscillator's first component), so the attitude prediction does not jump; everything else
    of that axis restarts at zero. Axes that do not change map to themselves.
    """
    T = np.eye(12)
    add = np.zeros(12)
    for a in range(3):
        if tuple(old_modes[a]) == tuple(new_modes[a]):
            continue
        b = 4 * a
        T[b:b + 4, b:b + 4] = 0.0
        # the rate (c_0 + c_1) goes to the axis's walk if it has one, else to oscillator 0
        walk = [j for j in range(2) if new_modes[a][j] == WALK]
        k = b + 2 * (walk[0] if walk else 0)
        T[k, b] = T[k, b + 2] = 1.0
        for j in range(2):
            i = b + 2 * j
            if new_modes[a][j] == LINE:
                # a line's amplitude and phase are unknown when it starts (the rate kept on
                # its first component, when it has no walk, is a start, not a measured phase)
                add[i] = add[i + 1] = 0.5 * rate_sigma_rad_s ** 2
    return T, add
