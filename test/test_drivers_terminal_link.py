"""The terminal link over real pseudo-terminals: frames both ways, corruption, unplug/replug."""
from __future__ import annotations

import time

import pytest
from ros_helpers import poll_until

from lct_ff.drivers import frames as fr
from lct_ff.drivers.emulators import PtyPort
from lct_ff.drivers.terminal_link import Backoff, LinkConfig, TerminalLink
from lct_ff.errors import LctFfError

FAST = Backoff(initial_s=0.02, max_s=0.2)


def _wait(pred, timeout_s=5.0):
    return poll_until(pred, timeout_s)


def _gyro(i):
    return fr.encode_frame(fr.GyroSample((i, 2 * i, -i), 50, 0), i, 1000 * i)


@pytest.fixture
def pty_port(tmp_path):
    port = PtyPort(tmp_path / 'ttyLCT')
    port.plug()
    yield port
    port.unplug()


@pytest.fixture
def link(pty_port):
    lk = TerminalLink(LinkConfig(str(pty_port.link_path), backoff=FAST))
    assert _wait(lambda: lk.connected)
    yield lk
    lk.close()


def _collect(lk, n, timeout_s=5.0):
    got = []
    _wait(lambda: got.extend(lk.drain()) or len(got) >= n, timeout_s)
    return got


def test_gyro_frames_arrive_in_order_with_receive_stamps(pty_port, link):
    t_before = time.time()
    pty_port.write(b''.join(_gyro(i) for i in range(50)))
    got = _collect(link, 50)
    assert [f.seq for _, f in got] == list(range(50))
    assert all(t_before <= t <= time.time() for t, _ in got)
    assert got[7][1].message == fr.GyroSample((7, 14, -7), 50, 0)
    assert link.stats()['rx_bad'] == 0


def test_binary_bytes_pass_the_pty_unchanged(pty_port, link):
    """Raw mode: CR, LF, XON/XOFF, ^C and 0xFF bytes are data, not terminal controls."""
    nasty = fr.GyroSample((0x0D0A, 0x1311, 0x0304), 0x7F7F, 3, flags=0xFF)
    pty_port.write(fr.encode_frame(nasty, 0x0A0D, 0x03131011))
    (t, frame), = _collect(link, 1)
    assert frame.message == nasty and frame.seq == 0x0A0D and frame.t_mcu_us == 0x03131011


def test_host_frames_reach_the_mcu_side(pty_port, link):
    q = (0.0, 0.0, 0.6, 0.8)
    assert link.send(fr.AdcsAttitude(q), t_mcu_us=123)
    assert link.send(fr.FsmDac(1.5, -2.25, fr.FSM_FLAG_SAT_X))
    dec = fr.FrameDecoder()
    got = []
    assert _wait(lambda: got.extend(dec.feed(pty_port.read())) or len(got) >= 2)
    assert got[0].msg_id == fr.MSG_ADCS_ATTITUDE and got[0].t_mcu_us == 123
    assert got[0].message.q == pytest.approx(q, abs=1e-7)          # float32 on the wire
    assert got[1].message == fr.FsmDac(1.5, -2.25, fr.FSM_FLAG_SAT_X)
    assert link.stats()['tx_frames'] == 2


def test_corrupted_bytes_are_counted_and_the_stream_continues(pty_port, link):
    good = [_gyro(i) for i in range(6)]
    bad = bytearray(good[2])
    bad[4] ^= 0x08
    pty_port.write(good[0] + good[1] + bytes(bad) + b'\x13\x37garbage\x00' + b''.join(good[3:]))
    got = _collect(link, 5)
    assert [f.seq for _, f in got] == [0, 1, 3, 4, 5]
    st = link.stats()
    assert st['rx_bad'] == 2                 # the flipped frame and the garbage block
    assert st['seq_gaps'] == 1 and st['seq_missing'] == 1


def test_unplug_is_reported_and_replug_reconnects(pty_port, link):
    pty_port.write(_gyro(0))
    assert len(_collect(link, 1)) == 1
    pty_port.unplug()
    assert _wait(lambda: not link.connected)
    assert link.stats()['disconnects'] == 1 and link.last_error
    assert link.send(fr.FsmDac(0.0, 0.0)) is False            # dropped, no exception
    assert link.stats()['tx_dropped'] == 1
    # several reopen attempts with the port absent (backoff 0.02 s doubling): on a loaded host
    # the link's thread may take longer than the 0.3 s this used to sleep
    assert _wait(lambda: link.stats()['open_failures'] >= 2, 30.0), link.stats()
    pty_port.plug()                                # a new pty behind the same path
    assert _wait(lambda: link.connected)
    pty_port.write(b''.join(_gyro(i) for i in range(10, 15)))
    got = _collect(link, 5)
    assert [f.seq for _, f in got] == list(range(10, 15))
    assert link.stats()['opens'] == 2


def test_port_absent_at_start_then_appears(tmp_path):
    port = PtyPort(tmp_path / 'ttyLate')
    lk = TerminalLink(LinkConfig(str(port.link_path), backoff=FAST))
    try:
        assert _wait(lambda: lk.stats()['open_failures'] >= 3)
        assert not lk.connected
        port.plug()
        assert _wait(lambda: lk.connected)
        port.write(_gyro(1))
        assert [f.seq for _, f in _collect(lk, 1)] == [1]
    finally:
        lk.close()
        port.unplug()


def test_writer_only_link_shares_the_port(pty_port, link):
    writer = TerminalLink(LinkConfig(str(pty_port.link_path), backoff=FAST), reader=False)
    try:
        assert writer.send(fr.AdcsAttitude((0.0, 0.0, 0.0, 1.0)))
        dec = fr.FrameDecoder()
        got = []
        assert _wait(lambda: got.extend(dec.feed(pty_port.read())) or len(got) >= 1)
        assert got[0].msg_id == fr.MSG_ADCS_ATTITUDE
        pty_port.write(_gyro(3))            # the reader still gets the MCU stream
        assert [f.seq for _, f in _collect(link, 1)] == [3]
    finally:
        writer.close()


@pytest.mark.parametrize('failures, delay', [(1, 0.1), (2, 0.2), (3, 0.4), (6, 3.2), (7, 5.0),
                                             (50, 5.0)])
def test_backoff_schedule(failures, delay):
    assert Backoff(0.1, 5.0).delay_s(failures) == pytest.approx(delay)


@pytest.mark.parametrize('kwargs, match', [
    ({'port': ''}, 'port'), ({'port': '/dev/x', 'baudrate': 0}, 'baudrate'),
    ({'port': '/dev/x', 'read_timeout_s': 0.0}, 'read_timeout_s'),
])
def test_link_config_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        LinkConfig(**kwargs)


def test_backoff_validation():
    with pytest.raises(LctFfError, match='max_s'):
        Backoff(1.0, 0.5)


def test_a_stalled_mcu_cannot_block_the_sender(pty_port):
    """Nobody reads the MCU side: the pty fills, sends fail fast and are counted."""
    writer = TerminalLink(LinkConfig(str(pty_port.link_path), backoff=FAST), reader=False)
    try:
        worst = 0.0
        for _ in range(2000):                  # 2000 x 21 B = 42 kB, beyond any pty buffer
            t = time.monotonic()
            writer.send(fr.FsmDac(1.0, 2.0))
            worst = max(worst, time.monotonic() - t)
        st = writer.stats()
        assert st['tx_full'] > 0 and st['tx_dropped'] == st['tx_full'] and st['tx_frames'] > 0
        # writes never wait: a call is microseconds; 50 ms leaves room for a loaded machine
        assert worst < 0.05
        assert st['state'] == 'connected'      # a full buffer is not an unplugged device
        # what did get through decodes, whole frames only
        dec, got = fr.FrameDecoder(), []
        while data := pty_port.read():
            got += dec.feed(data)
        assert len(got) >= st['tx_frames'] - 1 and all(
            f.message == fr.FsmDac(1.0, 2.0) for f in got)
    finally:
        writer.close()


def test_a_writer_opening_the_port_does_not_flush_the_readers_input(pty_port):
    """pyserial's open would tcflush the MCU bytes a reader in another process has not read."""
    import os
    pty_port.write(b''.join(_gyro(i) for i in range(5)))        # queued on the host side
    writer = TerminalLink(LinkConfig(str(pty_port.link_path), backoff=FAST), reader=False)
    try:
        assert writer.send(fr.AdcsAttitude((0.0, 0.0, 0.0, 1.0)))
        queued = os.read(pty_port._slave, 4096)                    # what a reader would get
        assert [f.seq for f in fr.FrameDecoder().feed(queued)] == [0, 1, 2, 3, 4]
    finally:
        writer.close()


def test_wait_rx_wakes_when_a_frame_lands_and_not_before(pty_port, link):
    """The gyro driver's DataTicker blocks in wait_rx: it must return as soon as the reader
    queued a frame (well before its timeout), and time out while nothing arrives."""
    link.drain()
    link.wait_rx(0.0)                                   # clear what start-up left
    assert link.wait_rx(0.05) is False                  # nothing sent: the timeout
    pty_port.write(_gyro(1))
    assert link.wait_rx(5.0) is True                    # True: woken by the frame, not timed out
    assert [f.seq for _, f in link.drain()] == [1]
    assert link.wait_rx(0.05) is False                  # drained: nothing new
    # a frame queued between a wake-up and the drain is not lost: the flag is set again
    pty_port.write(_gyro(2))
    assert _wait(lambda: link.stats()['rx_frames'] >= 2)
    assert link.wait_rx(0.0) is True
    assert [f.seq for _, f in link.drain()] == [2]


def test_close_releases_a_consumer_blocked_in_wait_rx(pty_port):
    lk = TerminalLink(LinkConfig(str(pty_port.link_path), backoff=FAST))
    assert _wait(lambda: lk.connected)
    import threading
    done = threading.Event()
    t = threading.Thread(target=lambda: (lk.wait_rx(30.0), done.set()), daemon=True)
    t.start()
    lk.close()
    assert done.wait(5.0), 'wait_rx still blocked 5 s after close()'
