"""The bench's observer: an rclpy node in the bench process subscribed to every topic.

It keeps every message it receives with its receipt time (host clock, ns) and the latest
``/diagnostics`` status of each node of its namespace (``lct-ff bench --namespace``);
:mod:`lct_ff.bench.stats` analyses them after the run.
"""
from __future__ import annotations

import time

from lct_ff.errors import LctFfError

__all__ = ['Monitor']


class Monitor:
    """The bench's observer node: one subscription per topic, raw messages kept for analysis."""

    def __init__(self, context, topics=None, namespace: str = '/', exclude=()):
        # lazy: rclpy is slow to import; only __init__() needs it
        from diagnostic_msgs.msg import DiagnosticArray

        # lazy: rclpy is slow to import; only __init__() needs it
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

        # lazy: rclpy is slow to import; only __init__() needs it
        import rclpy

        # lazy: lct_ff.ros.qos loads rclpy at import; only __init__() needs it
        from lct_ff.ros.qos import ADCS_QOS, STREAM_QOS

        # in the bench's namespace: the topics below (keyed by their root names, '/gyro/rate')
        # are subscribed relative, so they resolve to /NS/gyro/rate
        self.namespace = namespace
        self._prefix = namespace.strip('/') + '/' if namespace.strip('/') else ''
        self.node = rclpy.create_node('lct_ff_bench_monitor', context=context,
                                      namespace=namespace)
        types = {'/truth/attitude': QuaternionStamped, '/adcs/attitude': QuaternionStamped,
                 '/lct/attitude': QuaternionStamped, '/gyro/rate_raw': Vector3Stamped,
                 '/gyro/rate': Vector3Stamped, '/fsm/command': Vector3Stamped,
                 '/fsm/dac': Vector3Stamped, '/gyro/bias': Vector3Stamped,
                 '/optical/spot_offset': Vector3Stamped, '/optical/qpd': Vector3Stamped,
                 '/pat/offset': Vector3Stamped}
        if topics is not None:
            unknown = set(topics) - set(types)
            if unknown:
                raise LctFfError(f'the monitor cannot watch {sorted(unknown)}')
            types = {t: m for t, m in types.items() if t in topics}
        types = {t: m for t, m in types.items() if t not in exclude}
        self.msgs: dict[str, list] = {t: [] for t in types}
        self.recv_ns: dict[str, list] = {t: [] for t in types}
        self.subs = {}
        for topic, mtype in types.items():
            qos = ADCS_QOS if topic in ('/adcs/attitude', '/gyro/bias') else STREAM_QOS
            self.subs[topic] = self.node.create_subscription(
                mtype, topic.lstrip('/'), self._make_cb(topic), qos)
        self.diagnostics: dict[str, object] = {}
        self.diagnostics_at: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _make_cb(self, topic):
        box, recv = self.msgs[topic], self.recv_ns[topic]
        now = time.time_ns

        def cb(msg):
            recv.append(now())
            box.append(msg)
        return cb

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            # /diagnostics is shared by every graph of the domain: only this namespace's
            # statuses ('NS/gyro_driver'), kept under the node name
            name = st.name
            if self._prefix:
                if not name.startswith(self._prefix):
                    continue
                name = name[len(self._prefix):]
            elif '/' in name:
                continue
            self.diagnostics[name] = st
            self.diagnostics_at[name] = time.time_ns()

    def matched(self) -> dict[str, int]:
        return {t: s.get_publisher_count() for t, s in self.subs.items()}
