"""The hardware backends inside real node processes: a pty unplugged and re-plugged under a
running gyro_driver, and fsm_commander's serial output holding the DAC limits."""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import NodeProcess, RosTestContext

from lct_ff.drivers import frames as fr
from lct_ff.drivers.emulators import MotionTruth, PtyPort, TerminalEmulator
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import status_to_dict
from lct_ff.sim.scenario import ConstantRate

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(180)]


@pytest.fixture
def ctx():
    c = RosTestContext()
    yield c
    c.node.destroy_node()
    import rclpy
    rclpy.try_shutdown(context=c.context)


def _diag(ctx, node_name):
    for arr in reversed(ctx.received.get('/diagnostics', [])):
        for st in arr.status:
            if st.name == node_name:
                return status_to_dict(st)
    return None


def test_gyro_driver_survives_unplug_and_replug(tmp_path, ctx):
    import time
    rate = (0.01, -0.02, 0.005)
    truth = MotionTruth(ConstantRate(rate), time.time(), 120.0)
    emu = TerminalEmulator(tmp_path / 'ttyLCT', truth).start()
    node = NodeProcess('gyro_driver', overrides={
        'backend': 'serial', 'serial_port': str(emu.port.link_path),
        'clock_min_latency_s': 0.0}, log_dir=tmp_path)
    try:
        ctx.subscribe(Vector3Stamped, '/gyro/rate_raw')
        ctx.node.create_subscription(DiagnosticArray, '/diagnostics',
                                     ctx.received.setdefault('/diagnostics', []).append, 50)
        box = ctx.received['/gyro/rate_raw']
        ctx.wait(lambda: len(box) >= 200, 60.0, '200 gyro samples over the pty')
        _, w = convert.vector3_batch(box[:200])
        # sensor noise 0.02 deg/s/sqrt(Hz) held 5 ms: sigma 0.0049 rad/s per sample, so the
        # mean of 200 is within 0.0004 (1 sigma) of the true constant rate; 0.002 = 5 sigma
        np.testing.assert_allclose(w.mean(axis=0), rate, atol=0.002)
        emu.unplug()
        ctx.wait(lambda: (_diag(ctx, 'gyro_driver') or {}).get('values', {}).get('state')
                 == 'disconnected', 10.0, 'diagnostics reporting the unplugged port')
        d = _diag(ctx, 'gyro_driver')
        assert d['level'] == 'WARN' and 'disconnected' in d['message'], d
        n = len(box)
        emu.replug()
        ctx.wait(lambda: len(box) >= n + 200, 30.0, 'samples after the replug')
        t = np.array([convert.stamp_to_ns(m.header.stamp) for m in box[n:]])
        assert np.all(np.diff(t) > 0)
        ctx.wait(lambda: (_diag(ctx, 'gyro_driver') or {}).get('values', {}).get('opens')
                 == '2', 10.0, 'the reopen in the diagnostics')
        assert node.proc.poll() is None, node.output()
    finally:
        assert node.stop() == 0, node.output()
        emu.stop()


def test_fsm_commander_serial_output_holds_the_dac_limits(tmp_path, ctx):
    port = PtyPort(tmp_path / 'ttyLCT')
    port.plug()
    node = NodeProcess('fsm_commander', overrides={
        'output': 'serial', 'serial_port': str(port.link_path), 'max_command_age_s': 10.0},
        log_dir=tmp_path)
    dec, frames = fr.FrameDecoder(), []
    try:
        pub = ctx.publisher(QuaternionStamped, '/lct/attitude')
        ctx.wait(lambda: pub.get_subscription_count() > 0, 60.0, 'fsm_commander to subscribe')
        rng = np.random.default_rng(3)
        # host-clock stamps: the stale-command rule ages them; all in the past (1.5 s of
        # samples ending 1 s ago): a stamp further than max_future_s ahead is refused
        t0 = time.time_ns() - 300 * 5_000_000 - 1_000_000_000
        sent = 0
        for k in range(300):
            # attitudes from tiny to absurd (up to 90 deg off target), and malformed ones
            ang = rng.uniform(0.0, math.pi / 2) if k % 3 else rng.uniform(0, 1e-3)
            axis = rng.normal(size=3)
            q = np.append(axis / np.linalg.norm(axis) * math.sin(ang / 2), math.cos(ang / 2))
            if k % 50 == 7:
                q = np.array([math.nan, 0.0, 0.0, 1.0])       # rejected by the node
            else:
                sent += 1
            pub.publish(convert.quaternion_stamped(t0 + k * 5_000_000, q, 'lct_body'))
            ctx.spin(0.0)
        ctx.wait(lambda: len(_read(port, dec, frames)) >= sent, 30.0,
                 'every valid command on the serial link')
        dac = np.array([[f.message.dac_x, f.message.dac_y] for f in frames
                        if f.msg_id == fr.MSG_FSM_DAC])
        assert len(dac) == sent and dec.stats.frames_bad == 0
        # the default chain's DAC range (config/fsm.yaml): 0 .. 65535 codes
        assert dac.min() >= 0.0 and dac.max() <= 65535.0 and np.all(np.isfinite(dac))
        assert node.proc.poll() is None, node.output()
    finally:
        assert node.stop() == 0, node.output()
        port.unplug()


def _read(port, dec, frames):
    while data := port.read():
        frames.extend(dec.feed(data))
    return frames
