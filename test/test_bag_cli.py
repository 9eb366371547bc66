"""``lct-ff bag info|record -a|play --clock``: ros2 bag's layout and habits, against real files
and processes (the rates checked against rosbags, an independent reader)."""
from __future__ import annotations

import collections
from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest
from ros_helpers import CLI_CODE, SCRIPT_HEAD, RosTestContext, child_env, run_cli
from rosbags.highlevel import AnyReader

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'test' / 'data' / 'bench_bag'


def _rosbags_rates(path) -> dict[str, tuple[int, float]]:
    times = collections.defaultdict(list)
    with AnyReader([Path(path)]) as r:
        for c, t, _ in r.messages():
            times[c.topic].append(t)
    return {k: (len(v), (len(v) - 1) / ((max(v) - min(v)) * 1e-9)) for k, v in times.items()}


def test_bag_info_layout_and_rates_over_each_topics_own_span():
    out = run_cli('bag', 'info', str(BAG))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    # ros2 bag info's layout: a blank line, then the labels in a 19-character column
    assert lines[0] == ''
    labels = [ln[:19] for ln in lines[1:] if not ln.startswith(' ' * 19)]
    assert labels == ['Files:             ', 'Bag size:          ', 'Storage id:        ',
                      'ROS Distro:        ', 'Compression:       ', 'Duration:          ',
                      'Start:             ', 'End:               ', 'Messages:          ',
                      'Topic information: ', 'Service:           ', 'Service information: '[:19]]
    assert 'Storage id:        mcap' in lines and 'ROS Distro:        jazzy' in lines
    assert re.search(r'\nDuration:          \d+\.\d{9}s\n', out.stdout)
    assert re.search(r'\nStart:             [A-Z][a-z]{2} [ \d]\d \d{4} \d\d:\d\d:\d\d\.\d{9} '
                     r'\(\d+\.\d{9}\)\n', out.stdout)
    want = _rosbags_rates(BAG)
    rows = re.findall(r'Topic: (\S+) +\| Type: (\S+) +\| Count: (\d+) +\| Serialization '
                      r'Format: cdr \| Rate: ([0-9.]+) Hz', out.stdout)
    assert {r[0] for r in rows} == set(want)
    for topic, _type, count, rate in rows:
        n, hz = want[topic]
        assert int(count) == n, topic
        # (n - 1) / (last - first) of the topic itself: 200 Hz streams read 200, not the
        # ~151 Hz that dividing by the whole bag (with its lead) gave; 0.005 = print rounding
        assert float(rate) == pytest.approx(hz, abs=0.005), topic
    stream = dict((r[0], float(r[3])) for r in rows)
    assert all(abs(stream[t] - 200.0) < 0.1 for t in ('/gyro/rate_raw', '/truth/attitude'))
    assert f'\nMessages:          {sum(n for n, _ in want.values())}\n' in out.stdout


@pytest.mark.parametrize('args, match', [
    ([], 'or -a/--all for every topic'),
    (['-a', '/x'], '-a/--all records every topic; do not name topics too'),
])
def test_bag_record_needs_topics_or_all(args, match, tmp_path):
    out = run_cli('bag', 'record', '-o', str(tmp_path / 'b'), *args)
    assert out.returncode == 2 and match in out.stderr, out.stderr


PUBLISHER = SCRIPT_HEAD + r'''
from rclpy.node import Node
from std_msgs.msg import String
rclpy.init()
node = Node('rec_publisher')
a = node.create_publisher(String, '/rec/a', 10)
b = node.create_publisher(String, 'rec/b', 10)
i = [0]
def tick():
    a.publish(String(data=f'a{{i[0]}}')); b.publish(String(data=f'b{{i[0]}}')); i[0] += 1
node.create_timer(0.02, tick)
print('up', flush=True)
end = time.monotonic() + 120
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
'''


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_bag_record_all(tmp_path):
    pub = subprocess.Popen([sys.executable, '-c', PUBLISHER.format(root=str(ROOT))],
                           env=child_env(), stdout=subprocess.PIPE, text=True)
    bag = tmp_path / 'all'
    mcap = bag / 'all_0.mcap'
    try:
        assert pub.stdout.readline().strip() == 'up'
        rec = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bag', 'record', '-a', '-o',
                                str(bag)], cwd=ROOT, env=child_env(), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        ros = RosTestContext('rec_probe')
        try:
            # both topics are being recorded: the recorder's subscriptions are in the graph
            ros.wait(lambda: all(ros.node.count_subscribers(t) >= 1
                                 for t in ('/rec/a', '/rec/b')), 60.0, 'the recorder')
            n0 = mcap.stat().st_size if mcap.exists() else 0
            # then a chunk flushed after that (flush period 1 s) holds both
            ros.wait(lambda: mcap.exists() and mcap.stat().st_size > n0 + 2000, 60.0,
                     'a chunk on disk')
        finally:
            ros.close()
            rec.send_signal(signal.SIGINT)
            out, _ = rec.communicate(timeout=30)
        assert rec.returncode == 0, out
    finally:
        pub.kill()
        pub.wait(timeout=10)
    counts = collections.Counter()
    with AnyReader([bag]) as r:
        for c, _, _ in r.messages():
            counts[c.topic] += 1
    assert counts['/rec/a'] >= 1 and counts['/rec/b'] >= 1, counts


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_bag_play_clock_only_with_the_option_and_best_effort():
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    ros = RosTestContext('play_probe')
    procs = []
    try:
        clock = []
        ros.node.create_subscription(
            Clock, '/clock', lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
        ros.subscribe(Vector3Stamped, '/gyro/rate')

        def play(*extra):
            p = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bag', 'play', str(BAG),
                                  '--topics', '/gyro/rate', '--start-offset', '10', '--loop',
                                  '--duration', '1', *extra], cwd=ROOT, env=child_env(),
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            procs.append(p)
            return p

        def stop(p):
            p.send_signal(signal.SIGINT)
            out, _ = p.communicate(timeout=30)
            assert p.returncode == 0, out

        # without --clock: the bag plays, and nothing publishes /clock
        got = ros.received['/gyro/rate']
        p = play()
        ros.wait(lambda: len(got) >= 50, 60.0, '50 played messages')
        assert ros.node.count_publishers('/clock') == 0 and clock == []
        stop(p)
        # with --clock: a best-effort /clock publisher, carrying the played bag time
        p = play('--clock', '50')
        ros.wait(lambda: len(clock) >= 20, 60.0, '20 /clock messages')
        info = ros.node.get_publishers_info_by_topic('/clock')
        assert len(info) == 1
        assert info[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        stop(p)
        from lct_ff.bag import bag_info
        b = bag_info(BAG)
        lo, hi = b.start_ns + 10 * 10**9, b.start_ns + 11 * 10**9
        assert all(lo <= c <= hi for c in clock), (lo, hi, clock[:3])
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        ros.close()
