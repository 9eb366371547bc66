"""The Table 4 experiment (Section IV.C.1) on the simulated bench.

For one scenario (Case 1: slowly changing velocities; Case 2: the hexapod manoeuvre within 1 deg
at up to 0.1 deg/s and 0.4 deg/s²) and one seed:

1. *Static calibration* (Section IV.B.1): the turntable profile through the gyro model at 25 °C,
   Eq 2 fitted by least squares (its residual errors are the "static-calibration residuals").
2. *Bench run*: truth, raw gyro (Eq 1 with temperature-driven offset drift), ADCS quaternions
   at 1 Hz as the terminal receives them (latency, jitter, knowledge noise).
3. The four methods, all reset to the ADCS quaternion at every update:
   ``linear`` (Eq 4-5), ``quaternion_static`` (Eq 6 with the Eq 2 rates),
   ``quaternion_online`` (plus the Eq 3 bias, every update) and
   ``quaternion_online_limited`` (Eq 3 with the Fig 3 rate-change gate); beyond the paper,
   ``mekf`` (:mod:`lct_ff.core.mekf`: attitude and bias states, the ADCS applied at its
   validity time ``stamp − latency`` and re-propagated), configured from the bench
   (:func:`mekf_config_for`); ``mekf_rate``, the same filter with angular-rate states (the
   gyro as a measurement, a random-walk rate whose ``q_α`` comes from the acceleration
   statistics of the calibrated gyro record, :func:`lct_ff.core.tuning.identify_estimator`);
   ``mekf_harmonic``, the rate states as up to two oscillators per axis on the lines the
   filter finds itself in its sliding gyro window (none: the rate-state model), and ``auto``,
   which follows whichever of ``linear``, ``quaternion_online_limited`` and
   ``mekf_harmonic`` predicted the last ADCS attitudes best
   (:func:`lct_ff.core.tuning.auto_choice`). Every estimator setting that depends on the
   motion comes from the calibrated gyro record (:func:`estimator_configs`), never from the
   motion generator.
4. Errors at the 200 Hz terminal outputs: the Eq 9 Euler angles of the error rotation
   ``δq = q̂ ⊗ q_true⁻¹`` (Eq 20), absolute values of all three axes pooled; Table 4's
   ``μθ`` and ``σθ`` are their mean and standard deviation (deg).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lct_ff.core.calibration import StaticCalibration
from lct_ff.core.mekf_batch import mekf_batch, nees
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.online_bias import (
    DEFAULT_RATE_CHANGE_THRESHOLD_RAD_S,
    OnlineBiasConfig,
    estimate_bias_batch,
)
from lct_ff.core.propagation import linear_extrapolation_batch, quaternion_propagation_batch
from lct_ff.core.quaternion import error_quaternion, euler_321_from_quat, quat_to_rotvec
from lct_ff.core.tuning import (
    SEARCH_BAND_HZ,
    auto_choice,
    bias_walk_from_instability,
    harmonic_settings,
    identify_estimator,
)
from lct_ff.errors import LctFfError
from lct_ff.sim.cases import (
    BenchConfig,
    BurstManoeuvre,
    SlowSinusoids,
    TemperatureProfile,
    simulate_bench,
    static_calibration_run,
)
from lct_ff.sim.motions import motion_from_spec

DEG = np.pi / 180.0

METHODS = ('linear', 'quaternion_static', 'quaternion_online', 'quaternion_online_limited',
           'mekf', 'mekf_rate', 'mekf_harmonic', 'auto')
#: what ``auto`` chooses between (its prior, before enough updates, is the last)
AUTO_CANDIDATES = ('linear', 'quaternion_online_limited', 'mekf_harmonic')
#: the MEKF methods, and the key of each one's consistency block in ``Table4Result.mekf``
#: (``mekf``'s is the block itself)
MEKF_KEYS = {'mekf': None, 'mekf_rate': 'rate', 'mekf_harmonic': 'harmonic'}
#: the MEKF's bias random walk on the bench (deg/s/√s): tracks the warm-up drift (up to
#: 1.2e-4 deg/s per s) and the static-calibration residuals; chosen by a sweep over
#: 1e-5 … 3e-3 (docs/estimation.md)
BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S = 1e-3
#: two-sided 95 % band of a 3-dof χ² (the NEES of the attitude error)
CHI2_3_95 = (0.2157953, 9.3484036)
CASES = ('case1', 'case2')

#: the paper's HIL values (Table 4), deg: (mean, std); Case 2 has no static row
PAPER_TABLE4 = {
    'case1': {'linear': (0.0079, 0.0141), 'quaternion_static': (0.0200, 0.0269),
              'quaternion_online': (0.0091, 0.0153)},
    'case2': {'linear': (0.7322, 0.8533), 'quaternion_online': (0.7003, 0.8935),
              'quaternion_online_limited': (0.3625, 0.4640)},
}


@dataclass(frozen=True)
class Table4Config:
    """One Table 4 run.

    Parameters
    ----------
    case : {'case1', 'case2'}
    seed : int
        Seeds the static calibration run and the bench run (noise, ADCS jitter and noise).
    duration_s : float
        Bench run length (s).
    eval_from_s : float
        Errors are evaluated from this time on (the online window fills during the first
        ``window_updates`` seconds; all methods are evaluated over the same span).
    window_updates : int
        Online bias window (accepted updates averaged).
    rate_change_threshold_rad_s : float
        Gate of the online-limited method.
    bench : BenchConfig
    temperature : TemperatureProfile
        The warm-up that drives the bias drift.
    calibration_temperature_c : float
        Temperature of the static calibration run.
    mekf_bias_rw_deg_s_sqrt_s : float
        The MEKF's bias random walk (deg/s/√s).
    motion_spec : dict or None
        A ``motion:`` mapping (:mod:`lct_ff.sim.motions`); None: the case's own motion.
    motion_seed : int or None
        The motion draw (None: ``seed``, so a seed sweep redraws motion and noise).
    """

    case: str = 'case1'
    seed: int = 0
    duration_s: float = 600.0
    eval_from_s: float = 20.0
    window_updates: int = OnlineBiasConfig().window_updates
    rate_change_threshold_rad_s: float = DEFAULT_RATE_CHANGE_THRESHOLD_RAD_S
    bench: BenchConfig = field(default_factory=BenchConfig)
    temperature: TemperatureProfile = field(default_factory=TemperatureProfile.warm_up)
    calibration_temperature_c: float = 25.0
    mekf_bias_rw_deg_s_sqrt_s: float = BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S
    motion_spec: dict | None = None
    motion_seed: int | None = None

    def __post_init__(self):
        if self.case not in CASES:
            raise LctFfError(f'case must be one of {CASES}, got {self.case!r}')
        if not (np.isfinite(self.duration_s) and self.duration_s > self.eval_from_s + 10):
            raise LctFfError(f'duration_s must exceed eval_from_s + 10 s, got '
                             f'{self.duration_s!r}')
        if not (np.isfinite(self.eval_from_s) and self.eval_from_s >= 1.0):
            raise LctFfError(f'eval_from_s must be >= 1 s, got {self.eval_from_s!r}')

    @property
    def motion_draw(self) -> int:
        return self.seed if self.motion_seed is None else int(self.motion_seed)

    def motion(self):
        """The scenario's motion: ``motion_spec`` drawn with :attr:`motion_draw`, else Case 1's
        sinusoids or Case 2's bursts (drawn with :attr:`motion_draw`)."""
        if self.motion_spec is not None:
            return motion_from_spec(self.motion_spec, self.duration_s, self.motion_draw)
        if self.case == 'case1':
            return SlowSinusoids()
        return BurstManoeuvre(duration_s=self.duration_s, seed=self.motion_draw)

    def bias_config(self, mode: str) -> OnlineBiasConfig:
        return OnlineBiasConfig(mode=mode, window_updates=self.window_updates,
                                rate_change_threshold_rad_s=self.rate_change_threshold_rad_s)


def mekf_config_for(bench: BenchConfig, bias_rw_deg_s_sqrt_s: float =
                    BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S) -> MekfConfig:
    """The MEKF for a bench: the gyro model's ARW, the ADCS noise, mean latency and jitter.

    The latency of the bench is ``adcs_latency_s + U(0, adcs_jitter_s)``: the filter applies
    each ADCS quaternion at ``stamp − (latency + jitter/2)`` and takes the uniform part's
    σ = jitter/√12 into ``R``. A bias instability of the gyro model adds its equivalent walk
    (:func:`lct_ff.core.tuning.bias_walk_from_instability` at 100 s).
    """
    g = bench.gyro
    rw = bias_rw_deg_s_sqrt_s * DEG
    if g.bias_instability_dps > 0:
        rw = float(np.hypot(rw, bias_walk_from_instability(g.bias_instability_dps * DEG, 100.0)))
    rw = float(np.hypot(rw, g.rate_random_walk_dps_per_sqrt_s * DEG))
    return MekfConfig(arw_rad_per_sqrt_s=g.arw_rad_per_sqrt_s, bias_rw_rad_per_s_sqrt_s=rw,
                      adcs_noise_rad=max(bench.adcs_noise_deg, 1e-6) * DEG,
                      adcs_latency_s=bench.adcs_latency_s + 0.5 * bench.adcs_jitter_s,
                      adcs_latency_jitter_s=bench.adcs_jitter_s / np.sqrt(12.0),
                      initial_bias_sigma_rad_s=0.5 * DEG)


def estimator_configs(bench: BenchConfig, t_gyro_s, omega_cal_rad_s,
                      bias_rw_deg_s_sqrt_s: float = BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S,
                      adcs=None) -> dict:
    """The MEKF family's settings from what a user has: the bench (gyro ARW, ADCS noise and
    latency: data sheet, Allan deviation, the ADCS interface) and the calibrated gyro record
    of the run (:func:`lct_ff.core.tuning.identify_estimator`: ``q_α`` and the oscillators'
    initial spread, as ``lct-ff calibrate estimator`` finds them in a bag). The harmonic
    model searches the motion-neutral :data:`lct_ff.core.tuning.SEARCH_BAND_HZ` and
    identifies its lines online. No argument describes the motion.

    Returns ``{"mekf": MekfConfig, "mekf_rate": ..., "mekf_harmonic": ..., "identification":
    EstimatorIdentification}``.
    """
    base = mekf_config_for(bench, bias_rw_deg_s_sqrt_s)
    att = None if adcs is None else (adcs[0], adcs[1], base.adcs_noise_rad,
                                     base.adcs_latency_jitter_s)
    ident = identify_estimator(t_gyro_s, omega_cal_rad_s, strict=False, attitudes=att)
    fields = ident.config_fields()
    rate = replace(base, rate_states=True, identify_online=False,
                   angular_accel_psd_rad2_s3=fields['angular_accel_psd_rad2_s3'],
                   initial_rate_sigma_rad_s=fields['initial_rate_sigma_rad_s'],
                   attitude_jitter_rad=fields['attitude_jitter_rad'])
    # the lines online (its own sliding window); q_α and the spread from the record, like
    # mekf_rate's, so that without a line it is mekf_rate
    harm = replace(rate, identify_online=False,
                   **harmonic_settings(SEARCH_BAND_HZ, fields['harmonic_rate_sigma_rad_s']))
    return {'mekf': base, 'mekf_rate': rate, 'mekf_harmonic': harm, 'identification': ident}


def body_error_rad(q_est, q_true) -> np.ndarray:
    """``δθ = rotvec(q_true ⊗ q̂⁻¹)`` (rad), the MEKF's error state, shape ``(N, 3)``."""
    return quat_to_rotvec(error_quaternion(q_true, q_est))


def nees_summary(err_rad, cov, band=CHI2_3_95) -> dict:
    """Mean NEES and the fractions of samples inside / above / below the χ² band."""
    n = nees(err_rad, cov)
    n = n[np.isfinite(n)]
    return {'nees_mean': float(np.mean(n)), 'in_band': float(np.mean((n >= band[0]) &
                                                                     (n <= band[1]))),
            'above': float(np.mean(n > band[1])), 'below': float(np.mean(n < band[0])),
            'band': list(band), 'samples': int(n.size)}


def euler_error_deg(q_est, q_true) -> np.ndarray:
    """``|θ(δq)|`` (deg), the Eq 9 angles of ``δq = q̂ ⊗ q⁻¹`` (Eq 20), shape ``(N, 3)``."""
    return np.abs(np.degrees(euler_321_from_quat(error_quaternion(q_est, q_true))))


def error_stats(abs_err_deg: np.ndarray) -> dict:
    """``{"mean_deg", "std_deg"}`` of the pooled absolute errors (Table 4's μθ, σθ)."""
    e = np.asarray(abs_err_deg, dtype=float).ravel()
    return {'mean_deg': float(np.mean(e)), 'std_deg': float(np.std(e))}


@dataclass(frozen=True)
class Table4Result:
    """Per-method statistics plus what produced them."""

    config: Table4Config
    methods: dict
    calibration: StaticCalibration
    accepted: dict
    rejected: dict
    bias_true_rad_s: np.ndarray = field(repr=False)
    bias_track: dict = field(repr=False)
    t_eval_s: np.ndarray = field(repr=False)
    errors_deg: dict = field(repr=False)
    mekf: dict = field(default_factory=dict)

    def to_json_dict(self) -> dict:
        c = self.config
        return {
            'scenario': c.case, 'seed': c.seed, 'duration_s': c.duration_s,
            'motion_seed': c.motion_draw,
            'motion': dict(c.motion_spec) if c.motion_spec is not None else {
                'kind': 'sinusoids (Case 1 default)' if c.case == 'case1' else 'bursts'},
            'eval_from_s': c.eval_from_s,
            'methods': self.methods,
            'online': {'window_updates': c.window_updates,
                       'rate_change_threshold_deg_s': c.rate_change_threshold_rad_s / DEG,
                       'accepted': self.accepted, 'rejected': self.rejected},
            'bench': {'adcs_latency_s': c.bench.adcs_latency_s,
                      'adcs_jitter_s': c.bench.adcs_jitter_s,
                      'adcs_noise_deg': c.bench.adcs_noise_deg,
                      'noise_psd_dps2_per_hz': c.bench.gyro.noise_psd_dps2_per_hz},
            'static_calibration': {'C': self.calibration.C.tolist(),
                                   'b_rad_s': self.calibration.b_rad_s.tolist()},
            'paper_hil': {m: {'mean_deg': v[0], 'std_deg': v[1]}
                          for m, v in PAPER_TABLE4[c.case].items()},
            'mekf': {'bias_rw_deg_s_sqrt_s': c.mekf_bias_rw_deg_s_sqrt_s, **self.mekf},
        }

    def format_table(self) -> str:
        paper = PAPER_TABLE4[self.config.case]
        lines = [f'{self.config.case} (seed {self.config.seed}, {self.config.duration_s:g} s, '
                 f'evaluated from {self.config.eval_from_s:g} s)',
                 f'  {"method":28s} {"mu_theta deg":>13s} {"sigma_theta deg":>15s}   paper HIL']
        for m in self.methods:
            s = self.methods[m]
            p = paper.get(m)
            ptxt = f'{p[0]:.4f} / {p[1]:.4f}' if p else '-'
            lines.append(f'  {m:28s} {s["mean_deg"]:13.5f} {s["std_deg"]:15.5f}   {ptxt}')
        for name, k in (('mekf', self.mekf), ('mekf_rate', self.mekf.get('rate')),
                        ('mekf_harmonic', self.mekf.get('harmonic'))):
            if not k or 'nees_mean' not in k:
                continue
            lines.append(f'  {name} consistency: mean NEES {k["nees_mean"]:.2f} (3 dof), '
                         f'{100 * k["in_band"]:.1f} % of samples inside the 95 % chi2 band '
                         f'[{k["band"][0]:.3f}, {k["band"][1]:.3f}] ({100 * k["above"]:.1f} % '
                         f'above, {100 * k["below"]:.1f} % below)')
        return '\n'.join(lines)


def run_table4(config: Table4Config = Table4Config(), *, static_result=None,
               methods=METHODS) -> Table4Result:
    """Run one Table 4 scenario; see the module docstring.

    ``methods`` (some of :data:`METHODS`) leaves out the others (their statistics are absent);
    the MEKF runs per sample and costs more than the rest together.

    ``static_result`` (a :class:`~lct_ff.core.calibration.StaticCalibration`) skips the
    simulated calibration run (sweeps reuse one calibration).
    """
    ss = np.random.SeedSequence(config.seed)
    rng_cal, rng_bench = (np.random.default_rng(s) for s in ss.spawn(2))
    bench = config.bench
    if static_result is None:
        calib = static_calibration_run(bench, rng_cal,
                                       temperature_c=config.calibration_temperature_c
                                       ).calibration
    else:
        calib = static_result
    rec = simulate_bench(config.motion(), config.duration_s, bench, rng_bench,
                         config.temperature)
    w_cal = calib.apply(rec.omega_raw_rad_s)
    # what an ideal online estimator would find: the calibrated rate error at zero motion
    g = bench.gyro
    o_t = (np.asarray(g.offset_rad_s)[None, :] + np.asarray(g.offset_temp_coeff_rad_s_per_k)
           * (rec.temperature_c - g.reference_temperature_c)[:, None])
    # ω̂ = C A ω + C (o(T) + b): the bias to ADD is -C (o(T) + b)
    bias_true = -calib.apply(o_t)
    t_g = rec.t_gyro_s
    k_truth = np.round(t_g / bench.truth_dt_s).astype(np.int64)
    q_true = rec.q_truth[k_truth]
    ev = t_g >= config.eval_from_s
    est = {'linear': linear_extrapolation_batch(rec.t_adcs_s, rec.q_adcs, t_g),
           'quaternion_static': quaternion_propagation_batch(rec.t_adcs_s, rec.q_adcs, t_g,
                                                             w_cal)}
    accepted, rejected, tracks = {}, {}, {}
    for mode, name in (('online', 'quaternion_online'),
                       ('online_limited', 'quaternion_online_limited')):
        track = estimate_bias_batch(t_g, w_cal, rec.t_adcs_s, rec.q_adcs,
                                    config.bias_config(mode))
        tracks[name] = track
        accepted[name] = int(track.accepted.sum())
        rejected[name] = int((~track.accepted).sum())
        est[name] = quaternion_propagation_batch(rec.t_adcs_s, rec.q_adcs, t_g,
                                                 w_cal + track.bias_at(t_g))
    methods = tuple(methods)
    bad = sorted(set(methods) - set(METHODS))
    if bad or not methods:
        raise LctFfError(f'methods must be some of {METHODS}, got {list(methods)}')
    consistency = {}
    need = set(methods) | (set(AUTO_CANDIDATES) if 'auto' in methods else set())
    cfgs = estimator_configs(bench, t_g, w_cal, config.mekf_bias_rw_deg_s_sqrt_s,
                             adcs=(rec.t_adcs_s, rec.q_adcs)) \
        if need & set(MEKF_KEYS) else {}
    nees_frac = {}
    for name in MEKF_KEYS:
        if name not in need:
            continue
        cfg = cfgs[name]
        track = mekf_batch(t_g, w_cal, rec.t_adcs_s, rec.q_adcs, cfg)
        est[name] = track.q
        c = nees_summary(body_error_rad(track.q[ev], q_true[ev]), track.attitude_cov_rad2[ev])
        nees_frac[name] = c['in_band']
        c['counters'] = track.counters
        # the MEKF's bias is measured minus true: the bias to add is its negative
        c['bias_error_rms_deg_s'] = (np.sqrt(np.mean(
            (-track.bias_rad_s[ev] - bias_true[ev]) ** 2, axis=0)) / DEG).tolist()
        if name == 'mekf':
            consistency.update(c)
        elif name == 'mekf_rate':
            c['angular_accel_psd_rad2_s3'] = cfg.angular_accel_psd_rad2_s3
            consistency['rate'] = c
        else:
            c['search_band_hz'] = list(cfg.harmonic_band_hz)
            c['window_s'] = cfg.harmonic_window_s
            c['coherence_s'] = cfg.harmonic_coherence_s
            c['initial_rate_sigma_deg_s'] = cfg.harmonic_rate_sigma_rad_s / DEG
            consistency['harmonic'] = c
    if cfgs:
        ident = cfgs['identification']
        consistency['identification'] = {
            'angular_accel_psd_rad2_s3': ident.angular_accel_psd_rad2_s3,
            'accel_rms_deg_s2': ident.accel_rms_rad_s2 / DEG,
            'rate_rms_deg_s': ident.rate_rms_rad_s / DEG,
            'lines_hz': ident.lines_hz, 'paper_rule': ident.choice, 'note': ident.note}
    if 'auto' in methods:
        est['auto'], consistency['auto'] = auto_estimate(
            t_g, rec.t_adcs_s, rec.q_adcs, {m: est[m] for m in AUTO_CANDIDATES},
            cfgs['mekf'].adcs_latency_s)
    errors = {m: euler_error_deg(est[m][ev], q_true[ev]) for m in methods}
    stats = {m: error_stats(errors[m]) for m in methods}
    for m in methods:
        stats[m]['max_deg'] = float(np.max(errors[m]))
        if m in nees_frac:
            stats[m]['nees_in_bounds_fraction'] = nees_frac[m]
    return Table4Result(config=config, methods=stats,
                        calibration=calib, accepted=accepted, rejected=rejected,
                        bias_true_rad_s=bias_true, bias_track=tracks, t_eval_s=t_g[ev],
                        errors_deg=errors, mekf=consistency)


def auto_estimate(t_gyro_s, t_adcs_s, q_adcs, candidates: dict, latency_s: float):
    """The ``auto`` estimate: after each ADCS update, the candidate whose predictions of the
    last updates were best (:func:`lct_ff.core.tuning.auto_choice`).

    A candidate's prediction of update ``k`` is its published estimate at the gyro sample
    just before the update's validity time ``stamp − latency_s`` (all of them made before the
    update was received); the choice after update ``k`` holds from its stamp to the next.
    Returns the estimate (M, 4) and ``{"choice_fraction": {name: fraction of samples}}``.
    """
    t = np.asarray(t_gyro_s, dtype=float)
    ta = np.asarray(t_adcs_s, dtype=float)
    names = list(candidates)
    i_pred = np.searchsorted(t, ta - latency_s, side='left') - 1
    ok = i_pred >= 0
    innov = {}
    for n in names:
        e = np.full(ta.size, np.nan)
        q = candidates[n][np.maximum(i_pred, 0)]
        good = ok & np.all(np.isfinite(q), axis=1)
        if np.any(good):
            e[good] = np.sum(quat_to_rotvec(error_quaternion(q[good], q_adcs[good])) ** 2,
                             axis=1)
        innov[n] = e
    choice = auto_choice(innov, prior=names[-1])
    # the choice after update k applies from its stamp on (samples stamped >= t_k)
    k_of = np.searchsorted(ta, t, side='right') - 1
    pick = np.where(k_of >= 0, choice[np.maximum(k_of, 0)], len(names) - 1)
    out = np.empty((t.size, 4))
    for j, n in enumerate(names):
        m = pick == j
        out[m] = candidates[n][m]
    return out, {'choice_fraction': {n: float(np.mean(pick == j)) for j, n in enumerate(names)},
                 'switches': int(np.count_nonzero(np.diff(choice)))}


def with_overrides(config: Table4Config, **kw) -> Table4Config:
    """``dataclasses.replace`` for sweeps."""
    return replace(config, **kw)


# --------------------------------------------------------------------------------------------
# a ``--scenario-file`` mapping of `lct-ff simulate --scenario case1|case2` (lct_ff.cli.simulate)
# --------------------------------------------------------------------------------------------
#: keys a ``--scenario-file`` may set for case1/case2
SCENARIO_KEYS = ('duration_s', 'eval_from_s', 'window_updates', 'rate_change_threshold_deg_s',
                 'adcs_latency_s', 'adcs_jitter_s', 'adcs_noise_deg', 'seed',
                 'mekf_bias_rw_deg_s_sqrt_s', 'motion', 'motion_seed')


def config_from_mapping(case: str, values: dict) -> Table4Config:
    """A :class:`Table4Config` from a ``scenario:`` mapping (keys :data:`SCENARIO_KEYS`)."""
    unknown = sorted(set(values) - set(SCENARIO_KEYS))
    if unknown:
        raise LctFfError(f'unknown {case} scenario key(s) {unknown}; known: '
                         f'{list(SCENARIO_KEYS)}')
    kw, bench_kw = {}, {}
    for k, v in values.items():
        if k == 'rate_change_threshold_deg_s':
            kw['rate_change_threshold_rad_s'] = float(v) * DEG
        elif k.startswith('adcs_'):
            bench_kw[k] = float(v)
        elif k == 'motion':
            if not isinstance(v, dict):
                raise LctFfError(f'scenario motion must be a mapping, got {v!r}')
            kw['motion_spec'] = dict(v)
            if 'seed' in v and 'motion_seed' not in values:
                kw['motion_seed'] = int(v['seed'])
        elif k in ('window_updates', 'seed', 'motion_seed'):
            if v is None:
                continue
            kw[k] = int(v)
        else:
            kw[k] = float(v)
    if bench_kw:
        kw['bench'] = replace(BenchConfig(), **bench_kw)
    cfg = Table4Config(case=case, **kw)
    cfg.motion()                         # a bad motion mapping fails here, naming the value
    return cfg


def plot_table4(result: Table4Result, path) -> None:
    """Bar chart of μθ ± σθ per method with the paper's HIL values beside (PNG)."""
    # lazy: matplotlib is slow to import; only plot_table4() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_table4() needs it
    import matplotlib.pyplot as plt
    paper = PAPER_TABLE4[result.config.case]
    names = list(result.methods)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    ax.bar(x - 0.2, [result.methods[m]['mean_deg'] for m in names], 0.4,
           yerr=[result.methods[m]['std_deg'] for m in names], capsize=3,
           label='simulation μθ ± σθ')
    ax.bar(x + 0.2, [paper.get(m, (np.nan, np.nan))[0] for m in names], 0.4,
           color='C1', alpha=0.6, label='paper HIL μθ')
    ax.set_xticks(x, [m.replace('quaternion_', 'quat. ') for m in names])
    ax.set_yscale('log')
    ax.set_ylabel('|Euler error|, deg')
    ax.set_title(f'Table 4 {result.config.case} (seed {result.config.seed})')
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
