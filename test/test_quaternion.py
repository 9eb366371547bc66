"""Quaternion algebra against scipy's Rotation (an independent implementation)."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lct_ff.core import quaternion as Q
from lct_ff.errors import LctFfError

RNG = np.random.default_rng(20261213)
QS = Rotation.random(500, random_state=7).as_quat()
PS = Rotation.random(500, random_state=8).as_quat()

EDGE = {
    'identity': np.array([0.0, 0.0, 0.0, 1.0]),
    'minus_identity': np.array([0.0, 0.0, 0.0, -1.0]),
    '180_x': np.array([1.0, 0.0, 0.0, 0.0]),
    '180_oblique': np.array([1.0, -2.0, 2.0, 0.0]) / 3.0,
    'tiny': Q.quat_from_rotvec([1e-10, -2e-10, 3e-10]),
    'gimbal_lock_pos': Q.quat_from_euler_321([0.3, np.pi / 2, 0.0]),
    'gimbal_lock_neg': Q.quat_from_euler_321([-0.7, -np.pi / 2, 0.0]),
}


def test_attitude_matrix_is_transpose_of_scipy_matrix():
    np.testing.assert_allclose(Q.attitude_matrix(QS),
                               np.swapaxes(Rotation.from_quat(QS).as_matrix(), -1, -2),
                               atol=1e-15)


def test_attitude_matrix_maps_reference_into_body():
    # a body rotated +90° about z sees the reference x axis along its own -y axis
    q = Rotation.from_euler('z', 90, degrees=True).as_quat()
    np.testing.assert_allclose(Q.attitude_matrix(q) @ [1.0, 0.0, 0.0], [0.0, -1.0, 0.0],
                               atol=1e-15)


def test_product_is_markley_composition():
    prod = Q.quat_multiply(QS, PS)
    np.testing.assert_allclose(Q.attitude_matrix(prod),
                               Q.attitude_matrix(QS) @ Q.attitude_matrix(PS), atol=1e-14)
    # Λ(q ⊗ p) = Λ(q)Λ(p) is the Hamilton product p ⊗_H q (scipy: R(p) * R(q))
    ham = (Rotation.from_quat(PS) * Rotation.from_quat(QS)).as_quat()
    assert Q.quat_equal(prod, ham, atol=1e-12)


def test_product_matrices_match_closed_form():
    q, p = QS[0], PS[0]
    np.testing.assert_allclose(Q.otimes_matrix(q) @ p, Q.quat_multiply(q, p), atol=1e-15)
    np.testing.assert_allclose(Q.odot_matrix(q) @ p, Q.quat_odot(q, p), atol=1e-15)
    np.testing.assert_allclose(Q.quat_odot(q, p), Q.quat_multiply(p, q), atol=1e-15)
    # Ξ and Ψ are the first three columns of [q⊙] and [q⊗] (Eq 28-31)
    np.testing.assert_array_equal(Q.xi_matrix(q), Q.odot_matrix(q)[:, :3])
    np.testing.assert_array_equal(Q.psi_matrix(q), Q.otimes_matrix(q)[:, :3])


def test_xi_matrix_printed_form_eq7():
    q1, q2, q3, q4 = 0.1, -0.2, 0.3, 0.9
    expected = [[q4, -q3, q2], [q3, q4, -q1], [-q2, q1, q4], [-q1, -q2, -q3]]
    np.testing.assert_array_equal(Q.xi_matrix([q1, q2, q3, q4]), expected)


def test_kinematics_equal_hamilton_body_rate():
    w = RNG.normal(size=3)
    q = QS[3]
    qdot = 0.5 * Q.xi_matrix(q) @ w
    # q ⊗_H [ω, 0] = [ω, 0] ⊗ q (Markley)
    np.testing.assert_allclose(qdot, 0.5 * Q.quat_multiply(np.r_[w, 0.0], q), atol=1e-15)


def test_rotvec_increment_matches_scipy_body_rotation():
    phi = RNG.normal(size=(200, 3))
    inc = Q.quat_from_rotvec(phi)
    np.testing.assert_allclose(Q.attitude_matrix(inc),
                               np.swapaxes(Rotation.from_rotvec(phi).as_matrix(), -1, -2),
                               atol=1e-14)
    inside = np.linalg.norm(phi, axis=1) < np.pi  # the rotation vector is unique there
    np.testing.assert_allclose(Q.quat_to_rotvec(inc[inside]), phi[inside], atol=1e-12)


def test_rotvec_roundtrip_and_small_angle_series():
    phi = np.array([[1e-9, 0, 0], [0, 2e-7, -1e-7], [0.1, 0.2, -0.3], [0, 0, 3.0]])
    np.testing.assert_allclose(Q.quat_to_rotvec(Q.quat_from_rotvec(phi)), phi, rtol=1e-12,
                               atol=1e-20)
    np.testing.assert_allclose(np.linalg.norm(Q.quat_from_rotvec(phi), axis=-1), 1.0,
                               atol=1e-15)


def test_euler_321_matches_scipy_zyx():
    np.testing.assert_allclose(Q.euler_321_from_quat(QS),
                               Rotation.from_quat(QS).as_euler('ZYX')[:, ::-1], atol=1e-12)


def test_euler_321_printed_quaternion_forms_eq9():
    q1, q2, q3, q4 = QS[:, 0], QS[:, 1], QS[:, 2], QS[:, 3]
    th = Q.euler_321_from_quat(QS)
    np.testing.assert_allclose(th[:, 0], np.arctan2(2 * (q2 * q3 + q1 * q4),
                                                    1 - 2 * (q1 ** 2 + q2 ** 2)), atol=1e-12)
    np.testing.assert_allclose(th[:, 1], np.arcsin(-2 * (q1 * q3 - q2 * q4)), atol=1e-12)
    np.testing.assert_allclose(th[:, 2], np.arctan2(2 * (q1 * q2 + q3 * q4),
                                                    1 - 2 * (q2 ** 2 + q3 ** 2)), atol=1e-12)


@pytest.mark.parametrize('name', sorted(EDGE))
def test_euler_roundtrip_reconstructs_attitude(name):
    q = EDGE[name]
    assert Q.quat_equal(Q.quat_from_euler_321(Q.euler_321_from_quat(q)), q, atol=1e-7)


def test_gimbal_lock_reports_combined_angle():
    th = Q.euler_321_from_quat(Q.quat_from_euler_321([0.2, np.pi / 2, 0.5]))
    assert th[1] == pytest.approx(np.pi / 2, abs=1e-7)
    assert th[2] == 0.0
    assert th[0] == pytest.approx(0.2 - 0.5, abs=1e-7)  # θx − θz is what is observable


@pytest.mark.parametrize('name', sorted(EDGE))
def test_sign_invariance(name):
    q = EDGE[name]
    np.testing.assert_allclose(Q.attitude_matrix(q), Q.attitude_matrix(-q), atol=0)
    assert Q.quat_equal(q, -q, atol=0)
    np.testing.assert_allclose(Q.small_angle_error_vector(q, -q), 0.0, atol=1e-15)
    assert Q.pointing_error_angle_stable(-q, q) == pytest.approx(0.0, abs=1e-15)


def test_attitude_error_matrix_and_vector_eq20():
    small = Q.quat_from_rotvec(RNG.normal(scale=1e-3, size=(100, 3)))
    q_true = QS[:100]
    q_est = Q.quat_multiply(small, q_true)
    lam = Q.attitude_error_matrix(q_est, q_true)
    eps = Q.small_angle_error_vector(q_est, q_true)
    np.testing.assert_allclose(eps, np.stack([lam[:, 1, 2], lam[:, 2, 0], lam[:, 0, 1]], -1),
                               atol=1e-15)
    # for small errors ε is the rotation vector from truth to estimate (to second order)
    np.testing.assert_allclose(eps, Q.quat_to_rotvec(small), atol=1e-5)


def test_pointing_error_eq21_22():
    q_true = QS[:100]
    u = Q.boresight_body(q_true)
    axis = np.cross(u, [1.0, 0.0, 0.0])
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    # body tilted 0.01 rad about a body axis perpendicular to the boresight
    q_est = Q.quat_multiply(Q.quat_from_rotvec(0.01 * axis), q_true)
    np.testing.assert_allclose(Q.pointing_error_angle(q_est, q_true), 0.01, atol=1e-9)
    np.testing.assert_allclose(Q.pointing_error_angle_stable(q_est, q_true), 0.01, atol=1e-14)
    # a roll about the boresight (in the body: u) does not move the pointing direction
    spin_about_u = Q.quat_multiply(Q.quat_from_rotvec(0.5 * u[0]), q_true[0])
    assert Q.pointing_error_angle_stable(spin_about_u, q_true[0]) == pytest.approx(0, abs=1e-14)


def test_pointing_error_180_degrees():
    q = EDGE['identity']
    flipped = EDGE['180_x']
    assert Q.pointing_error_angle(flipped, q) == pytest.approx(np.pi, abs=1e-12)
    assert Q.pointing_error_angle_stable(flipped, q) == pytest.approx(np.pi, abs=1e-12)
    assert Q.quat_angle(flipped, q) == pytest.approx(np.pi, abs=1e-15)


def test_matrix_to_quaternion_roundtrip_and_reflection_refused():
    np.testing.assert_allclose(
        Q.quat_from_attitude_matrix(Q.attitude_matrix(QS)), Q.quat_canonical(QS), atol=1e-12)
    with pytest.raises(LctFfError, match='proper rotation'):
        Q.quat_from_attitude_matrix(np.diag([1.0, 1.0, -1.0]))


def test_batch_equals_per_sample():
    batch = Q.small_angle_error_vector(QS[:20], PS[:20])
    per = np.array([Q.small_angle_error_vector(a, b) for a, b in zip(QS[:20], PS[:20])])
    np.testing.assert_array_equal(batch, per)
    batch = Q.euler_321_from_quat(QS[:20])
    per = np.array([Q.euler_321_from_quat(a) for a in QS[:20]])
    np.testing.assert_array_equal(batch, per)


@pytest.mark.parametrize('bad, match', [
    ([0.0, 0.0, 1.0], r'shape \(\.\.\., 4\)'),
    ([np.nan, 0.0, 0.0, 1.0], 'finite'),
    ([0.0, 0.0, np.inf, 1.0], 'finite'),
    ([0.0, 0.0, 0.0, 0.0], 'zero norm'),
    ([0.0, 0.0, 0.0, 2.0], 'unit quaternion.*norm 2'),
])
def test_bad_quaternions_raise_clear_errors(bad, match):
    with pytest.raises(LctFfError, match=match):
        Q.attitude_matrix(bad)
    with pytest.raises(ValueError):  # the project error is a ValueError
        Q.euler_321_from_quat(bad)


def test_bad_entry_in_batch_names_index():
    qs = QS[:10].copy()
    qs[7, 2] = np.nan
    with pytest.raises(LctFfError, match=r'index \(7,\)'):
        Q.small_angle_error_vector(qs, PS[:10])


def test_normalize_and_algebra_on_non_unit():
    q = np.array([0.0, 0.0, 0.0, 2.0])
    np.testing.assert_array_equal(Q.quat_normalize(q), [0, 0, 0, 1.0])
    np.testing.assert_allclose(Q.quat_multiply(q, Q.quat_inverse(q)), [0, 0, 0, 1.0])
    with pytest.raises(LctFfError, match='zero norm'):
        Q.quat_normalize([0.0, 0.0, 0.0, 0.0])
