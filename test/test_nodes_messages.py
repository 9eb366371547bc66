"""Malformed input (NaN, zero / non-unit quaternion, time going backwards, duplicate stamp) is
rejected, counted on /diagnostics, never crashes a node and never corrupts its estimate: each
node's output equals the core fed with the good messages only. Stale ADCS and gyro gaps are
reported while the propagator keeps propagating."""
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext, write_params

from lct_ff.core.calibration import StaticCalibration
from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward
from lct_ff.core.propagation import QuaternionPropagator
from lct_ff.core.quaternion import quat_from_rotvec
from lct_ff.ros import convert
from lct_ff.ros.qos import ADCS_QOS, LATCHED_QOS

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000          # 1000 s: synthetic stamps, far from the wall clock
DT = 5_000_000                  # 200 Hz


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('messages_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


def _q(rotvec):
    return quat_from_rotvec(np.asarray(rotvec, float))


def _bad_quaternion_msgs(t_ns):
    """Malformed quaternions stamped t_ns: NaN, zero, non-unit."""
    out = []
    for q in ([math.nan, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 2.0]):
        m = convert.quaternion_stamped(t_ns, [0, 0, 0, 1], 'hexapod')
        m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = q
        out.append(m)
    return out


def _stamp_box(ros, topic):
    return ros.received.setdefault(topic, [])


class Feeder:
    """Publishes inputs and waits for the node's output to a sentinel (keeps cross-topic order)."""

    def __init__(self, ros, out_topic):
        self.ros = ros
        self.out = _stamp_box(ros, out_topic)

    def sync(self, n_out, timeout_s=20.0):
        self.ros.wait(lambda: len(self.out) >= n_out, timeout_s,
                      f'{n_out} outputs (have {len(self.out)})')


def test_propagator_rejects_bad_messages_and_keeps_estimate(ros, tmp_path):
    # frames any: the bad messages here carry other frames ('x', 'h') but test other faults
    params = write_params(tmp_path, {'attitude_propagator': {
        'adcs_max_age_s': 0.5, 'gyro_max_gap_s': 0.05, 'adcs_frame_id': '',
        'gyro_frame_id': ''}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path)
    try:
        ros.subscribe(QuaternionStamped, '/lct/attitude')
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        pub_gyro = ros.publisher(Vector3Stamped, '/gyro/rate')
        ros.wait_matched(pub_adcs, 2, 30.0)   # live and start-up history subscriptions
        ros.wait_matched(pub_gyro, 1, 30.0)
        feed = Feeder(ros, '/lct/attitude')
        ref = QuaternionPropagator()
        expected = []
        w = np.array([0.01, -0.02, 0.03])
        q0 = _q([0.1, 0.2, -0.3])

        def t_s(t_ns):
            return (t_ns - T0) * 1e-9

        def good_gyro(k):
            t = T0 + k * DT
            pub_gyro.publish(convert.vector3_stamped(t, w, 'lct_body'))
            expected.append((t, ref.propagate(t_s(t), w)))

        # the first update, then a sentinel sample: the node has seen the update
        pub_adcs.publish(convert.quaternion_stamped(T0, q0, 'hexapod'))
        ref.reset(0.0, q0)
        good_gyro(0)
        feed.sync(1)
        for k in range(1, 40):
            good_gyro(k)
            if k == 10:                              # malformed and out-of-order gyro
                bad = convert.vector3_stamped(T0 + k * DT + 1, w, 'lct_body')
                bad.vector.y = math.nan
                pub_gyro.publish(bad)
                pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, 5 * w, 'lct_body'))
                pub_gyro.publish(convert.vector3_stamped(T0 + (k - 3) * DT, 5 * w, 'x'))
                pub_gyro.publish(convert.vector3_stamped(T0 + k * DT + 2, [1e300, 0, 0], 'x'))
            if k == 20:                              # malformed and out-of-order ADCS
                for m in _bad_quaternion_msgs(T0 + k * DT):
                    pub_adcs.publish(m)
                pub_adcs.publish(convert.quaternion_stamped(T0 - DT, _q([1, 0, 0]), 'h'))
                pub_adcs.publish(convert.quaternion_stamped(T0, _q([1, 0, 0]), 'h'))
                feed.sync(k + 1)
        feed.sync(40)
        # a second update stamped t1 that arrives *before* the gyro samples stamped just before
        # it: those stay on the first arc, the reset applies when the gyro reaches t1
        q1 = _q([0.1, 0.21, -0.29])
        t1 = T0 + 42 * DT
        pub_adcs.publish(convert.quaternion_stamped(t1, q1, 'hexapod'))
        ros.wait_diagnostics('attitude_propagator',
                             lambda d: d['values'].get('pending_updates') == '1')
        for k in range(40, 60):
            if k == 42:
                ref.reset(t_s(t1), q1)
            good_gyro(k)
        feed.sync(60)
        got = feed.out[:60]
        assert [convert.stamp_to_ns(m.header.stamp) for m in got] == [t for t, _ in expected]
        q_got = convert.quaternion_batch(got)[1]
        # the node runs the same arithmetic on the same good samples
        np.testing.assert_allclose(q_got, np.array([q for _, q in expected]), rtol=0,
                                   atol=1e-15)
        d = ros.wait_diagnostics('attitude_propagator',
                                 lambda d: int(d['values'].get('rejected', 0)) >= 8)
        v = d['values']
        assert v['rejected/gyro_out_of_range'] == '1'
        assert (v['rejected/gyro_malformed'], v['rejected/gyro_duplicate'],
                v['rejected/gyro_backwards']) == ('1', '1', '1')
        assert (v['rejected/adcs_malformed'], v['rejected/adcs_backwards'],
                v['rejected/adcs_duplicate']) == ('3', '1', '1')
        # stale ADCS and a gyro gap: keeps propagating on the gyro, reports DEGRADED
        for k in list(range(60, 100)) + list(range(130, 200)):
            good_gyro(k)
        feed.sync(60 + 40 + 70)
        d = ros.wait_diagnostics('attitude_propagator', lambda d: 'DEGRADED' in d['message'])
        assert d['level'] == 'WARN' and d['values']['degraded'] == 'True', (d, node.output())
        assert int(d['values']['gyro_gaps']) == 1
        assert float(d['values']['gyro_gap_max_s']) == pytest.approx(0.155, abs=1e-9)
        np.testing.assert_allclose(convert.quaternion_batch(feed.out[-1:])[1][0],
                                   expected[-1][1], rtol=0, atol=1e-15)
        assert node.proc.poll() is None
    finally:
        assert node.stop() == 0, node.output()


def test_calibrator_rejects_bad_messages_and_calibrates_the_rest(ros, tmp_path):
    c = [1.01, 0.002, -0.001, 0.0, 0.99, 0.003, 0.001, 0.0, -1.0]
    b = [0.001, -0.002, 0.0005]
    params = write_params(tmp_path, {'gyro_calibrator': {
        'static_c': c, 'static_b_rad_s': b, 'mode': 'static'}})
    node = NodeProcess('gyro_calibrator', [params], log_dir=tmp_path)
    try:
        ros.subscribe(Vector3Stamped, '/gyro/rate')
        pub_raw = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        ros.wait_matched(pub_raw, 1, 30.0)
        ros.wait_matched(pub_adcs, 1, 30.0)
        cal = StaticCalibration(np.reshape(c, (3, 3)), np.array(b))
        rng = np.random.default_rng(7)
        raw = rng.normal(0, 0.1, (30, 3))
        for k in range(30):
            pub_raw.publish(convert.vector3_stamped(T0 + k * DT, raw[k], 'gyro'))
            if k == 5:
                # NaN is malformed; ±inf is the driver's 'beyond full scale' flag, which the
                # calibrator passes on (test_saturation.py)
                bad = convert.vector3_stamped(T0 + k * DT + 1, raw[k], 'gyro')
                bad.vector.z = math.nan
                pub_raw.publish(bad)
                pub_raw.publish(convert.vector3_stamped(T0 + (k - 1) * DT, raw[k], 'gyro'))
                pub_raw.publish(convert.vector3_stamped(T0 + k * DT + 2, [0, -1e9, 0], 'gyro'))
            if k == 8:
                for m in _bad_quaternion_msgs(T0):
                    pub_adcs.publish(m)
        feed = Feeder(ros, '/gyro/rate')
        feed.sync(30)
        t_got, w_got = convert.vector3_batch(feed.out[:30])
        np.testing.assert_array_equal(t_got, T0 + np.arange(30) * DT)
        # Eq 2 per sample in the node and in batch here: equal to rounding
        np.testing.assert_allclose(w_got, cal.apply(raw), rtol=0, atol=1e-16)
        d = ros.wait_diagnostics('gyro_calibrator',
                                 lambda d: int(d['values'].get('rejected', 0)) >= 6)
        v = d['values']
        assert v['rejected/gyro_out_of_range'] == '1'
        assert (v['rejected/gyro_malformed'], v['rejected/gyro_backwards'],
                v['rejected/adcs_malformed']) == ('1', '1', '3')
    finally:
        assert node.stop() == 0, node.output()


def test_fsm_commander_rejects_bad_messages_and_clamps_commands(ros, tmp_path):
    node = NodeProcess('fsm_commander', ['config/fsm.yaml'],
                       overrides={'pattern': 'none', 'max_command_age_s': 10.0},
                       log_dir=tmp_path)
    try:
        for topic in ('/fsm/command', '/fsm/dac'):
            if topic not in ros.received:          # one subscription per topic per module
                ros.subscribe(Vector3Stamped, topic)
        pub = ros.publisher(QuaternionStamped, '/lct/attitude')
        pub_target = ros.publisher(QuaternionStamped, '/lct/target_attitude', LATCHED_QOS)
        ros.wait_matched(pub, 1, 30.0)
        ros.wait_matched(pub_target, 1, 30.0)
        # stamps on the host clock (the stale-command rule ages them against it), with a
        # max_command_age_s wide enough for the waits below
        T0 = (time.time_ns() // DT + 1) * DT
        import yaml
        cfg = FsmChainConfig.from_params(
            yaml.safe_load(open('config/fsm.yaml'))['fsm_commander']['ros__parameters'])
        ref = FsmFeedForward(cfg, None)
        target = np.array([0.0, 0.0, 0.0, 1.0])
        expected = []
        feed = Feeder(ros, '/fsm/dac')
        rotvecs = [[0.0, 0.001 * k, -0.0005 * k] for k in range(20)]
        rotvecs[12] = [0.0, 0.5, 0.5]            # ~40 deg off: must be clamped
        for k, rv in enumerate(rotvecs):
            t = T0 + k * DT
            q = _q(rv)
            pub.publish(convert.quaternion_stamped(t, q, 'lct_body'))
            expected.append(ref.step((t - T0) * 1e-9, q, target))
            if k == 4:
                for m in _bad_quaternion_msgs(t + 1):
                    pub.publish(m)
                pub.publish(convert.quaternion_stamped(t, q, 'lct_body'))      # duplicate
        feed.sync(20)
        mech = convert.vector3_batch(ros.received['/fsm/command'][:20])[1]
        dac = convert.vector3_batch(feed.out[:20])[1]
        np.testing.assert_allclose(mech[:, :2], [e.theta_mech_rad for e in expected],
                                   rtol=0, atol=1e-15)
        np.testing.assert_array_equal(dac[:, :2], [e.dac for e in expected])
        np.testing.assert_array_equal(dac[:, 2], [float(e.limits) for e in expected])
        assert np.all(np.abs(mech[:, :2]) <= cfg.theta_mech_max_rad)
        assert np.all((dac[:, :2] >= cfg.dac_min) & (dac[:, :2] <= cfg.dac_max))
        assert dac[12, 2] != 0.0                 # the limit flags of the clamped sample
        d = ros.wait_diagnostics('fsm_commander',
                                 lambda d: int(d['values'].get('rejected', 0)) >= 4)
        v = d['values']
        assert (v['rejected/attitude_malformed'], v['rejected/attitude_duplicate']) == ('3', '1')
        assert int(v['saturated']) >= 1 and v['target_source'] == 'parameter'
        # a malformed target (latched topic, depth 1: one at a time) is refused and the target
        # kept; a good one replaces it for the next commands
        bad_target = _bad_quaternion_msgs(T0)[0]
        pub_target.publish(bad_target)
        ros.wait_diagnostics('fsm_commander',
                             lambda d: d['values'].get('rejected/target_malformed') == '1')
        target = _q([0.0, 0.01, 0.0])
        pub_target.publish(convert.quaternion_stamped(T0 + 1, target, 'hexapod'))
        ros.wait_diagnostics('fsm_commander', lambda d: d['values']['target_source'] == 'topic')
        for k in range(20, 25):
            t = T0 + k * DT
            pub.publish(convert.quaternion_stamped(t, _q(rotvecs[5]), 'lct_body'))
            expected.append(ref.step((t - T0) * 1e-9, _q(rotvecs[5]), target))
        feed.sync(25)
        dac = convert.vector3_batch(feed.out[:25])[1]
        np.testing.assert_array_equal(dac[20:, :2], [e.dac for e in expected[20:]])
    finally:
        assert node.stop() == 0, node.output()



@pytest.mark.parametrize('method', ['quaternion', 'linear', 'mekf', 'mekf_rate'])
def test_first_update_after_gyro_samples_publishes_each_of_them(ros, tmp_path, method):
    """The first ADCS update reaches the node after gyro samples of its own stamp and later
    (a first update a few samples late, as across the two-host split): every one of them gets
    its estimate, equal to the batch, in stamp order. The node used to publish the newest
    only, and the others were lost on the chain. For the MEKF the reference takes the same
    inputs in stamp order (the update before the samples after it): a late update must give
    the same estimates as one on time."""
    from lct_ff.core.mekf import Mekf
    from lct_ff.core.mekf_config import config_from_parameters
    from lct_ff.core.propagation import LinearExtrapolator
    from lct_ff.nodes.attitude_propagator import PARAMS
    mekf = method.startswith('mekf')
    ns = f'/first_{method}'
    node = NodeProcess('attitude_propagator', overrides={'method': method}, log_dir=tmp_path,
                       ros_args=['-r', f'__ns:={ns}'])
    try:
        ros.subscribe(QuaternionStamped, f'{ns}/lct/attitude')
        out = ros.received[f'{ns}/lct/attitude']
        pub_gyro = ros.publisher(Vector3Stamped, f'{ns}/gyro/rate')
        pub_adcs = ros.publisher(QuaternionStamped, f'{ns}/adcs/attitude', ADCS_QOS)
        ros.wait_matched(pub_gyro, 1, 30.0)
        ros.wait_matched(pub_adcs, 2, 30.0)     # live and start-up history subscriptions
        ros.wait_publishers(f'{ns}/lct/attitude')
        if mekf:
            ref = Mekf(config_from_parameters({**{p.name: p.default for p in PARAMS},
                                               'method': method}))
        else:
            ref = QuaternionPropagator() if method == 'quaternion' else LinearExtrapolator()
        w = np.array([0.01, -0.02, 0.03])
        q1 = _q([0.1, 0.2, -0.3])

        def ref_step(k):
            if method == 'quaternion' or mekf:
                return ref.propagate(k * DT * 1e-9, w * (1 + 0.1 * k))
            return ref.estimate(k * DT * 1e-9) if ref.ready else None

        def gyro(k, to_ref=True):
            pub_gyro.publish(convert.vector3_stamped(T0 + k * DT, w * (1 + 0.1 * k), 'lct_body'))
            return ref_step(k) if to_ref else None
        for k in range(5):
            gyro(k, to_ref=not mekf or k < 2)   # the MEKF reference takes 2-4 after the update
        ros.wait_diagnostics(f'{ns[1:]}/attitude_propagator',
                             lambda d: d['values'].get('count/gyro/rate') == '5')
        # the update at sample 1: samples 1-4 are on its arc, sample 0 gives the held rate
        pub_adcs.publish(convert.quaternion_stamped(T0 + DT, q1, 'hexapod'))
        if mekf:
            assert ref.update(DT * 1e-9, q1)    # in stamp order: after sample 1, before 2-4
            expected = {T0 + DT: ref.attitude}
            expected.update({T0 + k * DT: ref_step(k) for k in range(2, 5)})
        elif method == 'quaternion':
            ref.reset(DT * 1e-9, q1)
            expected = dict(zip((T0 + k * DT for k in range(1, 5)), ref.replayed))
        else:
            ref.reset(DT * 1e-9, q1)
            expected = {T0 + k * DT: ref.estimate(k * DT * 1e-9) for k in range(1, 5)}
        ros.wait(lambda: len(out) >= 4, 20.0, f'4 estimates ({len(out)})')
        for k in range(5, 10):
            expected[T0 + k * DT] = gyro(k)
        ros.wait(lambda: len(out) >= 9, 20.0, f'9 estimates ({len(out)})')
        d = ros.wait_diagnostics(f'{ns[1:]}/attitude_propagator',
                                 lambda d: d['values'].get('count/lct/attitude') == '9')
        assert d['values']['method'] == method
        stamps, q = convert.quaternion_batch(out)
        assert stamps.tolist() == [T0 + k * DT for k in range(1, 10)]
        np.testing.assert_allclose(q, np.array([expected[t] for t in stamps.tolist()]),
                                   rtol=0, atol=1e-15)
    finally:
        assert node.stop() == 0, node.output()


def test_fsm_commander_withholds_stale_commands(ros, tmp_path):
    """A command computed from a sample older than max_command_age_s never reaches /fsm/dac
    (the codes the mirror gets); it is counted, and still published on /fsm/command."""
    node = NodeProcess('fsm_commander', ['config/fsm.yaml'],
                       overrides={'pattern': 'none', 'max_command_age_s': 2.0},
                       log_dir=tmp_path, ros_args=['-r', '__ns:=/stale'])
    try:
        # its own namespace: no publisher of an earlier test's commander is still matched
        # to these readers when the wait below looks at them
        for topic in ('/stale/fsm/command', '/stale/fsm/dac'):
            ros.subscribe(Vector3Stamped, topic)
        cmd, dac = ros.received['/stale/fsm/command'], ros.received['/stale/fsm/dac']
        pub = ros.publisher(QuaternionStamped, '/stale/lct/attitude')
        ros.wait_matched(pub, 1, 30.0)
        # the node's two outputs must have matched this probe's readers before anything is
        # sent (a volatile writer drops what it sends before)
        ros.wait_publishers('/stale/fsm/dac')
        ros.wait_publishers('/stale/fsm/command')
        now = time.time_ns()
        # 10 samples from 2.6 s ago (a backlog, as in the issue), then 10 fresh ones (2 s of
        # margin for a loaded host)
        old = [now - 2_600_000_000 + k * DT for k in range(10)]
        fresh = [now + k * DT for k in range(10)]
        for t in old + fresh:
            pub.publish(convert.quaternion_stamped(t, _q([0.0, 1e-4, 0.0]), 'lct_body'))
        ros.wait(lambda: len(cmd) >= 20, 20.0, '20 computed commands')
        ros.wait(lambda: len(dac) >= 10, 20.0, '10 sent commands')
        sent = [convert.stamp_to_ns(m.header.stamp) for m in dac]
        assert sent == fresh                       # none of the stale ones, all fresh ones
        d = ros.wait_diagnostics('stale/fsm_commander',
                                 lambda d: d['values'].get('stale_commands_withheld') == '10')
        assert d['values']['commands_sent'] == '10'
    finally:
        assert node.stop() == 0, node.output()


def test_linear_propagator_extrapolates_the_adcs_attitudes(ros, tmp_path):
    from lct_ff.core.propagation import LinearExtrapolator
    params = write_params(tmp_path, {'attitude_propagator': {'method': 'linear',
                                                             'adcs_frame_id': ''}})
    node = NodeProcess('attitude_propagator', [params], log_dir=tmp_path)
    try:
        out = []
        from lct_ff.ros.qos import STREAM_QOS
        ros.node.create_subscription(QuaternionStamped, '/lct/attitude', out.append,
                                     STREAM_QOS)
        pub_adcs = ros.publisher(QuaternionStamped, '/adcs/attitude', ADCS_QOS)
        pub_gyro = ros.publisher(Vector3Stamped, '/gyro/rate')
        ros.wait_matched(pub_adcs, 2, 30.0)   # live and start-up history subscriptions
        ros.wait_matched(pub_gyro, 1, 30.0)
        ros.wait(lambda: ros.node.count_publishers('/lct/attitude') >= 1, 30.0, 'propagator')
        ref = LinearExtrapolator()
        expected = []
        qs = [_q([0.0, 0.0, 0.0]), _q([0.01, -0.02, 0.005]), _q([0.021, -0.041, 0.012])]
        # Handshake: discovery matches the node's /lct/attitude writer to our reader some time
        # after we see it, and a volatile writer drops what it sends before that. Prime with
        # the first attitude 10 s earlier and wait for an estimate to come back; with q_-1 = q_0
        # the extrapolation after T0 is the same as without priming (Eq 4: zero slope).
        t_prime = T0 - 10 * 1_000_000_000
        pub_adcs.publish(convert.quaternion_stamped(t_prime, qs[0], 'h'))
        ref.reset((t_prime - T0) * 1e-9, qs[0])
        for j in range(200):
            pub_gyro.publish(convert.vector3_stamped(t_prime + j * DT, [0.5, 0.5, 0.5],
                                                     'lct_body'))
            try:
                ros.wait(lambda: len(out) >= 1, 0.05, 'primed estimate')
                break
            except AssertionError:
                continue
        ros.wait(lambda: len(out) >= 1, 5.0, 'primed estimate')
        for k in range(300):                      # 1.5 s at 200 Hz, updates at 0, 0.5, 1 s
            t = T0 + k * DT
            if (k % 100 == 50 and k < 200) or k == 0:
                # each update is sent well before the gyro reaches its stamp: the node holds
                # it until then, so the result does not depend on cross-topic arrival order
                j = (k + 50) // 100
                pub_adcs.publish(convert.quaternion_stamped(T0 + j * 100 * DT, qs[j], 'h'))
            if k % 100 == 0:
                ref.reset((t - T0) * 1e-9, qs[k // 100])
            # the gyro only clocks the output of the linear method
            pub_gyro.publish(convert.vector3_stamped(t, [0.5, 0.5, 0.5], 'lct_body'))
            expected.append((t, ref.estimate((t - T0) * 1e-9)))

        def after_t0():
            # primed estimates still in flight arrive first (one ordered stream)
            return [m for m in out if convert.stamp_to_ns(m.header.stamp) >= T0]

        ros.wait(lambda: len(after_t0()) >= 300, 20.0, '300 estimates')
        t_got, q_got = convert.quaternion_batch(after_t0()[:300])
        np.testing.assert_array_equal(t_got, [t for t, _ in expected])
        # Eq 4-5 per sample in the node and here: the same arithmetic
        np.testing.assert_allclose(q_got, np.array([q for _, q in expected]), rtol=0,
                                   atol=1e-15)
    finally:
        assert node.stop() == 0, node.output()
