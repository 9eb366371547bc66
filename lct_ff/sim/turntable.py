"""Turntable calibration profile of Section IV.B.1 (the static calibration procedure).

Per axis the table turns at 15, -10, 5, -2.5, 1.25 and -10 deg/s in that order, each for about
10-20 s; the last -10 deg/s run returns the table to its starting angle. Between levels the rate
changes with a constant angular acceleration (a real turntable cannot step its rate, and the
gyro's ~1 ms response lag during a step would otherwise bias the fit); the table rests at zero
rate before and after each axis, which also gives the fit zero-rate samples.

The profile satisfies the "motion" protocol of :mod:`lct_ff.sim.scenario`:
``omega_body_rad_s(t_s) -> (N, 3)`` (rad/s, body = turntable frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lct_ff.errors import LctFfError

DEG = np.pi / 180.0

#: the paper's rate sequence (deg/s), Section IV.B.1
PAPER_RATES_DEG_S = (15.0, -10.0, 5.0, -2.5, 1.25, -10.0)


@dataclass(frozen=True)
class TurntableProfile:
    """Piecewise constant-acceleration turntable profile about each axis in turn.

    Parameters
    ----------
    rates_deg_s : tuple of float
        Rate levels (deg/s) run about each axis, in order.
    hold_s : float or tuple of float
        Hold time (s) of each level. With ``return_to_start`` the last hold is computed instead
        (the value given for it is ignored) so that the net angle about each axis is zero.
    accel_deg_s2 : float
        Angular acceleration (deg/s²) of the ramps between levels.
    rest_s : float
        Zero-rate rest (s) before each axis and after the last one.
    axes : tuple of int
        Body axes (0=x, 1=y, 2=z) run in order.
    return_to_start : bool
        Choose the last hold so that each axis ends at its starting angle (the paper's final
        -10 deg/s run); it must come out positive.
    """

    rates_deg_s: tuple = PAPER_RATES_DEG_S
    hold_s: float | tuple = 15.0
    accel_deg_s2: float = 20.0
    rest_s: float = 5.0
    axes: tuple = (0, 1, 2)
    return_to_start: bool = True

    def __post_init__(self):
        rates = tuple(float(r) for r in self.rates_deg_s)
        if not rates or not all(np.isfinite(rates)) or any(r == 0.0 for r in rates):
            raise LctFfError(f'rates_deg_s must be non-empty finite non-zero rates, got '
                             f'{self.rates_deg_s!r}')
        holds = (tuple(float(h) for h in self.hold_s) if np.ndim(self.hold_s)
                 else (float(self.hold_s),) * len(rates))
        if len(holds) != len(rates) or not all(np.isfinite(h) and h > 0 for h in holds):
            raise LctFfError(f'hold_s must be a positive time or one per rate level '
                             f'({len(rates)}), got {self.hold_s!r}')
        if not (np.isfinite(self.accel_deg_s2) and self.accel_deg_s2 > 0):
            raise LctFfError(f'accel_deg_s2 must be positive, got {self.accel_deg_s2!r}')
        if not (np.isfinite(self.rest_s) and self.rest_s >= 0):
            raise LctFfError(f'rest_s must be >= 0, got {self.rest_s!r}')
        axes = tuple(int(a) for a in self.axes)
        if not axes or any(a not in (0, 1, 2) for a in axes):
            raise LctFfError(f'axes must be a non-empty sequence of 0, 1, 2, got {self.axes!r}')
        object.__setattr__(self, 'rates_deg_s', rates)
        object.__setattr__(self, 'axes', axes)
        if self.return_to_start:
            holds = holds[:-1] + (self._closing_hold(rates, holds),)
        object.__setattr__(self, 'hold_s', holds)
        t, w = self._axis_knots()
        object.__setattr__(self, '_t_axis', t)
        object.__setattr__(self, '_w_axis', w)

    def _ramp(self, r0: float, r1: float) -> float:
        return abs(r1 - r0) / self.accel_deg_s2

    def _closing_hold(self, rates, holds) -> float:
        # net angle of everything except the last hold, then hold the last rate to cancel it
        levels = (0.0,) + rates + (0.0,)
        angle = sum(0.5 * (levels[i] + levels[i + 1]) * self._ramp(levels[i], levels[i + 1])
                    for i in range(len(levels) - 1))
        angle += sum(r * h for r, h in zip(rates[:-1], holds[:-1]))
        last = -angle / rates[-1]
        if last <= 0.0:
            raise LctFfError(f'return_to_start needs the last rate {rates[-1]} deg/s to '
                             f'oppose the net angle {angle:.3f} deg; choose other rates/holds')
        return last

    def _axis_knots(self) -> tuple[np.ndarray, np.ndarray]:
        """Knot times (s) and rates (deg/s) of one axis run, rest included, starting at 0."""
        t, w = [0.0, self.rest_s], [0.0, 0.0]
        prev = 0.0
        for r, h in zip(self.rates_deg_s, self.hold_s):
            t.append(t[-1] + self._ramp(prev, r))
            w.append(r)
            t.append(t[-1] + h)
            w.append(r)
            prev = r
        t.append(t[-1] + self._ramp(prev, 0.0))
        w.append(0.0)
        return np.array(t), np.array(w)

    @property
    def axis_duration_s(self) -> float:
        """Duration (s) of one axis run (leading rest included)."""
        return float(self._t_axis[-1])

    @property
    def knot_times_s(self) -> np.ndarray:
        """All times (s) where the rate profile changes slope (the rate is linear between)."""
        return np.concatenate([self._t_axis + i * self.axis_duration_s
                               for i in range(len(self.axes))] + [[self.duration_s]])

    @property
    def duration_s(self) -> float:
        """Total duration (s): every axis run plus the final rest."""
        return self.axis_duration_s * len(self.axes) + self.rest_s

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        """Body rate (rad/s), shape ``(N, 3)`` (``(3,)`` for a scalar ``t_s``); zero outside."""
        t = np.asarray(t_s, dtype=float)
        flat = np.atleast_1d(t).ravel()
        out = np.zeros((flat.size, 3))
        seg = np.floor(flat / self.axis_duration_s).astype(np.int64)
        local = flat - seg * self.axis_duration_s
        for i, axis in enumerate(self.axes):
            m = seg == i
            out[m, axis] = np.interp(local[m], self._t_axis, self._w_axis) * DEG
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (3,))

    def angle_rad(self, t_s) -> np.ndarray:
        """Turntable angle about each axis (rad) since t = 0, shape like ``omega_body_rad_s``.

        Exact integral of the piecewise-linear rate (each axis runs alone, so the angles of the
        single-axis runs simply add).
        """
        t = np.asarray(t_s, dtype=float)
        flat = np.atleast_1d(t).ravel()
        tk, wk = self._t_axis, self._w_axis
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (wk[1:] + wk[:-1]) * np.diff(tk))])
        out = np.zeros((flat.size, 3))
        for i, axis in enumerate(self.axes):
            local = np.clip(flat - i * self.axis_duration_s, 0.0, self.axis_duration_s)
            j = np.clip(np.searchsorted(tk, local, side='right') - 1, 0, len(tk) - 2)
            dt = local - tk[j]
            slope = (wk[j + 1] - wk[j]) / np.where(tk[j + 1] > tk[j], tk[j + 1] - tk[j], 1.0)
            out[:, axis] += (cum[j] + wk[j] * dt + 0.5 * slope * dt * dt) * DEG
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (3,))
