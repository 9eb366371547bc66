"""Player: the pure schedule (offset, duration, rate, loop, selection, remap) and the node
replaying a bag to a subscriber in another process over Fast DDS, with /clock."""
from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import pytest
from rclpy.serialization import serialize_message
from ros_helpers import child_env
from std_msgs.msg import String

from lct_ff.bag import BagWriter, BagWriterSettings
from lct_ff.bag.playback import PlaybackSettings, parse_remaps, played_topics, schedule
from lct_ff.bag.select import TopicFilter
from lct_ff.errors import LctFfError

ROOT = Path(__file__).resolve().parents[1]
T0_NS = 1_765_000_000 * 10**9
RELIABLE = [{'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
             'durability': 'volatile', 'deadline': {'sec': 0, 'nsec': 0},
             'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
             'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
             'avoid_ros_namespace_conventions': False}]
LATCHED = [{**RELIABLE[0], 'durability': 'transient_local'}]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """2 s of /gyro/rate at 50 Hz (x = index), /note at 5 Hz, one latched target."""
    path = tmp_path_factory.mktemp('play') / 'src'
    with BagWriter(path, BagWriterSettings(chunk_size_bytes=4096)) as w:
        w.add_topic('/gyro/rate', 'geometry_msgs/msg/Vector3Stamped', RELIABLE)
        w.add_topic('/note', 'std_msgs/msg/String', RELIABLE)
        w.add_topic('/lct/target_attitude', 'geometry_msgs/msg/QuaternionStamped', LATCHED)
        q = QuaternionStamped()
        q.quaternion.w = 1.0
        w.write('/lct/target_attitude', serialize_message(q), T0_NS)
        for i in range(100):
            t = T0_NS + i * 20_000_000
            m = Vector3Stamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 10**9)
            m.vector.x = float(i)
            w.write('/gyro/rate', serialize_message(m), t, t)
            if i % 10 == 0:
                w.write('/note', serialize_message(String(data=f'n{i}')), t + 1)
    return path


def test_schedule_window_rate_and_remap(bag):
    s = PlaybackSettings(rate=2.0, start_offset_s=0.5, duration_s=1.0,
                         topics=TopicFilter(topics=('/gyro/rate',)),
                         remap=parse_remaps(['/gyro/rate:=/replay/rate']))
    items = list(schedule(bag, s))
    # bag time 0.5 s .. 1.5 s inclusive at 20 ms: indices 25..75
    assert [it.raw.log_time_ns for it in items] == [T0_NS + i * 20_000_000
                                                    for i in range(25, 76)]
    assert {it.topic for it in items} == {'/replay/rate'}
    # wall offsets: bag time since the window start divided by the rate (exact arithmetic)
    assert [round(it.wall_s, 9) for it in items] == [round(k * 0.010, 9) for k in range(51)]
    assert played_topics(bag, s) == {'/replay/rate': ('geometry_msgs/msg/Vector3Stamped',
                                                      RELIABLE, '/gyro/rate')}


def test_schedule_loop_repeats_window(bag):
    s = PlaybackSettings(rate=1.0, duration_s=0.1, topics=TopicFilter(topics=('/gyro/rate',)),
                         loop=True)
    items = list(schedule(bag, s, max_loops=3))
    assert [it.loop_index for it in items] == [0] * 6 + [1] * 6 + [2] * 6
    assert [it.raw.data for it in items[:6]] == [it.raw.data for it in items[6:12]]
    # the next pass starts one message interval (20 ms) after the last message of the pass
    assert items[6].wall_s == pytest.approx(items[5].wall_s + 0.020, abs=1e-9)
    walls = [it.wall_s for it in items]
    assert walls == sorted(walls)


def test_schedule_all_topics_in_log_order(bag):
    items = list(schedule(bag, PlaybackSettings()))
    assert len(items) == 1 + 100 + 10
    times = [it.raw.log_time_ns for it in items]
    assert times == sorted(times)


@pytest.mark.parametrize('kwargs, match', [
    ({'rate': 0.0}, 'rate'), ({'rate': float('inf')}, 'rate'),
    ({'start_offset_s': -1.0}, 'start_offset_s'), ({'duration_s': float('nan')}, 'duration_s')])
def test_playback_settings_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        PlaybackSettings(**kwargs)


@pytest.mark.parametrize('items, expected', [
    (['/a:=/b', ''], {'/a': '/b'}), ([''], {}), (['/a:=/b', '/c:=/d'], {'/a': '/b', '/c': '/d'})])
def test_parse_remaps(items, expected):
    assert parse_remaps(items) == expected


@pytest.mark.parametrize('bad', ['/a=/b', 'a:=/b', '/a:=b', '/a:='])
def test_parse_remaps_rejects(bad):
    with pytest.raises(LctFfError, match='/from:=/to'):
        parse_remaps([bad])


SUBSCRIBER = r'''
import json, sys, time
sys.path.insert(0, {root!r})
from lct_ff.env import apply_safe_defaults
apply_safe_defaults()
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, DurabilityPolicy, ReliabilityPolicy
from geometry_msgs.msg import Vector3Stamped, QuaternionStamped
from rosgraph_msgs.msg import Clock
rclpy.init()
node = Node('test_subscriber')
got = {{'rate': [], 'clock': [], 'target': 0}}
def on_rate(m):
    got['rate'].append([m.vector.x, time.monotonic()])
node.create_subscription(Vector3Stamped, '/replay/rate', on_rate, QoSProfile(depth=1000))
# best-effort, as rclpy's time source subscribes (a reliable reader would not match
# the player's best-effort /clock)
node.create_subscription(Clock, '/clock',
    lambda m: got['clock'].append(m.clock.sec * 10**9 + m.clock.nanosec),
    QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
node.create_subscription(QuaternionStamped, '/lct/target_attitude',
    lambda m: got.__setitem__('target', got['target'] + 1),
    QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
print('ready', flush=True)
end = time.monotonic() + {timeout}
while time.monotonic() < end and len(got['rate']) < {want}:
    rclpy.spin_once(node, timeout_sec=0.05)
end = time.monotonic() + 0.3
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(got), flush=True)
'''


def _player(bag, *params):
    args = [sys.executable, '-m', 'lct_ff.nodes.player', '--ros-args', '-p', f'bag:={bag}']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _subscriber(want, timeout=30):
    proc = subprocess.Popen(
        [sys.executable, '-c', SUBSCRIBER.format(root=str(ROOT), want=want, timeout=timeout)],
        env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'ready'
    return proc


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_player_replays_window_with_timing_and_clock(bag):
    import json
    sub = _subscriber(want=51)
    player = _player(bag, 'rate:=2.0', 'start_offset_s:=0.5', 'duration_s:=1.0',
                     'topics:=[/gyro/rate, /lct/target_attitude]',
                     "remap:=['/gyro/rate:=/replay/rate']", 'wait_for_subscribers_s:=20.0',
                     'publish_clock:=true')
    out, _ = player.communicate(timeout=60)
    assert player.returncode == 0, out       # exit_when_done: the node ends by itself
    got = json.loads(sub.communicate(timeout=60)[0].strip().splitlines()[-1])
    assert [r[0] for r in got['rate']] == [float(i) for i in range(25, 76)]
    # 1 s of bag time at rate 2 -> 0.5 s of wall time between first and last; the margin is
    # for scheduling on a shared, loaded 2-core machine; rate 1 would give 1.0 s, rate 4 0.25
    span = got['rate'][-1][1] - got['rate'][0][1]
    assert 0.4 < span < 0.8, span
    clock = got['clock']
    assert clock, 'no /clock received'
    lo, hi = T0_NS + 500_000_000, T0_NS + 1_500_000_000
    assert all(lo <= c <= hi for c in clock)
    assert clock == sorted(clock)
    # /clock between messages at ~100 Hz of bag time: over 1 s of bag time, > 50 ticks
    assert len(clock) > 50
    assert got['target'] == 0    # outside the played window (recorded at t = 0)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_player_loops_until_stopped(bag):
    import json
    sub = _subscriber(want=30)
    player = _player(bag, 'rate:=5.0', 'duration_s:=0.1', 'loop:=true',
                     'topics:=[/gyro/rate]', "remap:=['/gyro/rate:=/replay/rate']",
                     'wait_for_subscribers_s:=20.0')
    got = json.loads(sub.communicate(timeout=60)[0].strip().splitlines()[-1])
    player.send_signal(signal.SIGINT)
    out, _ = player.communicate(timeout=30)
    assert player.returncode == 0, out
    xs = [r[0] for r in got['rate']]
    assert got['clock'] == []      # /clock only with publish_clock (ros2 bag play --clock)
    assert len(xs) >= 30
    # passes of the same six samples 0..5, in order
    assert xs[:30] == [float(i % 6) for i in range(30)]


@pytest.mark.ros
@pytest.mark.timeout(60)
@pytest.mark.parametrize('params, match', [
    (['rate:=0.0'], 'rate'), ([], "'bag'"), (["remap:=['a:=b']"], '/from:=/to')])
def test_player_rejects_bad_parameters(bag, params, match):
    args = [sys.executable, '-m', 'lct_ff.nodes.player', '--ros-args']
    if params != [] or match != "'bag'":
        args += ['-p', f'bag:={bag}']
    for p in params:
        args += ['-p', p]
    start = time.monotonic()
    proc = subprocess.run(args, cwd=ROOT, env=child_env(), capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2, proc.stderr
    assert match in proc.stderr and time.monotonic() - start < 30


@pytest.mark.parametrize('items, expected', [
    (['/a:=2', ''], {'/a': 2}), ([''], {}), (['/a:=1', '/b:=3'], {'/a': 1, '/b': 3})])
def test_parse_counts(items, expected):
    from lct_ff.bag.playback import parse_counts
    assert parse_counts(items) == expected


@pytest.mark.parametrize('bad', ['/a:=0', '/a:=x', 'a:=2', '/a=2'])
def test_parse_counts_rejects(bad):
    from lct_ff.bag.playback import parse_counts
    with pytest.raises(LctFfError, match='/topic:=N'):
        parse_counts([bad])
