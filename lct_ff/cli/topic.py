"""``lct-ff topic``: inspect a running graph as ``ros2 topic`` does (ros2cli is not on PyPI).

- ``lct-ff topic list [-t] [-v] [-c]``: topic names (``-t`` with types, ``-v`` with publisher
  and subscriber counts, ``-c`` only their number), after discovery has settled.
- ``lct-ff topic info TOPIC [-v]``: type, publisher and subscription counts; ``-v`` every
  endpoint with its node, GID and QoS, in ros2cli's layout.
- ``lct-ff topic echo TOPIC [--once] [--field a.b] [--csv] [--no-arr] [--no-str] [-f]
  [-l N] [--flow-style] [-n N]``: each message in ros2cli's YAML, ``---`` after each.
- ``lct-ff topic hz TOPIC [--window N]``: receive rate once a second.
- ``lct-ff topic bw TOPIC [--window N]``: received bandwidth once a second.
- ``lct-ff topic pub TOPIC TYPE [VALUES] [--once | -t N] [-r HZ]``: publish a message
  built from YAML values, e.g. a new target attitude onto the bench.

Relative topic names resolve in the root namespace (``gyro/rate`` is ``/gyro/rate``), as in
ros2cli. Every verb waits for the graph with a deadline (``--timeout``); subscriptions adapt
their QoS to what the publishers offer, so best-effort and latched topics are received too.
"""
from __future__ import annotations

import argparse
from collections import deque
import math
import sys
import time

from lct_ff.errors import LctFfError

# the inspection node lives below the CLI (lct-ff regress --live uses it too)
from lct_ff.nodes.probe import INFRASTRUCTURE, full_name  # noqa: F401 - part of this API
from lct_ff.nodes.probe import GraphProbe as _Graph
from lct_ff.ros.msgtext import (
    get_field,
    message_to_ordered,
    set_fields,
    value_to_csv,
    value_to_yaml,
)

#: ros2cli's default for --truncate-length
DEFAULT_TRUNCATE_LENGTH = 128


def message_to_dict(msg):
    """A generated ROS message as plain Python (dicts, lists, numbers, strings)."""
    return message_to_ordered(msg)


def message_to_yaml(msg) -> str:
    return value_to_yaml(msg)




# --------------------------------------------------------------------------------------------
# list, info
# --------------------------------------------------------------------------------------------
def cmd_list(args) -> int:
    g = _Graph()
    try:
        g.settle(args.timeout, args.settle)
        topics = sorted(g.topics().items())
        if args.count_topics:
            print(len(topics))
            return 0
        for name, types in topics:
            line = name
            if args.show_types or args.verbose:
                line += f' [{", ".join(types)}]'
            if args.verbose:
                line += (f' {g.node.count_publishers(name)} publisher(s), '
                         f'{g.node.count_subscribers(name)} subscriber(s)')
            print(line)
    finally:
        g.close()
    return 0


def format_info(type_str: str, pubs, subs, verbose: bool) -> str:
    """``ros2 topic info [-v]``'s layout; ``pubs``/``subs`` are rclpy TopicEndpointInfo
    (whose ``str()`` is the endpoint block ros2cli prints)."""
    if not verbose:
        return (f'Type: {type_str}\nPublisher count: {len(pubs)}\n'
                f'Subscription count: {len(subs)}')
    out = [f'Type: {type_str}', '', f'Publisher count: {len(pubs)}', '']
    out += [f'{p}\n' for p in pubs]
    out += [f'Subscription count: {len(subs)}', '']
    out += [f'{s}\n' for s in subs]
    return '\n'.join(out).rstrip('\n')


def cmd_info(args) -> int:
    topic = full_name(args.topic)
    g = _Graph()
    try:
        g.settle(args.timeout, args.settle, topic)
        types = g.topics().get(topic)
        if types is None:
            raise LctFfError(f'unknown topic {topic!r} (not seen within {args.timeout} s; '
                             f'see `lct-ff topic list`)')
        pubs = g.node.get_publishers_info_by_topic(topic)
        subs = g.node.get_subscriptions_info_by_topic(topic)
        print(format_info(types[0] if len(types) == 1 else str(types), pubs, subs,
                          args.verbose))
    finally:
        g.close()
    return 0


# --------------------------------------------------------------------------------------------
# echo
# --------------------------------------------------------------------------------------------
def echo_formatter(args):
    """``msg -> text`` for ``echo`` from its options (field, csv, truncation, no_arr/no_str)."""
    trunc = None if args.full_length else args.truncate_length
    kw = {'truncate_length': trunc, 'no_arr': args.no_arr, 'no_str': args.no_str}

    def fmt(msg) -> str:
        value, ftype = (get_field(msg, args.field) if args.field else (msg, None))
        if args.csv:
            return value_to_csv(value, field_type=ftype, **kw) + '\n'
        return value_to_yaml(value, field_type=ftype, flow_style=args.flow_style, **kw) + \
            '---\n'
    return fmt


def cmd_echo(args) -> int:
    fmt = echo_formatter(args)
    want = 1 if args.once else args.count
    g = _Graph()
    count = [0]

    def on_msg(msg):
        if want and count[0] >= want:
            return
        text = fmt(msg)
        count[0] += 1
        sys.stdout.write(text)
        sys.stdout.flush()

    try:
        g.subscribe(args.topic, on_msg, args.timeout)
        if args.field:      # a wrong field is reported before the first message arrives
            # lazy: lct_ff.nodes.recorder loads rclpy, yaml at import; only cmd_echo() needs it
            from lct_ff.nodes.recorder import import_message_type
            get_field(import_message_type(g.type_of(full_name(args.topic)))(), args.field)
        deadline = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while g.context.ok() and (want == 0 or count[0] < want) \
                and time.monotonic() < deadline:
            g.executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    if want and count[0] < want:
        print(f'received {count[0]} of {want} messages', file=sys.stderr)
        return 1
    return 0


# --------------------------------------------------------------------------------------------
# hz, bw
# --------------------------------------------------------------------------------------------
def rate_stats(times_s) -> dict:
    """Mean rate and interval statistics (s) of receive times, as ``ros2 topic hz`` prints."""
    # lazy: numpy is slow to import; only rate_stats() needs it
    import numpy as np
    t = np.asarray(times_s, dtype=float)
    if t.size < 2:
        raise LctFfError('need at least two messages for a rate')
    dt = np.diff(t)
    mean = float(dt.mean())
    return {'rate_hz': 1.0 / mean if mean > 0 else math.inf, 'min_s': float(dt.min()),
            'max_s': float(dt.max()), 'std_s': float(dt.std()), 'window': int(t.size)}


def bandwidth_stats(times_s, sizes, now_s: float) -> dict:
    """``ros2 topic bw``'s figures: bytes/s over the window (first receive to now), mean, min
    and max message size (bytes)."""
    if len(times_s) < 2 or now_s <= times_s[0]:
        raise LctFfError('need at least two messages for a bandwidth')
    total = float(sum(sizes))
    return {'bytes_per_s': total / (now_s - times_s[0]), 'n': len(sizes),
            'mean': total / len(sizes), 'min': min(sizes), 'max': max(sizes)}


def format_bandwidth(s: dict) -> str:
    """One report in ros2cli's layout and units (B, KB, MB with 1000 as the step)."""
    bps = s['bytes_per_s']
    div, unit = (1, 'B') if bps < 1000 else (1e3, 'KB') if bps < 1e6 else (1e6, 'MB')

    def f(x):
        return f'{x:.0f} B' if div == 1 else f'{x / div:.2f} {unit}'
    return (f'{f(bps)}/s from {s["n"]} messages\n\tMessage size mean: {f(s["mean"])} '
            f'min: {f(s["min"])} max: {f(s["max"])}')


def _report_loop(g, args, report) -> int:
    reports = 0
    start = time.monotonic()
    next_report = start + 1.0
    while g.context.ok():
        g.executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if now >= next_report:
            next_report += 1.0
            if report(now):
                reports += 1
            if args.reports and reports >= args.reports:
                break
        if args.duration > 0 and now - start >= args.duration:
            break
    return reports


def cmd_hz(args) -> int:
    g = _Graph()
    times: deque[float] = deque(maxlen=args.window)
    total = [0]

    def on_raw(_data):
        times.append(time.monotonic())
        total[0] += 1

    def report(_now) -> bool:
        if len(times) < 2:
            print('no new messages', flush=True)
            return False
        s = rate_stats(list(times))
        print(f'average rate: {s["rate_hz"]:.3f}\n\tmin: {s["min_s"]:.6f}s max: '
              f'{s["max_s"]:.6f}s std dev: {s["std_s"]:.6f}s window: {s["window"]}',
              flush=True)
        return True

    try:
        g.subscribe(args.topic, on_raw, args.timeout, raw=True)
        _report_loop(g, args, report)
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    return 0 if total[0] >= 2 else 1


def cmd_bw(args) -> int:
    g = _Graph()
    times: deque[float] = deque(maxlen=args.window)
    sizes: deque[int] = deque(maxlen=args.window)
    total = [0]

    def on_raw(data):
        times.append(time.monotonic())
        sizes.append(len(data))
        total[0] += 1

    def report(now) -> bool:
        if len(times) < 2:
            return False
        print(format_bandwidth(bandwidth_stats(list(times), list(sizes), now)), flush=True)
        return True

    try:
        g.subscribe(args.topic, on_raw, args.timeout, raw=True)
        print(f'Subscribed to [{full_name(args.topic)}]', flush=True)
        _report_loop(g, args, report)
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    return 0 if total[0] >= 2 else 1


# --------------------------------------------------------------------------------------------
# pub
# --------------------------------------------------------------------------------------------
def build_message(type_name: str, values: str, now_ns: int):
    """A ``type_name`` message filled from the YAML mapping ``values`` (see
    :func:`lct_ff.ros.msgtext.set_fields`)."""
    # lazy: yaml is slow to import; only build_message() needs it
    import yaml

    # lazy: lct_ff.nodes.recorder loads rclpy, yaml at import; only build_message() needs it
    from lct_ff.nodes.recorder import import_message_type
    try:
        cls = import_message_type(type_name)
    except LctFfError as exc:
        raise LctFfError(f'message type {type_name!r}: {exc}') from None
    try:
        data = yaml.safe_load(values) if values.strip() else {}
    except yaml.YAMLError as exc:
        raise LctFfError(f'VALUES {values!r} is not YAML: {exc}') from None
    return set_fields(cls(), data, now_ns)


def pub_qos(g, topic: str, depth: int):
    """Reliable; transient local when a subscriber asks for it (fsm_commander's latched
    ``/lct/target_attitude``), so the message reaches late joiners as theirs expects."""
    # lazy: rclpy is slow to import; only pub_qos() needs it
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    latched = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  for i in g.node.get_subscriptions_info_by_topic(topic))
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def cmd_pub(args) -> int:
    # lazy: rclpy is slow to import; only cmd_pub() needs it
    from rclpy.duration import Duration
    topic = full_name(args.topic)
    times = 1 if args.once else args.times
    if args.rate <= 0:
        raise LctFfError(f'--rate must be > 0 Hz, got {args.rate}')
    g = _Graph()
    try:
        msg = build_message(args.message_type, args.values, g.node.get_clock().now().nanoseconds)
        g.settle(min(args.timeout, 2.0), 0.3, topic)
        pub = g.node.create_publisher(type(msg), topic, pub_qos(g, topic, 10))
        wait_n = args.wait_matching_subscriptions
        if wait_n is None:
            wait_n = 1 if times else 0
        if wait_n and not g.wait_for(lambda: pub.get_subscription_count() >= wait_n,
                                     args.timeout):
            raise LctFfError(f'{pub.get_subscription_count()} of {wait_n} subscriber(s) '
                             f'matched on {topic!r} within {args.timeout} s')
        print(f'publisher: beginning loop\npublishing #1: {msg}', flush=True)
        sent, period = 0, 1.0 / args.rate
        restamp = 'now' in args.values or 'auto' in args.values
        next_t = time.monotonic()
        while g.context.ok():
            if restamp and sent:
                msg = build_message(args.message_type, args.values,
                                    g.node.get_clock().now().nanoseconds)
            pub.publish(msg)
            sent += 1
            if sent > 1:
                print(f'publishing #{sent}: {msg}', flush=True)
            if times and sent >= times:
                break
            next_t += period
            g.spin(max(0.0, next_t - time.monotonic()))
        # a reliable sample still in flight must arrive before this process ends
        pub.wait_for_all_acked(Duration(seconds=args.timeout))
        g.spin(args.keep_alive)
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    return 0


# --------------------------------------------------------------------------------------------
# parsers
# --------------------------------------------------------------------------------------------
def _nonneg_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        v = -1
    if v < 0:
        raise argparse.ArgumentTypeError(f'expected a non-negative integer, got {s!r}')
    return v


def _waits(p, publisher: bool = True) -> None:
    p.add_argument('--timeout', type=float, default=5.0,
                   help='wait up to S s for a publisher (lct-ff only: ros2cli waits forever)'
                   if publisher else 'wait up to S s for discovery (lct-ff only)')


def _settle(p) -> None:
    p.add_argument('--settle', type=float, default=1.0,
                   help='discovery has settled when the graph (topics, types, endpoint '
                   'counts) is unchanged for S s (lct-ff only: ros2cli asks its daemon)')


def register(subparsers) -> None:
    p = subparsers.add_parser('topic', help='list, inspect, echo, measure and publish topics',
                              description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='topic_command', required=True, metavar='ACTION')

    ls = sub.add_parser('list', help='topics of the running graph',
                        description='Topic names once discovery has settled. The -v layout '
                        'is one line per topic with its counts (ros2cli: two sections, '
                        'published and subscribed).')
    ls.add_argument('-t', '--show-types', action='store_true', help='with their types')
    ls.add_argument('-v', '--verbose', action='store_true', help='types and endpoint counts')
    ls.add_argument('-c', '--count-topics', action='store_true', help='only their number')
    _waits(ls, publisher=False)
    _settle(ls)
    ls.set_defaults(func=cmd_list)

    inf = sub.add_parser('info', help='type, publishers and subscribers of a topic',
                         description="A topic's type and endpoint counts; -v lists each "
                         "endpoint (node, GID, QoS) in ros2cli's layout.")
    inf.add_argument('topic', help="topic name (e.g. '/lct/attitude')")
    inf.add_argument('-v', '--verbose', action='store_true',
                     help='every endpoint with its node, GID and QoS')
    _waits(inf, publisher=False)
    _settle(inf)
    inf.set_defaults(func=cmd_info)

    e = sub.add_parser('echo', help='print messages as YAML (or CSV)',
                       description="Each message in ros2cli's YAML layout, '---' after each. "
                       'Differences from ros2cli: byte fields print as integers (ros2cli: '
                       'the raw character); the QoS adapts to the publishers (no --qos-* '
                       'options); -n, --duration and --timeout are lct-ff only.')
    e.add_argument('topic', help="topic name (e.g. '/lct/attitude')")
    e.add_argument('--once', action='store_true', help='print the first message and exit')
    e.add_argument('--field', help="print only this field, a path like 'quaternion.w'")
    e.add_argument('--csv', action='store_true',
                   help='every leaf value comma-separated, one line per message')
    e.add_argument('--no-arr', action='store_true', help='abbreviate arrays to type and length')
    e.add_argument('--no-str', action='store_true', help='abbreviate strings to their length')
    e.add_argument('-f', '--full-length', action='store_true',
                   help='do not truncate arrays and strings')
    e.add_argument('-l', '--truncate-length', type=_nonneg_int,
                   default=DEFAULT_TRUNCATE_LENGTH,
                   help='truncate arrays and strings after N elements')
    e.add_argument('--flow-style', action='store_true', help='YAML flow style')
    e.add_argument('-n', '--count', type=int, default=0,
                   help='exit after N messages (0: run until Ctrl-C)')
    e.add_argument('--duration', type=float, default=0.0, help='exit after S s (0: no limit)')
    _waits(e)
    e.set_defaults(func=cmd_echo)

    h = sub.add_parser('hz', help='receive rate of a topic',
                       description="The receive rate once a second, in ros2cli's layout.")
    h.add_argument('topic')
    h.add_argument('-w', '--window', type=int, default=10000, help='messages in the statistics')
    h.add_argument('--duration', type=float, default=0.0,
                   help='exit after S s (0: no limit; lct-ff only)')
    h.add_argument('-n', '--reports', type=int, default=0,
                   help='exit after N reports (0: no limit; lct-ff only)')
    _waits(h)
    h.set_defaults(func=cmd_hz)

    b = sub.add_parser('bw', help='received bandwidth of a topic',
                       description="Bytes per second received (serialized size) once a "
                       "second over the last WINDOW messages, in ros2cli's layout.")
    b.add_argument('topic')
    b.add_argument('-w', '--window', type=int, default=100, help='messages in the statistics')
    b.add_argument('--duration', type=float, default=0.0,
                   help='exit after S s (0: no limit; lct-ff only)')
    b.add_argument('-n', '--reports', type=int, default=0,
                   help='exit after N reports (0: no limit; lct-ff only)')
    _waits(b)
    b.set_defaults(func=cmd_bw)

    pb = sub.add_parser(
        'pub', help='publish a message built from YAML values',
        description="Publish TYPE on TOPIC from YAML VALUES, as ros2cli does; 'stamp: now' "
        "and 'header: auto' take the current time. Example, a new target attitude onto the "
        "bench: lct-ff topic pub --once /lct/target_attitude "
        "geometry_msgs/msg/QuaternionStamped \"{header: {stamp: now, frame_id: hexapod}, "
        "quaternion: {z: 0.0087265, w: 0.9999619}}\" (fsm_commander takes a target only in "
        "its target_frame_id, hexapod by default). QoS: reliable, depth 10, transient local "
        "when a subscriber asks for it (ros2cli: --qos-* options instead). After the last "
        "message the publisher waits until every reliable subscriber has acknowledged it.")
    pb.add_argument('topic', help="topic name (e.g. '/lct/target_attitude')")
    pb.add_argument('message_type', help="e.g. 'geometry_msgs/msg/QuaternionStamped'")
    pb.add_argument('values', nargs='?', default='{}', help='YAML mapping of field values')
    pb.add_argument('-r', '--rate', type=float, default=1.0, help='publishing rate (Hz)')
    pb.add_argument('-1', '--once', action='store_true', help='publish one message and exit')
    pb.add_argument('-t', '--times', type=_nonneg_int, default=0,
                    help='publish N messages and exit (0: until Ctrl-C)')
    pb.add_argument('-w', '--wait-matching-subscriptions', type=_nonneg_int, default=None,
                    help='wait for N matched subscribers before publishing (default 1 with '
                    '--once or --times, else 0)')
    pb.add_argument('--keep-alive', type=float, default=0.1,
                    help='stay up S s after the last message')
    _waits(pb, publisher=False)
    pb.set_defaults(func=cmd_pub)
