"""Acquisition trials for the live graph: the Monte-Carlo's trials back to back as one motion.

``lct-ff bench --acquire`` runs the search pattern with the feed-forward superposed through the
real nodes (:mod:`lct_ff.bench.acquisition`). Each trial must be the trial of the same index of
``lct-ff acquire`` (:func:`lct_ff.sim.acquisition.run_acquisition`): the same beacon offset in
the field of uncertainty and the same body drift, drawn by
:func:`lct_ff.sim.acquisition.trial_draws` from the same seed. The graph is started once, so the
trials follow each other in one motion, :class:`AcquisitionTrials`:

- **Schedule.** After ``lead_s`` at rest, trial ``i`` is a *gap* of ``gap_s`` followed by its
  scored *window* of ``trial_periods`` pattern periods starting at ``window_start_s[i]``. The
  spacing is a whole number of ADCS periods (``align_hz``), so every window starts on an ADCS
  update, as a Monte-Carlo trial does (its estimate is reset at ``t = 0``).
- **Body rate.** Over trial ``i`` (its gap and window) the body turns at ``ω_i(t − t_i)`` (the
  drift of Monte-Carlo trial ``i`` at the time since its window start ``t_i``); in the first
  ``blend_s`` of the gap the rate blends from the previous trial's (or rest) with a smoothstep,
  so the rate and its derivative stay continuous (the gyro sees no step).
- **Geometry.** A Monte-Carlo trial starts at the identity attitude, with the target the
  identity and the beacon at ``Tᵀ b_fsm(β_i)``. Here the attitude at ``t_i`` is wherever the
  motion has taken it, ``q0_i`` (integrated on the node grid, as the nodes' truth streams do).
  Rotating the Monte-Carlo's lab frame by ``q0_i`` gives the same trial: the target is
  ``q0_i`` (the bench sets ``fsm_commander``'s ``target_attitude`` in the gap) and the beacon is
  ``Λ(q0_i)ᵀ Tᵀ b_fsm(β_i)`` in the lab (:meth:`AcquisitionTrials.beacon_lab_at`, read by the
  optical head), so that in the body frame, which is all the sensors and the mirror see, the
  beacon, the drift and the pointing error are those of Monte-Carlo trial ``i``
  (``Λ(δq(t) ⊗ q0) Λ(q0)ᵀ = Λ(δq(t))``). The beacon and the target switch half way through
  the gap.

:func:`trial_times` finds the acquisition time of each window in a series of in-FOV readings
with the Monte-Carlo's rule (``detect_samples`` consecutive readings above the threshold,
:func:`lct_ff.sim.acquisition.first_detection`); :func:`compare_trials` sets the live times
beside the Monte-Carlo's with their Monte-Carlo standard errors. No ROS import.
"""
from __future__ import annotations

from dataclasses import dataclass
import functools
import math

import numpy as np

from lct_ff.core.fsm import PAPER_AXIS_MAP
from lct_ff.core.quaternion import IDENTITY, _attitude_matrix
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import AcquisitionConfig, first_detection, los_fsm, trial_draws
from lct_ff.sim.truth import integrate_attitude

__all__ = ['AcquisitionTrials', 'compare_trials', 'trial_times']


def _smoothstep(x):
    """``3x² − 2x³`` on [0, 1] and its derivative in ``x``."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


@dataclass(frozen=True)
class AcquisitionTrials:
    """The Monte-Carlo's first ``n_trials`` trials as one motion of the live graph (module doc).

    Parameters
    ----------
    n_trials, seed, fou_half_angle_deg, pattern, drift_model
        As :class:`lct_ff.sim.acquisition.AcquisitionConfig` (``lct-ff acquire``'s options).
    trial_periods : int
        Pattern periods in a scored window (1: the Monte-Carlo's ``p_acquire`` horizon).
    rate_hz : float
        The node grid (gyro rate, Hz): the start attitudes are integrated on it.
    lead_s : float
        Rest before the first gap (s): the estimator has its first ADCS update by then.
    min_gap_s : float
        Shortest gap between windows (s); the spacing is rounded up to whole ADCS periods.
    align_hz : float
        ADCS rate (Hz): window starts fall on its updates.
    blend_s : float
        Length of the rate blend at the start of a gap (s), < the gap.
    axis_map : 9 ints
        Eq 10 axis map (the fsm_commander's), row-major.
    track_s : float
        Time added to each window after its pattern periods (s, >= 0): the link tracks there
        (``lct-ff bench --pat``); 0 for the acquisition windows of ``--acquire``.
    """

    n_trials: int
    seed: int = 0
    fou_half_angle_deg: float = 0.1
    pattern: str = 'spiral'
    drift_model: str = 'sinusoid'
    trial_periods: int = 1
    rate_hz: float = 200.0
    lead_s: float = 4.0
    min_gap_s: float = 0.5
    align_hz: float = 1.0
    blend_s: float = 0.2
    axis_map: tuple = tuple(int(v) for v in np.asarray(PAPER_AXIS_MAP).ravel())
    track_s: float = 0.0

    def __post_init__(self):
        n = self.n_trials
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise LctFfError(f'n_trials must be an integer >= 1, got {n!r}')
        tp = self.trial_periods
        if isinstance(tp, bool) or not isinstance(tp, (int, np.integer)) or tp < 1:
            raise LctFfError(f'trial_periods must be an integer >= 1, got {tp!r}')
        for name in ('rate_hz', 'align_hz', 'min_gap_s', 'blend_s'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise LctFfError(f'{name} must be a positive number, got {v!r}')
        if not (isinstance(self.lead_s, (int, float)) and math.isfinite(self.lead_s)
                and self.lead_s >= 0):
            raise LctFfError(f'lead_s must be a finite number >= 0, got {self.lead_s!r}')
        if not (isinstance(self.track_s, (int, float)) and math.isfinite(self.track_s)
                and 0 <= self.track_s <= 3600):
            raise LctFfError(f'track_s must be within [0, 3600] s, got {self.track_s!r}')
        if self.blend_s >= self.min_gap_s / 2:
            raise LctFfError(f'blend_s ({self.blend_s:g}) must be shorter than half the gap '
                             f'({self.min_gap_s:g} s)')
        if not (self.rate_hz / self.align_hz).is_integer():
            raise LctFfError(f'rate_hz ({self.rate_hz:g}) must be a multiple of align_hz '
                             f'({self.align_hz:g})')
        m = np.asarray(self.axis_map, float)
        if m.size != 9:
            raise LctFfError(f'axis_map must be 9 numbers, got {self.axis_map!r}')
        object.__setattr__(self, 'axis_map', tuple(int(v) for v in m.ravel()))
        object.__setattr__(self, 'n_trials', int(n))
        object.__setattr__(self, 'trial_periods', int(tp))
        _ = self.config       # validates the Monte-Carlo fields (LctFfError naming the bad one)

    # ------------------------------------------------------------------ the Monte-Carlo's draws
    @functools.cached_property
    def config(self) -> AcquisitionConfig:
        """The :class:`AcquisitionConfig` of ``lct-ff acquire`` with the same options."""
        return AcquisitionConfig(fou_half_angle_deg=self.fou_half_angle_deg,
                                 pattern=self.pattern, n_trials=self.n_trials, seed=self.seed,
                                 rate_hz=self.rate_hz, drift_model=self.drift_model,
                                 n_periods=max(3, self.trial_periods))

    @functools.cached_property
    def _draws(self):
        return trial_draws(self.config)

    @property
    def beacon_fsm_rad(self) -> np.ndarray:
        """Beacon offsets (N, 2) rad in the FOU (ex-aperture, FSM frame), per trial."""
        return self._draws[0]

    @property
    def period_s(self) -> float:
        """The search pattern's period (s)."""
        return self.config.make_pattern().period_s

    # ------------------------------------------------------------------ schedule
    @property
    def window_s(self) -> float:
        """Length of a scored window (s): ``trial_periods`` pattern periods (+ ``track_s``)."""
        return self.trial_periods * self.period_s + float(self.track_s)

    @property
    def spacing_s(self) -> float:
        """Window start to window start (s): whole ADCS periods, at least window + gap."""
        a = self.align_hz
        return math.ceil((self.window_s + self.min_gap_s) * a - 1e-9) / a

    @property
    def gap_s(self) -> float:
        return self.spacing_s - self.window_s

    @property
    def window_start_s(self) -> np.ndarray:
        """Scenario time (s) of each window start (on the ADCS grid)."""
        a = self.align_hz
        first = math.ceil((self.lead_s + self.gap_s) * a - 1e-9) / a
        return first + self.spacing_s * np.arange(self.n_trials)

    @property
    def gap_start_s(self) -> np.ndarray:
        return self.window_start_s - self.gap_s

    @property
    def switch_s(self) -> np.ndarray:
        """When the beacon and the target switch to trial ``i`` (half way through its gap)."""
        return self.window_start_s - 0.5 * self.gap_s

    @property
    def duration_s(self) -> float:
        """From scenario time 0 to the end of the last window (s)."""
        return float(self.window_start_s[-1] + self.window_s)

    # ------------------------------------------------------------------ motion protocol
    def _segment(self, t: np.ndarray) -> np.ndarray:
        """Trial index whose segment (gap + window) holds ``t`` (-1: the rest before)."""
        return np.searchsorted(self.gap_start_s, t, side='right') - 1

    def _rate(self, t: np.ndarray, trial: int):
        if trial < 0:
            return np.zeros((t.size, 3)), np.zeros((t.size, 3))
        return self._draws[1].omega(t - self.window_start_s[trial], trial)

    def _omega_both(self, t_s):
        t = np.atleast_1d(np.asarray(t_s, float)).ravel()
        w, wd = np.zeros((t.size, 3)), np.zeros((t.size, 3))
        seg = self._segment(t)
        for i in np.unique(seg):
            m = seg == i
            ti = t[m]
            wi, wdi = self._rate(ti, int(i))
            if i >= 0:
                x = (ti - self.gap_start_s[i]) / self.blend_s
                s, ds = _smoothstep(x)
                ds = np.where(x < 1.0, ds / self.blend_s, 0.0)
                wp, wdp = self._rate(ti, int(i) - 1)
                wi = (1 - s)[:, None] * wp + s[:, None] * wi
                wdi = ((1 - s)[:, None] * wdp + s[:, None] * wdi
                       + ds[:, None] * (self._rate(ti, int(i))[0] - wp))
            w[m], wd[m] = wi, wdi
        return w, wd

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        """Body rate (N, 3) rad/s at scenario times ``t_s`` (s)."""
        return self._omega_both(t_s)[0]

    def omega_dot_body_rad_s2(self, t_s) -> np.ndarray:
        """Its analytic derivative (N, 3) rad/s²."""
        return self._omega_both(t_s)[1]

    # ------------------------------------------------------------------ geometry
    @functools.cached_property
    def start_attitudes(self) -> np.ndarray:
        """``q0_i`` (N, 4): the attitude at each window start, integrated on the node grid
        from the identity at scenario time 0 (as the nodes' truth streams integrate it)."""
        n_end = int(round(self.window_start_s[-1] * self.rate_hz))
        t = np.arange(n_end + 1) / self.rate_hz
        w, wd = self._omega_both(t)
        q = integrate_attitude(t, w, IDENTITY, wd)
        k = np.rint(self.window_start_s * self.rate_hz).astype(int)
        return q[k]

    @functools.cached_property
    def beacons_lab(self) -> np.ndarray:
        """Beacon direction (N, 3) in the lab for each trial: ``Λ(q0_i)ᵀ Tᵀ b_fsm(β_i)``."""
        t_map = np.asarray(self.axis_map, float).reshape(3, 3)
        b_body = los_fsm(self.beacon_fsm_rad) @ t_map           # Tᵀ b per row
        lam = _attitude_matrix(self.start_attitudes)
        return np.einsum('nji,nj->ni', lam, b_body)

    def beacon_lab_at(self, t_s) -> np.ndarray:
        """Beacon direction (N, 3) in the lab at scenario times ``t_s``: trial ``i``'s from
        :attr:`switch_s` ``[i]`` on; before the first switch the identity boresight ``Tᵀ ẑ``."""
        t = np.atleast_1d(np.asarray(t_s, float)).ravel()
        i = np.searchsorted(self.switch_s, t, side='right') - 1
        t_map = np.asarray(self.axis_map, float).reshape(3, 3)
        rest = t_map.T @ np.array([0.0, 0.0, 1.0])
        return np.where((i >= 0)[:, None], self.beacons_lab[np.maximum(i, 0)], rest)

    def to_dict(self) -> dict:
        return {'type': 'acquisition_trials', 'n_trials': self.n_trials, 'seed': self.seed,
                'fou_half_angle_deg': self.fou_half_angle_deg, 'pattern': self.pattern,
                'drift_model': self.drift_model, 'trial_periods': self.trial_periods,
                'rate_hz': self.rate_hz, 'lead_s': self.lead_s, 'min_gap_s': self.min_gap_s,
                'align_hz': self.align_hz, 'blend_s': self.blend_s,
                'axis_map': list(self.axis_map), 'track_s': float(self.track_s)}


# --------------------------------------------------------------------------------------------
# scoring
# --------------------------------------------------------------------------------------------
def trial_times(in_fov_k: np.ndarray, k_window_start, n_window: int, rate_hz: float,
                detect_samples: int) -> np.ndarray:
    """Acquisition time (s from each window start) per trial; ``inf`` when not acquired.

    ``in_fov_k`` (K,) bool: the in-FOV flag per grid index (a missing reading is False, never
    in FOV); window ``i`` is indices ``k_window_start[i] .. + n_window − 1``. The time is that of
    the reading completing the first run of ``detect_samples`` in-FOV readings, the Monte-Carlo's
    rule (:func:`lct_ff.sim.acquisition.first_detection`), on its grid ``j / rate_hz``.
    """
    ks = np.asarray(k_window_start, np.int64)
    idx = np.arange(int(n_window))
    k = ks[:, None] + idx[None, :]
    inside = (k >= 0) & (k < in_fov_k.size)
    above = np.where(inside, np.asarray(in_fov_k, bool)[np.clip(k, 0, in_fov_k.size - 1)],
                     False)
    first = first_detection(above.T, int(detect_samples))
    return np.where(first >= 0, first / float(rate_hz), np.inf)


def _column(times: np.ndarray, limit_s: float) -> dict:
    n = times.size
    hit = times <= limit_s + 1e-9
    k = int(hit.sum())
    t = times[hit]
    return {'n_trials': n, 'n_acquired': k, 'acquisition_probability': k / n,
            'time_to_acquire_mean_s': float(t.mean()) if k else None,
            'time_to_acquire_median_s': float(np.median(t)) if k else None,
            'time_to_acquire_p90_s': float(np.percentile(t, 90)) if k else None,
            'time_to_acquire_max_s': float(t.max()) if k else None,
            'time_to_acquire_sem_s': float(t.std(ddof=1) / math.sqrt(k)) if k > 1 else None}


def compare_trials(live_s, offline_s, limit_s: float) -> dict:
    """Live and Monte-Carlo columns over the same trials, and their differences against the
    Monte-Carlo standard error of the difference.

    A trial counts as acquired when its time is at most ``limit_s`` (the window). Both columns
    are Monte-Carlo estimates with their own noise (knowledge error, QPD noise), so the
    difference has the standard error of two: for the probability the binomial
    ``√(2 p̄(1 − p̄)/n)`` (``p̄`` the pooled estimate: the two agree under the hypothesis that
    they estimate one probability), for the mean time ``√(s_l²/n_l + s_o²/n_o)``. The trials
    share their beacons and drifts, which correlates the columns positively, so these are upper
    bounds of the difference's true standard error. ``z`` is the difference in standard errors;
    ``agree`` is ``|z| <= 1`` for both ("within the Monte-Carlo standard error").
    """
    live = np.asarray(live_s, float)
    off = np.asarray(offline_s, float)
    if live.shape != off.shape or live.ndim != 1 or live.size == 0:
        raise LctFfError(f'live and offline times must be two 1-D arrays of one length, got '
                         f'{live.shape} and {off.shape}')
    a, b = _column(live, limit_s), _column(off, limit_s)
    n = live.size
    pl, po = a['acquisition_probability'], b['acquisition_probability']
    p_bar = 0.5 * (pl + po)
    se_p = math.sqrt(2.0 * p_bar * (1.0 - p_bar) / n)
    dp = pl - po
    out = {'live': a, 'offline': b,
           'probability_difference': dp, 'probability_se': se_p,
           'probability_z': (dp / se_p) if se_p > 0 else (0.0 if dp == 0 else math.inf)}
    ta, tb = a['time_to_acquire_mean_s'], b['time_to_acquire_mean_s']
    sa, sb = a['time_to_acquire_sem_s'], b['time_to_acquire_sem_s']
    if None not in (ta, tb, sa, sb):
        se_t = math.hypot(sa, sb)
        out['time_difference_s'] = ta - tb
        out['time_se_s'] = se_t
        out['time_z'] = (ta - tb) / se_t if se_t > 0 else (0.0 if ta == tb else math.inf)
    else:
        out['time_difference_s'] = out['time_se_s'] = out['time_z'] = None
    ok = np.isfinite
    hit_l, hit_o = live <= limit_s + 1e-9, off <= limit_s + 1e-9
    both = ok(live) & ok(off) & hit_l & hit_o
    d = live[both] - off[both]
    out['paired'] = {'both_acquired': int(both.sum()),
                     'same_outcome': int(np.sum(hit_l == hit_o)),
                     'time_difference_median_s': float(np.median(d)) if d.size else None,
                     'time_difference_abs_max_s': float(np.abs(d).max()) if d.size else None}
    zs = [abs(out['probability_z'])] + ([abs(out['time_z'])] if out['time_z'] is not None
                                        else [])
    out['agree'] = bool(max(zs) <= 1.0)
    out['max_abs_z'] = float(max(zs))
    return out
