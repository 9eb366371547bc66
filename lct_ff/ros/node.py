"""The base class of the lct_ff nodes (:class:`LctNode`: every callback guarded, the
opt-in start-up trace) and the helpers its subclasses share for their parameters."""
from __future__ import annotations

import inspect
import os

from rclpy.node import Node

from lct_ff.errors import LctFfError
from lct_ff.ros.diagnostics import CallbackErrors
from lct_ff.ros.guard import SUBSCRIPTION_NARGS, TIMER_NARGS, _callable_name, guarded
from lct_ff.ros.runner import process_age_s

#: ``LCT_FF_STARTUP_TRACE=1``: every node logs its start-up events (docs/faults.md, "Restarts")
STARTUP_TRACE_ENV = 'LCT_FF_STARTUP_TRACE'
_STARTUP_TRACE = os.environ.get(STARTUP_TRACE_ENV, '0') == '1'


def _trace_once(node, event: str):
    """A function that logs ``start-up trace: <event> <age> s`` (the process's age,
    :func:`lct_ff.ros.runner.process_age_s`) the first time it is called, then nothing."""
    done = []

    def mark(*_args) -> None:
        if not done:
            done.append(True)
            node.get_logger().info(f'start-up trace: {event} {process_age_s():.3f} s')
    return mark


def _traced_subscription(node, topic: str, callback, kwargs: dict):
    """The start-up trace of a subscription: its first match (rmw's matched event) and its
    first message, each logged once (opt-in: the wrapper costs a call per message)."""
    # lazy: rclpy is slow to import; only _traced_subscription() needs it
    from rclpy.event_handler import SubscriptionEventCallbacks
    kwargs = dict(kwargs)
    kwargs.setdefault('event_callbacks', SubscriptionEventCallbacks(
        matched=_trace_once(node, f'subscription {topic} matched')))
    first = _trace_once(node, f'first message on {topic}')
    nargs = len(inspect.signature(callback).parameters)

    if nargs == 2:
        def traced(msg, info):
            first()
            return callback(msg, info)
    else:
        def traced(msg):
            first()
            return callback(msg)
    return traced, kwargs


class LctNode(Node):
    """Base of the lct_ff nodes: a name constant, a :meth:`close` hook for resources, and the
    callback guard: every subscription and timer callback runs inside :func:`guarded`.

    Guard names (``callback_errors/<name>`` on ``/diagnostics``): the topic as given for a
    subscription (``gyro/rate_raw``: relative, as the node gives it), ``timer/<qualname>`` for a
    timer (``timer/GyroDriverNode.on_tick``).
    """

    NODE_NAME = 'lct_node'

    def __init__(self, **kwargs):
        # before Node.__init__: it may already subscribe (/clock under use_sim_time)
        self.callback_errors = CallbackErrors()
        super().__init__(self.NODE_NAME, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        callback = guarded(self, topic, callback, SUBSCRIPTION_NARGS)
        if _STARTUP_TRACE:
            callback, kwargs = _traced_subscription(self, topic, callback, kwargs)
        return super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        if not _STARTUP_TRACE:
            return super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        # lazy: rclpy is slow to import; only create_publisher() needs it
        from rclpy.event_handler import PublisherEventCallbacks
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(
            matched=_trace_once(self, f'publisher {topic} matched')))
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        first, publish = _trace_once(self, f'first publish on {topic}'), pub.publish

        def traced_publish(msg):
            first()
            publish(msg)
        pub.publish = traced_publish
        return pub

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        name = f'timer/{_callable_name(callback)}'
        return super().create_timer(timer_period_sec, guarded(self, name, callback, TIMER_NARGS),
                                    *args, **kwargs)

    def now_ns(self) -> int:
        """The node clock (ROS time: ``/clock`` under ``use_sim_time``) in nanoseconds."""
        return self.get_clock().now().nanoseconds

    def close(self) -> None:
        """Release resources (backends, serial ports); called once before destruction."""


def plugin_specs(factories) -> list:
    """The parameters the registered ``factories`` declare when used (their
    ``param_specs()``), for the params-file check (:func:`lct_ff.ros.runner.
    declared_params`)."""
    return [spec for f in factories if f is not None
            for spec in getattr(f, 'param_specs', list)()]


def frame_param_check(name: str, value: str) -> None:
    if not value or any(c.isspace() for c in value):
        raise LctFfError(f'parameter {name!r} must be a non-empty frame id without spaces, '
                         f'got {value!r}')
