"""The one module that converts ROS messages to and from numpy arrays.

Nodes never pick message fields apart themselves: they call these functions, so the mapping
between geometry_msgs and the core's arrays (scalar-last quaternions ``[x, y, z, w]``, vectors
``[x, y, z]``, times in seconds or integer nanoseconds) is written once.

Validation is part of conversion: :func:`quaternion_from_msg` and :func:`vector3_from_msg` raise
:class:`lct_ff.errors.LctFfError` on NaN/inf, a zero or non-unit quaternion, so a node rejects a
malformed message before it can reach an estimator.
"""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np

from lct_ff.core.quaternion import as_quaternion, as_vector3
from lct_ff.errors import LctFfError

NS_PER_S = 1_000_000_000

#: tolerance on | ||q|| - 1 | accepted from the wire; float32-rounded senders (MCUs, bags
#: written by C++ tools) stay near 1e-7, a real fault is far beyond 1e-4
WIRE_UNIT_NORM_TOL = 1e-4


# --------------------------------------------------------------------------------------------
# time
# --------------------------------------------------------------------------------------------
def stamp_to_ns(stamp: TimeMsg) -> int:
    """``builtin_interfaces/Time`` as integer nanoseconds (exact; use this to match stamps)."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_to_s(stamp: TimeMsg) -> float:
    """``builtin_interfaces/Time`` as float seconds."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def ns_to_stamp(t_ns: int) -> TimeMsg:
    """Integer nanoseconds (>= 0) as ``builtin_interfaces/Time``."""
    t_ns = int(t_ns)
    if t_ns < 0:
        raise LctFfError(f'a ROS stamp must be >= 0 ns, got {t_ns}')
    return TimeMsg(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def s_to_stamp(t_s: float) -> TimeMsg:
    """Float seconds (>= 0) as ``builtin_interfaces/Time``, rounded to the nanosecond."""
    return ns_to_stamp(round(float(t_s) * NS_PER_S))


# --------------------------------------------------------------------------------------------
# quaternions
# --------------------------------------------------------------------------------------------
def quaternion_to_array(q_msg) -> np.ndarray:
    """``geometry_msgs/Quaternion`` as ``[x, y, z, w]`` without any check."""
    return np.array([q_msg.x, q_msg.y, q_msg.z, q_msg.w], dtype=float)


def quaternion_from_msg(msg: QuaternionStamped,
                        name: str = 'quaternion') -> tuple[int, np.ndarray]:
    """``(stamp_ns, q)`` of a ``QuaternionStamped``; the quaternion checked and normalised.

    Raises
    ------
    LctFfError
        A NaN/inf component, zero norm, or a norm further than :data:`WIRE_UNIT_NORM_TOL` from 1.
    """
    mq = msg.quaternion
    x, y, z, w = mq.x, mq.y, mq.z, mq.w
    n2 = x * x + y * y + z * z + w * w
    # fast path in plain floats (a node checks every sample); the slow path names the fault
    if not (math.isfinite(n2) and abs(math.sqrt(n2) - 1.0) <= WIRE_UNIT_NORM_TOL):
        as_quaternion([x, y, z, w], name, tol=WIRE_UNIT_NORM_TOL)
        raise LctFfError(f'{name} must be finite with unit norm, got {[x, y, z, w]}')
    n = math.sqrt(n2)
    return stamp_to_ns(msg.header.stamp), np.array((x / n, y / n, z / n, w / n))


def quaternion_stamped(t_ns: int, q, frame_id: str) -> QuaternionStamped:
    """A ``QuaternionStamped`` stamped ``t_ns`` (sample time), ``q = [x, y, z, w]``."""
    msg = QuaternionStamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    x, y, z, w = (float(c) for c in q)
    msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = x, y, z, w
    return msg


# --------------------------------------------------------------------------------------------
# vectors
# --------------------------------------------------------------------------------------------
def vector3_to_array(v_msg) -> np.ndarray:
    """``geometry_msgs/Vector3`` as ``[x, y, z]`` without any check."""
    return np.array([v_msg.x, v_msg.y, v_msg.z], dtype=float)


def vector3_from_msg(msg: Vector3Stamped, name: str = 'vector') -> tuple[int, np.ndarray]:
    """``(stamp_ns, v)`` of a ``Vector3Stamped``; NaN/inf raise :class:`LctFfError`."""
    mv = msg.vector
    x, y, z = mv.x, mv.y, mv.z
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        as_vector3([x, y, z], name)
    return stamp_to_ns(msg.header.stamp), np.array((x, y, z))


def vector3_stamped(t_ns: int, v, frame_id: str) -> Vector3Stamped:
    """A ``Vector3Stamped`` with stamp ``t_ns``, frame and ``v = [x, y, z]`` (z may be 0)."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in v)
    return msg


def temperature_msg(t_ns: int, temperature_c: float, frame_id: str, variance: float = 0.0):
    """A ``sensor_msgs/Temperature`` (degrees Celsius) stamped ``t_ns``."""
    from sensor_msgs.msg import Temperature
    msg = Temperature()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.temperature = float(temperature_c)
    msg.variance = float(variance)
    return msg


def temperature_from_msg(msg) -> tuple[int, float]:
    """``(stamp_ns, temperature_c)``; a non-finite temperature raises :class:`LctFfError`."""
    value = float(msg.temperature)
    if not np.isfinite(value):
        raise LctFfError(f'temperature must be finite, got {value}')
    return stamp_to_ns(msg.header.stamp), value


# --------------------------------------------------------------------------------------------
# reusable outgoing messages (the hot path of 200 Hz - 1 kHz streams)
# --------------------------------------------------------------------------------------------
class QuaternionStampedWriter:
    """One ``QuaternionStamped`` refilled per sample: ~1 µs instead of ~15 µs to construct.

    rclpy serialises a message inside ``publish``, so reusing the object is safe once the
    call has returned. ``fill(t_ns, q)`` returns the message; ``q = [x, y, z, w]``.
    """

    def __init__(self, frame_id: str):
        self.msg = QuaternionStamped()
        self.msg.header.frame_id = frame_id

    def fill(self, t_ns: int, q) -> QuaternionStamped:
        m = self.msg
        st = m.header.stamp
        st.sec, st.nanosec = divmod(int(t_ns), NS_PER_S)
        x, y, z, w = np.asarray(q, dtype=float).tolist()
        mq = m.quaternion
        mq.x, mq.y, mq.z, mq.w = x, y, z, w
        return m


class Vector3StampedWriter:
    """One ``Vector3Stamped`` refilled per sample (see :class:`QuaternionStampedWriter`)."""

    def __init__(self, frame_id: str):
        self.msg = Vector3Stamped()
        self.msg.header.frame_id = frame_id

    def fill(self, t_ns: int, v) -> Vector3Stamped:
        m = self.msg
        st = m.header.stamp
        st.sec, st.nanosec = divmod(int(t_ns), NS_PER_S)
        x, y, z = np.asarray(v, dtype=float).tolist()
        mv = m.vector
        mv.x, mv.y, mv.z = x, y, z
        return m


# --------------------------------------------------------------------------------------------
# batches (bench monitor, analysis): lists of messages -> arrays
# --------------------------------------------------------------------------------------------
def quaternion_batch(msgs) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns (N,), q (N, 4))`` of a sequence of ``QuaternionStamped`` (unchecked)."""
    t_ns = np.array([stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)
    q = np.array([quaternion_to_array(m.quaternion) for m in msgs], dtype=float).reshape(-1, 4)
    return t_ns, q


def vector3_batch(msgs) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns (N,), v (N, 3))`` of a sequence of ``Vector3Stamped`` (unchecked)."""
    t_ns = np.array([stamp_to_ns(m.header.stamp) for m in msgs], dtype=np.int64)
    v = np.array([vector3_to_array(m.vector) for m in msgs], dtype=float).reshape(-1, 3)
    return t_ns, v
