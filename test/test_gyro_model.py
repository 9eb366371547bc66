"""IAM-20380 model: dynamics vs the analytic transfer function, noise ARW, Eq 1, 16-bit output."""
import math

import numpy as np
import pytest

from lct_ff.errors import LctFfError
from lct_ff.sim import gyro_model
from lct_ff.sim.gyro_model import (
    DEG,
    GyroModelConfig,
    GyroSensor,
    counts_from_rate,
    gain_matrix,
    rate_from_counts,
    simulate_gyro,
)

QUIET = dict(noise_psd_dps2_per_hz=0.0, quantise=False, saturate=False)


@pytest.mark.parametrize('f_hz', [2.0, 20.0, 60.0, 90.0])
def test_frequency_response_matches_analytic_transfer_function(f_hz):
    cfg = GyroModelConfig(**QUIET)
    t = np.arange(40000) * 1e-4
    amp = 0.01
    w = amp * np.sin(2 * np.pi * f_hz * t)[:, None] * np.ones(3)
    ts, wm = simulate_gyro(t, w, cfg)
    keep = ts > 0.05                                   # after the start transient (~ms)
    basis = np.stack([np.sin(2 * np.pi * f_hz * ts[keep]),
                      np.cos(2 * np.pi * f_hz * ts[keep])], axis=1)
    coef = np.linalg.lstsq(basis, wm[keep, 0] / amp, rcond=None)[0]
    h_sim = coef[0] + 1j * coef[1]
    h = cfg.frequency_response(f_hz)
    # first-order hold at 1e-4 s: relative gain error ~(2πf h)²/30 < 1e-3 up to 90 Hz
    assert abs(abs(h_sim) / abs(h) - 1.0) < 1e-3
    assert abs(np.angle(h_sim / h)) < 1e-6
    # the analytic model itself: -3 dB well above the 100 Hz Nyquist of the 200 Hz output
    assert abs(cfg.frequency_response(0.0) - 1.0) < 1e-15


def test_transfer_function_has_the_datasheet_poles():
    cfg = GyroModelConfig()
    poles = np.sort_complex(np.roots(cfg.transfer_function()[1]))
    wn, wc = 2 * np.pi * 1000.0, 2 * np.pi * 177.0
    assert np.isclose(min(abs(poles.real)), wc, rtol=1e-12)
    second = poles[np.abs(poles.imag) > 0]
    np.testing.assert_allclose(np.abs(second), wn, rtol=1e-12)
    np.testing.assert_allclose(-second.real / np.abs(second), 0.707, rtol=1e-12)


def test_noise_angle_random_walk_is_0p02_deg_per_root_s():
    # 4000 s of zero rate; the fine grid can be the 5 ms sample grid (the noise path is an
    # exact ZOH discretisation whatever the fine grid).
    # The angle over 1 s windows has σ = √PSD·√1 s = 0.02 deg; with 3 × 4000 windows the
    # sample σ has relative standard error 1/√(2·12000) = 0.65 %, so ±3 % is > 4.5 σ.
    cfg = GyroModelConfig(quantise=False)
    t = np.arange(800_000) * 5e-3
    ts, wm = simulate_gyro(t, np.zeros((t.size, 3)), cfg, np.random.default_rng(11))
    angle = np.cumsum(wm, axis=0) / cfg.sample_rate_hz
    inc = angle[200::200] - angle[:-200:200]
    arw = np.degrees(inc.std())
    assert abs(arw / 0.02 - 1.0) < 0.03, arw
    # per-sample σ is that of the held noise √(PSD/Ts) seen through H(s) at 5 ms ZOH
    assert np.isclose(cfg.noise_sigma_rad_s, math.sqrt(0.02 ** 2 / 0.005) * DEG)
    np.testing.assert_allclose(wm.mean(axis=0), 0.0, atol=5 * cfg.noise_sigma_rad_s / 1000)


def test_chunked_stream_equals_batch_exactly_for_the_same_seed():
    cfg = GyroModelConfig(offset_rad_s=(1e-3, -2e-3, 3e-3),
                          offset_temp_coeff_rad_s_per_k=(1e-5, 0.0, -1e-5))
    rng = np.random.default_rng(3)
    t = np.arange(60000) * 1e-4
    w = 0.05 * rng.standard_normal((t.size, 3))
    temp = 25.0 + 10.0 * np.sin(t)
    ts, wm = simulate_gyro(t, w, cfg, np.random.default_rng(5), temperature_c=temp)
    sensor = GyroSensor(cfg, np.random.default_rng(5))
    cuts = [0, 2, 1234, 1300, 1301, 30001, 60000]
    parts = [sensor.step(t[a:b], w[a:b], temp[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), ts)
    np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), wm)
    assert ts.size == 1200 and np.allclose(np.diff(ts), 0.005)


def test_eq1_gain_and_offset_reach_the_output_at_dc():
    a = gain_matrix(scale=(0.01, -0.02, 0.005), non_orthogonality_rad=(1e-3, -2e-3, 5e-4),
                    mounting_rotvec_rad=(0.01, 0.02, -0.03))
    o = np.array([0.002, -0.001, 0.0005])
    cfg = GyroModelConfig(gain_matrix=a, offset_rad_s=o, **QUIET)
    omega = np.array([0.1, -0.2, 0.3])
    t = np.arange(2000) * 1e-4
    _, wm = simulate_gyro(t, np.tile(omega, (t.size, 1)), cfg)
    # steady state from the first sample, DC gain 1: Eq 1 without noise, to rounding
    np.testing.assert_allclose(wm, np.tile(a @ omega + o, (wm.shape[0], 1)), atol=1e-15)


def test_gain_matrix_is_product_of_the_three_error_matrices():
    a = gain_matrix(scale=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(a, np.diag([1.1, 1.2, 1.3]), atol=1e-15)
    a = gain_matrix(non_orthogonality_rad=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(a, [[1, 0, 0], [0.1, 1, 0], [0.2, 0.3, 1]], atol=1e-15)
    a = gain_matrix(mounting_rotvec_rad=(0.0, 0.0, np.pi / 2))
    # sensor frame turned +90° about z: the body x axis reads as sensor -y
    np.testing.assert_allclose(a @ [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], atol=1e-15)


def test_temperature_dependent_offset():
    cfg = GyroModelConfig(offset_rad_s=(1e-3, 0.0, 0.0),
                          offset_temp_coeff_rad_s_per_k=(2e-5, -1e-5, 0.0),
                          reference_temperature_c=20.0, **QUIET)
    t = np.arange(1000) * 1e-4
    _, wm = simulate_gyro(t, np.zeros((t.size, 3)), cfg, temperature_c=45.0)
    np.testing.assert_allclose(wm[-1], [1e-3 + 25 * 2e-5, -25 * 1e-5, 0.0], atol=1e-16)


@pytest.mark.parametrize('fs_dps,lsb', [(250, 131.0), (500, 65.5), (1000, 32.8), (2000, 16.4)])
def test_quantisation_step_and_saturation(fs_dps, lsb):
    cfg = GyroModelConfig(noise_psd_dps2_per_hz=0.0, dynamics=False, full_scale_dps=fs_dps)
    t = np.arange(200) * 1e-3
    rate_dps = np.linspace(-1.0, 1.0, t.size)
    _, wm = simulate_gyro(t, np.tile(rate_dps[:, None] * DEG, (1, 3)), cfg)
    counts = wm / DEG * lsb
    np.testing.assert_allclose(counts, np.rint(counts), atol=1e-9)     # on the LSB grid
    expected = np.rint(rate_dps[::5] * lsb) / lsb                       # samples every 5 ms
    np.testing.assert_allclose(wm[:, 0] / DEG, expected, atol=1e-12)
    # far beyond full scale: clipped to the int16 range
    _, sat = simulate_gyro(t, np.tile([3.0 * fs_dps * DEG, -3.0 * fs_dps * DEG, 0.0],
                                      (t.size, 1)), cfg)
    np.testing.assert_allclose(sat[0, :2] / DEG, [32767 / lsb, -32768 / lsb], rtol=1e-12)


def test_counts_round_trip():
    counts = np.array([-32768, -1, 0, 1, 131, 32767], dtype=np.int16)
    np.testing.assert_array_equal(counts_from_rate(rate_from_counts(counts)), counts)
    assert counts_from_rate(1.0 * DEG) == 131 and counts_from_rate(1e3, 2000) == 32767
    assert counts_from_rate(1.0 * DEG, 1000) == 33                      # 32.8 LSB/dps


@pytest.mark.parametrize('kwargs,match', [
    ({'natural_frequency_hz': 0.0}, 'natural_frequency_hz'),
    ({'lowpass_hz': -1.0}, 'lowpass_hz'),
    ({'noise_psd_dps2_per_hz': -1e-4}, 'noise_psd_dps2_per_hz'),
    ({'noise_ts_s': 0.0033}, 'noise_ts_s'),
    ({'full_scale_dps': 300}, 'full_scale_dps'),
    ({'gain_matrix': np.zeros((3, 3))}, 'gain_matrix'),
    ({'offset_rad_s': (1.0, 2.0)}, 'offset_rad_s'),
])
def test_bad_config_values_are_named(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        GyroModelConfig(**kwargs)


def test_bad_streams_are_refused():
    cfg = GyroModelConfig()
    sensor = GyroSensor(cfg, np.random.default_rng(0))
    t = np.arange(100) * 1e-4
    sensor.step(t, np.zeros((100, 3)))
    with pytest.raises(LctFfError, match='grid continues'):
        sensor.step(t + 1.0, np.zeros((100, 3)))
    with pytest.raises(LctFfError, match='shape'):
        sensor.step(t + 0.01, np.zeros((100, 2)))
    with pytest.raises(LctFfError, match='fine grid'):
        simulate_gyro(np.arange(100) * 3e-4, np.zeros((100, 3)), cfg, np.random.default_rng(0))
    with pytest.raises(LctFfError, match='rng'):
        simulate_gyro(t, np.zeros((100, 3)), cfg)


def test_component_first_stream_equals_time_first():
    cfg = GyroModelConfig(gain_matrix=gain_matrix(scale=(0.01, 0.0, -0.01)))
    t = np.arange(5000) * 1e-4
    w = 0.1 * np.random.default_rng(8).standard_normal((t.size, 3))
    a = GyroSensor(cfg, np.random.default_rng(1)).step(t, w)
    b = GyroSensor(cfg, np.random.default_rng(1)).step_components(t, w.T.copy())
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


# ------------------------------------------------------------------ start-up without scipy.signal
def test_stored_discretisations_equal_scipy_bit_for_bit():
    """The stored H(s) discretisations are exactly what scipy.signal computes today."""
    from scipy import signal
    num, den = GyroModelConfig().transfer_function()
    assert len(gyro_model._STORED_FILTERS) == 3
    for (num_hex, den_hex, dt_hex, method), (b_hex, a_hex, zi_hex) in \
            gyro_model._STORED_FILTERS.items():
        assert (num_hex, den_hex) == (gyro_model._hex(num), gyro_model._hex(den))
        b, a, _ = signal.cont2discrete((num, den), float.fromhex(dt_hex), method=method)
        b = np.ravel(b)
        assert gyro_model._hex(b / a[0]) == b_hex and gyro_model._hex(a / a[0]) == a_hex
        if zi_hex is not None:
            assert gyro_model._hex(signal.lfilter_zi(b / a[0], a / a[0])) == zi_hex
    # a model that is not stored is computed (and differs)
    other = GyroModelConfig(lowpass_hz=100.0).discrete_filter(1e-4, 'foh')
    b, a, _ = signal.cont2discrete(GyroModelConfig(lowpass_hz=100.0).transfer_function(), 1e-4,
                                   method='foh')
    assert np.array_equal(other[0], np.ravel(b) / a[0])
    assert not np.array_equal(other[0], GyroModelConfig().discrete_filter(1e-4, 'foh')[0])


def test_lfilter_core_equals_scipy_lfilter_bit_for_bit():
    from scipy import signal
    assert gyro_model._linear_filter_core() is not None       # the pinned scipy provides it
    rng = np.random.default_rng(3)
    b, a = GyroModelConfig().discrete_filter(1e-4, 'foh')
    for axis, shape in ((-1, (3, 5000)), (0, (5000, 3))):
        x = rng.normal(size=shape)
        zi = rng.normal(size=(3, 3)) if axis == -1 else rng.normal(size=(3, 3)).T
        y1, z1 = gyro_model._lfilter(b, a, x, axis, zi)
        y2, z2 = signal.lfilter(b, a, x, axis=axis, zi=zi)
        assert np.array_equal(y1, y2) and np.array_equal(z1, z2)


def test_public_lfilter_is_used_when_the_core_is_unavailable(monkeypatch):
    from scipy import signal
    monkeypatch.setattr(gyro_model, '_linear_filter_core', lambda: None)
    b, a = GyroModelConfig().discrete_filter(0.005, 'zoh')
    x = np.random.default_rng(4).normal(size=(400, 3))
    y, z = gyro_model._lfilter(b, a, x, 0, np.zeros((3, 3)))
    y2, z2 = signal.lfilter(b, a, x, axis=0, zi=np.zeros((3, 3)))
    assert np.array_equal(y, y2) and np.array_equal(z, z2)


def test_a_step_rounded_by_far_grid_times_gets_the_stored_discretisation():
    """A grid 10 minutes from t = 0 measures its 1e-4 s step with ~1e-11 relative rounding
    (what a restarted driver's sensor sees): within STORED_STEP_RTOL it is the stored step,
    so the default model keeps its stored filters; further off it is computed."""
    from scipy import signal
    t = (6_000_000 + np.arange(3)) * 1e-4
    dt = float(t[1] - t[0])
    assert dt != 1e-4 and abs(dt - 1e-4) < gyro_model.STORED_STEP_RTOL * 1e-4
    cfg = GyroModelConfig()
    for a, b in zip(cfg.discrete_filter(dt, 'foh'), cfg.discrete_filter(1e-4, 'foh')):
        assert np.array_equal(a, b)
    # the exact discretisation at the rounded step differs from the stored one by no more
    # than the step itself does (1e-11 relative here)
    b_exact, a_exact, _ = signal.cont2discrete(cfg.transfer_function(), dt, method='foh')
    b_stored, _ = cfg.discrete_filter(dt, 'foh')
    np.testing.assert_allclose(b_stored, np.ravel(b_exact) / a_exact[0], rtol=1e-8)
    off = 1e-4 * (1 + 1e-6)
    assert gyro_model._stored_step(off) == off
    assert not np.array_equal(cfg.discrete_filter(off, 'foh')[0],
                              cfg.discrete_filter(1e-4, 'foh')[0])


def test_sensor_started_far_from_t0_does_not_import_scipy_signal():
    """The restarted driver's case, in a fresh interpreter: no scipy.signal (1-2.6 s)."""
    import subprocess
    import sys
    code = ('import sys, numpy as np\n'
            'from lct_ff.sim.gyro_model import GyroModelConfig, GyroSensor\n'
            's = GyroSensor(GyroModelConfig(), np.random.default_rng(1))\n'
            't = (6_000_000 + np.arange(2001)) * 1e-4\n'
            'ts, w = s.step(t, np.full((t.size, 3), 0.01))\n'
            'assert ts.size == 41 and np.all(np.isfinite(w)), (ts.size, w)\n'
            'print("scipy.signal" in sys.modules)\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'False'
