"""Static calibration (Eq 1-2): apply, validation, YAML, least-squares fit, excitation check."""
import numpy as np
import pytest

from lct_ff.core.calibration import (
    DEG,
    EQ23_B_DEG_S,
    EQ23_C,
    ExcitationConfig,
    StaticCalibration,
    calibration_error,
    check_excitation,
    fit_static_calibration,
    handedness_split,
    paper_eq23,
    rate_levels,
)
from lct_ff.errors import LctFfError
from lct_ff.sim.turntable import TurntableProfile

FS_HZ = 200.0
#: white noise per 200 Hz sample for the paper's 0.02 dps/sqrt(Hz) (variance PSD/Ts, notes)
SIGMA_RAD_S = 0.02 / np.sqrt(1.0 / FS_HZ) * DEG


def turntable_record(profile=None, fs_hz=FS_HZ):
    profile = profile or TurntableProfile()
    t = np.arange(0.0, profile.duration_s, 1.0 / fs_hz)
    return t, profile.omega_body_rad_s(t)


def simulate_raw(calib, omega_ref, rng, sigma=SIGMA_RAD_S):
    """Eq 1 with the truth's A = C^-1, o = -b and white noise."""
    return calib.invert(omega_ref) + rng.normal(0.0, sigma, omega_ref.shape)


def random_calibration(rng):
    c = np.eye(3) + rng.normal(0, 0.02, (3, 3))
    return StaticCalibration(c, rng.normal(0, 1.0, 3) * DEG)


# ------------------------------------------------------------------------------ apply / Eq 2
def test_apply_matches_eq2_per_sample_and_batch():
    rng = np.random.default_rng(0)
    cal = random_calibration(rng)
    w = rng.normal(0, 0.1, (50, 3))
    batch = cal.apply(w)
    per_sample = np.array([cal.C @ (wi + cal.b_rad_s) for wi in w])
    np.testing.assert_allclose(batch, per_sample, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cal.apply(w[3]), per_sample[3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(cal.apply(cal.invert(w)), w, rtol=0, atol=1e-15)


def test_from_error_model_inverts_eq1():
    rng = np.random.default_rng(1)
    a = np.eye(3) + rng.normal(0, 0.03, (3, 3))
    o = rng.normal(0, 0.01, 3)
    cal = StaticCalibration.from_error_model(a, o)
    w = rng.normal(0, 0.2, (10, 3))
    np.testing.assert_allclose(cal.apply(w @ a.T + o), w, atol=1e-14)


def test_paper_eq23_values_and_reflection():
    cal = paper_eq23()
    np.testing.assert_array_equal(cal.C, EQ23_C)
    # the paper prints b in deg/s; internally rad/s
    np.testing.assert_allclose(cal.b_rad_s, EQ23_B_DEG_S * np.pi / 180, rtol=1e-15)
    assert cal.det == pytest.approx(-1.01287, abs=1e-5)     # reproduction-notes Eq 23: -1.013
    assert cal.is_reflection
    axis, s = handedness_split(cal.C)
    assert axis == 2                                  # C33 ≈ -1: z is the flipped axis
    assert np.linalg.det(s @ cal.C) > 0
    assert handedness_split(np.eye(3))[0] is None


@pytest.mark.parametrize('c, b, match', [
    (np.eye(2), np.zeros(3), '3x3'),
    (np.eye(3), np.zeros(2), r'shape \(3,\)'),
    (np.full((3, 3), np.nan), np.zeros(3), 'finite'),
    (np.eye(3), [0.0, np.inf, 0.0], 'finite'),
    (np.zeros((3, 3)), np.zeros(3), 'singular'),
    (np.diag([1.0, 1.0, 1e-13]), np.zeros(3), 'singular'),
    (np.diag([1.0, 1.0, 0.05]), np.zeros(3), 'badly conditioned'),
])
def test_invalid_calibration_refused(c, b, match):
    with pytest.raises(LctFfError, match=match):
        StaticCalibration(c, b)


def test_calibration_is_immutable():
    cal = StaticCalibration.identity()
    with pytest.raises(ValueError):
        cal.C[0, 0] = 2.0


# ------------------------------------------------------------------------------ YAML
def test_yaml_round_trip_exact_and_ros_layout(tmp_path):
    import yaml
    cal = paper_eq23()
    path = cal.to_yaml(tmp_path / 'calib.yaml', comments=['fit residual 0.2 deg/s'])
    text = path.read_text()
    assert text.startswith('# fit residual')
    doc = yaml.safe_load(text)
    params = doc['gyro_calibrator']['ros__parameters']
    assert len(params['static_c']) == 9 and len(params['static_b_rad_s']) == 3
    # a ROS parameter file needs doubles, i.e. every number with a decimal point
    assert all(isinstance(v, float) for v in params['static_c'] + params['static_b_rad_s'])
    back = StaticCalibration.from_yaml(path)
    np.testing.assert_array_equal(back.C, cal.C)
    np.testing.assert_array_equal(back.b_rad_s, cal.b_rad_s)
    ident = StaticCalibration.identity().to_yaml(tmp_path / 'i.yaml').read_text()
    assert 'static_c: [1.0, 0.0, 0.0,' in ident


@pytest.mark.parametrize('text, match', [
    ('foo: 1\n', 'static_c'),
    ('gyro_calibrator:\n  ros__parameters:\n    static_c: [1.0, 0.0]\n'
     '    static_b_rad_s: [0.0, 0.0, 0.0]\n', '9 floats'),
    ('gyro_calibrator:\n  ros__parameters:\n    static_c: [1.0, 0, 0, 0, 1, 0, 0, 0, 1]\n',
     'static_b_rad_s missing'),
    ('[1, 2]\n', 'mapping'),
    ('a: [\n', 'cannot read'),
])
def test_from_yaml_refuses_bad_files(tmp_path, text, match):
    p = tmp_path / 'bad.yaml'
    p.write_text(text)
    with pytest.raises(LctFfError, match=match):
        StaticCalibration.from_yaml(p)


def test_from_yaml_accepts_wildcard_block(tmp_path):
    p = tmp_path / 'w.yaml'
    p.write_text('/**:\n  ros__parameters:\n    static_c: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, '
                 '0.0, 1.0]\n    static_b_rad_s: [0.001, 0.0, 0.0]\n')
    assert StaticCalibration.from_yaml(p).b_rad_s[0] == 0.001


def test_shipped_default_config_loads():
    from pathlib import Path
    cal = StaticCalibration.from_yaml(Path(__file__).parents[1] / 'config' / 'calibration.yaml')
    np.testing.assert_array_equal(cal.C, np.eye(3))
    np.testing.assert_array_equal(cal.b_rad_s, np.zeros(3))


# ------------------------------------------------------------------------------ turntable
def test_turntable_profile_follows_paper_procedure():
    p = TurntableProfile()
    assert p.rates_deg_s == (15.0, -10.0, 5.0, -2.5, 1.25, -10.0)
    assert all(10.0 <= h <= 20.0 for h in p.hold_s)          # "approximately 10 s to 20 s"
    t, w = turntable_record(p)
    # each axis returns to its starting angle (the last -10 deg/s run)
    np.testing.assert_allclose(p.angle_rad(p.duration_s), 0.0, atol=1e-12)
    # the exact angle agrees with integrating the rate: the trapezoid rule is exact for a
    # piecewise-linear rate once every knot is a grid point
    tg = np.union1d(t, p.knot_times_s)
    wg = p.omega_body_rad_s(tg)
    num = np.concatenate([np.zeros((1, 3)),
                          np.cumsum(0.5 * (wg[1:] + wg[:-1]) * np.diff(tg)[:, None], 0)])
    np.testing.assert_allclose(num, p.angle_rad(tg), atol=1e-12)
    # one axis at a time, and the levels are held
    assert np.all(np.count_nonzero(np.abs(w) > 1e-12, axis=1) <= 1)
    assert rate_levels(w) == [5, 5, 5]
    assert np.max(np.abs(np.diff(w, axis=0))) / 0.005 <= 20.0 * DEG * (1 + 1e-9)


@pytest.mark.parametrize('kwargs, match', [
    ({'rates_deg_s': ()}, 'rates_deg_s'), ({'rates_deg_s': (1.0, 0.0)}, 'rates_deg_s'),
    ({'hold_s': (1.0, 2.0)}, 'hold_s'), ({'hold_s': -1.0}, 'hold_s'),
    ({'accel_deg_s2': 0.0}, 'accel'), ({'axes': (3,)}, 'axes'), ({'rest_s': -1.0}, 'rest'),
    ({'rates_deg_s': (5.0, 5.0)}, 'oppose'),
])
def test_turntable_refuses_bad_settings(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        TurntableProfile(**kwargs)


# ------------------------------------------------------------------------------ fit
@pytest.mark.parametrize('seed', [0, 1])
def test_fit_noise_free_recovers_exactly(seed):
    rng = np.random.default_rng(seed)
    truth = paper_eq23() if seed == 0 else random_calibration(rng)
    _, w = turntable_record()
    res = fit_static_calibration(w, truth.invert(w))
    dc, db = calibration_error(res.calibration, truth)
    assert dc < 1e-12 and db < 1e-13          # linear LS on exact data: rounding only
    assert np.all(res.residual_rms_rad_s < 1e-12)


def test_fit_with_paper_noise_recovers_eq23_within_reported_uncertainty():
    rng = np.random.default_rng(7)
    truth = paper_eq23()
    _, w = turntable_record()
    errs_c, errs_b, sig_c, sig_b = [], [], [], []
    for _ in range(12):
        res = fit_static_calibration(w, simulate_raw(truth, w, rng))
        errs_c.append(res.calibration.C - truth.C)
        errs_b.append(res.calibration.b_rad_s - truth.b_rad_s)
        sig_c.append(res.sigma_C)
        sig_b.append(res.sigma_b_rad_s)
        assert res.is_reflection and res.reflection_axis == 2
        assert any('opposite handedness' in w for w in res.warnings)
    z_c = np.array(errs_c) / np.array(sig_c)
    z_b = np.array(errs_b) / np.array(sig_b)
    # standardised errors must look like N(0, 1): 108 + 36 values, RMS within ±30 % and no
    # value beyond 4.5 sigma (p ≈ 1e-3 for the whole set under a correct covariance)
    for z in (z_c.ravel(), z_b.ravel()):
        assert 0.7 < np.sqrt(np.mean(z ** 2)) < 1.3
        assert np.max(np.abs(z)) < 4.5
    # the paper's noise on the paper's profile: C to ~2e-4, b to ~1e-3 deg/s
    assert np.max(np.abs(errs_c)) < 1e-3
    assert np.max(np.abs(errs_b)) < 5e-3 * DEG
    # the residual is the noise (white, sigma per axis): the fit explains everything else
    np.testing.assert_allclose(res.residual_rms_rad_s, SIGMA_RAD_S * np.abs(np.diag(truth.C)),
                               rtol=0.03)


def test_fit_error_shrinks_with_record_length():
    rng = np.random.default_rng(11)
    truth = paper_eq23()
    rms = {}
    for hold in (10.0, 40.0):
        _, w = turntable_record(TurntableProfile(hold_s=hold))
        e = [calibration_error(fit_static_calibration(w, simulate_raw(truth, w, rng))
                               .calibration, truth)[0] for _ in range(10)]
        rms[hold] = np.sqrt(np.mean(np.square(e)))
    # 4x the hold time ≈ 3.6x the record: error ∝ 1/sqrt(T) predicts ≈ 1.9x smaller
    assert 1.4 < rms[10.0] / rms[40.0] < 2.8


def test_fit_is_unbiased_despite_noise():
    """The forward (Eq 1) fit carries the noise in the dependent variable: no attenuation."""
    rng = np.random.default_rng(3)
    truth = StaticCalibration.identity()
    _, w = turntable_record(TurntableProfile(hold_s=10.0))
    # 10x the paper's noise would attenuate an inverse-model fit by ~σ²/var ≈ 1e-2 ... 4e-2
    diag = [np.diag(fit_static_calibration(w, simulate_raw(truth, w, rng, 10 * SIGMA_RAD_S))
                    .calibration.C) for _ in range(6)]
    assert abs(np.mean(diag) - 1.0) < 1e-3


def test_fit_refuses_missing_axis_and_names_it():
    p = TurntableProfile(axes=(0, 1))
    _, w = turntable_record(p)
    with pytest.raises(LctFfError, match=r'axis z \(0 levels\)'):
        fit_static_calibration(w, w)


def test_fit_refuses_single_rate_level():
    p = TurntableProfile(rates_deg_s=(10.0, -10.0), hold_s=15.0)
    _, w = turntable_record(p)
    assert rate_levels(w) == [2, 2, 2]
    with pytest.raises(LctFfError, match='axis x .*y .*z'):
        fit_static_calibration(w, w)
    # the same data pass with a relaxed requirement, exactly
    res = fit_static_calibration(w, w, excitation=ExcitationConfig(min_levels=2))
    np.testing.assert_allclose(res.calibration.C, np.eye(3), atol=1e-12)


def test_fit_refuses_axes_moving_together():
    t = np.arange(0, 60, 0.005)
    s = np.sin(0.5 * t)[:, None] * np.array([1.0, 2.0, -1.0]) * 10 * DEG
    assert min(rate_levels(s)) >= 3              # every axis has many levels ...
    with pytest.raises(LctFfError, match='cannot separate the axes'):
        fit_static_calibration(s, s)             # ... but only one direction is excited


@pytest.mark.parametrize('ref, meas, match', [
    (np.zeros((10, 3)), np.zeros((10, 3)), 'at least 20'),
    (np.zeros((30, 3)), np.zeros((29, 3)), 'same|both'),
    (np.zeros((30, 2)), np.zeros((30, 2)), r'\(\.\.\., 3\)'),
])
def test_fit_refuses_bad_shapes(ref, meas, match):
    with pytest.raises(LctFfError, match=match):
        fit_static_calibration(ref, meas, excitation=None)


def test_check_excitation_passes_turntable():
    _, w = turntable_record()
    assert check_excitation(w) == [5, 5, 5]
