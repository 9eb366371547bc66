"""``lct-ff topic``: inspect a running graph without ros2cli (which PyPI does not carry).

- ``lct-ff topic list [-t] [-v]``: topic names (``-t`` with types, ``-v`` with publisher and
  subscriber counts).
- ``lct-ff topic echo TOPIC [-n N] [--timeout S]``: each message as YAML, ``---`` between.
- ``lct-ff topic hz TOPIC [--window N] [--duration S] [-n N]``: receive rate once a second
  (mean, min, max, std of the intervals over the last ``window`` messages).

All three wait for the graph with a deadline (``--timeout``); the subscription QoS is adapted
to what the publishers offer, so best-effort and latched topics are received too.
"""
from __future__ import annotations

import math
import sys
import time

from lct_ff.errors import LctFfError


def message_to_dict(msg):
    """A generated ROS message as plain Python (dicts, lists, numbers, strings)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        return {f: message_to_dict(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [message_to_dict(m) for m in msg]
    return msg


def message_to_yaml(msg) -> str:
    import yaml
    return yaml.safe_dump(message_to_dict(msg), sort_keys=False, default_flow_style=False)


class _Graph:
    """A short-lived rclpy node for inspection (own context, torn down on exit)."""

    def __init__(self, domain_id: int | None = None):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('lct_ff_topic_cli', context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while self.context.ok() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0)))

    def wait_for(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while self.context.ok() and time.monotonic() < end:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return cond()

    def topics(self) -> dict[str, list[str]]:
        return dict(self.node.get_topic_names_and_types())

    def subscribe(self, topic: str, callback, timeout: float, raw: bool = False):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from lct_ff.bag.qos import adapt_to_offers, qos_dict
        from lct_ff.nodes.recorder import import_message_type
        if not self.wait_for(lambda: self.node.get_publishers_info_by_topic(topic), timeout):
            raise LctFfError(f'no publisher on {topic!r} within {timeout} s (see `lct-ff '
                             f'topic list`)')
        types = self.topics().get(topic, [])
        if len(types) != 1:
            raise LctFfError(f'topic {topic!r} has types {types}; expected exactly one')
        offers = [qos_dict(i.qos_profile) for i in self.node.get_publishers_info_by_topic(topic)]
        a = adapt_to_offers(offers)
        qos = QoSProfile(depth=100, reliability=(
            ReliabilityPolicy.RELIABLE if a['reliability'] == 'reliable'
            else ReliabilityPolicy.BEST_EFFORT), durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if a['durability'] == 'transient_local'
            else DurabilityPolicy.VOLATILE))
        cls = import_message_type(types[0])
        self.node.create_subscription(cls, topic, callback, qos, raw=raw)
        return types[0]

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def cmd_list(args) -> int:
    g = _Graph()
    try:
        own = {'/rosout', '/parameter_events'}
        # discovery is asynchronous: wait (bounded) for any foreign topic, then settle
        g.wait_for(lambda: set(g.topics()) - own, args.timeout)
        g.spin(args.settle)
        for name, types in sorted(g.topics().items()):
            line = name
            if args.show_types or args.verbose:
                line += f' [{", ".join(types)}]'
            if args.verbose:
                pubs = len(g.node.get_publishers_info_by_topic(name))
                subs = len(g.node.get_subscriptions_info_by_topic(name))
                line += f' {pubs} publisher(s), {subs} subscriber(s)'
            print(line)
    finally:
        g.close()
    return 0


def cmd_echo(args) -> int:
    g = _Graph()
    count = [0]

    def on_msg(msg):
        count[0] += 1
        sys.stdout.write(message_to_yaml(msg) + '---\n')
        sys.stdout.flush()

    try:
        g.subscribe(args.topic, on_msg, args.timeout)
        deadline = time.monotonic() + args.duration if args.duration > 0 else math.inf
        while g.context.ok() and (args.count == 0 or count[0] < args.count) \
                and time.monotonic() < deadline:
            g.executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    if args.count and count[0] < args.count:
        print(f'received {count[0]} of {args.count} messages', file=sys.stderr)
        return 1
    return 0


def rate_stats(times_s) -> dict:
    """Mean rate and interval statistics (s) of receive times, as ``ros2 topic hz`` prints."""
    import numpy as np
    t = np.asarray(times_s, dtype=float)
    if t.size < 2:
        raise LctFfError('need at least two messages for a rate')
    dt = np.diff(t)
    mean = float(dt.mean())
    return {'rate_hz': 1.0 / mean if mean > 0 else math.inf, 'min_s': float(dt.min()),
            'max_s': float(dt.max()), 'std_s': float(dt.std()), 'window': int(t.size)}


def cmd_hz(args) -> int:
    from collections import deque
    g = _Graph()
    times: deque[float] = deque(maxlen=args.window)
    total = [0]

    def on_raw(_data):
        times.append(time.monotonic())
        total[0] += 1

    reports = 0
    try:
        g.subscribe(args.topic, on_raw, args.timeout, raw=True)
        start = time.monotonic()
        next_report = start + 1.0
        while g.context.ok():
            g.executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if now >= next_report:
                next_report += 1.0
                if len(times) >= 2:
                    s = rate_stats(list(times))
                    print(f'average rate: {s["rate_hz"]:.3f}\n\tmin: {s["min_s"]:.6f}s max: '
                          f'{s["max_s"]:.6f}s std dev: {s["std_s"]:.6f}s window: '
                          f'{s["window"]}', flush=True)
                    reports += 1
                else:
                    print('no new messages', flush=True)
                if args.reports and reports >= args.reports:
                    break
            if args.duration > 0 and now - start >= args.duration:
                break
    except KeyboardInterrupt:
        pass
    finally:
        g.close()
    return 0 if total[0] >= 2 else 1


def register(subparsers) -> None:
    p = subparsers.add_parser('topic', help='list, echo and measure topics of a running graph',
                              description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='topic_command', required=True, metavar='ACTION')
    ls = sub.add_parser('list', help='topics of the running graph')
    ls.add_argument('-t', '--show-types', action='store_true')
    ls.add_argument('-v', '--verbose', action='store_true', help='types and endpoint counts')
    ls.add_argument('--timeout', type=float, default=3.0,
                    help='wait up to S s for discovery of other nodes')
    ls.add_argument('--settle', type=float, default=0.3,
                    help='after the first foreign topic, collect for S s more')
    ls.set_defaults(func=cmd_list)
    e = sub.add_parser('echo', help='print messages as YAML')
    e.add_argument('topic')
    e.add_argument('-n', '--count', type=int, default=0, help='exit after N messages')
    e.add_argument('--duration', type=float, default=0.0, help='exit after S s')
    e.add_argument('--timeout', type=float, default=5.0,
                   help='wait up to S s for a publisher')
    e.set_defaults(func=cmd_echo)
    h = sub.add_parser('hz', help='receive rate of a topic')
    h.add_argument('topic')
    h.add_argument('--window', type=int, default=10000, help='messages in the statistics')
    h.add_argument('--duration', type=float, default=0.0, help='exit after S s')
    h.add_argument('-n', '--reports', type=int, default=0, help='exit after N reports')
    h.add_argument('--timeout', type=float, default=5.0,
                   help='wait up to S s for a publisher')
    h.set_defaults(func=cmd_hz)
