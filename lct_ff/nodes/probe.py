"""A short-lived rclpy node that watches a running graph (``lct-ff topic``, ``regress --live``).

:class:`GraphProbe` runs in its own context and is torn down on :meth:`~GraphProbe.close`;
:meth:`~GraphProbe.subscribe` adapts its QoS to what the publishers offer
(:meth:`~GraphProbe.qos_for`), so best-effort and latched topics are received too.
"""
from __future__ import annotations

import time

from lct_ff.errors import LctFfError

__all__ = ['INFRASTRUCTURE', 'GraphProbe', 'full_name']

#: topics every rclpy process has; they do not mean that the graph has appeared
INFRASTRUCTURE = {'/rosout', '/parameter_events'}


def full_name(topic: str) -> str:
    """``topic`` expanded in the root namespace, validated (a clear error if it is not a name)."""
    # lazy: rclpy is slow to import; only full_name() needs it
    from rclpy.expand_topic_name import expand_topic_name

    # lazy: rclpy is slow to import; only full_name() needs it
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        name = expand_topic_name(topic, 'lct_ff_topic_cli', '/')
        validate_full_topic_name(name)
    except Exception as exc:  # noqa: BLE001 - rclpy raises several types for a bad name
        raise LctFfError(f'{topic!r} is not a valid topic name: {exc}') from None
    return name


class GraphProbe:
    """A short-lived rclpy node for inspection (own context, torn down on exit)."""

    def __init__(self, domain_id: int | None = None):
        # lazy: rclpy is slow to import; only __init__() needs it
        import rclpy

        # lazy: rclpy is slow to import; only __init__() needs it
        from rclpy.context import Context

        # lazy: rclpy is slow to import; only __init__() needs it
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

    def snapshot(self) -> tuple:
        """The graph as seen now: every topic with its types and endpoint counts."""
        n = self.node
        return tuple((name, tuple(types), n.count_publishers(name), n.count_subscribers(name))
                     for name, types in sorted(n.get_topic_names_and_types()))

    def settle(self, timeout: float, settle: float, topic: str | None = None) -> float:
        """Spin until discovery has settled; returns the seconds it took.

        Settled: some other process's topic (or ``topic``) is known and the snapshot (topics,
        types, endpoint counts) has not changed for ``settle`` s; at most ``timeout`` s.
        Fast DDS announces a process's endpoints one after another, so the first topic seen is
        not the whole graph: a running bench needs ~1 s to appear complete to a new
        participant on a loaded host, where a fixed 0.3 s showed 11-12 of its 13 topics.
        """
        start = time.monotonic()
        end = start + timeout
        last, since = None, None

        def seen(snap):
            names = {s[0] for s in snap}
            return topic in names if topic else bool(names - INFRASTRUCTURE)
        while self.context.ok():
            now = time.monotonic()
            snap = self.snapshot()
            if snap != last:
                last, since = snap, now
            if seen(snap) and now - since >= settle or now >= end:
                break
            self.executor.spin_once(timeout_sec=0.05)
        return time.monotonic() - start

    def qos_for(self, topic: str):
        """A subscription QoS every publisher of ``topic`` serves (reliable only if all are,
        transient local only if all are), depth 100."""
        # lazy: rclpy is slow to import; only qos_for() needs it
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        # lazy: lct_ff.bag.qos loads yaml at import; only qos_for() needs it
        from lct_ff.bag.qos import adapt_to_offers, qos_dict
        offers = [qos_dict(i.qos_profile) for i in self.node.get_publishers_info_by_topic(topic)]
        a = adapt_to_offers(offers)
        return QoSProfile(depth=100, reliability=(
            ReliabilityPolicy.RELIABLE if a['reliability'] == 'reliable'
            else ReliabilityPolicy.BEST_EFFORT), durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if a['durability'] == 'transient_local'
            else DurabilityPolicy.VOLATILE))

    def type_of(self, topic: str) -> str:
        types = self.topics().get(topic, [])
        if len(types) != 1:
            raise LctFfError(f'topic {topic!r} has types {types}; expected exactly one')
        return types[0]

    def subscribe(self, topic: str, callback, timeout: float, raw: bool = False):
        # lazy: lct_ff.nodes.recorder loads rclpy, yaml at import; only subscribe() needs it
        from lct_ff.nodes.recorder import import_message_type
        topic = full_name(topic)
        if not self.wait_for(lambda: self.node.get_publishers_info_by_topic(topic), timeout):
            raise LctFfError(f'no publisher on {topic!r} within {timeout} s (see `lct-ff '
                             f'topic list`)')
        type_name = self.type_of(topic)
        cls = import_message_type(type_name)
        self.node.create_subscription(cls, topic, callback, self.qos_for(topic), raw=raw)
        return type_name

    def close(self) -> None:
        # lazy: rclpy is slow to import; only close() needs it
        import rclpy
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
