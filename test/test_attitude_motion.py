"""The rate model's settings from the ADCS attitudes (when the gyro sees no motion above its
noise): the walk and jitter terms of the attitude second differences
(:func:`lct_ff.core.tuning.motion_from_attitudes`), their use by ``identify_estimator``, and the
jitter's place in the MEKF (its ADCS ``R`` and its published covariance)."""
import numpy as np
import pytest

from lct_ff.core.mekf import Mekf
from lct_ff.core.mekf_batch import mekf_batch
from lct_ff.core.mekf_config import MekfConfig
from lct_ff.core.quaternion import quat_from_rotvec, quat_multiply
from lct_ff.core.tuning import (
    DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3,
    identify_estimator,
    motion_from_attitudes,
)
from lct_ff.errors import LctFfError

DEG = np.pi / 180.0
NOISE = 0.0005 * DEG          # the bench's ADCS knowledge noise


def _fixes(rng, k, qa, jitter_rad, noise_rad=NOISE, sub=50):
    """``k`` fixes 1 s apart of a random-walk rate (PSD ``qa``) plus white attitude jitter
    and knowledge noise; each interval's rotation is the exact integral of the rate on a
    ``sub``-step grid."""
    dt = 1.0 / sub
    w = np.cumsum(rng.normal(0.0, np.sqrt(qa * dt), ((k - 1) * sub, 3)), axis=0)
    delta = w.reshape(k - 1, sub, 3).sum(axis=1) * dt
    q = np.empty((k, 4))
    q[0] = (0.0, 0.0, 0.0, 1.0)
    for i in range(k - 1):
        q[i + 1] = quat_multiply(quat_from_rotvec(delta[i]), q[i])
    err = rng.normal(0.0, 1.0, (k, 3)) * np.hypot(jitter_rad, noise_rad)
    return np.arange(k, dtype=float), quat_multiply(quat_from_rotvec(err), q)


@pytest.mark.parametrize('qa, jitter_deg', [(1e-7, 0.0), (1e-8, 0.002), (0.0, 0.003)])
def test_walk_and_jitter_are_told_apart(qa, jitter_deg):
    """3000 fixes: the walk's q_α within 12 % and the jitter's σ within 12 % (each D_m from
    3000 squared differences: a relative spread of ~4-6 %); a term that is absent comes out
    below a tenth of the other's share of D_1."""
    t, q = _fixes(np.random.default_rng(5), 3000, qa, jitter_deg * DEG)
    qa_f, jit_f = motion_from_attitudes(t, q, NOISE)
    c1 = 2.0 / 3.0
    if qa > 0:
        assert qa_f == pytest.approx(qa, rel=0.12)
    else:
        assert qa_f * c1 < 0.1 * 6 * jit_f
    if jitter_deg > 0:
        assert np.sqrt(jit_f) == pytest.approx(jitter_deg * DEG, rel=0.12)
    else:
        assert 6 * jit_f < 0.1 * qa_f * c1


def test_no_motion_gives_nothing_above_the_fixes_errors():
    t, q = _fixes(np.random.default_rng(2), 2000, 0.0, 0.0)
    qa_f, jit_f = motion_from_attitudes(t, q, NOISE)
    # the knowledge noise is removed: what is left is its sampling spread (~3 % of 6 σ_a²)
    assert qa_f * 2.0 / 3.0 < 0.05 * 6 * NOISE ** 2
    assert jit_f < 0.05 * NOISE ** 2


@pytest.mark.parametrize('t, q, noise, match', [
    (np.arange(5.0), np.tile([0, 0, 0, 1.0], (5, 1)), NOISE, 'K >= 8'),
    (np.array([0, 1, 2, 2, 3, 4, 5, 6, 7.0]), np.tile([0, 0, 0, 1.0], (9, 1)), NOISE,
     'must increase'),
    (np.arange(9.0), np.tile([0, 0, 0, 1.0], (9, 1)), -1.0, '>= 0'),
    (np.arange(9.0), np.full((9, 4), np.nan), NOISE, 'non-finite'),
])
def test_bad_fixes_are_named(t, q, noise, match):
    with pytest.raises(LctFfError, match=match):
        motion_from_attitudes(t, q, noise)


def test_identify_estimator_takes_the_attitudes_only_when_the_gyro_sees_nothing():
    """White gyro noise alone (no motion above it): q_α and the jitter from the attitudes,
    said in the note; without attitudes the neutral q_α. A gyro that sees motion keeps its own
    q_α whatever the attitudes say."""
    rng = np.random.default_rng(3)
    tg = np.arange(0.0, 100.0, 0.005)
    noise = rng.normal(0.0, 0.02 * DEG * np.sqrt(200.0), (tg.size, 3))
    t, q = _fixes(np.random.default_rng(4), 101, 1e-8, 0.002 * DEG)
    fit = motion_from_attitudes(t, q, NOISE)
    a = identify_estimator(tg, noise, attitudes=(t, q, NOISE, 0.0))
    assert a.angular_accel_psd_rad2_s3 == fit[0]
    assert a.attitude_jitter_rad == np.sqrt(fit[1])
    assert 'ADCS attitudes' in a.note
    b = identify_estimator(tg, noise)
    assert b.angular_accel_psd_rad2_s3 == DEFAULT_ANGULAR_ACCEL_PSD_RAD2_S3
    assert b.attitude_jitter_rad == 0.0
    moving = noise + 0.05 * DEG * np.sin(2 * np.pi * 0.3 * tg)[:, None]
    c = identify_estimator(tg, moving, attitudes=(t, q, NOISE, 0.0))
    assert c.angular_accel_psd_rad2_s3 == identify_estimator(tg, moving).angular_accel_psd_rad2_s3
    assert c.attitude_jitter_rad == 0.0 and c.note == 'identified'


def test_the_jitter_is_in_the_adcs_noise_and_the_published_covariance():
    """A filter with attitude jitter σ_w is the filter whose ADCS noise is √(σ_a² + σ_w²)
    (the same estimates and covariance, to the rounding of σ_a² + σ_w² against the square of
    its square root), and publishes that covariance plus
    σ_w² I, per sample and in the batch form."""
    rng = np.random.default_rng(9)
    t = np.arange(0.0, 20.0, 0.005)
    w = rng.normal(0.0, 0.02 * DEG * np.sqrt(200.0), (t.size, 3)) + 0.01 * DEG
    ta = np.arange(1.0, 20.0, 1.0)
    qa = quat_from_rotvec(rng.normal(0.0, 0.001 * DEG, (ta.size, 3)))
    sw = 0.003 * DEG
    base = dict(rate_states=True, angular_accel_psd_rad2_s3=1e-8, adcs_latency_s=0.2)
    a = MekfConfig(attitude_jitter_rad=sw, **base)
    b = MekfConfig(adcs_noise_rad=np.hypot(MekfConfig().adcs_noise_rad, sw), **base)
    fa, fb = Mekf(a), Mekf(b)
    k = 0
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            fa.update(ta[k], qa[k])
            fb.update(ta[k], qa[k])
            k += 1
        ra, rb = fa.propagate(t[i], w[i]), fb.propagate(t[i], w[i])
        if ra is not None:
            assert np.allclose(ra, rb, rtol=0, atol=1e-15)
    assert np.allclose(fa.covariance, fb.covariance, rtol=1e-9, atol=0)
    assert np.allclose(fa.attitude_covariance_rad2 - fb.attitude_covariance_rad2,
                       sw * sw * np.eye(3), rtol=0, atol=1e-9 * sw * sw)
    ba, bb = mekf_batch(t, w, ta, qa, a), mekf_batch(t, w, ta, qa, b)
    ok = np.isfinite(ba.attitude_cov_rad2[:, 0, 0])
    assert np.allclose(ba.q[ok], bb.q[ok], rtol=0, atol=1e-15)
    assert np.array_equal(ba.attitude_cov_rad2[-1], fa.attitude_covariance_rad2)
    assert np.allclose(ba.attitude_cov_rad2[ok] - bb.attitude_cov_rad2[ok], sw * sw * np.eye(3),
                       rtol=0, atol=1e-9 * sw * sw)


def test_attitude_jitter_must_not_be_negative():
    with pytest.raises(LctFfError, match='attitude_jitter_rad'):
        MekfConfig(attitude_jitter_rad=-1e-6)


def test_calibrate_estimator_takes_the_adcs_attitudes_of_a_bag(tmp_path):
    """``lct-ff calibrate estimator BAG -o F`` on a bag whose gyro shows only its noise: the
    q_α and jitter identify_estimator finds with the bag's ADCS attitudes, written as node
    parameters the node's parameter mapping takes."""
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.serialization import serialize_message
    import yaml

    from lct_ff.bag.writer import BagWriter
    from lct_ff.cli import main
    from lct_ff.core.mekf_config import config_from_parameters
    rng = np.random.default_rng(8)
    tg = np.arange(0.0, 70.0, 0.005)
    w = rng.normal(0.0, 0.02 * DEG * np.sqrt(200.0), (tg.size, 3))
    ta, qa = _fixes(np.random.default_rng(6), 70, 1e-8, 0.002 * DEG)
    path = tmp_path / 'b'

    def stamp(m, ti):
        t_ns = 10**12 + int(round(ti * 1e9))
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
        return t_ns

    with BagWriter(path) as wr:
        wr.add_topic('/gyro/rate', 'geometry_msgs/msg/Vector3Stamped')
        wr.add_topic('/adcs/attitude', 'geometry_msgs/msg/QuaternionStamped')
        for ti, wi in zip(tg, w):
            m = Vector3Stamped()
            t_ns = stamp(m, ti)
            m.vector.x, m.vector.y, m.vector.z = (float(x) for x in wi)
            wr.write('/gyro/rate', serialize_message(m), t_ns, t_ns)
        for ti, qi in zip(ta, qa):
            m = QuaternionStamped()
            t_ns = stamp(m, ti)
            m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = (float(x)
                                                                             for x in qi)
            wr.write('/adcs/attitude', serialize_message(m), t_ns, t_ns)
    out = tmp_path / 'est.yaml'
    assert main(['calibrate', 'estimator', str(path), '-o', str(out)]) == 0
    got = yaml.safe_load(out.read_text())['attitude_propagator']['ros__parameters']
    ref = identify_estimator(np.round(tg * 1e9) * 1e-9, w,
                             attitudes=(np.round(ta * 1e9) * 1e-9, qa, NOISE, 0.0))
    assert 'ADCS attitudes' in ref.note and ref.attitude_jitter_rad > 0
    np.testing.assert_allclose(got['mekf_angular_accel_psd_rad2_s3'],
                               ref.angular_accel_psd_rad2_s3, rtol=1e-6)
    np.testing.assert_allclose(got['mekf_attitude_jitter_rad'], ref.attitude_jitter_rad,
                               rtol=1e-6)
    cfg = config_from_parameters(dict(got, method='mekf_rate'))
    assert cfg.attitude_jitter_rad == got['mekf_attitude_jitter_rad']


@pytest.mark.parametrize('model', ['random_walk', 'harmonic'])
def test_online_identification_takes_the_fixes_when_the_gyro_sees_nothing(model):
    """The online filter (rate model, ``identify_online``): while its gyro window holds only
    white noise, the q_α and jitter of its last update are ``motion_from_attitudes`` of the
    ADCS fixes of that window (exactly: the same fixes, the unit quaternions the filter
    fuses), said in ``identification``, and the jitter is in the published covariance; once
    the whole window moves, the gyro rule's q_α with the configured jitter again. The batch
    form gives the same track. The harmonic model's walk (no line in white noise) does the
    same and says it after the line search's note."""
    from lct_ff.core.mekf import _unit4
    from lct_ff.core.spectral import motion_statistics
    from lct_ff.core.tuning import angular_accel_psd_for
    rng = np.random.default_rng(11)
    dt = 0.01
    t = np.arange(8000) * dt                                # 80 s at 100 Hz
    w = rng.normal(0.0, 0.02 * DEG / np.sqrt(dt), (t.size, 3))
    w[t >= 45.0] += 0.05 * DEG * np.sin(2 * np.pi * 0.3 * t[t >= 45.0])[:, None]
    ta, qa = _fixes(np.random.default_rng(12), 80, 1e-8, 0.002 * DEG)
    ta = ta + 0.5025                                        # between gyro samples
    qa = np.array([_unit4(tuple(float(x) for x in r)) for r in qa])
    sw0 = 0.001 * DEG                                       # a user's configured jitter
    cfg = MekfConfig(rate_states=True, rate_model=model, adcs_latency_s=0.0,
                     attitude_jitter_rad=sw0)
    f = Mekf(cfg)
    seen, out, k = {}, np.full((t.size, 4), np.nan), 0
    cov = np.full((t.size, 3, 3), np.nan)
    for i in range(t.size):
        while k < ta.size and ta[k] <= t[i]:
            f.update(ta[k], qa[k])
            k += 1
        r = f.propagate(t[i], w[i])
        if r is not None:
            out[i], cov[i] = r, f.attitude_covariance_rad2
        if k and k - 1 not in seen:                         # the update of fix k-1 applied
            seen[k - 1] = (i, f.angular_accel_psd_rad2_s3, f.attitude_jitter_rad,
                           f.identification, f.attitude_covariance_rad2 - f.covariance[:3, :3])
    W = cfg.harmonic_window_s

    def window(j):                     # the gyro samples the retune at fix j saw
        i = seen[j][0]
        lo = int(np.argmax(t[:i + 1] >= t[i] - W))
        return i, lo
    # fix 44 (t = 44.5 s): the window [12.5, 44.5] s holds no gyro motion
    i, lo = window(44)
    sel = (ta >= t[lo]) & (ta <= ta[44])
    assert sel.sum() == 32
    qa_fix, jit_fix = motion_from_attitudes(ta[sel], qa[sel], cfg.adcs_noise_rad, 0.0)
    _, got_qa, got_sw, note, extra = seen[44]
    assert qa_fix > 0 and jit_fix > 0
    assert got_qa == qa_fix and got_sw == np.sqrt(jit_fix)
    said = 'identified from the ADCS attitudes (no motion above the gyro noise)'
    assert note == (said if model == 'random_walk'
                    else f'no significant line: rate-state model; walk {said}')
    assert np.allclose(extra, jit_fix * np.eye(3), rtol=0, atol=1e-12 * jit_fix)
    # fix 79 (t = 79.5 s): the window [47.5, 79.5] s moves: the gyro rule, configured jitter
    i, lo = window(79)
    st = motion_statistics(w[lo:i + 1], (t[i] - t[lo]) / (i - lo))
    assert st.accel_rms_rad_s2 > 0
    _, got_qa, got_sw, note, _ = seen[79]
    assert got_qa == angular_accel_psd_for(st.accel_rms_rad_s2, st.jerk_rms_rad_s3)
    assert got_sw == sw0
    assert note == 'identified' if model == 'random_walk' else 'ADCS' not in note
    tr = mekf_batch(t, w, ta, qa, cfg)
    ok = np.isfinite(out[:, 0])
    assert ok.sum() > 7900 and np.array_equal(tr.q[ok], out[ok])
    assert np.array_equal(tr.attitude_cov_rad2[ok], cov[ok])
