"""The Eq 8-18 FSM chain: geometry cross-checks, round trips, DAC inverse, limits, bad input."""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from lct_ff.core import fsm
from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward, Limit
from lct_ff.core.patterns import SpiralPattern
from lct_ff.core.quaternion import quat_from_euler_321, quat_from_rotvec, quat_multiply
from lct_ff.errors import LctFfError

CFG = FsmChainConfig()
MECH = CFG.theta_mech_max_rad
STATIC = [math.radians(a) for a in (45.0, 30.0, 60.0, 20.0)]


# ------------------------------------------------------------------ optical <-> mechanical
@pytest.mark.parametrize('s', STATIC)
def test_closed_forms_agree_with_exact_reflection_over_the_whole_range(s):
    # dense grid over the whole mechanical range incl. corners; 1e-12 rad is the brief's bound,
    # the observed agreement is ~1e-15 (rounding of a handful of trig evaluations)
    g = np.linspace(-MECH, MECH, 201)
    th = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    exact = fsm.mech_to_optical_exact(th, s)
    closed = fsm.mech_to_optical_closed(th, s)
    assert np.abs(exact - closed).max() < 1e-12
    # round trips optical -> mechanical -> optical, both inverses
    assert np.abs(fsm.optical_to_mech_exact(exact, s) - th).max() < 1e-12
    assert np.abs(fsm.optical_to_mech_closed(exact, s) - th).max() < 1e-12
    assert np.abs(fsm.mech_to_optical_exact(fsm.optical_to_mech_closed(closed, s), s)
                  - closed).max() < 1e-12


@settings(max_examples=300, deadline=None)
@given(st.floats(-MECH, MECH), st.floats(-MECH, MECH),
       st.sampled_from(STATIC))
def test_round_trip_property(dx, dy, s):
    th = np.array([dx, dy])
    opt = fsm.mech_to_optical_exact(th, s)
    assert np.abs(fsm.optical_to_mech_exact(opt, s) - th).max() < 1e-12
    assert np.abs(fsm.optical_to_mech_closed(opt, s) - th).max() < 1e-12
    assert np.abs(fsm.mech_to_optical_closed(th, s) - opt).max() < 1e-12


def test_exact_model_is_a_true_reflection():
    # the reflected ray has unit length and the mirror normal bisects d and -r (law of reflection)
    rng = np.random.default_rng(1)
    th = rng.uniform(-MECH, MECH, (500, 2))
    n = fsm.mirror_normal(th)
    d = np.array([0.0, 0.0, 1.0])
    r = fsm.reflect(d, n)
    assert np.allclose(np.linalg.norm(r, axis=-1), 1.0, atol=1e-15)
    assert np.allclose(np.einsum('ij,ij->i', -r, n), np.einsum('j,ij->i', d, n), atol=1e-15)


@pytest.mark.parametrize('s_deg, gx, gy', [(45.0, -2.0, math.sqrt(2.0)),
                                           (30.0, -2.0, 2 * math.cos(math.radians(30.0))),
                                           (60.0, -2.0, 1.0)])
def test_small_signal_gains(s_deg, gx, gy):
    # central difference, step 1e-7 rad: truncation ~1e-14, rounding ~1e-9 relative
    h = 1e-7
    s = math.radians(s_deg)
    jx = (fsm.mech_to_optical_exact([h, 0], s) - fsm.mech_to_optical_exact([-h, 0], s)) / (2 * h)
    jy = (fsm.mech_to_optical_exact([0, h], s) - fsm.mech_to_optical_exact([0, -h], s)) / (2 * h)
    assert jx == pytest.approx([gx, 0.0], abs=1e-7)
    assert jy == pytest.approx([0.0, gy], abs=1e-7)


def test_closed_form_keeps_the_sign_that_printed_eq13_loses():
    # the printed Eq 13 gives 90° - 2|δx| for both signs; the consistent form is odd in δx
    d = math.radians(1.0)
    plus = fsm.mech_to_optical_closed([d, 0.0])[0]
    minus = fsm.mech_to_optical_closed([-d, 0.0])[0]
    assert plus == pytest.approx(-minus, abs=1e-15)
    assert plus == pytest.approx(-2 * d, abs=1e-15)  # exact at δy = 0: asin(-sin 2δ) = -2δ
    printed = math.asin(2 * math.cos(d) ** 2 - 1)
    assert printed == pytest.approx(math.pi / 2 - 2 * d)


# ------------------------------------------------------------------ Eq 8-10
def test_eq10_axis_map_takes_hexapod_angles_to_fsm_frame():
    theta_hxp = np.array([0.01, -0.02, 0.03])
    q_err = quat_from_euler_321(theta_hxp)
    got = fsm.pointing_error_hxp(q_err, [0, 0, 0, 1])
    assert got == pytest.approx(theta_hxp, abs=1e-15)
    assert fsm.hxp_to_fsm(got) == pytest.approx([0.03, -0.02, -0.01], abs=1e-15)


def test_error_is_relative_to_the_target():
    rng = np.random.default_rng(2)
    q_t = quat_from_rotvec(rng.normal(size=3))
    theta = np.array([0.002, 0.004, -0.003])
    # q_lct = q_err ⊗ q_target (Markley product) must return the same Euler angles
    q_lct = quat_multiply(quat_from_euler_321(theta), q_t)
    assert fsm.pointing_error_hxp(q_lct, q_t) == pytest.approx(theta, abs=1e-13)


# ------------------------------------------------------------------ Eq 18
def test_dac_inverse_round_trip_and_range_ends():
    g = np.linspace(-MECH, MECH, 1001)
    th = np.stack([g, -g], -1)
    code = fsm.dac_from_mech(th, CFG.dac_coeffs)
    # safeguarded Newton converges to rounding: 1e-15 rad on a 0.09 rad range
    assert np.abs(fsm.mech_from_dac(code, CFG.dac_coeffs, MECH) - th).max() < 1e-14
    ends = fsm.mech_from_dac(np.array([[-1e12, 1e12]]), CFG.dac_coeffs, MECH)
    assert ends[0] == pytest.approx([-MECH, MECH], abs=1e-15)


def test_fit_recovers_a_seeded_cubic():
    rng = np.random.default_rng(3)
    true = np.array([32000.0, 3.3e5, 2.0e4, -1.2e6])
    th = np.linspace(-MECH, MECH, 41)
    code = np.polynomial.polynomial.polyval(th, true) + rng.normal(0.0, 1.0, th.size)
    coef = fsm.fit_dac_polynomial(th, code)
    # σ = 1 code noise over 41 points: a1 has sd ≈ 1/(σ_θ √41) ≈ 3 codes/rad; 60 is 20 sd
    assert coef[0] == pytest.approx(true[0], abs=2.0)
    assert coef[1] == pytest.approx(true[1], abs=60.0)
    noise_free = fsm.fit_dac_polynomial(th, np.polynomial.polynomial.polyval(th, true))
    assert noise_free == pytest.approx(true, rel=1e-9)


@pytest.mark.parametrize('th, code, msg', [
    ([0.0, 0.1], [1.0], 'differ in length'),
    ([0.0, np.nan, 0.1, 0.2], [1, 2, 3, 4], 'NaN'),
    ([0.0, 0.0, 0.1], [1, 2, 3], 'distinct angles'),
])
def test_fit_rejects_bad_tables(th, code, msg):
    with pytest.raises(LctFfError, match=msg):
        fsm.fit_dac_polynomial(th, code)


# ------------------------------------------------------------------ config
@pytest.mark.parametrize('kwargs, msg', [
    ({'magnification': 0.0}, 'magnification'),
    ({'magnification': float('nan')}, 'magnification'),
    ({'static_angle_rad': 0.0}, 'static_angle_rad'),
    ({'theta_mech_max_rad': math.radians(44.5)}, 'theta_mech_max_rad'),
    ({'axis_map': ((1, 0, 0), (1, 0, 0), (0, 0, 1))}, 'signed permutation'),
    ({'axis_map': ((2, 0, 0), (0, 1, 0), (0, 0, 1))}, 'signed permutation'),
    ({'dac_coeffs_x': (0.0, 1.0, 0.0)}, 'dac_coeffs_x'),
    ({'dac_coeffs_y': (0.0, 1.0, 0.0, -1e9)}, 'monotonic'),
    ({'dac_min': 10.0, 'dac_max': 5.0}, 'dac_min'),
    ({'slew_rate_max_rad_s': -1.0}, 'slew_rate_max_rad_s'),
])
def test_bad_config_raises(kwargs, msg):
    with pytest.raises(LctFfError, match=msg):
        FsmChainConfig(**kwargs)


def test_from_params_round_trip_and_degrees():
    p = CFG.to_params()
    assert FsmChainConfig.from_params(p) == CFG
    alt = FsmChainConfig.from_params({'static_angle_deg': 40.0, 'theta_mech_max_deg': 4.0,
                                      'axis_map': [0, 0, 1, 0, 1, 0, -1, 0, 0],
                                      'topic': 'ignored'})
    assert alt.static_angle_rad == pytest.approx(math.radians(40.0))
    assert alt.axis_map == fsm.PAPER_AXIS_MAP
    with pytest.raises(LctFfError, match='either'):
        FsmChainConfig.from_params({'static_angle_deg': 40.0, 'static_angle_rad': 0.7})


# ------------------------------------------------------------------ stateful commander
def _target():
    return np.array([0.0, 0.0, 0.0, 1.0])


def test_compensation_steers_against_the_error():
    ff = FsmFeedForward(CFG)
    a = math.radians(0.05)
    cmd = ff.step(0.0, quat_from_euler_321([0.0, 0.0, a]), _target())
    # θz,hxp = a -> θx,fsm error = a (Eq 10) -> optical command -a; mechanical (gain -2·M)
    assert cmd.theta_error_rad == pytest.approx([a, 0.0], abs=1e-15)
    assert cmd.theta_optical_rad == pytest.approx([-a, 0.0], abs=1e-13)
    assert cmd.theta_mech_rad[0] == pytest.approx(a * CFG.magnification / 2, rel=1e-6)
    assert not cmd.saturated and cmd.limits == Limit.NONE


BAD = [
    ('nan', [np.nan, 0, 0, 1], Limit.INVALID_INPUT),
    ('inf', [np.inf, 0, 0, 1], Limit.INVALID_INPUT),
    ('zero', [0, 0, 0, 0], Limit.INVALID_INPUT),
    ('wrong-shape', [0, 0, 1], Limit.INVALID_INPUT),
    ('string', 'abc', Limit.INVALID_INPUT),
    ('non-unit', [0, 0, 0, 7.0], Limit.NON_UNIT),
    ('huge-error', quat_from_rotvec([0.0, 2.5, 1.0]), Limit.MECH_RANGE),
    ('upside-down', [0, 0, 1, 0], Limit.MECH_RANGE),
    ('gimbal-lock', quat_from_euler_321([0.0, math.pi / 2, 0.0]), Limit.MECH_RANGE),
]


@pytest.mark.parametrize('name, q, flag', BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_finite_in_limit_command(name, q, flag):
    ff = FsmFeedForward(CFG)
    ok = ff.step(0.0, quat_from_euler_321([0.0, 0.0, 1e-4]), _target())
    cmd = ff.step(0.005, q, _target())
    assert flag in cmd.limits
    for arr in (cmd.theta_optical_rad, cmd.theta_mech_rad, cmd.dac):
        assert np.all(np.isfinite(arr))
    assert np.all(np.abs(cmd.theta_mech_rad) <= MECH)
    assert np.all((cmd.dac >= CFG.dac_min) & (cmd.dac <= CFG.dac_max))
    if flag == Limit.INVALID_INPUT:
        # the last valid error is held
        assert cmd.theta_error_rad == pytest.approx(ok.theta_error_rad)
        assert cmd.saturated and cmd.n_saturated == 1
    assert ff.limit_counts[flag.name] == 1


def test_slew_limit_and_time_hold():
    cfg = FsmChainConfig(slew_rate_max_rad_s=1.0)
    ff = FsmFeedForward(cfg)
    ff.step(0.0, _target(), _target())
    big = quat_from_euler_321([0.0, 0.0, math.radians(0.5)])
    cmd = ff.step(0.001, big, _target())
    assert Limit.SLEW in cmd.limits
    assert abs(cmd.theta_mech_rad[0]) == pytest.approx(1.0 * 0.001, rel=1e-9)
    held = ff.step(0.001, big, _target())       # time did not advance
    assert Limit.TIME in held.limits
    assert held.theta_mech_rad == pytest.approx(cmd.theta_mech_rad)
    nan_t = ff.step(float('nan'), big, _target())
    assert Limit.INVALID_INPUT in nan_t.limits and np.all(np.isfinite(nan_t.dac))


def test_dac_range_clamp_reports_the_angle_it_really_gives():
    cfg = FsmChainConfig(dac_min=30000.0, dac_max=35000.0)
    ff = FsmFeedForward(cfg)
    cmd = ff.step(0.0, quat_from_euler_321([0.0, 0.0, math.radians(0.2)]), _target())
    assert Limit.DAC_RANGE in cmd.limits
    assert cmd.dac[0] == 35000.0  # +error -> -optical -> +mechanical (gain -2)
    assert fsm.dac_from_mech(cmd.theta_mech_rad, cfg.dac_coeffs)[0] == pytest.approx(35000.0)


def test_batch_agrees_with_per_sample_including_limits():
    rng = np.random.default_rng(4)
    cfg = FsmChainConfig(slew_rate_max_rad_s=2.0, dac_min=2000.0, dac_max=63000.0)
    n = 400
    t = np.arange(n) * 0.005
    # a random walk in attitude, with a few jumps large enough to hit slew and range limits
    steps = rng.normal(0.0, 2e-4, (n, 3))
    steps[100] += [0.0, 0.05, 0.02]
    steps[250] -= [0.0, 0.3, 0.2]
    q = quat_from_rotvec(np.cumsum(steps, axis=0))
    pat = SpiralPattern(period_s=1.0)
    batch = fsm.feed_forward_batch(cfg, t, q, _target(), pat.offset_rad(t))
    ff = FsmFeedForward(cfg, pattern=pat, t_start_s=0.0)
    per = [ff.step(tk, qk, _target()) for tk, qk in zip(t, q)]
    assert np.abs(np.array([c.theta_mech_rad for c in per]) - batch.theta_mech_rad).max() < 1e-15
    assert np.array_equal(np.array([c.dac for c in per]), batch.dac)
    assert np.array_equal(np.array([int(c.limits) for c in per]), batch.limits)
    assert batch.saturated.any() and (~batch.saturated).any()
    assert ff.n_saturated == int(batch.saturated.sum())


def test_scalar_per_sample_forms_equal_the_vectorised_forms():
    # the per-sample path uses math-module forms for speed; they must agree with the numpy
    # forms to rounding (1e-15 rad: a few ulp of angles <= 0.1 rad, rounding order differs)
    rng = np.random.default_rng(7)
    q = quat_from_rotvec(rng.normal(0.0, 0.5, (400, 3)))
    p = quat_from_rotvec(rng.normal(0.0, 0.5, (400, 3)))
    q[:5] = quat_multiply(quat_from_euler_321([[0.3, math.pi / 2, 0.1]] * 5), p[:5])  # lock
    vec = fsm.hxp_to_fsm(fsm.pointing_error_hxp(q, p), CFG.axis_map)[:, :2]
    sca = np.array([fsm.fast_pointing_error_fsm(a, b, CFG.axis_map) for a, b in zip(q, p)])
    assert np.abs(vec - sca).max() < 1e-12   # gimbal-lock rows: atan2 of ~1e-16 entries
    assert np.abs(vec[5:] - sca[5:]).max() < 1e-15
    opt = rng.uniform(-0.05, 0.05, (400, 2))      # beyond the ±0.035 rad reachable range too
    mech_v, flags_v = fsm.optical_exa_to_mech(opt, CFG)
    out = [fsm.fast_optical_exa_to_mech(x, y, CFG) for x, y in opt]
    assert np.abs(mech_v - np.array([o[:2] for o in out])).max() < 1e-15
    assert np.array_equal(flags_v, [o[2] for o in out])
    assert flags_v.any() and not flags_v.all()


def test_construction_rejects_bad_arguments():
    with pytest.raises(LctFfError):
        FsmFeedForward({'magnification': 5.0})
    with pytest.raises(LctFfError, match='offset_rad'):
        FsmFeedForward(CFG, pattern=object())


@pytest.mark.parametrize('static_deg, magnification, axis_map', [
    (45.0, 5.0, fsm.PAPER_AXIS_MAP),
    (30.0, 2.0, ((1, 0, 0), (0, 0, -1), (0, 1, 0))),
    (60.0, 8.0, ((0, -1, 0), (-1, 0, 0), (0, 0, 1))),
])
def test_fast_path_equals_vector_path_over_a_seeded_sweep(static_deg, magnification, axis_map):
    """The one fast path (FsmFeedForward.step) against the vectorised stages, stage by stage.

    1e-15 rad: angles here are <= ~3 rad, a few ulp; the two forms round in different orders.
    Flags and DAC codes must be identical.
    """
    cfg = FsmChainConfig(static_angle_rad=math.radians(static_deg), magnification=magnification,
                         axis_map=axis_map, dac_min=5000.0, dac_max=60000.0)
    rng = np.random.default_rng(int(static_deg))
    n = 2000
    # Eq 8-10: attitudes from small errors to large rotations
    scale = np.repeat([1e-6, 1e-3, 0.05, 0.5, 1.5], n // 5)[:, None]
    q = quat_from_rotvec(rng.normal(0.0, 1.0, (n, 3)) * scale)
    p = quat_from_rotvec(rng.normal(0.0, 1.0, (n, 3)) * scale)
    vec = fsm.hxp_to_fsm(fsm.pointing_error_hxp(q, p), cfg.axis_map)[:, :2]
    fast = np.array([fsm.fast_pointing_error_fsm(tuple(a), tuple(b), cfg.axis_map)
                     for a, b in zip(q, p)])
    assert np.abs(vec - fast).max() < 1e-15
    # Eq 11-17: requested optical angles inside and beyond the reachable range
    reach = math.asin(fsm._MAX_SIN_INT) / magnification
    opt = rng.uniform(-1.5 * reach, 1.5 * reach, (n, 2))
    opt[: n // 4] *= 1e-3
    mech_v, flags_v = fsm.optical_exa_to_mech(opt, cfg)
    out = [fsm.fast_optical_exa_to_mech(x, y, cfg) for x, y in opt]
    assert np.abs(mech_v - np.array([o[:2] for o in out])).max() < 1e-15
    assert np.array_equal(flags_v, [o[2] for o in out])
    assert flags_v.any() and not flags_v.all()
    # the way back: the optical angle a mechanical command gives
    mech = rng.uniform(-cfg.theta_mech_max_rad, cfg.theta_mech_max_rad, (n, 2))
    back_v = fsm.mech_to_optical_exa(mech, cfg)
    back_f = np.array([fsm.fast_mech_to_optical_exa(x, y, cfg) for x, y in mech])
    assert np.abs(back_v - back_f).max() < 1e-15
    # Eq 18 with the DAC clamp (codes exact, the clamped angle to 1e-15 rad)
    dac_v, mech_out_v, f_v = fsm._dac_stage(mech, cfg)
    dac_out = [fsm.fast_dac_stage(x, y, cfg) for x, y in mech]
    assert np.array_equal(dac_v, np.array([d[0] for d in dac_out]))
    assert np.abs(mech_out_v - np.array([d[1] for d in dac_out])).max() < 1e-15
    assert np.array_equal(f_v, [d[2] for d in dac_out])
    assert f_v.any() and not f_v.all()
