"""The one module that converts ROS messages to and from numpy arrays.

Nodes never pick message fields apart themselves: they call these functions, so the mapping
between geometry_msgs and the core's arrays (scalar-last quaternions ``[x, y, z, w]``, vectors
``[x, y, z]``, times in seconds or integer nanoseconds) is written once.

Validation is part of conversion: :func:`quaternion_from_msg` and :func:`vector3_from_msg` raise
:class:`lct_ff.errors.LctFfError` on NaN/inf, a zero or non-unit quaternion, so a node rejects a
malformed message before it can reach an estimator.

Serialized fast path
--------------------
The 200 Hz - 1 kHz streams (``Vector3Stamped``, ``QuaternionStamped``) travel serialized: the
writers (:class:`Vector3StampedWriter`, :class:`QuaternionStampedWriter`) pack the CDR bytes
with one precompiled :class:`struct.Struct` and rclpy publishes them as they are, and the
nodes subscribe with ``raw=True`` and decode with :func:`vector3_from_msg` /
:func:`quaternion_from_msg`, which take either a message or its bytes. That skips building
four Python message objects per sample on each side (rosidl's ``__init__`` and field
setters) and rclpy's conversion: a 200 Hz hop costs ~35 % less CPU in the subscriber and
~20 % less in the publisher (docs/latency.md, "wire format"). The layout is plain CDR (XCDR1, what
rmw_fastrtps writes), little or big endian by the encapsulation header; anything else is
decoded through ``rclpy.serialization``. Tests check both directions against rclpy's own
serialization for every frame-id length modulo 8.
"""
from __future__ import annotations

import functools
import math
import struct

from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np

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


def quaternion_from_msg(msg: QuaternionStamped | bytes,
                        name: str = 'quaternion') -> tuple[int, np.ndarray]:
    """``(stamp_ns, q)`` of a ``QuaternionStamped`` (or its CDR bytes, from a ``raw=True``
    subscription); the quaternion checked and normalised.

    Raises
    ------
    LctFfError
        A NaN/inf component, zero norm, or a norm further than :data:`WIRE_UNIT_NORM_TOL` from 1.
    """
    if isinstance(msg, bytes):
        t_ns, (x, y, z, w) = stamped_from_cdr(msg, 4, name, QuaternionStamped)
    else:
        mq = msg.quaternion
        x, y, z, w = mq.x, mq.y, mq.z, mq.w
        t_ns = stamp_to_ns(msg.header.stamp)
    n2 = x * x + y * y + z * z + w * w
    # in plain floats, the faults too: a flood of bad messages takes this path (numpy's
    # checks and their array formatting cost ~10x more)
    if not (math.isfinite(n2) and abs(math.sqrt(n2) - 1.0) <= WIRE_UNIT_NORM_TOL):
        if not math.isfinite(n2):
            raise LctFfError(f'{name} must be finite, got {[x, y, z, w]}')
        if n2 == 0.0:
            raise LctFfError(f'{name} has zero norm')
        raise LctFfError(f'{name} must be a unit quaternion (|norm - 1| <= '
                         f'{WIRE_UNIT_NORM_TOL:g}), got norm {math.sqrt(n2):.9g}')
    n = math.sqrt(n2)
    return t_ns, np.array((x / n, y / n, z / n, w / n))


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


def vector3_from_msg(msg: Vector3Stamped | bytes,
                     name: str = 'vector') -> tuple[int, np.ndarray]:
    """``(stamp_ns, v)`` of a ``Vector3Stamped`` (or its CDR bytes, from a ``raw=True``
    subscription); NaN/inf raise :class:`LctFfError`."""
    if isinstance(msg, bytes):
        t_ns, (x, y, z) = stamped_from_cdr(msg, 3, name, Vector3Stamped)
    else:
        mv = msg.vector
        x, y, z = mv.x, mv.y, mv.z
        t_ns = stamp_to_ns(msg.header.stamp)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise LctFfError(f'{name} must be finite, got {[x, y, z]}')
    return t_ns, np.array((x, y, z))


def rate_from_msg(msg: Vector3Stamped | bytes, name: str = 'rate') -> tuple[int, np.ndarray]:
    """:func:`vector3_from_msg` for a gyro rate, which may carry the driver's saturation mark:
    a component of ``±inf`` is a sample at (or near) full scale (REP 117's convention for a
    reading beyond the measurement range); NaN still raises :class:`LctFfError`."""
    if isinstance(msg, bytes):
        t_ns, (x, y, z) = stamped_from_cdr(msg, 3, name, Vector3Stamped)
    else:
        mv = msg.vector
        x, y, z = mv.x, mv.y, mv.z
        t_ns = stamp_to_ns(msg.header.stamp)
    if math.isnan(x) or math.isnan(y) or math.isnan(z):
        raise LctFfError(f'{name} must be a number (+-inf: at full scale), got {[x, y, z]}')
    return t_ns, np.array((x, y, z))


def is_saturated(v) -> bool:
    """Whether a decoded rate carries the saturation mark (a component of ``±inf``)."""
    return math.isinf(v[0]) or math.isinf(v[1]) or math.isinf(v[2])


def vector3_stamped(t_ns: int, v, frame_id: str) -> Vector3Stamped:
    """A ``Vector3Stamped`` with stamp ``t_ns``, frame and ``v = [x, y, z]`` (z may be 0)."""
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = (float(c) for c in v)
    return msg


def temperature_msg(t_ns: int, temperature_c: float, frame_id: str, variance: float = 0.0):
    """A ``sensor_msgs/Temperature`` (degrees Celsius) stamped ``t_ns``."""
    # lazy: rclpy is slow to import; only temperature_msg() needs it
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
class _StampedWriter:
    """The serialized message of one stamped stream, packed per sample (see the module
    docstring): ``fill(t_ns, values)`` returns the CDR bytes that ``publish`` sends as they
    are (~1.5 µs; building and refilling a message object costs more and rclpy then converts
    it field by field)."""

    N = 0

    def __init__(self, frame_id: str):
        self.frame_id = frame_id
        self._fid = frame_id.encode() + b'\0'
        self._pack = _stamped_struct('<', len(self._fid), self.N).pack

    def fill(self, t_ns: int, values) -> bytes:
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        return self._pack(CDR_LE_HEADER, sec, nsec, len(self._fid), self._fid,
                          *np.asarray(values, dtype=float).tolist())


class QuaternionStampedWriter(_StampedWriter):
    """Serialized ``QuaternionStamped`` per sample; ``fill(t_ns, q)``, ``q = [x, y, z, w]``."""

    N = 4


class PoseWithCovarianceStampedWriter(_StampedWriter):
    """Serialized ``PoseWithCovarianceStamped`` of an attitude and its covariance.

    ``fill(t_ns, q, cov_ref_rad2)``: ``q = [x, y, z, w]``, ``cov_ref_rad2`` the 3x3 covariance
    of the attitude error about the reference (fixed) axes, rad² (the message's "fixed-axis
    representation"). The position is not estimated: position and its covariance rows and
    columns are zero; only the rotation block (rows and columns 3-5) carries information.
    The layout is Header + 43 float64 (position 3, orientation 4, covariance 36), the same
    plain CDR as the other stamped writers.
    """

    N = 43

    def fill(self, t_ns: int, q, cov_ref_rad2=None) -> bytes:
        cov = np.zeros((6, 6))
        cov[3:, 3:] = cov_ref_rad2
        values = [0.0, 0.0, 0.0, *(float(c) for c in q), *cov.ravel().tolist()]
        return super().fill(t_ns, values)


def pose_covariance_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """``(stamp_ns, q, cov_ref_rad2 (3, 3))`` of a ``PoseWithCovarianceStamped`` (unchecked)."""
    o = msg.pose.pose.orientation
    cov = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)[3:, 3:]
    return (stamp_to_ns(msg.header.stamp), np.array([o.x, o.y, o.z, o.w], dtype=float),
            cov.copy())


class Vector3StampedWriter(_StampedWriter):
    """Serialized ``Vector3Stamped`` per sample; ``fill(t_ns, v)``, ``v = [x, y, z]``."""

    N = 3


# --------------------------------------------------------------------------------------------
# plain CDR of Header + n float64 (the serialized fast path)
# --------------------------------------------------------------------------------------------
#: the encapsulation rmw_fastrtps writes: plain CDR (XCDR1), little endian, options 0
CDR_LE_HEADER = b'\x00\x01\x00\x00'
_CDR_ENDIAN = {b'\x00\x01': '<', b'\x00\x00': '>'}
_CDR_HEAD = {e: struct.Struct(e + 'iII') for e in '<>'}


@functools.lru_cache(maxsize=64)
def _stamped_struct(endian: str, frame_len: int, n: int) -> struct.Struct:
    """Encapsulation, ``stamp.sec`` (int32), ``stamp.nanosec`` (uint32), ``frame_id`` (uint32
    length counting the NUL, the bytes), padding to 8 (offsets count from the end of the
    4-byte encapsulation), then ``n`` float64."""
    pad = -(12 + frame_len) % 8
    return struct.Struct(f'{endian}4siII{frame_len}s{pad}x{n}d')


@functools.lru_cache(maxsize=8)
def _doubles(endian: str, n: int) -> struct.Struct:
    return struct.Struct(f'{endian}{n}d')


def stamped_from_cdr(buf: bytes, n: int, name: str, msg_type) -> tuple[int, tuple]:
    """``(stamp_ns, (n floats))`` of a serialized ``Header`` + ``n`` float64 message.

    Plain CDR (either byte order) is unpacked directly; another encapsulation is handed to
    ``rclpy.serialization.deserialize_message(buf, msg_type)``. A buffer too short for its
    own frame-id length raises :class:`LctFfError` naming ``name``.
    """
    endian = _CDR_ENDIAN.get(buf[:2])
    if endian is None or buf[2:4] != b'\x00\x00':
        return _stamped_via_rclpy(buf, n, name, msg_type)
    if len(buf) < 16:
        raise LctFfError(f'{name}: a serialized message of {len(buf)} bytes is too short '
                         f'(header needs 16)')
    sec, nsec, frame_len = _CDR_HEAD[endian].unpack_from(buf, 4)
    offset = 16 + frame_len + (-(12 + frame_len) % 8)
    if frame_len < 1 or offset + 8 * n > len(buf):
        raise LctFfError(f'{name}: a serialized message of {len(buf)} bytes is truncated '
                         f'(frame id of {frame_len} bytes, {n} float64 expected)')
    return sec * NS_PER_S + nsec, _doubles(endian, n).unpack_from(buf, offset)


def frame_id_bytes(msg) -> bytes:
    """The ``header.frame_id`` of a stamped message, or of its CDR bytes, as UTF-8 bytes.

    On plain CDR the frame id is sliced out of the buffer (no deserialization: a node checks
    it on every sample); other encapsulations and malformed buffers go through rclpy
    (``b''`` when even that fails: the decode step has rejected such a buffer already).
    """
    if not isinstance(msg, bytes):
        return msg.header.frame_id.encode()
    endian = _CDR_ENDIAN.get(msg[:2])
    if endian is not None and msg[2:4] == b'\x00\x00' and len(msg) >= 16:
        frame_len = _CDR_HEAD[endian].unpack_from(msg, 4)[2]
        if 1 <= frame_len <= len(msg) - 16:
            return msg[16:15 + frame_len]
    # lazy: rclpy is slow to import; only frame_id_bytes() needs it
    from rclpy.serialization import deserialize_message
    for msg_type in (Vector3Stamped, QuaternionStamped):
        try:
            return deserialize_message(msg, msg_type).header.frame_id.encode()
        except Exception:  # noqa: BLE001, S112 - rclpy raises plain exceptions on bad bytes
            continue
    return b''


def _stamped_via_rclpy(buf: bytes, n: int, name: str, msg_type) -> tuple[int, tuple]:
    # lazy: rclpy is slow to import; only _stamped_via_rclpy() needs it
    from rclpy.serialization import deserialize_message
    try:
        msg = deserialize_message(buf, msg_type)
    except Exception as exc:  # noqa: BLE001 - rclpy raises plain exceptions on bad bytes
        raise LctFfError(f'{name}: cannot deserialize {len(buf)} bytes as '
                         f'{msg_type.__name__}: {exc}') from None
    body = msg.quaternion if n == 4 else msg.vector
    fields = (body.x, body.y, body.z, body.w) if n == 4 else (body.x, body.y, body.z)
    return stamp_to_ns(msg.header.stamp), fields


# --------------------------------------------------------------------------------------------
# batches (bench monitor, analysis): lists of messages -> arrays
# --------------------------------------------------------------------------------------------
def set_parameters_request(params: dict):
    """A ``rcl_interfaces/SetParameters`` request setting each ``name: value`` of ``params``
    (the value's type as Python gives it: bool, int, float, str or a list of one of them)."""
    # lazy: rclpy is slow to import; only set_parameters_request() needs it
    from rcl_interfaces.srv import SetParameters

    # lazy: rclpy is slow to import; only set_parameters_request() needs it
    from rclpy.parameter import Parameter
    return SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                             for k, v in params.items()])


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
