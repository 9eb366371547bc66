"""Bag layer: rosbag2-exact schemas, round trip through two independent readers, split,
recovery of a writer killed with SIGKILL."""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import Temperature
from std_msgs.msg import String
import yaml

from lct_ff.bag import BagWriter, BagWriterSettings, bag_info, iter_decoded, iter_raw, recover
from lct_ff.bag.msgdef import SEPARATOR, full_definition, has_header_first, header_stamp_ns
from lct_ff.bag.qos import dump_qos_list, load_qos_list, qos_dict
from lct_ff.errors import LctFfError

QOS = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
       'durability': 'volatile', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
       'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
       'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
       'avoid_ros_namespace_conventions': False}
T0_NS = 1_765_000_000 * 10**9


def _share(pkg, name):
    return (Path(sys.prefix) / 'share' / pkg / 'msg' / f'{name}.msg').read_text()


def test_definition_is_rosbag2_concatenation():
    # rosbag2: root text, then depth-first dependencies in sorted order, each after "\n",
    # 80 '=' and "MSG: pkg/Type"; a dependency seen before is not repeated
    expected = (_share('geometry_msgs', 'QuaternionStamped')
                + '\n' + SEPARATOR + 'MSG: geometry_msgs/Quaternion\n'
                + _share('geometry_msgs', 'Quaternion')
                + '\n' + SEPARATOR + 'MSG: std_msgs/Header\n' + _share('std_msgs', 'Header')
                + '\n' + SEPARATOR + 'MSG: builtin_interfaces/Time\n'
                + _share('builtin_interfaces', 'Time'))
    assert full_definition('geometry_msgs/msg/QuaternionStamped') == expected
    assert SEPARATOR == '=' * 80 + '\n'


def test_definition_deduplicates_shared_dependency():
    text = full_definition('diagnostic_msgs/msg/DiagnosticArray')
    names = [ln[5:] for ln in text.splitlines() if ln.startswith('MSG: ')]
    assert names == ['diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue',
                     'std_msgs/Header', 'builtin_interfaces/Time']


@pytest.mark.parametrize('type_name, header', [
    ('geometry_msgs/msg/Vector3Stamped', True), ('sensor_msgs/msg/Temperature', True),
    ('diagnostic_msgs/msg/DiagnosticArray', True), ('std_msgs/msg/String', False),
    ('rosgraph_msgs/msg/Clock', False), ('geometry_msgs/msg/Vector3', False)])
def test_header_first(type_name, header):
    assert has_header_first(type_name) is header


def test_header_stamp_from_cdr():
    m = Vector3Stamped()
    m.header.stamp.sec, m.header.stamp.nanosec = 1_765_000_123, 456_789_012
    assert header_stamp_ns(serialize_message(m)) == 1_765_000_123_456_789_012
    assert header_stamp_ns(b'\x00\x01') is None


@pytest.mark.parametrize('bad', ['pkg', 'a/b/c/d', '1pkg/Type', ''])
def test_bad_type_names_raise(bad):
    with pytest.raises(LctFfError, match='not of the form'):
        full_definition(bad)


def test_unknown_type_raises():
    with pytest.raises(LctFfError, match='no .msg definition'):
        full_definition('nope_msgs/msg/Nothing')


@pytest.mark.parametrize('kwargs, match', [
    ({'compression': 'gzip'}, 'compression'), ({'chunk_size_bytes': 0}, 'chunk_size_bytes'),
    ({'max_file_size_bytes': -1}, 'max_file_size_bytes'),
    ({'max_file_duration_s': -1.0}, 'max_file_duration_s'),
    ({'flush_period_s': float('nan')}, 'flush_period_s')])
def test_settings_validation(kwargs, match):
    with pytest.raises(LctFfError, match=match):
        BagWriterSettings(**kwargs)


def test_qos_dict_from_profile_and_roundtrip():
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    d = qos_dict(QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert d['depth'] == 7 and d['reliability'] == 'best_effort'
    assert d['history'] == 'keep_last' and d['durability'] == 'volatile'
    # an unspecified (0) duration is stored as rmw's infinite, as rosbag2 writes it
    assert d['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert load_qos_list(dump_qos_list([d])) == [d]
    # rosbag2 v8 integers are understood too
    v8 = load_qos_list([{**d, 'reliability': 2, 'history': 1}])[0]
    assert v8['reliability'] == 'best_effort'


def _make_messages(rng, n):
    """Seeded mixed traffic: (topic, type, msg, log_ns, values) tuples."""
    out = []
    for i in range(n):
        t_ns = T0_NS + i * 1_000_000
        kind = i % 4
        if kind == 0:
            m = Vector3Stamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns - 500_000, 10**9)
            m.header.frame_id = 'gyro'
            m.vector.x, m.vector.y, m.vector.z = (float(v) for v in rng.normal(size=3))
            vals = (m.vector.x, m.vector.y, m.vector.z)
            out.append(('/gyro/rate', 'geometry_msgs/msg/Vector3Stamped', m, t_ns, vals))
        elif kind == 1:
            q = rng.normal(size=4)
            q /= np.linalg.norm(q)
            m = QuaternionStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns - 200_000, 10**9)
            m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = (float(v)
                                                                              for v in q)
            vals = tuple(float(v) for v in q)
            out.append(('/lct/attitude', 'geometry_msgs/msg/QuaternionStamped', m, t_ns, vals))
        elif kind == 2:
            m = Temperature()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
            m.temperature = float(rng.uniform(20, 40))
            m.variance = float(rng.uniform(0, 1))
            out.append(('/gyro/temperature', 'sensor_msgs/msg/Temperature', m, t_ns,
                        (m.temperature, m.variance)))
        else:
            m = String(data=f'msg {i} {rng.integers(1 << 30)}')
            out.append(('/note', 'std_msgs/msg/String', m, t_ns, (m.data,)))
    return out


def _write(bag, msgs, settings):
    with BagWriter(bag, settings) as w:
        for topic, typ, m, t_ns, _ in msgs:
            w.add_topic(topic, typ, [QOS])
            stamp = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                     if hasattr(m, 'header') else None)
            w.write(topic, serialize_message(m), t_ns, stamp)
    return w


def _values(obj):
    name = type(obj).__name__
    if 'Vector3Stamped' in name:
        return (obj.vector.x, obj.vector.y, obj.vector.z)
    if 'QuaternionStamped' in name:
        q = obj.quaternion
        return (q.x, q.y, q.z, q.w)
    if 'Temperature' in name:
        return (obj.temperature, obj.variance)
    return (obj.data,)


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_roundtrip_rosbags_and_mcap(tmp_path, compression):
    msgs = _make_messages(np.random.default_rng(6), 2000)
    bag = tmp_path / 'rt'
    _write(bag, msgs, BagWriterSettings(compression=compression, chunk_size_bytes=8192))
    # 1. rosbags (independent implementation, reads metadata.yaml + MCAP)
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([bag], default_typestore=store) as reader:
        got = [(c.topic, c.msgtype, t, reader.deserialize(raw, c.msgtype))
               for c, t, raw in reader.messages()]
        assert {c.topic: c.ext.offered_qos_profiles[0].depth for c in reader.connections} \
            == {'/gyro/rate': 10, '/lct/attitude': 10, '/gyro/temperature': 10, '/note': 10}
    assert len(got) == len(msgs)
    for (topic, typ, _m, t_ns, vals), (gt, gtyp, gtime, obj) in zip(msgs, got, strict=True):
        assert (gt, gtyp, gtime) == (topic, typ, t_ns)
        assert _values(obj) == vals     # exact: CDR carries the float64 bits unchanged
    # 2. mcap + mcap_ros2 (decodes from the ros2msg schema text we stored)
    f = bag / 'rt_0.mcap'
    with open(f, 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert all(yaml.safe_load(c.metadata['offered_qos_profiles']) == [QOS]
                   for c in summary.channels.values())
        assert {c.compression for c in summary.chunk_indexes} == \
            ({''} if compression == 'none' else {compression})
        meta = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        assert meta and 'serialized_metadata' in meta[0].metadata
        got2 = list(reader.iter_decoded_messages(log_time_order=True))
    for (topic, _typ, m, t_ns, vals), (_s, ch, msg, obj) in zip(msgs, got2, strict=True):
        assert (ch.topic, msg.log_time, _values(obj)) == (topic, t_ns, vals)
        if hasattr(m, 'header'):   # publish time = header stamp
            assert msg.publish_time == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        else:
            assert msg.publish_time == t_ns
    # 3. our own readers agree
    assert [r.log_time_ns for r in iter_raw(bag)] == [m[3] for m in msgs]
    assert [_values(o) for _, o in iter_decoded(bag, ['/note'])] == \
        [m[4] for m in msgs if m[0] == '/note']
    # metadata.yaml: version 9, counts per topic
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 2000
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == {
        '/gyro/rate': 500, '/lct/attitude': 500, '/gyro/temperature': 500, '/note': 500}
    assert info['duration']['nanoseconds'] == 1999 * 1_000_000


@pytest.mark.parametrize('settings', [
    BagWriterSettings(chunk_size_bytes=4096, max_file_size_bytes=20_000),
    BagWriterSettings(chunk_size_bytes=4096, max_file_duration_s=0.5)])
def test_split_files_read_as_one_bag(tmp_path, settings):
    msgs = _make_messages(np.random.default_rng(7), 2000)   # 2 s of log time
    w = _write(tmp_path / 'sp', msgs, settings)
    assert len(w.files) >= 3
    if settings.max_file_duration_s:
        # each file spans < 0.5 s of log time: 2 s -> exactly 4 files
        assert len(w.files) == 4
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([tmp_path / 'sp'], default_typestore=store) as reader:
        times = [t for _, t, _ in reader.messages()]
    assert times == [m[3] for m in msgs]
    info = bag_info(tmp_path / 'sp')
    assert info.message_count == 2000 and len(info.files) == len(w.files)
    meta = yaml.safe_load((tmp_path / 'sp' / 'metadata.yaml').read_text())
    files = meta['rosbag2_bagfile_information']['files']
    assert sum(f['message_count'] for f in files) == 2000


def test_writer_refuses_bad_use(tmp_path):
    (tmp_path / 'full').mkdir()
    (tmp_path / 'full' / 'x').write_text('x')
    with pytest.raises(LctFfError, match='not empty'):
        BagWriter(tmp_path / 'full')
    w = BagWriter(tmp_path / 'b')
    w.add_topic('/a', 'std_msgs/msg/String')
    with pytest.raises(LctFfError, match='already recorded'):
        w.add_topic('/a', 'std_msgs/msg/Header')
    with pytest.raises(LctFfError, match='not declared'):
        w.write('/b', b'', 0)
    w.close()
    with pytest.raises(LctFfError, match='closed'):
        w.write('/a', b'', 0)


_CHILD = r'''
import sys, time
sys.path.insert(0, {root!r})
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from lct_ff.bag import BagWriter, BagWriterSettings
w = BagWriter({bag!r}, BagWriterSettings(chunk_size_bytes={chunk}, flush_period_s=0.0))
w.add_topic('/count', 'std_msgs/msg/String')
for i in range({n}):
    w.write('/count', serialize_message(String(data='%08d' % i)), {t0} + i * 1000)
print('written', flush=True)
time.sleep(60)
'''


def test_sigkill_then_recover_loses_at_most_last_chunk(tmp_path):
    chunk, n = 4096, 1537
    bag = tmp_path / 'killed'
    code = _CHILD.format(root=str(Path(__file__).resolve().parents[1]), bag=str(bag),
                         chunk=chunk, n=n, t0=T0_NS)
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'written'
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    f = bag / 'killed_0.mcap'
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(LctFfError, match='no summary'):
        bag_info(f)
    report = recover(f)
    got = [r.data for r in iter_raw(report.output)]
    # what survives is an exact prefix of what was written ...
    assert got == [serialize_message(String(data=f'{i:08d}')) for i in range(len(got))]
    # ... missing at most one chunk: a chunk closes once it exceeds `chunk` bytes; each
    # message record is 9 (opcode+length) + 22 (ids, times) + len(data) bytes
    record = 9 + 22 + len(serialize_message(String(data='00000000')))
    assert 0 < n - len(got) <= chunk // record + 1
    assert report.messages == len(got) and report.chunks >= 1
    # the recovered bag is valid for the independent reader
    with AnyReader([report.output], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        assert sum(1 for _ in r.messages()) == len(got)


def test_recover_torn_chunk(tmp_path):
    msgs = _make_messages(np.random.default_rng(8), 600)
    _write(tmp_path / 'whole', msgs, BagWriterSettings(chunk_size_bytes=4096))
    data = (tmp_path / 'whole' / 'whole_0.mcap').read_bytes()
    with open(tmp_path / 'whole' / 'whole_0.mcap', 'rb') as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    # cut in the middle of the 5th chunk: chunks 0-3 survive, chunk 4 is torn
    c = chunks[4]
    torn = tmp_path / 'torn.mcap'
    torn.write_bytes(data[:c.chunk_start_offset + c.chunk_length // 2])
    report = recover(torn, tmp_path / 'rec')
    kept = sum(1 for _ in iter_raw(report.output))
    with open(tmp_path / 'whole' / 'whole_0.mcap', 'rb') as fh:
        reader = make_reader(fh)
        expected = sum(1 for _, _, m in reader.iter_messages()
                       if m.log_time <= chunks[3].message_end_time)
    assert kept == expected == report.messages
    assert report.lost_bytes > 0 and report.chunks == 4
    assert [r.log_time_ns for r in iter_raw(report.output)] == [m[3] for m in msgs[:kept]]


def test_recover_missing_file_raises(tmp_path):
    with pytest.raises(LctFfError, match='not a file'):
        recover(tmp_path / 'nope.mcap')


def test_sigkill_mid_stream_timing(tmp_path):
    """A writer killed while still writing (no pause) leaves a recoverable prefix."""
    bag = tmp_path / 'busy'
    code = _CHILD.format(root=str(Path(__file__).resolve().parents[1]), bag=str(bag),
                         chunk=2048, n=10**7, t0=T0_NS)
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.DEVNULL)
    f = bag / 'busy_0.mcap'
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not f.exists() or f.stat().st_size < 50_000):
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    report = recover(f)
    got = [r.data for r in iter_raw(report.output)]
    assert len(got) > 100
    assert got == [serialize_message(String(data=f'{i:08d}')) for i in range(len(got))]


_SPLIT_CHILD = r'''
import sys, time
sys.path.insert(0, {root!r})
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from lct_ff.bag import BagWriter, BagWriterSettings
w = BagWriter({bag!r}, BagWriterSettings(chunk_size_bytes=2048, max_file_size_bytes=20000,
                                         flush_period_s=0.0))
w.add_topic('/count', 'std_msgs/msg/String')
for i in range({n}):
    w.write('/count', serialize_message(String(data=f'{{i:08d}}')), {t0} + i * 1000)
print(len(w.files), flush=True)
time.sleep(60)
'''


def test_split_bag_killed_then_repaired_in_place(tmp_path):
    """A split bag whose writer died: finished files stay, the open one is recovered, and
    metadata.yaml is written, so the directory is one valid bag again."""
    from lct_ff.bag.reader import recover_bag_dir
    bag = tmp_path / 'split'
    code = _SPLIT_CHILD.format(root=str(Path(__file__).resolve().parents[1]), bag=str(bag),
                               n=3000, t0=T0_NS)
    proc = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        n_files = int(proc.stdout.readline())
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert n_files >= 3 and not (bag / 'metadata.yaml').exists()
    reports = recover_bag_dir(bag)
    assert len(reports) == 1          # only the file being written was damaged
    assert (bag / f'split_{n_files - 1}.mcap.truncated').is_file()
    got = [r.data for r in iter_raw(bag)]
    assert got == [serialize_message(String(data=f'{i:08d}')) for i in range(len(got))]
    record = 31 + len(serialize_message(String(data='00000000')))
    assert 0 < 3000 - len(got) <= 2048 // record + 1
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        assert sum(1 for _ in r.messages()) == len(got)
