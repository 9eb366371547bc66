"""Motions as data: the ``scenario: motion:`` mapping of a scenario file, drawn per seed.

A mapping such as ::

    motion:
      kind: bursts            # bursts | random_walk | eq19 | sinusoids | hil
      seed: 7                 # the motion draw; --motion-seed overrides, default --seed
      freq_hz: [[0.25, 0.7], [0.25, 0.7]]
      max_rate_deg_s: 0.1
      max_accel_deg_s2: 0.4

becomes a motion object (the :class:`lct_ff.sim.scenario.Motion` protocol) through
:func:`motion_from_spec`. Every kind draws what it leaves random from ``seed``, so a seed sweep
sees a new motion each time. Unknown kinds or keys, a band with ``f_min >= f_max`` and
non-positive rates raise :class:`lct_ff.errors.LctFfError` naming the value.

Kinds and keys (defaults in brackets):

- ``bursts`` (:class:`lct_ff.sim.cases.BurstManoeuvre`): ``freq_hz`` [[0.25, 0.7],
  [0.25, 0.7]] (two sinusoid bands per axis), ``max_rate_deg_s`` [0.1],
  ``max_accel_deg_s2`` [0.4], ``burst_s`` [[40, 80]], ``hold_s`` [[5, 10]];
- ``random_walk`` (:class:`GaussMarkovRate`): ``rate_rms_deg_s`` [0.05], ``corr_time_s`` [5];
- ``eq19`` (:class:`lct_ff.sim.scenario.DampedSinusoid`): ``amplitude_rad_s`` [0.2],
  ``frequency_rad_s`` [0.1], ``phase_rad`` [drawn uniform in [0, 2π) per axis],
  ``damping_per_s`` [0.01]; a number may be given as ``[low, high]`` to draw it uniformly;
- ``sinusoids`` (Case 1, :class:`lct_ff.sim.cases.SlowSinusoids`): ``amplitude_deg_s``
  [[0.06, 0.1]], ``period_s`` [[25, 41]] (each axis draws its own), phases drawn;
- ``hil`` (:class:`lct_ff.sim.hil_experiment.HilManoeuvre`): ``max_rate_deg_s``,
  ``max_accel_deg_s2``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lct_ff.errors import LctFfError
from lct_ff.sim.hil_experiment import HilManoeuvre
from lct_ff.sim.scenario import DampedSinusoid

__all__ = ['MOTION_KINDS', 'GaussMarkovRate', 'motion_from_spec']

DEG = np.pi / 180.0

MOTION_KINDS = {
    'bursts': ('freq_hz', 'max_rate_deg_s', 'max_accel_deg_s2', 'burst_s', 'hold_s'),
    'random_walk': ('rate_rms_deg_s', 'corr_time_s'),
    'eq19': ('amplitude_rad_s', 'frequency_rad_s', 'phase_rad', 'damping_per_s'),
    'sinusoids': ('amplitude_deg_s', 'period_s'),
    'hil': ('max_rate_deg_s', 'max_accel_deg_s2'),
}


@dataclass(frozen=True)
class GaussMarkovRate:
    """A first-order Gauss-Markov body rate per axis (a "random-walk" rate with no lines):
    ``ω̇ = −ω/τ + η``, stationary RMS ``rate_rms_deg_s``, correlation time ``corr_time_s``;
    drawn on a ``grid_dt_s`` grid from ``seed`` and interpolated linearly (its derivative is
    piecewise constant)."""

    duration_s: float = 600.0
    seed: int = 0
    rate_rms_deg_s: float = 0.05
    corr_time_s: float = 5.0
    grid_dt_s: float = 0.01
    _w: np.ndarray = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self):
        for name in ('duration_s', 'rate_rms_deg_s', 'corr_time_s', 'grid_dt_s'):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise LctFfError(f'random_walk: {name} must be a positive number, got {v!r}')
            object.__setattr__(self, name, v)
        rng = np.random.default_rng(self.seed)
        n = int(np.ceil(self.duration_s / self.grid_dt_s)) + 2
        a = np.exp(-self.grid_dt_s / self.corr_time_s)
        e = rng.normal(0.0, self.rate_rms_deg_s * DEG * np.sqrt(1 - a * a), (n, 3))
        w = np.empty((n, 3))
        w[0] = rng.normal(0.0, self.rate_rms_deg_s * DEG, 3)
        # lazy: scipy is slow to import; only __post_init__() needs it
        from scipy.signal import lfilter
        w[1:], _ = lfilter([1.0], [1.0, -a], e[1:], axis=0, zi=(a * w[0])[None, :])
        object.__setattr__(self, '_w', w)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        flat = np.clip(np.atleast_1d(t).ravel() / self.grid_dt_s, 0, self._w.shape[0] - 1)
        i = np.minimum(flat.astype(int), self._w.shape[0] - 2)
        f = (flat - i)[:, None]
        out = self._w[i] * (1 - f) + self._w[i + 1] * f
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (3,))


def _pos(kind, name, v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise LctFfError(f'motion {kind}: {name} must be a number, got {v!r}') from None
    if not (np.isfinite(x) and x > 0):
        raise LctFfError(f'motion {kind}: {name} must be positive, got {v!r}')
    return x


def _band(kind, name, v, *, nonneg=False) -> tuple:
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        raise LctFfError(f'motion {kind}: {name} must be [min, max], got {v!r}') from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or (lo < 0 if nonneg else lo <= 0):
        raise LctFfError(f'motion {kind}: {name} must be [min, max] of positive numbers, got '
                         f'{v!r}')
    if not lo < hi:
        raise LctFfError(f'motion {kind}: {name} needs min < max, got {v!r}')
    return lo, hi


def _draw(kind, name, v, rng, *, nonneg=False) -> float:
    """A number, or ``[low, high]`` drawn uniformly."""
    if isinstance(v, (list, tuple)):
        return float(rng.uniform(*_band(kind, name, v, nonneg=nonneg)))
    if nonneg:
        x = float(v)
        if not (np.isfinite(x) and x >= 0):
            raise LctFfError(f'motion {kind}: {name} must be >= 0, got {v!r}')
        return x
    return _pos(kind, name, v)


def motion_from_spec(spec: dict, duration_s: float, seed: int):
    """The motion of a ``motion:`` mapping (module docstring), drawn with ``seed`` (the
    mapping's own ``seed`` key is the caller's business: it decides which seed wins)."""
    if not isinstance(spec, dict):
        raise LctFfError(f'scenario motion must be a mapping, got {spec!r}')
    spec = dict(spec)
    spec.pop('seed', None)
    kind = spec.pop('kind', None)
    if kind not in MOTION_KINDS:
        raise LctFfError(f'motion kind must be one of {", ".join(MOTION_KINDS)}, got {kind!r}')
    unknown = sorted(set(spec) - set(MOTION_KINDS[kind]))
    if unknown:
        raise LctFfError(f'unknown motion key(s) {unknown} for kind {kind}; known: '
                         f'{list(MOTION_KINDS[kind])}')
    seed = int(seed)
    rng = np.random.default_rng([seed, 1907])
    if kind == 'bursts':
        # lazy: lct_ff.sim.cases loads scipy at import; only motion_from_spec() needs it
        from lct_ff.sim.cases import BurstManoeuvre
        kw = {}
        if 'freq_hz' in spec:
            bands = spec['freq_hz']
            if not (isinstance(bands, (list, tuple)) and len(bands) == 2):
                raise LctFfError(f'motion bursts: freq_hz must be two [f_min, f_max] bands, '
                                 f'got {bands!r}')
            kw['freq_hz'] = tuple(_band(kind, 'freq_hz', b) for b in bands)
        for k in ('max_rate_deg_s', 'max_accel_deg_s2'):
            if k in spec:
                kw[k] = _pos(kind, k, spec[k])
        for k in ('burst_s', 'hold_s'):
            if k in spec:
                kw[k] = _band(kind, k, spec[k])
        return BurstManoeuvre(duration_s=duration_s, seed=seed, **kw)
    if kind == 'random_walk':
        return GaussMarkovRate(duration_s=duration_s + 1.0, seed=seed,
                               **{k: _pos(kind, k, v) for k, v in spec.items()})
    if kind == 'eq19':
        amp = _draw(kind, 'amplitude_rad_s', spec.get('amplitude_rad_s', 0.2), rng)
        freq = _draw(kind, 'frequency_rad_s', spec.get('frequency_rad_s', 0.1), rng)
        damp = _draw(kind, 'damping_per_s', spec.get('damping_per_s', 0.01), rng, nonneg=True)
        phase = spec.get('phase_rad')
        phase = tuple(rng.uniform(0, 2 * np.pi, 3)) if phase is None else phase
        return DampedSinusoid(amplitude_rad_s=amp, frequency_rad_s=freq, phase_rad=phase,
                              damping_per_s=damp)
    if kind == 'sinusoids':
        # lazy: lct_ff.sim.cases loads scipy at import; only motion_from_spec() needs it
        from lct_ff.sim.cases import SlowSinusoids
        amp = spec.get('amplitude_deg_s', [0.06, 0.1])
        per = spec.get('period_s', [25.0, 41.0])
        a = [_draw(kind, 'amplitude_deg_s', amp, rng) for _ in range(3)]
        p = [_draw(kind, 'period_s', per, rng) for _ in range(3)]
        return SlowSinusoids(amplitude_deg_s=tuple(a), period_s=tuple(p),
                             phase_rad=tuple(rng.uniform(0, 2 * np.pi, 3)))
    return HilManoeuvre(duration_s=duration_s, seed=seed,
                        **{k: _pos(kind, k, v) for k, v in spec.items()})
