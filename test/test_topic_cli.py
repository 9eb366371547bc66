"""``lct-ff topic list|echo|hz`` and ``lct-ff bag record|info|recover`` against real processes:
a publisher process, the CLI in another, Fast DDS between them."""
from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import CLI_CODE, SCRIPT_HEAD, child_env, run_cli
from std_msgs.msg import String

from lct_ff.bag import iter_raw
from lct_ff.cli.topic import message_to_dict, rate_stats
from lct_ff.errors import LctFfError

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.ros

PUBLISHER = SCRIPT_HEAD + r'''
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import Vector3Stamped
from std_msgs.msg import String
rclpy.init()
node = Node('cli_publisher')
rate_pub = node.create_publisher(Vector3Stamped, '/cli/rate', 10)
note_pub = node.create_publisher(String, '/cli/note',
                                 QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
i = [0]
def tick():
    m = Vector3Stamped(); m.header.frame_id = 'cli'
    m.vector.x = float(i[0]); m.vector.y = 0.5; m.vector.z = -2.0
    rate_pub.publish(m); note_pub.publish(String(data=f'n{{i[0]}}')); i[0] += 1
node.create_timer(1.0 / {hz}, tick)
print('up', flush=True)
end = time.monotonic() + {life}
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
'''


@pytest.fixture(scope='module')
def publisher():
    proc = subprocess.Popen([sys.executable, '-c', PUBLISHER.format(root=str(ROOT), hz=50,
                                                                    life=600)],
                            env=child_env(), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == 'up'
    yield proc
    proc.kill()
    proc.wait(timeout=10)


@pytest.mark.timeout(60)
def test_topic_list(publisher):
    out = run_cli('topic', 'list', '-v', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert any(ln.startswith('/cli/rate [geometry_msgs/msg/Vector3Stamped] 1 publisher(s)')
               for ln in lines), out.stdout
    assert any(ln.startswith('/cli/note [std_msgs/msg/String]') for ln in lines)


@pytest.mark.timeout(60)
def test_topic_echo(publisher):
    out = run_cli('topic', 'echo', '/cli/rate', '-n', '3', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    import yaml
    docs = [d for d in yaml.safe_load_all(out.stdout.replace('---\n', '\n---\n')) if d]
    assert len(docs) == 3
    xs = [d['vector']['x'] for d in docs]
    assert xs == [xs[0], xs[0] + 1, xs[0] + 2]     # consecutive samples, nothing skipped
    assert all(d['vector']['y'] == 0.5 and d['vector']['z'] == -2.0 and
               d['header']['frame_id'] == 'cli' for d in docs)
    # a best-effort publisher is received too (QoS adapted to the offer)
    out = run_cli('topic', 'echo', '/cli/note', '-n', '1', '--timeout', '20')
    assert out.returncode == 0 and re.match(r"data: n\d+", out.stdout), out.stdout


@pytest.mark.timeout(60)
def test_topic_hz(publisher):
    out = run_cli('topic', 'hz', '/cli/rate', '-n', '2', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    rates = [float(x) for x in re.findall(r'average rate: ([0-9.]+)', out.stdout)]
    assert len(rates) == 2
    # a 50 Hz ROS timer; 10 % covers scheduling jitter on a loaded 2-core machine
    assert abs(rates[-1] - 50.0) < 5.0, out.stdout


@pytest.mark.timeout(60)
def test_echo_without_publisher_fails_cleanly():
    out = run_cli('topic', 'echo', '/cli/nobody', '--timeout', '0.5')
    assert out.returncode == 2
    assert "no publisher on '/cli/nobody'" in out.stderr


def test_rate_stats_exact():
    s = rate_stats([0.0, 0.1, 0.2, 0.4])
    assert s['rate_hz'] == pytest.approx(1 / (0.4 / 3), rel=1e-12)
    assert (s['min_s'], s['max_s'], s['window']) == (pytest.approx(0.1), pytest.approx(0.2), 4)
    with pytest.raises(LctFfError, match='two messages'):
        rate_stats([1.0])


def test_message_to_dict():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    d = DiagnosticArray(status=[DiagnosticStatus(name='a', values=[KeyValue(key='k',
                                                                             value='v')])])
    out = message_to_dict(d)
    assert out['status'][0]['values'] == [{'key': 'k', 'value': 'v'}]
    assert out['header']['stamp'] == {'sec': 0, 'nanosec': 0}


COUNTER = SCRIPT_HEAD + r'''
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String
rclpy.init()
node = Node('counter')
pub = node.create_publisher(String, '/count', QoSProfile(depth=5000))
end = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.02)
for i in range({n}):
    pub.publish(String(data=f'{{i:08d}}'))
    if i % 100 == 99:
        time.sleep(0.005)
ok = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
print('acked' if ok else 'not acked', flush=True)
time.sleep(30)
'''


@pytest.mark.timeout(120)
def test_bag_record_sigkill_recover_loses_at_most_last_chunk(tmp_path):
    """The recorder (via ``lct-ff bag record``) killed with SIGKILL after it wrote every
    message: ``lct-ff bag recover`` returns a valid bag missing at most the open chunk."""
    from diagnostic_msgs.msg import DiagnosticArray
    from ros_helpers import RosTestContext
    chunk, n = 4096, 1000
    bag = tmp_path / 'killed'
    rec = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bag', 'record', '/count', '-o',
                            str(bag), '--chunk-size', str(chunk)], cwd=ROOT, env=child_env(),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pub = subprocess.Popen([sys.executable, '-c', COUNTER.format(root=str(ROOT), n=n)],
                           env=child_env(), stdout=subprocess.PIPE, text=True)
    ros = RosTestContext('bag_kill_probe')
    try:
        ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
        # every sample acknowledged = received by the recorder's reader, and then every one
        # handed to its bag writer (its own count on /diagnostics: an acknowledged sample can
        # still wait in the reader's queue on a loaded host), so what the bag lacks was lost
        # by the kill, not by the transport or the queue
        assert pub.stdout.readline().strip() == 'acked'
        ros.wait_diagnostics('recorder', lambda d: d['values'].get('messages') == str(n), 30.0)
    finally:
        ros.close()
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
        pub.kill()
        pub.wait(timeout=10)
    mcap = bag / 'killed_0.mcap'
    assert not (bag / 'metadata.yaml').exists()
    out = run_cli('bag', 'recover', str(mcap), '-o', str(tmp_path / 'rec'))
    assert out.returncode == 0, out.stderr
    assert re.match(r'recovered \d+ messages in \d+ complete chunks', out.stdout)
    # (compare decoded values: DDS pads the CDR payload to 4 bytes, serialize_message not)
    got = [deserialize_message(m.data, String).data for m in iter_raw(tmp_path / 'rec')]
    assert got == [f'{i:08d}' for i in range(len(got))]
    # a chunk is closed when its content exceeds `chunk` bytes; one message record is
    # 31 bytes of framing/times + its CDR (16 bytes without the DDS padding), so the open
    # (lost) chunk holds at most chunk // 47 + 1 messages
    record = 31 + len(serialize_message(String(data='00000000')))
    assert 0 <= n - len(got) <= chunk // record + 1
    assert len(got) >= n - (chunk // record + 1) > 0
    info = run_cli('bag', 'info', str(tmp_path / 'rec'))
    assert info.returncode == 0 and f'\nMessages:          {len(got)}\n' in info.stdout


@pytest.mark.timeout(120)
def test_bag_record_sigint_then_info(tmp_path, publisher):
    bag = tmp_path / 'clean'
    rec = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bag', 'record', '--include',
                            '/cli/.*', '-o', str(bag), '--compression', 'lz4'], cwd=ROOT,
                           env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                           text=True)
    mcap = bag / 'clean_0.mcap'
    # wait (bounded) until the first chunk reached the disk (flush period 1 s)
    import time
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not mcap.exists() or mcap.stat().st_size < 2000):
        time.sleep(0.05)
    rec.send_signal(signal.SIGINT)
    out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 0, out
    info = run_cli('bag', 'info', str(bag))
    assert info.returncode == 0, info.stderr
    assert 'lz4' in info.stdout and '/cli/rate' in info.stdout and '/cli/note' in info.stdout
    assert '/rosout' not in info.stdout


# --------------------------------------------------------------------------------------------
# ros2cli-grade options: echo --once/--field/--csv/--no-arr, info [-v], bw, pub
# --------------------------------------------------------------------------------------------
@pytest.mark.timeout(60)
def test_echo_once_field_and_csv(publisher):
    out = run_cli('topic', 'echo', '/cli/rate', '--once', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    assert out.stdout.count('---\n') == 1 and out.stdout.endswith('---\n')
    # ros2cli's layout: fields in .msg order, nested blocks indented by two
    assert re.fullmatch(r"header:\n  stamp:\n    sec: \d+\n    nanosec: \d+\n  frame_id: cli\n"
                        r"vector:\n  x: \d+\.0\n  y: 0\.5\n  z: -2\.0\n---\n", out.stdout), \
        out.stdout
    out = run_cli('topic', 'echo', 'cli/rate', '--field', 'vector.y', '--once',
                  '--timeout', '20')                      # relative: /cli/rate
    assert out.returncode == 0 and out.stdout == '0.5\n---\n', (out.stdout, out.stderr)
    out = run_cli('topic', 'echo', '/cli/rate', '--field', 'vector', '--once',
                  '--timeout', '20')
    assert re.fullmatch(r'x: \d+\.0\ny: 0\.5\nz: -2\.0\n---\n', out.stdout), out.stdout
    out = run_cli('topic', 'echo', '/cli/rate', '--csv', '-n', '2', '--timeout', '20')
    rows = out.stdout.splitlines()
    assert out.returncode == 0 and len(rows) == 2, out.stdout
    for row in rows:
        sec, nsec, frame, x, y, z = row.split(',')
        assert (frame, y, z) == ('cli', '0.5', '-2.0') and float(x) >= 0, row
    assert float(rows[1].split(',')[3]) == float(rows[0].split(',')[3]) + 1
    out = run_cli('topic', 'echo', '/cli/rate', '--field', 'vector.w', '--once',
                  '--timeout', '20')
    assert out.returncode == 2 and "Vector3 has no field 'w' (fields: x, y, z)" in out.stderr


def test_yaml_layout_bytes_as_integers_and_no_arr():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from sensor_msgs.msg import Imu

    from lct_ff.ros.msgtext import get_field, value_to_csv, value_to_yaml
    d = DiagnosticArray(status=[DiagnosticStatus(level=DiagnosticStatus.WARN, name='n')])
    text = value_to_yaml(d)
    assert '- level: 1\n  name: n\n' in text and "b'" not in text
    imu = Imu()
    text = value_to_yaml(imu, no_arr=True)
    assert "orientation_covariance: '<array type: double[9]>'" in text
    assert "status: '<sequence type: diagnostic_msgs/msg/DiagnosticStatus, length: 1>'" in \
        value_to_yaml(d, no_arr=True)
    assert value_to_yaml(imu, truncate_length=2).count("- '...'") == 3
    assert value_to_yaml(d, no_str=True).count('<string length: <') == 4
    assert value_to_csv(imu).split(',')[3:7] == ['0.0', '0.0', '0.0', '1.0']
    assert value_to_csv(d) == '0,0,,1,n,,'
    value, ftype = get_field(d, 'header.stamp')
    assert value_to_yaml(value, field_type=ftype) == 'sec: 0\nnanosec: 0\n'
    with pytest.raises(LctFfError, match=r"'header.stamp.sec' is not a message"):
        get_field(d, 'header.stamp.sec.x')


@pytest.mark.parametrize('values, match', [
    ({'quaternion': {'x': 'a'}}, r"field 'quaternion.x': expected a number \(double\)"),
    ({'header': {'stamp': {'sec': 1.5}}}, r"'header.stamp.sec': expected an integer"),
    ({'quaternion': {'v': 1}}, r"'quaternion.v': Quaternion has no such field"),
    ([1], 'expected a mapping'),
])
def test_pub_values_are_checked(values, match):
    from geometry_msgs.msg import QuaternionStamped

    from lct_ff.ros.msgtext import set_fields
    with pytest.raises(LctFfError, match=match):
        set_fields(QuaternionStamped(), values)


def test_pub_header_auto_and_stamp_now():
    from lct_ff.cli.topic import build_message
    m = build_message('geometry_msgs/msg/QuaternionStamped',
                      '{header: auto, quaternion: {z: 0.0087265, w: 0.9999619}}', 5_000_000_123)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (5, 123)
    assert (m.quaternion.x, m.quaternion.z, m.quaternion.w) == (0.0, 0.0087265, 0.9999619)
    m = build_message('geometry_msgs/msg/Vector3Stamped', '{header: {stamp: now}}', 7 * 10**9)
    assert m.header.stamp.sec == 7
    with pytest.raises(LctFfError, match='not YAML'):
        build_message('geometry_msgs/msg/Vector3Stamped', '{a: [', 0)
    with pytest.raises(LctFfError, match="message type 'nope/msg/X'"):
        build_message('nope/msg/X', '{}', 0)


def test_bandwidth_stats_and_layout():
    from lct_ff.cli.topic import bandwidth_stats, format_bandwidth
    s = bandwidth_stats([0.0, 0.5], [100, 300], 1.0)
    assert s == {'bytes_per_s': 400.0, 'n': 2, 'mean': 200.0, 'min': 100, 'max': 300}
    assert format_bandwidth(s) == ('400 B/s from 2 messages\n\tMessage size mean: 200 B '
                                   'min: 100 B max: 300 B')
    assert format_bandwidth(bandwidth_stats([0.0, 1.0], [6000, 6000], 2.0)).startswith(
        '6.00 KB/s from 2 messages\n\tMessage size mean: 6.00 KB min: 6.00 KB max: 6.00 KB')
    with pytest.raises(LctFfError, match='two messages'):
        bandwidth_stats([0.0], [1], 1.0)


@pytest.mark.timeout(60)
def test_topic_bw(publisher):
    out = run_cli('topic', 'bw', '/cli/rate', '-n', '2', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith('Subscribed to [/cli/rate]\n')
    reports = re.findall(r'([0-9.]+) KB/s from (\d+) messages\n\tMessage size mean: '
                         r'([0-9.]+) KB min: ([0-9.]+) KB max: ([0-9.]+) KB', out.stdout)
    assert len(reports) == 2, out.stdout
    # a Vector3Stamped with frame 'cli' is 44 bytes of CDR: 4 (encapsulation) + 8 (stamp)
    # + 4 + 4 ('cli' and its NUL) + 24 (vector); ~50 msg/s -> ~2.2 KB/s (ros2cli's units:
    # KB from 1000 B/s on, two decimals)
    bps, n, mean, lo, hi = map(float, reports[-1])
    assert mean == lo == hi == 0.04
    assert abs(bps - 50 * 0.044) < 0.15 * 50 * 0.044, out.stdout


@pytest.mark.timeout(60)
def test_topic_info_plain_and_verbose(publisher):
    out = run_cli('topic', 'info', '/cli/note', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    assert out.stdout == ('Type: std_msgs/msg/String\nPublisher count: 1\n'
                          'Subscription count: 0\n')
    out = run_cli('topic', 'info', '/cli/note', '-v', '--timeout', '20')
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert text.startswith('Type: std_msgs/msg/String\n\nPublisher count: 1\n\n'
                           'Node name: cli_publisher\nNode namespace: /\n'
                           'Topic type: std_msgs/msg/String\n'), text
    assert 'Endpoint type: PUBLISHER\n' in text and 'GID: ' in text
    assert 'QoS profile:\n  Reliability: BEST_EFFORT\n' in text
    # (the history depth is not part of DDS discovery: ros2cli shows it as unknown too)
    assert 'Durability: VOLATILE\n' in text and 'Liveliness: AUTOMATIC\n' in text
    assert text.rstrip().endswith('Subscription count: 0')
    out = run_cli('topic', 'info', '/cli/nobody', '--timeout', '1')
    assert out.returncode == 2 and "unknown topic '/cli/nobody'" in out.stderr


@pytest.mark.timeout(90)
def test_topic_pub_once_reaches_a_latched_subscriber_and_rate():
    """``topic pub --once`` onto a transient-local subscriber (as fsm_commander's target
    subscription), then ``-t 5 -r 20``: each message arrives once, with the values given."""
    from geometry_msgs.msg import QuaternionStamped
    from ros_helpers import RosTestContext

    from lct_ff.ros.qos import LATCHED_QOS
    ros = RosTestContext('pub_probe')
    try:
        got = ros.received.setdefault('/cli/target', [])
        ros.node.create_subscription(QuaternionStamped, '/cli/target', got.append, LATCHED_QOS)
        before = ros.node.get_clock().now().nanoseconds
        cli = subprocess.Popen(
            [sys.executable, '-c', CLI_CODE, 'topic', 'pub', '--once', 'cli/target',
             'geometry_msgs/msg/QuaternionStamped',
             '{header: auto, quaternion: {z: 0.0087265, w: 0.9999619}}', '--timeout', '30'],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        ros.wait(lambda: cli.poll() is not None, 60.0, 'topic pub --once to exit')
        out, err = cli.communicate()
        assert cli.returncode == 0, err
        ros.wait(lambda: got, 10.0, 'the published target')
        ros.spin(0.3)
        assert len(got) == 1
        m = got[0]
        assert (m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w) == \
            (0.0, 0.0, 0.0087265, 0.9999619)
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert before < stamp < ros.node.get_clock().now().nanoseconds
        assert 'publishing #1:' in out
        got.clear()
        cli = subprocess.Popen(
            [sys.executable, '-c', CLI_CODE, 'topic', 'pub', '/cli/target',
             'geometry_msgs/msg/QuaternionStamped', '{header: auto, quaternion: {w: 1.0}}',
             '-t', '5', '-r', '20', '--timeout', '30'],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        ros.wait(lambda: cli.poll() is not None, 60.0, 'topic pub -t 5 to exit')
        assert cli.returncode == 0, cli.communicate()[1]
        ros.wait(lambda: len(got) >= 5, 10.0, 'five messages')
        ros.spin(0.3)
        stamps = [g.header.stamp.sec * 10**9 + g.header.stamp.nanosec for g in got]
        assert len(got) == 5 and stamps == sorted(set(stamps))   # restamped, each once
        # 20 Hz: never faster than 50 ms apart (a loaded host may make it slower, not faster)
        assert all(b - a > 0.045e9 for a, b in zip(stamps, stamps[1:])), stamps
    finally:
        ros.close()
