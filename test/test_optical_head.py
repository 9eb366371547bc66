"""Optical head emulator (lct_ff.sim.optical_head): mirror dynamics, geometry, QPD, bad input."""
import math

import numpy as np
import pytest

from lct_ff.core.fsm import FsmChainConfig, dac_from_mech, feed_forward_batch
from lct_ff.core.quaternion import IDENTITY, quat_from_rotvec
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import AcquisitionConfig, detect
from lct_ff.sim.optical_head import (
    MirrorDynamics,
    OpticalHead,
    OpticalHeadConfig,
    mirror_response_batch,
    optical_head_batch,
    qpd_sum,
    spot_offset_rad,
    step_response,
)
from lct_ff.sim.plant import PlantParams

CFG = OpticalHeadConfig()


@pytest.mark.parametrize('kw, name', [
    ({'fov_half_angle_rad': float('nan')}, 'fov_half_angle_rad'),
    ({'fov_half_angle_rad': -1e-3}, 'fov_half_angle_rad'),
    ({'fov_half_angle_rad': 1.0}, 'fov_half_angle_rad'),
    ({'tracking_threshold': 0.0}, 'tracking_threshold'),
    ({'tracking_threshold': 1.0}, 'tracking_threshold'),
    ({'tracking_threshold': float('inf')}, 'tracking_threshold'),
    ({'qpd_noise': -0.1}, 'qpd_noise'),
    ({'mirror_bandwidth_hz': 0.0}, 'mirror_bandwidth_hz'),
    ({'mirror_bandwidth_hz': float('inf')}, 'mirror_bandwidth_hz'),
    ({'mirror_damping': 1.0}, 'mirror_damping'),
    ({'mirror_damping': 0.01}, 'mirror_damping'),
    ({'beacon_lab': (0.0, 0.0, 0.0)}, 'beacon_lab'),
    ({'beacon_lab': (1.0, float('nan'), 0.0)}, 'beacon_lab'),
    ({'beacon_lab': 'x'}, 'beacon_lab'),
    ({'plant': {}}, 'plant'),
])
def test_bad_config_names_the_field(kw, name):
    with pytest.raises(LctFfError, match=name):
        OpticalHeadConfig(**kw)


def test_from_params_degrees_and_unknown_keys():
    c = OpticalHeadConfig.from_params({'fov_half_angle_deg': 0.05,
                                       'beacon_lab': [0.0, 0.0, 0.0], 'mirror_damping': 0.5})
    assert c.fov_half_angle_rad == pytest.approx(math.radians(0.05), rel=1e-15)
    assert np.array_equal(c.mirror_stop_rad, c.plant.stop_rad)
    # the line of sight at rest at the identity: Tᵀ ẑ, hexapod −x (Eq 10), for the ideal plant
    assert np.allclose(c.beacon_lab, (-1.0, 0.0, 0.0), rtol=0, atol=1e-15)
    with pytest.raises(LctFfError, match='bogus'):
        OpticalHeadConfig.from_params({'bogus': 1})


def test_tracking_radius_is_the_acquisition_detection_radius():
    # the same QPD model as the Monte-Carlo: 19.4 mdeg at 25 mdeg FOV and threshold 0.3
    acq = AcquisitionConfig()
    assert CFG.tracking_radius_rad == pytest.approx(acq.detection_radius_rad, rel=1e-12)
    assert math.degrees(CFG.tracking_radius_rad) == pytest.approx(0.0194, abs=5e-5)
    rho = np.linspace(0, 1.5 * CFG.fov_half_angle_rad, 1001)
    assert np.array_equal(qpd_sum(rho, CFG) >= CFG.tracking_threshold,
                          detect(rho, None, acq))
    assert qpd_sum(0.0, CFG) == 1.0 and qpd_sum(1.01 * CFG.fov_half_angle_rad, CFG) == 0.0


def test_step_response_matches_second_order_theory():
    z, wn = CFG.mirror_damping, CFG.omega_n_rad_s
    wd = wn * math.sqrt(1 - z * z)
    assert step_response(CFG, 0.0) == 0.0 and step_response(CFG, -1.0) == 0.0
    peak = float(step_response(CFG, math.pi / wd))
    assert peak - 1.0 == pytest.approx(math.exp(-z * math.pi / math.sqrt(1 - z * z)),
                                       rel=1e-12)      # textbook overshoot, 4.6 % at ζ = 0.7
    assert abs(float(step_response(CFG, CFG.settle_s)) - 1.0) < 1e-13
    # small-τ: y ≈ ω² τ² / 2 (the mirror starts with zero rate)
    tau = 1e-6
    assert float(step_response(CFG, tau)) == pytest.approx(0.5 * (wn * tau) ** 2, rel=1e-3)


def test_per_sample_and_batch_mirror_agree():
    rng = np.random.default_rng(3)
    n = 600
    t_ev = np.arange(n) / 200.0
    # commands at random instants: several per evaluation interval, some exactly on one
    t_cmd = np.sort(np.concatenate([t_ev[:400] + rng.uniform(0, 0.012, 400),
                                    t_ev[100:110]]))
    u = rng.normal(0, 0.01, (t_cmd.size, 2))
    mirror = MirrorDynamics(CFG)
    got = []
    j = 0
    for t in t_ev:
        while j < t_cmd.size and t_cmd[j] <= t:
            mirror.command(t_cmd[j], u[j])
            j += 1
        got.append(mirror.position(t))
    batch = mirror_response_batch(CFG, t_cmd, u, t_ev)
    assert np.max(np.abs(np.array(got) - batch)) < 1e-12
    # long after the last command the mirror sits on it
    assert np.max(np.abs(batch[-1] - u[-1])) < 1e-13


def test_mirror_stops_and_time_order():
    cfg = OpticalHeadConfig(plant=PlantParams(stop_rad=(0.01, 0.01)), mirror_damping=0.2)
    mirror = MirrorDynamics(cfg)
    mirror.command(0.0, (0.0099, -0.0099))
    peaks = np.array([mirror.position(t) for t in np.linspace(0, 0.02, 200)])
    assert peaks.max() == 0.01 and peaks.min() == -0.01   # the overshoot hits the stops
    b = mirror_response_batch(cfg, [0.0], [(0.0099, -0.0099)], np.linspace(0, 0.02, 200))
    assert np.max(np.abs(b - peaks)) < 1e-15
    with pytest.raises(LctFfError, match='backwards'):
        mirror.position(0.001)


def test_dac_codes_come_back_as_the_commanded_angles():
    mech = np.array([0.01, -0.02])
    dac = dac_from_mech(mech, np.array(CFG.plant.dac_coeffs))   # Eq 18 (unrounded)
    head = OpticalHead(CFG)
    head.apply_dac(0.0, dac)
    r = head.observe(1.0, IDENTITY)
    assert np.max(np.abs(r.theta_mech_rad - mech)) < 1e-12


def test_geometry_centred_spot_and_small_rotations():
    head = OpticalHead(CFG)
    head.apply_dac(0.0, (32768.0, 32768.0))
    r = head.observe(0.1, IDENTITY)
    assert r.valid and r.in_fov and r.sum_signal == 1.0 and r.residual_rad < 1e-15
    # a body rotation about the lab z (hexapod) moves the beacon by that angle on the QPD
    for axis in ([0, 0, 1.0], [0, 1.0, 0]):
        a = 2e-4
        off = spot_offset_rad(quat_from_rotvec(np.array(axis) * a), np.zeros(2), CFG)
        assert np.hypot(*off) == pytest.approx(a, rel=1e-6)
    # roll about the boresight (hexapod x) does not move the spot
    off = spot_offset_rad(quat_from_rotvec([0.3, 0, 0]), np.zeros(2), CFG)
    assert np.hypot(*off) < 1e-15


def test_feed_forward_keeps_the_spot_centred_end_to_end():
    # ideal knowledge, a drift of 0.1 deg/s for 8 s: with the chain on the spot stays on the
    # QPD (second-order Euler/line-of-sight terms and the mirror lag only), without it the spot
    # walks off by the body angle
    t = np.arange(1600) / 200.0
    rate = np.radians([0.02, 0.06, -0.08])
    q = quat_from_rotvec(np.outer(t, rate))
    on = feed_forward_batch(FsmChainConfig(), t, q, IDENTITY, None, compensate=True)
    off = feed_forward_batch(FsmChainConfig(), t, q, IDENTITY, None, compensate=False)
    r_on = optical_head_batch(CFG, t, q, t, on.dac)
    r_off = optical_head_batch(CFG, t, q, t, off.dac)
    body = np.linalg.norm(rate[1:]) * t                    # the boresight angle (hexapod y, z)
    # second-order terms (Eq 9 Euler angles used as optical angles) reach θy·θz ≈ 4e-5 rad at
    # the end, the first sample carries one period of lag (8.7e-6 rad)
    assert np.nanmax(r_on["residual_rad"]) < 5e-5           # vs 14 mrad of motion
    assert np.all(r_on['in_fov'])
    assert np.allclose(r_off['residual_rad'], body, rtol=1e-3, atol=2e-6)
    assert r_off['in_fov'].mean() < 0.03


def test_missing_inputs_are_never_in_fov():
    head = OpticalHead(CFG)
    r = head.observe(0.0, IDENTITY)                        # no FSM command yet
    assert not r.valid and not r.in_fov and math.isnan(r.residual_rad)
    assert not head.apply_dac(0.0, (float('nan'), 1.0))
    assert not head.apply_dac(0.0, (1.0, 2.0, 3.0))
    head.apply_dac(0.01, (32768.0, 32768.0))
    for bad in ([np.nan, 0, 0, 1], [0, 0, 0, 0], [1.0, 2.0]):
        r = head.observe(0.02, bad)
        assert not r.valid and not r.in_fov
    b = optical_head_batch(CFG, [0.0, 0.02, 0.03], [IDENTITY, [np.nan] * 4, IDENTITY],
                           [0.01], [(32768.0, 32768.0)])
    assert b['valid'].tolist() == [False, False, True]
    assert b['in_fov'].tolist() == [False, False, True]


def test_per_sample_and_batch_heads_agree_with_noise():
    cfg = OpticalHeadConfig(qpd_noise=0.05)
    rng = np.random.default_rng(11)
    n = 400
    t = np.arange(n) / 200.0
    q = quat_from_rotvec(rng.normal(0, 2e-4, (n, 3)))
    dac = 32768 + np.round(rng.normal(0, 40, (n, 2)))
    lat = rng.uniform(0.0005, 0.003, n)
    z = rng.standard_normal(n)
    head = OpticalHead(cfg)
    rows = []
    order = np.argsort(t + lat)
    pending = list(order)
    for k in range(n):
        while pending and t[pending[0]] + lat[pending[0]] <= t[k]:
            j = pending.pop(0)
            head.apply_dac(t[j] + lat[j], dac[j])
        rows.append(head.observe(t[k], q[k], noise=z[k]))
    b = optical_head_batch(cfg, t, q, (t + lat)[order], dac[order], z)
    valid = np.array([r.valid for r in rows])
    assert np.array_equal(valid, b['valid'])
    off = np.array([r.offset_rad for r in rows])
    assert np.nanmax(np.abs(off - b['offset_rad'])) < 1e-12
    assert np.array_equal(np.array([r.in_fov for r in rows]), b['in_fov'])
    assert np.allclose([r.sum_signal for r in rows], b['sum_signal'], atol=1e-12)
    assert 0.2 < b['in_fov'].mean() < 1.0                  # both branches exercised


def test_the_head_does_not_follow_a_wrong_commander():
    # a commander that assumes M = 5.5 against a plant of M = 5 steers 10 % too far: the spot
    # walks off by 10 % of the compensated motion (the head shares no chain parameter)
    t = np.arange(1600) / 200.0
    rate = np.radians([0.0, 0.06, -0.08])
    q = quat_from_rotvec(np.outer(t, rate))
    good = feed_forward_batch(FsmChainConfig(), t, q, IDENTITY)
    wrong = feed_forward_batch(FsmChainConfig(magnification=5.5), t, q, IDENTITY)
    r_good = optical_head_batch(CFG, t, q, t, good.dac)['residual_rad']
    r_wrong = optical_head_batch(CFG, t, q, t, wrong.dac)['residual_rad']
    body = np.linalg.norm(rate) * t[-1]
    assert r_wrong[-1] == pytest.approx(body * (5.5 / 5.0 - 1), rel=0.02)
    assert r_good[-1] < 0.05 * r_wrong[-1]


def test_batch_fsm_timeout_matches_the_stream():
    # commands stop for 0.3 s: readings more than fsm_timeout after the last one are invalid,
    # in the batch form as in the stream the node runs
    from lct_ff.sim.optical_head import STATUS_OK, OpticalHeadStream
    t = np.arange(200) / 200.0
    t_cmd = np.concatenate([t[:60], t[120:]]) + 0.001
    dac = np.full((t_cmd.size, 2), 32768.0)
    q = np.tile(IDENTITY, (200, 1))
    b = optical_head_batch(CFG, t, q, t_cmd, dac, fsm_timeout_s=0.1)
    stream = OpticalHeadStream(CFG, lambda k: q[k], 0, 5_000_000, eval_delay_ns=0,
                               fsm_timeout_ns=100_000_000)
    for tc, d in zip(t_cmd, dac):
        stream.apply_dac(round(tc * 1e9), d)
    got = stream.poll(round(t[-1] * 1e9))
    assert [r.valid and s == STATUS_OK for _, _, r, s in got] == b['valid'].tolist()
    assert not b['valid'][85] and b['valid'][75] and b['valid'][130]
