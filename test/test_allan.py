"""Allan deviation and the IEEE 952 noise fit (lct_ff.core.allan) on simulated static records."""
import numpy as np
import pytest

from lct_ff.core.allan import MIN_SAMPLES, allan_deviation, fit_noise_terms
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import GyroModelConfig, simulate_gyro

DEG = np.pi / 180.0
ARW_DEG = 0.02            # the paper's IAM-20380 noise, deg/sqrt(s)
BI_DEG_S = 0.01           # bias instability B (IEEE), deg/s


@pytest.fixture(scope='module')
def static_record():
    # 4 h through the full gyro model (dynamics, quantisation) at 50 Hz: the flicker floor
    # needs hours of data to be known to a few percent; 50 Hz keeps the test at ~0.7 M samples
    # (the ARW and the floor do not depend on the rate)
    fs = 50.0
    cfg = GyroModelConfig(sample_rate_hz=fs, noise_ts_s=1 / fs, bias_instability_dps=BI_DEG_S)
    n = int(4 * 3600 * fs) + 1
    t = np.arange(n) / fs
    return simulate_gyro(t, np.zeros((n, 3)), cfg, np.random.default_rng(0))


def test_recovers_arw_and_bias_instability_within_10_percent(static_record):
    t, w = static_record
    r = allan_deviation(t, w, nominal_rate_hz=50.0)
    assert r.warnings == []
    np.testing.assert_allclose(np.array(r.arw_rad_per_sqrt_s) / DEG, ARW_DEG, rtol=0.10)
    np.testing.assert_allclose(np.array(r.bias_instability_rad_s) / DEG, BI_DEG_S, rtol=0.10)
    # the fitted curve's floor, where the ARW line has fallen below it, is 0.664 B
    floor = [float(r.model_adev(1000.0, a)) for a in range(3)]
    np.testing.assert_allclose(np.array(floor) / DEG, 0.664 * BI_DEG_S, rtol=0.12)
    d = r.to_json_dict()
    for key in ('arw_rad_per_sqrt_s', 'bias_instability_rad_s', 'rrw_rad_per_s_sqrt_s'):
        assert len(d[key]) == 3
    import yaml
    block = yaml.safe_load(r.yaml_block())
    GyroModelConfig(**block['gyro_model'])                       # loadable by the model
    # the gate: the 1 s Allan deviation, sqrt(N^2 + (0.664 B)^2) = 0.0211 deg/s here
    gate = block['gyro_calibrator']['ros__parameters']['rate_change_threshold_rad_s']
    assert gate / DEG == pytest.approx(np.hypot(ARW_DEG, 0.664 * BI_DEG_S), rel=0.1)


def test_fit_recovers_every_term_of_an_exact_curve():
    tau = np.logspace(-2, 4, 40)
    q, n, b, k = 1e-5, 3e-4, 5e-5, 2e-6
    s = np.sqrt(3 * q * q / tau ** 2 + n * n / tau + (2 * np.log(2) / np.pi) * b * b
                + k * k * tau / 3)
    np.testing.assert_allclose(fit_noise_terms(tau, s), (q, n, b, k), rtol=1e-6)


def test_rate_random_walk_is_recovered():
    fs = 20.0
    cfg = GyroModelConfig(sample_rate_hz=fs, noise_ts_s=1 / fs, dynamics=False, quantise=False,
                          rate_random_walk_dps_per_sqrt_s=2e-3)
    n = int(2 * 3600 * fs) + 1
    t, w = simulate_gyro(np.arange(n) / fs, np.zeros((n, 3)), cfg, np.random.default_rng(1))
    r = allan_deviation(t, w)
    np.testing.assert_allclose(np.array(r.rrw_rad_per_s_sqrt_s) / DEG, 2e-3, rtol=0.25)
    np.testing.assert_allclose(np.array(r.arw_rad_per_sqrt_s) / DEG, ARW_DEG, rtol=0.10)


def _white(n, fs=200.0, seed=2):
    t = np.arange(n) / fs
    return t, np.random.default_rng(seed).normal(0, 1e-3, (n, 3))


def test_too_few_samples_is_an_error():
    t, w = _white(MIN_SAMPLES - 1)
    with pytest.raises(LctFfError, match=f'at least {MIN_SAMPLES} samples, got 99'):
        allan_deviation(t, w)


def test_non_monotonic_stamps_are_an_error_naming_the_sample():
    t, w = _white(1000)
    t[500] = t[498]
    with pytest.raises(LctFfError, match='sample 500'):
        allan_deviation(t, w)


def test_gaps_are_a_stated_warning():
    t, w = _white(20000)
    t[10000:] += 0.5                                # a 0.5 s hole
    r = allan_deviation(t, w)
    assert len(r.warnings) == 1 and '1 gap(s)' in r.warnings[0] and '0.505' in r.warnings[0]


def test_wrong_rate_is_a_warning_and_nan_an_error():
    t, w = _white(5000)
    r = allan_deviation(t, w, nominal_rate_hz=100.0)
    assert any('nominal 100 Hz' in m for m in r.warnings)
    w[7] = np.nan
    with pytest.raises(LctFfError, match='sample 7'):
        allan_deviation(t, w)
