"""The emulator scripts run as processes, the way a bench engineer starts them."""
from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest

from lct_ff.drivers import frames as fr
from lct_ff.drivers.hexapod import HexapodClient, HexapodConfig
from lct_ff.drivers.terminal_link import LinkConfig, TerminalLink

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(120)


def _start(script, *args):
    return subprocess.Popen([sys.executable, str(ROOT / 'scripts' / script), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ})


def _first_line(proc, timeout_s=60.0):
    """The script's start-up line (bounded wait: a blocking readline is safe after poll)."""
    deadline = time.monotonic() + timeout_s
    import selectors
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    while time.monotonic() < deadline:
        if sel.select(timeout=0.1):
            return proc.stdout.readline()
        assert proc.poll() is None, proc.stdout.read()
    raise AssertionError('no start-up line')


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=20)
    return proc.returncode, out


def test_hexapod_script_serves_poses():
    proc = _start('emulate_hexapod.py', '--port', '0', '--scenario', 'hold', '--duration', '30',
                  '--error-every', '3', '--error-code', '-17')
    try:
        line = _first_line(proc)
        port = int(re.search(r'127\.0\.0\.1:(\d+)', line).group(1))
        c = HexapodClient(HexapodConfig(port=port, timeout_s=2.0))
        codes = [c.position_current().error for _ in range(6)]
        c.close()
        assert codes == [0, 0, -17, 0, 0, -17]             # the injected error every 3rd
    finally:
        rc, out = _stop(proc)
    assert rc == 0 and 'served 6 calls' in out


def test_terminal_script_streams_gyro_frames(tmp_path):
    link = tmp_path / 'ttyLCT'
    proc = _start('emulate_terminal.py', '--link', str(link), '--scenario', 'hold',
                  '--duration', '30', '--rate', '100')
    lk = None
    try:
        assert 'terminal emulator on' in _first_line(proc)
        lk = TerminalLink(LinkConfig(str(link)))
        got = []
        deadline = time.monotonic() + 20.0
        while len(got) < 50 and time.monotonic() < deadline:
            got += [f for _, f in lk.drain() if f.msg_id == fr.MSG_GYRO_SAMPLE]
            time.sleep(0.02)
        assert len(got) >= 50 and lk.stats()['rx_bad'] == 0
        assert lk.send(fr.FsmDac(1.0, 2.0))
    finally:
        if lk is not None:
            lk.close()
        rc, out = _stop(proc)
    assert rc == 0
    assert re.search(r'received 0 attitude and 1 FSM frames, 0 bad', out), out
