"""Seeded Monte-Carlo of link acquisition with and without feed-forward compensation.

Model (every choice is a parameter of :class:`AcquisitionConfig`; numbers from the paper)
----------------------------------------------------------------------------------------
- **Geometry.** At ``t = 0`` the terminal's target attitude is the identity (hexapod frame =
  inertial frame). The FSM frame is related to the hexapod frame by the Eq 10 axis map, so the
  nominal line of sight is FSM ``+z`` = hexapod ``−x``. An ex-aperture FSM optical angle
  ``φ = (φx, φy)`` turns the line of sight to ``b_fsm(φ) = Rx(φx) Ry(φy) ẑ`` (active rotations
  about the FSM axes), seen in the inertial frame as ``Λ(q_true)ᵀ Tᵀ b_fsm(φ)``.
- **Beacon.** The link partner's beacon arrives from ``Tᵀ b_fsm(β)`` with ``β`` uniform in the
  disk of radius FOU (±0.1 or ±0.2 deg, Section II.A: the FOU is a 3σ bound, uniform in the
  disk is the conservative reading: it does not favour patterns that start at the centre).
- **Body-pointing disturbance.** ``drift_model='sinusoid'`` (default): per body axis a sum of
  ``drift_components`` sinusoids with random frequencies in ``drift_freq_hz`` and random
  phases; their rate amplitudes add up to ``drift_rate_deg_s / √2`` per axis, so the
  line-of-sight rate never exceeds the worst case 0.1 deg/s of Table 1 (3U CubeL, 3σ) and the
  acceleration stays below the 0.4 deg/s² of the HIL manoeuvres (Section IV.C).
  ``drift_model='constant'``: the line of sight drifts at exactly ``drift_rate_deg_s`` in a
  random direction for the whole run (the worst case taken literally). The attitude truth is
  integrated exactly (:func:`lct_ff.sim.truth.integrate_attitude`).
- **Attitude knowledge.** ``knowledge='gyro'`` (default): the project's estimator chain, i.e.
  the IAM-20380 model measuring the true rate (:mod:`lct_ff.sim.gyro_model`, noise PSD
  ``gyro_arw_deg_rt_s``² = the paper's 0.02² dps²/Hz) and Eq 6-7 quaternion propagation
  (:mod:`lct_ff.core.propagation`) reset at 1 Hz ADCS updates that carry a knowledge error of
  ``adcs_sigma_deg`` per axis (Table 1: 0.003 deg 3σ for the best bus).
  ``knowledge='arw'``: a fast statistical stand-in with the same error budget (ADCS error at
  each update plus the integrated angle random walk since it). ``knowledge='ideal'``: the
  truth (upper bound of the method).
- **FSM.** The full Eq 8-18 chain (:func:`lct_ff.core.fsm.feed_forward_batch`) turns the
  estimate and the pattern into mechanical commands inside the limits; the beam goes where the
  *commanded* mechanical angles send it (exact reflection model). Without compensation the
  bare pattern is commanded.
- **Detection.** QPD field of view of half-angle ``qpd_fov_half_deg`` (tens of mdeg,
  Section II.A). The sum signal, normalised to the on-axis value, falls off as a Gaussian of
  width ``fov/2`` with the off-axis angle ``ρ`` and is zero outside the FOV; Gaussian noise of
  ``qpd_noise`` is added per sample. A detection is ``detect_samples`` consecutive samples
  above ``qpd_threshold`` (Fig 7b: power sum vs acquisition threshold).
- **Patterns.** Spiral or grid over the FOU with arm/line spacing ``2 ρ_det (1 − overlap)``
  (``ρ_det``: the noise-free detection radius), periods scaled from the paper's 3.2 s / 30.2 s
  at ±0.1 deg by the covered area.

Metrics per case (with and without compensation)
------------------------------------------------
- ``p_acquire``: fraction of trials detecting the beacon within one pattern period;
- ``mean_time_s``: mean time to acquisition over the trials that acquired within the horizon
  of ``n_periods`` periods (``restricted_mean_time_s`` = E[min(T, horizon)] counts failures
  as the horizon and is defined even when nothing is acquired);
- ``time_in_fov``: mean fraction of a ``hold_s`` hold (no pattern, beacon starting at the QPD
  centre, as on the HIL bench) during which the sum signal is above the threshold.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
import math
from pathlib import Path

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, feed_forward_batch
from lct_ff.core.patterns import make_pattern
from lct_ff.core.propagation import quaternion_propagation_batch
from lct_ff.core.quaternion import IDENTITY, _attitude_matrix, quat_from_rotvec, quat_multiply
from lct_ff.env import progress_bar
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro
from lct_ff.sim.truth import integrate_attitude

KNOWLEDGE_MODELS = ('gyro', 'arw', 'ideal')
#: trials simulated together (memory ~ CHUNK_SAMPLES x 4 quaternion floats per array)
MAX_CHUNK_TRIALS = 32
CHUNK_SAMPLES = 2_000_000
#: 'sinusoid': bounded ADCS limit-cycle-like wander; 'constant': a constant worst-case rate
DRIFT_MODELS = ('sinusoid', 'constant')


@dataclass(frozen=True)
class AcquisitionConfig:
    """Monte-Carlo settings (angles in degrees for readability; converted internally)."""

    fou_half_angle_deg: float = 0.2
    pattern: str = 'spiral'
    n_trials: int = 200
    seed: int = 0
    rate_hz: float = 200.0
    overlap: float = 0.2
    period_s: float | None = None
    n_periods: int = 3
    drift_rate_deg_s: float = 0.1
    drift_freq_hz: tuple = (0.05, 0.5)
    drift_components: int = 3
    drift_model: str = 'sinusoid'
    qpd_fov_half_deg: float = 0.025
    qpd_threshold: float = 0.3
    qpd_noise: float = 0.02
    detect_samples: int = 2
    hold_s: float = 30.0
    knowledge: str = 'gyro'
    adcs_rate_hz: float = 1.0
    adcs_sigma_deg: float = 0.001
    gyro_arw_deg_rt_s: float = 0.02
    fsm: FsmChainConfig = field(default_factory=FsmChainConfig)

    def __post_init__(self):
        def pos(name, integer=False):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) \
                and v > 0 and (not integer or float(v).is_integer())
            if not ok:
                raise LctFfError(f'{name} must be a positive {"integer" if integer else "number"}'
                                 f', got {v!r}')
            object.__setattr__(self, name, int(v) if integer else float(v))

        for name in ('fou_half_angle_deg', 'rate_hz', 'drift_rate_deg_s', 'qpd_fov_half_deg',
                     'hold_s', 'adcs_rate_hz'):
            pos(name)
        for name in ('n_trials', 'n_periods', 'drift_components', 'detect_samples'):
            pos(name, integer=True)
        for name in ('adcs_sigma_deg', 'gyro_arw_deg_rt_s', 'qpd_noise'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise LctFfError(f'{name} must be a finite number >= 0, got {v!r}')
        if self.pattern not in ('spiral', 'grid'):
            raise LctFfError(f"pattern must be 'spiral' or 'grid', got {self.pattern!r}")
        if self.drift_model not in DRIFT_MODELS:
            raise LctFfError(f'drift_model must be one of {DRIFT_MODELS}, got '
                             f'{self.drift_model!r}')
        if self.knowledge not in KNOWLEDGE_MODELS:
            raise LctFfError(f'knowledge must be one of {KNOWLEDGE_MODELS}, got '
                             f'{self.knowledge!r}')
        if not 0.0 < float(self.qpd_threshold) < 1.0:
            raise LctFfError(f'qpd_threshold must be within (0, 1) of the on-axis sum signal, '
                             f'got {self.qpd_threshold!r}')
        lo, hi = (float(v) for v in self.drift_freq_hz)
        if not 0 < lo <= hi:
            raise LctFfError(f'drift_freq_hz must be (low, high) with 0 < low <= high, got '
                             f'{self.drift_freq_hz!r}')
        object.__setattr__(self, 'drift_freq_hz', (lo, hi))
        if self.period_s is not None:
            pos('period_s')
        if not isinstance(self.fsm, FsmChainConfig):
            raise LctFfError('fsm must be an FsmChainConfig')

    # ------------------------------------------------------------------ derived
    @property
    def detection_radius_rad(self) -> float:
        """Noise-free detection radius: ``S(ρ) = exp(−ρ²/2σ²) = threshold``, σ = FOV/2."""
        sigma = 0.5 * math.radians(self.qpd_fov_half_deg)
        return min(math.radians(self.qpd_fov_half_deg),
                   sigma * math.sqrt(2.0 * math.log(1.0 / self.qpd_threshold)))

    def make_pattern(self):
        return make_pattern(self.pattern, math.radians(self.fou_half_angle_deg),
                            2.0 * self.detection_radius_rad, self.overlap, self.period_s)

    def to_dict(self) -> dict:
        d = asdict(self)
        d['fsm'] = self.fsm.to_params()
        d['detection_radius_deg'] = math.degrees(self.detection_radius_rad)
        return d


# --------------------------------------------------------------------------------------------
# pieces (pure, vectorised)
# --------------------------------------------------------------------------------------------
def los_fsm(phi_rad) -> np.ndarray:
    """Line of sight ``Rx(φx) Ry(φy) ẑ`` in the FSM frame for ex-aperture angles (..., 2)."""
    phi = np.asarray(phi_rad, float)
    px, py = phi[..., 0], phi[..., 1]
    return np.stack([np.sin(py), -np.sin(px) * np.cos(py), np.cos(px) * np.cos(py)], -1)


def angles_from_los_fsm(v) -> np.ndarray:
    """Inverse of :func:`los_fsm`: ``(φx, φy)`` (rad) of a unit FSM-frame direction."""
    v = np.asarray(v, float)
    return np.stack([np.arctan2(-v[..., 1], v[..., 2]),
                     np.arcsin(np.clip(v[..., 0], -1.0, 1.0))], -1)


def beam_inertial(q_true, phi_rad, axis_map) -> np.ndarray:
    """Inertial line of sight of the steered beam: ``Λ(q)ᵀ Tᵀ b_fsm(φ)``, shape (..., 3)."""
    b_hxp = np.einsum('ji,...j->...i', np.asarray(axis_map, float), los_fsm(phi_rad))
    return np.einsum('...ji,...j->...i', _attitude_matrix(np.asarray(q_true, float)), b_hxp)


def uniform_disk(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """``n`` points uniform in a disk of ``radius``, shape (n, 2)."""
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    a = rng.uniform(0.0, 2 * math.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


@dataclass(frozen=True)
class Drift:
    """Body rate per trial: ``ω_i(t) = c_i + Σ_k a_ik cos(2π f_ik t + φ_ik)`` (rad/s)."""

    amp_rad_s: np.ndarray     # (N, 3, K)
    freq_hz: np.ndarray       # (N, 3, K)
    phase_rad: np.ndarray     # (N, 3, K)
    const_rad_s: np.ndarray   # (N, 3)

    @classmethod
    def draw(cls, rng, n_trials: int, cfg: AcquisitionConfig) -> Drift:
        k = cfg.drift_components
        w = rng.uniform(0.0, 1.0, (n_trials, 3, k))
        w /= w.sum(-1, keepdims=True)
        # rate amplitudes add up to rate/√2 per axis: |ω_los| <= drift_rate (Table 1 worst case)
        amp = w * math.radians(cfg.drift_rate_deg_s) / math.sqrt(2.0)
        f = rng.uniform(*cfg.drift_freq_hz, (n_trials, 3, k))
        ph = rng.uniform(0.0, 2 * math.pi, (n_trials, 3, k))
        const = np.zeros((n_trials, 3))
        if cfg.drift_model == 'constant':
            # transverse axes (hexapod y, z: the line of sight is hexapod -x) at the full rate
            a = rng.uniform(0.0, 2 * math.pi, n_trials)
            const[:, 1] = np.cos(a) * math.radians(cfg.drift_rate_deg_s)
            const[:, 2] = np.sin(a) * math.radians(cfg.drift_rate_deg_s)
            amp = np.zeros_like(amp)
        return cls(amp, f, ph, const)

    def omega(self, t_s: np.ndarray, trial: int) -> tuple[np.ndarray, np.ndarray]:
        """Body rate (T, 3) rad/s and its derivative (T, 3) rad/s² for one trial."""
        arg = 2 * math.pi * self.freq_hz[trial] * t_s[:, None, None] + self.phase_rad[trial]
        a = self.amp_rad_s[trial]
        w = np.sum(a * np.cos(arg), -1) + self.const_rad_s[trial]
        wd = np.sum(-a * 2 * math.pi * self.freq_hz[trial] * np.sin(arg), -1)
        return w, wd


def trial_draws(cfg: AcquisitionConfig, rng: np.random.Generator | None = None
                ) -> tuple[np.ndarray, Drift]:
    """The per-trial draws of :func:`run_acquisition`: beacon offsets (N, 2) rad, uniform in
    the FOU disk (ex-aperture, FSM frame), and the body drift, in that order from
    ``rng`` (default: a generator seeded with ``cfg.seed``, as the Monte-Carlo does). The live
    acquisition trials (:class:`AcquisitionTrials`) draw them here too, so trial ``i`` of the
    graph has the beacon and drift of trial ``i`` of ``lct-ff acquire``."""
    rng = np.random.default_rng(cfg.seed) if rng is None else rng
    beacon = uniform_disk(rng, cfg.n_trials, math.radians(cfg.fou_half_angle_deg))
    return beacon, Drift.draw(rng, cfg.n_trials, cfg)


def knowledge_error_rotvec(rng, t_s: np.ndarray, n_trials: int,
                           cfg: AcquisitionConfig) -> np.ndarray:
    """Knowledge error rotation vectors (T, N, 3) rad of the ``'arw'`` stand-in model.

    At each ADCS update the estimate is reset to the ADCS attitude (error ``N(0, σ_adcs²)`` per
    axis); in between the white gyro rate noise integrates to an angle random walk of
    ``gyro_arw`` (rad/√s). With ``knowledge='ideal'`` zeros.
    """
    shape = (t_s.size, n_trials, 3)
    if cfg.knowledge == 'ideal':
        return np.zeros(shape)
    dt = np.diff(t_s, prepend=t_s[0])
    seg = np.floor((t_s - t_s[0]) * cfg.adcs_rate_hz + 1e-9).astype(int)
    arw = math.radians(cfg.gyro_arw_deg_rt_s)
    inc = rng.normal(0.0, 1.0, shape) * (arw * np.sqrt(dt))[:, None, None]
    new_seg = np.concatenate([[True], seg[1:] != seg[:-1]])
    inc[new_seg] = 0.0
    walk = np.cumsum(inc, axis=0)
    # restart the walk at every update: subtract its value at the segment start
    start_idx = np.maximum.accumulate(np.where(new_seg, np.arange(t_s.size), 0))
    walk -= walk[start_idx]
    adcs = rng.normal(0.0, math.radians(cfg.adcs_sigma_deg), (seg.max() + 1, n_trials, 3))
    return walk + adcs[seg]


def detect(rho_rad: np.ndarray, noise, cfg: AcquisitionConfig) -> np.ndarray:
    """Per-sample detection (T, N) bool: noisy sum signal above threshold (see module doc).

    ``noise`` is ``None``, a :class:`numpy.random.Generator` (drawn here) or standard-normal
    samples of the shape of ``rho_rad`` (scaled by ``qpd_noise``).
    """
    fov = math.radians(cfg.qpd_fov_half_deg)
    sigma = 0.5 * fov
    s = np.where(rho_rad <= fov, np.exp(-0.5 * (rho_rad / sigma) ** 2), 0.0)
    if cfg.qpd_noise > 0 and noise is not None:
        z = noise.normal(0.0, 1.0, s.shape) if isinstance(noise, np.random.Generator) else noise
        s = s + cfg.qpd_noise * z
    return s >= cfg.qpd_threshold


def _trial_normals(seeds, trials, n_samples: int, n_streams: int) -> list[np.ndarray]:
    """Per-trial standard normals, ``n_streams`` arrays of shape (n_samples, len(trials)).

    Each trial has its own generator, so a trial's draws do not depend on how trials are
    grouped into chunks.
    """
    out = [np.empty((n_samples, len(trials))) for _ in range(n_streams)]
    for j, tr in enumerate(trials):
        g = np.random.default_rng(seeds[tr])
        for k in range(n_streams):
            out[k][:, j] = g.standard_normal(n_samples)
    return out


def first_detection(above: np.ndarray, k: int) -> np.ndarray:
    """Index (N,) of the sample completing the first run of ``k`` detections, or -1."""
    run = above.astype(np.int32)
    if k > 1:
        c = np.cumsum(np.concatenate([np.zeros((1,) + above.shape[1:], np.int32), run]), 0)
        run = (c[k:] - c[:-k]) == k   # window ending at sample i+k-1
        idx = np.argmax(run, axis=0)
        return np.where(run.any(axis=0), idx + k - 1, -1)
    idx = np.argmax(above, axis=0)
    return np.where(above.any(axis=0), idx, -1)


# --------------------------------------------------------------------------------------------
# one run (one FOU/pattern, both compensated and uncompensated on the same draws)
# --------------------------------------------------------------------------------------------
@dataclass
class Trace:
    """One trial kept for plotting: inertial beam angles (T, 2) and markers (rad / s)."""

    t_s: np.ndarray
    beam_rad: dict
    beacon_rad: np.ndarray
    acquired_index: dict
    pattern_rad: np.ndarray


def gyro_propagated_estimate(cfg: AcquisitionConfig, t_s: np.ndarray, q_true: np.ndarray,
                             drift: Drift, trial: int, rng) -> np.ndarray:
    """LCT attitude estimate (T, 4) of one trial from the project's estimator chain.

    The IAM-20380 model (:func:`lct_ff.sim.gyro_model.simulate_gyro`: sensor dynamics,
    band-limited noise, 16-bit quantisation) measures the true drift rate on a grid five times
    finer than the output rate; the ADCS samples the truth at ``adcs_rate_hz`` with a
    knowledge error of ``adcs_sigma_deg`` per axis; Eq 6-7 propagation
    (:func:`lct_ff.core.propagation.quaternion_propagation_batch`) fuses both.
    """
    dt = 1.0 / cfg.rate_hz
    t_fine = np.arange(5 * t_s.size) * (dt / 5.0)
    w_fine, _ = drift.omega(t_fine, trial)
    psd = cfg.gyro_arw_deg_rt_s ** 2          # dps²/Hz: ARW (deg/√s) squared
    gcfg = GyroModelConfig(sample_rate_hz=cfg.rate_hz, noise_ts_s=dt,
                           noise_psd_dps2_per_hz=psd)
    t_g, w_meas = simulate_gyro(t_fine, w_fine, gcfg, rng)
    if t_g.size != t_s.size or np.abs(t_g - t_s).max() > 1e-9:
        raise LctFfError('gyro sample instants do not match the command grid')
    step = int(round(cfg.rate_hz / cfg.adcs_rate_hz))
    k = np.arange(0, t_s.size, step)
    noise = rng.normal(0.0, math.radians(cfg.adcs_sigma_deg), (k.size, 3))
    q_adcs = quat_multiply(quat_from_rotvec(noise), q_true[k])
    return quaternion_propagation_batch(t_s[k], q_adcs, t_g, w_meas)


def _truth_and_estimate(cfg, t, drift, trials, err_arw, trial_seeds):
    """True and estimated attitudes (T, n, 4) for the trials of one chunk."""
    n = len(trials)
    q_true = np.empty((t.size, n, 4))
    for j, tr in enumerate(trials):
        w, wd = drift.omega(t, tr)
        q_true[:, j] = integrate_attitude(t, w, IDENTITY, wd)
    if cfg.knowledge == 'gyro':
        q_est = np.empty_like(q_true)
        for j, tr in enumerate(trials):
            q_est[:, j] = gyro_propagated_estimate(
                cfg, t, q_true[:, j], drift, tr, np.random.default_rng(trial_seeds[tr]))
    elif cfg.knowledge == 'arw':
        q_est = quat_multiply(quat_from_rotvec(err_arw[:, trials]), q_true)
    else:
        q_est = q_true
    return q_true, q_est


def _simulate_chunk(cfg, pattern, t, q_true, q_est, beacon_fsm, noise, with_pattern: bool):
    """Detections (T, n) and inertial beams for compensated (True) and bare (False) runs.

    ``noise``: two standard-normal arrays (T, n), the QPD noise of the two runs.
    """
    pat = pattern.offset_rad(t)[:, None, :] if with_pattern else None
    beacon = np.einsum('ji,nj->ni', cfg.fsm.axis_matrix, los_fsm(beacon_fsm))
    out = {}
    beams = {}
    for comp, z in zip((True, False), noise):
        cmd = feed_forward_batch(cfg.fsm, t, q_est, IDENTITY, pat, compensate=comp)
        b = beam_inertial(q_true, cmd.theta_optical_rad, cfg.fsm.axis_map)
        cross = np.linalg.norm(np.cross(b, beacon[None]), axis=-1)
        rho = np.arctan2(cross, np.einsum('tni,ni->tn', b, beacon))
        out[comp] = detect(rho, z, cfg)
        beams[comp] = b
    return out, beams


@dataclass
class RunDetails:
    """Per-trial outcomes of :func:`run_acquisition` (keys True = compensated)."""

    time_s: dict          # acquisition time per trial (s), inf when not acquired
    in_fov: dict          # hold time-in-FOV fraction per trial
    period_s: float
    trace: Trace | None   # the kept trial's traces

    def acquired_in_period(self, compensated: bool) -> np.ndarray:
        return self.time_s[compensated] <= self.period_s


@dataclass
class TrialOutcomes:
    """Per-trial outcomes of trials ``start .. stop - 1`` of a Monte-Carlo
    (:func:`simulate_trials`); keys True = compensated.

    ``first_index``: index on the horizon grid ``j / rate_hz`` of the sample completing the
    first detection (-1: none within the horizon); ``in_fov``: the hold's time-in-FOV fraction.
    """

    start: int
    stop: int
    first_index: dict
    in_fov: dict
    trace: Trace | None = None


def _horizon(cfg: AcquisitionConfig, pattern) -> tuple[float, np.ndarray]:
    horizon_s = cfg.n_periods * pattern.period_s
    return horizon_s, np.arange(int(round(horizon_s * cfg.rate_hz))) / cfg.rate_hz


def simulate_trials(cfg: AcquisitionConfig, start: int = 0, stop: int | None = None,
                    progress: bool = False, keep_trace: int | None = None) -> TrialOutcomes:
    """Trials ``start .. stop - 1`` (default all ``cfg.n_trials``) of the Monte-Carlo of ``cfg``.

    Every random draw of a trial comes from the generator of ``cfg.seed`` made for the whole
    run (the beacons and drifts of all trials, then one seed per stream) or from that trial's
    own generator (``SeedSequence(seed_k).spawn(n_trials)[i]``), never from a generator shared
    by the trials of one range: trial ``i`` has the same draws, and the same outcome bit for
    bit, whatever range it is simulated in, so a run split into ranges on several processes
    and joined (:func:`acquisition_result`) is :func:`run_acquisition` exactly. (The ``'arw'``
    stand-in draws its knowledge error for all trials at once: a range draws them all and
    keeps its own.)
    """
    n = cfg.n_trials
    stop = n if stop is None else stop
    if not (isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer))
            and 0 <= start < stop <= n):
        raise LctFfError(f'trial range [{start}, {stop}) must lie within [0, {n}) and hold '
                         f'at least one trial')
    pattern = cfg.make_pattern()
    rng = np.random.default_rng(cfg.seed)
    beacon, drift = trial_draws(cfg, rng)
    seeds = rng.integers(0, 2 ** 63 - 1, size=4)
    _, t = _horizon(cfg, pattern)
    t_hold = np.arange(int(round(cfg.hold_s * cfg.rate_hz))) / cfg.rate_hz
    arw = cfg.knowledge == 'arw'
    err = knowledge_error_rotvec(np.random.default_rng(seeds[0]), t, n, cfg) if arw else None
    err_hold = (knowledge_error_rotvec(np.random.default_rng(seeds[1]), t_hold, n, cfg)
                if arw else None)
    # per-trial generators: the gyro noise of a trial does not depend on the chunking
    gyro_seeds = np.random.SeedSequence(int(seeds[0])).spawn(n)
    gyro_seeds_hold = np.random.SeedSequence(int(seeds[1])).spawn(n)
    det_seeds = np.random.SeedSequence(int(seeds[2])).spawn(n)
    hold_seeds = np.random.SeedSequence(int(seeds[3])).spawn(n)
    # every random draw is per trial or made before chunking: results do not depend on chunk
    chunk = max(1, min(MAX_CHUNK_TRIALS, int(CHUNK_SAMPLES // max(t.size, 1))))
    m = stop - start
    idx = {True: np.full(m, -1), False: np.full(m, -1)}
    in_fov = {True: np.zeros(m), False: np.zeros(m)}
    trace = None
    starts = range(start, stop, chunk)
    if progress:
        starts = progress_bar(starts, desc=f'acquire {cfg.pattern} ±{cfg.fou_half_angle_deg:g}°',
                              unit='chunk')
    for a in starts:
        trials = list(range(a, min(stop, a + chunk)))
        rows = [i - start for i in trials]
        q_true, q_est = _truth_and_estimate(cfg, t, drift, trials, err, gyro_seeds)
        det, beams = _simulate_chunk(cfg, pattern, t, q_true, q_est, beacon[trials],
                                     _trial_normals(det_seeds, trials, t.size, 2), True)
        for comp in (True, False):
            idx[comp][rows] = first_detection(det[comp], cfg.detect_samples)
        if keep_trace is not None and keep_trace in trials:
            j = trials.index(keep_trace)
            trace = Trace(t_s=t, beam_rad={c: angles_from_los_fsm(np.einsum(
                'ij,tj->ti', cfg.fsm.axis_matrix, beams[c][:, j])) for c in beams},
                beacon_rad=beacon[keep_trace],
                acquired_index={c: int(idx[c][keep_trace - start]) for c in idx},
                pattern_rad=pattern.offset_rad(t))
        # the hold: no pattern, the beacon on the QPD axis at t = 0 (HIL set-up, Section IV.C)
        q_true, q_est = _truth_and_estimate(cfg, t_hold, drift, trials, err_hold,
                                            gyro_seeds_hold)
        det_h, _ = _simulate_chunk(cfg, pattern, t_hold, q_true, q_est,
                                   np.zeros((len(trials), 2)),
                                   _trial_normals(hold_seeds, trials, t_hold.size, 2), False)
        for comp in (True, False):
            in_fov[comp][rows] = det_h[comp].mean(axis=0)
    return TrialOutcomes(int(start), int(stop), idx, in_fov, trace)


def acquisition_result(cfg: AcquisitionConfig, outcomes) -> tuple[dict, RunDetails]:
    """``(result dict, RunDetails)`` of :func:`run_acquisition` from the
    :class:`TrialOutcomes` of ranges covering every trial once, in any order."""
    n = cfg.n_trials
    idx = {True: np.full(n, -1), False: np.full(n, -1)}
    in_fov = {True: np.zeros(n), False: np.zeros(n)}
    covered = np.zeros(n, bool)
    trace = None
    for o in outcomes:
        if covered[o.start:o.stop].any():
            raise LctFfError(f'trial range [{o.start}, {o.stop}) given twice')
        covered[o.start:o.stop] = True
        for comp in (True, False):
            idx[comp][o.start:o.stop] = o.first_index[comp]
            in_fov[comp][o.start:o.stop] = o.in_fov[comp]
        trace = o.trace if o.trace is not None else trace
    if not covered.all():
        raise LctFfError(f'trials {np.flatnonzero(~covered).tolist()} of {n} are missing')
    pattern = cfg.make_pattern()
    horizon_s, t = _horizon(cfg, pattern)
    result = {'config': cfg.to_dict() | {'period_s': pattern.period_s,
                                         'horizon_s': horizon_s,
                                         'pitch_deg': math.degrees(pattern.pitch_rad)}}
    times = {}
    for comp, name in ((True, 'compensated'), (False, 'uncompensated')):
        times[comp] = np.where(idx[comp] >= 0, t[np.maximum(idx[comp], 0)], np.inf)
        result[name] = summarise(times[comp], pattern.period_s, horizon_s, in_fov[comp])
    return result, RunDetails(times, in_fov, pattern.period_s, trace)


def run_acquisition(cfg: AcquisitionConfig, progress: bool = False,
                    keep_trace: int | None = None):
    """The Monte-Carlo for one FOU and pattern; returns ``(result dict, RunDetails)``.

    ``result = {"compensated": {...}, "uncompensated": {...}, "config": {...}}`` with
    ``p_acquire``, ``p_acquire_ci95``, ``mean_time_s``, ``restricted_mean_time_s``,
    ``n_acquired_horizon``, ``time_in_fov``. Deterministic for a given ``cfg.seed``.
    ``keep_trace`` is the trial index whose inertial traces are returned for plotting.
    The same as :func:`simulate_trials` over ranges of the trials joined by
    :func:`acquisition_result`, whatever the ranges.
    """
    return acquisition_result(cfg, [simulate_trials(cfg, progress=progress,
                                                    keep_trace=keep_trace)])


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion ``k / n``."""
    if n <= 0:
        raise LctFfError('n must be > 0')
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def summarise(time_s: np.ndarray, period_s: float, horizon_s: float,
              in_fov: np.ndarray) -> dict:
    """Metrics of one case from per-trial acquisition times (``inf`` = not acquired)."""
    n = time_s.size
    within = time_s <= period_s
    acquired = np.isfinite(time_s)
    k = int(within.sum())
    return {
        'p_acquire': k / n,
        'p_acquire_ci95': list(wilson_interval(k, n)),
        'mean_time_s': float(time_s[acquired].mean()) if acquired.any() else None,
        'restricted_mean_time_s': float(np.minimum(time_s, horizon_s).mean()),
        'n_acquired_horizon': int(acquired.sum()),
        'n_trials': n,
        'time_in_fov': float(in_fov.mean()),
    }


# --------------------------------------------------------------------------------------------
# cases, table and figure (``lct-ff acquire``)
# --------------------------------------------------------------------------------------------
METRICS = ('p_acquire', 'mean_time_s', 'restricted_mean_time_s', 'time_in_fov')


def _fmt(v) -> str:
    return '—' if v is None else f'{v:.3f}'


def markdown_table(cases: list[dict]) -> str:
    """One row per case and compensation setting."""
    lines = ['| FOU (deg) | pattern | period (s) | feed-forward | p_acquire [95% CI] | '
             'mean_time_s | restricted mean (s) | time_in_fov |',
             '|---|---|---|---|---|---|---|---|']
    for c in cases:
        cfg = c['config']
        for name in ('compensated', 'uncompensated'):
            m = c[name]
            lo, hi = m['p_acquire_ci95']
            lines.append(f'| ±{cfg["fou_half_angle_deg"]:g} | {cfg["pattern"]} | '
                         f'{cfg["period_s"]:.1f} | {"on" if name == "compensated" else "off"} | '
                         f'{m["p_acquire"]:.3f} [{lo:.2f}, {hi:.2f}] | {_fmt(m["mean_time_s"])} '
                         f'| {_fmt(m["restricted_mean_time_s"])} | {m["time_in_fov"]:.3f} |')
    return '\n'.join(lines)


def pick_plot_trial(details) -> int:
    """First trial acquired with compensation but not without (illustrative), else 0."""
    both = details.acquired_in_period(True) & ~details.acquired_in_period(False)
    return int(np.argmax(both)) if both.any() else 0


def plot_traces(panels, cfg, path: Path, trial: int) -> None:
    """Fig 1-like figure: inertial search patterns side by side.

    ``panels`` is a list of ``(trace, compensated, title)``; each shows the line of sight in the
    inertial frame over one period (or until acquisition), the FOU, the beacon with the QPD
    FOV around it, the start (yellow circle) and the acquisition point (red circle).
    """
    # lazy: matplotlib is slow to import; only plot_traces() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_traces() needs it
    import matplotlib.pyplot as plt
    period_n = int(round(cfg.make_pattern().period_s * cfg.rate_hz))
    fou = cfg.fou_half_angle_deg
    fov = cfg.qpd_fov_half_deg
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 4.9),
                             sharex=True, sharey=True, squeeze=False)
    for ax, (trace, comp, title) in zip(axes[0], panels):
        beam = np.degrees(trace.beam_rad[comp])
        acq = trace.acquired_index[comp]
        hit = 0 <= acq < period_n
        stop = acq + 1 if hit else period_n
        ax.plot(beam[:stop, 0], beam[:stop, 1], lw=0.6, color='tab:blue',
                label='line of sight (inertial)')
        ax.add_patch(plt.Circle((0, 0), fou, fill=False, ls='--', color='grey',
                                label=f'FOU ±{fou:g}°'))
        ax.add_patch(plt.Circle(np.degrees(trace.beacon_rad), fov, fill=False,
                                color='tab:green', label=f'beacon, QPD FOV {fov * 1e3:.0f} mdeg'))
        ax.plot(*beam[0], 'o', ms=9, mfc='none', mec='gold', mew=2, label='start')
        if hit:
            ax.plot(*beam[acq], 'o', ms=9, mfc='none', mec='red', mew=2,
                    label=f'acquired at {trace.t_s[acq]:.2f} s')
        else:
            ax.plot([], [], ' ', label='not acquired in one period')
        ax.set_title(title, fontsize=9)
        ax.set_aspect('equal')
        ax.set_xlabel('inertial angle about FSM x (deg)', fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc='upper center', bbox_to_anchor=(0.5, -0.16), ncol=2)
    axes[0][0].set_ylabel('inertial angle about FSM y (deg)', fontsize=8)
    lim = 1.5 * fou
    axes[0][0].set_xlim(-lim, lim)
    axes[0][0].set_ylim(-lim, lim)
    fig.suptitle(f'{cfg.pattern} search over ±{fou:g}° FOU, {cfg.drift_model} body drift '
                 f'≤ {cfg.drift_rate_deg_s:g}°/s, trial {trial} (seed {cfg.seed})', fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


#: the four cases of ``lct-ff acquire --table``: FOU (deg) x pattern
TABLE_CASES = tuple((f, p) for p in ('spiral', 'grid') for f in (0.1, 0.2))


def run_cases(combos, progress: bool = False, keep: tuple | None = None, **common
              ) -> tuple[list[dict], RunDetails | None]:
    """:func:`run_acquisition` for each ``(fou_half_angle_deg, pattern)`` of ``combos``.

    ``common`` holds the other :class:`AcquisitionConfig` fields. Returns the results in order
    and the :class:`RunDetails` of the case ``keep`` (None when it is not among them).
    """
    cases, kept = [], None
    for fou, pat in combos:
        cfg = AcquisitionConfig(fou_half_angle_deg=fou, pattern=pat, **common)
        res, details = run_acquisition(cfg, progress=progress)
        cases.append(res)
        if (fou, pat) == keep:
            kept = details
    return cases, kept


def plot_search_figure(cfg: AcquisitionConfig, path: Path, details: RunDetails | None = None,
                       progress: bool = False) -> int:
    """The Fig 1-like figure of ``cfg`` at ``path``; returns the trial shown.

    The trial is :func:`pick_plot_trial` of ``details`` (run here when None); the same seeded
    draws run again keeping that trial's traces, plus ideal knowledge (same beacon and drift
    draws) to separate drift from knowledge error.
    """
    if details is None:
        _, details = run_acquisition(cfg, progress=progress)
    trial = pick_plot_trial(details)
    _, kept = run_acquisition(cfg, keep_trace=trial)
    _, ideal = run_acquisition(replace(cfg, knowledge='ideal'), keep_trace=trial)
    panels = [(kept.trace, False, 'uncompensated (deformed)'),
              (kept.trace, True, f'compensated, {cfg.knowledge} knowledge'),
              (ideal.trace, True, 'compensated, ideal knowledge')]
    if cfg.knowledge == 'ideal':
        panels = panels[:2]
    plot_traces(panels, cfg, Path(path), trial)
    return trial
