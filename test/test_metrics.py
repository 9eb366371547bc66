"""Eq 20-22 metrics: closed forms, brute-force agreement, zero-order hold, windows, chunking."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lct_ff.core import quaternion as Q
from lct_ff.core.metrics import ErrorAccumulator, check_windows, error_vectors, evaluate
from lct_ff.errors import LctFfError

QT = Rotation.random(3000, random_state=1).as_quat()


@pytest.mark.parametrize('scale', [1e-7, 1e-4, 1e-2, 0.3, 1.5])
def test_error_vectors_match_the_reference_implementation(scale):
    rot = np.random.default_rng(2).normal(size=(QT.shape[0], 3)) * scale
    qe = Q.quat_multiply(Q.quat_from_rotvec(rot), QT)
    eps, alpha = error_vectors(qe, QT)
    np.testing.assert_allclose(eps, Q.small_angle_error_vector(qe, QT), rtol=0, atol=1e-15)
    # the atan2 form is exact at every angle; ours agrees to rounding of the operands
    ref = Q.pointing_error_angle_stable(qe, QT)
    np.testing.assert_allclose(alpha, ref, rtol=1e-9, atol=1e-15)
    # Eq 22 as printed (acos) agrees where acos is accurate: its error is ~1e-16/α rad
    big = ref > 1e-3
    np.testing.assert_allclose(alpha[big], Q.pointing_error_angle(qe, QT)[big], rtol=1e-9)


@pytest.mark.parametrize('axis,theta,eps_expected,alpha_expected', [
    ('x', 1e-3, [np.sin(1e-3), 0.0, 0.0], 1e-3),     # tilts the z boresight by θ
    ('y', 0.2, [0.0, np.sin(0.2), 0.0], 0.2),
    ('z', 0.05, [0.0, 0.0, np.sin(0.05)], 0.0),      # about the boresight: no pointing error
])
def test_constant_error_about_an_axis_has_closed_form_rmse(axis, theta, eps_expected,
                                                           alpha_expected):
    t = np.arange(1000) * 0.01
    # truth turning about the boresight only, so u_true stays the body z axis
    qt = Q.quat_from_rotvec(np.outer(np.sin(t), [0.0, 0.0, 0.3]))
    err = Rotation.from_euler(axis, theta).as_quat()
    qe = Q.quat_multiply(err, qt)     # Λ(q̂) = Λ(err) Λ(q): an error of θ about a body axis
    res = evaluate(t, qt, t, qe, {'all': (0.0, 10.0)})['all']
    np.testing.assert_allclose(res.rmse_eps_rad, eps_expected, atol=1e-15)
    assert res.rmse_alpha_rad == pytest.approx(alpha_expected, abs=1e-12)
    assert res.n == 1000


def _brute_force(t, qt, te, qe, a, b):
    j = np.searchsorted(te, t, side='right') - 1
    m = (t >= a) & (t < b) & (j >= 0)
    held = qe[j[m]]
    eps = Q.small_angle_error_vector(held, qt[m])
    alpha = Q.pointing_error_angle_stable(held, qt[m])
    rmse = np.sqrt((eps ** 2).mean(axis=0))
    return rmse, np.sqrt((alpha ** 2).mean()), m.sum()


@pytest.mark.parametrize('chunk', [7, 1000, 1 << 16])
def test_evaluate_equals_brute_force_with_zero_order_hold(chunk):
    rng = np.random.default_rng(5)
    t = np.arange(20000) * 1e-3
    qt = Q.quat_from_rotvec(np.outer(t, [0.05, -0.02, 0.01]))
    te = np.sort(rng.uniform(0.5, 20.0, 900))
    te[10] = t[1234]                                     # an estimate exactly on a truth time
    te.sort()
    qe = Q.quat_multiply(Q.quat_from_rotvec(1e-3 * rng.standard_normal((te.size, 3))),
                         Q.quat_from_rotvec(np.outer(te, [0.05, -0.02, 0.01])))
    windows = {'full': (0.0, 20.0), 'a': (0.0, 8.0), 'b': (8.0, 20.0), 'odd': (3.3331, 3.9)}
    res = evaluate(t, qt, te, qe, windows, chunk=chunk)
    for k, (a, b) in windows.items():
        rmse, ra, n = _brute_force(t, qt, te, qe, a, b)
        assert res[k].n == n                             # points before the first estimate
        np.testing.assert_allclose(res[k].rmse_eps_rad, rmse, rtol=1e-12)
        assert res[k].rmse_alpha_rad == pytest.approx(ra, rel=1e-9)
        assert res[k].rmse_eps_norm_rad == pytest.approx(np.linalg.norm(rmse), rel=1e-12)
    d = res['full'].to_dict()
    assert d['rmse_alpha_deg'] == pytest.approx(np.degrees(res['full'].rmse_alpha_rad))


def test_accumulator_is_independent_of_chunking():
    t = np.arange(5000) * 0.01
    qt = Q.quat_from_rotvec(np.outer(np.cos(t), [0.3, 0.1, -0.2]))
    qe = Q.quat_from_rotvec(np.outer(np.cos(t + 0.01), [0.3, 0.1, -0.2]))
    one = ErrorAccumulator({'w': (0.0, 50.0)})
    one.add(t, qt, qe)
    many = ErrorAccumulator({'w': (0.0, 50.0)})
    for a in range(0, 5000, 333):
        many.add(t[a:a + 333], qt[a:a + 333], qe[a:a + 333])
    r1, r2 = one.result()['w'], many.result()['w']
    np.testing.assert_allclose(r1.rmse_eps_rad, r2.rmse_eps_rad, rtol=1e-13)
    assert r1.rmse_alpha_rad == pytest.approx(r2.rmse_alpha_rad, rel=1e-13)


@pytest.mark.parametrize('windows,match', [
    ({}, 'non-empty'),
    ({'a': (1.0, 0.0)}, 'start < end'),
    ({'a': (0.0,)}, r'\[start_s, end_s\]'),
    ({'a': (0.0, float('nan'))}, 'finite'),
])
def test_bad_windows_are_named(windows, match):
    with pytest.raises(LctFfError, match=match):
        check_windows(windows)


def test_empty_window_is_an_error():
    t = np.arange(10.0)
    with pytest.raises(LctFfError, match="'late'"):
        evaluate(t, np.tile(Q.IDENTITY, (10, 1)), t, np.tile(Q.IDENTITY, (10, 1)),
                 {'late': (100.0, 200.0)})


def test_nan_estimates_before_the_first_update_are_left_out():
    # quaternion_propagation_batch returns NaN before the first ADCS update: those truth
    # points are not scored (and not counted), the rest is
    t = np.arange(100) * 0.01
    qt = Q.quat_from_rotvec(np.outer(t, [0.0, 0.1, 0.0]))
    qe = qt.copy()
    qe[:30] = np.nan
    qe[30:] = Q.quat_multiply(Rotation.from_euler('x', 1e-3).as_quat(), qt[30:])
    res = evaluate(t, qt, t, qe, {'all': (0.0, 1.0)})['all']
    assert res.n == 70
    assert res.rmse_eps_rad[0] == pytest.approx(np.sin(1e-3), rel=1e-12)
