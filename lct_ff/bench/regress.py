"""Regression of a recorded run: its inputs re-run through the current node code, compared.

The library behind ``lct-ff regress`` (:mod:`lct_ff.cli.regress`, which parses and prints).
It sits on the bench floor: it constructs the node classes in this process, or starts them as
processes around the player and the recorder, and falls back on the bench's merged parameter
files. The array-level comparisons and the report are :mod:`lct_ff.bag.regress`.

Deterministic mode (default): the recorded sensor inputs (``/gyro/rate_raw``,
``/adcs/attitude``, ``/lct/target_attitude``) are fed, in the order the recorder received them,
straight into the callbacks of the *current* ``gyro_calibrator``, ``attitude_propagator`` and
``fsm_commander`` node classes (constructed in this process with the run's parameters, never
spun: no DDS traffic, no wall-clock dependence). What they publish is captured and compared
with the outputs recorded in the bag (:mod:`lct_ff.bag.regress`) and, for the attitude, with
the reference ``/truth/attitude`` (Table-2 ``RMSE_α``). Exit status 1 with a readable report
when anything drifts beyond tolerance, 0 otherwise.

Live mode (``--live``): the inputs are replayed by the player node (with ``/clock``) through the
three nodes started as processes with ``use_sim_time:=true``, their outputs are recorded into a
new bag and compared in the same way with :meth:`Tolerances.loose` bounds.

Parameters of the run: the parameter files the recorder embedded in the bag (metadata
``lct_ff.parameters``), else ``config/bench.yaml`` merged over ``config/<node>.yaml``; then
``--params FILE`` and ``--set node.param=value`` (YAML value) on top.
"""
from __future__ import annotations

from contextlib import contextmanager
import importlib
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

from lct_ff.bag.regress import Tolerances, compare_reference, compare_topic
from lct_ff.bench.config import GRAPH, config_dir, merged_parameters
from lct_ff.bench.proc import stop_all
from lct_ff.env import apply_safe_defaults, domain_id_for_run
from lct_ff.errors import LctFfError
from lct_ff.nodes.probe import GraphProbe
from lct_ff.ros.convert import quaternion_from_msg, stamp_to_ns

#: the nodes re-run: name -> (module, class)
CHAIN = {
    'gyro_calibrator': ('lct_ff.nodes.gyro_calibrator', 'GyroCalibratorNode'),
    'attitude_propagator': ('lct_ff.nodes.attitude_propagator', 'AttitudePropagatorNode'),
    'fsm_commander': ('lct_ff.nodes.fsm_commander', 'FsmCommanderNode'),
}
INPUT_TOPICS = ('/gyro/rate_raw', '/adcs/attitude', '/lct/target_attitude')
OUTPUT_TOPICS = ('/gyro/rate', '/gyro/bias', '/lct/attitude', '/fsm/command', '/fsm/dac')
#: live mode: the subscriptions of the chain that must exist before playback starts
LIVE_SUBSCRIBERS = {'/gyro/rate_raw': {'gyro_calibrator'},
                    '/adcs/attitude': {'gyro_calibrator', 'attitude_propagator'},
                    '/gyro/rate': {'attitude_propagator'}, '/lct/attitude': {'fsm_commander'}}


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------
def _ros_blocks(text: str, source: str) -> dict:
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise LctFfError(f'{source}: expected a mapping of node names')
    out = {}
    for node, block in data.items():
        if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
            out[str(node)] = dict(block['ros__parameters'])
    return out


def _merge(dst: dict, blocks: dict) -> None:
    for node in CHAIN:
        dst.setdefault(node, {})
        dst[node].update(blocks.get('/**', {}))
        dst[node].update(blocks.get(node, {}))


def run_parameters(bag, params_files=(), sets=()) -> tuple[dict, str]:
    """``({node: {param: value}}, where they came from)`` for the re-run (see module doc)."""
    # lazy: lct_ff.bag.reader loads mcap at import; only run_parameters() needs it
    from lct_ff.bag.reader import read_metadata

    # lazy: lct_ff.nodes.recorder loads rclpy at import; only run_parameters() needs it
    from lct_ff.nodes.recorder import PARAMETERS_METADATA
    params: dict = {n: {} for n in CHAIN}
    embedded = read_metadata(bag, PARAMETERS_METADATA)
    if embedded:
        for path, text in embedded.items():
            _merge(params, _ros_blocks(text, f'{path} (embedded in the bag)'))
        source = 'parameters embedded in the bag'
    else:
        merged = merged_parameters(config_dir() / 'bench.yaml',
                                   [s for s in GRAPH if s.name in CHAIN])
        _merge(params, merged)
        source = f'{config_dir()}/bench.yaml over the node files (none embedded in the bag)'
    for f in params_files:
        _merge(params, _ros_blocks(Path(f).read_text(), str(f)))
        source += f' + {f}'
    for item in sets:
        key, sep, val = str(item).partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or node not in CHAIN or not name:
            raise LctFfError(f'--set {item!r} is not NODE.PARAM=VALUE with NODE one of '
                             f'{", ".join(CHAIN)}')
        params[node][name] = yaml.safe_load(val)
        source += f' + {key}={val}'
    return params, source


def _overrides(node_name: str, values: dict):
    """rclpy parameter overrides for the parameters ``node_name`` declares."""

    # lazy: rclpy is slow to import; only _overrides() needs it
    from rclpy.parameter import Parameter
    module = importlib.import_module(CHAIN[node_name][0])
    declared = {p.name for p in getattr(module, 'PARAMS', [])}
    return [Parameter(k, value=v) for k, v in values.items() if k in declared]


# --------------------------------------------------------------------------------------------
# deterministic re-run through the node classes
# --------------------------------------------------------------------------------------------
@contextmanager
def _captured_publishes():
    """Every ``Publisher.publish`` in this process goes into ``captured[topic]`` instead.

    The message is copied through its serialisation, as the wire would: nodes reuse one
    outgoing message object per topic.
    """
    # lazy: rclpy is slow to import; only _captured_publishes() needs it
    from rclpy.publisher import Publisher

    # lazy: rclpy is slow to import; only _captured_publishes() needs it
    from rclpy.serialization import deserialize_message, serialize_message
    captured: dict[str, list] = {}
    original = Publisher.publish

    def publish(self, msg):
        if isinstance(msg, bytes):
            msg = deserialize_message(msg, self.msg_type)
        else:
            msg = deserialize_message(serialize_message(msg), type(msg))
        captured.setdefault(self.topic_name, []).append(msg)

    Publisher.publish = publish
    try:
        yield captured
    finally:
        Publisher.publish = original


def _recorded(bag, topics) -> dict[str, list]:
    """``{topic: [(log_ns, stamp_ns, rclpy message), ...]}`` in log-time order."""
    # lazy: rclpy is slow to import; only _recorded() needs it
    from rclpy.serialization import deserialize_message

    # lazy: lct_ff.bag.reader loads mcap at import; only _recorded() needs it
    from lct_ff.bag.reader import bag_info, iter_raw

    # lazy: lct_ff.nodes.recorder loads rclpy at import; only _recorded() needs it
    from lct_ff.nodes.recorder import import_message_type

    # lazy: lct_ff.ros.convert loads rclpy at import; only _recorded() needs it
    from lct_ff.ros.convert import stamp_to_ns
    info = bag_info(bag)
    present = [t for t in topics if t in info.topics]
    classes = {t: import_message_type(info.topics[t].type) for t in present}
    out: dict[str, list] = {t: [] for t in topics}
    for m in iter_raw(bag, present):
        msg = deserialize_message(m.data, classes[m.topic])
        stamp = stamp_to_ns(msg.header.stamp) if hasattr(msg, 'header') else m.log_time_ns
        out[m.topic].append((m.log_time_ns, stamp, msg))
    return out


def _order_keys(new_msgs, recorded, fallback) -> list[tuple[int, object]]:
    """Arrival keys for re-computed messages, in publication order: the recorded log time of
    the message with the same stamp (when the live graph's arrival order is known), else
    ``fallback(stamp)``; never decreasing, since DDS delivers one writer's samples in the
    order they were published."""
    # lazy: lct_ff.ros.convert loads rclpy at import; only _order_keys() needs it
    from lct_ff.ros.convert import stamp_to_ns
    log_of = {stamp: log for log, stamp, _ in recorded}
    out = []
    last = None
    for msg in new_msgs:
        s = stamp_to_ns(msg.header.stamp)
        key = log_of.get(s, fallback(s))
        last = key if last is None else max(last, key)
        out.append((last, msg))
    return out


def rerun(bag, params: dict) -> tuple[dict, dict]:
    """Re-run the chain on the bag's inputs; ``(re-computed, recorded)`` rclpy messages."""

    # lazy: rclpy is slow to import; only rerun() needs it
    import rclpy

    # lazy: rclpy is slow to import; only rerun() needs it
    from rclpy.context import Context

    rec = _recorded(bag, INPUT_TOPICS + OUTPUT_TOPICS + ('/truth/attitude',))
    if not rec['/gyro/rate_raw'] or not rec['/adcs/attitude']:
        raise LctFfError(f'{bag}: needs /gyro/rate_raw and /adcs/attitude to re-run')
    context = Context()
    # a domain of its own: the never-spun nodes must not meet a live graph
    rclpy.init(context=context, domain_id=domain_id_for_run(os.getpid() + 7))
    nodes = {}
    try:
        for name, (module, cls_name) in CHAIN.items():
            cls = getattr(importlib.import_module(module), cls_name)
            nodes[name] = cls(context=context,
                              parameter_overrides=_overrides(name, params.get(name, {})))
        with _captured_publishes() as cap:
            cal, prop, fsm = (nodes['gyro_calibrator'], nodes['attitude_propagator'],
                              nodes['fsm_commander'])
            # stage 1: calibrator in the recorder's arrival order of its two inputs
            events = sorted([(log, 1, m) for log, _, m in rec['/gyro/rate_raw']]
                            + [(log, 0, m) for log, _, m in rec['/adcs/attitude']],
                            key=lambda e: (e[0], e[1]))
            for _, kind, msg in events:
                (cal.on_adcs if kind == 0 else cal.on_raw)(msg)
            rates = list(cap.get('/gyro/rate', []))
            # stage 2: propagator; a re-computed rate arrives when the recorded one did
            raw_log = {stamp: log for log, stamp, _ in rec['/gyro/rate_raw']}
            keyed = _order_keys(rates, rec['/gyro/rate'], lambda s: raw_log.get(s, 0) + 1)
            events = sorted([(log, 0, m) for log, _, m in rec['/adcs/attitude']]
                            + [(k, 1, m) for k, m in keyed], key=lambda e: (e[0], e[1]))
            rate_key = {id(m): k for k, m in keyed}
            for _, kind, msg in events:
                (prop.on_adcs if kind == 0 else prop.on_gyro)(msg)
            atts = list(cap.get('/lct/attitude', []))
            # stage 3: commander, with the recorded target updates
            rate_key_by_stamp = {stamp_to_ns(m.header.stamp): rate_key[id(m)] for m in rates}
            keyed = _order_keys(atts, rec['/lct/attitude'],
                                lambda s: rate_key_by_stamp.get(s, 0) + 1)
            events = sorted([(log, 0, m) for log, _, m in rec['/lct/target_attitude']]
                            + [(k, 1, m) for k, m in keyed], key=lambda e: (e[0], e[1]))
            # the re-run checks the chain's arithmetic, not the recording's timing: each command
            # is "sent" at its sample's stamp, so the stale-command rule withholds none
            now = [0]
            fsm.send_clock_ns = lambda: now[0]
            for _, kind, msg in events:
                if kind == 1:
                    now[0] = quaternion_from_msg(msg)[0]
                (fsm.on_target if kind == 0 else fsm.on_attitude)(msg)
            new = {t: list(cap.get(t, [])) for t in OUTPUT_TOPICS}
    finally:
        for node in nodes.values():
            node.close()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return new, {t: [m for _, _, m in rec[t]] for t in OUTPUT_TOPICS + ('/truth/attitude',)}


def _arrays(topic: str, msgs) -> tuple[np.ndarray, np.ndarray]:
    # lazy: lct_ff.ros loads rclpy at import; only _arrays() needs it
    from lct_ff.ros import convert
    if not msgs:
        return np.zeros(0, np.int64), np.zeros((0, 4 if 'attitude' in topic else 3))
    if topic in ('/lct/attitude', '/truth/attitude'):
        t, v = convert.quaternion_batch(msgs)
    else:
        t, v = convert.vector3_batch(msgs)
    return np.asarray(t, np.int64), np.asarray(v, float)


def compare(bag, new: dict, recorded: dict, tol, mode: str) -> dict:
    """Comparison of every output topic and of the attitude against the reference."""
    # lazy: lct_ff.bag.analysis loads mcap at import; only compare() needs it
    from lct_ff.bag.analysis import AnalysisConfig, evaluate

    # lazy: lct_ff.bag.extract loads mcap at import; only compare() needs it
    from lct_ff.bag.extract import Stream
    result = {'bag': str(bag), 'mode': mode, 'topics': {}}
    for topic in OUTPUT_TOPICS:
        rec = _arrays(topic, recorded.get(topic, []))
        if rec[0].size == 0:
            continue      # not recorded: nothing to compare against
        result['topics'][topic] = compare_topic(topic, rec, _arrays(topic, new.get(topic, [])),
                                                tol)
    truth = _arrays('/truth/attitude', recorded.get('/truth/attitude', []))
    if truth[0].size:
        ref = Stream('/truth/attitude', 'geometry_msgs/msg/QuaternionStamped', truth[0],
                     truth[0], truth[1])
        rows = {}
        for name, msgs in (('recorded', recorded.get('/lct/attitude', [])),
                           ('rerun', new.get('/lct/attitude', []))):
            t, q = _arrays('/lct/attitude', msgs)
            if t.size == 0:
                rows[name] = {'n': 0}
                continue
            ev = evaluate(Stream('/lct/attitude', '', t, t, q), ref, AnalysisConfig())
            rows[name] = ev['windows']['full']['table2']
        result['reference'] = compare_reference(rows['recorded'], rows['rerun'], tol)
    result['ok'] = all(c['ok'] for c in result['topics'].values()) and \
        result.get('reference', {'ok': True})['ok']
    return result


# --------------------------------------------------------------------------------------------
# live replay through the graph with use_sim_time
# --------------------------------------------------------------------------------------------
def live_rerun(bag, params: dict, rate: float, timeout_s: float, duration_s: float = 0.0
               ) -> tuple[dict, dict]:
    """Replay the inputs with the player, run the three nodes on ``/clock``, record them.

    Playback starts at the first input message; with ``duration_s`` > 0 only that much bag
    time is replayed and the recorded outputs are compared up to the last replayed gyro stamp.
    """
    # lazy: lct_ff.bag.reader loads mcap at import; only live_rerun() needs it
    from lct_ff.bag.reader import bag_info, iter_raw

    # lazy: lct_ff.ros.convert loads rclpy at import; only live_rerun() needs it
    from lct_ff.ros.convert import stamp_to_ns
    rec = _recorded(bag, OUTPUT_TOPICS + ('/truth/attitude', '/gyro/rate_raw'))
    info = bag_info(bag)
    inputs = [t for t in INPUT_TOPICS if t in info.topics]
    # start at the first input (a bench bag opens with the recorder's lead before the epoch)
    first_ns = min(next(iter_raw(bag, [t])).log_time_ns for t in inputs)
    offset_s = max(0.0, (first_ns - info.start_ns) * 1e-9 - 0.05)
    end_ns = info.end_ns if duration_s <= 0 else info.start_ns + (offset_s + duration_s) * 1e9
    played = [st for log, st, _ in rec.pop('/gyro/rate_raw') if log <= end_ns]
    cutoff = max(played) if played else 0

    tmp = Path(tempfile.mkdtemp(prefix='lct_ff_regress_'))
    env = apply_safe_defaults(dict(os.environ))
    # a domain of its own: the replayed graph must not meet a live one (or the caller's)
    env['ROS_DOMAIN_ID'] = str(domain_id_for_run(os.getpid() + 13))
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parents[2])]
                                        + ([env['PYTHONPATH']] if env.get('PYTHONPATH')
                                           else []))
    pfile = tmp / 'params.yaml'
    pfile.write_text(yaml.safe_dump({n: {'ros__parameters': {**params.get(n, {}),
                                                             'use_sim_time': True}}
                                     for n in CHAIN}, sort_keys=False))
    out_bag = tmp / 'live'
    procs = []

    def start(args, name):
        log = open(tmp / f'{name}.log', 'w')
        procs.append((name, subprocess.Popen([sys.executable, '-m', *args], env=env,
                                             stdout=log, stderr=subprocess.STDOUT), log))

    graph = GraphProbe(domain_id=int(env['ROS_DOMAIN_ID']))
    try:
        for name, (module, _) in CHAIN.items():
            start([module, '--ros-args', '--params-file', str(pfile)], name)
        start(['lct_ff.nodes.recorder', '--ros-args', '-p', f'output:={out_bag}',
               '-p', "include_regex:=" + '|'.join(OUTPUT_TOPICS),
               '-p', 'discovery_period_s:=0.1'], 'recorder')

        # every output needs its node's publisher and the recorder's subscription in the
        # graph before the inputs flow, else the first outputs are lost to discovery
        def subscribers(topic) -> set[str]:
            return {i.node_name for i in graph.node.get_subscriptions_info_by_topic(topic)}

        def ready() -> bool:
            n = graph.node
            return all(n.get_publishers_info_by_topic(t) and 'recorder' in subscribers(t)
                       for t in OUTPUT_TOPICS) and all(
                need <= subscribers(t) for t, need in LIVE_SUBSCRIBERS.items())

        if not graph.wait_for(ready, timeout_s):
            raise LctFfError(f'the live graph did not come up within {timeout_s} s; logs in '
                             f'{tmp}')
        last_dac = [0]
        graph.subscribe('/fsm/dac', lambda m: last_dac.__setitem__(
            0, max(last_dac[0], stamp_to_ns(m.header.stamp))), timeout_s)
        topics_yaml = '[' + ', '.join(inputs) + ']'
        counts = '[' + ', '.join(f"'{t}:={len(LIVE_SUBSCRIBERS[t])}'" for t in inputs
                                 if t in LIVE_SUBSCRIBERS) + ']'
        player = subprocess.Popen(
            [sys.executable, '-m', 'lct_ff.nodes.player', '--ros-args', '-p', f'bag:={bag}',
             '-p', f'rate:={float(rate)}', '-p', f'topics:={topics_yaml}',
             '-p', f'start_offset_s:={offset_s}', '-p', f'duration_s:={float(duration_s)}',
             '-p', 'wait_for_subscribers_s:=30.0', '-p', f'wait_for_counts:={counts}',
             '-p', 'publish_clock:=true'],
            env=env, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        # spin the checker while the player (bounded wait for its subscribers) plays
        deadline = time.monotonic() + timeout_s
        while player.poll() is None and time.monotonic() < deadline:
            graph.spin(0.1)
        if player.poll() is None:
            player.kill()
        out = player.communicate(timeout=10)[0]
        if player.returncode != 0:
            raise LctFfError(f'player failed ({player.returncode}):\n{out[-2000:]}')
        # the end of the chain reached this process: the recorder's copy is as far along;
        # 5 s bound for the last samples (some may legitimately never come)
        graph.wait_for(lambda: last_dac[0] >= cutoff, 5.0)
        graph.spin(0.2)
    finally:
        graph.close()
        stop_all([p for _name, p, _log in reversed(procs)], timeout_s=15.0)
        for _name, _p, log in procs:
            log.close()
    new = _recorded(out_bag, OUTPUT_TOPICS)
    return ({t: [m for _, _, m in new[t]] for t in OUTPUT_TOPICS},
            {t: [m for _, st, m in rec[t] if st <= cutoff] for t in rec})

# --------------------------------------------------------------------------------------------
# the whole regression
# --------------------------------------------------------------------------------------------
def regress(bag, params_files=(), sets=(), tolerances=(), live: bool = False, rate: float = 1.0,
            timeout_s: float = 300.0, duration_s: float = 0.0) -> dict:
    """Re-run ``bag`` through the current code and compare; the result dict (``ok``, ...).

    Parameters as :func:`run_parameters` (``params_files``, ``sets`` = ``NODE.PARAM=VALUE``
    strings); ``tolerances`` are ``NAME=VALUE`` overrides of :class:`~lct_ff.bag.regress.
    Tolerances` (its :meth:`~lct_ff.bag.regress.Tolerances.loose` bounds when ``live``).
    Deterministic re-run (:func:`rerun`) by default, else the live replay (:func:`live_rerun`
    at ``rate``, giving up after ``timeout_s``, ``duration_s`` of bag time, 0 = all).
    """
    params, source = run_parameters(bag, params_files, sets)
    base = Tolerances.loose() if live else Tolerances()
    tol = base.with_overrides(tolerances)
    if live:
        new, recorded = live_rerun(bag, params, rate, timeout_s, duration_s)
        mode = f'live replay through the graph at rate {rate:g}, use_sim_time'
    else:
        new, recorded = rerun(bag, params)
        mode = 'deterministic re-run of the node callbacks'
    result = compare(bag, new, recorded, tol, mode)
    result['parameters_source'] = source
    return result
