"""The paper's HIL experiment (Section IV.C.2, Fig 7) as a scenario, and its offline pointing.

Section IV.C: "The hexapod's initial position was set to simulate the scenario in which the
received laser spot is at the center of the QPD [...]. Dynamic maneuvers within 1 deg and with
0.1 deg/s angular velocity and 0.4 deg/s² angular acceleration are executed." With the
feed-forward on, the laser stayed inside the QPD's FOV 63.3 % of the time.

- :class:`HilManoeuvre` — that motion: a still start (spot centred), then straight
  point-to-point moves between random attitudes inside a ball of ``range_deg`` about the start,
  each a trapezoid in which the *vector* rate never exceeds ``max_rate_deg_s`` and the vector
  acceleration never exceeds ``max_accel_deg_s2`` (the bounds hold for the norm, not only per
  axis), separated by random pauses. Piecewise-linear rates, so the analytic derivative is exact.
- :func:`pointing_offline` — the optical loop offline: attitude estimates → the Eq 8-18 chain
  (:func:`lct_ff.core.fsm.feed_forward_batch`) → DAC codes applied at ``stamp + latency`` →
  the optical head (:func:`lct_ff.sim.optical_head.optical_head_batch`) → spot offset and in-FOV.
- :func:`pointing_metrics` — the ``pointing`` figures of the bench (RMS / p95 residual in µrad,
  in-FOV fraction).
- :func:`latency_price` — the same offline loop at zero latency, at given constant latencies and
  at a measured latency distribution: what a millisecond costs in µrad.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, feed_forward_batch
from lct_ff.core.quaternion import IDENTITY
from lct_ff.errors import LctFfError
from lct_ff.sim.manoeuvres import point_to_point_knots
from lct_ff.sim.optical_head import OpticalHeadConfig, optical_head_batch

DEG = np.pi / 180.0


def _pos(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be a number, got {v!r}') from None
    if not (np.isfinite(f) and f > 0):
        raise LctFfError(f'{name} must be a positive finite number, got {v!r}')
    return f


def _range(name: str, v, lo_min: float = 0.0) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        raise LctFfError(f'{name} must be (low, high), got {v!r}') from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo_min <= lo <= hi):
        raise LctFfError(f'{name} must be (low, high) with {lo_min:g} <= low <= high, got {v!r}')
    return lo, hi


@dataclass(frozen=True)
class HilManoeuvre:
    """Section IV.C HIL manoeuvres: within ``range_deg``, |ω| <= max rate, |ω̇| <= max accel.

    Parameters
    ----------
    duration_s : float
        Length of the generated sequence (s); the body rests after it.
    seed : int
        Seeds the targets and pauses (part of the scenario, not of the sensor noise).
    max_rate_deg_s, max_accel_deg_s2 : float
        Bounds on the norm of the body rate and of its derivative (0.1 deg/s, 0.4 deg/s²).
    range_deg : float
        Targets lie within this rotation angle of the start (0.9 deg: the 1 deg of the paper
        with a margin for the second-order difference between the planned rotation vector and
        the integrated attitude).
    step_deg : (float, float)
        Uniform range of the move length (deg).
    pause_s : (float, float)
        Uniform range of the pauses after each move (s).
    start_hold_s : float
        Still time at the start (spot centred on the QPD).
    """

    duration_s: float = 3600.0
    seed: int = 7
    max_rate_deg_s: float = 0.1
    max_accel_deg_s2: float = 0.4
    range_deg: float = 0.9
    step_deg: tuple = (0.1, 0.8)
    pause_s: tuple = (0.5, 2.0)
    start_hold_s: float = 2.0
    _t: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    _w: np.ndarray = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self):
        for name in ('duration_s', 'max_rate_deg_s', 'max_accel_deg_s2', 'range_deg'):
            object.__setattr__(self, name, _pos(name, getattr(self, name)))
        if self.range_deg > 5.0:
            raise LctFfError(f'range_deg must be <= 5 deg (small-angle moves), got '
                             f'{self.range_deg!r}')
        object.__setattr__(self, 'step_deg', _range('step_deg', self.step_deg, 1e-6))
        object.__setattr__(self, 'pause_s', _range('pause_s', self.pause_s))
        hold = float(self.start_hold_s)
        if not (np.isfinite(hold) and hold >= 0):
            raise LctFfError(f'start_hold_s must be >= 0, got {self.start_hold_s!r}')
        object.__setattr__(self, 'start_hold_s', hold)
        t_k, w_k = point_to_point_knots(
            np.random.default_rng(int(self.seed)), duration_s=self.duration_s,
            max_rate_deg_s=self.max_rate_deg_s, max_accel_deg_s2=self.max_accel_deg_s2,
            half_range_deg=self.range_deg, step_deg=self.step_deg, pause_s=self.pause_s,
            region='ball', start_hold_s=hold)
        object.__setattr__(self, '_t', t_k)
        object.__setattr__(self, '_w', w_k)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        """Body rate (N, 3) rad/s at ``t_s`` (piecewise linear)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float)).ravel()
        return np.column_stack([np.interp(t, self._t, self._w[:, k]) for k in range(3)])

    def omega_dot_body_rad_s2(self, t_s) -> np.ndarray:
        """Exact derivative (N, 3) rad/s² (piecewise constant; right-continuous at knots)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float)).ravel()
        slope = np.diff(self._w, axis=0) / np.maximum(np.diff(self._t), 1e-300)[:, None]
        i = np.searchsorted(self._t, t, side='right') - 1
        inside = (i >= 0) & (i < slope.shape[0])
        return np.where(inside[:, None], slope[np.clip(i, 0, slope.shape[0] - 1)], 0.0)

    def to_dict(self) -> dict:
        return {'duration_s': self.duration_s, 'seed': int(self.seed),
                'max_rate_deg_s': self.max_rate_deg_s, 'max_accel_deg_s2': self.max_accel_deg_s2,
                'range_deg': self.range_deg, 'step_deg': list(self.step_deg),
                'pause_s': list(self.pause_s), 'start_hold_s': self.start_hold_s}


# --------------------------------------------------------------------------------------------
# the optical loop offline
# --------------------------------------------------------------------------------------------
def pointing_offline(t_s, q_est, q_true, *, fsm: FsmChainConfig, head: OpticalHeadConfig,
                     latency_s=0.0, compensate: bool = True, q_target=IDENTITY,
                     noise=None, fsm_timeout_s: float | None = None) -> dict:
    """Spot offset and in-FOV of the feed-forward loop fed offline.

    Parameters
    ----------
    t_s : (N,) sample times (s): the gyro stamps the estimates carry, where the spot is read.
    q_est : (N, 4) the LCT attitude estimates (what ``fsm_commander`` receives).
    q_true : (N, 4) the true attitude at ``t_s``.
    latency_s : float or (N,) array
        Time from a sample's stamp until its command reaches the mirror (s, >= 0). ``inf`` or
        NaN marks a command never sent (withheld); the mirror holds its last command.
    compensate : bool
        Feed-forward on (the bench default) or off (the bare, centred command).
    fsm_timeout_s : float, optional
        Readings whose last command is older than this are invalid (not in FOV).

    Returns
    -------
    dict of :func:`lct_ff.sim.optical_head.optical_head_batch` arrays plus ``t_s`` and ``dac``.
    """
    t = np.asarray(t_s, float)
    lat = np.broadcast_to(np.asarray(latency_s, float), t.shape)
    if np.any(lat < 0):
        raise LctFfError('latency_s must be >= 0 (a command cannot reach the mirror before '
                         'its sample was taken)')
    cmd = feed_forward_batch(fsm, t, np.asarray(q_est, float), q_target, None,
                             compensate=compensate)
    sent = np.isfinite(lat)
    t_apply = (t + np.where(sent, lat, 0.0))[sent]
    dac = cmd.dac[sent]
    order = np.argsort(t_apply, kind='stable')
    out = optical_head_batch(head, t, q_true, t_apply[order], dac[order], noise,
                             fsm_timeout_s)
    out['t_s'] = t
    out['dac'] = cmd.dac
    return out


def pointing_metrics(result: dict, window_s=None, t_s=None) -> dict:
    """``residual_rms_urad``, ``residual_p95_urad``, ``in_fov_fraction`` over a window.

    ``result``: arrays with ``residual_rad``, ``in_fov`` (and ``t_s`` unless given). Samples
    without a valid reading count as *not* in FOV and are left out of the residual; their
    number is ``invalid``.
    """
    t = np.asarray(result['t_s'] if t_s is None else t_s, float)
    res = np.asarray(result['residual_rad'], float)
    fov = np.asarray(result['in_fov'], bool)
    sel = np.ones(t.shape, bool) if window_s is None else \
        (t >= window_s[0] - 1e-9) & (t <= window_s[1] + 1e-9)
    r = res[sel]
    ok = np.isfinite(r)
    n = int(sel.sum())
    if n == 0:
        raise LctFfError('no samples in the pointing window')
    r_ok = r[ok]
    return {'residual_rms_urad': float(np.sqrt(np.mean(r_ok ** 2)) * 1e6) if r_ok.size else None,
            'residual_p95_urad': float(np.percentile(r_ok, 95) * 1e6) if r_ok.size else None,
            'in_fov_fraction': float(np.mean(fov[sel])),
            'samples': n, 'invalid': int(n - ok.sum())}


def latency_price(t_s, q_est, q_true, *, fsm: FsmChainConfig, head: OpticalHeadConfig,
                  window_s=None, constant_ms=(0.0, 1.0, 2.0, 5.0, 10.0, 20.0),
                  measured_latency_s=None, seed: int = 0) -> dict:
    """Residual pointing at zero latency, at constant latencies and at a measured distribution.

    ``measured_latency_s``: latencies (s) measured on the bench (any length); each sample gets
    one drawn from them (seeded), so the distribution, not its order, is reproduced.
    Returns ``{'constant': [{'latency_ms', metrics...}], 'measured': metrics | None,
    'urad_per_ms': slope of the RMS residual over the constant latencies (least squares)}``.
    """
    rows = []
    for ms in constant_ms:
        m = pointing_metrics(pointing_offline(t_s, q_est, q_true, fsm=fsm, head=head,
                                              latency_s=float(ms) * 1e-3), window_s)
        rows.append({'latency_ms': float(ms)} | m)
    measured = None
    if measured_latency_s is not None and np.size(measured_latency_s):
        lat = np.asarray(measured_latency_s, float)
        lat = lat[np.isfinite(lat) & (lat >= 0)]
        draw = np.random.default_rng(seed).choice(lat, size=np.size(t_s), replace=True)
        measured = pointing_metrics(pointing_offline(t_s, q_est, q_true, fsm=fsm, head=head,
                                                     latency_s=draw), window_s)
        measured |= {'latency_median_ms': float(np.median(lat) * 1e3),
                     'latency_p99_ms': float(np.percentile(lat, 99) * 1e3)}
    x = np.array([r['latency_ms'] for r in rows])
    y = np.array([r['residual_rms_urad'] for r in rows], float)
    slope = float(np.polyfit(x, y, 1)[0]) if len(rows) >= 2 else None
    return {'constant': rows, 'measured': measured, 'urad_per_ms': slope}


# --------------------------------------------------------------------------------------------
# the headline without one chosen FOV, and what the residual is made of
# --------------------------------------------------------------------------------------------
#: FOV half-angles (mdeg, ex-aperture) of the in-FOV curve: 10 to 100 mdeg
FOV_CURVE_MDEG = (10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0)


def tracking_radius_rad(fov_half_angle_rad, threshold: float) -> np.ndarray:
    """Radius within which the noise-free sum signal ``exp(−ρ²/2σ²)``, ``σ = fov/2``, is at
    least ``threshold`` (capped at the FOV): the optical head's in-FOV test."""
    fov = np.asarray(fov_half_angle_rad, float)
    return np.minimum(fov, 0.5 * fov * np.sqrt(2.0 * np.log(1.0 / float(threshold))))


def fov_curve(residual_rad, threshold: float, half_angles_mdeg=FOV_CURVE_MDEG,
              expected: int | None = None) -> list[float]:
    """In-FOV fraction of a residual series for each FOV half-angle (noise-free QPD test).

    ``residual_rad`` (N,), NaN for an invalid reading (never in FOV); ``expected``: the number
    of readings the window should hold (missing ones count as out of FOV; default N).
    """
    r = np.asarray(residual_rad, float)
    n = r.size if expected is None else int(expected)
    if n <= 0:
        raise LctFfError('no readings for the FOV curve')
    radius = tracking_radius_rad(np.radians(np.asarray(half_angles_mdeg, float) * 1e-3),
                                 threshold)
    ok = r[np.isfinite(r)]
    return [float(np.sum(ok <= rad) / n) for rad in radius]


def pointing_budget(t_s, q_true, window_s, *, runs: dict) -> dict:
    """The residual RMS of the offline loop with each error source turned off in turn.

    ``runs``: ``{name: kwargs of pointing_offline (without t_s, q_true)}`` with a ``'full'``
    entry (every source on) and one entry per source with that source off (and ``'none'``,
    every source off: what the chain's own geometry leaves). Returns ``{'full_urad',
    'off': {name: rms_urad}, 'share_urad': {name: √(full² − off²)} (negative when turning the
    source off makes it worse)}``.
    """
    rms = {}
    for name, kw in runs.items():
        m = pointing_metrics(pointing_offline(t_s, q_true=q_true, **kw), window_s)
        rms[name] = m['residual_rms_urad']
    full = rms['full']
    share = {}
    for name, v in rms.items():
        if name in ('full', 'none') or v is None or full is None:
            continue            # no valid reading (every command withheld): nothing to split
        d = full ** 2 - v ** 2
        share[name] = float(np.sign(d) * np.sqrt(abs(d)))
    return {'full_urad': full, 'off_urad': {k: v for k, v in rms.items() if k != 'full'},
            'share_urad': share}
