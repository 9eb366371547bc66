"""Real-time scheduling of the chain's nodes (lct_ff.realtime, lct_ff.ros.realtime).

Real node processes (the runner, the EventsExecutor, Fast DDS), inspected from outside through
``/proc``: which threads of a running node are SCHED_FIFO (the executor and the user-data
reception thread; the watchdog one above; none of Fast DDS's other threads), the one-line
warning when the host refuses (the node started without CAP_SYS_NICE and CAP_IPC_LOCK, with
RLIMIT_RTPRIO 0), the watchdog dropping a runaway callback to normal scheduling with an ERROR
on /diagnostics, and SIGINT ending a node within 2 s even while a real-time callback never
returns. The container runs as root, so SCHED_FIFO is granted unless a test takes it away.
"""
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
import pytest
from ros_helpers import ROOT, NodeProcess, RosTestContext, poll_until

from lct_ff.errors import LctFfError
from lct_ff.realtime import (
    CAP_SYS_NICE,
    RealtimeConfig,
    fastdds_user_data_threads,
    has_capability,
    parse_cpu_list,
    thread_names,
    thread_policy,
)
from lct_ff.ros import convert

T0 = 1_000_000_000_000          # 1000 s: synthetic stamps, far in the node clock's past
DT = 5_000_000                  # 200 Hz
BUSY = ROOT / 'test' / 'busy_gyro_calibrator.py'

needs_fifo = pytest.mark.skipif(not has_capability(CAP_SYS_NICE),
                                reason='this host grants no CAP_SYS_NICE (SCHED_FIFO refused)')


def _domain() -> int:
    return int(os.environ.get('ROS_DOMAIN_ID', '0'))


def _threads(pid: int) -> dict[int, tuple[str, str, int]]:
    """``{tid: (name, policy, priority)}`` of a process, from /proc."""
    out = {}
    for tid, name in thread_names(pid).items():
        pol = thread_policy(tid, pid)
        if pol is not None:
            out[tid] = (name, *pol)
    return out


def _wait_log(node: NodeProcess, text: str, timeout_s: float = 30.0) -> str:
    assert poll_until(lambda: text in node.output() or node.proc.poll() is not None,
                      timeout_s), f'no {text!r} in the log:\n{node.output()}'
    assert node.proc.poll() is None, node.output()
    return node.output()


def _stop_timed(node: NodeProcess) -> tuple[int, float]:
    t0 = time.monotonic()
    code = node.stop(timeout_s=10.0)
    return code, time.monotonic() - t0


@pytest.fixture(scope='module')
def probe():
    ctx = RosTestContext('realtime_probe')
    ctx.subscribe(DiagnosticArray, '/diagnostics', qos=50)
    yield ctx
    ctx.close()


# --------------------------------------------------------------------------------------------
# the Linux side, no ROS
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize('text, cpus', [('', ()), (' ', ()), ('1', (1,)), ('0,2-3', (0, 2, 3)),
                                        ('3,1', (1, 3))])
def test_cpu_lists(text, cpus):
    assert parse_cpu_list(text) == cpus


@pytest.mark.parametrize('text', ['a', '1-', '-1', '3-1', '1,,2'])
def test_bad_cpu_list_names_the_text(text):
    with pytest.raises(LctFfError, match='cpu_affinity must be empty'):
        parse_cpu_list(text)


@pytest.mark.parametrize('prio', [-1, 100, 1.5, True])
def test_priority_outside_0_99_is_refused(prio):
    with pytest.raises(LctFfError, match='thread_priority must be an integer 0..99'):
        RealtimeConfig(thread_priority=prio)


def test_user_data_threads_are_told_from_discovery_by_their_port(monkeypatch):
    """Fast DDS's default mapping: domain 44, participant 0 -> discovery 18410, user data
    18411; participant 3 -> 18417. Names without a port, or another domain's, never match."""
    import lct_ff.realtime as rt
    names = {1: 'dds.udp.18410', 2: 'dds.udp.18411', 3: 'dds.shm.18417', 4: 'dds.asyn.0.0',
             5: 'dds.ev.0', 6: 'dds.udp.7000', 7: 'dds.shm.wdog', 8: 'dds.udp.18661',
             9: 'python'}
    monkeypatch.setattr(rt, 'thread_names', lambda pid='self': names)
    assert fastdds_user_data_threads(44) == [2, 3]
    assert fastdds_user_data_threads(45) == [8]


# --------------------------------------------------------------------------------------------
# a running node
# --------------------------------------------------------------------------------------------
@needs_fifo
def test_only_the_callback_threads_of_a_running_node_are_fifo(tmp_path):
    """gyro_calibrator with its defaults: the executor thread (the main one) and the thread
    that receives its samples run SCHED_FIFO 50, Fast DDS's timed-events thread 49, the
    watchdog 51; every other thread (Fast DDS's discovery reception, asynchronous writer and
    shared-memory watchdog, rclpy's and numpy's) keeps normal scheduling. SIGINT then ends it
    within 2 s, status 0."""
    node = NodeProcess('gyro_calibrator', log_dir=tmp_path)
    try:
        log = _wait_log(node, 'spinning ')
        assert 'real time: SCHED_FIFO 50' in log and 'memory locked' in log, log
        # the watchdog names itself once started
        assert poll_until(lambda: 'rt-watchdog' in thread_names(node.pid).values(), 5.0)
        th = _threads(node.pid)
        fifo = {t: v for t, v in th.items() if v[1] == 'SCHED_FIFO'}
        user = fastdds_user_data_threads(_domain(), node.pid)
        events = [t for t, v in th.items() if v[0].startswith('dds.ev.')]
        watchdog = [t for t, v in th.items() if v[0] == 'rt-watchdog']
        assert len(user) == 1 and len(events) == 1 and len(watchdog) == 1, th
        assert fifo == {node.pid: (th[node.pid][0], 'SCHED_FIFO', 50),
                        user[0]: (th[user[0]][0], 'SCHED_FIFO', 50),
                        events[0]: (th[events[0]][0], 'SCHED_FIFO', 49),
                        watchdog[0]: ('rt-watchdog', 'SCHED_FIFO', 51)}, th
        normal = {v[0] for t, v in th.items() if t not in fifo}
        # the threads the middleware runs for itself are there, and normal: the asynchronous
        # writer, the discovery reception, the shared-memory watchdog
        assert any(n.startswith('dds.asyn') for n in normal), th
        assert any(n.startswith('dds.udp.') for n in normal), th
        assert 'dds.shm.wdog' in normal, th
        assert len(th) - len(fifo) >= 6, th
        with open(f'/proc/{node.pid}/status') as f:
            assert int(next(ln for ln in f if ln.startswith('VmLck:')).split()[1]) > 0
    finally:
        code, took = _stop_timed(node)
    assert code == 0 and took < 2.0, (code, took, node.output())


def test_refused_realtime_is_one_warning_and_the_node_runs_on(tmp_path):
    """Without CAP_SYS_NICE and CAP_IPC_LOCK (capsh drops them from the bounding set before
    the exec, so not even root gets them back) and with RLIMIT_RTPRIO 0: one WARN line names
    what was refused and how to allow it; the node spins with every thread SCHED_OTHER."""
    if has_capability(CAP_SYS_NICE):
        if shutil.which('capsh') is None:
            pytest.skip('capsh is not installed: no way to drop CAP_SYS_NICE here')
        prefix = ['capsh', '--drop=cap_sys_nice,cap_ipc_lock', '--', '-c',
                  'ulimit -r 0 && exec "$@"', 'sh']
    else:
        prefix = []          # the host refuses already
    log_path = tmp_path / 'refused.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(prefix + [sys.executable, '-m', 'lct_ff.nodes.gyro_calibrator'],
                                cwd=ROOT, env={**os.environ, 'PYTHONPATH': str(ROOT)},
                                stdout=log, stderr=subprocess.STDOUT)
    try:
        assert poll_until(lambda: 'spinning ' in log_path.read_text()
                          or proc.poll() is not None, 30.0), log_path.read_text()
        assert proc.poll() is None, log_path.read_text()
        text = log_path.read_text()
        warn = [ln for ln in text.splitlines() if 'real time refused' in ln]
        assert len(warn) == 1, text
        line = warn[0]
        assert line.startswith('[WARN]'), line
        for part in ('SCHED_FIFO priority 50', 'CAP_SYS_NICE', 'RLIMIT_RTPRIO 0', 'mlockall',
                     'limits.conf', 'rtprio', 'memlock', '--cap-add=sys_nice',
                     'thread_priority:=0'):
            assert part in line, (part, line)
        assert {v[1] for v in _threads(proc.pid).values()} == {'SCHED_OTHER'}
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=10)
    assert code == 0, log_path.read_text()


def test_bad_cpu_affinity_exits_2_naming_it(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'lct_ff.nodes.gyro_calibrator', '--ros-args',
                          '-p', 'cpu_affinity:=0-'], cwd=ROOT, capture_output=True, text=True,
                         timeout=60, env={**os.environ, 'PYTHONPATH': str(ROOT)})
    assert res.returncode == 2, res.stderr
    err = [ln for ln in res.stderr.splitlines() if 'error' in ln]
    assert len(err) == 1 and "'cpu_affinity'" in err[0] and "'0-'" in err[0], res.stderr


@needs_fifo
def test_watchdog_drops_a_runaway_callback_and_reports_error(probe, tmp_path):
    """A callback on the CPU for 3 s (test/busy_gyro_calibrator.py): after its real-time
    threads used > 80 % of a core over 2 s the watchdog drops them to SCHED_OTHER (while the
    callback still runs), the node reports ERROR on /diagnostics for good and goes on
    calibrating."""
    from busy_gyro_calibrator import BUSY_S, BUSY_X
    ros = probe
    node = NodeProcess('gyro_calibrator', log_dir=tmp_path, script=BUSY)
    try:
        out = ros.received.setdefault('/gyro/rate', [])
        ros.subscribe(Vector3Stamped, '/gyro/rate')
        pub = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        ros.wait_matched(pub, 1, 30.0)
        _wait_log(node, 'spinning ')
        assert thread_policy(node.pid, node.pid) == ('SCHED_FIFO', 50)
        pub.publish(convert.vector3_stamped(T0, [0.01, 0.0, 0.0], 'gyro'))
        ros.wait(lambda: len(out) == 1, 10.0, 'the first calibrated rate')
        t0 = time.monotonic()
        pub.publish(convert.vector3_stamped(T0 + DT, [BUSY_X, 0.0, 0.0], 'gyro'))
        assert poll_until(lambda: thread_policy(node.pid, node.pid)[0] == 'SCHED_OTHER',
                          BUSY_S + 1.0), 'the busy executor thread stayed SCHED_FIFO'
        took = time.monotonic() - t0
        # not before 80 % of the 2 s window is used up, and before the 3 s callback ended
        assert 1.5 <= took < BUSY_S, took
        d = ros.wait_diagnostics('gyro_calibrator', lambda d: d['level'] == 'ERROR',
                                 timeout_s=10.0)
        assert d['message'].startswith('real-time watchdog: its real-time threads used'), d
        assert 'dropped to SCHED_OTHER by the watchdog' in d['values']['realtime'], d
        assert float(d['values']['realtime/peak_core_share']) > 0.8
        pub.publish(convert.vector3_stamped(T0 + 2 * DT, [0.01, 0.0, 0.0], 'gyro'))
        ros.wait(lambda: len(out) == 3, 10.0, 'a calibrated rate after the runaway')
        # for good: every thread but the watchdog (which still keeps the stop deadline)
        assert [v for v in _threads(node.pid).values()
                if v[1] == 'SCHED_FIFO' and v[0] != 'rt-watchdog'] == []
        d = ros.wait_diagnostics('gyro_calibrator', lambda d: d['level'] == 'ERROR'
                                 and d['values'].get('count/gyro/rate') == '3', timeout_s=10.0)
    finally:
        code, took = _stop_timed(node)
    assert code == 0 and took < 2.0, (code, took)
    log = node.output()
    assert log.count('real-time watchdog:') == 1 and '[ERROR]' in log, log


@needs_fifo
def test_sigint_ends_a_node_within_2_s_while_a_realtime_callback_never_returns(probe,
                                                                              tmp_path):
    """SIGINT while the executor thread (SCHED_FIFO) spins in a callback that would take a
    minute: the stop deadline dumps the stacks and ends the process 1.5 s after the shutdown
    request (status 1, said in the log)."""
    from busy_gyro_calibrator import STUCK_X
    ros = probe
    node = NodeProcess('gyro_calibrator', log_dir=tmp_path, script=BUSY)
    try:
        pub = ros.publisher(Vector3Stamped, '/gyro/rate_raw')
        ros.wait_matched(pub, 1, 30.0)
        _wait_log(node, 'spinning ')
        cpu0 = _cpu_ticks(node.pid)
        pub.publish(convert.vector3_stamped(T0, [STUCK_X, 0.0, 0.0], 'gyro'))
        # the callback is running (on the CPU) and still real-time
        assert poll_until(lambda: _cpu_ticks(node.pid) - cpu0 >= 20, 10.0)
        assert thread_policy(node.pid, node.pid) == ('SCHED_FIFO', 50)
    finally:
        code, took = _stop_timed(node)
    log = node.output()
    assert took < 2.0, (took, log)
    assert code == 1 and 'did not end within 1.5 s of the shutdown request' in log, log
    assert '_busy_correct' in log          # the stack of the callback that did not return


def _cpu_ticks(pid: int) -> int:
    """utime + stime of the main thread (clock ticks)."""
    fields = Path(f'/proc/{pid}/task/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return int(fields[11]) + int(fields[12])


# --------------------------------------------------------------------------------------------
# the bench's side
# --------------------------------------------------------------------------------------------
def test_bench_kills_and_names_a_node_that_ignores_sigint(capfd):
    from lct_ff.bench.graph import _stop
    quick = subprocess.Popen([sys.executable, '-c',
                              'import signal, time\n'
                              'signal.signal(signal.SIGINT, signal.SIG_DFL)\n'
                              'print("ready", flush=True); time.sleep(30)'],
                             stdout=subprocess.PIPE, text=True)
    assert quick.stdout.readline() == 'ready\n'
    stubborn = subprocess.Popen([sys.executable, '-c',
                                 'import signal, sys, time\n'
                                 'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                                 'print("ready", flush=True); time.sleep(30)'],
                                stdout=subprocess.PIPE, text=True)
    assert stubborn.stdout.readline() == 'ready\n'
    t0 = time.monotonic()
    codes = _stop([('quick', quick), ('stubborn', stubborn)], {}, timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0
    assert codes['quick'] == -signal.SIGINT
    assert codes['stubborn'].startswith('killed (no exit 1 s after SIGINT)')
    err = capfd.readouterr().err
    assert 'bench: WARNING: stubborn did not end within 1 s of SIGINT and was killed' in err


def test_competing_load_is_bounded_and_stopped():
    from lct_ff.bench.load import CompetingLoad
    with CompetingLoad(2, limit_s=30.0) as load:
        assert load.running() == 2
        procs = list(load.procs)
    assert all(p.poll() is not None for p in procs)
    short = CompetingLoad(1, limit_s=0.3).start()
    assert short.procs[0].wait(timeout=10) == 0          # ends on its own at its limit
    short.stop()
    with pytest.raises(LctFfError, match='--competing-load must be within 0..64'):
        CompetingLoad(-1, 1.0)


def test_load_figures_and_their_comparison():
    from lct_ff.bench.load import format_load_comparison, load_figures

    def summary(sent, withheld, p99, fov, level='OK'):
        return {'fsm_commands': sent, 'stale_commands_withheld': withheld,
                'latency_ms': {'median': 1.2, 'p99': p99},
                'pointing': {'in_fov_fraction': fov}, 'loadavg': '2.00 1.50 1.00',
                'nodes': {'fsm_commander': {'level': level, 'message': 'm', 'values': {
                    'realtime': 'SCHED_FIFO 50 on executor thread(s)'}},
                          'attitude_propagator': {'level': 'OK', 'message': 'ok',
                                                  'values': {'gyro_gap_max_s': '0.005'}}}}
    quiet = load_figures(summary(9000, 0, 3.0, 0.633))
    loaded = load_figures(summary(9000, 9, 4.5, 0.628, level='WARN'))
    # the commander's count includes the withheld commands (computed, never sent)
    assert loaded['withheld_percent'] == pytest.approx(100 * 9 / 9000)
    assert loaded['in_fov_percent'] == pytest.approx(62.8)
    assert loaded['gyro_gap_max_s'] == pytest.approx(0.005)
    assert loaded['nodes_not_ok'] == {'fsm_commander': 'WARN (m)'}
    text = format_load_comparison(quiet, loaded, 2)
    assert 'withheld 0.100 % (goal < 0.1)' in text and 'p99 4.50 ms (goal <= 5)' in text
    assert 'in FOV -0.50 points vs quiet (goal within 1)' in text
    assert 'node health (quiet): every node OK' in text
    assert 'node health (loaded): fsm_commander WARN (m)' in text
