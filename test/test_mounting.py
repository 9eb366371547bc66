"""Mounting reconstruction (Eq 24-26, Table 3)."""
import json

import numpy as np
import pytest

from lct_ff.core.mounting import (
    DEG,
    angle_errors_deg,
    angles_of_gyro_from_fsm,
    gimbal_amplification,
    nearest_rotation,
    reconstruct_mounting,
    rotation_gyro_from_fsm,
)
from lct_ff.errors import LctFfError
from lct_ff.sim.turntable import TurntableProfile

TABLE3_DEG = np.array([30.0, 75.0, 130.0])
LSB_RAD_S = DEG / 131.0          # IAM-20380 at ±250 dps: 131 LSB/(deg/s)


def fsm_record(hold_s=15.0):
    """Turntable-like motion about the two FSM axes (the third, unobservable, at rest)."""
    p = TurntableProfile(axes=(0, 1), hold_s=hold_s)
    t = np.arange(0.0, p.duration_s, 0.005)
    return p.omega_body_rad_s(t)


def test_euler_convention_matches_scipy_and_round_trips():
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-179, 179, 3) * np.array([1, 0.49, 1])
        r = rotation_gyro_from_fsm(a)
        np.testing.assert_allclose(r, Rotation.from_euler('XYZ', a, degrees=True).as_matrix(),
                                   atol=1e-15)
        # R = Rx(α) Ry(β) Rz(γ), composed explicitly
        ca, sa = np.cos(np.radians(a[0])), np.sin(np.radians(a[0]))
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        np.testing.assert_allclose(rx @ rotation_gyro_from_fsm([0, a[1], a[2]]), r, atol=1e-15)
        np.testing.assert_allclose(angles_of_gyro_from_fsm(r), a, atol=1e-10)


def test_gimbal_lock_reports_whole_rotation_in_alpha():
    r = rotation_gyro_from_fsm([20.0, 90.0, 15.0])
    a = angles_of_gyro_from_fsm(r)
    assert a[1] == pytest.approx(90.0, abs=1e-6) and a[2] == 0.0
    np.testing.assert_allclose(rotation_gyro_from_fsm(a), r, atol=1e-7)


@pytest.mark.parametrize('angles', [TABLE3_DEG, [0.0, 0.0, 0.0], [-120.0, -30.0, 10.0],
                                    [179.0, 5.0, -179.0]])
def test_noise_free_reconstruction_is_exact(angles):
    w3 = fsm_record()
    r_true = rotation_gyro_from_fsm(angles)
    res = reconstruct_mounting(w3[:, :2], w3 @ r_true.T)
    np.testing.assert_allclose(res.R_gyro_from_fsm, r_true, atol=1e-12)
    np.testing.assert_allclose(res.R_est, r_true[:, :2], atol=1e-12)
    assert np.max(np.abs(angle_errors_deg(res.angles_deg, angles))) < 1e-9
    assert not res.reflection


def swept_record(duration_s=180.0):
    """Two-axis sinusoidal sweep, 15 deg/s amplitude, incommensurate periods (20 s, 27 s)."""
    t = np.arange(0.0, duration_s, 0.005)
    return np.column_stack([np.sin(2 * np.pi * t / 20), np.sin(2 * np.pi * t / 27 + 1),
                            0 * t]) * 15 * DEG


def test_table3_with_quantisation_within_15_mdeg():
    r_true = rotation_gyro_from_fsm(TABLE3_DEG)
    errs = {}
    for name, w3 in (('swept', swept_record()), ('turntable', fsm_record())):
        g = np.round(w3 @ r_true.T / LSB_RAD_S) * LSB_RAD_S     # 16-bit output, no noise
        res = reconstruct_mounting(w3[:, :2], g)
        errs[name] = np.abs(angle_errors_deg(res.angles_deg, TABLE3_DEG))
    assert np.max(errs['swept']) <= 0.015                      # Table 3: "15 mdeg or lower"
    assert np.max(errs['swept']) < 2e-3                        # a sweep dithers the rounding
    # constant-rate holds keep one rounding error per level: ~20 mdeg (documented)
    assert 0.01 < np.max(errs['turntable']) < 0.03


def test_noise_error_grows_with_noise_and_beta75_amplifies_alpha_gamma():
    """White gyro noise at 10x the paper's level: errors ∝ noise, α/γ ≈ 1/cos β worse."""
    rng = np.random.default_rng(5)
    w3 = fsm_record(hold_s=10.0)
    errs = {}
    for beta in (0.0, 75.0):
        angles = np.array([30.0, beta, 130.0])
        r_true = rotation_gyro_from_fsm(angles)
        e = []
        for _ in range(30):
            g = w3 @ r_true.T + rng.normal(0, 2.83 * DEG, w3.shape)
            e.append(angle_errors_deg(reconstruct_mounting(w3[:, :2], g).angles_deg, angles))
        errs[beta] = np.sqrt(np.mean(np.square(e), axis=0))
    amp = (errs[75.0][[0, 2]] / errs[0.0][[0, 2]])
    # 1/cos 75° = 3.86; 30 runs per cell: the RMS ratio is known to about ±25 %
    assert np.all((amp > 0.7 * gimbal_amplification(75.0)) & (amp < 1.3 * 4.5))
    assert 0.6 < errs[75.0][1] / errs[0.0][1] < 1.6            # β itself is not amplified


def test_reflection_must_be_declared_and_is_reported():
    w3 = fsm_record()
    r_true = rotation_gyro_from_fsm(TABLE3_DEG)
    s = np.array([1.0, 1.0, -1.0])                            # left-handed gyro (Eq 23: z)
    g = (w3 @ r_true.T) * s
    naive = reconstruct_mounting(w3[:, :2], g)
    # the completion is right-handed whatever the data: the reflection is invisible ...
    assert np.linalg.det(naive.R_completed) > 0 and not naive.reflection
    assert np.max(np.abs(angle_errors_deg(naive.angles_deg, TABLE3_DEG))) > 1.0
    # ... and with the sign convention from the static calibration it is recovered
    res = reconstruct_mounting(w3[:, :2], g, axis_signs=s)
    assert res.reflection
    np.testing.assert_allclose(res.R_gyro_from_fsm, r_true, atol=1e-12)
    np.testing.assert_allclose(res.map_raw_gyro_from_fsm @ w3.T, g.T, atol=1e-12)
    assert np.linalg.det(res.map_raw_gyro_from_fsm) == pytest.approx(-1.0)


def test_nearest_rotation_properties():
    rng = np.random.default_rng(2)
    r = rotation_gyro_from_fsm([10, 20, 30])
    m = r * 0.97 + rng.normal(0, 0.01, (3, 3))
    p = nearest_rotation(m)
    np.testing.assert_allclose(p.T @ p, np.eye(3), atol=1e-14)
    assert np.linalg.det(p) == pytest.approx(1.0)
    assert np.degrees(np.arccos((np.trace(p.T @ r) - 1) / 2)) < 2.0
    with pytest.raises(LctFfError, match='rank-deficient'):
        nearest_rotation(np.zeros((3, 3)))


def test_paper_eq25_columns_are_reported_non_unit():
    r_est = np.array([[0.046, 0.992], [0.019, -0.059], [0.960, -0.044]])
    f = fsm_record()[:, :2]
    res = reconstruct_mounting(f, f @ r_est.T)
    np.testing.assert_allclose(res.column_norms, np.linalg.norm(r_est, axis=0), atol=1e-12)
    np.testing.assert_allclose(res.column_norms, [0.961, 0.995], atol=1e-3)   # reproduction notes
    np.testing.assert_allclose(res.R_gyro_from_fsm.T @ res.R_gyro_from_fsm, np.eye(3), atol=1e-12)


def test_json_dict_layout():
    w3 = fsm_record()
    res = reconstruct_mounting(w3[:, :2], w3 @ rotation_gyro_from_fsm(TABLE3_DEG).T)
    d = json.loads(json.dumps(res.to_json_dict()))
    assert np.array(d['R_est']).shape == (3, 2) and np.array(d['R']).shape == (3, 3)
    np.testing.assert_allclose(d['angles_deg'], TABLE3_DEG, atol=1e-9)


@pytest.mark.parametrize('f, g, kw, match', [
    (np.zeros((100, 3)), np.zeros((100, 3)), {}, r'\(N, 2\)'),
    (np.zeros((100, 2)), np.zeros((90, 3)), {}, 'same N'),
    (np.ones((100, 2)), np.ones((100, 3)), {}, 'both FSM axes'),
    (np.zeros((5, 2)), np.zeros((5, 3)), {}, 'at least 10'),
    (np.full((20, 2), np.nan), np.zeros((20, 3)), {}, 'finite'),
    (np.eye(20)[:, :2], np.zeros((20, 3)), {'axis_signs': (1, 0, 1)}, 'axis_signs'),
])
def test_bad_input_refused(f, g, kw, match):
    with pytest.raises(LctFfError, match=match):
        reconstruct_mounting(f, g, **kw)


# ---------------------------------------------------------------- Table 3 with the sensor model
def test_table3_gyro_model_noise_free_quantised_within_15_mdeg():
    from lct_ff.sim.cases import mounting_record
    f, g = mounting_record(TABLE3_DEG, noise_scale=0.0)
    err = angle_errors_deg(reconstruct_mounting(f, g).angles_deg, TABLE3_DEG)
    # dynamics + 16-bit quantisation + saturation, no noise: Table 3's "15 mdeg or lower"
    assert np.max(np.abs(err)) <= 0.015
    assert np.max(np.abs(err)) < 0.001                       # measured 0.16 mdeg


def test_table3_gyro_model_error_with_paper_noise_shrinks_with_record_length():
    from lct_ff.sim.cases import mounting_record
    rms, per_angle = {}, {}
    for duration in (60.0, 240.0):
        e = []
        for s in range(8):
            f, g = mounting_record(TABLE3_DEG, duration_s=duration, noise_scale=1.0,
                                   rng=np.random.default_rng(s))
            e.append(angle_errors_deg(reconstruct_mounting(f, g).angles_deg, TABLE3_DEG))
        rms[duration] = np.sqrt(np.mean(np.square(e)))          # pooled over the angles
        per_angle[duration] = np.sqrt(np.mean(np.square(e), axis=0))
    # 4x the record: ∝ 1/sqrt(T) predicts 2x; 8 seeds x 3 angles (α, γ dominate) give each
    # pooled RMS to about ±20 %, the ratio to about ±30 %
    assert 1.4 < rms[60.0] / rms[240.0] < 2.9
    # paper noise, 60 s: α and γ are tens of mdeg (notes), β several times smaller (gimbal)
    a = per_angle[60.0]
    assert 0.01 < a[0] < 0.15 and a[1] < a[0] / 2


def test_mounting_matrix_composes_with_lambda_in_one_sense():
    """R_gyro_from_fsm has the sense of Λ (Eq 8): v_gyro = R v_fsm and R = Λ(q_gyro_from_fsm).

    Composed with the attitude of the FSM frame, it gives the attitude of the gyro frame, in
    matrix form and in Markley's quaternion product; both are checked against scipy, whose
    ``Rotation.from_matrix(R).as_quat()`` is the conjugate (the trap the name avoids).
    """
    from scipy.spatial.transform import Rotation

    from lct_ff.core.quaternion import (
        attitude_matrix,
        quat_angle,
        quat_conjugate,
        quat_from_rotvec,
        quat_multiply,
    )
    rng = np.random.default_rng(11)
    w3 = fsm_record()
    for angles in (TABLE3_DEG, rng.uniform(-170, 170, 3) * [1, 0.45, 1]):
        r_true = rotation_gyro_from_fsm(angles)
        res = reconstruct_mounting(w3[:, :2], w3 @ r_true.T)
        r_gf, q_gf = res.R_gyro_from_fsm, res.q_gyro_from_fsm
        # one sense: the matrix of the quaternion is the mounting matrix itself
        np.testing.assert_allclose(attitude_matrix(q_gf), r_gf, atol=1e-12)
        # scipy: Λ(q) = from_quat(q).as_matrix().T, so from_matrix(R) is the inverse rotation
        np.testing.assert_allclose(Rotation.from_quat(q_gf).as_matrix().T, r_gf, atol=1e-12)
        assert quat_angle(Rotation.from_matrix(r_gf).as_quat(), quat_conjugate(q_gf)) < 1e-12
        # a body rate seen by both: ω_gyro = R ω_fsm
        v_fsm = rng.normal(size=3)
        np.testing.assert_allclose(r_gf @ v_fsm, Rotation.from_matrix(r_gf).apply(v_fsm),
                                   atol=1e-12)
        # compose with the FSM frame's attitude in a reference frame (Λ_fsm←ref)
        q_fsm_ref = quat_from_rotvec(rng.normal(0.0, 1.0, 3))
        lam_gyro_ref = r_gf @ attitude_matrix(q_fsm_ref)
        q_gyro_ref = quat_multiply(q_gf, q_fsm_ref)                # Λ(q ⊗ p) = Λ(q) Λ(p)
        np.testing.assert_allclose(attitude_matrix(q_gyro_ref), lam_gyro_ref, atol=1e-12)
        # the same attitude from scipy alone: gyro axes are FSM axes turned by from_quat(q)ᵀ
        scipy_gyro_ref = (Rotation.from_quat(q_fsm_ref) * Rotation.from_matrix(r_gf).inv())
        np.testing.assert_allclose(scipy_gyro_ref.as_matrix().T, lam_gyro_ref, atol=1e-12)
        r_ref = rng.normal(size=3)
        np.testing.assert_allclose(lam_gyro_ref @ r_ref,
                                   r_gf @ Rotation.from_quat(q_fsm_ref).inv().apply(r_ref),
                                   atol=1e-12)


def test_nearest_rotation_refuses_a_reflection():
    with pytest.raises(LctFfError, match='reflection'):
        nearest_rotation(np.diag([1.0, 1.0, -1.0]) @ rotation_gyro_from_fsm([10, 20, 30]))
    with pytest.raises(LctFfError, match='proper rotation'):
        angles_of_gyro_from_fsm(np.diag([1.0, 1.0, -1.0]))
