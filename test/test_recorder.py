"""Recorder node between real processes over Fast DDS: record, read back with rosbags and
mcap, compare every value with what was published; late topics, QoS matching, SIGTERM."""
from __future__ import annotations

import json
from pathlib import Path
import signal
import subprocess
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from ros_helpers import SCRIPT_HEAD, SCRIPT_WAIT, child_env
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
import yaml

from lct_ff.bag import bag_info
from lct_ff.bag.qos import adapt_to_offers
from lct_ff.bag.select import TopicFilter
from lct_ff.errors import LctFfError

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.ros

# The publisher: seeded values on five types and three QoS kinds, a topic that appears late,
# and a topic the recorder must exclude. Waits (bounded) for the recorder to match each
# topic, then for every reliable sample to be acknowledged, and prints what it published.
PUBLISHER = SCRIPT_HEAD + r'''
import json
import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from geometry_msgs.msg import Vector3Stamped, QuaternionStamped
from sensor_msgs.msg import Temperature
from std_msgs.msg import String
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
rclpy.init()
node = Node('test_publisher')
rng = np.random.default_rng(61)
rel = QoSProfile(depth=2000)
be = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
pubs = {{'/gyro/rate': node.create_publisher(Vector3Stamped, '/gyro/rate', rel),
        '/lct/attitude': node.create_publisher(QuaternionStamped, '/lct/attitude', rel),
        '/gyro/temperature': node.create_publisher(Temperature, '/gyro/temperature', be),
        '/note': node.create_publisher(String, '/note', rel),
        '/diagnostics': node.create_publisher(DiagnosticArray, '/diagnostics', rel),
        '/lct/target_attitude': node.create_publisher(QuaternionStamped,
                                                      '/lct/target_attitude', latched),
        '/private/excluded': node.create_publisher(String, '/private/excluded', rel)}}

''' + SCRIPT_WAIT + r'''

if not wait(lambda: all(p.get_subscription_count() > 0 for t, p in pubs.items()
                        if t != '/private/excluded'), 30):
    sys.exit('recorder never subscribed')
sent = {{t: [] for t in pubs}}
T0 = 1_765_000_000 * 10**9
for i in range({n}):
    t = T0 + i * 5_000_000
    sec, nsec = divmod(t, 10**9)
    m = Vector3Stamped(); m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = 'lct_body'
    m.vector.x, m.vector.y, m.vector.z = (float(v) for v in rng.normal(size=3))
    pubs['/gyro/rate'].publish(m)
    sent['/gyro/rate'].append([t, m.vector.x, m.vector.y, m.vector.z])
    q = rng.normal(size=4); q /= np.linalg.norm(q)
    a = QuaternionStamped(); a.header.stamp.sec, a.header.stamp.nanosec = sec, nsec
    a.quaternion.x, a.quaternion.y, a.quaternion.z, a.quaternion.w = (float(v) for v in q)
    pubs['/lct/attitude'].publish(a); sent['/lct/attitude'].append([t] + [float(v) for v in q])
    s = String(data=f'note {{i}} {{rng.integers(1 << 40)}}')
    pubs['/note'].publish(s); sent['/note'].append([0, s.data])
    pubs['/private/excluded'].publish(String(data='x'))
    if i % 10 == 0:
        tm = Temperature(); tm.header.stamp.sec, tm.header.stamp.nanosec = sec, nsec
        tm.temperature = float(rng.uniform(20, 40))
        pubs['/gyro/temperature'].publish(tm)
        sent['/gyro/temperature'].append([t, tm.temperature])
        d = DiagnosticArray(); d.header.stamp.sec, d.header.stamp.nanosec = sec, nsec
        d.status = [DiagnosticStatus(level=DiagnosticStatus.OK, name='test',
                                     values=[KeyValue(key='i', value=str(i))])]
        pubs['/diagnostics'].publish(d); sent['/diagnostics'].append([t, str(i)])
    if i == 0:
        pubs['/lct/target_attitude'].publish(a); sent['/lct/target_attitude'].append(
            [t] + [float(v) for v in q])
    if i % 50 == 49:
        time.sleep(0.01)   # a few hundred messages per burst (best-effort depth 50)
# a topic that appears only now must be picked up by the recorder's periodic discovery
late = node.create_publisher(String, '/late/topic', rel)
if not wait(lambda: late.get_subscription_count() > 0, 30):
    sys.exit('recorder never found the late topic')
for i in range(20):
    late.publish(String(data=f'late {{i}}'))
    sent.setdefault('/late/topic', []).append([0, f'late {{i}}'])
for t, p in list(pubs.items()) + [('/late/topic', late)]:
    if t not in ('/gyro/temperature', '/private/excluded'):
        if not p.wait_for_all_acked(rclpy.duration.Duration(seconds=20)):
            sys.exit(f'{{t}} not acknowledged')
print(json.dumps(sent), flush=True)
time.sleep(0.3)
'''


def _recorder(bag: Path, *extra: str) -> subprocess.Popen:
    args = [sys.executable, '-m', 'lct_ff.nodes.recorder', '--ros-args',
            '-p', f'output:={bag}', '-p', 'exclude_regex:=/private/.*',
            '-p', 'discovery_period_s:=0.2', '-p', 'chunk_size_bytes:=16384', *extra]
    return subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=child_env())


def _stop(proc: subprocess.Popen, sig=signal.SIGINT) -> str:
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    return out


@pytest.mark.timeout(120)
def test_record_running_graph_roundtrip(tmp_path):
    bag = tmp_path / 'graph'
    rec = _recorder(bag)
    try:
        pub = subprocess.run([sys.executable, '-c', PUBLISHER.format(root=str(ROOT), n=600)],
                             capture_output=True, text=True, timeout=90)
        assert pub.returncode == 0, pub.stderr[-3000:]
        sent = json.loads(pub.stdout.strip().splitlines()[-1])
    finally:
        log = _stop(rec, signal.SIGTERM)   # SIGTERM must close the bag as cleanly as SIGINT
    assert (bag / 'metadata.yaml').is_file(), log

    store = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, list] = {}
    with AnyReader([bag], default_typestore=store) as reader:
        conns = {c.topic: c for c in reader.connections}
        for c, _t, raw in reader.messages():
            got.setdefault(c.topic, []).append(reader.deserialize(raw, c.msgtype))
    assert '/private/excluded' not in conns
    # QoS of each publisher is stored, and the recorder matched it (best effort was accepted)
    assert conns['/gyro/temperature'].ext.offered_qos_profiles[0].reliability.name \
        == 'BEST_EFFORT'
    assert conns['/lct/target_attitude'].ext.offered_qos_profiles[0].durability.name \
        == 'TRANSIENT_LOCAL'
    # (DDS discovery does not carry history/depth: like rosbag2 we store what the graph says)
    assert conns['/gyro/rate'].ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'
    # reliable topics: every value exactly, in order
    assert [[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.vector.x, m.vector.y,
             m.vector.z] for m in got['/gyro/rate']] == sent['/gyro/rate']
    assert [[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.quaternion.x,
             m.quaternion.y, m.quaternion.z, m.quaternion.w]
            for m in got['/lct/attitude']] == sent['/lct/attitude']
    assert [[0, m.data] for m in got['/note']] == sent['/note']
    assert [[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.status[0].values[0].value]
            for m in got['/diagnostics'] if m.status[0].name == 'test'] == sent['/diagnostics']
    # the recorder's own /diagnostics is recorded too (it is part of the graph)
    assert any(m.status[0].name == 'recorder' for m in got['/diagnostics'])
    assert [[0, m.data] for m in got['/late/topic']] == sent['/late/topic']
    assert len(got['/lct/target_attitude']) == 1
    # best effort on loopback: samples may drop in principle, never be altered or reordered
    temps = [[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.temperature]
             for m in got['/gyro/temperature']]
    assert temps and all(t in sent['/gyro/temperature'] for t in temps)
    assert temps == sorted(temps)

    # the same bag through mcap: log time = receive time, publish time = header stamp
    with open(bag / 'graph_0.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        rows = [(ch.topic, msg.log_time, msg.publish_time, obj) for _s, ch, msg, obj
                in reader.iter_decoded_messages(topics=['/gyro/rate', '/note'])]
    stamps = [r[2] for r in rows if r[0] == '/gyro/rate']
    assert stamps == [s[0] for s in sent['/gyro/rate']]
    # published in 2025 (stamps), received now: log time is the wall clock of reception
    assert all(r[1] > 1_765_000_100 * 10**9 for r in rows)
    assert all(r[2] == r[1] for r in rows if r[0] == '/note')   # no header: publish = log
    info = bag_info(bag)
    assert info.topics['/gyro/rate'].type_hash.startswith('RIHS01_')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == info.message_count


@pytest.mark.timeout(60)
def test_recorder_rejects_bad_parameter(tmp_path):
    proc = _recorder(tmp_path / 'x', '-p', 'include_regex:=(unclosed')
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert 'include regular expression' in out and '(unclosed' in out


@pytest.mark.parametrize('name, f, accepted', [
    ('/gyro/rate', TopicFilter(), True),
    ('/_hidden/x', TopicFilter(), False),
    ('/_hidden/x', TopicFilter(include_hidden=True), True),
    ('/gyro/rate', TopicFilter(exclude='/gyro/.*'), False),
    ('/gyro/rate', TopicFilter(topics=('/lct/attitude',)), False),
    ('/lct/attitude', TopicFilter(topics=('/lct/attitude',)), True),
    ('/gyro/rate', TopicFilter(topics=('/lct/attitude',), include='/gyro/.*'), True),
    ('/gyro/rate_raw', TopicFilter(include='/gyro/rate'), False),   # full match only
    ('/lct/attitude', TopicFilter(topics=('/lct/attitude', ''), exclude='/lct/.*'), False),
])
def test_topic_filter(name, f, accepted):
    assert f.accepts(name) is accepted


@pytest.mark.parametrize('kwargs, match', [
    ({'include': '('}, 'include regular expression'),
    ({'exclude': '[a'}, 'exclude regular expression'),
    ({'topics': ('gyro/rate',)}, 'absolute name')])
def test_topic_filter_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        TopicFilter(**kwargs)


@pytest.mark.parametrize('offers, expected', [
    ([], {'reliability': 'reliable', 'durability': 'volatile'}),
    ([{'reliability': 'reliable', 'durability': 'volatile'}],
     {'reliability': 'reliable', 'durability': 'volatile'}),
    ([{'reliability': 'reliable', 'durability': 'transient_local'},
      {'reliability': 'best_effort', 'durability': 'transient_local'}],
     {'reliability': 'best_effort', 'durability': 'transient_local'}),
    ([{'reliability': 'reliable', 'durability': 'transient_local'},
      {'reliability': 'reliable', 'durability': 'volatile'}],
     {'reliability': 'reliable', 'durability': 'volatile'}),
])
def test_adapt_to_offers(offers, expected):
    assert adapt_to_offers(offers) == expected


LATE_BEST_EFFORT = SCRIPT_HEAD + r'''
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = Node('mixed_publisher')
rel = node.create_publisher(String, '/mixed', QoSProfile(depth=100))

''' + SCRIPT_WAIT + r'''

if not wait(lambda: rel.get_subscription_count() > 0, 30):
    sys.exit('recorder never subscribed')
rel.publish(String(data='reliable 0'))
rel.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
# a second publisher with weaker QoS joins: a reliable reader would never match it
be = node.create_publisher(String, '/mixed',
                           QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
if not wait(lambda: be.get_subscription_count() > 0, 30):
    sys.exit('the recorder never accepted the best-effort publisher')
for i in range(20):
    be.publish(String(data=f'best effort {{i}}'))
    wait(lambda: False, 0.01)
print('done', flush=True)
wait(lambda: False, 0.5)
'''


@pytest.mark.timeout(90)
def test_recorder_accepts_a_later_best_effort_publisher(tmp_path):
    bag = tmp_path / 'mixed'
    rec = _recorder(bag, '-p', 'include_regex:=/mixed')
    try:
        pub = subprocess.run([sys.executable, '-c', LATE_BEST_EFFORT.format(root=str(ROOT))],
                             capture_output=True, text=True, timeout=80)
        assert pub.returncode == 0, pub.stderr[-2000:]
    finally:
        log = _stop(rec)
    assert 'subscribed again' in log
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from lct_ff.bag import iter_raw
    got = [deserialize_message(m.data, String).data for m in iter_raw(bag)]
    assert got[0] == 'reliable 0'
    # loopback best effort: every sample normally arrives; at least most must
    assert sum(g.startswith('best effort') for g in got) >= 15
