"""Pointing, acquisition and tracking (PAT): the state machine and the tracking loop of Fig 2.

Fig 2 steers the FSM in two phases. During acquisition a search pattern runs, with the
feed-forward compensation added, "until a beacon is detected"; during tracking "the control loop
is closed via the feedback from the QPD to the tracking controller", the feed-forward still
added. This module is the part between the QPD and the summing junction: it turns QPD readings
into the ex-aperture *offset* that the feed-forward chain (:class:`lct_ff.core.fsm.FsmFeedForward`)
adds to its compensation, ``θ_exa = offset − θ_err,fsm`` (the pattern's place in Fig 2).

States (:class:`PatState`) and transitions, on the normalised QPD sum signal ``S``::

    search   ──(S ≥ acquire_threshold for detect_samples readings)──►  acquired
    acquired ──(S ≥ loss_threshold for track_confirm_s)─────────────►  track
    acquired ──(S < loss_threshold)─────────────────────────────────►  search (false alarm)
    track    ──(S < loss_threshold for lost_after_s)────────────────►  lost
    any      ──(no valid reading for stale_after_s)─────────────────►  lost (stale: hold)
    lost     ──(held for lost_hold_s, readings arriving)────────────►  search (re-acquisition)

Two thresholds make the hysteresis: the sum must reach the (higher) acquisition threshold to
detect, and fall below the (lower) loss threshold to count towards a loss, so noise around one
level does not toggle the state.

- ``search``: offset = centre + pattern(t − t_start). The centre is the FOU centre (zero) at
  first, the last tracked direction after a loss; after a loss the pattern is first a spiral
  over the smaller re-acquisition area (``reacq_fou_rad``) for ``reacq_search_s``, then the
  full pattern, both around that centre.
- ``acquired``: the controller's integrator starts at the direction the beam pointed at when the
  beacon was seen (the offset applied ``loop_delay_s`` earlier) plus the measured spot offset,
  and the loop closes.
- ``track``: offset = the tracking controller's output (:class:`TrackingController`) on the
  measured spot offset; the feed-forward is added downstream (Fig 2).
- ``lost``: the offset holds (the integrator is frozen: a stale or dark QPD is never
  integrated); after ``lost_hold_s`` with readings arriving the search restarts from the last
  tracked direction. With no readings at all (a stopped stream) it stays ``lost`` and holds.

The tracking loop is designed and checked against the mirror's dynamics
(:func:`loop_margins`, :func:`design_pi`): the mirror as the second-order response the optical
head emulates (natural frequency ``mirror_bandwidth_hz``, damping ``mirror_damping``), sampled
with a zero-order hold at the QPD rate, and the loop delay (QPD read-out, transport, command
period) as whole samples. A controller whose closed loop is unstable, or whose margins are below
the minima, is refused (:class:`LctFfError` naming the gains and the bandwidth).

Pure numpy/scipy; times are explicit arguments in seconds.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import enum
import functools
import math

import numpy as np

from lct_ff.core.patterns import SpiralPattern, make_pattern
from lct_ff.core.quaternion import quat_angle
from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError

#: time comparisons tolerate this much rounding of sums of sample periods (s)
_EPS_S = 1e-9

__all__ = ['LoopMargins', 'PatMachine', 'PatOutput', 'PatSettings', 'PatState', 'QpdSample',
           'TrackingController', 'TrackingLoopSettings', 'design_pi', 'loop_margins',
           'pi_filter_batch']


class PatState(enum.IntEnum):
    """PAT state (the number is what the node publishes)."""

    SEARCH = 0
    ACQUIRED = 1
    TRACK = 2
    LOST = 3

    @property
    def label(self) -> str:
        return self.name.lower()


# --------------------------------------------------------------------------------------------
# the tracking loop: PI on the spot offset, designed for the mirror's bandwidth
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackingLoopSettings:
    """The tracking controller and the loop it closes (frozen, validated).

    Parameters
    ----------
    kp : float
        Proportional gain (rad of offset per rad of spot offset), > 0.
    ki_per_s : float
        Integral gain (1/s), > 0: ``u = x + kp e``, ``x ← x + ki T e``.
    rate_hz : float
        QPD reading (and controller update) rate (Hz), > 0.
    mirror_bandwidth_hz, mirror_damping : float
        The mirror's second-order response the loop is designed for (Hz, ζ in [0.05, 1.5]).
    loop_delay_s : float
        Delay from a QPD reading to the mirror moving on the command computed from it (s, >= 0):
        read-out, transport and the command period. Rounded up to whole samples.
    offset_limit_rad : float
        The controller output is clipped to ±this per axis (the mirror's ex-aperture range);
        a clipped output is counted and the integrator stops winding up.
    min_phase_margin_deg, min_gain_margin_db : float
        The design is refused below these margins.
    """

    # the design_pi result for the defaults (200 Hz, 100 Hz mirror, 15 ms): fc 7 Hz, PM 55°
    kp: float = 0.2
    ki_per_s: float = 44.0
    rate_hz: float = 200.0
    mirror_bandwidth_hz: float = 100.0
    mirror_damping: float = 0.7
    loop_delay_s: float = 0.015
    offset_limit_rad: float = math.radians(1.4)
    min_phase_margin_deg: float = 30.0
    min_gain_margin_db: float = 6.0

    def __post_init__(self):
        for name in ('kp', 'ki_per_s', 'rate_hz', 'mirror_bandwidth_hz', 'offset_limit_rad'):
            object.__setattr__(self, name, finite_float(name, getattr(self, name),
                                                        positive=True))
        z = finite_float('mirror_damping', self.mirror_damping)
        if not 0.05 <= z <= 1.5:
            raise LctFfError(f'mirror_damping must be within [0.05, 1.5], got '
                             f'{self.mirror_damping!r}')
        object.__setattr__(self, 'mirror_damping', z)
        d = finite_float('loop_delay_s', self.loop_delay_s)
        if not 0.0 <= d <= 1.0:
            raise LctFfError(f'loop_delay_s must be within [0, 1] s, got {self.loop_delay_s!r}')
        object.__setattr__(self, 'loop_delay_s', d)
        for name in ('min_phase_margin_deg', 'min_gain_margin_db'):
            v = finite_float(name, getattr(self, name))
            if v < 0:
                raise LctFfError(f'{name} must be >= 0, got {getattr(self, name)!r}')
            object.__setattr__(self, name, v)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def delay_samples(self) -> int:
        """Loop delay in whole samples (rounded up), at least one (a reading is used the next
        time the mirror is commanded)."""
        return max(1, int(math.ceil(self.loop_delay_s * self.rate_hz - 1e-9)))


@dataclass(frozen=True)
class LoopMargins:
    """Stability and margins of the sampled tracking loop."""

    stable: bool
    max_pole_abs: float
    phase_margin_deg: float
    crossover_hz: float
    gain_margin_db: float
    phase_crossover_hz: float

    def to_dict(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) and math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


def _mirror_discrete(s: TrackingLoopSettings):
    """ZOH discretisation of ``ω²/(s² + 2ζω s + ω²)`` at the loop rate: (num, den) in z."""
    return _zoh_mirror(s.mirror_bandwidth_hz, s.mirror_damping, s.period_s)


@functools.lru_cache(maxsize=64)
def _zoh_mirror(bw_hz: float, damping: float, period_s: float):
    # lazy: scipy is slow to import; only _zoh_mirror() needs it
    from scipy import signal
    w = 2.0 * math.pi * bw_hz
    num, den, _ = signal.cont2discrete(([w * w], [1.0, 2.0 * damping * w, w * w]), period_s,
                                       method='zoh')
    return np.atleast_1d(np.squeeze(num)), np.atleast_1d(den)


def _open_loop(s: TrackingLoopSettings):
    """Open loop ``L(z) = C(z) z^{-d} G(z)`` as polynomials in z (highest power first).

    ``C(z) = kp + ki T z / (z − 1)`` (the integrator includes the current error).
    """
    g_num, g_den = _mirror_discrete(s)
    t = s.period_s
    c_num = np.array([s.kp + s.ki_per_s * t, -s.kp])
    c_den = np.array([1.0, -1.0])
    num = np.polymul(c_num, g_num)
    den = np.polymul(np.polymul(c_den, g_den), np.r_[1.0, np.zeros(s.delay_samples)])
    # both as long as the denominator: then the coefficients are also those of z^-1 (freqz)
    return np.pad(num, (len(den) - len(num), 0)), den


def loop_margins(s: TrackingLoopSettings, n_freq: int = 20000) -> LoopMargins:
    """Closed-loop stability and the gain/phase margins of the sampled loop (scipy.signal).

    Stability from the closed-loop poles (roots of ``den + num``); the margins from the open
    loop's frequency response on a dense grid up to Nyquist (``scipy.signal.freqz``): phase
    margin at the first gain crossover, gain margin at the first −180° crossing.
    """
    # lazy: scipy is slow to import; only loop_margins() needs it
    from scipy import signal
    num, den = _open_loop(s)
    cl = den + num
    poles = np.roots(cl)
    pmax = float(np.max(np.abs(poles))) if poles.size else 0.0
    w = np.geomspace(1e-4, math.pi, n_freq)           # rad/sample
    _, h = signal.freqz(num, den, worN=w)
    mag = np.abs(h)
    phase = np.unwrap(np.angle(h))
    hz = w / (2.0 * math.pi) * s.rate_hz
    pm, fc = math.inf, math.nan
    idx = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if idx.size:
        i = idx[0]
        pm = math.degrees(phase[i]) + 180.0
        # the phase is unwrapped from low frequency (integrator: −90°); reduce to (−180, 180]
        pm = (pm + 180.0) % 360.0 - 180.0
        fc = float(hz[i])
    gm, fp = math.inf, math.nan
    ph = np.degrees(phase)
    jdx = np.flatnonzero((ph[:-1] > -180.0) & (ph[1:] <= -180.0))
    if jdx.size:
        j = jdx[0]
        gm = -20.0 * math.log10(max(mag[j], 1e-300))
        fp = float(hz[j])
    return LoopMargins(bool(pmax < 1.0), pmax, float(pm), fc, float(gm), fp)


def check_loop(s: TrackingLoopSettings) -> LoopMargins:
    """:func:`loop_margins`, raising :class:`LctFfError` for an unstable or marginal loop."""
    m = loop_margins(s)
    where = (f'kp={s.kp:g}, ki_per_s={s.ki_per_s:g} at mirror_bandwidth_hz='
             f'{s.mirror_bandwidth_hz:g}, rate_hz={s.rate_hz:g}, loop_delay_s={s.loop_delay_s:g}')
    if not m.stable:
        raise LctFfError(f'tracking controller unstable for the mirror: {where} gives a '
                         f'closed-loop pole of magnitude {m.max_pole_abs:.3f} (must be < 1)')
    if m.phase_margin_deg < s.min_phase_margin_deg:
        raise LctFfError(f'tracking controller phase margin {m.phase_margin_deg:.1f} deg is below '
                         f'min_phase_margin_deg {s.min_phase_margin_deg:g}: {where}')
    if m.gain_margin_db < s.min_gain_margin_db:
        raise LctFfError(f'tracking controller gain margin {m.gain_margin_db:.1f} dB is below '
                         f'min_gain_margin_db {s.min_gain_margin_db:g}: {where}')
    return m


def design_pi(rate_hz: float, mirror_bandwidth_hz: float, mirror_damping: float,
              loop_delay_s: float, *, phase_margin_deg: float = 50.0,
              gain_margin_db: float = 6.0, **extra) -> tuple[TrackingLoopSettings, LoopMargins]:
    """The PI with the highest crossover that keeps the phase and gain margins.

    Below the mirror's bandwidth the plant is flat (unit gain) with a delay, so the loop is an
    integrator (type 1: no steady error for a constant offset, a bounded one for a constant
    drift) whose crossover is about ``ki``; the proportional part adds a phase lead of about
    ``atan(kp)`` there and sets the gain at high frequency (``kp < 1`` keeps a gain margin).
    For each ``kp`` of a short list the largest ``ki`` meeting both margins is found by
    bisection (the margins shrink as ``ki`` grows); the pair with the highest crossover wins.
    Returns the settings and their margins. ``extra``: other :class:`TrackingLoopSettings`
    fields (``offset_limit_rad``).
    """
    def ok(kp: float, ki: float):
        cand = TrackingLoopSettings(kp=kp, ki_per_s=ki, rate_hz=rate_hz,
                                    mirror_bandwidth_hz=mirror_bandwidth_hz,
                                    mirror_damping=mirror_damping, loop_delay_s=loop_delay_s,
                                    min_phase_margin_deg=phase_margin_deg,
                                    min_gain_margin_db=gain_margin_db, **extra)
        m = loop_margins(cand, n_freq=3000)
        good = (m.stable and m.phase_margin_deg >= phase_margin_deg
                and m.gain_margin_db >= gain_margin_db)
        return good, cand, m

    best = None
    for kp in (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7):
        # the margins shrink as the integrator speeds up: bisect on log ki
        lo, hi = math.log(0.5), math.log(2.0 * math.pi * rate_hz / 4.0)
        good, cand, m = ok(kp, math.exp(lo))
        if not good:
            continue
        found = (cand, m)
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            good, cand, m = ok(kp, math.exp(mid))
            if good:
                lo, found = mid, (cand, m)
            else:
                hi = mid
        if best is None or found[1].crossover_hz > best[1].crossover_hz:
            best = found
    if best is None:
        raise LctFfError(f'no PI meets {phase_margin_deg:g} deg phase margin for '
                         f'mirror_bandwidth_hz={mirror_bandwidth_hz:g} at rate_hz={rate_hz:g} '
                         f'with loop_delay_s={loop_delay_s:g}')
    return best[0], loop_margins(best[0])


class TrackingController:
    """Per-sample PI on the spot offset, two axes, with output clipping and anti-windup.

    ``update(e)`` integrates ``x ← x + ki T e`` and returns ``u = clip(x + kp e)``; when the
    output is clipped the integrator of that axis is set back so that ``x + kp e`` is the limit
    (anti-windup by back-calculation) and the sample is counted in ``n_saturated``. ``hold()``
    returns the last output unchanged (no integration: a stale or dark QPD).
    :func:`pi_filter_batch` is the vectorised form.
    """

    def __init__(self, settings: TrackingLoopSettings):
        if not isinstance(settings, TrackingLoopSettings):
            raise LctFfError('settings must be a TrackingLoopSettings')
        self.s = settings
        self.x = np.zeros(2)
        self.u = np.zeros(2)
        self.n_updates = 0
        self.n_saturated = 0
        self.last_saturated = False

    def reset(self, x0_rad=(0.0, 0.0)) -> None:
        """The integrator (and output) at ``x0_rad`` (2,), clipped to the range."""
        lim = self.s.offset_limit_rad
        self.x = np.clip(np.asarray(x0_rad, float), -lim, lim)
        self.u = self.x.copy()

    def update(self, e_rad) -> np.ndarray:
        e = np.asarray(e_rad, float)
        if e.shape != (2,) or not np.all(np.isfinite(e)):
            return self.u.copy()
        lim = self.s.offset_limit_rad
        x_new = self.x + self.s.ki_per_s * self.s.period_s * e
        u = x_new + self.s.kp * e
        clipped = np.abs(u) > lim
        self.last_saturated = bool(clipped.any())
        if clipped.any():
            self.n_saturated += 1
            # anti-windup (back-calculation): an axis at its limit keeps the integrator that
            # puts the output exactly at the limit, so it leaves the limit as soon as the
            # error reverses
            u = np.clip(u, -lim, lim)
            x_new = np.where(clipped, u - self.s.kp * e, x_new)
        self.x = x_new
        self.u = u
        self.n_updates += 1
        return u.copy()

    def hold(self) -> np.ndarray:
        return self.u.copy()


def pi_filter_batch(settings: TrackingLoopSettings, e_rad, x0_rad=(0.0, 0.0)) -> np.ndarray:
    """Vectorised :class:`TrackingController` over errors (N, 2) without clipping
    (``scipy.signal.lfilter`` on the PI's difference equation); equal to the per-sample form
    while no output reaches the limit."""
    # lazy: scipy is slow to import; only pi_filter_batch() needs it
    from scipy import signal
    e = np.asarray(e_rad, float).reshape(-1, 2)
    k = settings.ki_per_s * settings.period_s
    # x_n = x_{n-1} + k e_n  ->  x = x0 + cumsum(k e); u = x + kp e
    x = np.asarray(x0_rad, float)[None, :] + signal.lfilter([k], [1.0, -1.0], e, axis=0)
    return x + settings.kp * e


# --------------------------------------------------------------------------------------------
# the state machine
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PatSettings:
    """The PAT state machine (frozen, validated; angles in rad, times in s).

    Parameters
    ----------
    acquire_threshold, loss_threshold : float
        Hysteresis on the normalised sum: detect at ``>= acquire_threshold``, count towards a
        loss below ``loss_threshold``; ``0 < loss_threshold < acquire_threshold < 1``.
    detect_samples : int
        Consecutive readings at or above the acquisition threshold for a detection (>= 1).
    track_confirm_s : float
        ``acquired`` becomes ``track`` after the sum stayed at or above the loss threshold for
        this long.
    lost_after_s : float
        ``track`` becomes ``lost`` after the sum stayed below the loss threshold this long.
    lost_hold_s : float
        ``lost`` holds the offset this long before the search restarts.
    stale_after_s : float
        No valid reading for this long: ``lost`` (stale), the offset holds.
    pattern, fou_half_angle_rad, pattern_pitch_rad, pattern_period_s
        The full search pattern ('spiral' or 'grid'; period 0 = the paper's scaled by the FOU
        area, :func:`lct_ff.core.patterns.make_pattern`).
    reacq_fou_rad : float
        Radius of the smaller spiral searched first after a loss, around the last tracked
        direction (> pitch, <= the FOU); its period is the full spiral's scaled by the area.
    reacq_search_s : float
        How long the smaller spiral repeats before the full pattern takes over (s).
    loop : TrackingLoopSettings
        The tracking controller; checked for stability and margins at construction.
    """

    acquire_threshold: float = 0.3
    loss_threshold: float = 0.15
    detect_samples: int = 2
    track_confirm_s: float = 0.05
    lost_after_s: float = 0.05
    lost_hold_s: float = 0.05
    stale_after_s: float = 0.1
    pattern: str = 'spiral'
    fou_half_angle_rad: float = math.radians(0.1)
    pattern_pitch_rad: float = math.radians(0.031)
    pattern_period_s: float = 0.0
    reacq_fou_rad: float = math.radians(0.05)
    reacq_search_s: float = 4.0
    loop: TrackingLoopSettings = field(default_factory=TrackingLoopSettings)

    def __post_init__(self):
        a = finite_float('acquire_threshold', self.acquire_threshold)
        lo = finite_float('loss_threshold', self.loss_threshold)
        if not 0.0 < lo < a < 1.0:
            raise LctFfError(f'thresholds out of order: need 0 < loss_threshold ({lo:g}) < '
                             f'acquire_threshold ({a:g}) < 1')
        object.__setattr__(self, 'acquire_threshold', a)
        object.__setattr__(self, 'loss_threshold', lo)
        n = self.detect_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 1000:
            raise LctFfError(f'detect_samples must be an integer within 1..1000, got {n!r}')
        object.__setattr__(self, 'detect_samples', int(n))
        for name in ('track_confirm_s', 'lost_after_s', 'lost_hold_s', 'stale_after_s',
                     'reacq_search_s'):
            v = finite_float(name, getattr(self, name))
            if not 0.0 <= v <= 3600.0:
                raise LctFfError(f'{name} must be within [0, 3600] s, got '
                                 f'{getattr(self, name)!r}')
            object.__setattr__(self, name, v)
        if self.stale_after_s <= 0:
            raise LctFfError(f'stale_after_s must be > 0, got {self.stale_after_s!r}')
        if self.pattern not in ('spiral', 'grid'):
            raise LctFfError(f"pattern must be 'spiral' or 'grid', got {self.pattern!r}")
        for name in ('fou_half_angle_rad', 'pattern_pitch_rad', 'reacq_fou_rad'):
            object.__setattr__(self, name, finite_float(name, getattr(self, name),
                                                        positive=True))
        per = finite_float('pattern_period_s', self.pattern_period_s)
        if per < 0:
            raise LctFfError(f'pattern_period_s must be >= 0 (0: the paper\'s, scaled), got '
                             f'{self.pattern_period_s!r}')
        object.__setattr__(self, 'pattern_period_s', per)
        if not self.pattern_pitch_rad < self.reacq_fou_rad <= self.fou_half_angle_rad:
            raise LctFfError(f'reacq_fou_rad ({self.reacq_fou_rad:g}) must be larger than the '
                             f'pattern pitch ({self.pattern_pitch_rad:g}) and at most the FOU '
                             f'({self.fou_half_angle_rad:g})')
        if not isinstance(self.loop, TrackingLoopSettings):
            raise LctFfError('loop must be a TrackingLoopSettings')
        check_loop(self.loop)
        _ = self.full_pattern      # validates the pattern geometry

    #: the tracking-loop fields among the ROS-style parameters (:meth:`from_params`)
    LOOP_KEYS = ('kp', 'ki_per_s', 'rate_hz', 'mirror_bandwidth_hz', 'mirror_damping',
                 'loop_delay_s', 'min_phase_margin_deg', 'min_gain_margin_db')

    @classmethod
    def from_params(cls, values) -> PatSettings:
        """From a ROS-style parameter dict (the ``pat`` node's names, ``_deg`` angles, as in
        config/pat.yaml); missing keys take the defaults. LctFfError names a bad value."""
        d = cls()
        dl = d.loop
        v = dict(values)

        def get(key, default):
            return v.get(key, default)
        loop = TrackingLoopSettings(
            offset_limit_rad=math.radians(get('offset_limit_deg',
                                              math.degrees(dl.offset_limit_rad))),
            **{k: get(k, getattr(dl, k)) for k in cls.LOOP_KEYS})
        return cls(
            acquire_threshold=get('acquire_threshold', d.acquire_threshold),
            loss_threshold=get('loss_threshold', d.loss_threshold),
            detect_samples=get('detect_samples', d.detect_samples),
            track_confirm_s=get('track_confirm_s', d.track_confirm_s),
            lost_after_s=get('lost_after_s', d.lost_after_s),
            lost_hold_s=get('lost_hold_s', d.lost_hold_s),
            stale_after_s=get('stale_after_s', d.stale_after_s),
            pattern=get('pattern', d.pattern),
            fou_half_angle_rad=math.radians(get('fou_half_angle_deg',
                                                math.degrees(d.fou_half_angle_rad))),
            pattern_pitch_rad=math.radians(get('pattern_pitch_deg',
                                               math.degrees(d.pattern_pitch_rad))),
            pattern_period_s=get('pattern_period_s', d.pattern_period_s),
            reacq_fou_rad=math.radians(get('reacq_fou_deg', math.degrees(d.reacq_fou_rad))),
            reacq_search_s=get('reacq_search_s', d.reacq_search_s), loop=loop)

    @property
    def full_pattern(self):
        return make_pattern(self.pattern, self.fou_half_angle_rad, self.pattern_pitch_rad, 0.0,
                            self.pattern_period_s or None)

    @property
    def reacq_pattern(self) -> SpiralPattern:
        """The smaller spiral (same pitch and scan speed as a full spiral of the same FOU)."""
        full = make_pattern('spiral', self.fou_half_angle_rad, self.pattern_pitch_rad, 0.0,
                            None)
        scale = (self.reacq_fou_rad / self.fou_half_angle_rad) ** 2
        return SpiralPattern(self.reacq_fou_rad, self.pattern_pitch_rad, full.period_s * scale)


@dataclass(frozen=True)
class QpdSample:
    """One QPD reading as the PAT controller sees it.

    ``sum_signal`` the normalised sum; ``offset_rad`` (2,) the spot offset estimated from the
    normalised quadrant differences (:func:`lct_ff.core.qpd.offset_from_differences`);
    ``valid`` False for a reading the sensor flagged (then nothing is integrated).
    """

    t_s: float
    sum_signal: float
    offset_rad: tuple
    valid: bool = True


@dataclass(frozen=True)
class PatOutput:
    """What one step produced: the state and the ex-aperture offset to add to the FF."""

    t_s: float
    state: PatState
    offset_rad: np.ndarray
    saturated: bool
    stale: bool
    event: str | None


class PatMachine:
    """The PAT state machine and tracking controller (module doc), per reading.

    ``step(t_s, sample)`` for each QPD reading (``None`` or an invalid sample: nothing new),
    ``offset_at(t_s)`` the offset to command at any time (the pattern moves between readings),
    ``check_stale(t_s)`` from a timer: with no valid reading for ``stale_after_s`` the state
    becomes ``lost`` and the offset holds. Counters: ``n_losses``, ``n_acquisitions``,
    ``n_stale``, ``controller.n_saturated``; ``transitions`` lists ``(t_s, from, to, why)``.
    """

    def __init__(self, settings: PatSettings, t0_s: float = 0.0, history_s: float = 1.0):
        if not isinstance(settings, PatSettings):
            raise LctFfError('settings must be a PatSettings')
        self.s = settings
        self.full = settings.full_pattern
        self.small = settings.reacq_pattern
        self.controller = TrackingController(settings.loop)
        self.state = PatState.SEARCH
        self.centre = np.zeros(2)
        self.search_start_s = float(t0_s)
        self.reacq = False               # searching the smaller area first
        self.t_state_s = float(t0_s)
        self.n_above = 0
        self.t_below_s: float | None = None
        self.t_last_valid_s: float | None = None
        self.t_lost_s: float | None = None
        self.stale = False
        self.last_tracked = np.zeros(2)
        self._history: deque = deque()   # (t_s, offset) of recent commands
        self._history_s = float(history_s)
        self.n_acquisitions = self.n_losses = self.n_stale = 0
        self.t0_s = float(t0_s)
        self.n_losses_before = 0         # losses counted by the machines before this one
        self.transitions: list = []

    def carry_counts(self, old: PatMachine) -> None:
        """Go on counting from ``old`` (a search restarted from the FOU centre): the counters
        carry over, but ``old``'s link is not this machine's to re-acquire."""
        for k in ('n_acquisitions', 'n_losses', 'n_stale'):
            setattr(self, k, getattr(old, k))
        self.controller.n_saturated = old.controller.n_saturated
        self.n_losses_before = self.n_losses

    # ---------------------------------------------------------------------- the offset
    def search_offsets(self, t_s) -> np.ndarray:
        """The current search's offsets (N, 2) rad at times ``t_s`` (N,) s, as ``search``
        commands them (centre + the smaller spiral for ``reacq_search_s`` after a loss, then
        the full pattern); records nothing. The batch form of the per-reading offset: an
        offline loop predicts a search ahead with it (:mod:`lct_ff.sim.two_terminals`)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        tau = np.maximum(0.0, t - self.search_start_s)
        if not self.reacq:
            return self.centre + self.full.offset_rad(tau)
        small = tau < self.s.reacq_search_s
        off = np.empty((t.size, 2))
        if small.any():
            off[small] = self.small.offset_rad(tau[small])
        if not small.all():
            off[~small] = self.full.offset_rad(tau[~small] - self.s.reacq_search_s)
        return self.centre + off

    def _search_offset(self, t_s: float) -> np.ndarray:
        return self.search_offsets(t_s)[0]

    def offset_at(self, t_s: float) -> np.ndarray:
        """The ex-aperture offset (2,) rad to add to the feed-forward at ``t_s``."""
        if self.state == PatState.SEARCH:
            out = self._search_offset(t_s)
        else:
            out = self.controller.hold()
        self._remember(t_s, out)
        return out

    def _remember(self, t_s: float, off: np.ndarray) -> None:
        h = self._history
        if h and t_s < h[-1][0]:
            return
        h.append((t_s, off.copy()))
        while h and h[0][0] < t_s - self._history_s:
            h.popleft()

    def _applied_at(self, t_s: float) -> np.ndarray:
        """The offset commanded at or before ``t_s`` (the last one, else the current)."""
        best = None
        for t, off in self._history:
            if t <= t_s:
                best = off
            else:
                break
        return best if best is not None else (self._history[0][1] if self._history
                                              else self.centre.copy())

    # ---------------------------------------------------------------------- transitions
    def _go(self, t_s: float, new: PatState, why: str) -> str:
        self.transitions.append((t_s, self.state.label, new.label, why))
        self.state = new
        self.t_state_s = t_s
        self.t_below_s = None
        self.n_above = 0
        return f'{new.label}: {why}'

    def _start_search(self, t_s: float, reacq: bool) -> None:
        self.search_start_s = t_s
        self.reacq = reacq
        self.centre = self.last_tracked.copy() if reacq else np.zeros(2)

    def check_stale(self, t_s: float) -> str | None:
        """Timer check: no valid reading for ``stale_after_s`` -> ``lost``, hold."""
        last = self.t_last_valid_s if self.t_last_valid_s is not None else self.search_start_s
        if t_s - last <= self.s.stale_after_s or self.stale:
            return None
        self.stale = True
        self.n_stale += 1
        if self.state == PatState.SEARCH:
            # the search offset freezes where it is (a held mirror), the loop holds it
            self.controller.reset(self._search_offset(t_s))
        if self.state in (PatState.TRACK, PatState.ACQUIRED):
            self.n_losses += 1
        if self.state != PatState.LOST:
            self.t_lost_s = t_s
            return self._go(t_s, PatState.LOST, f'no QPD reading for {t_s - last:.3f} s (stale)')
        return None

    def step(self, t_s: float, sample: QpdSample | None) -> PatOutput:
        """One QPD reading at ``t_s``; returns the state and the offset to command now."""
        t_s = float(t_s)
        event = None
        ok = (sample is not None and sample.valid and math.isfinite(sample.sum_signal))
        if not ok:
            event = self.check_stale(t_s)
            return self._out(t_s, event)
        self.t_last_valid_s = t_s
        if self.stale:
            self.stale = False
            self.t_lost_s = t_s          # readings again: hold, then search from the last
        s = float(sample.sum_signal)
        e = np.asarray(sample.offset_rad, float)
        cfg = self.s
        if self.state == PatState.SEARCH:
            # a reading shows the mirror as commanded a loop delay before: until this
            # machine's first command can have reached it, it shows a pointing commanded
            # before this search (the last trial's hold, a previous search), where the
            # detection could not be handed over to
            own = t_s - cfg.loop.loop_delay_s >= self.t0_s - _EPS_S
            self.n_above = self.n_above + 1 if own and s >= cfg.acquire_threshold else 0
            if self.n_above >= cfg.detect_samples:
                # handover: the direction the beam had when it saw the beacon plus the offset
                seen = self._applied_at(t_s - cfg.loop.loop_delay_s)
                self.controller.reset(seen + (e if np.all(np.isfinite(e)) else 0.0))
                self.n_acquisitions += 1
                event = self._go(t_s, PatState.ACQUIRED, f'sum {s:.3f} >= '
                                 f'{cfg.acquire_threshold:g} for {cfg.detect_samples} readings')
        elif self.state == PatState.ACQUIRED:
            if s < cfg.loss_threshold:
                self._start_search(t_s, reacq=self.n_losses > self.n_losses_before)
                event = self._go(t_s, PatState.SEARCH, f'sum {s:.3f} < {cfg.loss_threshold:g} '
                                 'before track (false detection)')
            else:
                self.controller.update(e)
                if t_s - self.t_state_s >= cfg.track_confirm_s - _EPS_S:
                    event = self._go(t_s, PatState.TRACK, f'sum >= {cfg.loss_threshold:g} for '
                                     f'{cfg.track_confirm_s:g} s')
        elif self.state == PatState.TRACK:
            if s < cfg.loss_threshold:
                if self.t_below_s is None:
                    self.t_below_s = t_s
                # below the loss threshold the offset estimate is noise: hold, do not integrate
                if t_s - self.t_below_s >= cfg.lost_after_s - _EPS_S:
                    self.n_losses += 1
                    self.t_lost_s = t_s
                    event = self._go(t_s, PatState.LOST, f'sum < {cfg.loss_threshold:g} for '
                                     f'{t_s - self.t_below_s:.3f} s')
            else:
                self.t_below_s = None
                self.controller.update(e)
                if s >= cfg.acquire_threshold:
                    self.last_tracked = self.controller.hold()
        elif self.state == PatState.LOST:
            if t_s - (self.t_lost_s if self.t_lost_s is not None else t_s) >= \
                    cfg.lost_hold_s - _EPS_S:
                self._start_search(t_s, reacq=True)
                event = self._go(t_s, PatState.SEARCH, 're-acquisition from the last tracked '
                                 'direction, smaller area first')
        return self._out(t_s, event)

    def _out(self, t_s: float, event) -> PatOutput:
        off = self.offset_at(t_s)
        sat = self.controller.last_saturated and self.state in (PatState.ACQUIRED,
                                                                 PatState.TRACK)
        return PatOutput(t_s, self.state, off, bool(sat), self.stale, event)

    def summary(self) -> dict:
        return {'state': self.state.label, 'acquisitions': self.n_acquisitions,
                'losses': self.n_losses, 'stale_events': self.n_stale,
                'saturated': self.controller.n_saturated,
                'controller_updates': self.controller.n_updates}


# --------------------------------------------------------------------------------------------
# the feed-forward while tracking: the knowledge resets' steps left out
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class JumpFilterSettings:
    """Settings of :class:`KnowledgeJumpFilter` (frozen, validated).

    Parameters
    ----------
    jump_rad : float
        A per-sample change of the pointing error larger than this (rad, FSM x/y norm) is a
        knowledge reset, not motion (> 0). 100 µrad is 1.1 deg/s at 200 Hz, ten times the
        worst-case body rate, and ~6 σ of the gyro noise's per-sample increment.
    leak_s : float
        The absorbed steps decay with this time constant (s, > 0): the tracking loop follows
        the slow ramp, and the mirror range is never used up by accumulated steps.
    lowpass_s : float
        While engaged, the compensation is low-passed with this time constant (s, >= 0; 0 =
        off). The gyro's noise rides on the propagated attitude; above the tracking loop's
        crossover the loop cannot take it out again, so the feed-forward passed on at full
        bandwidth adds it to the spot. 0.03 s is 1/(2π · 5 Hz), the default loop's crossover
        (:func:`design_pi`): below it the loop holds the beacon itself, and the feed-forward
        keeps what the loop is too slow for.
    """

    jump_rad: float = 1e-4
    leak_s: float = 10.0
    lowpass_s: float = 0.03

    def __post_init__(self):
        for name in ('jump_rad', 'leak_s'):
            object.__setattr__(self, name, finite_float(name, getattr(self, name),
                                                        positive=True))
        lp = finite_float('lowpass_s', self.lowpass_s)
        if lp < 0.0:
            raise LctFfError(f'lowpass_s must be >= 0 (0: off), got {self.lowpass_s!r}')
        object.__setattr__(self, 'lowpass_s', lp)


class KnowledgeJumpFilter:
    """The pointing error the feed-forward compensates while the tracking loop is closed.

    The attitude estimate jumps at every ADCS update (the knowledge error since the last one
    is corrected at once). The body did not move: while the QPD loop holds the beacon, such a
    step sent to the mirror only kicks the spot (by up to the knowledge error, as large as
    the FOV), which the loop must then pull back. ``filter(t, err, engaged)`` returns
    ``err − bias``: while ``engaged`` (``acquired``/``track``) a per-sample change beyond
    ``jump_rad`` is added to ``bias`` (not commanded); the bias decays with ``leak_s``
    always, so after the loop lets go the absolute feed-forward returns smoothly. Counted in
    ``n_jumps``.
    """

    def __init__(self, settings: JumpFilterSettings | None = None):
        self.s = settings or JumpFilterSettings()
        self.bias = np.zeros(2)
        self.prev: np.ndarray | None = None
        self.t_prev: float | None = None
        self.n_jumps = 0
        self.smooth: np.ndarray | None = None     # the low-passed output while engaged

    def new_target(self, q_old, q_new, step: bool = False) -> bool:
        """The target attitude changed from ``q_old`` to ``q_new`` (scalar last).

        A step (a target set by hand, ``step``, or a move by more than ``jump_rad``) is a new
        pointing, commanded, not a knowledge jump: the next sample starts a new reference, so
        the step is not left out, and the steps left out for the old link are dropped (they
        were the old loop's to hold; a search for the new target starts from the absolute
        feed-forward). True if it was taken for a step. (A target moving smoothly, by less
        than ``jump_rad`` per sample, never looked like a jump.)"""
        if step or float(quat_angle(q_old, q_new)) > self.s.jump_rad:
            self.prev = None
            self.smooth = None
            self.bias = np.zeros(2)
            return True
        return False

    def filter(self, t_s: float, err_rad, engaged: bool) -> np.ndarray:
        e = np.asarray(err_rad, float)
        if e.shape != (2,) or not np.all(np.isfinite(e)):
            return e
        dt = t_s - self.t_prev if self.t_prev is not None else 0.0
        if dt > 0:
            self.bias = self.bias * math.exp(-dt / self.s.leak_s)
        if self.prev is not None and engaged:
            d = e - self.prev
            if math.hypot(d[0], d[1]) > self.s.jump_rad:
                self.bias = self.bias + d
                self.n_jumps += 1
        self.prev = e.copy()
        self.t_prev = t_s
        out = e - self.bias
        if engaged and self.s.lowpass_s > 0 and self.smooth is not None and dt > 0:
            # first order, exact for the step dt: the gyro noise above the loop's crossover
            # is not passed on to the spot
            self.smooth = self.smooth + (1.0 - math.exp(-dt / self.s.lowpass_s)) * (
                out - self.smooth)
        else:
            # not engaged (or the first sample): the absolute compensation, the smoothing
            # starts from it
            self.smooth = out.copy()
        return self.smooth.copy()
