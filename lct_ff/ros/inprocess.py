"""In-process plumbing: one callback at a time per process, and direct delivery when composed.

Callback lock
-------------
A node process runs callbacks on two kinds of thread: the executor's (subscriptions, timers,
services) and, for a source node on wall-clock time, its :class:`~lct_ff.ros.timing.GridTicker`
(or, for a device on its own clock, :class:`~lct_ff.ros.timing.DataTicker`)
thread. :data:`CALLBACK_LOCK` (re-entrant, process-wide) is held around every callback of
both kinds, so node state (an estimator, a backend, counters) is never touched by two threads
at once. Uncontended it costs ~0.1 µs.

Direct delivery (``lct-ff bench --composed``)
---------------------------------------------
rclpy has no intra-process transport: a message between two nodes of one process is
serialised, handed to Fast DDS, queued, taken and converted back to Python, ~0.1 ms of CPU per
hop. :func:`link_local` (called by :func:`lct_ff.ros.runner.run_nodes` when several nodes
share a process) connects every topic that has both a publisher and subscribers in the
process directly, as rclcpp's intra-process communication does:

- the subscribers' DDS subscriptions are destroyed, and each ``publish(msg)`` of that topic
  calls their callbacks in the publishing thread, in subscription order, with the message
  object (or the serialized bytes) itself, converted only where a subscriber wants the
  other form (``raw=True`` or not);
- the message still goes to DDS when (and only when) a subscriber outside the process is
  matched (a recorder, the bench monitor, ``lct-ff topic echo``), so the topic looks the same
  from outside;
- a callback must not keep a reference to a delivered message (the publisher may refill the
  same object for its next sample); lct_ff's nodes convert to arrays at once.

Subscriptions that only look into publishers' histories at start-up (marked
``lct_history_of``: the restarted propagator's, :mod:`lct_ff.nodes.attitude_propagator`) are
destroyed instead (a composed graph starts together) and their owner told so.

A publisher from outside the process on a linked topic is not heard (a composed graph owns its
topics); topics without a local publisher (``/lct/target_attitude``, ``/clock``) stay on DDS.
"""
from __future__ import annotations

from collections import defaultdict
import threading

#: held around every node callback in this process (see the module docstring)
CALLBACK_LOCK = threading.RLock()

#: topics never linked: ROS infrastructure every node has
_INFRASTRUCTURE = ('/rosout', '/parameter_events', '/diagnostics', '/clock')


def link_local(nodes) -> dict[str, int]:
    """Deliver every topic published and subscribed within ``nodes`` directly (see above).

    Call after constructing the nodes and before spinning. Returns ``{topic: number of local
    subscribers}`` of the linked topics.
    """
    pubs, subs = defaultdict(list), defaultdict(list)
    for node in nodes:
        for p in node.publishers:
            pubs[p.topic_name].append(p)
        for s in list(node.subscriptions):
            unlinked = getattr(s, 'lct_history_of', None)
            if unlinked is not None:
                # a look into publishers' histories at start-up (the propagator's restart
                # path): a composed graph starts together, there is no history to take
                node.destroy_subscription(s)
                unlinked()
                continue
            subs[s.topic_name].append((node, s))
    linked = {}
    for topic, publishers in pubs.items():
        local = [(n, s) for n, s in subs.get(topic, ()) if topic not in _INFRASTRUCTURE
                 and all(s.msg_type is p.msg_type for p in publishers)
                 and s._callback_type == s.CallbackType.MessageOnly]
        if not local:
            continue
        callbacks = tuple((s.callback, s.raw, s.msg_type) for _, s in local)
        for node, s in local:
            node.destroy_subscription(s)
        for p in publishers:
            p.publish = _direct_publish(p, callbacks)
        linked[topic] = len(callbacks)
    return linked


def _direct_publish(publisher, callbacks):
    # lazy: rclpy is slow to import; only _direct_publish() needs it
    from rclpy.serialization import deserialize_message, serialize_message
    dds_publish = publisher.publish           # the bound rclpy method
    count = publisher.get_subscription_count

    def publish(msg) -> None:
        serialized = isinstance(msg, bytes)   # lct_ff's stream writers publish CDR bytes
        for cb, raw, msg_type in callbacks:
            if raw == serialized:
                cb(msg)
            elif raw:                         # a raw=True subscriber of a message object
                cb(serialize_message(msg))
            else:                             # a typed subscriber of serialized bytes
                cb(deserialize_message(msg, msg_type))
        if count():                           # matched subscribers outside this process
            dds_publish(msg)
    publish.__doc__ = f'Direct in-process delivery of {publisher.topic_name} (and DDS if ' \
                      'an outside subscriber is matched).'
    return publish
