"""``/adcs/attitude`` takes the serialized (CDR) fast path in both nodes that read it.

The calibrator's and the propagator's ADCS subscriptions (the live one and the propagator's
start-up history one) are ``raw=True``: a flood of bad ADCS messages is rejected from the
bytes, without rclpy building message objects ("floods cost nothing but the flood").
Bytes and message objects take the same decision on every case (good, NaN, zero norm,
non-unit, truncated, wrong frame, backwards stamp), counted under the same key; a message
from a typed publisher (what ``ros2 topic pub`` and bags send) reaches the node as bytes and
is used, covered by the live tests (test_nodes_messages.py, test_nodes_faults.py).
"""
import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from ros_helpers import RosTestContext

from lct_ff.ros import convert
from lct_ff.ros.topics import Topics

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000          # 1000 s


@pytest.fixture(scope='module')
def ros():
    ctx = RosTestContext('adcs_serialized_probe')
    yield ctx
    ctx.close()


def _nodes(ros):
    from lct_ff.nodes.attitude_propagator import AttitudePropagatorNode
    from lct_ff.nodes.gyro_calibrator import GyroCalibratorNode
    return [GyroCalibratorNode(context=ros.context), AttitudePropagatorNode(context=ros.context)]


def _adcs_subs(node):
    return [s for s in node.subscriptions if s.topic_name == '/' + Topics.ADCS.lstrip('/')]


def test_every_adcs_subscription_is_serialized(ros):
    nodes = _nodes(ros)
    try:
        cal, prop = nodes
        # the calibrator's live one; the propagator's live and start-up history ones
        assert [s.raw for s in _adcs_subs(cal)] == [True]
        assert [s.raw for s in _adcs_subs(prop)] == [True, True]
    finally:
        for n in nodes:
            n.destroy_node()


def _msg(t_ns, q, frame='hexapod'):
    m = convert.quaternion_stamped(t_ns, [0.0, 0.0, 0.0, 1.0], frame)
    m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w = q
    return m


IDENTITY = (0.0, 0.0, 0.0, 1.0)
#: (case, message or None for a truncated buffer, the reject key or None for accepted)
CASES = [
    ('good', _msg(T0, IDENTITY), None),
    ('NaN', _msg(T0 + 1_000_000, (math.nan, 0.0, 0.0, 1.0)), 'adcs_malformed'),
    ('zero norm', _msg(T0 + 2_000_000, (0.0, 0.0, 0.0, 0.0)), 'adcs_malformed'),
    ('non-unit', _msg(T0 + 3_000_000, (0.0, 0.0, 0.0, 2.0)), 'adcs_malformed'),
    ('truncated', None, 'adcs_malformed'),
    ('wrong frame', _msg(T0 + 4_000_000, IDENTITY, 'map'), 'adcs_frame'),
    ('backwards', _msg(T0 - 1_000_000, IDENTITY), 'adcs_backwards'),
    ('good later', _msg(T0 + 1_000_000_000, (0.0, 0.0, math.sin(0.005), math.cos(0.005))),
     None),
]


@pytest.mark.parametrize('form', ['bytes', 'message'])
def test_bytes_and_messages_take_the_same_decisions(ros, form):
    """Each case counted under its key (or accepted) by both nodes, whichever form it comes
    in; the accepted ones reach the estimators with their stamps and quaternions."""
    nodes = _nodes(ros)
    try:
        cal, prop = nodes
        for case, msg, key in CASES:
            data = (serialize_message(_msg(T0 + 5_000_000, IDENTITY))[:20] if msg is None
                    else serialize_message(msg))
            arg = data if form == 'bytes' or msg is None else msg
            before = [dict(n.diag.rejected) for n in nodes]
            cal.on_adcs(arg)
            prop.on_adcs_live(arg)
            for n, b in zip(nodes, before):
                grown = {k: v - b.get(k, 0) for k, v in n.diag.rejected.items()
                         if v != b.get(k, 0)}
                assert grown == ({} if key is None else {key: 1}), (n.NODE_NAME, case)
        # the two good updates were taken: the calibrator's gate holds the later one, the
        # propagator waits for the gyro to reach them (pending, in stamp order)
        assert cal.adcs_gate.last_ns == T0 + 1_000_000_000
        assert [t for t, _ in prop.pending] == [T0, T0 + 1_000_000_000]
        np.testing.assert_allclose(prop.pending[1][1],
                                   [0.0, 0.0, math.sin(0.005), math.cos(0.005)], atol=1e-15)
        # the propagator's start-up copies hold the bytes with their stamps, the malformed
        # ones (no readable stamp) left out
        if form == 'bytes':
            kept = [t for t, _ in prop.boot.live_adcs]
            assert T0 in kept and T0 + 1_000_000_000 in kept and len(kept) == len(CASES) - 1
    finally:
        for n in nodes:
            n.destroy_node()
