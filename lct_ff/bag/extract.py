"""Bag topics as numpy arrays (no ROS needed: decoded from the stored ``ros2msg`` schemas).

Runs on ``mcap_ros2``'s decoded objects, not on rclpy messages, so analysis works on any
machine with numpy; :mod:`lct_ff.ros.convert` remains the one place that converts *rclpy*
messages. The field mapping is the same: quaternions ``[x, y, z, w]``, vectors ``[x, y, z]``,
times as integer nanoseconds.
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from lct_ff.bag.reader import bag_info, iter_decoded
from lct_ff.env import progress_bar

#: value extractors by message type
_VALUES = {
    'geometry_msgs/msg/QuaternionStamped':
        lambda m: (m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w),
    'geometry_msgs/msg/Vector3Stamped': lambda m: (m.vector.x, m.vector.y, m.vector.z),
    'sensor_msgs/msg/Temperature': lambda m: (m.temperature,),
}


@dataclass
class Stream:
    """One topic: header stamps and log (receive) times in ns, values ``(N, k)``.

    ``stamp_ns`` equals ``log_ns`` for messages without a header. ``publisher`` names, per
    message, the publisher it came from where a topic has several and the message says which
    (the node names of a ``/diagnostics`` array, the logger of a ``/rosout`` entry); ``None``
    for a single-publisher stream. ``header`` tells whether the messages carry a header
    (``None``: judged from the type).
    """

    topic: str
    type: str
    stamp_ns: np.ndarray
    log_ns: np.ndarray
    values: np.ndarray
    publisher: np.ndarray | None = None
    header: bool | None = None

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    @property
    def has_header(self) -> bool:
        if self.header is not None:
            return self.header
        return self.type in _VALUES or self.type == 'diagnostic_msgs/msg/DiagnosticArray'


def publisher_key(type_name: str, msg) -> str | None:
    """Which publisher a message of a shared topic came from, by its content (bags do not
    store the writer): the status names of a DiagnosticArray (one array per node), the
    logger name of a ``rcl_interfaces/msg/Log``; ``None`` for any other type."""
    if type_name == 'diagnostic_msgs/msg/DiagnosticArray':
        return ','.join(sorted(st.name for st in msg.status)) or '?'
    if type_name == 'rcl_interfaces/msg/Log':
        return str(msg.name)
    return None


def load_streams(path, topics: Iterable[str] | None = None, progress: bool = False
                 ) -> dict[str, Stream]:
    """Every (selected) topic of a bag as a :class:`Stream`, in log-time order."""
    info = bag_info(path)
    wanted = list(info.topics) if topics is None else [t for t in topics if t in info.topics]
    rows: dict[str, tuple[list, list, list]] = {t: ([], [], []) for t in wanted}
    types = {t: info.topics[t].type for t in wanted}
    total = sum(info.topics[t].message_count for t in wanted)
    it = iter_decoded(path, wanted)
    if progress:
        it = progress_bar(it, total=total, desc='reading bag', unit='msg', leave=False)
    pubs: dict[str, list] = {t: [] for t in wanted}
    headers: dict[str, bool] = {}
    for raw, obj in it:
        stamps, logs, vals = rows[raw.topic]
        header = getattr(obj, 'header', None)
        headers[raw.topic] = header is not None
        if header is not None:
            stamps.append(int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec))
        else:
            stamps.append(raw.log_time_ns)
        logs.append(raw.log_time_ns)
        pubs[raw.topic].append(publisher_key(types[raw.topic], obj))
        fn = _VALUES.get(types[raw.topic])
        if fn is not None:
            vals.append(fn(obj))
    out = {}
    for t, (stamps, logs, vals) in rows.items():
        k = {4: 4, 3: 3, 1: 1}.get(len(vals[0]) if vals else 0, 0)
        keys = pubs[t]
        out[t] = Stream(t, types[t], np.asarray(stamps, np.int64), np.asarray(logs, np.int64),
                        np.asarray(vals, float).reshape(len(stamps), k) if k else
                        np.empty((len(stamps), 0)),
                        np.asarray(keys, dtype=object) if any(x is not None for x in keys)
                        else None, headers.get(t))
    return out
