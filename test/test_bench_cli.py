"""``lct-ff bench --composed`` end to end through the CLI: all nodes in one process, the JSON
summary has the documented shape, the run loses nothing and stops cleanly."""
import json
import re
import shlex
import signal
import subprocess
import sys

import psutil
import pytest
from ros_helpers import CLI_CODE, ROOT, poll_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_composed_bench_through_the_cli(tmp_path):
    out = tmp_path / 'summary.json'
    res = subprocess.run([sys.executable, '-c', CLI_CODE, 'bench', '--composed', '--duration',
                          '8', '--json', str(out), '--no-record', '--quiet', '--no-ff-off-run',
                          '--run-dir', str(tmp_path / 'run')],
                         cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert 'pointing error RMSE' in res.stdout and '/fsm/command' in res.stdout
    s = json.loads(out.read_text())
    assert s['mode'] == 'composed' and s['exit_codes'] == {'composed': 0}
    assert set(s['cpu_percent_of_one_core']) == {'composed'}
    for topic in ('/gyro/rate_raw', '/gyro/rate', '/lct/attitude', '/fsm/command'):
        e = s['topics'][topic]
        assert {'rate_hz', 'count'} <= set(e)
        assert e['lost'] == 0 and e['count'] == e['expected'] >= 7.7 * 200, (topic, e)
    assert s['chain_lost'] == {k: 0 for k in s['chain_lost']}
    # same scenario and seed offline: the estimates are the same samples, those that reached
    # the propagator before their (late) update on their previous arc (see test_bench.py)
    assert s['rmse_alpha_deg'] == pytest.approx(
        s['offline_match']['rmse_alpha_offline_as_published_deg'], rel=0.01), s['offline_match']
    assert s['fsm_saturated'] is not None and s['latency_ms']['n'] > 0


def _start_bench(tmp_path, ignore_sigint=False, extra=()):
    """A 120 s bench through the CLI, in its own namespace; returns (process, node processes)
    once its graph has formed (the start-up line on stderr). ``ignore_sigint``: started with
    SIGINT ignored, as bash starts a background job (``trap '' INT`` survives the exec)."""
    log = open(tmp_path / 'bench.err', 'w')
    cmd = [sys.executable, '-c', CLI_CODE, 'bench', '--duration', '120', '--no-record',
           '--namespace', 'sig_' + re.sub('_+', '_', tmp_path.name[-12:]).strip('_'),
           '--no-ff-off-run',
           '--run-dir', str(tmp_path / 'run'), *extra]
    if ignore_sigint:
        cmd = ['/bin/sh', '-c', "trap '' INT; exec " + shlex.join(cmd)]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log, text=True)
    assert poll_until(lambda: 'graph formed' in (tmp_path / 'bench.err').read_text()
                      or p.poll() is not None, 180.0), 'no graph after 180 s'
    assert p.poll() is None, (tmp_path / 'bench.err').read_text()[-3000:]
    nodes = [c for c in psutil.Process(p.pid).children() if 'lct_ff.nodes' in ' '.join(
        c.cmdline())]
    assert len(nodes) >= 5, [c.cmdline() for c in nodes]
    return p, nodes


@pytest.mark.timeout(400)
@pytest.mark.parametrize('sig, code', [('SIGINT', 130), ('SIGTERM', 143)])
def test_a_signal_to_the_bench_process_alone_stops_the_run_and_its_nodes(tmp_path, sig, code):
    """``kill -INT <bench pid>`` (not the terminal's process group): the run ends early, every
    node is stopped, the exit status is the shell's for that signal. SIGINT is also ignored
    at start here, as bash does for a background job, and still stops the run."""
    p, nodes = _start_bench(tmp_path, ignore_sigint=sig == 'SIGINT')
    try:
        p.send_signal(getattr(signal, sig))
        assert p.wait(timeout=60) == code, (tmp_path / 'bench.err').read_text()[-3000:]
        _, alive = psutil.wait_procs(nodes, timeout=30)
        assert not alive, [c.cmdline() for c in alive]
        assert 'interrupted by' in (tmp_path / 'bench.err').read_text()
    finally:
        _kill_all(p, nodes)


@pytest.mark.timeout(400)
def test_emulators_of_a_bench_killed_hard_stop_on_their_own(tmp_path):
    """The same for ``--hil-emulated``: the emulator process (hexapod TCP server, terminal on a
    pseudo-terminal) gets the parent-death signal too, so no port is left serving."""
    p, nodes = _start_bench(tmp_path, extra=['--hil-emulated'])
    emulators = [c for c in psutil.Process(p.pid).children()
                 if 'lct_ff.drivers.hil' in ' '.join(c.cmdline())]
    try:
        assert len(emulators) == 1, [c.cmdline() for c in psutil.Process(p.pid).children()]
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        _, alive = psutil.wait_procs(nodes + emulators, timeout=30)
        assert not alive, [c.cmdline() for c in alive]
    finally:
        _kill_all(p, nodes + emulators)


def _kill_all(p, nodes) -> None:
    """A failed check must not leave a graph publishing for the tests after it."""
    for proc in nodes:
        try:
            proc.kill()
        except psutil.NoSuchProcess:
            pass
    if p.poll() is None:
        p.kill()
        p.wait()


@pytest.mark.timeout(400)
def test_nodes_of_a_bench_killed_hard_stop_on_their_own(tmp_path):
    """SIGKILL (an OOM kill, a test's timeout) gives the bench no chance to stop its nodes: the
    kernel's parent-death signal does (runner.die_with_parent), so none is left publishing."""
    p, nodes = _start_bench(tmp_path)
    try:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        _, alive = psutil.wait_procs(nodes, timeout=30)
        assert not alive, [c.cmdline() for c in alive]
    finally:
        _kill_all(p, nodes)


@pytest.mark.parametrize('rate_hz, hold_s', [(200.0, 0.005), (1000.0, 0.005), (50.0, 0.02),
                                             (10.0, 0.1), (300.0, 2 / 300.0)])
def test_rate_option_keeps_the_gyro_noise_hold_on_the_sample_grid(tmp_path, rate_hz, hold_s):
    """``--rate-hz``: the gyro model's noise hold time (5 ms) must be a whole number of sample
    periods, or the gyro driver refuses its parameters (``--rate-hz 50`` used to end the bench
    with that error): kept where it is one, else rounded to the nearest, at least one."""
    from lct_ff.bench import BenchGraph, BenchOptions
    from lct_ff.sim.gyro_model import GyroModelConfig
    from lct_ff.sim.streams import gyro_model_config
    g = BenchGraph(BenchOptions(rate_hz=rate_hz, run_dir=tmp_path, quiet=True))
    gyro = g.params['gyro_driver']
    assert gyro['rate_hz'] == rate_hz
    assert gyro.get('noise_ts_s', GyroModelConfig.noise_ts_s) == pytest.approx(hold_s, rel=1e-12)
    gyro_model_config(gyro)                      # the driver's own check: accepted
