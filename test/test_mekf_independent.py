"""The MEKF (lct_ff.core.mekf) against a textbook filter written here, independently.

The reference below is the error-state Kalman filter of the model that ``lct_ff.core.mekf``'s
module docstring states (Lefferts, Markley & Shuster; Markley & Crassidis Sec. 6.2), written
the plain way: full matrices, ``scipy.spatial.transform.Rotation`` for every attitude
operation, one sorted timeline of gyro samples and ADCS validity instants, no history, no
replay, no scalar fast paths. It shares nothing with the module but the documented equations
and the configuration values. The filter under test is run both per sample (as a node feeds
it) and through :func:`mekf_batch`; both must match the reference to a tolerance far below
any modelling difference (see ``ATT_TOL_RAD``).
"""
from __future__ import annotations

from estimator_drive import drive
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_batch import mekf_batch
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.tuning import angular_accel_psd_for

DEG = np.pi / 180.0
FS = 200.0

#: agreement required of the attitude (rad). Rounding alone leaves ~1e-15 rad here; the
#: smallest modelling changes tried in the reference (the rate held over a step instead of the
#: trapezoid: 9e-5 rad; the jitter term of R left out: 3e-4 rad, on the 0.225 s latency
#: record) move it by > 1e-5 rad, so this bound is five orders of magnitude from either.
ATT_TOL_RAD = 1e-10
#: relative agreement of the attitude covariance (same reasoning: rounding ~1e-12)
COV_RTOL = 1e-7


# ------------------------------------------------------------------------------ the records
def _record(duration_s, *, latency_s, seed, scale=(0.0, 0.0, 0.0), amp_deg_s=2.0):
    """Truth on the 200 Hz grid (integrated here with scipy, trapezoidal rate per step), a
    gyro with bias, scale error and white noise, 1 Hz ADCS stamped ``latency_s`` after its
    validity instant."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * FS) + 1) / FS
    phase = np.array([[0.3, 0.0], [0.2, 1.0 + np.pi / 2], [0.25, 2.0]])     # sin(a t + b)
    w = amp_deg_s * DEG * np.sin(np.outer(t, phase[:, 0]) + phase[:, 1])
    steps = Rotation.from_rotvec(0.5 * (w[:-1] + w[1:]) / FS)
    rots = [Rotation.identity()]
    for k in range(len(steps)):
        rots.append(rots[-1] * steps[k])
    q = Rotation.concatenate(rots).as_quat()
    bias = np.deg2rad([0.05, -0.03, 0.02])
    gyro = w * (1.0 + np.asarray(scale)) + bias + rng.normal(
        0.0, 0.02 * DEG * np.sqrt(FS), w.shape)
    ta = np.arange(1.0, duration_s, 1.0)
    at = np.round((ta - latency_s) * FS).astype(int)
    noise = Rotation.from_rotvec(rng.normal(0, 0.0005 * DEG, (ta.size, 3)))
    qa = (Rotation.from_quat(q[at]) * noise).as_quat()
    return t, q, gyro, ta, qa


#: filter settings from the record's own sensor figures (ARW, ADCS noise) and a loose bias prior
SETTINGS = {'arw_rad_per_sqrt_s': 0.02 * DEG, 'bias_rw_rad_per_s_sqrt_s': 1e-5 * DEG,
            'adcs_noise_rad': 0.0005 * DEG, 'initial_bias_sigma_rad_s': 0.2 * DEG}


def _config(**kw):
    return MekfConfig(**(SETTINGS | kw))


# ------------------------------------------------------------------------------ the reference
class TextbookMekf:
    """Error-state filter with ``x = [δθ, (δω | δh), δβ, (δs)]`` and
    ``q_true = exp(δθ) ⊗ q̂``. In scipy terms (active rotations body -> reference) Markley's
    ``p ⊗ q`` is ``R(q) * R(p)``, so ``exp(φ) ⊗ q̂`` is ``R̂ * Rotation.from_rotvec(φ)`` and the
    attitude matrix Λ(e) of a step ``e`` is ``R(e).as_matrix().T``."""

    def __init__(self, cfg: MekfConfig, harmonic_freqs_hz=None):
        self.c = cfg
        self.mode = ('harmonic' if cfg.harmonic else 'rate' if cfg.rate_states
                     else 'scale' if cfg.estimate_scale else 'classic')
        self.freqs = harmonic_freqs_hz
        self.R = None

    # state layout
    def _n(self):
        return {'classic': 6, 'scale': 9, 'rate': 9, 'harmonic': 18}[self.mode]

    def _bias_ix(self):
        return {'classic': slice(3, 6), 'scale': slice(3, 6), 'rate': slice(6, 9),
                'harmonic': slice(15, 18)}[self.mode]

    def _C(self):
        """Harmonic model: the rate of axis a is h[4a] + h[4a + 2]."""
        C = np.zeros((3, 12))
        for a in range(3):
            C[a, 4 * a] = C[a, 4 * a + 2] = 1.0
        return C

    def _rate_hat(self):
        if self.mode == 'rate':
            return self.w.copy()
        if self.mode == 'harmonic':
            return self._C() @ self.h
        return None

    def _corrected(self, w_meas):
        return (w_meas - self.b) / (1.0 + self.s)

    def init(self, q_adcs, w_meas):
        c = self.c
        self.R = Rotation.from_quat(q_adcs)
        self.b = np.array(c.initial_bias_rad_s, dtype=float)
        self.s = np.zeros(3)
        d = [c.initial_attitude_sigma_rad ** 2] * 3
        if self.mode == 'rate':
            self.w = np.asarray(w_meas) - self.b
            d += [c.initial_rate_sigma_rad_s ** 2] * 3
        if self.mode == 'harmonic':
            self.h = np.zeros(12)
            d += [0.5 * c.harmonic_rate_sigma_rad_s ** 2] * 12
        d += [c.initial_bias_sigma_rad_s ** 2] * 3
        if self.mode == 'scale':
            d += [c.initial_scale_sigma ** 2] * 3
        self.P = np.diag(d)
        self.adcs(q_adcs, w_meas)

    def step(self, w0, w1, dt, gyro_var=None):
        """Propagate over ``dt`` between the rates ``w0`` and ``w1``; with ``gyro_var`` the
        rate models then fuse ``w1`` as a measurement of ``ω + β``."""
        c, n = self.c, self._n()
        F, Q = np.eye(n), np.zeros((n, n))
        I3 = np.eye(3)
        if dt > 0 and self.mode in ('classic', 'scale'):
            wbar = 0.5 * (self._corrected(w0) + self._corrected(w1))      # trapezoid
            e = Rotation.from_rotvec(wbar * dt)
            F[:3, :3] = e.as_matrix().T
            F[:3, 3:6] = -dt * I3
            sv, su = c.arw_rad_per_sqrt_s ** 2, c.bias_rw_rad_per_s_sqrt_s ** 2
            Q[:3, :3] = (sv * dt + su * dt ** 3 / 3.0) * I3                # Farrenkopf
            Q[:3, 3:6] = Q[3:6, :3] = -0.5 * su * dt * dt * I3
            Q[3:6, 3:6] = su * dt * I3
            if self.mode == 'scale':
                F[:3, 6:9] = -dt * np.diag(wbar)
                Q[6:9, 6:9] = c.scale_rw_per_sqrt_s ** 2 * dt * I3
            self.R = self.R * e
            self.P = F @ self.P @ F.T + Q
        elif dt > 0 and self.mode == 'rate':
            e = Rotation.from_rotvec(self.w * dt)
            F[:3, :3] = e.as_matrix().T
            F[:3, 3:6] = dt * I3
            qa = c.angular_accel_psd_rad2_s3
            Q[:3, :3] = qa * dt ** 3 / 3.0 * I3
            Q[:3, 3:6] = Q[3:6, :3] = 0.5 * qa * dt * dt * I3
            Q[3:6, 3:6] = qa * dt * I3
            Q[6:9, 6:9] = c.bias_rw_rad_per_s_sqrt_s ** 2 * dt * I3
            self.R = self.R * e
            self.P = F @ self.P @ F.T + Q
        elif dt > 0 and self.mode == 'harmonic':
            lam = 1.0 / c.harmonic_coherence_s
            Fh = np.zeros((12, 12))
            for a in range(3):
                for j in range(2):
                    th = 2 * np.pi * self.freqs[a, j] * dt
                    i = 4 * a + 2 * j
                    Fh[i:i + 2, i:i + 2] = np.exp(-lam * dt) * np.array(
                        [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
            C = self._C()
            h1 = Fh @ self.h
            e = Rotation.from_rotvec(0.5 * (C @ self.h + C @ h1) * dt)
            F[:3, :3] = e.as_matrix().T
            F[3:15, 3:15] = Fh
            F[:3, 3:15] = 0.5 * dt * (C + C @ Fh)
            Q[3:15, 3:15] = 0.5 * c.harmonic_rate_sigma_rad_s ** 2 * (
                1 - np.exp(-2 * lam * dt)) * np.eye(12)
            Q[15:18, 15:18] = c.bias_rw_rad_per_s_sqrt_s ** 2 * dt * I3
            self.R, self.h = self.R * e, h1
            self.P = F @ self.P @ F.T + Q
        if gyro_var is not None and self.mode in ('rate', 'harmonic'):
            H = np.zeros((3, n))
            if self.mode == 'rate':
                H[:, 3:6] = I3
            else:
                H[:, 3:15] = self._C()
            H[:, self._bias_ix()] = I3
            z = w1 - (self._rate_hat() + self.b)
            self._fuse(z, H, gyro_var * I3, joseph=False)

    def _fuse(self, z, H, Rm, joseph):
        S = H @ self.P @ H.T + Rm
        K = self.P @ H.T @ np.linalg.inv(S)
        dx = K @ z
        ikh = np.eye(self._n()) - K @ H
        self.P = (ikh @ self.P @ ikh.T + K @ Rm @ K.T) if joseph else ikh @ self.P
        self.P = 0.5 * (self.P + self.P.T)
        self.R = self.R * Rotation.from_rotvec(dx[:3])                     # reset
        self.b = self.b + dx[self._bias_ix()]
        if self.mode == 'scale':
            self.s = self.s + dx[6:9]
        elif self.mode == 'rate':
            self.w = self.w + dx[3:6]
        elif self.mode == 'harmonic':
            self.h = self.h + dx[3:15]

    def adcs(self, q_adcs, w_meas):
        c, n = self.c, self._n()
        rate = self._rate_hat()
        if rate is None:
            rate = self._corrected(np.asarray(w_meas))
        z = (self.R.inv() * Rotation.from_quat(q_adcs)).as_rotvec()
        Rm = c.adcs_noise_rad ** 2 * np.eye(3) + c.adcs_latency_jitter_s ** 2 * np.outer(rate,
                                                                                         rate)
        H = np.zeros((3, n))
        H[:, :3] = np.eye(3)
        self._fuse(z, H, Rm, joseph=True)


def reference_run(t, w, ta, qa, cfg, harmonic_freqs_hz=None):
    """The reference on the record: the estimate at each gyro sample given every ADCS
    quaternion valid at or before it (NaN before the first), and the attitude covariance."""
    f = TextbookMekf(cfg, harmonic_freqs_hz)
    valid = ta - cfg.adcs_latency_s
    out = np.full((t.size, 4), np.nan)
    cov = np.full((t.size, 3, 3), np.nan)
    k = 0
    prev_t, prev_w, prev_sample_t = None, None, None
    gyro_var = cfg.arw_rad_per_sqrt_s ** 2 / cfg.gap_s
    for i in range(t.size):
        if prev_sample_t is not None and 0 < t[i] - prev_sample_t <= cfg.gap_s:
            gyro_var = cfg.arw_rad_per_sqrt_s ** 2 / (t[i] - prev_sample_t)   # σ_v² / T
        prev_sample_t = t[i]
        # ADCS instants strictly before this sample: the rate interpolated there
        while k < ta.size and valid[k] < t[i]:
            if i == 0:
                w_m = w[0]
            else:
                fr = (valid[k] - t[i - 1]) / (t[i] - t[i - 1])
                w_m = w[i - 1] + fr * (w[i] - w[i - 1])
            if f.R is None:
                f.init(qa[k], w_m)
            else:
                f.step(prev_w, w_m, valid[k] - prev_t)
                f.adcs(qa[k], w_m)
            prev_t, prev_w = valid[k], w_m
            k += 1
        if f.R is not None:
            f.step(prev_w, w[i], t[i] - prev_t, gyro_var)
        prev_t, prev_w = t[i], w[i]
        # an ADCS instant at the sample itself updates the sample's state
        if k < ta.size and valid[k] == t[i]:
            if f.R is None:
                f.init(qa[k], w[i])
            else:
                f.adcs(qa[k], w[i])
            k += 1
        if f.R is not None:
            out[i] = f.R.as_quat()
            cov[i] = f.P[:3, :3]
    return out, cov


def _per_sample(t, w, ta, qa, cfg):
    """The filter as a node drives it: each ADCS quaternion when its stamp has come."""
    f = Mekf(cfg)
    return drive(f, t, w, ta, qa), f


def _angle(qa, qb):
    return (Rotation.from_quat(qa).inv() * Rotation.from_quat(qb)).magnitude()


def _compare(t, q_true, w, ta, qa, cfg, harmonic_freqs_hz=None):
    ref_q, ref_cov = reference_run(t, w, ta, qa, cfg, harmonic_freqs_hz)
    tr = mekf_batch(t, w, ta, qa, cfg)
    ps_q, f = _per_sample(t, w, ta, qa, cfg)
    # the published estimate at a sample includes the ADCS quaternions whose stamp had come;
    # the reference at that sample has those valid by then: compare where the two sets agree
    # (no quaternion valid at or before the sample but stamped after it)
    valid = ta - cfg.adcs_latency_s
    waiting = np.zeros(t.size, dtype=bool)
    for v, s in zip(valid, ta):
        waiting |= (t >= v) & (t < s)
    m = np.isfinite(ref_q[:, 0]) & ~waiting
    assert m.sum() > 0.7 * t.size
    assert np.array_equal(np.isfinite(tr.q[:, 0]), np.isfinite(ps_q[:, 0]))
    assert np.all(np.isfinite(tr.q[m, 0]))
    assert np.max(_angle(ref_q[m], tr.q[m])) < ATT_TOL_RAD
    assert np.max(_angle(ref_q[m], ps_q[m])) < ATT_TOL_RAD
    # relative to the covariance's size (its off-diagonal terms are rounding-level zeros here)
    scale = np.min(np.einsum('nii->n', ref_cov[m])) / 3.0
    np.testing.assert_allclose(tr.attitude_cov_rad2[m], ref_cov[m], rtol=COV_RTOL,
                               atol=COV_RTOL * scale)
    assert f.updates == tr.counters['updates'] == ta.size
    assert tr.counters['rejected_updates'] == 0
    # and the reference is a working filter, not a copy of a broken one: it tracks the truth
    # at the ARW level of a propagation from a fix (0.02 deg/√s over <= 1.3 s, 3 axes)
    assert np.max(_angle(ref_q[m], q_true[m])) < 5 * 0.02 * np.sqrt(1.3) * np.sqrt(3) * DEG
    return tr, f


@pytest.mark.parametrize('latency_s, jitter_s, scale', [
    (0.0, 0.0, False),          # ADCS instants on gyro samples
    (0.225, 0.01, False),       # between samples: the rate interpolated, R grows with ω
    (0.1, 0.01, True),          # scale-factor states on a gyro with 1 % scale errors
])
def test_classic_mekf_matches_the_textbook_filter(latency_s, jitter_s, scale):
    t, q, w, ta, qa = _record(20.0, latency_s=latency_s, seed=3,
                              scale=(0.01, -0.008, 0.005) if scale else (0, 0, 0))
    cfg = _config(adcs_latency_s=latency_s, adcs_latency_jitter_s=jitter_s,
                  estimate_scale=scale)
    tr, f = _compare(t, q, w, ta, qa, cfg)
    if latency_s:
        # every update re-ran the samples between its validity time and its stamp
        assert tr.counters['replayed_samples'] >= (ta.size - 1) * int(latency_s * FS)


@pytest.mark.parametrize('latency_s', [0.0, 0.225])
def test_rate_model_matches_the_textbook_filter(latency_s):
    t, q, w, ta, qa = _record(20.0, latency_s=latency_s, seed=3)
    amp = 2.0 * DEG
    cfg = _config(rate_states=True, adcs_latency_s=latency_s, adcs_latency_jitter_s=0.01,
                  angular_accel_psd_rad2_s3=angular_accel_psd_for(
                      amp * 0.25 / np.sqrt(2), amp * 0.25 ** 2 / np.sqrt(2)))
    _, f = _compare(t, q, w, ta, qa, cfg)
    assert f.rate_rad_s.shape == (3,) and f.covariance.shape == (9, 9)


def test_harmonic_model_without_lines_is_the_textbook_rate_filter():
    """Until its identification window holds a significant line the harmonic model runs the
    rate-state model: on a 20 s record with a 40 s window it must equal the rate-state MEKF,
    which in turn matches the textbook filter. (The oscillators with lines on are checked
    against known lines and against the truth in test_mekf.py and test_identification.py.)"""
    from dataclasses import replace
    t, q, w, ta, qa = _record(20.0, latency_s=0.225, seed=4, amp_deg_s=0.05)
    cfg = _config(rate_states=True, rate_model='harmonic', harmonic_band_hz=(0.25, 0.7),
                  harmonic_window_s=40.0, harmonic_rate_sigma_rad_s=0.05 * DEG,
                  adcs_latency_s=0.225, adcs_latency_jitter_s=0.01)
    rate_cfg = replace(cfg, rate_model='random_walk')
    tr_rate, _ = _compare(t, q, w, ta, qa, rate_cfg)
    tr = mekf_batch(t, w, ta, qa, cfg)
    m = np.isfinite(tr_rate.q[:, 0])
    assert np.array_equal(np.isfinite(tr.q[:, 0]), m) and m.sum() > 0.7 * t.size
    assert np.max(_angle(tr.q[m], tr_rate.q[m])) < 1e-12
    _, f = _per_sample(t, w, ta, qa, cfg)
    assert f.covariance.shape == (18, 18) and not np.any(np.isfinite(f.frequencies_hz))


@pytest.mark.parametrize('kw', [{}, {'rate_states': True},
                                {'rate_states': True, 'rate_model': 'harmonic'}])
def test_every_model_counts_one_gap_per_long_step(kw):
    """A step longer than gap_s (lost samples) is counted once, in every rate model (the
    mutation check found the harmonic model's count untested)."""
    f = Mekf(_config(**kw))
    t = [i / FS for i in range(40)] + [0.3 + i / FS for i in range(10)]   # 0.105 s gap
    for i, ti in enumerate(t):
        f.propagate(ti, [0.0, 0.0, 0.0])
        if i == 0:
            f.update(ti, [0.0, 0.0, 0.0, 1.0])
    assert f.gaps == 1
