"""Acquisition search patterns and their feed-forward superposition (Section II.A, Fig 1-2).

Two patterns of ref. [9] as used in Fig 1, both sampled at the FSM rate and expressed as
ex-aperture optical offsets in the FSM frame (rad, columns x, y):

- :class:`SpiralPattern`: an Archimedean spiral ``r = p φ / 2π`` traversed at constant linear
  speed (``r ∝ √t``, constant area rate), the T-PAT pattern (3.2 s for ±0.1 deg FOU);
- :class:`GridPattern`: a boustrophedon raster over the square ``±FOU``, constant speed along
  the path, the T-DAT pattern (30.2 s for ±0.1 deg FOU).

The arm (line) spacing ``p`` is the swept footprint times ``1 − overlap``: with ``p`` no wider
than the footprint every point of the field of uncertainty passes within ``p/2`` of the path.
Patterns repeat with their period (``t mod period``).

Superposition (Fig 2): the FSM command is the pattern plus the compensation angle, i.e. the
pattern minus the measured pointing error, so that the pattern is undistorted in the inertial
frame (:func:`superpose`).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from lct_ff.errors import LctFfError

#: the paper's pattern periods at ±0.1 deg FOU (Section II.A, Fig 1)
SPIRAL_PERIOD_S = 3.2
GRID_PERIOD_S = 30.2
REFERENCE_FOU_RAD = math.radians(0.1)


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be a number, got {value!r}') from None
    if not (math.isfinite(v) and v > 0.0):
        raise LctFfError(f'{name} must be finite and > 0, got {value!r}')
    return v


def _times(t_s) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    if t.ndim != 1:
        raise LctFfError(f't_s must be a scalar or 1-D array, got shape {t.shape}')
    if not np.all(np.isfinite(t)):
        raise LctFfError('t_s must be finite')
    return t


def pitch_from_footprint(footprint_rad: float, overlap: float) -> float:
    """Arm/line spacing ``p = footprint · (1 − overlap)`` (rad); ``0 <= overlap < 1``."""
    footprint = _positive('footprint_rad', footprint_rad)
    ov = float(overlap)
    if not (math.isfinite(ov) and 0.0 <= ov < 1.0):
        raise LctFfError(f'overlap must be within [0, 1), got {overlap!r}')
    return footprint * (1.0 - ov)


@dataclass(frozen=True)
class SpiralPattern:
    """Archimedean spiral from the centre out past the FOU radius (T-PAT pattern).

    The last arm ends at ``r_max = fou + pitch/2``, so that every point of the FOU disk lies
    within half a pitch of an arm (an arm ending at the FOU radius leaves a rim band up to a
    full pitch wide).

    Parameters
    ----------
    fou_half_angle_rad : float
        Radius of the field of uncertainty covered (rad), e.g. ``radians(0.1)``.
    pitch_rad : float
        Radial distance between successive arms (rad); < ``fou_half_angle_rad``.
    period_s : float
        Time to run from the centre to the rim (s); the pattern then restarts.
    """

    fou_half_angle_rad: float = REFERENCE_FOU_RAD
    pitch_rad: float = math.radians(0.03)
    period_s: float = SPIRAL_PERIOD_S

    def __post_init__(self):
        for name in ('fou_half_angle_rad', 'pitch_rad', 'period_s'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.pitch_rad >= self.fou_half_angle_rad:
            raise LctFfError(f'pitch_rad ({self.pitch_rad:g}) must be smaller than '
                             f'fou_half_angle_rad ({self.fou_half_angle_rad:g})')

    @property
    def r_max_rad(self) -> float:
        """Radius where the spiral ends: ``fou + pitch / 2`` (rad)."""
        return self.fou_half_angle_rad + 0.5 * self.pitch_rad

    @property
    def n_turns(self) -> float:
        """Number of arms from the centre to the end."""
        return self.r_max_rad / self.pitch_rad

    @property
    def speed_rad_s(self) -> float:
        """Linear scan speed (rad/s) of the constant-area-rate parametrisation."""
        return math.pi * self.r_max_rad ** 2 / (self.pitch_rad * self.period_s)

    def offset_rad(self, t_s) -> np.ndarray:
        """Offsets (rad), shape (N, 2), at times ``t_s`` (s) from the pattern start."""
        tau = np.mod(_times(t_s), self.period_s) / self.period_s
        r = self.r_max_rad * np.sqrt(tau)                   # constant area rate
        phi = 2.0 * math.pi * r / self.pitch_rad            # Archimedean: r = p φ / 2π
        return np.stack([r * np.cos(phi), r * np.sin(phi)], -1)

    def sample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """One period sampled at ``rate_hz``: ``(t_s (N,), offset_rad (N, 2))``."""
        return _sample(self, rate_hz)


@dataclass(frozen=True)
class GridPattern:
    """Boustrophedon raster over the square ``[−FOU, FOU]²`` (T-DAT pattern).

    Lines run along FSM x and step in y by at most ``pitch_rad``; the path starts at the
    ``(−FOU, −FOU)`` corner and is traversed at constant speed.
    """

    fou_half_angle_rad: float = REFERENCE_FOU_RAD
    pitch_rad: float = math.radians(0.03)
    period_s: float = GRID_PERIOD_S

    def __post_init__(self):
        for name in ('fou_half_angle_rad', 'pitch_rad', 'period_s'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        if self.pitch_rad >= 2 * self.fou_half_angle_rad:
            raise LctFfError(f'pitch_rad ({self.pitch_rad:g}) must be smaller than the FOU '
                             f'width 2*fou_half_angle_rad ({2 * self.fou_half_angle_rad:g})')
        object.__setattr__(self, '_vertices', self._build_vertices())

    @property
    def n_lines(self) -> int:
        """Number of scan lines (spacing <= pitch)."""
        return int(math.ceil(2 * self.fou_half_angle_rad / self.pitch_rad - 1e-9)) + 1

    def _build_vertices(self):
        r = self.fou_half_angle_rad
        ys = np.linspace(-r, r, self.n_lines)
        pts = []
        for k, y in enumerate(ys):
            xs = (-r, r) if k % 2 == 0 else (r, -r)
            pts += [(xs[0], y), (xs[1], y)]
        pts = np.array(pts)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        return pts, s

    @property
    def path_length_rad(self) -> float:
        return float(self._vertices[1][-1])

    @property
    def speed_rad_s(self) -> float:
        return self.path_length_rad / self.period_s

    def offset_rad(self, t_s) -> np.ndarray:
        """Offsets (rad), shape (N, 2), at times ``t_s`` (s) from the pattern start."""
        pts, s = self._vertices
        arc = np.mod(_times(t_s), self.period_s) / self.period_s * s[-1]
        return np.stack([np.interp(arc, s, pts[:, 0]), np.interp(arc, s, pts[:, 1])], -1)

    def sample(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """One period sampled at ``rate_hz``: ``(t_s (N,), offset_rad (N, 2))``."""
        return _sample(self, rate_hz)


def _sample(pattern, rate_hz: float):
    rate = _positive('rate_hz', rate_hz)
    n = max(2, int(round(pattern.period_s * rate)))
    t = np.arange(n) / rate
    return t, pattern.offset_rad(t)


def make_pattern(kind: str, fou_half_angle_rad: float, footprint_rad: float,
                 overlap: float = 0.2, period_s: float | None = None):
    """A spiral or grid for a FOU, scan footprint and overlap.

    ``period_s`` defaults to the paper's period at ±0.1 deg (3.2 s spiral, 30.2 s grid) scaled
    with the covered area, ``(FOU / 0.1 deg)²``, i.e. the same scan speed and pitch.
    """
    pitch = pitch_from_footprint(footprint_rad, overlap)
    fou = _positive('fou_half_angle_rad', fou_half_angle_rad)
    scale = (fou / REFERENCE_FOU_RAD) ** 2
    if kind == 'spiral':
        return SpiralPattern(fou, pitch, SPIRAL_PERIOD_S * scale if period_s is None
                             else period_s)
    if kind == 'grid':
        return GridPattern(fou, pitch, GRID_PERIOD_S * scale if period_s is None else period_s)
    raise LctFfError(f"pattern kind must be 'spiral' or 'grid', got {kind!r}")


def superpose(pattern_rad, pointing_error_rad, compensate: bool = True) -> np.ndarray:
    """Fig 2: FSM optical command = pattern + compensation (= pattern − pointing error).

    Both (..., 2), ex-aperture, FSM frame (rad). With ``compensate=False`` the bare pattern is
    returned, which the body drift then deforms in the inertial frame (Fig 1).
    """
    pat = np.asarray(pattern_rad, dtype=float)
    err = np.asarray(pointing_error_rad, dtype=float)
    return pat - err if compensate else np.broadcast_to(pat, np.broadcast_shapes(
        pat.shape, err.shape)).copy()


def pattern_from_params(params) -> SpiralPattern | GridPattern | None:
    """The search pattern of a ROS-style parameter dict (config/fsm.yaml), or None.

    Keys: ``pattern`` (``'none'``, ``'spiral'`` or ``'grid'``), ``fou_half_angle_deg``,
    ``pattern_footprint_deg`` (swept footprint, full angle), ``pattern_overlap`` and
    ``pattern_period_s`` (``0.0``: the paper's period scaled by the FOU area).
    """
    kind = str(params.get('pattern', 'none'))
    if kind == 'none':
        return None
    period = float(params.get('pattern_period_s', 0.0))
    return make_pattern(kind, math.radians(float(params.get('fou_half_angle_deg', 0.1))),
                        math.radians(float(params.get('pattern_footprint_deg', 0.0387939))),
                        float(params.get('pattern_overlap', 0.2)),
                        None if period == 0.0 else period)
