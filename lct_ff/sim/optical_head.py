"""Optical head emulator: where the beam really lands, given the true attitude and the FSM DAC.

The model closes the optical loop the feed-forward commander is built for, on the *as-built*
plant (:mod:`lct_ff.sim.plant`, true parameters from config/plant.yaml): nothing here shares the
commander's code or parameters, so an error in its chain or its calibration is not forgiven.
Per evaluation instant ``t``:

1. **Mirror input.** The DAC codes last *applied* at or before ``t`` (a command is applied when
   it reaches the mirror driver, not at its sample stamp) become commanded mechanical angles
   through the plant's true DAC response (:func:`lct_ff.sim.plant.mech_from_codes`).
2. **Mirror dynamics.** Each axis follows its command as a second-order system
   ``ÿ + 2ζω ẏ + ω² y = ω² u`` (``ω = 2π · mirror_bandwidth_hz``, ``ζ = mirror_damping``) with
   the command held between updates (zero-order hold); the result is exact for piecewise-constant
   input (closed-form transition matrix). The actual angle is clipped at the plant's
   mechanical stops (output clamp: only an overshoot can reach them).
3. **Optics.** Actual mechanical angles → the line of sight through the as-built mirror (vector
   reflection off the true normal), telescope and mounting (:mod:`lct_ff.sim.plant`).
4. **Beacon.** The optical ground support equipment's beacon is fixed in the lab (hexapod base)
   frame, direction ``beacon_lab``; in the optical frame it is ``v = R_opt_from_body Λ(q_true)
   beacon_lab`` with the plant's true mounting. By default the beacon is where the line of sight
   points with the mirror at its rest codes at the identity attitude: the spot is centred at the
   start (Section IV.C).
5. **QPD.** The spot offset is the beacon direction seen from the steered line of sight
   (rad, ex-aperture x/y; ``ρ = |offset|`` is the pointing residual).
   The normalised sum signal is ``S = exp(−ρ²/2σ²)`` with ``σ = fov/2`` inside the field of view
   and 0 outside, plus optional Gaussian noise; *in FOV* means ``S >= tracking_threshold``
   (Fig 7b: the sum against the tracking threshold). The same QPD model as the acquisition
   Monte-Carlo (:func:`lct_ff.sim.acquisition.detect`).

:class:`OpticalHead` is the per-sample form (the ``optical_head`` node wraps it);
:func:`optical_head_batch` is the vectorised form (tested to agree to 1e-12 rad). Defaults are
illustrative (docs/optical_head.md says how they were chosen), not a specific device.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import functools
import math

import numpy as np

from lct_ff.core.validation import finite_float
from lct_ff.errors import LctFfError
from lct_ff.sim import plant as P
from lct_ff.sim.plant import PlantParams

#: relative size below which the tail of a step response is treated as settled (batch form)
SETTLED = 1e-14


@dataclass(frozen=True)
class OpticalHeadConfig:
    """Settings of the optical head emulator (frozen, validated).

    Parameters
    ----------
    fov_half_angle_rad : float
        QPD field-of-view half-angle, ex-aperture (rad). Default 25 mdeg.
    tracking_threshold : float
        In FOV when the normalised sum signal is at least this, in (0, 1). Default 0.3 (a
        radius of 19.4 mdeg at the default FOV).
    qpd_noise : float
        Standard deviation of the additive sum-signal noise (normalised units), >= 0.
    mirror_bandwidth_hz : float
        Natural frequency of the mirror's second-order response (Hz), in (0, 1e5].
    mirror_damping : float
        Damping ratio ζ of that response, in [0.05, 0.95] (an underdamped mirror).
    beacon_lab : 3 floats or None
        Beacon direction in the lab frame (normalised here); None = the line of sight with the
        mirror at the plant's rest codes at the identity attitude (spot centred at the start).
    plant : PlantParams
        The as-built plant's true parameters (:func:`lct_ff.sim.plant.load_plant` ``.draw()``);
        the mechanical stops are its ``stop_rad``.
    """

    fov_half_angle_rad: float = math.radians(0.025)
    tracking_threshold: float = 0.3
    qpd_noise: float = 0.0
    mirror_bandwidth_hz: float = 100.0
    mirror_damping: float = 0.7
    beacon_lab: tuple | None = None
    plant: PlantParams = field(default_factory=PlantParams)

    def __post_init__(self):
        if not isinstance(self.plant, PlantParams):
            raise LctFfError(f'plant must be a PlantParams, got {type(self.plant).__name__}')
        fov = finite_float('fov_half_angle_rad', self.fov_half_angle_rad, positive=True)
        if fov > math.radians(5.0):
            raise LctFfError(f'fov_half_angle_rad must be <= 5 deg (a tracking sensor), got '
                             f'{self.fov_half_angle_rad!r} rad')
        object.__setattr__(self, 'fov_half_angle_rad', fov)
        thr = finite_float('tracking_threshold', self.tracking_threshold)
        if not 0.0 < thr < 1.0:
            raise LctFfError(f'tracking_threshold must be within (0, 1) of the on-axis sum '
                             f'signal, got {self.tracking_threshold!r}')
        object.__setattr__(self, 'tracking_threshold', thr)
        noise = finite_float('qpd_noise', self.qpd_noise)
        if noise < 0:
            raise LctFfError(f'qpd_noise must be >= 0, got {self.qpd_noise!r}')
        object.__setattr__(self, 'qpd_noise', noise)
        bw = finite_float('mirror_bandwidth_hz', self.mirror_bandwidth_hz, positive=True)
        if bw > 1e5:
            raise LctFfError(f'mirror_bandwidth_hz must be <= 1e5 Hz, got '
                             f'{self.mirror_bandwidth_hz!r}')
        object.__setattr__(self, 'mirror_bandwidth_hz', bw)
        z = finite_float('mirror_damping', self.mirror_damping)
        if not 0.05 <= z <= 0.95:
            raise LctFfError(f'mirror_damping must be within [0.05, 0.95] (underdamped '
                             f'second-order mirror), got {self.mirror_damping!r}')
        object.__setattr__(self, 'mirror_damping', z)
        if self.beacon_lab is None:
            b = P.rest_beacon_lab(self.plant)
        else:
            b = np.asarray(self.beacon_lab, float) if not isinstance(
                self.beacon_lab, str) else np.zeros(0)
            if b.shape != (3,) or not np.all(np.isfinite(b)) or np.linalg.norm(b) < 1e-9:
                raise LctFfError(f'beacon_lab must be 3 finite numbers, not all zero, got '
                                 f'{self.beacon_lab!r}')
            b = b / np.linalg.norm(b)
        object.__setattr__(self, 'beacon_lab', tuple(float(x) for x in b))

    @property
    def rest_mech_rad(self) -> np.ndarray:
        """Mechanical angles (2,) rad of the plant's rest codes: the mirror before any command."""
        return P.mech_from_codes(self.plant, np.array(self.plant.rest_codes))

    @property
    def mirror_stop_rad(self) -> np.ndarray:
        """The plant's mechanical stops (2,) rad, per axis."""
        return np.array(self.plant.stop_rad)

    @property
    def spot_sigma_rad(self) -> float:
        """Width σ of the Gaussian sum-signal fall-off (``fov/2``)."""
        return 0.5 * self.fov_half_angle_rad

    @property
    def tracking_radius_rad(self) -> float:
        """Noise-free in-FOV radius: ``S(ρ) = threshold`` (capped at the FOV)."""
        return min(self.fov_half_angle_rad, self.spot_sigma_rad * math.sqrt(
            2.0 * math.log(1.0 / self.tracking_threshold)))

    @property
    def omega_n_rad_s(self) -> float:
        return 2.0 * math.pi * self.mirror_bandwidth_hz

    @property
    def settle_s(self) -> float:
        """After this long a step response is within :data:`SETTLED` of its end value."""
        z, w = self.mirror_damping, self.omega_n_rad_s
        amp = 1.0 / math.sqrt(1.0 - z * z)          # bound of the oscillating tail
        return math.log(amp / SETTLED) / (z * w)

    @classmethod
    def from_params(cls, params: dict, plant: PlantParams | None = None) -> OpticalHeadConfig:
        """Build from a ROS-style parameter dict (``_deg`` keys as in config/optical_head.yaml)."""
        p = dict(params)
        kw = {}
        if 'fov_half_angle_deg' in p:
            kw['fov_half_angle_rad'] = math.radians(float(p.pop('fov_half_angle_deg')))
        if 'beacon_lab' in p:
            b = list(p.pop('beacon_lab'))
            kw['beacon_lab'] = None if not any(b) else tuple(b)
        for k in ('fov_half_angle_rad', 'tracking_threshold', 'qpd_noise',
                  'mirror_bandwidth_hz', 'mirror_damping'):
            if k in p:
                kw[k] = p.pop(k)
        if p:
            raise LctFfError(f'unknown optical head parameter(s): {", ".join(sorted(p))}')
        return cls(plant=plant or PlantParams(), **kw)


# --------------------------------------------------------------------------------------------
# mirror dynamics (second order, exact for piecewise-constant input)
# --------------------------------------------------------------------------------------------
def _transition(cfg: OpticalHeadConfig, tau):
    """Closed-form ``e^{Aτ}`` of ``A = [[0, 1], [−ω², −2ζω]]``: the four entries (arrays)."""
    z, w = cfg.mirror_damping, cfg.omega_n_rad_s
    sig, wd = z * w, w * math.sqrt(1.0 - z * z)
    tau = np.asarray(tau, float)
    e, c, s = np.exp(-sig * tau), np.cos(wd * tau), np.sin(wd * tau)
    return (e * (c + sig / wd * s), e * s / wd, -e * w * w / wd * s, e * (c - sig / wd * s))


def step_response(cfg: OpticalHeadConfig, tau) -> np.ndarray:
    """Unit step response of the mirror at ``τ`` s after the step (0 for τ < 0)."""
    tau = np.asarray(tau, float)
    p11, _, _, _ = _transition(cfg, np.maximum(tau, 0.0))
    return np.where(tau > 0.0, 1.0 - p11, 0.0)


class MirrorDynamics:
    """Per-sample mirror: :meth:`command` sets the input from a time on, :meth:`position` reads.

    State per axis: error ``e = [y − u, ẏ]`` about the held command ``u``; advancing by ``τ``
    is ``e ← e^{Aτ} e`` (exact). Times must not go backwards (checked).
    """

    def __init__(self, cfg: OpticalHeadConfig, theta0_rad=(0.0, 0.0)):
        self.cfg = cfg
        self.u = np.asarray(theta0_rad, float).copy()
        self.e = np.zeros((2, 2))          # rows: [y - u, ydot]; columns: axes x, y
        self.t_s: float | None = None

    def _advance(self, t_s: float) -> None:
        if self.t_s is None:
            self.t_s = t_s
            return
        tau = t_s - self.t_s
        if tau < 0:
            raise LctFfError(f'mirror time went backwards: {t_s!r} s after {self.t_s!r} s')
        if tau > 0:
            # the closed form of _transition with the math module (a scalar per call here)
            z, w = self.cfg.mirror_damping, self.cfg.omega_n_rad_s
            sig, wd = z * w, w * math.sqrt(1.0 - z * z)
            e, cs, sn = math.exp(-sig * tau), math.cos(wd * tau), math.sin(wd * tau)
            a, b = e * (cs + sig / wd * sn), e * sn / wd
            c, d = -e * w * w / wd * sn, e * (cs - sig / wd * sn)
            y, v = self.e
            self.e = np.array([a * y + b * v, c * y + d * v])
            self.t_s = t_s

    def command(self, t_s: float, theta_mech_rad) -> None:
        """From ``t_s`` on the mirror is driven towards ``theta_mech_rad`` (2,)."""
        self._advance(float(t_s))
        new = np.asarray(theta_mech_rad, float)
        self.e[0] += self.u - new            # the position is continuous across the step
        self.u = new.copy()

    def position(self, t_s: float) -> np.ndarray:
        """Actual mechanical angles (2,) rad at ``t_s``, clipped at the stops."""
        self._advance(float(t_s))
        stop = self.cfg.mirror_stop_rad
        return np.clip(self.u + self.e[0], -stop, stop)


def mirror_response_batch(cfg: OpticalHeadConfig, t_cmd_s, theta_cmd_rad, t_eval_s,
                          theta0_rad=(0.0, 0.0)) -> np.ndarray:
    """Vectorised :class:`MirrorDynamics`: actual angles (N, 2) at ``t_eval_s`` (N,).

    ``theta_cmd_rad`` (M, 2) is applied from ``t_cmd_s`` (M,, non-decreasing) on; before the
    first command the mirror rests at ``theta0_rad``. Superposition of step responses,
    ``y(t) = u₀ + Σ_{t_j <= t} Δu_j s(t − t_j)``, where steps older than
    :attr:`OpticalHeadConfig.settle_s` count as settled (``s = 1``, error < 1e-14).
    """
    t_cmd = np.asarray(t_cmd_s, float)
    u = np.asarray(theta_cmd_rad, float).reshape(-1, 2)
    t_ev = np.asarray(t_eval_s, float)
    if t_cmd.shape != (u.shape[0],):
        raise LctFfError(f't_cmd_s {t_cmd.shape} and theta_cmd_rad {u.shape} differ in length')
    if t_cmd.size > 1 and np.any(np.diff(t_cmd) < 0):
        raise LctFfError('t_cmd_s must be non-decreasing')
    u0 = np.asarray(theta0_rad, float)
    levels = np.vstack([u0[None], u])              # level j+1 holds from t_cmd[j]
    du = np.diff(levels, axis=0)                   # (M, 2)
    n_in = np.searchsorted(t_cmd, t_ev, side='right')          # commands applied at t
    n_settled = np.searchsorted(t_cmd, t_ev - cfg.settle_s, side='right')
    out = levels[n_settled].copy()
    width = int((n_in - n_settled).max()) if t_ev.size else 0
    for k in range(width):                         # the few recent, unsettled steps
        j = n_settled + k
        live = j < n_in
        jj = np.where(live, j, 0)
        s = np.where(live, step_response(cfg, t_ev - t_cmd[jj]) if t_cmd.size else 0.0, 0.0)
        out += du[jj] * s[:, None]
    stop = cfg.mirror_stop_rad
    return np.clip(out, -stop, stop)


# --------------------------------------------------------------------------------------------
# optics and QPD
# --------------------------------------------------------------------------------------------
def spot_offset_rad(q_true, theta_mech_rad, cfg: OpticalHeadConfig,
                    beacon_lab=None) -> np.ndarray:
    """Spot offset (..., 2) rad on the QPD: the beacon seen from the steered line of sight.

    ``q_true`` (..., 4) the true terminal attitude (lab → body, Eq 8), ``theta_mech_rad``
    (..., 2) the mirror's actual mechanical angles (the plant turns them into the line of
    sight). Zero when the beam points at the beacon; ``x, y`` the extra ex-aperture steering
    (gimbal angles) that would centre the spot. ``beacon_lab`` (..., 3) unit lab directions per
    sample (a beacon that moves, e.g. between acquisition trials); default ``cfg.beacon_lab``.
    """
    b = np.asarray(cfg.beacon_lab if beacon_lab is None else beacon_lab, float)
    return P.spot_offset(cfg.plant, np.asarray(q_true, float),
                         np.asarray(theta_mech_rad, float), b)


def trial_beacon_at(cfg: OpticalHeadConfig, trials, period_s: float):
    """``beacon_at(k) -> (N, 3)`` for a scenario that moves the beacon between acquisition
    trials (:class:`lct_ff.sim.acquisition_trials.AcquisitionTrials`: ``start_attitudes``,
    ``beacon_fsm_rad``, ``switch_s``): trial ``i``'s beacon at the Monte-Carlo's ex-aperture
    offset from *this plant's* rest line of sight (its true mounting) at the trial's start
    attitude, from ``switch_s[i]`` on; before the first switch ``cfg.beacon_lab``."""
    beacons = P.beacon_lab_at_offset(cfg.plant, trials.start_attitudes, trials.beacon_fsm_rad)
    rest = np.asarray(cfg.beacon_lab)
    switch = np.asarray(trials.switch_s, float)

    def beacon_at(k):
        t = np.atleast_1d(np.asarray(k, float)) * period_s
        i = np.searchsorted(switch, t, side='right') - 1
        return np.where((i >= 0)[:, None], beacons[np.maximum(i, 0)], rest)
    return beacon_at


def qpd_sum(rho_rad, cfg: OpticalHeadConfig) -> np.ndarray:
    """Noise-free normalised sum signal at off-axis angle ``ρ`` (0 outside the FOV)."""
    rho = np.asarray(rho_rad, float)
    return np.where(rho <= cfg.fov_half_angle_rad,
                    np.exp(-0.5 * (rho / cfg.spot_sigma_rad) ** 2), 0.0)


@dataclass(frozen=True)
class QpdReading:
    """One evaluation of the optical head.

    ``valid`` is False when an input was missing (no FSM command yet, or a non-finite truth
    attitude); then ``in_fov`` is False and the angles are NaN: a missing input is never
    counted as in FOV.
    """

    t_s: float
    offset_rad: np.ndarray       # (2,) spot offset, ex-aperture
    residual_rad: float          # |offset|
    sum_signal: float
    in_fov: bool
    theta_mech_rad: np.ndarray   # (2,) actual mirror angles
    valid: bool


class OpticalHead:
    """Per-sample optical head: :meth:`apply_dac` when a command reaches the mirror,
    :meth:`observe` at each evaluation instant (non-decreasing times)."""

    def __init__(self, cfg: OpticalHeadConfig, rng: np.random.Generator | None = None):
        self.cfg = cfg
        # the mirror rests where its rest codes put it (it was aligned on the beacon there)
        self.mirror = MirrorDynamics(cfg, cfg.rest_mech_rad)
        self.rng = rng
        self.n_commands = 0

    def mech_from_dac(self, dac) -> np.ndarray:
        """The plant's true DAC response: mechanical angles (2,) the codes (2,) command."""
        return P.mech_from_codes(self.cfg.plant, np.asarray(dac, float))

    def apply_dac(self, t_s: float, dac) -> bool:
        """The mirror driver receives DAC codes (2,) at ``t_s``; False (ignored) if not finite."""
        d = np.asarray(dac, float)
        if d.shape != (2,) or not np.all(np.isfinite(d)):
            return False
        self.mirror.command(t_s, self.mech_from_dac(d))
        self.n_commands += 1
        return True

    def observe(self, t_s: float, q_true, noise: float | None = None) -> QpdReading:
        """The QPD at ``t_s`` for the true attitude ``q_true`` (4,).

        ``noise``: a standard-normal draw for the sum signal (else drawn from ``rng`` when
        ``qpd_noise > 0``, else none).
        """
        q = np.asarray(q_true, float)
        nan2 = np.full(2, np.nan)
        if self.n_commands == 0 or q.shape != (4,) or not np.all(np.isfinite(q)) \
                or np.linalg.norm(q) < 1e-9:
            if self.n_commands:
                self.mirror.position(t_s)
            return QpdReading(t_s, nan2, math.nan, 0.0, False, nan2, False)
        q = q / np.linalg.norm(q)
        mech = self.mirror.position(t_s)
        off = spot_offset_rad(q, mech, self.cfg)
        rho = float(np.hypot(off[0], off[1]))
        s = float(qpd_sum(rho, self.cfg))
        if self.cfg.qpd_noise > 0:
            if noise is None and self.rng is not None:
                noise = float(self.rng.standard_normal())
            if noise is not None:
                s += self.cfg.qpd_noise * float(noise)
        return QpdReading(t_s, off, rho, s, bool(s >= self.cfg.tracking_threshold), mech, True)


def mech_from_dac_batch(dac, cfg: OpticalHeadConfig) -> np.ndarray:
    """The plant's DAC response for codes (N, 2): commanded mechanical angles (N, 2) rad."""
    return P.mech_from_codes(cfg.plant, np.asarray(dac, float).reshape(-1, 2))


def optical_head_batch(cfg: OpticalHeadConfig, t_eval_s, q_true, t_cmd_s, dac,
                       noise=None, fsm_timeout_s: float | None = None) -> dict:
    """Vectorised :class:`OpticalHead`: every evaluation instant at once.

    Parameters
    ----------
    t_eval_s : (N,) evaluation times (s); ``q_true`` (N, 4) the true attitude there.
    t_cmd_s : (M,) times the DAC codes ``dac`` (M, 2) reach the mirror (non-decreasing).
    noise : (N,) standard normals for the sum signal, or None (no noise).
    fsm_timeout_s : a reading whose last command was applied longer ago than this is invalid
        (the FSM input is missing; :class:`OpticalHeadStream`'s ``fsm_timeout_ns``), or None.

    Returns
    -------
    dict of arrays: ``offset_rad`` (N, 2), ``residual_rad`` (N,), ``sum_signal``, ``in_fov``,
    ``theta_mech_rad`` (N, 2), ``valid`` (N,) (False before the first command or for a
    non-finite attitude; such samples are not in FOV).
    """
    t_ev = np.asarray(t_eval_s, float)
    q = np.asarray(q_true, float).reshape(-1, 4)
    t_cmd = np.asarray(t_cmd_s, float)
    d = np.asarray(dac, float).reshape(-1, 2)
    ok_cmd = np.all(np.isfinite(d), axis=1)
    t_cmd, d = t_cmd[ok_cmd], d[ok_cmd]
    mech_cmd = mech_from_dac_batch(d, cfg) if d.size else np.zeros((0, 2))
    mech = mirror_response_batch(cfg, t_cmd, mech_cmd, t_ev, cfg.rest_mech_rad)
    norm = np.linalg.norm(q, axis=1)
    valid = np.all(np.isfinite(q), axis=1) & (norm > 1e-9)
    n_in = np.searchsorted(t_cmd, t_ev, side='right')
    valid &= n_in > 0
    if fsm_timeout_s is not None and t_cmd.size:
        valid &= (t_ev - t_cmd[np.maximum(n_in - 1, 0)]) <= fsm_timeout_s
    qn = np.where(valid[:, None], q / np.where(norm > 1e-9, norm, 1.0)[:, None],
                  np.array([0.0, 0.0, 0.0, 1.0]))
    off = spot_offset_rad(qn, mech, cfg)
    rho = np.hypot(off[:, 0], off[:, 1])
    s = qpd_sum(rho, cfg)
    if noise is not None and cfg.qpd_noise > 0:
        s = s + cfg.qpd_noise * np.asarray(noise, float)
    s = np.where(valid, s, 0.0)
    off = np.where(valid[:, None], off, np.nan)
    return {'offset_rad': off, 'residual_rad': np.where(valid, rho, np.nan),
            'sum_signal': s, 'in_fov': valid & (s >= cfg.tracking_threshold),
            'theta_mech_rad': np.where(valid[:, None], mech, np.nan), 'valid': valid}


# --------------------------------------------------------------------------------------------
# the stream form the optical_head node runs (real time, on the gyro grid from the epoch)
# --------------------------------------------------------------------------------------------
#: status codes of a reading (the ``z`` of /optical/qpd)
STATUS_OK, STATUS_NO_FSM, STATUS_FSM_STALE = 0, 1, 2


def qpd_noise_at(seed: int, k) -> np.ndarray:
    """Standard normals of the sum-signal noise at grid indices ``k`` (deterministic in k).

    Drawn in blocks of 1000 from generators seeded by ``(seed, k // 1000)``, so a node that
    evaluates grid points one at a time and the offline twin that evaluates them all at once
    draw the same value for the same index.
    """
    k = np.atleast_1d(np.asarray(k, np.int64))
    out = np.empty(k.size)
    for b in np.unique(k // 1000):
        z = _noise_block(int(seed), int(b))
        m = (k // 1000) == b
        out[m] = z[k[m] % 1000]
    return out


@functools.lru_cache(maxsize=4)
def _noise_block(seed: int, block: int) -> np.ndarray:
    """One block of 1000 standard normals (cached: a node reads a few points per tick)."""
    return np.random.default_rng([seed, block]).standard_normal(1000)


class OpticalHeadStream:
    """The optical head on the grid ``epoch + k · period``: DAC codes in, QPD readings out.

    ``apply_dac(t_ns, dac)`` when a command reaches the mirror (its arrival time);
    ``poll(now_ns)`` returns the readings of every grid point at or before
    ``now_ns − eval_delay_ns`` not yet read, as ``(k, stamp_ns, QpdReading, status)``. The
    delay lets every command applied before a grid point arrive before that point is read, so
    a reading does not depend on when the node's timer fired. The truth is the exact motion on
    the same grid (``truth_at(k) -> (N, 4)``, e.g. :class:`lct_ff.sim.streams.TruthStream.at`).
    A command older than ``fsm_timeout_ns`` at a grid point (or none yet) makes that reading
    invalid: status :data:`STATUS_FSM_STALE` / :data:`STATUS_NO_FSM`, never in FOV.
    ``beacon_at(k) -> (N, 3)``, when given, is the beacon's lab direction at grid indices ``k``
    (a motion that moves the beacon between trials,
    :meth:`lct_ff.sim.acquisition_trials.AcquisitionTrials.beacon_lab_at`); else
    ``cfg.beacon_lab``.
    """

    def __init__(self, cfg: OpticalHeadConfig, truth_at, epoch_ns: int, period_ns: int, *,
                 eval_delay_ns: int, fsm_timeout_ns: int, noise_seed: int = 0,
                 beacon_at=None):
        self.cfg = cfg
        self.beacon_at = beacon_at
        self.head = OpticalHead(cfg)
        self.truth_at = truth_at
        self.epoch_ns, self.period_ns = int(epoch_ns), int(period_ns)
        self.eval_delay_ns, self.fsm_timeout_ns = int(eval_delay_ns), int(fsm_timeout_ns)
        self.noise_seed = int(noise_seed)
        self.next_k = 0
        self._pending: list[tuple[int, np.ndarray]] = []   # commands not yet applied
        self.last_cmd_ns: int | None = None
        self.n_dropped_dac = 0

    def start_at(self, now_ns: int) -> None:
        """Read only grid points after ``now_ns`` (a node started after the epoch)."""
        if now_ns > self.epoch_ns:
            self.next_k = int((now_ns - self.epoch_ns) // self.period_ns + 1)

    def apply_dac(self, t_ns: int, dac) -> bool:
        d = np.asarray(dac, float)
        if d.shape != (2,) or not np.all(np.isfinite(d)):
            self.n_dropped_dac += 1
            return False
        if self._pending and t_ns < self._pending[-1][0]:
            t_ns = self._pending[-1][0]                    # arrival order is time order
        self._pending.append((int(t_ns), d))
        return True

    def close(self) -> None:
        pass

    def poll(self, now_ns: int) -> list:
        k_last = (int(now_ns) - self.eval_delay_ns - self.epoch_ns) // self.period_ns
        if k_last < self.next_k:
            return []
        ks = np.arange(self.next_k, k_last + 1)
        q = np.asarray(self.truth_at(ks), float)
        noise = qpd_noise_at(self.noise_seed, ks) if self.cfg.qpd_noise > 0 else None
        # the commands due in this poll, through the Eq 18 inverse at once
        t_last = self.epoch_ns + int(k_last) * self.period_ns
        n_due = 0
        while n_due < len(self._pending) and self._pending[n_due][0] <= t_last:
            n_due += 1
        due = self._pending[:n_due]
        self._pending = self._pending[n_due:]
        mech_cmd = (P.mech_from_codes(self.cfg.plant, np.array([d for _, d in due]))
                    if due else np.zeros((0, 2)))
        mirror = self.head.mirror
        mech = np.empty((ks.size, 2))
        status = np.full(ks.size, STATUS_OK)
        j = 0
        for i, k in enumerate(ks):            # the mirror state, sample by sample (exact)
            t_ns = self.epoch_ns + int(k) * self.period_ns
            while j < len(due) and due[j][0] <= t_ns:
                mirror.command((due[j][0] - self.epoch_ns) * 1e-9, mech_cmd[j])
                self.last_cmd_ns = due[j][0]
                self.head.n_commands += 1
                j += 1
            if self.last_cmd_ns is None:
                status[i] = STATUS_NO_FSM
                mech[i] = np.nan
                continue
            mech[i] = mirror.position((t_ns - self.epoch_ns) * 1e-9)
            if t_ns - self.last_cmd_ns > self.fsm_timeout_ns:
                status[i] = STATUS_FSM_STALE
        # the optics and the QPD for every point at once (the batch functions)
        norm = np.linalg.norm(q, axis=1)
        valid = (status == STATUS_OK) & np.all(np.isfinite(q), axis=1) & (norm > 1e-9)
        qn = np.where(valid[:, None], q / np.where(norm > 1e-9, norm, 1.0)[:, None],
                      np.array([0.0, 0.0, 0.0, 1.0]))
        beacon = None if self.beacon_at is None else np.asarray(self.beacon_at(ks), float)
        off = spot_offset_rad(qn, np.where(valid[:, None], mech, 0.0), self.cfg, beacon)
        rho = np.hypot(off[:, 0], off[:, 1])
        ssum = qpd_sum(rho, self.cfg)
        if noise is not None:
            ssum = ssum + self.cfg.qpd_noise * noise
        out = []
        nan2 = np.full(2, np.nan)
        for i, k in enumerate(ks):
            t_ns = self.epoch_ns + int(k) * self.period_ns
            t_s = (t_ns - self.epoch_ns) * 1e-9
            if valid[i]:
                r = QpdReading(t_s, off[i], float(rho[i]), float(ssum[i]),
                               bool(ssum[i] >= self.cfg.tracking_threshold), mech[i], True)
            else:
                r = QpdReading(t_s, nan2, math.nan, 0.0, False,
                               mech[i] if status[i] == STATUS_FSM_STALE else nan2, False)
            out.append((int(k), t_ns, r, int(status[i])))
        self.next_k = int(k_last) + 1
        return out
