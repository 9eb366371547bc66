"""attitude_propagator with ``method: mekf``: the node's attitude and covariance topics equal
the core MEKF fed with the same stamps, in a real node process over Fast DDS."""
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseWithCovarianceStamped, QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext, write_params

from lct_ff.core.mekf import Mekf, covariance_in_reference_axes
from lct_ff.core.mekf_config import MekfConfig, config_from_parameters
from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.ros import convert
from lct_ff.ros.qos import ADCS_QOS, STREAM_QOS

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000          # 1000 s: synthetic stamps
DT = 5_000_000                  # 200 Hz
DEG = np.pi / 180.0


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('mekf_probe')
    yield ctx
    ctx.close()


def _feed_paced(ros, node_name, pub_adcs, pub_gyro, ref, adcs, w, att, value=lambda q: q):
    """Feed gyro samples ``w`` (one per DT from T0) and the ADCS updates ``adcs`` ({sample
    index: quaternion}) to the node and to the reference filter ``ref``; returns {stamp:
    value(q)} of the reference's estimates.

    The two topics are separate streams: the first update goes first and is seen by the node
    (its diagnostics count it) before any gyro sample, as the reference has it. Paced in
    bursts of 100 samples, each waited for on ``att`` (the node's /lct/attitude): the
    estimator's gyro queue is 500 deep by design (a longer burst would drop samples before the
    node sees them).
    """
    expected = {}
    pub_adcs.publish(convert.quaternion_stamped(T0, adcs[0], 'hexapod'))
    ref.update(0.0, adcs[0])

    def adcs_seen():
        st = ros.diagnostics(node_name)
        return st is not None and int(st['values'].get('count/adcs/attitude', 0)) >= 1
    ros.wait(adcs_seen, 15.0, 'the first ADCS update counted by the node')
    for k in range(len(w)):
        t = T0 + k * DT
        if k in adcs and k > 0:
            pub_adcs.publish(convert.quaternion_stamped(t, adcs[k], 'hexapod'))
            ref.update((t - T0) * 1e-9, adcs[k])
        pub_gyro.publish(convert.vector3_stamped(t, w[k], 'lct_body'))
        q = ref.propagate((t - T0) * 1e-9, w[k])
        if q is not None:
            expected[t] = value(q)
        if (k + 1) % 100 == 0:
            ros.wait(lambda t=t: any(convert.stamp_to_ns(m.header.stamp) == t for m in att),
                     30.0, f'the attitude of gyro sample {k}')
    return expected


def _wire(ros, ns: str, adcs_matches: int):
    """The probe's side of a namespaced propagator: its ``/lct/attitude`` (received into the
    returned list), publishers to its ADCS and gyro topics, all matched (``adcs_matches``: the
    node's live and start-up history subscriptions, or the live one alone), and /diagnostics.
    Returns ``(attitudes, pub_adcs, pub_gyro)``."""
    att = []
    sub_att = ros.node.create_subscription(QuaternionStamped, f'/{ns}/lct/attitude', att.append,
                                           STREAM_QOS)
    pub_adcs = ros.publisher(QuaternionStamped, f'/{ns}/adcs/attitude', ADCS_QOS)
    pub_gyro = ros.publisher(Vector3Stamped, f'/{ns}/gyro/rate')
    ros.wait_matched(pub_adcs, adcs_matches, 30.0)
    ros.wait_matched(pub_gyro, 1, 30.0)
    ros.wait(lambda: sub_att.get_publisher_count() >= 1, 30.0, 'attitude publisher matched')
    ros.subscribe(DiagnosticArray, '/diagnostics')
    return att, pub_adcs, pub_gyro


def test_mekf_node_publishes_the_core_estimate_and_its_covariance(ros, tmp_path):
    latency = 0.1
    params = write_params(tmp_path, {'attitude_propagator': {
        'method': 'mekf', 'mekf_adcs_latency_s': latency, 'covariance_every_n': 1}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path)
    try:
        att, cov = [], []
        sub_att = ros.node.create_subscription(QuaternionStamped, '/lct/attitude', att.append,
                                               STREAM_QOS)
        sub_cov = ros.node.create_subscription(PoseWithCovarianceStamped,
                                               '/lct/attitude_covariance', cov.append, STREAM_QOS)
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        pub_gyro = ros.publisher(Vector3Stamped, '/gyro/rate')
        ros.wait_matched(pub_adcs, 2, 30.0)   # live and start-up history subscriptions
        ros.wait_matched(pub_gyro, 1, 30.0)
        ros.wait(lambda: sub_att.get_publisher_count() >= 1 and sub_cov.get_publisher_count() >= 1,
                 30.0, 'attitude and covariance publishers matched')
        rng = np.random.default_rng(0)
        rate = np.array([0.01, -0.02, 0.015])
        n = 700
        w = rate + rng.normal(0, 0.005, (n, 3))
        adcs = {k: quat_from_rotvec(rate * (k * DT * 1e-9 - latency)) for k in (0, 220, 420)}
        ref = Mekf(MekfConfig(arw_rad_per_sqrt_s=0.02 * DEG,
                              bias_rw_rad_per_s_sqrt_s=1e-3 * DEG,
                              adcs_noise_rad=0.0005 * DEG, adcs_latency_s=latency,
                              initial_bias_sigma_rad_s=0.5 * DEG))
        ros.subscribe(DiagnosticArray, '/diagnostics')
        expected = _feed_paced(
            ros, 'attitude_propagator', pub_adcs, pub_gyro, ref, adcs, w, att,
            lambda q: (q, covariance_in_reference_axes(q, ref.attitude_covariance_rad2)))
        ros.wait(lambda: any(convert.stamp_to_ns(m.header.stamp) == T0 + (n - 1) * DT
                             for m in cov), 30.0, 'the last covariance')
        # after the last update and its re-propagation the outputs depend on the stamps only
        # (not on how the two topics interleaved on the way): they equal the core's exactly
        late = T0 + 450 * DT
        got_q = {convert.stamp_to_ns(m.header.stamp): m for m in att}
        got_c = {convert.stamp_to_ns(m.header.stamp): m for m in cov}
        stamps = [t for t in expected if t >= late]
        assert len(stamps) == n - 450 and all(t in got_q and t in got_c for t in stamps)
        for t in stamps:
            q_ref, c_ref = expected[t]
            _, q_att = convert.quaternion_from_msg(got_q[t])
            t_c, q_c, c = convert.pose_covariance_from_msg(got_c[t])
            np.testing.assert_allclose(q_att, q_ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(q_c, q_ref, rtol=0, atol=1e-12)
            np.testing.assert_allclose(c, c_ref, rtol=1e-9, atol=1e-24)
        m = got_c[stamps[-1]]
        full = np.asarray(m.pose.covariance).reshape(6, 6)
        assert np.all(full[:3, :] == 0) and np.all(full[:, :3] == 0)   # position: unused
        assert m.header.frame_id == 'lct_body'
        # the covariance says something: 0.5 mdeg ADCS, 0.1 s + up to 1 s on the gyro
        sigma_deg = np.degrees(np.sqrt(np.diag(full)[3:]))
        assert np.all((sigma_deg > 1e-4) & (sigma_deg < 0.05)), sigma_deg
    finally:
        assert node.stop() == 0, node.output()


def test_mekf_rate_node_keeps_the_samples_an_adcs_update_overtook(ros, tmp_path):
    """method: mekf_rate, with an ADCS update that arrives before the gyro samples stamped
    before it (the gyro driver catching up after a stall): every sample still gets its
    attitude, equal to the core's, and none is skipped (the node once dropped them); so does
    a sample that came before the first update of its own stamp."""
    params = write_params(tmp_path, {'/overtook/attitude_propagator': {
        'method': 'mekf_rate', 'mekf_angular_accel_psd_rad2_s3': 1e-6,
        'covariance_every_n': 0}})
    # in a namespace of its own: the node of the test before (same name, same topics) may
    # still be in the discovery data, and a publisher matched to it would lose the first
    # samples to the new one
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path,
                       ros_args=['-r', '__ns:=/overtook'])
    name = 'overtook/attitude_propagator'
    try:
        att, pub_adcs, pub_gyro = _wire(ros, 'overtook', 2)
        rng = np.random.default_rng(1)
        rate = np.array([0.01, -0.02, 0.015])
        n = 400
        w = rate + rng.normal(0, 0.005, (n, 3))
        ref = Mekf(MekfConfig(arw_rad_per_sqrt_s=0.02 * DEG,
                              bias_rw_rad_per_s_sqrt_s=1e-3 * DEG,
                              adcs_noise_rad=0.0005 * DEG, initial_bias_sigma_rad_s=0.5 * DEG,
                              rate_states=True, angular_accel_psd_rad2_s3=1e-6))

        def adcs_count(k):
            def seen():
                st = ros.diagnostics(name)
                return st is not None and int(st['values'].get('count/adcs/attitude', 0)) >= k
            return seen
        expected = {}

        def gyro(k):
            t = T0 + k * DT
            pub_gyro.publish(convert.vector3_stamped(t, w[k], 'lct_body'))
            q = ref.propagate((t - T0) * 1e-9, w[k])
            if q is not None:
                expected[t] = q
        # gyro sample 0 before the first update of its own stamp: its estimate is published
        # when the update comes (the node once lost it)
        gyro(0)
        ros.wait(lambda: int((ros.diagnostics(name) or {}).get(
            'values', {}).get('count/gyro/rate', 0)) >= 1, 15.0, 'gyro sample 0 counted')
        pub_adcs.publish(convert.quaternion_stamped(T0, quat_from_rotvec(0 * rate), 'hexapod'))
        ref.update(0.0, quat_from_rotvec(0 * rate))
        expected[T0] = ref.attitude
        ros.wait(adcs_count(1), 15.0, 'the first ADCS update counted by the node')
        for k in range(1, 100):
            gyro(k)
        ros.wait(lambda: any(convert.stamp_to_ns(m.header.stamp) == T0 + 99 * DT for m in att),
                 30.0, 'the attitude of gyro sample 99')
        # the update stamped at sample 300 overtakes the samples 100 ... 299
        q300 = quat_from_rotvec(rate * 300 * DT * 1e-9)
        pub_adcs.publish(convert.quaternion_stamped(T0 + 300 * DT, q300, 'hexapod'))
        ref.update(300 * DT * 1e-9, q300)
        ros.wait(adcs_count(2), 15.0, 'the second ADCS update counted by the node')
        for k in range(100, n):
            gyro(k)
            if (k + 1) % 100 == 0:
                ros.wait(lambda t=T0 + k * DT: any(convert.stamp_to_ns(m.header.stamp) == t
                                                   for m in att), 30.0, f'sample {k}')
        got = {convert.stamp_to_ns(m.header.stamp): m for m in att}
        assert len(expected) == n and sorted(got) == sorted(expected)
        for t, q_ref in expected.items():
            _, q = convert.quaternion_from_msg(got[t])
            np.testing.assert_allclose(q, q_ref, rtol=0, atol=1e-12)
        ros.wait(lambda: (ros.diagnostics(name) or {}).get('values', {}).get(
            'skipped_before_reset') == '0' and int(ros.diagnostics(name)[
                'values'].get('mekf/updates', 0)) == 2, 15.0, 'diagnostics: 2 updates, 0 skipped')
    finally:
        assert node.stop() == 0, node.output()


def test_mekf_harmonic_node_equals_the_core_filter(ros, tmp_path):
    """method: mekf_harmonic in a node process: /lct/attitude equals the core filter fed with
    the same stamps, through the identification (a 2-5 Hz band and a 4 s window, so that the
    short synthetic record fills it by the last update, which finds the three lines)."""
    latency = 0.1
    harm = {'mekf_harmonic_band_hz': [2.0, 5.0], 'mekf_harmonic_window_s': 4.0,
            'mekf_harmonic_coherence_s': 2.0, 'mekf_harmonic_rate_sigma_rad_s': 0.01}
    params = write_params(tmp_path, {'/harmonic/attitude_propagator': {
        'method': 'mekf_harmonic', 'mekf_adcs_latency_s': latency, 'covariance_every_n': 0,
        **harm}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path,
                       ros_args=['-r', '__ns:=/harmonic'])
    name = 'harmonic/attitude_propagator'
    try:
        att, pub_adcs, pub_gyro = _wire(ros, 'harmonic', 1)
        rng = np.random.default_rng(2)
        n = 900
        t_s = np.arange(n) * DT * 1e-9
        w_true = 0.01 * np.column_stack([np.sin(2 * np.pi * 3.1 * t_s),
                                         np.sin(2 * np.pi * 2.6 * t_s + 1.0),
                                         np.sin(2 * np.pi * 4.2 * t_s + 2.0)])
        w = w_true + rng.normal(0, 0.005, (n, 3))
        ang = np.cumsum(w_true, axis=0) * DT * 1e-9
        adcs = {k: quat_from_rotvec(ang[max(k - 20, 0)]) for k in (0, 220, 420, 620, 820)}
        cfg = config_from_parameters({'method': 'mekf_harmonic', 'mekf_adcs_latency_s': latency,
                                      'mekf_bias_rw_rad_per_s_sqrt_s': 1e-3 * DEG,
                                      'mekf_initial_bias_sigma_rad_s': 0.5 * DEG, **harm})
        ref = Mekf(cfg)
        expected = _feed_paced(ros, name, pub_adcs, pub_gyro, ref, adcs, w, att)
        assert ref.retunes == 4              # every update after the first (too little data
        #                                      until the last)
        np.testing.assert_allclose(np.nanmax(ref.frequencies_hz, axis=1), [3.1, 2.6, 4.2],
                                   atol=0.05)
        late = T0 + 850 * DT
        got = {convert.stamp_to_ns(m.header.stamp): m for m in att}
        stamps = [t for t in expected if t >= late]
        assert len(stamps) == n - 850 and all(t in got for t in stamps)
        for t in stamps:
            _, q = convert.quaternion_from_msg(got[t])
            np.testing.assert_allclose(q, expected[t], rtol=0, atol=1e-12)
    finally:
        assert node.stop() == 0, node.output()


def test_mekf_rate_node_identifies_from_the_adcs_fixes(ros, tmp_path):
    """method: mekf_rate with the online identification, a gyro that reads nothing (no
    motion above any noise) and ADCS fixes at 8 Hz that move: the node's /diagnostics carry
    the core filter's note (identified from the ADCS attitudes) and its q_α and jitter (to
    the 6 digits /diagnostics prints), and /lct/attitude equals the core's."""
    win = {'mekf_harmonic_window_s': 4.0}
    params = write_params(tmp_path, {'/fixes/attitude_propagator': {
        'method': 'mekf_rate', 'covariance_every_n': 0, **win}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path,
                       ros_args=['-r', '__ns:=/fixes'])
    name = 'fixes/attitude_propagator'
    try:
        att, pub_adcs, pub_gyro = _wire(ros, 'fixes', 1)
        rng = np.random.default_rng(4)
        n = 1000                                        # 5 s at 200 Hz
        w = np.zeros((n, 3))
        ang = np.cumsum(rng.normal(0.0, 0.002 * DEG, (n // 25, 3)), axis=0)
        adcs = {25 * j: quat_from_rotvec(ang[j]) for j in range(n // 25)}
        ref = Mekf(config_from_parameters({'method': 'mekf_rate',
                                           'mekf_bias_rw_rad_per_s_sqrt_s': 1e-3 * DEG,
                                           'mekf_initial_bias_sigma_rad_s': 0.5 * DEG, **win}))
        expected = _feed_paced(ros, name, pub_adcs, pub_gyro, ref, adcs, w, att)
        assert ref.identification.startswith('identified from the ADCS attitudes')
        assert ref.attitude_jitter_rad > 0

        def same():
            v = (ros.diagnostics(name) or {}).get('values', {})
            return (v.get('mekf/identification') == ref.identification
                    and int(v.get('mekf/updates', 0)) == ref.updates
                    and float(v['mekf/angular_accel_psd_rad2_s3'])
                    == pytest.approx(ref.angular_accel_psd_rad2_s3, rel=1e-5)
                    and float(v['mekf/attitude_jitter_rad'])
                    == pytest.approx(ref.attitude_jitter_rad, rel=1e-5))
        ros.wait(same, 15.0, 'diagnostics: the identification from the ADCS fixes')
        got = {convert.stamp_to_ns(m.header.stamp): m for m in att}
        assert all(t in got for t in expected)
        for t in list(expected)[-100:]:
            _, q = convert.quaternion_from_msg(got[t])
            np.testing.assert_allclose(q, expected[t], rtol=0, atol=1e-12)
    finally:
        assert node.stop() == 0, node.output()
