"""Hardware backends against the emulators: hexapod ADCS source + forwarding, FSM output."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from ros_helpers import poll_until

from lct_ff.core.quaternion import quat_angle
from lct_ff.drivers import frames as fr
from lct_ff.drivers.backends import HexapodAdcsBackend, SerialFsmOutput
from lct_ff.drivers.emulators import HexapodEmulator, MotionTruth, PtyPort
from lct_ff.drivers.hexapod import HexapodConfig, quat_from_uvw
from lct_ff.drivers.terminal_link import Backoff, LinkConfig
from lct_ff.sim.scenario import DampedSinusoid

FAST = Backoff(initial_s=0.02, max_s=0.1)


def _wait(pred, timeout_s=5.0):
    return poll_until(pred, timeout_s)


@pytest.fixture
def pty_port(tmp_path):
    p = PtyPort(tmp_path / 'ttyLCT')
    p.plug()
    yield p
    p.unplug()


def _mcu_frames(port, dec, out):
    out.extend(dec.feed(port.read()))
    return out


def test_hexapod_backend_truth_adcs_and_forwarding(pty_port):
    t0 = time.time()
    truth = MotionTruth(DampedSinusoid(amplitude_rad_s=0.05), t_epoch_s=t0, duration_s=30.0,
                        dt_s=1e-3)
    emu = HexapodEmulator(truth.pose_at).start()
    # 10 Hz ADCS so that the test sees several updates within ~0.5 s
    be = HexapodAdcsBackend(HexapodConfig(port=emu.port, backoff=FAST), poll_rate_hz=100.0,
                            adcs_rate_hz=10.0, forward_link=LinkConfig(str(pty_port.link_path)))
    got = []
    try:
        assert _wait(lambda: got.extend(be.poll()) or sum(r.is_adcs for r in got) >= 5)
    finally:
        be.close()
        emu.stop()
    t = np.array([r.t_s for r in got])
    assert np.all(np.diff(t) > 0)
    # every reading is the emulator's pose at (about) its stamp: the stamp is the midpoint of
    # request and reply and the pose was taken in between, so |omega| <= 0.05 sqrt(3) < 0.09
    # rad/s times half the largest accepted round trip (max_round_trip_s = 10 ms) bounds it
    for r in got:
        assert quat_angle(r.q, truth.q_at(r.t_s)) < 0.09 * 0.5 * be.max_round_trip_s
    adcs_t = t[[r.is_adcs for r in got]]
    # one ADCS sample per 0.1 s period, the first reading of each period
    assert np.all(np.diff(np.floor(adcs_t / 0.1)) == 1)
    frames = []
    assert _wait(lambda: len(_mcu_frames(pty_port, fr.FrameDecoder(), frames)) >= 5)
    fwd = [f for f in frames if f.msg_id == fr.MSG_ADCS_ATTITUDE]
    assert [f.seq for f in fwd] == list(range(len(fwd)))
    adcs_q = [r.q for r in got if r.is_adcs]
    for f, q in zip(fwd, adcs_q):
        assert quat_angle(np.array(f.message.q) / np.linalg.norm(f.message.q), q) < 1e-6


def test_hexapod_backend_survives_errors_and_controller_restart():
    emu = HexapodEmulator(lambda t: (np.zeros(3), np.array([1.0, 2.0, 3.0]))).start()
    be = HexapodAdcsBackend(HexapodConfig(port=emu.port, timeout_s=0.05, backoff=FAST),
                            poll_rate_hz=100.0)
    try:
        assert _wait(lambda: be.readings >= 3)
        emu.force_error, emu.force_error_count = -17, 5
        assert _wait(lambda: be.errors >= 5)
        emu.reply_delay_s = 0.2                               # timeouts
        assert _wait(lambda: be.client.counts['timeouts'] >= 1)
        emu.reply_delay_s = 0.0
        emu.stop()                                            # controller gone
        assert _wait(lambda: be.client.counts['connect_failures'] >= 1)
        emu.start()
        n = be.readings
        assert _wait(lambda: be.readings > n + 3)             # and back
        d = be.diagnostics()
        assert d['hexapod/controller_errors'] >= 5 and d['connected']
        q = be.poll()[-1].q
        assert quat_angle(q, quat_from_uvw([1.0, 2.0, 3.0])) < 1e-9
    finally:
        be.close()
        emu.stop()


# (requested codes, codes sent, flags) with the default 16-bit range
FSM_CASES = [
    ((1000.0, 2000.0), (1000.0, 2000.0), 0),
    ((-5.0, 70000.0), (0.0, 65535.0), fr.FSM_FLAG_SAT_X | fr.FSM_FLAG_SAT_Y),
    ((65535.0, 10.0), (65535.0, 10.0), fr.FSM_FLAG_SAT_X),       # clamped upstream: flagged
    ((1e300, 5.0), (65535.0, 5.0), fr.FSM_FLAG_SAT_X),
    ((math.nan, 5.0), (1000.0, 2000.0), fr.FSM_FLAG_SAFE_HOLD),  # hold the last good codes
    ((5.0, -math.inf), (1000.0, 2000.0), fr.FSM_FLAG_SAFE_HOLD),
    ((5.0,), (1000.0, 2000.0), fr.FSM_FLAG_SAFE_HOLD),
]


@pytest.mark.parametrize('req, sent, flags', FSM_CASES)
def test_fsm_output_limits_hold_whatever_arrives(pty_port, req, sent, flags):
    out = SerialFsmOutput(LinkConfig(str(pty_port.link_path)))
    try:
        assert out.send(0, (1000.0, 2000.0), 0)               # a good command first
        assert out.send(1, req, 0)
        dec, frames = fr.FrameDecoder(), []
        assert _wait(lambda: len(_mcu_frames(pty_port, dec, frames)) >= 2)
        f = frames[1].message
        assert (f.dac_x, f.dac_y, f.flags) == (*sent, flags)
    finally:
        out.close()


def test_fsm_output_without_port_drops_and_counts(tmp_path):
    out = SerialFsmOutput(LinkConfig(str(tmp_path / 'absent'), backoff=FAST))
    try:
        assert out.send(0, (1.0, 2.0)) is False
        d = out.diagnostics()
        assert d['tx_dropped'] == 1 and d['state'] == 'disconnected'
    finally:
        out.close()


def test_slow_replies_are_dropped_as_late_readings():
    emu = HexapodEmulator(lambda t: (np.zeros(3), np.zeros(3))).start()
    be = HexapodAdcsBackend(HexapodConfig(port=emu.port, timeout_s=0.5, backoff=FAST),
                            poll_rate_hz=50.0, max_round_trip_s=0.01)
    try:
        assert _wait(lambda: be.readings >= 2)
        emu.reply_delay_s = 0.03          # answered, but 30 ms late: the stamp is uncertain
        be.poll()
        assert _wait(lambda: be.late_readings >= 3)
        n = be.readings
        assert _wait(lambda: be.late_readings >= 6)
        assert be.readings == n and be.poll() == [] and be.errors == 0
        emu.reply_delay_s = 0.0
        assert _wait(lambda: be.readings > n)
    finally:
        be.close()
        emu.stop()
