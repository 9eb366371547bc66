"""A full disk is an error, once: the recorder node writing into a real, small filesystem (a
tmpfs mounted for the test) stops on ENOSPC, closes a readable bag with its summary and
metadata, reports ERROR once with the path and the free space, keeps running, and warned of
the low space before."""
from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest
from ros_helpers import SCRIPT_HEAD, SCRIPT_WAIT, child_env
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from lct_ff.bag import bag_info, iter_raw
from lct_ff.bag.reader import read_metadata
from lct_ff.bag.writer import RECORDING_METADATA, RESERVE_NAME

ROOT = Path(__file__).resolve().parents[1]
#: the filesystem: 3 MiB, of which the writer holds back 4 chunks + 1 MiB for the close
DISK_BYTES = 3 << 20
CHUNK = 16384
#: 10 kB messages (uncompressed bag): the disk fills after ~180 of them
PAYLOAD = 10_000

PUBLISHER = SCRIPT_HEAD + SCRIPT_WAIT + r'''
import json
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import String
from diagnostic_msgs.msg import DiagnosticArray
rclpy.init()
node = rclpy.create_node('filler')
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
pub = node.create_publisher(String, '/fill', qos)
status = {{}}
def on_diag(msg):
    for s in msg.status:
        if s.name.endswith('recorder'):
            status.update(level=int.from_bytes(s.level, 'little') if isinstance(s.level, bytes)
                          else int(s.level), message=s.message,
                          values={{kv.key: kv.value for kv in s.values}})
node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
if not wait(lambda: pub.get_subscription_count() > 0, 30):
    sys.exit('the recorder never subscribed /fill')
sent = 0
def failed():
    return status.get('level') == 2
# ~2 MB/s until the recorder reports the error (bounded: 30 s; the disk holds ~2 MB)
end = time.monotonic() + 30
while not failed() and time.monotonic() < end:
    pub.publish(String(data=('%08d' % sent) + 'x' * {payload}))
    sent += 1
    wait(lambda: False, 0.005)
if not failed():
    sys.exit(f'no ERROR from the recorder after {{sent}} messages: {{status}}')
# the graph keeps running: the recorder still takes (and drops) messages
after = sent
for _ in range(50):
    pub.publish(String(data=('%08d' % sent) + 'x' * {payload}))
    sent += 1
if not wait(lambda: int(status.get('values', {{}}).get('dropped_after_error', 0)) >= 50, 20):
    sys.exit(f'the recorder did not go on taking messages: {{status}}')
print(json.dumps({{'sent': sent, 'sent_before_error': after, 'status': status}}), flush=True)
'''


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MiB tmpfs mounted under ``tmp_path`` (root only), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root (the test fills a real filesystem)')
    d = tmp_path / 'disk'
    d.mkdir()
    r = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={DISK_BYTES}', 'tmpfs', str(d)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {r.stderr.strip()}')
    try:
        yield d
    finally:
        subprocess.run(['umount', '-l', str(d)], capture_output=True)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_full_disk_stops_recording_once_and_leaves_a_readable_bag(small_disk):
    bag = small_disk / 'run'
    rec = subprocess.Popen(
        [sys.executable, '-m', 'lct_ff.nodes.recorder', '--ros-args', '-p', f'output:={bag}',
         '-p', 'topics:=[/fill, /diagnostics]', '-p', 'discovery_period_s:=0.2',
         '-p', f'chunk_size_bytes:={CHUNK}', '-p', 'compression:=none',
         '-p', 'flush_period_s:=0.2', '-p', 'space_check_period_s:=0.2'],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env())
    try:
        pub = subprocess.run([sys.executable, '-c', PUBLISHER.format(root=str(ROOT),
                                                                     payload=PAYLOAD)],
                             capture_output=True, text=True, timeout=90, env=child_env())
        alive = rec.poll() is None
    finally:
        rec.send_signal(signal.SIGINT)
        log, _ = rec.communicate(timeout=30)
    assert pub.returncode == 0, pub.stderr[-3000:] + log[-3000:]
    assert alive, log
    assert rec.returncode == 0, log
    got = json.loads(pub.stdout.strip().splitlines()[-1])
    # ERROR once, naming the bag file, the error and the free space
    errors = [ln for ln in log.splitlines() if '[ERROR]' in ln]
    assert len(errors) == 1, log[-3000:]
    assert 'recording stopped: No space left on device' in errors[0]
    assert str(bag / 'run_0.mcap') in errors[0] and 'bytes free' in errors[0]
    assert 'marked incomplete' in errors[0]
    assert 'Traceback' not in log
    # warned before: the whole filesystem is below 100 MB
    warn = log.find('low disk space for')
    assert 0 <= warn < log.find('[ERROR]'), log[-3000:]
    assert got['status']['message'].startswith('recording stopped: No space left on device')
    # a readable bag: summary, metadata.yaml, the incomplete mark; no reserve left behind
    info = bag_info(bag)
    assert (bag / 'metadata.yaml').is_file() and not (bag / RESERVE_NAME).exists()
    mark = read_metadata(bag, RECORDING_METADATA)
    assert mark['complete'] == 'false' and 'No space left on device' in mark['reason']
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conn = [c for c in reader.connections if c.topic == '/fill']
        idx = [int(reader.deserialize(raw, c.msgtype).data[:8])
               for c, _t, raw in reader.messages(connections=conn)]
    # every message up to the failure, in order, none after it: what fit on the disk, with
    # the open chunk (and the message that hit the full disk) written at the close
    assert idx == list(range(len(idx)))
    assert info.topics['/fill'].message_count == len(idx)
    assert len(idx) * PAYLOAD > 0.5 * (DISK_BYTES - 4 * CHUNK - (1 << 20))
    assert len(idx) <= got['sent_before_error']


def test_writer_on_a_full_disk_then_bench_calls_the_bag_incomplete(small_disk):
    """The writer alone on the same real filesystem, message by message: the write that meets
    the full disk raises OSError once, the close writes every message accepted, and the bench's
    check (``lct-ff bench`` exits 1 on it) names the bag incomplete."""
    from lct_ff.bag import BagWriter, BagWriterSettings
    from lct_ff.cli.bench import bag_problem
    w = BagWriter(small_disk / 'b', BagWriterSettings(chunk_size_bytes=CHUNK,
                                                      compression='none'))
    w.add_topic('/fill', 'std_msgs/msg/String')
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    n, error = 0, None
    while error is None and n < 10_000:
        try:
            w.write('/fill', serialize_message(String(data=f'{n:08d}' + 'x' * PAYLOAD)),
                    1_000_000_000 + n)
        except OSError as exc:
            error = exc
        n += 1
    assert error is not None and error.errno == 28          # ENOSPC
    assert w.close_after_error('disk full in the test') is True
    # CDR: 4 bytes encapsulation, 4 bytes string length, then the text
    idx = [int(m.data[8:16]) for m in iter_raw(small_disk / 'b')]
    assert idx == list(range(n))          # the one that met the full disk is in it too
    assert 'the recorder stopped early: disk full in the test' in bag_problem(small_disk / 'b')
    # a bag closed normally is complete
    ok = BagWriter(small_disk / 'ok', BagWriterSettings(reserve_bytes=0))
    ok.add_topic('/fill', 'std_msgs/msg/String')
    ok.close()
    assert bag_problem(small_disk / 'ok') == ''
