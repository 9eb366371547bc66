"""Relative topic names: ``-r __ns:=/NS`` moves a node together with its topics.

A real ``attitude_propagator`` process started in ``/bench`` is driven through
``/bench/adcs/attitude`` and ``/bench/gyro/rate`` and answers on ``/bench/lct/attitude``;
the same messages on the root names reach it not at all, and its health still goes to the
absolute ``/diagnostics`` (the ROS convention: one health topic per graph).
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import pytest
from ros_helpers import NodeProcess, RosTestContext

from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.qos import ADCS_QOS
from lct_ff.ros.topics import Topics, normalize_namespace, resolved

pytestmark = pytest.mark.ros

T0 = 1_000_000_000_000          # 1000 s: synthetic stamps, far from the wall clock
DT = 5_000_000                  # 200 Hz


@pytest.mark.parametrize('given, ns', [('', '/'), ('/', '/'), ('bench', '/bench'),
                                       ('/bench/', '/bench'), ('/a/b_2', '/a/b_2')])
def test_normalize_namespace(given, ns):
    assert normalize_namespace(given) == ns


@pytest.mark.parametrize('bad', ['/2a', '/a-b', '/a b', '/a//b', '/sig__x'])
def test_bad_namespace_is_named(bad):
    with pytest.raises(LctFfError, match='not a valid ROS namespace'):
        normalize_namespace(bad)


def test_topics_are_relative_except_diagnostics():
    names = {k: v for k, v in vars(Topics).items() if k.isupper()}
    assert names.pop('DIAGNOSTICS') == '/diagnostics'
    assert names and all(not v.startswith('/') for v in names.values()), names
    assert resolved(Topics.GYRO_RATE, '/bench') == '/bench/gyro/rate'
    assert resolved(Topics.GYRO_RATE) == '/gyro/rate'
    assert resolved(Topics.DIAGNOSTICS, '/bench') == '/diagnostics'


@pytest.mark.timeout(120)
def test_ns_remap_moves_the_node_and_its_topics(tmp_path):
    ros = RosTestContext('ns_probe')
    node = NodeProcess('attitude_propagator', log_dir=tmp_path, ros_args=['-r', '__ns:=/bench'])
    try:
        out = ros.received.setdefault('/bench/lct/attitude', [])
        sub = ros.subscribe(QuaternionStamped, '/bench/lct/attitude')
        ros.subscribe(QuaternionStamped, '/lct/attitude')
        ros.subscribe(DiagnosticArray, '/diagnostics', qos=50)
        adcs = ros.publisher(QuaternionStamped, '/bench/adcs/attitude', ADCS_QOS)
        gyro = ros.publisher(Vector3Stamped, '/bench/gyro/rate')
        root_gyro = ros.publisher(Vector3Stamped, '/gyro/rate')
        ros.wait_matched(adcs, 1, 60.0)
        ros.wait_matched(gyro, 1, 60.0)
        ros.wait(lambda: sub.get_publisher_count() == 1, 30.0,
                 'the node matched on /bench/lct/attitude')
        # nothing of the node is left on the root names
        assert ros.node.count_publishers('/lct/attitude') == 0
        assert root_gyro.get_subscription_count() == 0
        adcs.publish(convert.quaternion_stamped(T0, [0.0, 0.0, 0.0, 1.0], 'hexapod'))

        def gyro_sample(k):
            gyro.publish(convert.vector3_stamped(T0 + k * DT, [0.0, 0.0, 0.01], 'lct_body'))
        # the two topics are separate streams: a gyro sample handled before the ADCS update is
        # (rightly) not propagated, so sentinel samples go first until one comes back. They
        # start at the update's own stamp: an arc whose first samples the node never received
        # is not published (skipped_partial_arc)
        k0 = -1
        while not out:
            k0 += 1
            assert k0 <= 100, 'no attitude for 101 sentinel samples'
            gyro_sample(k0)
            end = time.monotonic() + 0.2
            while not out and time.monotonic() < end:
                ros.spin()
        # the first propagated sample (an earlier sentinel's answer may come late)
        k1 = (convert.stamp_to_ns(out[0].header.stamp) - T0) // DT
        n = 20
        for k in range(k0 + 1, k1 + n):
            gyro_sample(k)
        ros.wait(lambda: len(out) >= n, 20.0, f'{n} attitudes on /bench/lct/attitude')
        assert [convert.stamp_to_ns(m.header.stamp) for m in out] == \
            [T0 + k * DT for k in range(k1, k1 + n)]
        assert ros.received['/lct/attitude'] == []
        # its status on the absolute /diagnostics, named with its namespace
        ros.wait(lambda: ros.diagnostics('bench/attitude_propagator') is not None, 15.0,
                 'its status on the absolute /diagnostics')
        assert ros.diagnostics('attitude_propagator') is None
        keys = ros.diagnostics('bench/attitude_propagator')['values']
        assert 'rate_hz/lct/attitude' in keys and not any('//' in k for k in keys), keys
    finally:
        code = node.stop()
        ros.close()
    assert code == 0, node.output()
