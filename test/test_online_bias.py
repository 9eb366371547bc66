"""Online bias estimation (Eq 3, Fig 3): per-sample estimator, batch form, gating, alignment."""
import numpy as np
import pytest

from lct_ff.core.online_bias import (
    ACCEPTED,
    DEG,
    REJECT_FIRST,
    REJECT_GAP,
    REJECT_RATE_CHANGE,
    REJECT_TIME,
    OnlineBiasConfig,
    OnlineBiasEstimator,
    adcs_interval_rates,
    estimate_bias_batch,
    gyro_interval_means,
)
from lct_ff.core.quaternion import quat_angle
from lct_ff.errors import LctFfError
from lct_ff.sim.truth import integrate_attitude

FS = 200.0


def record(duration_s=40.0, bias=(0.3, -0.2, 0.1), rate=None, seed=0, noise_deg_s=0.0):
    """Truth at 1 kHz, gyro at 200 Hz = true rate - bias (+ white noise), ADCS at 1 Hz."""
    rng = np.random.default_rng(seed)
    t_truth = np.arange(0.0, duration_s + 1e-9, 1e-3)
    if rate is None:
        def rate(t):
            # ~0.1 deg/s, bench-like; Eq 3 compares rotvec/dt with the mean rate, which differ
            # by the second-order coning term (~|θ||ω| ≈ 3e-8 rad/s here, 3e-6 at 1 deg/s)
            return np.column_stack([0.002 * np.sin(0.3 * t), 0.001 * np.cos(0.2 * t),
                                    0.0015 * np.ones_like(t)])
    w_truth = rate(t_truth)
    q_truth = integrate_attitude(t_truth, w_truth)
    t_g = np.arange(0.0, duration_s + 1e-9, 1.0 / FS)
    w_g = rate(t_g) - np.asarray(bias) * DEG + rng.normal(0, noise_deg_s * DEG, (t_g.size, 3))
    t_a = np.arange(0.0, duration_s + 1e-9, 1.0)
    q_a = q_truth[np.round(t_a * 1000).astype(int)]
    return t_g, w_g, t_a, q_a


def run_per_sample(t_g, w_g, t_a, q_a, cfg, adcs_first=True):
    """Interleave like a node: the ADCS message arrives just before the gyro samples of t_k."""
    est = OnlineBiasEstimator(cfg)
    out, ia = [], 0
    for tg, wg in zip(t_g, w_g):
        while ia < len(t_a) and t_a[ia] <= tg and adcs_first:
            r = est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
            if r is not None:
                out.append(r)
        r = est.add_gyro(tg, wg)
        if r is not None:
            out.append(r)
        while ia < len(t_a) and t_a[ia] <= tg and not adcs_first:
            r = est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
            if r is not None:
                out.append(r)
    return est, np.array(out)


def test_adcs_rate_is_body_rate_of_interval():
    # constant body rate: rotvec(q_k ⊗ q_{k-1}^-1)/dt is exact
    w = np.array([0.1, -0.05, 0.2])
    t = np.arange(0, 5.0 + 1e-9, 1e-3)
    q = integrate_attitude(t, np.tile(w, (t.size, 1)))
    rates = adcs_interval_rates(t[::1000], q[::1000])
    np.testing.assert_allclose(rates, np.tile(w, (5, 1)), atol=1e-12)


def test_gyro_interval_mean_is_exact_for_piecewise_linear():
    t = np.arange(0, 3.0 + 1e-9, 0.005)
    w = np.column_stack([t, t ** 0, -2 * t])
    means = gyro_interval_means(t, w, [0.0, 1.0, 2.5])
    np.testing.assert_allclose(means, [[0.5, 1.0, -1.0], [1.75, 1.0, -3.5]], atol=1e-12)
    # interval ends between samples are interpolated
    np.testing.assert_allclose(gyro_interval_means(t, w, [0.0012, 1.0012])[0, 0], 0.5012,
                               atol=1e-12)


@pytest.mark.parametrize('mode', ['online', 'online_limited'])
def test_recovers_constant_bias_noise_free(mode):
    t_g, w_g, t_a, q_a = record()
    cfg = OnlineBiasConfig(mode=mode, window_updates=5, rate_change_threshold_rad_s=1.0)
    est, _ = run_per_sample(t_g, w_g, t_a, q_a, cfg)
    # residual: truth grid 1 ms vs gyro 5 ms trapezoid on a smooth rate (~1e-8 rad/s)
    np.testing.assert_allclose(est.bias_rad_s, np.array([0.3, -0.2, 0.1]) * DEG, atol=1e-7)
    assert est.accepted == (40 if mode == 'online' else 39)
    assert est.rejected == (0 if mode == 'online' else 1)      # limited: the first interval


def test_static_mode_never_updates():
    t_g, w_g, t_a, q_a = record(duration_s=5.0)
    b0 = np.array([1e-3, 0.0, -1e-3])
    est, out = run_per_sample(t_g, w_g, t_a, q_a,
                              OnlineBiasConfig(mode='static', initial_bias_rad_s=b0))
    assert out.size == 0 and est.accepted == 0
    np.testing.assert_array_equal(est.bias_rad_s, b0)


def test_noise_averages_as_expected():
    # bias sample noise = white-noise mean over 1 s: sigma/sqrt(200); window of 20 -> /sqrt(20)
    errs = []
    for seed in range(8):
        t_g, w_g, t_a, q_a = record(duration_s=21.0, seed=seed, noise_deg_s=0.3)
        est, _ = run_per_sample(t_g, w_g, t_a, q_a,
                                OnlineBiasConfig(mode='online', window_updates=20))
        errs.append(est.bias_rad_s - np.array([0.3, -0.2, 0.1]) * DEG)
    expect = 0.3 * DEG / np.sqrt(200 * 20)
    ratio = np.sqrt(np.mean(np.square(errs))) / expect
    assert 0.6 < ratio < 1.4                       # 24 samples of the error: ±40 % covers it


def test_interval_alignment_matters():
    """A rate ramp: aligned Eq 3 gives the bias; pairing with the next interval would not."""
    def rate(t):
        return np.column_stack([0.05 * t, 0 * t, 0 * t]) * DEG       # 0.05 deg/s² ramp
    t_g, w_g, t_a, q_a = record(duration_s=10.0, bias=(0.0, 0.0, 0.0), rate=rate)
    for adcs_first in (True, False):
        est, out = run_per_sample(t_g, w_g, t_a, q_a,
                                  OnlineBiasConfig(mode='online', window_updates=1), adcs_first)
        assert len(out) == 10
        # aligned: zero bias to 1e-8 rad/s; a one-interval slip would read 0.05 deg/s
        assert np.max(np.abs(out)) < 1e-7


def test_gate_rejects_rate_changes_above_threshold():
    def rate(t):
        return np.column_stack([np.where(t < 10.0, 0.0, 0.5 * DEG), 0 * t, 0 * t])
    t_g, w_g, t_a, q_a = record(duration_s=20.0, bias=(0.1, 0.0, 0.0), rate=rate)
    cfg = OnlineBiasConfig(mode='online_limited', window_updates=3,
                           rate_change_threshold_rad_s=0.1 * DEG)
    est = OnlineBiasEstimator(cfg)
    reasons = []
    ig = 0
    for k in range(len(t_a)):
        while ig < len(t_g) and t_g[ig] <= t_a[k]:
            est.add_gyro(t_g[ig], w_g[ig])
            ig += 1
        est.on_adcs(t_a[k], q_a[k])
        reasons.append(est.last_reason)
    assert reasons[1] == REJECT_FIRST
    # the step at t = 10 s changes the interval rate by 0.5 deg/s: interval [9, 10] is still 0,
    # [10, 11] jumps: rejected; [11, 12] is steady again: accepted
    assert reasons[11] == REJECT_RATE_CHANGE
    assert reasons[12] == ACCEPTED
    assert est.rejected == 2 and est.accepted == 18


def test_pending_update_completes_when_gyro_catches_up():
    t_g, w_g, t_a, q_a = record(duration_s=3.0)
    est = OnlineBiasEstimator(OnlineBiasConfig(mode='online', window_updates=1))
    assert est.on_adcs(t_a[0], q_a[0]) is None
    assert est.on_adcs(t_a[1], q_a[1]) is None          # no gyro yet: pending
    results = [est.add_gyro(t, w) for t, w in zip(t_g[t_g <= 1.0], w_g[t_g <= 1.0])]
    assert all(r is None for r in results[:-1]) and results[-1] is not None
    np.testing.assert_allclose(results[-1], np.array([0.3, -0.2, 0.1]) * DEG, atol=1e-7)


def test_gap_and_time_rejections_and_bad_samples_ignored():
    t_g, w_g, t_a, q_a = record(duration_s=4.0)
    keep = ~((t_g > 1.3) & (t_g < 1.5))                  # 0.2 s gyro dropout in [1, 2]
    est = OnlineBiasEstimator(OnlineBiasConfig(mode='online', window_updates=1))
    ia = 0
    for t, w in zip(t_g[keep], w_g[keep]):
        while ia < len(t_a) and t_a[ia] <= t:
            est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
        est.add_gyro(t, w)
        est.add_gyro(t, [np.nan, 0, 0])                 # ignored
        est.add_gyro(t - 1.0, w)                        # out of order: ignored
    assert est.rejected == 1 and est.accepted == 3
    assert est.ignored == 2 * int(keep.sum())
    assert est.add_gyro('x', w_g[0]) is None and est.add_gyro(99.0, [1.0, 2.0]) is None
    assert est.ignored == 2 * int(keep.sum()) + 2
    assert est.on_adcs(t_a[-1], q_a[-1]) is None and est.last_reason == REJECT_TIME
    with pytest.raises(LctFfError, match='unit quaternion'):
        est.on_adcs(10.0, [0, 0, 0, 2.0])


@pytest.mark.parametrize('mode', ['online', 'online_limited', 'static'])
def test_batch_agrees_with_per_sample(mode):
    def rate(t):
        return np.column_stack([0.2 * np.sin(0.7 * t), 0.1 * np.cos(0.4 * t), 0.05 * t / 30])
    t_g, w_g, t_a, q_a = record(duration_s=30.0, rate=rate, noise_deg_s=0.2, seed=4)
    keep = ~((t_g > 5.3) & (t_g < 5.5))
    t_g, w_g = t_g[keep], w_g[keep]
    cfg = OnlineBiasConfig(mode=mode, window_updates=4, rate_change_threshold_rad_s=0.05)
    est, out = run_per_sample(t_g, w_g, t_a, q_a, cfg)
    track = estimate_bias_batch(t_g, w_g, t_a, q_a, cfg)
    assert int(track.accepted.sum()) == est.accepted
    np.testing.assert_allclose(track.bias_rad_s[track.accepted], out.reshape(-1, 3), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(track.bias_at(t_a[-1] + 0.1), est.bias_rad_s, atol=1e-15)
    assert REJECT_GAP in track.reason
    if mode == 'online_limited':
        assert REJECT_RATE_CHANGE in track.reason and REJECT_FIRST == track.reason[0]


def test_bias_at_uses_update_after_its_time():
    t_g, w_g, t_a, q_a = record(duration_s=3.0)
    track = estimate_bias_batch(t_g, w_g, t_a, q_a, OnlineBiasConfig(mode='online'))
    b = track.bias_at([0.5, 0.999, 1.0, 1.005, 2.0, 2.5])
    np.testing.assert_array_equal(b[0], np.zeros(3))
    np.testing.assert_array_equal(b[1], np.zeros(3))
    np.testing.assert_array_equal(b[2], np.zeros(3))     # the sample at t_k completes it
    np.testing.assert_array_equal(b[3], track.bias_rad_s[0])
    np.testing.assert_array_equal(b[4], track.bias_rad_s[0])
    np.testing.assert_array_equal(b[5], track.bias_rad_s[1])


@pytest.mark.parametrize('adcs_first', [True, False])
def test_corrected_rates_do_not_depend_on_arrival_order(adcs_first):
    """As the calibrator node does: correct with the bias known before the sample, then add
    it (the other order gives the update's bias to the sample at t_k only when the update came
    first). Whether the update at t_k arrived before the gyro sample of t_k (and waited for it)
    or after, every corrected rate equals the batch's ``w + bias_at(t)`` exactly."""
    t_g, w_g, t_a, q_a = record(duration_s=12.0, noise_deg_s=0.2, seed=2)
    cfg = OnlineBiasConfig(mode='online', window_updates=3)
    est, ia, got = OnlineBiasEstimator(cfg), 0, []
    for tg, wg in zip(t_g, w_g):
        while adcs_first and ia < len(t_a) and t_a[ia] <= tg:
            est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
        got.append(est.correct(wg))
        est.add_gyro(tg, wg)
        while not adcs_first and ia < len(t_a) and t_a[ia] <= tg:
            est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
    track = estimate_bias_batch(t_g, w_g, t_a, q_a, cfg)
    assert track.accepted.sum() >= 8
    # 1e-15: the two forms sum the same numbers in another order (a bias one interval off
    # would differ by the bias change, ~1e-4 rad/s here)
    np.testing.assert_allclose(np.array(got), w_g + track.bias_at(t_g), rtol=0, atol=1e-15)
    assert quat_angle(q_a[0], q_a[0]) == 0.0


@pytest.mark.parametrize('kwargs, match', [
    ({'mode': 'kalman'}, 'mode'), ({'window_updates': 0}, 'window_updates'),
    ({'window_updates': 2.5}, 'window_updates'), ({'window_updates': True}, 'window_updates'),
    ({'rate_change_threshold_rad_s': -1.0}, 'threshold'),
    ({'rate_change_threshold_rad_s': float('nan')}, 'threshold'),
    ({'max_gap_s': 0.0}, 'max_gap_s'), ({'initial_bias_rad_s': [0, 0]}, 'initial_bias'),
    ({'max_pending_updates': 0}, 'max_pending'),
])
def test_config_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        OnlineBiasConfig(**kwargs)


def test_buffer_is_bounded_without_adcs():
    est = OnlineBiasEstimator(OnlineBiasConfig(mode='online', max_interval_s=2.0))
    for i in range(20000):                              # 100 s of gyro, no ADCS at all
        est.add_gyro(i * 0.005, np.zeros(3))
    # 2 max_interval_s of samples at 200 Hz, plus the one kept before the cutoff
    assert len(est._t) <= 2.0 * 2.0 * 200 + 2


# with room for 2 pending intervals and a 3 s lag every interval is pushed out before its
# samples arrive, except the last two of the record: 18 rejected, 2 accepted
@pytest.mark.parametrize('lead_s, pending, rejected', [(3.0, 8, 0), (3.0, 2, 18)])
def test_lagging_gyro_stream_is_waited_for(lead_s, pending, rejected):
    """A driver that delivers gyro samples 3 s late: ADCS intervals queue until covered."""
    t_g, w_g, t_a, q_a = record(duration_s=20.0, noise_deg_s=0.1, seed=2)
    cfg = OnlineBiasConfig(mode='online', window_updates=3, max_pending_updates=pending)
    est = OnlineBiasEstimator(cfg)
    ia = 0
    for tg, wg in zip(t_g, w_g):
        while ia < len(t_a) and t_a[ia] <= tg + lead_s:
            est.on_adcs(t_a[ia], q_a[ia])
            ia += 1
        est.add_gyro(tg, wg)
    assert est.rejected == rejected
    if rejected == 0:
        track = estimate_bias_batch(t_g, w_g, t_a, q_a, cfg)
        assert est.accepted == 20
        np.testing.assert_allclose(est.bias_rad_s, track.bias_rad_s[-1], rtol=0, atol=1e-15)
    else:
        assert est.accepted == 2 and est.last_reason == ACCEPTED



def test_short_adcs_interval_with_one_gyro_sample_in_buffer():
    """Two polled ADCS readings 3 ms apart and a single gyro sample after them (seen on the
    emulated HIL bench, where the index of a one-sample interpolant crashed the calibrator):
    the one sample is a flat interpolant, so the bias sample is exactly rate - omega."""
    from lct_ff.core.quaternion import IDENTITY, quat_from_rotvec
    rate = np.array([0.01, -0.02, 0.005])
    omega = np.array([0.011, -0.018, 0.004])
    est = OnlineBiasEstimator(OnlineBiasConfig(mode='online', window_updates=1))
    assert est.on_adcs(10.000, IDENTITY) is None
    assert est.on_adcs(10.003, quat_from_rotvec(rate * 0.003)) is None   # waits for the gyro
    bias = est.add_gyro(10.004, omega)              # within max_gap_s of both ends
    # Eq 3 with a constant (held) gyro rate over the interval; 1e-12: rotvec/dt round-off
    np.testing.assert_allclose(bias, rate - omega, atol=1e-12)


def test_new_time_base_keeps_the_window():
    """After a clock step the estimator goes on on a new time line (its times restart at
    -4 s: a new origin) with its window of accepted samples: the bias after each later
    update is the mean of the last ``window_updates`` samples, those before the step
    included. The interval waiting at the step ([19, 20]: its update came, its gyro samples
    not yet) is dropped, and the first update on the new line (21 s) starts an interval
    without completing one."""
    cfg = OnlineBiasConfig(mode='online', window_updates=10)
    t_g, w_g, t_a, q_a = record(duration_s=40.0, seed=5, noise_deg_s=0.3)
    est = OnlineBiasEstimator(cfg)
    samples, ia = [], 0
    shift = 0.0
    for tg, wg in zip(t_g, w_g):
        if ia < len(t_a) and t_a[ia] <= tg:
            est.on_adcs(t_a[ia] + shift, q_a[ia])
            if t_a[ia] == 20.0:
                est.new_time_base()
                assert est.bias_rad_s.tolist() == np.mean(samples[-10:], axis=0).tolist()
                n_at_step, shift = len(samples), -24.0
            ia += 1
        b = est.add_gyro(tg + shift, wg)
        if b is not None:
            samples.append(est.last_sample_rad_s.copy())
            np.testing.assert_allclose(b, np.mean(samples[-10:], axis=0), rtol=0, atol=1e-18)
    # [0, 1] .. [18, 19] before the step, [21, 22] .. [39, 40] after it
    assert n_at_step == 19 and len(samples) == 19 + 19
    assert est.rejected == 0
