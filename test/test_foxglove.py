"""Foxglove sees the graph and the bags as they are, checked with Foxglove's own packages.

The Node scripts in test/node (installed by scripts/setup.sh with ``npm ci``, versions pinned
in package-lock.json) use what the Foxglove app uses: the ``@foxglove/ws-protocol`` client,
``@foxglove/rosmsg`` + ``@foxglove/rosmsg2-serialization`` for ``ros2msg``/CDR channels,
protobufjs for the SDK's own schemas, and ``@mcap/core`` with ``fzstd``/``lz4js`` for bags.
Nobody here wrote them; the assertions compare what they decode with what the graph published
(live) and with the project's Python reader (bags).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys
import threading

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from ros_helpers import (
    CLI_CODE,
    ROOT,
    NodeProcess,
    RosTestContext,
    child_env,
    poll_until,
    wait_until,
)

from lct_ff.bag import BagWriterSettings
from lct_ff.bag.reader import bag_files, bag_info, iter_decoded, recover
from lct_ff.bench.proc import stop as stop_process
from lct_ff.core import frames
from lct_ff.core.fsm import FsmChainConfig
from lct_ff.core.metrics import error_vectors
from lct_ff.nodes.live_bridge import (
    FRAMES_CHANNEL,
    POINTING_CHANNEL,
    POINTING_SCHEMA,
    SCENE_CHANNEL,
)
from lct_ff.ros import convert

NODE_DIR = ROOT / 'test' / 'node'
BENCH_BAG = ROOT / 'test' / 'data' / 'bench_bag'
LAYOUT = ROOT / 'config' / 'foxglove' / 'lct_ff_layout.json'
BRIDGE_CHANNELS = {FRAMES_CHANNEL, SCENE_CHANNEL, POINTING_CHANNEL}
#: the optical head's topics (lct_ff.nodes.optical_head), newer than the shipped bench bag
OPTICAL_TOPICS = frozenset({'/optical/spot_offset', '/optical/qpd'})


@pytest.fixture(scope='module')
def node_tools():
    node = shutil.which('node')
    if node is None or not (NODE_DIR / 'node_modules' / '@foxglove' / 'ws-protocol').is_dir():
        pytest.fail('Node.js 20 and the npm packages of test/node are needed: run '
                    'bash scripts/setup.sh (it runs npm ci there)')
    return node


def run_node(node: str, script: str, *args: str, timeout: float = 60.0):
    """Run a test/node script; (returncode, the JSON objects it printed, stderr)."""
    proc = subprocess.run([node, str(NODE_DIR / script), *args], cwd=NODE_DIR,
                          capture_output=True, text=True, timeout=timeout)
    out = [json.loads(line) for line in proc.stdout.splitlines() if line.strip()]
    return proc.returncode, out, proc.stderr


def plain(value):
    """A decoded Python message (mcap_ros2) as plain data, comparable with Foxglove's JSON."""
    if hasattr(value, '__slots__'):
        return {k: plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def same(fox, py) -> bool:
    """Foxglove's decoded value equals the Python one; 64-bit integers come as decimal strings
    (JavaScript bigint) and NaN/infinities as strings (test/node/json.mjs)."""
    if isinstance(py, dict):
        return isinstance(fox, dict) and fox.keys() == py.keys() and all(
            same(fox[k], py[k]) for k in py)
    if isinstance(py, list):
        return isinstance(fox, list) and len(fox) == len(py) and all(
            same(a, b) for a, b in zip(fox, py))
    if isinstance(py, int) and not isinstance(py, bool) and isinstance(fox, str):
        return int(fox) == py
    if isinstance(py, float) and isinstance(fox, str):      # "NaN", "Infinity", "-Infinity"
        f = float(fox)
        return (math.isnan(f) and math.isnan(py)) or f == py
    return fox == py


def check_bag_in_foxglove(node: str, bag_dir: Path) -> dict:
    """Every channel of every file decodes in Foxglove's reader; counts and the first and last
    message of each topic equal the project's Python reader. Returns {topic: first decoded}."""
    files = bag_files(bag_dir)
    rc, results, err = run_node(node, 'bag_check.mjs', *map(str, files), timeout=300)
    assert rc == 0, (err, [r['errors'] for r in results])
    assert len(results) == len(files)
    counts: dict[str, int] = {}
    first: dict[str, dict] = {}
    last: dict[str, dict] = {}
    for r in results:
        assert r['profile'] == 'ros2' and r['errors'] == []
        for topic, ch in r['channels'].items():
            assert ch['schemaEncoding'] == 'ros2msg' and ch['messageEncoding'] == 'cdr', topic
            assert ch['decodeErrors'] == 0, topic
            counts[topic] = counts.get(topic, 0) + ch['count']
            if ch['first'] is not None:
                first.setdefault(topic, ch['first'])
                last[topic] = ch['last']
    info = bag_info(bag_dir)
    assert counts == {t: s.message_count for t, s in info.topics.items()}
    assert sum(counts.values()) > 0
    py_first: dict[str, object] = {}
    py_last: dict[str, object] = {}
    for raw, msg in iter_decoded(bag_dir):
        py_first.setdefault(raw.topic, (raw, msg))
        py_last[raw.topic] = (raw, msg)
    for topic in counts:
        if not counts[topic]:
            # a channel the recorder opened that got no message (it subscribed to
            # /parameter_events after the last event, seen in a full-suite run): counted 0 by
            # both readers above, nothing to compare
            assert topic not in py_first, topic
            continue
        for fox, (raw, msg) in ((first[topic], py_first[topic]), (last[topic], py_last[topic])):
            assert int(fox['log_time_ns']) == raw.log_time_ns, topic
            assert same(fox['message'], plain(msg)), (topic, fox['message'], plain(msg))
    return {t: f['message'] for t, f in first.items()}


def test_shipped_bench_bag_opens_in_foxglove(node_tools):
    decoded = check_bag_in_foxglove(node_tools, BENCH_BAG)
    assert {'/lct/attitude', '/fsm/command', '/fsm/dac', '/gyro/bias'} <= set(decoded)


@pytest.mark.parametrize('compression', ['lz4', 'none'])
def test_bench_bag_in_the_other_compressions_opens_in_foxglove(node_tools, tmp_path,
                                                               compression):
    """The recorder's other chunk compressions (lz4 through lz4js, none) decode too."""
    out = tmp_path / f'bench_{compression}'
    recover(bag_files(BENCH_BAG)[0], out, BagWriterSettings(compression=compression,
                                                            flush_period_s=0.0))
    decoded = check_bag_in_foxglove(node_tools, out)
    assert set(decoded) == set(bag_info(BENCH_BAG).topics)


def _resolve(message: dict, fields: str):
    value = message
    for f in fields.split('.'):
        assert isinstance(value, dict) and f in value, f'{fields}: no field {f!r} in {value}'
        value = value[f]
    return value


def check_layout(decoded: dict, missing_ok: frozenset = frozenset()) -> None:
    """Every plotted path of the layout reads a number from a message Foxglove's reader
    decoded (``decoded``: {topic: first message}), or a field of the bridge's pointing-error
    schema; topics in ``missing_ok`` may be absent. The 3D panel uses the bridge's frames."""
    layout = json.loads(LAYOUT.read_text())
    panels = layout['configById']

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])

    assert sorted(leaves(layout['layout'])) == sorted(panels)
    plotted = set()
    for key, cfg in panels.items():
        if not key.startswith('Plot!'):
            continue
        assert cfg['paths'], key
        for series in cfg['paths']:
            topic, fields = series['value'].split('.', 1)
            plotted.add(topic)
            if topic in decoded:
                value = _resolve(decoded[topic], fields)
                # a number (non-finite ones come as "NaN"/"Infinity", test/node/json.mjs)
                assert isinstance(value, (int, float)) or value in (
                    'NaN', 'Infinity', '-Infinity'), series
            elif topic == POINTING_CHANNEL:        # the bridge's JSON channel
                assert fields.split('.')[0] in POINTING_SCHEMA['properties'], series
            else:
                assert topic in missing_ok, f'{key}: no {topic} in the bag'
    assert {'/fsm/command', '/fsm/dac', '/gyro/bias', '/optical/spot_offset',
            POINTING_CHANNEL} <= plotted
    view = panels['3D!lct_ff']
    assert view['followTf'] == frames.REFERENCE_FRAME
    assert {k.removeprefix('frame:') for k in view['transforms']} == {
        frames.REFERENCE_FRAME, frames.BODY_FRAME, frames.TRUTH_FRAME, frames.FSM_FRAME,
        frames.BEAM_FRAME}
    assert set(view['topics']) <= BRIDGE_CHANNELS
    assert panels['DiagnosticSummary!lct_ff']['topicToRender'] in decoded


def test_layout_panels_read_fields_that_exist(node_tools):
    # the shipped bag predates the optical head: its topics are checked on the live bench's bag
    check_layout(check_bag_in_foxglove(node_tools, BENCH_BAG), OPTICAL_TOPICS)


def _bridge_port(bridge: NodeProcess) -> int:
    marker = 'for Foxglove on ws://127.0.0.1:'
    text = bridge.output()
    if marker not in text:
        return 0
    return int(text.split(marker, 1)[1].split()[0])


def _stamp(header: dict) -> int:
    return int(header['stamp']['sec']) * 1_000_000_000 + int(header['stamp']['nanosec'])


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_live_bench_in_foxglove_and_its_bag(node_tools, tmp_path):
    """A live bench through the bridge: Foxglove's client decodes /lct/attitude and
    /fsm/command to exactly what the graph published (the bridge forwards the CDR bytes), the
    frames and the pointing error agree with the core computed from the same messages, and
    the bag the bench recorded opens in Foxglove's reader with the Python reader's counts."""
    ctx = RosTestContext('foxglove_probe')
    bench = None
    bridge = NodeProcess('live_bridge', overrides={'port': 0}, log_dir=tmp_path)
    try:
        wait_until(lambda: _bridge_port(bridge) or bridge.proc.poll() is not None, 60.0,
                   what='the bridge to serve')
        port = _bridge_port(bridge)
        assert port, bridge.output()
        published = {'/lct/attitude': {}, '/fsm/command': {}, '/truth/attitude': {}}
        for topic, cls in (('/lct/attitude', QuaternionStamped),
                           ('/fsm/command', Vector3Stamped),
                           ('/truth/attitude', QuaternionStamped)):
            ctx.node.create_subscription(
                cls, topic, lambda m, _t=topic: published[_t].__setitem__(
                    convert.stamp_to_ns(m.header.stamp), m), 2000)
        bag = tmp_path / 'bag'
        bench = subprocess.Popen(
            [sys.executable, '-c', CLI_CODE, 'bench', '--duration', '40', '--no-offline',
             '--no-ff-off-run', '--quiet', '--record', str(bag),
             '--run-dir', str(tmp_path / 'run')],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)
        ctx.wait(lambda: len(published['/fsm/command']) >= 50 or bench.poll() is not None,
                 180.0, 'the bench to command the FSM')
        assert bench.poll() is None, bench.stdout.read()[-3000:]
        n = 100
        # the probe keeps receiving while the client decodes (its queue holds 10 s only)
        stop = threading.Event()

        def spin():
            while not stop.is_set():
                ctx.spin(0.02)

        spinner = threading.Thread(target=spin, daemon=True)
        spinner.start()
        try:
            rc, out, err = run_node(
                node_tools, 'live_client.mjs', f'ws://127.0.0.1:{port}',
                f'/lct/attitude,/fsm/command,{FRAMES_CHANNEL},{POINTING_CHANNEL},'
                f'{SCENE_CHANNEL}:1', str(n), '90000', timeout=150)
            # what the client decoded the probe receives too (reliable): wait for the last
            got = {t: {_stamp(r['message']['header']) for r in out[0]['messages'][t]}
                   for t in ('/lct/attitude', '/fsm/command')} if out else {}
            if out:     # the stamps the frames and the pointing errors were computed from
                for rec in out[0]['messages'][FRAMES_CHANNEL]:
                    if any(t['child_frame_id'] == frames.BEAM_FRAME
                           for t in rec['message']['transforms']):
                        st = rec['message']['transforms'][0]['timestamp']
                        got['/fsm/command'].add(int(st['seconds']) * 10**9 + int(st['nanos']))
                for rec in out[0]['messages'][POINTING_CHANNEL]:
                    st = rec['message']['timestamp']
                    t_ns = int(st['sec']) * 10**9 + int(st['nsec'])
                    got.setdefault('/truth/attitude', set()).add(t_ns)
                    got['/lct/attitude'].add(t_ns)
            poll_until(lambda: all(s in published[t] for t, ss in got.items() for s in ss),
                       15.0)
        finally:
            stop.set()
            spinner.join(10)
        got = out and {t: len(v) for t, v in out[0]['messages'].items()}
        assert rc == 0, (err, got, out and out[0]['errors'], bridge.output()[-3000:])
        result = out[0]
        assert result['protocol'] == 'foxglove.sdk.v1' and result['errors'] == []
        channels = {c['topic']: c for c in result['channels']}
        graph = dict(ctx.node.get_topic_names_and_types())
        for topic in ('/adcs/attitude', '/truth/attitude', '/gyro/rate_raw', '/gyro/rate',
                      '/gyro/bias', '/gyro/temperature', '/lct/attitude', '/fsm/command',
                      '/fsm/dac', '/diagnostics'):
            ch = channels[topic]
            assert (ch['encoding'], ch['schemaEncoding']) == ('cdr', 'ros2msg'), ch
            assert ch['schemaName'] == graph[topic][0], ch
        assert channels[FRAMES_CHANNEL]['schemaName'] == 'foxglove.FrameTransforms'
        msgs = result['messages']
        for topic, body in (('/lct/attitude', 'quaternion'), ('/fsm/command', 'vector')):
            assert len(msgs[topic]) == n, topic
            for rec in msgs[topic]:
                fox = rec['message']
                sent = published[topic][_stamp(fox['header'])]   # the graph published it
                assert fox['header']['frame_id'] == sent.header.frame_id
                keys = 'xyzw' if body == 'quaternion' else 'xyz'
                # the CDR bytes are forwarded untouched: float64 values are bit-identical
                assert [fox[body][k] for k in keys] == [getattr(getattr(sent, body), k)
                                                        for k in keys], topic
        cfg = FsmChainConfig()
        fsm_q = frames.fsm_in_body(cfg.axis_map)
        beams_seen = 0
        for rec in msgs[FRAMES_CHANNEL]:
            tfs = {(t['parent_frame_id'], t['child_frame_id']): t
                   for t in rec['message']['transforms']}
            stamp = tfs[('hexapod', 'lct_body')]['timestamp']     # google.protobuf.Timestamp
            t_ns = int(stamp['seconds']) * 10**9 + int(stamp['nanos'])
            rot = {k: np.array([v['rotation'][c] for c in 'xyzw']) for k, v in tfs.items()}
            np.testing.assert_allclose(rot[('lct_body', 'fsm')], fsm_q, atol=1e-15)
            if ('fsm', 'fsm_beam') not in rot:
                # sent on an estimate before the bridge had any command: no beam yet
                assert not beams_seen, 'a frame without the beam after one with it'
            else:
                beams_seen += 1
                cmd = published['/fsm/command'][t_ns]
                beam = frames.beam_from_mech([cmd.vector.x, cmd.vector.y], cfg)
                np.testing.assert_allclose(rot[('fsm', 'fsm_beam')], beam, atol=1e-15)
            # the body frame: the estimate of the command's stamp (the one the command was made
            # from), or, if the bridge lost that one (best effort), a recent one
            body = rot[('hexapod', 'lct_body')]
            near = [s for s, m in published['/lct/attitude'].items()
                    if abs(s - t_ns) < 200_000_000
                    and np.allclose(convert.quaternion_from_msg(m)[1], body, rtol=0, atol=1e-15)]
            assert near, t_ns
        assert len(msgs[FRAMES_CHANNEL]) == n and beams_seen >= n - 10
        for rec in msgs[POINTING_CHANNEL]:
            m = rec['message']
            t_ns = int(m['timestamp']['sec']) * 10**9 + int(m['timestamp']['nsec'])
            q_est = convert.quaternion_from_msg(published['/lct/attitude'][t_ns])[1]
            q_true = convert.quaternion_from_msg(published['/truth/attitude'][t_ns])[1]
            eps, alpha = error_vectors(q_est, q_true)
            assert m['alpha_rad'] == pytest.approx(alpha[0], rel=1e-12, abs=1e-15)
            assert m['alpha_deg'] == pytest.approx(math.degrees(alpha[0]), rel=1e-12,
                                                   abs=1e-13)
            assert [m['eps_rad'][k] for k in 'xyz'] == pytest.approx(list(eps[0]), abs=1e-15)
        assert len(msgs[POINTING_CHANNEL]) == n
        scene = msgs[SCENE_CHANNEL][0]['message']['entities']
        assert {(e['id'], e['frame_id']) for e in scene} == {
            ('terminal', frames.BODY_FRAME), ('beam', frames.BEAM_FRAME)}
        assert bench.wait(timeout=240) == 0
        # the bag of this run has every topic the layout plots (the optical head's too)
        check_layout(check_bag_in_foxglove(node_tools, bag))
    finally:
        if bench is not None:
            # SIGINT: the bench stops its node processes (a SIGKILL would orphan them)
            stop_process(bench, timeout_s=60.0)
        assert bridge.stop() == 0, bridge.output()[-3000:]
        ctx.close()


def test_live_bridge_refuses_a_bad_fsm_file_and_names_it(tmp_path):
    bad = tmp_path / 'fsm.yaml'
    bad.write_text('something_else: {}\n')
    proc = subprocess.run(
        [sys.executable, '-m', 'lct_ff.nodes.live_bridge', '--ros-args', '-p', 'port:=0',
         '-p', f'fsm_params_file:={bad}'], cwd=ROOT, env=child_env(), capture_output=True,
        text=True, timeout=60)
    assert proc.returncode == 2
    assert 'fsm_params_file' in proc.stderr and str(bad) in proc.stderr, proc.stderr


def test_live_bridge_refuses_a_port_in_use_and_names_it(tmp_path):
    import socket
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [sys.executable, '-c', CLI_CODE, 'live', '--port', str(port)], cwd=ROOT,
            env=child_env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert f'cannot serve on 127.0.0.1:{port}' in proc.stderr and 'invalid parameter' in \
        proc.stderr, proc.stderr


def test_lct_ff_live_help_names_the_connection():
    proc = subprocess.run([sys.executable, '-c', CLI_CODE, 'live', '--help'], cwd=ROOT,
                          env={**os.environ, **child_env()}, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0
    assert 'ws://localhost:8765' in proc.stdout and 'lct_ff_layout.json' in proc.stdout
    assert proc.stdout.count('(default: 8765)') == 1


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_bridge_in_a_namespace_draws_that_graphs_terminal(node_tools, tmp_path):
    """``__ns:=/bench`` on the bridge: its frames follow ``/bench/lct/attitude`` and
    ``/bench/fsm/command``, never the same names at the root (another terminal)."""
    ctx = RosTestContext('foxglove_ns_probe')
    bridge = NodeProcess('live_bridge', overrides={'port': 0}, log_dir=tmp_path,
                         ros_args=['-r', '__ns:=/bench'])
    q_bench = frames.body_in_reference(
        np.array([0.0, math.sin(0.05), 0.0, math.cos(0.05)]))      # 0.1 rad about y
    q_root = np.array([0.0, 0.0, 0.0, 1.0])
    pubs = {name: ctx.publisher(cls, name) for name, cls in (
        ('/bench/lct/attitude', QuaternionStamped), ('/bench/fsm/command', Vector3Stamped),
        ('/lct/attitude', QuaternionStamped), ('/fsm/command', Vector3Stamped))}
    stop = threading.Event()

    def publish():                      # 100 Hz of each, stamps on a 10 ms grid
        k = 0
        while not stop.is_set():
            t_ns = 1_000_000_000_000 + k * 10_000_000
            for ns, q, mech in (('/bench', q_bench, (1e-3, -2e-3)), ('', q_root, (0.0, 0.0))):
                pubs[f'{ns}/lct/attitude'].publish(convert.quaternion_stamped(t_ns, q,
                                                                              'lct_body'))
                pubs[f'{ns}/fsm/command'].publish(convert.vector3_stamped(t_ns, (*mech, 0.0),
                                                                          'fsm'))
            k += 1
            ctx.spin(0.01)

    spinner = threading.Thread(target=publish, daemon=True)
    try:
        wait_until(lambda: _bridge_port(bridge) or bridge.proc.poll() is not None, 60.0,
                   what='the bridge to serve')
        spinner.start()
        wait_until(lambda: 'channel /bench/fsm/command' in bridge.output(), 60.0,
                   what='the bridge to advertise /bench/fsm/command')
        rc, out, err = run_node(node_tools, 'live_client.mjs',
                                f'ws://127.0.0.1:{_bridge_port(bridge)}', FRAMES_CHANNEL,
                                '20', '60000', timeout=120)
        assert rc == 0, (err, out and out[0]['errors'])
        beam = frames.beam_from_mech([1e-3, -2e-3], FsmChainConfig())
        for rec in out[0]['messages'][FRAMES_CHANNEL]:
            rot = {(t['parent_frame_id'], t['child_frame_id']):
                   np.array([t['rotation'][c] for c in 'xyzw'])
                   for t in rec['message']['transforms']}
            np.testing.assert_allclose(rot[('hexapod', 'lct_body')], q_bench, atol=1e-15)
            if ('fsm', 'fsm_beam') in rot:
                np.testing.assert_allclose(rot[('fsm', 'fsm_beam')], beam, atol=1e-15)
        assert {'/bench/lct/attitude', '/lct/attitude'} <= {
            c['topic'] for c in out[0]['channels']}          # both graphs are served
    finally:
        stop.set()
        if spinner.is_alive():
            spinner.join(10)
        assert bridge.stop() == 0, bridge.output()[-3000:]
        ctx.close()
