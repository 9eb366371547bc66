#!/usr/bin/env python3
"""How low can any causal estimator go on Table 4 Case 2? A ladder of bounds.

The rows are Kalman filters on the bench's own data (the statically calibrated gyro samples
and the ADCS quaternions of ``lct_ff.sim.table4.run_table4``, same seeds), each knowing a
little more of the truth than the one before; all but ``identified sinusoids`` (the core
filter) are per-axis linear filters written here:

``rate random walk``
    The rate is a random walk driven by white acceleration (``q_α`` from the motion's
    acceleration statistics), the model of ``mekf_rate``: a check that this linear filter
    reproduces ``mekf_rate``.
``band-pass rate``
    The rate is the output of a damped resonator (a stationary Gauss-Markov process) whose
    centre frequency, bandwidth and variance are the scenario's documented statistics: bursts
    of sinusoids between ``freq_hz`` = 0.25 and 0.7 Hz at the burst's RMS rate. The best
    *generic* motion model this scenario admits without knowing when a burst runs.
``identified sinusoids``
    Causal and not clairvoyant: the core filter ``mekf_harmonic``
    (:mod:`lct_ff.core.mekf`, "Harmonic rate model") as ``lct-ff simulate`` runs it: two
    oscillators per axis whose frequencies it identifies every second from the periodogram of
    its last 16 s of gyro samples inside the documented band. It knows the band, not the
    bursts.
``generating model``
    Clairvoyant on the motion's structure: the filter knows every burst's start, length,
    envelope and its two frequencies per axis (``BurstManoeuvre``'s seeded draws), and only
    the four amplitudes per axis and burst are unknown (random constants, estimated from the
    data); the rate is zero during holds. This IS the simulation's generating model with its
    random amplitudes and phases as the unknowns.
``true rate``
    The true body rate itself (no gyro noise at all): what is left is the ADCS noise and the
    latency jitter.

Every row runs with the bias estimated (a random-walk state, the bench's
``BENCH_MEKF_BIAS_RW``) and with the *true* bias known, and with the ADCS as on the bench
(0.200 s + U(0, 0.050) s old on arrival; the filter knows the mean age 0.225 s and the
jitter's σ) and on time (no latency, no jitter; same noise). A delayed ADCS is fused exactly:
the filter clones the angle state at ``t_k − 0.225 s`` and updates the clone when the
quaternion stamped ``t_k`` arrives (stochastic cloning; equivalent to the MEKF's
re-propagation for a linear model).

The per-axis model is the small-angle linearisation ``φ̇ ≈ ω`` of the attitude: the excursions
of Case 2 stay below 0.1 deg, so the neglected ``½ φ × ω`` term is ~1e-6 rad over an ADCS
interval. The errors are measured exactly as Table 4 does (``euler_error_deg`` of the
estimated quaternion ``exp(φ̂)`` against the true quaternion, three axes pooled, from 20 s).

    .venv/bin/python scripts/study.py estimation_bound [--seeds 0 1 2 3 4] [--rows ...]
        [--json OUT.json] [--plot docs/img/estimation_bound_case2.png]
        [--replot OUT.json --plot PNG]     # only redraw (the time panel is recomputed)
        [--band-sweep]                     # the band-pass row over (f0, zeta), true bias
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402

DEG = np.pi / 180.0


def _van_loan(F: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete ``Φ = e^{F dt}`` and ``Q_d = ∫ e^{F s} Q_c e^{Fᵀ s} ds`` (Van Loan)."""
    from scipy.linalg import expm
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E = expm(M * dt)
    phi = E[n:, n:].T
    return phi, phi @ E[:n, n:]


class AxisModel:
    """A per-axis linear model: states ``[φ, motion…, b]``, gyro ``y = ω + b + v``.

    ``F, Qc`` the motion block (continuous, rate = ``c_rate · m``), stacked with the angle
    (``φ̇ = ω``) and the bias (random walk ``q_b``). Time-invariant (the clairvoyant model
    overrides :meth:`step`).
    """

    def __init__(self, F_m, Qc_m, c_rate, P0_m, q_b, sigma_b0, dt, bias_known):
        m = F_m.shape[0]
        self.bias_known = bias_known
        nb = 0 if bias_known else 1
        n = 1 + m + nb
        F = np.zeros((n, n))
        F[0, 1:1 + m] = c_rate
        F[1:1 + m, 1:1 + m] = F_m
        Qc = np.zeros((n, n))
        Qc[1:1 + m, 1:1 + m] = Qc_m
        if nb:
            Qc[-1, -1] = q_b
        self.phi, self.Qd = _van_loan(F, Qc, dt)
        self.n = n
        self.h_gyro = np.zeros(n)
        self.h_gyro[1:1 + m] = c_rate
        if nb:
            self.h_gyro[-1] = 1.0
        self.P0 = np.zeros((n, n))
        self.P0[0, 0] = (1.0 * DEG) ** 2
        self.P0[1:1 + m, 1:1 + m] = P0_m
        if nb:
            self.P0[-1, -1] = sigma_b0 ** 2
        self.c_rate = np.zeros(n)
        self.c_rate[1:1 + m] = c_rate

    def step(self, k, t):
        """(Φ, Q_d, h_gyro, c_rate) for the step ending at sample ``k`` (time ``t``)."""
        return self.phi, self.Qd, self.h_gyro, self.c_rate


def _clone_angle(x, P) -> None:
    """Stochastic cloning (in place): the last state becomes a copy of the angle ``φ`` (state
    0) at the ADCS sample's validity time, correlated with it as the covariance says."""
    x[:, -1] = x[:, 0]
    P[:, -1, :] = P[:, 0, :]
    P[:, :, -1] = P[:, :, 0]
    P[:, -1, -1] = P[:, 0, 0]


def _update_clone(x, P, z, r):
    """The delayed ADCS measurement ``z`` (per axis, rad) of the cloned angle with variance
    ``r`` (rad², per axis): Kalman update of every state through the clone's correlations."""
    S = P[:, -1, -1] + r
    K = P[:, :, -1] / S[:, None]
    x = x + K * (z - x[:, -1])[:, None]
    P = P - K[:, :, None] * P[:, -1, None, :]
    return x, 0.5 * (P + np.swapaxes(P, 1, 2))


def run_axis_filter(model, t_g, y, t_a, z, age_s, sigma_a, sigma_jitter_s, sigma_v,
                    known_rate=None):
    """Run one per-axis filter on all three axes at once; returns ``φ̂`` (N, 3).

    ``y`` (N, 3) the gyro (bias already removed when the bias is known), ``z`` (K, 3) the
    ADCS rotation vectors stamped ``t_a``, valid at ``t_a − age_s``. ``known_rate`` (N, 3)
    replaces the gyro by the true rate (the ``true rate`` row: no gyro update).
    """
    n_g = t_g.size
    n = model.n + 1                        # + the clone of φ at the ADCS validity time
    x = np.zeros((3, n))
    P = np.zeros((3, n, n))
    P[:, :n - 1, :n - 1] = model.P0
    P[:, -1, -1] = model.P0[0, 0]
    out = np.empty((n_g, 3))
    dt = t_g[1] - t_g[0]
    valid = t_a - age_s
    k_clone = np.clip(np.round(valid / dt).astype(np.int64), 0, n_g - 1)
    k_arrive = np.round(t_a / dt).astype(np.int64)
    clone_at = {int(kc): j for j, kc in enumerate(k_clone)}
    arrive_at = {int(ka): j for j, ka in enumerate(k_arrive) if ka < n_g}
    rate_at_clone = np.zeros(3)
    pending = None
    started = False
    PHI = np.eye(n)
    QD = np.zeros((n, n))
    for k in range(n_g):
        phi, Qd, h, c_rate = model.step(k, t_g[k])
        if k > 0:
            PHI[:n - 1, :n - 1] = phi
            QD[:n - 1, :n - 1] = Qd
            if known_rate is not None:
                x[:, 0] += 0.5 * (known_rate[k - 1] + known_rate[k]) * dt
                P = P + QD
            else:
                x = x @ PHI.T
                P = PHI @ P @ PHI.T + QD
        if known_rate is None:
            H = np.zeros(n)
            H[:n - 1] = h
            PH = P @ H                                  # (3, n)
            S = PH @ H + sigma_v ** 2                   # (3,)
            K = PH / S[:, None]
            x = x + K * (y[k] - x @ H)[:, None]
            P = P - K[:, :, None] * PH[:, None, :]
        j = clone_at.get(k)
        if j is not None:                               # clone φ at the validity time
            _clone_angle(x, P)
            rate_at_clone = (known_rate[k] if known_rate is not None else
                             x[:, :n - 1] @ c_rate)
            pending = j
        j = arrive_at.get(k)
        if j is not None and pending == j:
            x, P = _update_clone(x, P, z[j], sigma_a ** 2 + (sigma_jitter_s * rate_at_clone) ** 2)
            started = True
        out[k] = x[:, 0] if started else np.nan
    return out


class GeneratingModel(AxisModel):
    """Clairvoyant on the structure of ``BurstManoeuvre``: per axis, the rate is
    ``env(t) Σ_j s_j [a_j sin(2π f_j u) + c_j cos(2π f_j u)]`` during a burst (``u`` the time
    since its start, ``s_j`` the burst's known weight × scale folded into the amplitudes), zero
    during holds; the four amplitudes per axis are unknown constants, reset to their prior at
    each burst start. States ``[φ, a1, c1, a2, c2, b]``; ``Φ`` and ``h_gyro`` vary with time.

    The motion is evaluated at the gyro sample instants minus the gyro's group delay (the
    sensor dynamics), where the gyro measures it.
    """

    def __init__(self, motion, t_g, dt, q_b, sigma_b0, bias_known, amp_sigma_rad_s,
                 delay_s):
        self.motion = motion
        self.bias_known = bias_known
        nb = 0 if bias_known else 1
        self.n = 1 + 4 + nb
        self.nb = nb
        self.P0 = np.zeros((self.n, self.n))
        self.P0[0, 0] = (1.0 * DEG) ** 2
        self.P0[1:5, 1:5] = np.eye(4) * amp_sigma_rad_s ** 2
        if nb:
            self.P0[-1, -1] = sigma_b0 ** 2
        self.amp_sigma = amp_sigma_rad_s
        self.q_b = q_b
        self.dt = dt
        # the regressors at every sample (per axis, 4) and their integrals over each step
        self.basis = self._basis(t_g - delay_s)            # (N, 3, 4)
        basis_mid = self._basis(t_g - 0.5 * dt)
        self.integral = np.zeros_like(self.basis)          # Simpson over [t_{k-1}, t_k]
        self.integral[1:] = dt / 6 * (self._basis(t_g[:-1]) + 4 * basis_mid[1:]
                                      + self._basis(t_g[1:]))
        self.burst_id = self._burst_ids(t_g)
        self.c_rate = np.zeros(self.n)

    def _burst_ids(self, t):
        ids = np.full(t.shape, -1)
        for i, b in enumerate(self.motion._bursts):
            ids[(t >= b[0]) & (t <= b[0] + b[1])] = i
        return ids

    def _basis(self, t):
        """(N, 3, 4) regressors ``env · s_j · [sin, cos]`` (rad/s per unit amplitude)."""
        ramp = self.motion.ramp_s
        out = np.zeros(t.shape + (3, 4))
        for b in self.motion._bursts:
            t0, length, freqs, phases, weights, scale = b
            m = (t >= t0) & (t <= t0 + length)
            if not np.any(m):
                continue
            u = t[m][:, None] - t0
            env = np.clip(np.minimum(u, length - u) / ramp, 0.0, 1.0)
            env = 0.5 - 0.5 * np.cos(np.pi * env)
            for j in range(2):
                arg = 2 * np.pi * freqs[:, j] * u                 # (M, 3)
                out[m, :, 2 * j] = env * np.sin(arg) * scale * DEG
                out[m, :, 2 * j + 1] = env * np.cos(arg) * scale * DEG
        return out


def run_generating_filter(gm: GeneratingModel, t_g, y, t_a, z, age_s, sigma_a, sigma_jitter_s,
                          sigma_v):
    """:func:`run_axis_filter` for the time-varying :class:`GeneratingModel` (per axis)."""
    n_g = t_g.size
    n = gm.n + 1
    x = np.zeros((3, n))
    P = np.zeros((3, n, n))
    P[:, :n - 1, :n - 1] = gm.P0
    P[:, -1, -1] = gm.P0[0, 0]
    out = np.empty((n_g, 3))
    dt = gm.dt
    k_clone = np.clip(np.round((t_a - age_s) / dt).astype(np.int64), 0, n_g - 1)
    k_arrive = np.round(t_a / dt).astype(np.int64)
    clone_at = {int(kc): j for j, kc in enumerate(k_clone)}
    arrive_at = {int(ka): j for j, ka in enumerate(k_arrive) if ka < n_g}
    pending, started = None, False
    rate_at_clone = np.zeros(3)
    PHI = np.tile(np.eye(n), (3, 1, 1))
    QD = np.zeros((n, n))
    if gm.nb:
        QD[gm.n - 1, gm.n - 1] = gm.q_b * dt
    prev_burst = -1
    for k in range(n_g):
        if k > 0:
            PHI[:, 0, 1:5] = gm.integral[k]
            x = np.einsum('aij,aj->ai', PHI, x)
            P = PHI @ P @ np.swapaxes(PHI, 1, 2) + QD
        b = gm.burst_id[k]
        if b != prev_burst and b >= 0:                  # a new burst: fresh amplitudes
            x[:, 1:5] = 0.0
            P[:, 1:5, :] = 0.0
            P[:, :, 1:5] = 0.0
            P[:, 1:5, 1:5] = np.eye(4) * gm.amp_sigma ** 2
        prev_burst = b
        H = np.zeros((3, n))
        H[:, 1:5] = gm.basis[k]
        if gm.nb:
            H[:, gm.n - 1] = 1.0
        PH = np.einsum('aij,aj->ai', P, H)
        S = np.einsum('ai,ai->a', PH, H) + sigma_v ** 2
        K = PH / S[:, None]
        x = x + K * (y[k] - np.einsum('ai,ai->a', x, H))[:, None]
        P = P - K[:, :, None] * PH[:, None, :]
        j = clone_at.get(k)
        if j is not None:
            _clone_angle(x, P)
            rate_at_clone = np.einsum('ai,ai->a', x[:, 1:5], gm.basis[k])
            pending = j
        j = arrive_at.get(k)
        if j is not None and pending == j:
            x, P = _update_clone(x, P, z[j], sigma_a ** 2 + (sigma_jitter_s * rate_at_clone) ** 2)
            started = True
        out[k] = x[:, 0] if started else np.nan
    return out


def resonator(f0_hz: float, zeta: float, sigma_rate_rad_s: float):
    """A damped resonator ``ω̈ + 2ζω₀ω̇ + ω₀²ω = η``: ``(F, Q_c, c_rate, P0)`` with the
    stationary rate variance ``σ² = q / (4 ζ ω₀³)``."""
    w0 = 2 * np.pi * f0_hz
    F = np.array([[0.0, 1.0], [-w0 * w0, -2 * zeta * w0]])
    q = sigma_rate_rad_s ** 2 * 4 * zeta * w0 ** 3
    Qc = np.diag([0.0, q])
    P0 = np.diag([sigma_rate_rad_s ** 2, (w0 * sigma_rate_rad_s) ** 2])
    return F, Qc, np.array([1.0, 0.0]), P0


ROWS = ('rate random walk', 'band-pass rate', 'identified sinusoids', 'generating model',
        'true rate')


def bench_inputs(case: str, seed: int, on_time: bool):
    """The bench run of ``run_table4(Table4Config(case, seed))`` (same draws), with the
    ADCS latency and jitter set to zero when ``on_time`` (the gyro and ADCS noise draws are
    the same)."""
    from dataclasses import replace

    from lct_ff.core.calibration import StaticCalibration  # noqa: F401
    from lct_ff.sim.cases import simulate_bench, static_calibration_run
    from lct_ff.sim.table4 import Table4Config
    cfg = Table4Config(case=case, seed=seed)
    bench = cfg.bench
    if on_time:
        bench = replace(bench, adcs_latency_s=0.0, adcs_jitter_s=0.0)
    rng_cal, rng_bench = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    calib = static_calibration_run(cfg.bench, rng_cal,
                                   temperature_c=cfg.calibration_temperature_c).calibration
    rec = simulate_bench(cfg.motion(), cfg.duration_s, bench, rng_bench, cfg.temperature)
    g = bench.gyro
    o_t = (np.asarray(g.offset_rad_s)[None, :] + np.asarray(g.offset_temp_coeff_rad_s_per_k)
           * (rec.temperature_c - g.reference_temperature_c)[:, None])
    bias_true = -calib.apply(o_t)
    return cfg, bench, rec, calib.apply(rec.omega_raw_rad_s), bias_true


def run_row(row: str, case: str, seed: int, *, bias_known: bool, on_time: bool,
            band=None) -> dict:
    """One row of the ladder on one seed: ``{"mean_deg", "std_deg"}`` (Table 4's μθ, σθ)."""
    from lct_ff.core.quaternion import quat_from_rotvec, quat_to_rotvec
    from lct_ff.sim.cases import _group_delay_s
    from lct_ff.sim.table4 import BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S, error_stats, euler_error_deg
    cfg, bench, rec, w_cal, bias_true = bench_inputs(case, seed, on_time)
    g = bench.gyro
    t_g = rec.t_gyro_s
    dt = float(t_g[1] - t_g[0])
    y = w_cal + bias_true if bias_known else w_cal
    sigma_v = np.sqrt(g.noise_psd_dps2_per_hz / g.noise_ts_s) * DEG
    age = bench.adcs_latency_s + 0.5 * bench.adcs_jitter_s
    sj = bench.adcs_jitter_s / np.sqrt(12.0)
    sa = max(bench.adcs_noise_deg, 1e-6) * DEG
    z = quat_to_rotvec(rec.q_adcs)
    q_b = (BENCH_MEKF_BIAS_RW_DEG_S_SQRT_S * DEG) ** 2
    sb0 = 0.5 * DEG
    motion = cfg.motion()
    if row == 'rate random walk':
        # q_α as the core mekf_rate has it: identified from the calibrated gyro record
        from lct_ff.sim.table4 import estimator_configs
        rc = estimator_configs(bench, t_g, y)['mekf_rate']
        model = AxisModel(np.zeros((1, 1)), np.array([[rc.angular_accel_psd_rad2_s3]]),
                          np.array([1.0]), np.array([[rc.initial_rate_sigma_rad_s ** 2]]),
                          q_b, sb0, dt, bias_known)
        phi = run_axis_filter(model, t_g, y, rec.t_adcs_s, z, age, sa, sj, sigma_v)
    elif row == 'band-pass rate':
        lo, hi = motion.freq_hz[0]
        f0 = np.sqrt(lo * hi)                       # geometric centre of the band
        zeta = (hi - lo) / (2 * f0)                 # half-power bandwidth = the band
        if band is not None:                        # --band-sweep: (f0, ζ) given
            f0, zeta = band
        t = np.arange(0.0, cfg.duration_s, 0.005)
        w = motion.omega_body_rad_s(t)
        sig = float(np.sqrt(np.mean(w * w)))
        F, Qc, c, P0 = resonator(f0, zeta, sig)
        model = AxisModel(F, Qc, c, P0, q_b, sb0, dt, bias_known)
        phi = run_axis_filter(model, t_g, y, rec.t_adcs_s, z, age, sa, sj, sigma_v)
    elif row == 'identified sinusoids':
        # the core filter itself (method mekf_harmonic), as lct-ff simulate runs it
        from dataclasses import replace

        from lct_ff.core.mekf_batch import mekf_batch
        from lct_ff.sim.table4 import estimator_configs
        hc = estimator_configs(bench, t_g, y)['mekf_harmonic']
        if bias_known:                              # pin the bias states at the true bias
            hc = replace(hc, initial_bias_sigma_rad_s=1e-9 * DEG, bias_rw_rad_per_s_sqrt_s=0.0)
        q = mekf_batch(t_g, y, rec.t_adcs_s, rec.q_adcs, hc).q
        phi = quat_to_rotvec(q)
    elif row == 'generating model':
        gm = GeneratingModel(motion, t_g, dt, q_b, sb0, bias_known, amp_sigma_rad_s=1.0,
                             delay_s=_group_delay_s(g))
        phi = run_generating_filter(gm, t_g, y, rec.t_adcs_s, z, age, sa, sj, sigma_v)
    elif row == 'true rate':
        w_true = motion.omega_body_rad_s(t_g)
        model = AxisModel(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros(0), np.zeros((0, 0)),
                          q_b, sb0, dt, True)
        phi = run_axis_filter(model, t_g, None, rec.t_adcs_s, z, age, sa, sj, sigma_v,
                              known_rate=w_true)
    else:
        raise ValueError(row)
    q_true = rec.q_truth[np.round(t_g / bench.truth_dt_s).astype(np.int64)]
    ev = (t_g >= cfg.eval_from_s) & np.isfinite(phi[:, 0])
    err = euler_error_deg(quat_from_rotvec(phi[ev]), q_true[ev])
    return {**error_stats(err), 'series_deg': err}


VARIANTS = ((False, False), (False, True), (True, False), (True, True))   # (bias known, on time)
GOAL_DEG = 0.0098


def _variant_name(bias_known: bool, on_time: bool) -> str:
    return (f'bias {"known" if bias_known else "estimated"}, '
            f'ADCS {"on time" if on_time else "0.225 s old"}')


def plot(result: dict, series: dict, path: str) -> None:
    """Bars of the ladder (mean over the seeds, per-seed range) and the error over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8.5, 8.0), constrained_layout=True,
                                  gridspec_kw={'height_ratios': [3, 2]})
    rows = [r for r in ROWS if any(e['row'] == r for e in result['rows'])]
    width = 0.2
    for v, (bk, ot) in enumerate(VARIANTS):
        means, lo, hi = [], [], []
        for r in rows:
            e = next(e for e in result['rows'] if e['row'] == r and e['bias_known'] == bk
                     and e['adcs_on_time'] == ot)
            means.append(e['mean_deg'])
            lo.append(e['mean_deg'] - min(e['per_seed_deg']))
            hi.append(max(e['per_seed_deg']) - e['mean_deg'])
        y = np.arange(len(rows)) + (v - 1.5) * width
        ax.barh(y, means, width, xerr=[lo, hi], capsize=2, label=_variant_name(bk, ot))
    ref = result.get('reference', {})
    for name, style in (('quaternion_online_limited', ('k', '--')), ('mekf', ('C5', ':')),
                        ('mekf_rate', ('C6', ':'))):
        if name in ref:
            ax.axvline(ref[name]['mean_deg'], color=style[0], ls=style[1], lw=1,
                       label=f'{name} on the bench {ref[name]["mean_deg"]:.4f}°')
    ax.axvline(GOAL_DEG, color='r', lw=1.5, label=f'goal {GOAL_DEG}°')
    ax.set_yticks(np.arange(len(rows)), rows)
    ax.invert_yaxis()
    ax.set_xscale('log')
    ax.set_xlabel('Case 2 mean |Euler error| (deg), seeds ' +
                  ', '.join(map(str, result['seeds'])))
    ax.legend(fontsize=7, loc='lower right')
    ax.set_title('What a causal estimator can reach on Case 2: models that know more of the truth')
    for name, err in series.items():
        t, e = err
        ax2.plot(t, e, lw=0.7, label=name)
    ax2.axhline(GOAL_DEG, color='r', lw=1)
    ax2.set_xlabel('time (s)')
    ax2.set_ylabel('|Euler error| max over axes (deg)')
    ax2.set_yscale('log')
    ax2.set_ylim(1e-5, 0.1)
    if series:
        ax2.legend(fontsize=7, loc='upper right')
    ax2.set_title(f'seed {result["seeds"][0]}, bias estimated, ADCS 0.225 s old '
                  f'(a hold, then a burst from 135 s)', fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    from lct_ff.env import progress_bar as tqdm
    from lct_ff.sim.table4 import Table4Config, run_table4
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--case', default='case2', choices=('case1', 'case2'))
    ap.add_argument('--seeds', type=int, nargs='+', default=[0, 1, 2, 3, 4])
    ap.add_argument('--rows', nargs='+', default=list(ROWS), choices=ROWS)
    ap.add_argument('--no-reference', action='store_true',
                    help='skip the bench methods (online-limited, mekf, mekf_rate)')
    ap.add_argument('--json', help='write the table as JSON here')
    ap.add_argument('--plot', help='write the figure (PNG) here')
    ap.add_argument('--window', type=float, nargs=2, default=(120.0, 150.0),
                    help='time span (s) of the error-over-time panel')
    ap.add_argument('--replot', metavar='JSON',
                    help='take the table from this --json output and only recompute the '
                         'error-over-time panel (first seed) for --plot')
    ap.add_argument('--band-sweep', action='store_true',
                    help='only the band-pass row, true bias, bench ADCS, first seed, over a '
                         'grid of its centre frequency and damping (tuned against the truth)')
    args = ap.parse_args(argv)
    if args.band_sweep:
        for f0 in (0.3, 0.42, 0.55):
            for zeta in (0.05, 0.15, 0.3, 0.54, 1.0):
                r = run_row('band-pass rate', args.case, args.seeds[0], bias_known=True,
                            on_time=False, band=(f0, zeta))
                print(f'band-pass f0 {f0:.2f} Hz zeta {zeta:.2f}: mean {r["mean_deg"]:.5f} deg',
                      flush=True)
        return 0
    if args.replot:
        result = json.loads(Path(args.replot).read_text())
        args.seeds, args.case = result['seeds'], result['case']
        series = {r: run_row(r, args.case, args.seeds[0], bias_known=False,
                             on_time=False)['series_deg'] for r in tqdm(ROWS, desc='rows')}
        _write_plot(args, result, series)
        return 0
    if args.case != 'case2' and ('identified sinusoids' in args.rows or
                                 'generating model' in args.rows or
                                 'band-pass rate' in args.rows):
        ap.error('the band-pass, identified and generating rows model Case 2\'s bursts; '
                 'use --rows "rate random walk" "true rate" for case1')
    jobs = [(r, bk, ot, s) for r in args.rows for bk, ot in VARIANTS for s in args.seeds]
    per = {}
    series = {}
    for row, bk, ot, seed in tqdm(jobs, desc='estimators x variants x seeds'):
        res = run_row(row, args.case, seed, bias_known=bk, on_time=ot)
        per.setdefault((row, bk, ot), []).append(res['mean_deg'])
        if seed == args.seeds[0] and not bk and not ot:
            series[row] = res['series_deg']
    result = {'case': args.case, 'seeds': args.seeds, 'goal_deg': GOAL_DEG, 'rows': [],
              'reference': {}}
    for (row, bk, ot), vals in per.items():
        result['rows'].append({'row': row, 'bias_known': bk, 'adcs_on_time': ot,
                               'per_seed_deg': vals, 'mean_deg': float(np.mean(vals))})
    if not args.no_reference:
        ref = {}
        for seed in tqdm(args.seeds, desc='bench methods (run_table4)'):
            r = run_table4(Table4Config(case=args.case, seed=seed),
                           methods=('quaternion_online_limited', 'mekf', 'mekf_rate'))
            for m, v in r.methods.items():
                ref.setdefault(m, []).append(v['mean_deg'])
        result['reference'] = {m: {'per_seed_deg': v, 'mean_deg': float(np.mean(v))}
                               for m, v in ref.items()}
    print(f'{args.case}, seeds {args.seeds}: mean |Euler error| (deg), goal <= {GOAL_DEG}')
    print(f'  {"estimator":22s} {"variant":38s} {"mean":>8s}  per seed')
    for e in result['rows']:
        print(f'  {e["row"]:22s} {_variant_name(e["bias_known"], e["adcs_on_time"]):38s} '
              f'{e["mean_deg"]:8.5f}  ' + ' '.join(f'{v:.5f}' for v in e['per_seed_deg']))
    for m, e in result['reference'].items():
        print(f'  {m:22s} {"(bench method, run_table4)":38s} {e["mean_deg"]:8.5f}  '
              + ' '.join(f'{v:.5f}' for v in e['per_seed_deg']))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    if args.plot:
        _write_plot(args, result, series)
    return 0


def _write_plot(args, result: dict, series: dict) -> None:
    from lct_ff.sim.table4 import Table4Config
    if args.plot:
        cfg = Table4Config(case=args.case, seed=args.seeds[0])
        t_g = np.arange(0.0, cfg.duration_s + 1e-9, 0.005)
        t_ev = t_g[t_g >= cfg.eval_from_s]
        lo, hi = args.window
        panel = {}
        for row, err in series.items():
            m = (t_ev >= lo) & (t_ev <= hi)
            if err.shape[0] == t_ev.size:
                panel[row] = (t_ev[m], err[m].max(axis=1))
        plot(result, panel, args.plot)


if __name__ == '__main__':
    sys.exit(main())
