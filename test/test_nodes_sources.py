"""The simulated sources: every due gyro sample is published after a stall (catch-up), stamped
with its sample time and equal to the batch sensor model; the ADCS source keeps its rate, its
latency and the common epoch, and refuses a second epoch."""
import signal
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext, write_params

from lct_ff.ros import convert
from lct_ff.sim.gyro_model import simulate_gyro
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.streams import gyro_model_config

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('sources_probe')
    yield ctx
    ctx.close()


def _set_epoch(ros, node_name, lead_s=0.5):
    epoch = (time.time_ns() + int(lead_s * 1e9)) // 1_000_000 * 1_000_000
    res = ros.set_parameters(node_name, {'epoch_ns': epoch})
    assert res[0].successful, res[0].reason
    return epoch


def test_gyro_driver_publishes_every_due_sample_after_a_stall(ros, tmp_path):
    params = {'rate_hz': 1000.0, 'seed': 5, 'epoch_ns': -1, 'scenario': 'paper'}
    node = NodeProcess('gyro_driver', [write_params(tmp_path, {'gyro_driver': params})],
                       log_dir=tmp_path)
    try:
        box = ros.received.setdefault('/gyro/rate_raw', [])
        ros.subscribe(Vector3Stamped, '/gyro/rate_raw')
        ros.wait(lambda: ros.node.count_publishers('/gyro/rate_raw') >= 1, 30.0, 'driver')
        epoch = _set_epoch(ros, 'gyro_driver')
        ros.wait(lambda: len(box) >= 300, 20.0, '300 samples')
        # load the process: stop it for 0.3 s (a late tick), then let it run again
        node.proc.send_signal(signal.SIGSTOP)
        time.sleep(0.3)  # the stall itself, not a wait for a condition
        node.proc.send_signal(signal.SIGCONT)
        ros.wait(lambda: len(box) >= 1500, 20.0, '1500 samples')
        t_ns, w = convert.vector3_batch(box[:1500])
        # every sample, in order, stamped on the 1 kHz grid from the epoch: nothing lost
        np.testing.assert_array_equal(t_ns, epoch + np.arange(1500) * 1_000_000)
        # and each equals the batch sensor model of the same seed (exact: same code path)
        p = dict(params, fine_step_s=1e-4, temperature_c=25.0, scenario_file='')
        motion = scenario_motion('paper')
        t_fine = np.arange(15001) * 1e-4
        _, w_ref = simulate_gyro(t_fine, motion.omega_on_grid(0.0, 1e-4, t_fine.size),
                                 gyro_model_config(p), np.random.default_rng(5), 25.0)
        np.testing.assert_array_equal(w, w_ref[:1500])
        from diagnostic_msgs.msg import DiagnosticArray
        ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
        ros.wait(lambda: ros.diagnostics('gyro_driver') is not None, 10.0, 'diagnostics')
        v = ros.diagnostics('gyro_driver')['values']
        # the tick after the stall published ~300 samples at once
        assert int(v['catchup_ticks']) >= 1 and int(v['max_samples_per_tick']) >= 250, v
    finally:
        assert node.stop() == 0, node.output()


def test_adcs_source_rate_latency_and_epoch(ros, tmp_path):
    params = {'adcs_rate_hz': 2.0, 'reference_rate_hz': 200.0, 'latency_s': 0.2,
              'epoch_ns': -1, 'scenario': 'paper'}
    node = NodeProcess('adcs_source', [write_params(tmp_path, {'adcs_source': params})],
                       log_dir=tmp_path)
    try:
        recv = []
        adcs = ros.received.setdefault('/adcs/attitude', [])
        from lct_ff.ros.qos import ADCS_QOS
        ros.node.create_subscription(
            QuaternionStamped, '/adcs/attitude',
            lambda m: (adcs.append(m), recv.append(time.time_ns())), ADCS_QOS)
        truth = ros.received.setdefault('/truth/attitude', [])
        ros.subscribe(QuaternionStamped, '/truth/attitude')
        ros.wait(lambda: ros.node.count_publishers('/adcs/attitude') >= 1, 30.0, 'source')
        epoch = _set_epoch(ros, 'adcs_source')
        ros.wait(lambda: len(adcs) >= 4, 20.0, '4 ADCS samples')
        t_a = convert.quaternion_batch(adcs)[0]
        np.testing.assert_array_equal(t_a[:4], epoch + np.arange(4) * 500_000_000)
        # stamped with the sample time, published latency_s later (never earlier)
        assert np.all(np.asarray(recv[:4]) - t_a[:4] >= 200_000_000)
        ros.wait(lambda: len(truth) >= 400, 20.0, '400 truth samples')
        t_r, q_r = convert.quaternion_batch(truth)
        np.testing.assert_array_equal(t_r[:400], epoch + np.arange(400) * 5_000_000)
        # ADCS (no knowledge noise) is the truth sample of the same instant
        _, q_a = convert.quaternion_batch(adcs[:2])
        np.testing.assert_array_equal(q_a[1], q_r[100])
        # the epoch cannot move once the source runs
        res = ros.set_parameters('adcs_source', {'epoch_ns': epoch + 1_000_000})
        assert not res[0].successful and 'epoch_ns' in res[0].reason
    finally:
        assert node.stop() == 0, node.output()


def test_gyro_driver_follows_sim_time_from_clock(ros, tmp_path):
    # replay: under use_sim_time the driver's clock and timer follow /clock; with epoch 0 the
    # motion starts at the first whole millisecond after the first /clock
    from rosgraph_msgs.msg import Clock
    params = {'rate_hz': 200.0, 'epoch_ns': 0, 'use_sim_time': True, 'scenario': 'hold'}
    node = NodeProcess('gyro_driver', [write_params(tmp_path, {'gyro_driver': params})],
                       log_dir=tmp_path)
    try:
        box = []        # its own subscription (the module's probe may already have one)
        from lct_ff.ros.qos import STREAM_QOS
        ros.node.create_subscription(Vector3Stamped, '/gyro/rate_raw', box.append, STREAM_QOS)
        clock = ros.publisher(Clock, '/clock', 10)
        ros.wait_matched(clock, 1, 30.0)
        ros.wait(lambda: ros.node.count_publishers('/gyro/rate_raw') >= 1, 30.0, 'driver')
        t_sim = 500_000_000_000                    # 500 s of simulated time
        step = 1_000_000                           # /clock advances 1 ms per message
        deadline = time.monotonic() + 30.0
        n_clock = 0
        while len(box) < 40 and time.monotonic() < deadline:
            msg = Clock()
            msg.clock = convert.ns_to_stamp(t_sim + n_clock * step)
            clock.publish(msg)
            n_clock += 1
            ros.spin(0.002)
        t_ns = convert.vector3_batch(box[:40])[0]
        assert t_ns.size == 40
        # stamps are simulated times on the 200 Hz grid from an epoch right after the first
        # /clock the node saw, never wall-clock times
        epoch = t_ns[0]
        np.testing.assert_array_equal(t_ns, epoch + np.arange(40) * 5_000_000)
        assert t_sim < epoch <= t_sim + n_clock * step
        assert epoch % 1_000_000 == 0
    finally:
        assert node.stop() == 0, node.output()
