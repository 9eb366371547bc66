"""Simulated bench scenarios of the calibration work: Table 3, Fig 6, Table 4 Case 1 and Case 2.

Every choice below is documented in ``docs/calibration.md`` ("Scenario design"); the numbers
in the defaults are the ones that document justifies.

- :class:`SlowSinusoids` — Case 1, slowly changing velocities (tracking-like).
- :class:`HexapodManoeuvre` — Case 2, point-to-point hexapod moves within 1 deg at up to
  0.1 deg/s and 0.4 deg/s² (Section IV.C), trapezoidal rate profiles.
- :class:`TemperatureProfile` — warm-up, or heating to ~50 °C and cooling (Fig 6).
- :class:`BenchConfig` / :func:`simulate_bench` — truth, IAM-20380 samples (Eq 1 gain and
  offset, temperature drift, noise, dynamics, quantisation) and 1 Hz ADCS quaternions with the
  bench's time-tag latency/jitter and knowledge noise.
- :func:`static_calibration_run` — the Section IV.B.1 procedure in simulation: the turntable
  profile through the gyro model, then the Eq 2 least-squares fit.
- :func:`mounting_record` — Table 3: rates purposely rotated by known angles.

Why this file is longer than 250 lines: the scenarios of the calibration work share one bench
(:class:`BenchConfig`, the gyro and ADCS models of :func:`simulate_bench`) and are documented
together in ``docs/calibration.md``; split, each would import the others' defaults.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lct_ff.core.calibration import (
    EQ23_B_DEG_S,
    EQ23_C,
    StaticCalibration,
    StaticFitResult,
    fit_static_calibration,
)
from lct_ff.core.mounting import rotation_gyro_from_fsm
from lct_ff.core.online_bias import OnlineBiasConfig, estimate_bias_batch, gyro_interval_means
from lct_ff.core.quaternion import quat_from_rotvec, quat_multiply
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro
from lct_ff.sim.manoeuvres import point_to_point_knots
from lct_ff.sim.truth import integrate_attitude
from lct_ff.sim.turntable import TurntableProfile

DEG = np.pi / 180.0


def _positive(name: str, v) -> float:
    v = float(v)
    if not (np.isfinite(v) and v > 0):
        raise LctFfError(f'{name} must be a positive finite number, got {v!r}')
    return v


# ============================================================================================
# motions (the "motion" protocol: omega_body_rad_s(t_s) -> (N, 3))
# ============================================================================================
@dataclass(frozen=True)
class SlowSinusoids:
    """Case 1: per axis ``ω_i(t) = W_i sin(2π t / P_i + φ_i)``.

    Parameters
    ----------
    amplitude_deg_s : 3 floats
        Rate amplitudes (deg/s).
    period_s : 3 floats
        Periods (s); the peak acceleration is ``2π W / P``.
    phase_rad : 3 floats
    """

    amplitude_deg_s: tuple = (0.1, 0.08, 0.06)
    period_s: tuple = (25.0, 33.0, 41.0)
    phase_rad: tuple = (0.0, 2.0, 4.0)

    def __post_init__(self):
        for name in ('amplitude_deg_s', 'period_s', 'phase_rad'):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise LctFfError(f'{name} must be 3 finite values, got {getattr(self, name)!r}')
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if min(self.period_s) <= 0:
            raise LctFfError(f'period_s must be positive, got {self.period_s!r}')

    @property
    def peak_accel_deg_s2(self) -> np.ndarray:
        return 2 * np.pi * np.abs(self.amplitude_deg_s) / np.asarray(self.period_s)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)[..., None]
        w = np.asarray(self.amplitude_deg_s) * DEG
        return w * np.sin(2 * np.pi * t / np.asarray(self.period_s) + np.asarray(self.phase_rad))


@dataclass(frozen=True)
class HexapodManoeuvre:
    """Case 2: random point-to-point hexapod moves (Section IV.C).

    The platform hops between random attitudes inside a cube of half-width ``half_range_deg``
    about the start (so every excursion stays within 1 deg): each hop goes a random distance in
    ``step_deg`` along a random direction (clipped to the cube); each move is a
    synchronised trapezoid (all axes start and stop together) with the dominant axis at
    ``max_rate_deg_s`` and ``max_accel_deg_s2``, followed by a random pause. Rates are
    piecewise linear (constant acceleration segments), so the 0.4 deg/s² is exact. The
    generator is :func:`lct_ff.sim.manoeuvres.point_to_point_knots` (``region='cube'``),
    shared with the HIL experiment's :class:`~lct_ff.sim.hil_experiment.HilManoeuvre`.

    Parameters
    ----------
    duration_s : float
    seed : int
        Seeds the sequence of targets and pauses (the motion is part of the scenario, not of
        the noise, so different noise seeds see the same manoeuvre unless this changes).
    max_rate_deg_s, max_accel_deg_s2, half_range_deg : float
    step_deg : (float, float)
        Uniform range of the hop length along the dominant axis (deg).
    pause_s : (float, float)
        Uniform range of the pauses between moves (s).
    """

    duration_s: float = 600.0
    seed: int = 2
    max_rate_deg_s: float = 0.1
    max_accel_deg_s2: float = 0.4
    half_range_deg: float = 0.5
    step_deg: tuple = (0.02, 0.3)
    pause_s: tuple = (0.0, 1.0)
    _t: np.ndarray = field(init=False, repr=False, compare=False, default=None)
    _w: np.ndarray = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self):
        for name in ('duration_s', 'max_rate_deg_s', 'max_accel_deg_s2', 'half_range_deg'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        s_lo, s_hi = (float(x) for x in self.step_deg)
        if not (0 < s_lo <= s_hi and np.isfinite(s_hi)):
            raise LctFfError(f'step_deg must be (lo, hi) with 0 < lo <= hi, got {self.step_deg!r}')
        lo, hi = (float(x) for x in self.pause_s)
        if not (0 <= lo <= hi and np.isfinite(hi)):
            raise LctFfError(f'pause_s must be (lo, hi) with 0 <= lo <= hi, got {self.pause_s!r}')
        t_k, w_k = point_to_point_knots(
            np.random.default_rng(self.seed), duration_s=self.duration_s,
            max_rate_deg_s=self.max_rate_deg_s, max_accel_deg_s2=self.max_accel_deg_s2,
            half_range_deg=self.half_range_deg, step_deg=(s_lo, s_hi), pause_s=(lo, hi),
            region='cube')
        object.__setattr__(self, '_t', t_k)
        object.__setattr__(self, '_w', w_k)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        flat = np.atleast_1d(t).ravel()
        out = np.column_stack([np.interp(flat, self._t, self._w[:, k]) for k in range(3)])
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (3,))


@dataclass(frozen=True)
class BurstManoeuvre:
    """Case 2: dynamic bursts at the bench limits separated by quiet holds (Section IV.C).

    Each burst drives every axis with two sinusoids (frequencies ``freq_hz``, random phases)
    under a raised-cosine envelope with ``ramp_s`` flanks; the burst is scaled so that its peak
    rate is ``max_rate_deg_s`` and its peak acceleration at most ``max_accel_deg_s2`` on every
    axis (checked on a fine grid). Bursts last ``burst_s`` and are followed by holds of
    ``hold_s`` (uniform ranges, seeded); the platform is still during a hold. Excursions stay
    far inside 1 deg (a sinusoid at 0.1 deg/s and 0.5 Hz moves ±0.03 deg).
    """

    duration_s: float = 600.0
    seed: int = 2
    max_rate_deg_s: float = 0.1
    max_accel_deg_s2: float = 0.4
    freq_hz: tuple = ((0.25, 0.7), (0.25, 0.7))
    burst_s: tuple = (40.0, 80.0)
    hold_s: tuple = (5.0, 10.0)
    ramp_s: float = 2.0
    _bursts: tuple = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self):
        for name in ('duration_s', 'max_rate_deg_s', 'max_accel_deg_s2', 'ramp_s'):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        rng = np.random.default_rng(self.seed)
        bursts, t = [], float(rng.uniform(*self.hold_s))
        while t < self.duration_s:
            length = float(rng.uniform(*self.burst_s))
            freqs = np.array([[rng.uniform(*self.freq_hz[0]), rng.uniform(*self.freq_hz[1])]
                              for _ in range(3)])
            phases = rng.uniform(0, 2 * np.pi, (3, 2))
            weights = rng.uniform(0.5, 1.0, (3, 2))
            burst = (t, length, freqs, phases, weights, np.ones(3))
            tt = np.linspace(t, t + length, int(length * 200) + 1)
            w = self._burst_rate(burst, tt)
            acc = np.gradient(w, tt, axis=0)
            scale = np.minimum(self.max_rate_deg_s / np.max(np.abs(w), axis=0),
                               self.max_accel_deg_s2 / np.max(np.abs(acc), axis=0))
            bursts.append((t, length, freqs, phases, weights, scale))
            t += length + float(rng.uniform(*self.hold_s))
        object.__setattr__(self, '_bursts', tuple(bursts))

    def _burst_rate(self, burst, t) -> np.ndarray:
        t0, length, freqs, phases, weights, scale = burst
        u = t[:, None] - t0
        env = np.clip(np.minimum(u, length - u) / self.ramp_s, 0.0, 1.0)
        env = 0.5 - 0.5 * np.cos(np.pi * env)
        w = sum(weights[:, j] * np.sin(2 * np.pi * freqs[:, j] * u + phases[:, j])
                for j in range(2))
        return env * w * scale

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        flat = np.atleast_1d(t).ravel()
        out = np.zeros((flat.size, 3))
        for b in self._bursts:
            m = (flat >= b[0]) & (flat <= b[0] + b[1])
            if np.any(m):
                out[m] = self._burst_rate(b, flat[m])
        out *= DEG
        return out[0] if t.ndim == 0 else out.reshape(t.shape + (3,))


# ============================================================================================
# temperature
# ============================================================================================
@dataclass(frozen=True)
class TemperatureProfile:
    """Gyro temperature (°C): piecewise first-order approaches to set points.

    ``T(t)`` starts at ``start_c``; from each ``(t_i, target_i, tau_i)`` in ``segments`` on it
    relaxes exponentially towards ``target_i`` with time constant ``tau_i`` (s).
    """

    start_c: float = 25.0
    segments: tuple = ()

    def __post_init__(self):
        segs = []
        for s in self.segments:
            t0, target, tau = (float(x) for x in s)
            if not (np.isfinite(t0) and np.isfinite(target) and tau > 0):
                raise LctFfError(f'temperature segment must be (t_s, target_c, tau_s > 0), '
                                 f'got {s!r}')
            segs.append((t0, target, tau))
        if [s[0] for s in segs] != sorted(s[0] for s in segs):
            raise LctFfError('temperature segments must be in time order')
        object.__setattr__(self, 'segments', tuple(segs))

    @classmethod
    def warm_up(cls, start_c=32.0, end_c=42.0, tau_s=400.0) -> TemperatureProfile:
        """Electronics warming up after power-on (Case 1 / Case 2)."""
        return cls(start_c, ((0.0, end_c, tau_s),))

    @classmethod
    def heat_gun(cls, ambient_c=25.0, peak_c=50.0, heat_from_s=120.0, heat_tau_s=60.0,
                 cool_from_s=420.0, cool_tau_s=240.0) -> TemperatureProfile:
        """Fig 6: a hot air gun heats the gyro to ~50 °C, then it cools back to ambient."""
        return cls(ambient_c, ((heat_from_s, peak_c + 2.0, heat_tau_s),
                               (cool_from_s, ambient_c, cool_tau_s)))

    def temperature_c(self, t_s) -> np.ndarray:
        """Temperature (°C) at ``t_s`` (s), continuous at the segment starts."""
        t = np.asarray(t_s, dtype=float)
        pieces, start = [], self.start_c
        for t0, target, tau in self.segments:
            if pieces:
                p0, ptarget, ptau, pstart = pieces[-1]
                start = ptarget + (pstart - ptarget) * np.exp(-(t0 - p0) / ptau)
            pieces.append((t0, target, tau, start))
        temp = np.full(t.shape, self.start_c)
        for t0, target, tau, start in pieces:
            decay = np.exp(-np.maximum(t - t0, 0.0) / tau)
            temp = np.where(t >= t0, target + (start - target) * decay, temp)
        return temp


# ============================================================================================
# bench
# ============================================================================================
#: IAM-20380 offset temperature coefficients (deg/s/K) used by the bench: a few mdps/K, the
#: scale of the drifts of Fig 6 (datasheet ZRO variation over -40..85 °C is a few dps at most)
TEMP_COEFF_DEG_S_PER_K = (0.004, -0.003, 0.005)


def paper_gyro_config(**overrides) -> GyroModelConfig:
    """The bench gyro: Eq 23 unit (``A = C⁻¹``, ``o = -b`` at 25 °C), paper noise, ±250 dps.

    Overrides are passed to :class:`~lct_ff.sim.gyro_model.GyroModelConfig`.
    """
    kw = dict(gain_matrix=tuple(map(tuple, np.linalg.inv(EQ23_C))),
              offset_rad_s=tuple(-EQ23_B_DEG_S * DEG),
              offset_temp_coeff_rad_s_per_k=tuple(np.asarray(TEMP_COEFF_DEG_S_PER_K) * DEG),
              reference_temperature_c=25.0)
    kw.update(overrides)
    return GyroModelConfig(**kw)


@dataclass(frozen=True)
class BenchConfig:
    """The simulated HIL bench (see docs/calibration.md, "Scenario design").

    Parameters
    ----------
    gyro : GyroModelConfig
    adcs_rate_hz : float
        ADCS (hexapod read-out) update rate.
    adcs_latency_s : float
        Mean age of the attitude when it is time-tagged: the hexapod position is read over
        the Python/TCP interface and forwarded over the serial link, and the terminal stamps it
        on arrival, so the quaternion stamped ``t_k`` is the attitude at ``t_k - latency``.
    adcs_jitter_s : float
        Uniform extra age ``[0, jitter]`` per update.
    adcs_noise_deg : float
        1-σ knowledge noise per axis of each ADCS quaternion (deg).
    truth_dt_s : float
        Truth grid. 2.5 ms resolves the bench motions (< 1 Hz content: linear interpolation
        of a 0.7 Hz rate between grid points is off by 1.5e-5 relative, and the gyro model's
        first-order-hold discretisation is exact for that interpolant); the 5 ms gyro sample
        instants and the 1 s ADCS ticks lie on it, latencies are resolved to 2.5 ms.
    """

    gyro: GyroModelConfig = field(default_factory=paper_gyro_config)
    adcs_rate_hz: float = 1.0
    adcs_latency_s: float = 0.200
    adcs_jitter_s: float = 0.050
    adcs_noise_deg: float = 0.0005
    truth_dt_s: float = 2.5e-3

    def __post_init__(self):
        if not isinstance(self.gyro, GyroModelConfig):
            raise LctFfError('gyro must be a GyroModelConfig')
        _positive('adcs_rate_hz', self.adcs_rate_hz)
        _positive('truth_dt_s', self.truth_dt_s)
        for name in ('adcs_latency_s', 'adcs_jitter_s', 'adcs_noise_deg'):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise LctFfError(f'{name} must be >= 0, got {v!r}')


@dataclass(frozen=True)
class BenchRecord:
    """One simulated bench run (times in s, rates in rad/s)."""

    t_truth_s: np.ndarray
    q_truth: np.ndarray
    omega_truth_rad_s: np.ndarray
    t_gyro_s: np.ndarray
    omega_raw_rad_s: np.ndarray
    temperature_c: np.ndarray          # at the gyro samples
    t_adcs_s: np.ndarray               # time tags used by the terminal
    q_adcs: np.ndarray                 # what the terminal received


def simulate_bench(motion, duration_s: float, bench: BenchConfig = BenchConfig(),
                   rng: np.random.Generator | None = None,
                   temperature: TemperatureProfile | None = None) -> BenchRecord:
    """Truth, raw gyro samples and time-tagged ADCS quaternions for one run.

    ``rng`` drives the gyro noise, the ADCS latency jitter and the ADCS knowledge noise. The
    quaternion stamped ``t_k`` is the attitude of ``t_k − age_k``; for the first ones that is
    before ``t = 0``, where the motion is continued backwards from ``q(0)``.
    """
    if rng is None:
        raise LctFfError('rng is required (np.random.default_rng(seed))')
    duration_s = _positive('duration_s', duration_s)
    dt = bench.truth_dt_s
    n = int(round(duration_s / dt)) + 1
    t = np.arange(n) * dt
    w = motion.omega_body_rad_s(t)
    q = integrate_attitude(t, w)
    temp = None if temperature is None else temperature.temperature_c(t)
    t_g, w_g = simulate_gyro(t, w, bench.gyro, rng, temperature_c=temp)
    temp_g = (np.full(t_g.shape, bench.gyro.reference_temperature_c) if temperature is None
              else temperature.temperature_c(t_g))
    t_a = np.arange(0.0, duration_s + 1e-9, 1.0 / bench.adcs_rate_hz)
    age = bench.adcs_latency_s + rng.uniform(0.0, bench.adcs_jitter_s, t_a.size)
    k_a = np.round((t_a - age) / dt).astype(np.int64)
    q_a = q[np.clip(k_a, 0, n - 1)]
    if np.any(k_a < 0):
        # the first updates carry attitudes older than the record: the motion continued
        # backwards from q(0) (time reversed: body rate -ω(-τ)), so every update is as old
        # as its stamp says, whatever the rate at t = 0
        k_back = int(-k_a.min())
        tau = np.arange(k_back + 1) * dt
        q_back = integrate_attitude(tau, -motion.omega_body_rad_s(-tau), q0=q[0])
        neg = k_a < 0
        q_a[neg] = q_back[-k_a[neg]]
    if bench.adcs_noise_deg > 0:
        dphi = rng.normal(0.0, bench.adcs_noise_deg * DEG, (t_a.size, 3))
        q_a = quat_multiply(quat_from_rotvec(dphi), q_a)
    return BenchRecord(t, q, w, t_g, w_g, temp_g, t_a, q_a)


def static_calibration_run(bench: BenchConfig = BenchConfig(),
                           rng: np.random.Generator | None = None,
                           profile: TurntableProfile | None = None,
                           temperature_c: float = 25.0) -> StaticFitResult:
    """Section IV.B.1 in simulation: turntable profile → gyro model → Eq 2 fit.

    The turntable rate is the reference (exact), as the hexapod / turntable encoders are on
    the bench. Returns the fit (with its residuals and uncertainties).
    """
    if rng is None:
        raise LctFfError('rng is required (np.random.default_rng(seed))')
    profile = profile or TurntableProfile()
    dt = bench.truth_dt_s
    t = np.arange(int(round(profile.duration_s / dt)) + 1) * dt
    w = profile.omega_body_rad_s(t)
    t_g, w_g = simulate_gyro(t, w, bench.gyro, rng,
                             temperature_c=np.full(t.shape, float(temperature_c)))
    return fit_static_calibration(profile.omega_body_rad_s(t_g), w_g)


# ============================================================================================
# Table 3
# ============================================================================================
@dataclass(frozen=True)
class SweptMotion:
    """Two-axis sinusoidal sweep about the FSM x and y axes (Table 3 "tracking data")."""

    amplitude_deg_s: float = 15.0
    period_s: tuple = (20.0, 27.0)

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        return np.stack([np.sin(2 * np.pi * t / self.period_s[0]),
                         np.sin(2 * np.pi * t / self.period_s[1] + 1.0),
                         np.zeros_like(t)], axis=-1) * self.amplitude_deg_s * DEG


def mounting_record(angles_deg=(30.0, 75.0, 130.0), *, motion=None, duration_s=180.0,
                    noise_scale: float = 1.0, rng: np.random.Generator | None = None,
                    gyro: GyroModelConfig | None = None, truth_dt_s: float = 1e-3):
    """Table 3 data: FSM-axis rates and pre-calibrated gyro rates of the rotated motion.

    The body rate in the FSM frame, ``ω_fsm3 = [ω_x, ω_y, 0]`` (``motion``; default
    :class:`SweptMotion`), is rotated into the gyro frame by ``R(α, β, γ)`` and sampled by the
    IAM-20380 model (dynamics, 16-bit quantisation, saturation, noise PSD ``noise_scale²`` times
    the paper's; identity gain and zero offset: the gyro is pre-calibrated). The FSM rates are
    the true ``ω_x, ω_y`` at the gyro sample times.

    Returns ``(omega_fsm_rad_s (N, 2), omega_gyro_rad_s (N, 3))``.
    """
    motion = motion or SweptMotion()
    if noise_scale > 0 and rng is None:
        raise LctFfError('rng is required when noise_scale > 0')
    gyro = gyro or GyroModelConfig()
    gyro = replace(gyro, noise_psd_dps2_per_hz=0.02 ** 2 * float(noise_scale) ** 2)
    r = rotation_gyro_from_fsm(angles_deg)
    t = np.arange(int(round(duration_s / truth_dt_s)) + 1) * truth_dt_s
    w3 = motion.omega_body_rad_s(t)
    t_g, w_g = simulate_gyro(t, w3 @ r.T, gyro, rng or np.random.default_rng(0))
    # the gyro's ~1 ms group delay would bias the fit on a fast sweep; the FSM read-out is
    # compared at the same (delayed) instants, as a bench does by aligning the two streams
    delay = _group_delay_s(gyro)
    fsm = motion.omega_body_rad_s(t_g - delay)[:, :2]
    return fsm, w_g


def _group_delay_s(cfg: GyroModelConfig) -> float:
    """Low-frequency group delay of the gyro's ``H(s)`` (s): ``2ζ/ωn + 1/ωc``."""
    if not cfg.dynamics:
        return 0.0
    wn = 2 * np.pi * cfg.natural_frequency_hz
    wc = 2 * np.pi * cfg.lowpass_hz
    return 2 * cfg.damping / wn + 1.0 / wc


# ============================================================================================
# Fig 6: online bias during a temperature cycle, platform still
# ============================================================================================
class _Still:
    """Zero body rate (the hexapod holds still)."""

    def omega_body_rad_s(self, t_s) -> np.ndarray:
        return np.zeros(np.shape(t_s) + (3,))


@dataclass(frozen=True)
class DriftRun:
    """Result of :func:`temperature_drift_run` (times s, rates rad/s, one row per ADCS update).

    ``rate_static_rad_s`` / ``rate_online_rad_s`` are the 1 s means of the statically
    calibrated rate and of the online-corrected rate (the true rate is zero), i.e. what Fig 6b
    shows once the 0.28 deg/s per-sample noise is averaged.
    """

    t_s: np.ndarray
    temperature_c: np.ndarray
    bias_true_rad_s: np.ndarray
    bias_est_rad_s: np.ndarray
    rate_static_rad_s: np.ndarray
    rate_online_rad_s: np.ndarray

    def summary(self, from_s: float = 10.0) -> dict:
        """RMS (deg/s, all axes pooled) of the residuals from ``from_s`` on."""
        m = self.t_s >= from_s

        def rms(x):
            return float(np.sqrt(np.mean(np.square(x[m])))) / DEG
        return {'bias_error_rms_deg_s': rms(self.bias_est_rad_s - self.bias_true_rad_s),
                'rate_online_rms_deg_s': rms(self.rate_online_rad_s),
                'rate_static_rms_deg_s': rms(self.rate_static_rad_s),
                'bias_change_deg_s': float(np.ptp(self.bias_true_rad_s[m], axis=0).max()) / DEG,
                'peak_temperature_c': float(np.max(self.temperature_c))}


def temperature_drift_run(seed: int = 0, *, duration_s: float = 900.0, window_updates: int = 10,
                          mode: str = 'online_limited', bench: BenchConfig = BenchConfig(),
                          temperature: TemperatureProfile | None = None) -> DriftRun:
    """Fig 6 in simulation: the gyro is heated to ~50 °C and cools while the platform is still.

    The static calibration is the exact Eq 1 inverse at 25 °C (so every residual comes from the
    drift); the online estimator (:mod:`lct_ff.core.online_bias`) runs on the statically
    calibrated rates with the ADCS updates of the bench.
    """
    temperature = temperature or TemperatureProfile.heat_gun()
    rng = np.random.default_rng(seed)
    rec = simulate_bench(_Still(), duration_s, bench, rng, temperature)
    g = bench.gyro
    calib = StaticCalibration.from_error_model(g.gain_matrix, g.offset_rad_s)
    w_cal = calib.apply(rec.omega_raw_rad_s)
    track = estimate_bias_batch(rec.t_gyro_s, w_cal, rec.t_adcs_s, rec.q_adcs,
                                OnlineBiasConfig(mode=mode, window_updates=window_updates))
    w_on = w_cal + track.bias_at(rec.t_gyro_s)
    # 1 s means over the ADCS intervals, and the true bias at the interval ends
    mean_static = gyro_interval_means(rec.t_gyro_s, w_cal, rec.t_adcs_s)
    mean_online = gyro_interval_means(rec.t_gyro_s, w_on, rec.t_adcs_s)
    t_end = rec.t_adcs_s[1:]
    temp_end = temperature.temperature_c(t_end)
    o_t = (np.asarray(g.offset_rad_s)[None, :] + np.asarray(g.offset_temp_coeff_rad_s_per_k)
           * (temp_end - g.reference_temperature_c)[:, None])
    bias_true = -calib.apply(o_t)
    return DriftRun(t_s=t_end, temperature_c=temp_end, bias_true_rad_s=bias_true,
                    bias_est_rad_s=track.bias_rad_s, rate_static_rad_s=mean_static,
                    rate_online_rad_s=mean_online)
