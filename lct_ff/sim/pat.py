"""Pointing, acquisition and tracking offline: the whole Fig 2 loop, sample by sample.

Per sample ``k`` of the gyro grid (``t_k = k / rate_hz``):

1. the as-built plant (:mod:`lct_ff.sim.plant`: its own DAC inverse, mirror, telescope and
   mounting, true parameters drawn from config/plant.yaml, no code of the commander) behind
   the optical head's second-order mirror (:class:`lct_ff.sim.optical_head.MirrorDynamics`)
   gives the spot offset and the received power (the optical head's sum envelope) at ``t_k``
   for the true attitude; a blocked beacon (the bench's fault) is zero power;
2. the QPD splits the power over its quadrants with noise (:mod:`lct_ff.sim.qpd`); the PAT
   controller reads the sum and the offset from the normalised differences
   (:mod:`lct_ff.core.qpd`) with its own calibrated spot width, and steps its state machine
   (:class:`lct_ff.core.pat.PatMachine`);
3. the feed-forward chain (:class:`lct_ff.core.fsm.FsmFeedForward`) computes the command of
   ``t_k`` from the attitude estimate, with the PAT offset of reading ``k − command_delay``
   in the pattern's place (Fig 2: offset − pointing error), and the mirror gets the DAC codes
   ``dac_latency_s`` later.

The loop delay is then ``(command_delay + 1) / rate_hz`` plus the mirror's lag: the
``loop_delay_s`` the tracking controller is designed for. The live graph has the same
structure (``pat`` node, ``fsm_commander``, ``optical_head``) with the host's latencies in place
of these constants; this is its offline twin.

The attitude knowledge is the acquisition Monte-Carlo's ``arw`` model (ADCS reset at 1 Hz with
0.001 deg per axis, the gyro's angle random walk between;
:func:`lct_ff.sim.acquisition.knowledge_error_rotvec`) or ``ideal``.

Two experiments:

- :func:`acquisition_trials`: the Monte-Carlo's trials (beacon uniform in the FOU, sinusoidal
  body drift, :func:`lct_ff.sim.acquisition.trial_draws`), searched from the FOU centre with
  and without the feed-forward: time to ``acquired`` and the fraction acquired in one period.
- :func:`tracking_runs`: the Section IV.C HIL manoeuvre with the spot centred at the start
  (acquired at once), the beacon blocked for ``block_s`` half way: residual and time in FOV
  during ``track`` with/without feed-forward and with/without the tracking loop (without it
  the offset stays where it was acquired: the feed-forward alone), the re-acquisition time
  after the block and the link losses per minute.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import functools
import math

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
from lct_ff.core.pat import (
    JumpFilterSettings,
    KnowledgeJumpFilter,
    PatMachine,
    PatSettings,
    PatState,
    QpdSample,
    design_pi,
)
from lct_ff.core.qpd import normalised_differences, offset_from_differences
from lct_ff.core.quaternion import IDENTITY, quat_from_rotvec, quat_multiply
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import (
    AcquisitionConfig,
    los_fsm,
    trial_draws,
)
from lct_ff.sim.hil_experiment import HilManoeuvre
from lct_ff.sim.optical_head import MirrorDynamics, OpticalHeadConfig
from lct_ff.sim.plant import (
    PlantParams,
    _telescope_frame,
    beacon_optical,
    load_plant,
    mech_from_codes,
    optical_angles,
    rest_beacon_lab,
)
from lct_ff.sim.qpd import SPOT_SIGMA_FOV_FRACTION, quadrant_signals
from lct_ff.sim.truth import integrate_attitude

__all__ = ['PatSimConfig', 'acquisition_trials', 'aggregate', 'default_pat_settings',
           'knowledge_estimate', 'pat_trials', 'quantiles', 'run_loop', 'score_trial',
           'tracking_runs']


@dataclass(frozen=True)
class PatSimConfig:
    """The offline loop's constants (the emulated hardware and the knowledge budget)."""

    rate_hz: float = 200.0
    fov_half_angle_deg: float = 0.025
    in_fov_threshold: float = 0.3
    qpd_noise: float = 0.02
    spot_sigma_fov_fraction: float = SPOT_SIGMA_FOV_FRACTION
    command_delay: int = 2
    dac_latency_s: float = 0.001
    knowledge: str = 'arw'
    #: the feed-forward leaves out the knowledge resets' steps while tracking (None: Fig 2
    #: as printed, the absolute feed-forward always)
    jump_filter: JumpFilterSettings | None = JumpFilterSettings()
    adcs_rate_hz: float = 1.0
    adcs_sigma_deg: float = 0.001
    gyro_arw_deg_rt_s: float = 0.02
    mirror_bandwidth_hz: float = 100.0
    mirror_damping: float = 0.7

    def __post_init__(self):
        if self.knowledge not in ('arw', 'ideal'):
            raise LctFfError(f"knowledge must be 'arw' or 'ideal', got {self.knowledge!r}")
        c = self.command_delay
        if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c <= 100:
            raise LctFfError(f'command_delay must be an integer within 0..100, got {c!r}')

    @property
    def loop_delay_s(self) -> float:
        return (self.command_delay + 1) / self.rate_hz

    @property
    def spot_sigma_rad(self) -> float:
        return self.spot_sigma_fov_fraction * math.radians(self.fov_half_angle_deg)

    def head(self, plant: PlantParams, beacon_lab=None) -> OpticalHeadConfig:
        return OpticalHeadConfig(fov_half_angle_rad=math.radians(self.fov_half_angle_deg),
                                 tracking_threshold=self.in_fov_threshold, qpd_noise=0.0,
                                 mirror_bandwidth_hz=self.mirror_bandwidth_hz,
                                 mirror_damping=self.mirror_damping,
                                 beacon_lab=beacon_lab, plant=plant)

    def acquisition_config(self, fou_deg: float, n_trials: int, seed: int,
                           pattern: str = 'spiral') -> AcquisitionConfig:
        return AcquisitionConfig(fou_half_angle_deg=fou_deg, pattern=pattern,
                                 n_trials=n_trials, seed=seed, rate_hz=self.rate_hz,
                                 qpd_fov_half_deg=self.fov_half_angle_deg,
                                 qpd_threshold=self.in_fov_threshold, qpd_noise=self.qpd_noise,
                                 knowledge=self.knowledge, adcs_rate_hz=self.adcs_rate_hz,
                                 adcs_sigma_deg=self.adcs_sigma_deg,
                                 gyro_arw_deg_rt_s=self.gyro_arw_deg_rt_s)


@functools.lru_cache(maxsize=8)
def _designed_loop(rate_hz, bw_hz, damping, delay_s):
    return design_pi(rate_hz, bw_hz, damping, delay_s)[0]


def default_pat_settings(sim: PatSimConfig, fou_deg: float, pattern: str = 'spiral',
                         **kw) -> PatSettings:
    """PAT settings for a FOU: the Monte-Carlo's pattern pitch and a PI designed for the loop."""
    acq = sim.acquisition_config(fou_deg, 1, 0, pattern)
    pitch = 2.0 * acq.detection_radius_rad * (1.0 - acq.overlap)
    loop = _designed_loop(sim.rate_hz, sim.mirror_bandwidth_hz, sim.mirror_damping,
                          sim.loop_delay_s)
    reacq = min(math.radians(fou_deg), max(math.radians(0.05), 1.5 * pitch))
    return PatSettings(acquire_threshold=sim.in_fov_threshold, pattern=pattern,
                       fou_half_angle_rad=math.radians(fou_deg), pattern_pitch_rad=pitch,
                       reacq_fou_rad=reacq, loop=loop, **kw)


def optical_angles_fast(plant: PlantParams, dx: float, dy: float) -> tuple[float, float]:
    """:func:`lct_ff.sim.plant.optical_angles` for one pair of mechanical angles, in scalar
    ``math`` arithmetic (the loop's per-sample path; tested equal to the plant's to 1e-13).

    The rest normal ``ẑ`` turned about the leaning y hinge ``(−sin ε, cos ε, 0)`` by ``δy`` is
    ``(cos ε sin δy, sin ε sin δy, cos δy)``; then about x̂ by ``s + δx``; the beam reflects,
    ``r = ẑ − 2 n_z n``, and the telescope frame of the plant reads its angles.
    """
    eps = plant.non_orthogonality_rad
    sdy, cdy = math.sin(dy), math.cos(dy)
    n1x, n1y, n1z = math.cos(eps) * sdy, math.sin(eps) * sdy, cdy
    a = plant.fold_angle_rad + dx
    ca, sa = math.cos(a), math.sin(a)
    nx, ny, nz = n1x, n1y * ca - n1z * sa, n1y * sa + n1z * ca
    rx, ry, rz = -2.0 * nz * nx, -2.0 * nz * ny, 1.0 - 2.0 * nz * nz
    e_x, e_y, _ = _telescope_axes(plant.fold_angle_nominal_rad)
    tx = math.asin(max(-1.0, min(1.0, rx * e_x[0] + ry * e_x[1] + rz * e_x[2])))
    ty = math.asin(max(-1.0, min(1.0, rx * e_y[0] + ry * e_y[1] + rz * e_y[2])))
    scale = (1.0 + plant.distortion_per_rad2 * (tx * tx + ty * ty)) / plant.magnification
    return tx * scale, ty * scale


@functools.lru_cache(maxsize=16)
def _telescope_axes(fold_nominal_rad: float):
    """The plant's telescope frame (its own function, read once per fold angle)."""
    return tuple(tuple(float(c) for c in v) for v in _telescope_frame(fold_nominal_rad))


def spot_from_phi(phi, v) -> tuple[tuple[float, float], float]:
    """Spot offset (gimbal angles of ``R(φ)ᵀ v``) and its angle to the line of sight, scalar
    (:func:`lct_ff.sim.plant.spot_offset` and :func:`~lct_ff.sim.plant.residual_rad`):
    with ``w = R(φ)ᵀ v`` and ``ℓ = R(φ) ẑ``, ``ℓ·v = w_z`` and ``|ℓ × v| = |(w_x, w_y)|``."""
    px, py = phi
    cx, sx, cy, sy = math.cos(px), math.sin(px), math.cos(py), math.sin(py)
    x1, y1, z1 = v[0], cx * v[1] + sx * v[2], -sx * v[1] + cx * v[2]
    wx, wy, wz = cy * x1 - sy * z1, y1, sy * x1 + cy * z1
    off = (math.atan2(-wy, wz), math.asin(max(-1.0, min(1.0, wx))))
    return off, math.atan2(math.hypot(wx, wy), wz)


class PlantHead:
    """The as-built plant behind the mirror dynamics, read as the optical head reads it.

    ``apply_dac(t, codes)``: the codes reach the mirror driver at ``t`` (the plant's own DAC
    inverse gives the commanded angles, the second-order mirror follows);
    ``observe(t, v_opt) -> (offset (2,), power)``: the spot offset and the noise-free sum
    envelope (zero outside the FOV) for the beacon direction ``v_opt`` in the optical frame
    (:func:`lct_ff.sim.plant.beacon_optical` of the true attitude, batched by the caller);
    before any command the power is zero and the offset NaN.
    """

    def __init__(self, plant: PlantParams, head: OpticalHeadConfig):
        self.plant = plant
        self.head = head
        self.mirror = MirrorDynamics(head)
        self.n_commands = 0
        self._fov = head.fov_half_angle_rad
        self._two_sig2 = 2.0 * head.spot_sigma_rad ** 2

    def apply_dac(self, t_s: float, codes) -> None:
        c = np.asarray(codes, float)
        if c.shape == (2,) and np.all(np.isfinite(c)):
            self.mirror.command(t_s, mech_from_codes(self.plant, c))
            self.n_commands += 1

    def observe(self, t_s: float, v_opt):
        if not self.n_commands:
            return np.full(2, np.nan), 0.0
        mech = self.mirror.position(t_s)
        phi = optical_angles_fast(self.plant, float(mech[0]), float(mech[1]))
        off, rho = spot_from_phi(phi, v_opt)
        power = math.exp(-rho * rho / self._two_sig2) if rho <= self._fov else 0.0
        return np.array(off), power


@functools.lru_cache(maxsize=4)
def as_built_plant(path: str | None = None) -> PlantParams:
    """The true plant of a plant file (default config/plant.yaml)."""
    return load_plant(path).draw()


def beacon_at_offset(plant: PlantParams, beta_rad) -> np.ndarray:
    """Lab direction of a beacon ``β`` (2,) rad ex-aperture from the as-built boresight at
    rest (mirror at its rest codes, body at the identity)."""
    mech = mech_from_codes(plant, np.array(plant.rest_codes, float))
    phi0 = optical_angles(plant, mech)
    return plant.opt_from_body.T @ los_fsm(phi0 + np.asarray(beta_rad, float))


def run_loop(sim: PatSimConfig, t_s, q_true, q_est, beacon_lab, settings: PatSettings | None,
             *, compensate: bool = True, blocked=None, rng=None, stop_when=None,
             fsm: FsmChainConfig | None = None, plant: PlantParams | None = None) -> dict:
    """One closed-loop run (module doc); returns per-sample arrays and the machine.

    ``beacon_lab`` the beacon's lab direction (:func:`beacon_at_offset`); ``plant`` the true
    plant (default :func:`as_built_plant`).

    ``settings`` None: no PAT controller, the offset stays zero (the feed-forward alone, the
    optical head's hold). ``blocked`` (N,) bool: the beacon is blocked at those samples.
    ``stop_when(k, machine) -> bool`` ends the run early (e.g. at acquisition).
    """
    t = np.asarray(t_s, float)
    n = t.size
    fsm = fsm or FsmChainConfig()
    plant = plant if plant is not None else as_built_plant()
    head = PlantHead(plant, sim.head(plant))
    v_opt = beacon_optical(plant, q_true, beacon_lab)       # the beacon, batched
    ff = FsmFeedForward(fsm, None, compensate=compensate)
    machine = PatMachine(settings, t0_s=float(t[0])) if settings is not None else None
    rng = rng if rng is not None else np.random.default_rng(0)
    z = rng.standard_normal((n, 4))
    sigma_true, sigma_cal = sim.spot_sigma_rad, (
        sim.spot_sigma_rad if settings is None else sim.spot_sigma_rad)
    blocked = np.zeros(n, bool) if blocked is None else np.asarray(blocked, bool)
    out = {'t_s': t, 'offset_rad': np.full((n, 2), np.nan), 'sum': np.zeros(n),
           'state': np.full(n, -1, np.int8), 'pat_offset_rad': np.zeros((n, 2)),
           'valid': np.zeros(n, bool)}
    offsets = np.zeros((n, 2))
    states = np.full(n, -1, int)
    jf = KnowledgeJumpFilter(sim.jump_filter) if sim.jump_filter is not None else None
    d = sim.command_delay
    last = n
    for k in range(n):
        tk = float(t[k])
        off_true, p_true = head.observe(tk, v_opt[k])
        valid = bool(np.all(np.isfinite(off_true)))
        power = 0.0 if (blocked[k] or not valid) else p_true
        quads = quadrant_signals(off_true[None] if valid else np.zeros((1, 2)),
                                 np.array([power]), sigma_true, sim.qpd_noise, z[k])
        diff, ssum = normalised_differences(quads)
        s = float(ssum[0])
        out['sum'][k] = s
        out['valid'][k] = valid
        if valid:
            out['offset_rad'][k] = off_true
        if machine is not None:
            e = offset_from_differences(diff[0], sigma_cal)
            po = machine.step(tk, QpdSample(tk, s, tuple(e), valid=valid or k == 0))
            offsets[k] = po.offset_rad
            states[k] = int(po.state)
            out['state'][k] = int(po.state)
        cmd_off = offsets[k - d] if (machine is not None and k >= d) else (
            offsets[0] if machine is not None else np.zeros(2))
        out['pat_offset_rad'][k] = cmd_off
        # the commander knows the state that came with the offset it uses
        st_cmd = states[k - d] if (machine is not None and k >= d) else -1
        efilt = None
        if jf is not None and machine is not None:
            engaged = st_cmd in (int(PatState.ACQUIRED), int(PatState.TRACK))

            def efilt(e, tk=tk, engaged=engaged):
                return jf.filter(tk, e, engaged)
        cmd = ff.step(tk, q_est[k], IDENTITY, offset_rad=cmd_off, error_filter=efilt)
        head.apply_dac(tk + sim.dac_latency_s, cmd.dac)
        if stop_when is not None and machine is not None and stop_when(k, machine):
            last = k + 1
            break
    for key in ('t_s', 'offset_rad', 'sum', 'state', 'pat_offset_rad', 'valid'):
        out[key] = out[key][:last]
    out['residual_rad'] = np.hypot(out['offset_rad'][:, 0], out['offset_rad'][:, 1])
    out['in_fov'] = out['valid'] & (out['sum'] >= sim.in_fov_threshold)
    out['machine'] = machine
    out['ff_saturated'] = ff.n_saturated
    out['ff_jumps_left_out'] = jf.n_jumps if jf is not None else 0
    return out


def _estimate(sim: PatSimConfig, t, q_true, rng) -> np.ndarray:
    """The ``arw`` knowledge model of :func:`lct_ff.sim.acquisition.knowledge_error_rotvec`
    (ADCS error at each 1 Hz update, the gyro's angle random walk since), with the ADCS errors
    and the walk drawn from two streams of ``rng``'s seed sequence: a trial's knowledge error
    does not depend on how long it runs."""
    if sim.knowledge == 'ideal':
        return q_true
    g_adcs, g_walk = (np.random.default_rng(s) for s in rng.bit_generator.seed_seq.spawn(2))
    dt = np.diff(t, prepend=t[0])
    seg = np.floor((t - t[0]) * sim.adcs_rate_hz + 1e-9).astype(int)
    arw = math.radians(sim.gyro_arw_deg_rt_s)
    inc = g_walk.standard_normal((t.size, 3)) * (arw * np.sqrt(dt))[:, None]
    new_seg = np.concatenate([[True], seg[1:] != seg[:-1]])
    inc[new_seg] = 0.0
    walk = np.cumsum(inc, axis=0)
    start = np.maximum.accumulate(np.where(new_seg, np.arange(t.size), 0))
    walk -= walk[start]
    n_seg = int(seg.max()) + 1
    adcs = g_adcs.standard_normal((max(n_seg, 1), 3)) * math.radians(sim.adcs_sigma_deg)
    return quat_multiply(quat_from_rotvec(walk + adcs[seg]), q_true)


def _quantiles(x) -> dict:
    x = np.asarray([v for v in x if np.isfinite(v)], float)
    if not x.size:
        return {'median': None, 'p90': None, 'n': 0}
    return {'median': round(float(np.median(x)), 4), 'p90': round(float(np.quantile(x, 0.9)), 4),
            'n': int(x.size)}


#: the ``arw`` knowledge model and the median/p90 summary, for the other offline models
#: (:mod:`lct_ff.sim.two_terminals`)
knowledge_estimate = _estimate
quantiles = _quantiles


def acquisition_trials(sim: PatSimConfig, fou_deg: float, n_trials: int, seed: int = 0,
                       pattern: str = 'spiral', progress=None) -> dict:
    """Time to ``acquired`` per trial, with and without feed-forward (module doc).

    A trial runs one pattern period; its time is the reading that made the state
    ``acquired`` (inf when none). Returns per-column ``acquisition_time_s`` (median, p90 over
    the acquired trials), ``acquired_fraction`` and the per-trial times.
    """
    settings = default_pat_settings(sim, fou_deg, pattern)
    acq = sim.acquisition_config(fou_deg, n_trials, seed, pattern)
    beacon, drift = trial_draws(acq)
    period = settings.full_pattern.period_s
    t = np.arange(int(round(period * sim.rate_hz)) + 1) / sim.rate_hz
    times = {True: np.full(n_trials, np.inf), False: np.full(n_trials, np.inf)}
    plant = as_built_plant()
    for i in range(n_trials):
        w, wd = drift.omega(t, i)
        q_true = integrate_attitude(t, w, IDENTITY, wd)
        q_est = _estimate(sim, t, q_true, np.random.default_rng([seed, i, 1]))
        b_lab = beacon_at_offset(plant, beacon[i])
        for ff in (True, False):
            res = run_loop(sim, t, q_true, q_est, b_lab, settings, compensate=ff,
                           rng=np.random.default_rng([seed, i, 2, int(ff)]),
                           stop_when=lambda k, m: m.n_acquisitions > 0)
            m = res['machine']
            hit = [tr[0] for tr in m.transitions if tr[2] == 'acquired']
            if hit:
                times[ff][i] = hit[0] - t[0]
        if progress is not None:
            progress(i)
    out = {'fou_deg': fou_deg, 'pattern': pattern, 'period_s': period, 'n_trials': n_trials}
    for ff, key in ((True, 'ff'), (False, 'no_ff')):
        tt = times[ff]
        out[key] = {'acquisition_time_s': _quantiles(tt[tt <= period]),
                    'acquired_fraction': round(float(np.mean(tt <= period)), 4),
                    'times_s': [round(float(v), 4) if np.isfinite(v) else None for v in tt]}
    a, b = out['ff']['acquisition_time_s']['median'], out['no_ff']['acquisition_time_s']['median']
    out['median_time_ratio_ff_over_no_ff'] = (round(a / b, 4) if a and b else None)
    return out


def _track_metrics(res: dict, t0_s: float, exclude) -> dict:
    t = res['t_s']
    win = (t >= t0_s) & ~exclude
    st = res['state']
    if res['machine'] is not None:
        sel = win & (st == int(PatState.TRACK))
    else:
        sel = win
    r = res['residual_rad'][sel]
    r = np.where(np.isfinite(r), r, np.inf)
    fin = r[np.isfinite(r)]
    return {'tracking_residual_rms_urad': (round(float(np.sqrt(np.mean(fin ** 2))) * 1e6, 2)
                                           if fin.size else None),
            'time_in_fov_fraction': (round(float(np.mean(res['in_fov'][sel])), 5)
                                     if sel.any() else None),
            'samples': int(sel.sum())}


def tracking_runs(sim: PatSimConfig, n_runs: int, duration_s: float = 20.0, seed: int = 0,
                  block_s: float = 2.0, fou_deg: float = 0.1, progress=None) -> dict:
    """The HIL manoeuvre tracked with and without feed-forward and the loop (module doc)."""
    if not duration_s > 2.0 * block_s + 4.0:
        raise LctFfError(f'duration_s ({duration_s:g}) must exceed 2 block_s + 4 s')
    settings = default_pat_settings(sim, fou_deg)
    t = np.arange(int(round(duration_s * sim.rate_hz)) + 1) / sim.rate_hz
    b0, b1 = duration_s / 2.0, duration_s / 2.0 + block_s
    blocked = (t >= b0) & (t < b1)
    # the block and what follows until the link is back are scored separately
    cols = {(ff, loop): [] for ff in (True, False) for loop in (True, False)}
    reacq, losses, track_min = [], 0, 0.0
    b_lab = rest_beacon_lab(as_built_plant())
    keep = None
    for i in range(n_runs):
        man = HilManoeuvre(duration_s=duration_s, seed=seed + 7 + i)
        w = man.omega_body_rad_s(t)
        q_true = integrate_attitude(t, w, IDENTITY, man.omega_dot_body_rad_s2(t))
        q_est = _estimate(sim, t, q_true, np.random.default_rng([seed, i, 3]))
        for ff in (True, False):
            for loop in (True, False):
                res = run_loop(sim, t, q_true, q_est, b_lab, settings if loop else None,
                               compensate=ff, blocked=blocked,
                               rng=np.random.default_rng([seed, i, 4, int(ff)]))
                excl = blocked.copy()
                if loop:
                    m = res['machine']
                    back = [tr[0] for tr in m.transitions if tr[2] == 'acquired' and tr[0] >= b1]
                    t_back = back[0] if back else math.inf
                    excl |= (t >= b0) & (t < t_back)
                    if ff:
                        reacq.append(t_back - b1)
                        # losses other than the injected block's
                        lost = [tr[0] for tr in m.transitions if tr[2] == 'lost'
                                and not b0 <= tr[0] < b1 + 0.5]
                        losses += len(lost)
                        track_min += float(np.sum(res['state'] == int(PatState.TRACK))) / \
                            sim.rate_hz / 60.0
                        if keep is None:
                            keep = {'t_s': t, 'blocked': blocked}
                cols[(ff, loop)].append(_track_metrics(res, 1.0, excl))
                if i == 0:
                    keep = keep or {}
                    keep[(ff, loop)] = res
        if progress is not None:
            progress(i)

    def pool(rows):
        r = [x for x in rows if x['samples']]
        if not r:
            return {'tracking_residual_rms_urad': None, 'time_in_fov_fraction': None}
        n = np.array([x['samples'] for x in r], float)
        rms = np.array([x['tracking_residual_rms_urad'] or np.nan for x in r])
        fov = np.array([x['time_in_fov_fraction'] for x in r])
        return {'tracking_residual_rms_urad': round(float(np.sqrt(np.nansum(n * rms ** 2)
                                                                 / n.sum())), 2),
                'time_in_fov_fraction': round(float(np.sum(n * fov) / n.sum()), 5),
                'runs': len(r)}
    out = {'n_runs': n_runs, 'duration_s': duration_s, 'block_s': block_s,
           'block_start_s': b0, 'loop': settings.loop.__dict__ | {},
           'ff_loop': pool(cols[(True, True)]), 'ff_only': pool(cols[(True, False)]),
           'loop_only': pool(cols[(False, True)]), 'neither': pool(cols[(False, False)]),
           'reacquisition_time_s': _quantiles(reacq) | {
               'max': round(float(max(reacq)), 4) if reacq else None,
               'all_s': [round(float(v), 4) for v in reacq]},
           'link_losses_per_min': round(losses / track_min, 4) if track_min else None,
           'link_losses': losses, 'track_minutes': round(track_min, 3)}
    a, b = out['ff_loop']['tracking_residual_rms_urad'], out['ff_only'][
        'tracking_residual_rms_urad']
    out['residual_ratio_ff_only_over_ff_loop'] = round(b / a, 3) if a and b else None
    out['_keep'] = keep
    return out


def replace_settings(settings: PatSettings, **kw) -> PatSettings:
    return replace(settings, **kw)


# --------------------------------------------------------------------------------------------
# trials with tracking and a block: one scoring for the live graph and its offline twin
# --------------------------------------------------------------------------------------------
def score_trial(t_rel_s, state, residual_rad, in_fov, period_s: float, block_s=None,
                loss_guard_s: float = 0.5) -> dict:
    """The figures of one trial from its per-reading series (time from the window start).

    ``state`` the PAT state per reading (-1: no reading), ``residual_rad`` the true spot
    offset's magnitude, ``in_fov`` the sum at or above the in-FOV threshold. ``block_s``
    ``(start, end)`` of the beacon block (s from the window start) or None.

    - ``acquisition_time_s``: the first reading in ``acquired`` (inf when none within one
      pattern period);
    - track figures over the readings in ``track`` from the acquisition on, leaving out the
      block and the time until re-acquisition: ``track_n``, ``track_sq_sum`` (Σ residual²),
      ``track_in_fov_n``;
    - ``reacquisition_time_s``: from the block's end to the first ``acquired`` after it, when
      the link was in ``track`` at the block's start (else None);
    - ``losses``: ``track -> lost`` transitions other than the block's (from its start to
      ``loss_guard_s`` after its end), ``track_s`` the time in ``track``.
    """
    t = np.asarray(t_rel_s, float)
    st = np.asarray(state, int)
    rho = np.asarray(residual_rad, float)
    fov = np.asarray(in_fov, bool)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    acq = np.flatnonzero(st == int(PatState.ACQUIRED))
    t_acq = float(t[acq[0]]) if acq.size else math.inf
    out = {'acquisition_time_s': t_acq if t_acq <= period_s + 1e-9 else math.inf}
    excl = np.zeros(t.size, bool)
    out['reacquisition_time_s'] = None
    if block_s is not None:
        b0, b1 = block_s
        before = np.flatnonzero(t < b0)
        was_tracking = before.size and st[before[-1]] == int(PatState.TRACK)
        back = np.flatnonzero((t >= b1) & (st == int(PatState.ACQUIRED)))
        t_back = float(t[back[0]]) if back.size else math.inf
        excl = (t >= b0) & (t < t_back)
        if was_tracking:
            out['reacquisition_time_s'] = t_back - b1
    sel = (t >= t_acq) & ~excl & (st == int(PatState.TRACK)) & np.isfinite(rho)
    out['track_n'] = int(sel.sum())
    out['track_sq_sum'] = float(np.sum(rho[sel] ** 2))
    out['track_in_fov_n'] = int(np.sum(fov[sel]))
    trans = np.flatnonzero((st[1:] == int(PatState.LOST)) & (st[:-1] == int(PatState.TRACK))) + 1
    t_loss = t[trans]
    if block_s is not None:
        t_loss = t_loss[~((t_loss >= block_s[0]) & (t_loss < block_s[1] + loss_guard_s))]
    out['losses'] = int(t_loss.size)
    out['track_s'] = float(np.sum(st == int(PatState.TRACK)) * dt)
    return out


def aggregate(rows: list, period_s: float) -> dict:
    """The column figures of a set of trials (:func:`score_trial` rows)."""
    tt = np.array([r['acquisition_time_s'] for r in rows], float)
    n = len(rows)
    acquired = np.isfinite(tt)
    frac = float(acquired.mean()) if n else math.nan
    tn = sum(r['track_n'] for r in rows)
    re = [r['reacquisition_time_s'] for r in rows if r['reacquisition_time_s'] is not None]
    track_min = sum(r['track_s'] for r in rows) / 60.0
    times = tt[acquired]
    out = {'n_trials': n,
           'acquired_fraction': round(frac, 4),
           'acquired_fraction_se': round(math.sqrt(max(frac * (1 - frac), 1e-12) / n), 4),
           'acquisition_time_s': _quantiles(times),
           # E[min(T, period)]: a failure counts as the whole period (lct-ff acquire's
           # restricted mean), comparable between columns of different success rates
           'restricted_mean_time_s': (round(float(np.mean(np.minimum(tt, period_s))), 4)
                                      if n else None),
           # the standard error of a median, normal approximation: 1.2533 s / sqrt(n)
           'acquisition_time_median_se_s': (round(1.2533 * float(np.std(times, ddof=1))
                                                  / math.sqrt(times.size), 4)
                                            if times.size > 1 else None),
           'tracking_residual_rms_urad': (round(math.sqrt(sum(r['track_sq_sum'] for r in rows)
                                                          / tn) * 1e6, 2) if tn else None),
           'time_in_fov_fraction': (round(sum(r['track_in_fov_n'] for r in rows) / tn, 5)
                                    if tn else None),
           'reacquisition_time_s': _quantiles(re) | {
               'max': round(float(max(re)), 4) if re else None,
               'within_one_period': (round(float(np.mean(np.array(re) <= period_s)), 4)
                                     if re else None)},
           'link_losses': int(sum(r['losses'] for r in rows)),
           'link_losses_per_min': (round(sum(r['losses'] for r in rows) / track_min, 4)
                                   if track_min > 0 else None),
           'track_minutes': round(track_min, 3),
           'times_s': [round(float(v), 4) if np.isfinite(v) else None for v in tt]}
    return out


def pat_trials(sim: PatSimConfig, fou_deg: float, n_trials: int, seed: int = 0,
               pattern: str = 'spiral', track_s: float = 0.0, block=None,
               settings: PatSettings | None = None, compensate: bool = True,
               progress=None, keep: int | None = None, only=None) -> dict:
    """The Monte-Carlo's trials through the offline loop: search from the FOU centre for one
    pattern period, then ``track_s`` more, the beacon blocked over ``block`` ``(start, end)``
    (s from the trial start) when given. Returns :func:`aggregate` of the trials plus
    ``rows`` (and ``kept``: the series of trial ``keep``). ``only``: run these trial indices
    alone (the draws are still those of ``n_trials``: a trial's beacon depends on the count)."""
    settings = settings or default_pat_settings(sim, fou_deg, pattern)
    acq = sim.acquisition_config(fou_deg, n_trials, seed, pattern)
    beacon, drift = trial_draws(acq)
    period = settings.full_pattern.period_s
    t = np.arange(int(round((period + track_s) * sim.rate_hz)) + 1) / sim.rate_hz
    blocked = np.zeros(t.size, bool) if block is None else (t >= block[0]) & (t < block[1])
    plant = as_built_plant()
    rows, kept = [], None
    for i in (range(n_trials) if only is None else only):
        w, wd = drift.omega(t, i)
        q_true = integrate_attitude(t, w, IDENTITY, wd)
        q_est = _estimate(sim, t, q_true, np.random.default_rng([seed, i, 1]))
        b_lab = beacon_at_offset(plant, beacon[i])
        stop = (lambda k, m: m.n_acquisitions > 0) if track_s == 0 else None
        res = run_loop(sim, t, q_true, q_est, b_lab, settings, compensate=compensate,
                       blocked=blocked, rng=np.random.default_rng([seed, i, 2, int(compensate)]),
                       stop_when=stop)
        rows.append(score_trial(res['t_s'], res['state'], res['residual_rad'], res['in_fov'],
                                period, block))
        if keep == i:
            kept = res | {'blocked': blocked[:res['t_s'].size]}
        if progress is not None:
            progress(i)
    out = aggregate(rows, period) | {'period_s': period, 'fou_deg': fou_deg,
                                     'pattern': pattern, 'compensate': compensate}
    out['rows'] = rows
    if kept is not None:
        out['kept'] = kept
    return out
