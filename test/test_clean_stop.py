"""Ctrl-C stops every node cleanly: exit status 0, no FATAL and no traceback, also when the
signal comes twice in quick succession (a terminal signals the whole process group and
``ros2 launch`` or ``lct-ff bench`` signals each child again), for SIGINT and SIGTERM.

Before the fix, a second SIGINT 30-100 ms after the first killed a node with -2 (Python's
finalisation had reset the handler) and a publish racing the shutdown was logged as FATAL with
a traceback by the EventsExecutor. The gaps below span that window; the graph is the bench's,
its managed nodes brought up through the lifecycle transitions.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from ros_helpers import CLI_CODE, ROOT, child_env

from lct_ff.bench import BenchGraph, BenchOptions

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: what a clean stop never prints (the EventsExecutor's FATAL is followed by
#: "Error occurred at:" and the traceback lines)
NOISE = ('FATAL', 'Traceback', 'Error occurred at', 'context is invalid')

#: (signal, seconds from the first to the second) per node of the bench graph, in its order
STOPS = [(signal.SIGINT, 0.0), (signal.SIGTERM, 0.03), (signal.SIGINT, 0.06),
         (signal.SIGINT, 0.09), (signal.SIGTERM, 0.05), (signal.SIGINT, 0.12)]


def _noise(text: str) -> list[str]:
    return [line for line in text.splitlines() if any(n in line for n in NOISE)]


def test_two_signals_to_every_node_of_the_running_bench(tmp_path):
    opts = BenchOptions(duration_s=60.0, run_dir=tmp_path, quiet=True, offline=False)
    with BenchGraph(opts) as g:
        names = list(g.procs)
        assert len(names) == len(STOPS)
        mon = g.monitor
        # data through the whole chain to the optical head: every node is mid-stream
        assert g.spin_until(lambda: len(mon.msgs.get('/fsm/command', [])) > 100
                            and len(mon.msgs.get('/optical/qpd', [])) > 100, 60.0)
        for spec in opts.specs:
            if spec.managed:       # brought up by the bench, not by autostart
                log = g.log_text_full(spec.name)
                assert 'autostart false' in log and f'[{spec.name}]: active' in log, log
        t0 = time.monotonic()
        for name in names:
            g.procs[name].send_signal(STOPS[names.index(name)][0])
        for name, (sig, gap) in sorted(zip(names, STOPS), key=lambda x: x[1][1]):
            while time.monotonic() < t0 + gap:
                time.sleep(0.001)
            if g.procs[name].poll() is None:
                g.procs[name].send_signal(sig)
        codes = {name: g.procs[name].wait(timeout=20.0) for name in names}
        logs = {name: g.log_text_full(name) for name in names}
    assert codes == {name: 0 for name in names}, {n: logs[n][-2000:] for n in names
                                                  if codes[n] != 0}
    assert {n: _noise(t) for n, t in logs.items()} == {n: [] for n in names}


def test_ctrl_c_on_lct_ff_bench_stops_every_node_cleanly(tmp_path):
    # as a terminal does it: SIGINT to the whole process group (the bench and every node), and
    # the bench then signals each node again
    out = tmp_path / 'run'
    proc = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bench', '--duration', '60',
                             '--output-dir', str(out), '--no-offline', '--no-ff-off-run'],
                            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        def started(name):
            logs = list(out.glob(f'**/{name}.log'))
            return bool(logs) and 'backend started, epoch' in logs[0].read_text()
        # the epoch is set (both sources started their backends): samples flow 1 s later
        deadline = time.monotonic() + 90.0
        while not (started('gyro_driver') and started('adcs_source')):
            assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        t_flow = time.monotonic() + 3.0
        while time.monotonic() < t_flow:          # mid-run: every node busy
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, signal.SIGINT)
        _stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr[-3000:]
    assert 'interrupted by SIGINT: the nodes were stopped' in stderr, stderr[-3000:]
    assert 'every one exited 0)' in stderr, stderr[-3000:]
    node_logs = {p.stem: p.read_text() for p in Path(out).glob('**/*.log')}
    assert {'adcs_source', 'gyro_driver', 'fsm_commander', 'recorder'} <= set(node_logs)
    assert {n: _noise(t) for n, t in node_logs.items()} == {n: [] for n in node_logs}
