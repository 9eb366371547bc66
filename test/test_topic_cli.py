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
                                                                    life=90)],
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
    """The recorder (via ``lct-ff bag record``) killed with SIGKILL after it received every
    message: ``lct-ff bag recover`` returns a valid bag missing at most the open chunk."""
    chunk, n = 4096, 1000
    bag = tmp_path / 'killed'
    rec = subprocess.Popen([sys.executable, '-c', CLI_CODE, 'bag', 'record', '/count', '-o',
                            str(bag), '--chunk-size', str(chunk)], cwd=ROOT, env=child_env(),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pub = subprocess.Popen([sys.executable, '-c', COUNTER.format(root=str(ROOT), n=n)],
                           env=child_env(), stdout=subprocess.PIPE, text=True)
    try:
        # every sample acknowledged = received by the recorder, so what the bag lacks was
        # lost by the kill, not by the transport
        assert pub.stdout.readline().strip() == 'acked'
    finally:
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
    assert info.returncode == 0 and f'messages:   {len(got)}' in info.stdout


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
