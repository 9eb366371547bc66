"""convert.py: exact stamp arithmetic, field order, and rejection of malformed messages."""
import numpy as np
import pytest

from lct_ff.errors import LctFfError
from lct_ff.ros import convert


@pytest.mark.parametrize('t_ns', [0, 1, 999_999_999, 1_000_000_000, 1_765_000_000_123_456_789])
def test_stamp_round_trip_is_exact(t_ns):
    stamp = convert.ns_to_stamp(t_ns)
    assert convert.stamp_to_ns(stamp) == t_ns
    assert stamp.nanosec < 1_000_000_000


def test_seconds_stamp_rounds_to_nearest_ns():
    assert convert.stamp_to_ns(convert.s_to_stamp(1.0000000004)) == 1_000_000_000
    assert convert.stamp_to_s(convert.ns_to_stamp(2_500_000_000)) == 2.5


def test_negative_stamp_is_refused():
    with pytest.raises(LctFfError, match='>= 0'):
        convert.ns_to_stamp(-1)


def test_quaternion_round_trip_is_scalar_last():
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    msg = convert.quaternion_stamped(123, q, 'hexapod')
    assert (msg.quaternion.x, msg.quaternion.w) == (q[0], q[3])
    t_ns, q_back = convert.quaternion_from_msg(msg)
    assert t_ns == 123 and msg.header.frame_id == 'hexapod'
    # normalising an already unit quaternion changes it by rounding only
    np.testing.assert_allclose(q_back, q, rtol=0, atol=4e-16)


def test_float32_rounded_quaternion_is_accepted_and_normalised():
    q = np.array([0.1, -0.2, 0.3, 0.0])
    q[3] = np.sqrt(1 - np.sum(q[:3] ** 2))
    msg = convert.quaternion_stamped(0, q.astype(np.float32).astype(float), 'f')
    _, q_back = convert.quaternion_from_msg(msg)
    assert abs(np.linalg.norm(q_back) - 1.0) < 1e-15


@pytest.mark.parametrize('q, match', [
    ([np.nan, 0, 0, 1], 'finite'),
    ([0, 0, np.inf, 1], 'finite'),
    ([0, 0, 0, 0], 'zero norm'),
    ([0, 0, 0, 2], 'unit quaternion'),
    ([0, 0, 0, 1.001], 'unit quaternion'),
])
def test_malformed_quaternion_is_rejected(q, match):
    msg = convert.quaternion_stamped(0, [0, 0, 0, 1], 'f')
    msg.quaternion.x, msg.quaternion.y, msg.quaternion.z, msg.quaternion.w = map(float, q)
    with pytest.raises(LctFfError, match=match):
        convert.quaternion_from_msg(msg, 'adcs')


def test_vector_round_trip_and_nan_rejection():
    msg = convert.vector3_stamped(5, [1.5, -2.0, 3.25], 'gyro')
    t_ns, v = convert.vector3_from_msg(msg)
    assert t_ns == 5
    np.testing.assert_array_equal(v, [1.5, -2.0, 3.25])
    msg.vector.y = float('nan')
    with pytest.raises(LctFfError, match='finite'):
        convert.vector3_from_msg(msg, 'gyro rate')


def test_batches_agree_with_per_message_forms():
    qs = [convert.quaternion_stamped(i, [0, 0, np.sin(i / 10), np.cos(i / 10)], 'f')
          for i in range(5)]
    t_ns, q = convert.quaternion_batch(qs)
    np.testing.assert_array_equal(t_ns, np.arange(5))
    for m, row in zip(qs, q):
        # the checked form renormalises: equal to rounding
        np.testing.assert_allclose(convert.quaternion_from_msg(m)[1], row, rtol=0, atol=4e-16)
    vs = [convert.vector3_stamped(i, [i, 2 * i, 3 * i], 'g') for i in range(4)]
    t_ns, v = convert.vector3_batch(vs)
    np.testing.assert_array_equal(v[:, 1], 2 * np.arange(4))
    assert convert.quaternion_batch([])[1].shape == (0, 4)


def test_temperature_round_trip():
    t_ns, temp = convert.temperature_from_msg(convert.temperature_msg(7, 25.5, 'gyro'))
    assert (t_ns, temp) == (7, 25.5)
    bad = convert.temperature_msg(7, float('nan'), 'gyro')
    with pytest.raises(LctFfError, match='finite'):
        convert.temperature_from_msg(bad)


# --------------------------------------------------------------------------------------------
# the serialized (CDR) fast path of the stream topics
# --------------------------------------------------------------------------------------------
T_NS = 1_765_000_000_123_456_789


@pytest.mark.parametrize('frame_id', ['', 'a', 'gyro', 'lct_body', 'abcdefghi', 'ü_frame'])
def test_writers_pack_what_rclpy_deserialises_and_decode_what_rclpy_serialises(frame_id):
    """Every frame-id length modulo 8 (the padding before the float64s), and UTF-8."""
    from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
    from rclpy.serialization import deserialize_message, serialize_message
    v = (1.5, -2.0, 3.25)
    q = (0.0, 0.0, 0.6, 0.8)
    b = convert.Vector3StampedWriter(frame_id).fill(T_NS, np.array(v))
    m = deserialize_message(b, Vector3Stamped)
    assert (m.header.frame_id, convert.stamp_to_ns(m.header.stamp)) == (frame_id, T_NS)
    assert (m.vector.x, m.vector.y, m.vector.z) == v
    ref = serialize_message(m)
    assert len(ref) == len(b) and ref[:4] == convert.CDR_LE_HEADER
    t, got = convert.vector3_from_msg(ref, 'rate')
    assert t == T_NS and got.tolist() == list(v)
    bq = convert.QuaternionStampedWriter(frame_id).fill(T_NS, q)
    mq = deserialize_message(bq, QuaternionStamped)
    assert (mq.quaternion.x, mq.quaternion.y, mq.quaternion.z, mq.quaternion.w) == q
    t, got = convert.quaternion_from_msg(serialize_message(mq), 'attitude')
    assert t == T_NS and got.tolist() == list(q)
    # the typed path gives the same answer
    assert convert.vector3_from_msg(m)[1].tolist() == list(v)


@pytest.mark.parametrize('frame_id', ['', 'lct_body', 'abcdefghi'])
def test_pose_covariance_writer_packs_what_rclpy_deserialises(frame_id):
    """/lct/attitude_covariance: the attitude, and the rotation block of the covariance."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from rclpy.serialization import deserialize_message, serialize_message
    q = (0.0, 0.0, 0.6, 0.8)
    c = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.25], [0.5, 0.25, 2.0]]) * 1e-10
    b = convert.PoseWithCovarianceStampedWriter(frame_id).fill(T_NS, q, c)
    m = deserialize_message(b, PoseWithCovarianceStamped)
    assert len(serialize_message(m)) == len(b)
    t, q_got, c_got = convert.pose_covariance_from_msg(m)
    assert t == T_NS and q_got.tolist() == list(q) and m.header.frame_id == frame_id
    np.testing.assert_array_equal(c_got, c)
    full = np.asarray(m.pose.covariance).reshape(6, 6)
    assert np.all(full[:3] == 0) and np.all(full[:, :3] == 0)
    p = m.pose.pose.position
    assert (p.x, p.y, p.z) == (0.0, 0.0, 0.0)


def test_big_endian_cdr_is_decoded():
    import struct
    fid = b'gyro\0'
    buf = struct.pack('>4siII5s7x3d', b'\x00\x00\x00\x00', 12, 34, len(fid), fid, 1.0, 2.0, 3.0)
    t, v = convert.vector3_from_msg(buf)
    assert t == 12 * 1_000_000_000 + 34 and v.tolist() == [1.0, 2.0, 3.0]


def test_other_encapsulations_go_through_rclpy_and_bad_bytes_are_rejected_by_name():
    w = convert.Vector3StampedWriter('gyro')
    good = w.fill(T_NS, (1.0, 2.0, 3.0))
    # a truncated buffer names the input and the sizes
    with pytest.raises(LctFfError, match=r'raw gyro rate: .* 40 bytes is truncated'):
        convert.vector3_from_msg(good[:40], 'raw gyro rate')
    with pytest.raises(LctFfError, match='too short'):
        convert.vector3_from_msg(good[:10], 'raw gyro rate')
    # a frame-id length pointing past the end
    bad_len = good[:12] + (1000).to_bytes(4, 'little') + good[16:]
    with pytest.raises(LctFfError, match='truncated'):
        convert.vector3_from_msg(bad_len, 'raw gyro rate')
    # not plain CDR (e.g. XCDR2 0x0007): rclpy is asked, and its refusal is named
    with pytest.raises(LctFfError, match='cannot deserialize'):
        convert.vector3_from_msg(b'\x00\x07\x00\x00' + b'\xff' * 3, 'raw gyro rate')


@pytest.mark.parametrize('values, match', [((np.nan, 0.0, 0.0), 'finite'),
                                           ((0.0, np.inf, 0.0), 'finite')])
def test_serialized_nan_is_rejected_like_a_message(values, match):
    buf = convert.Vector3StampedWriter('gyro').fill(T_NS, values)
    with pytest.raises(LctFfError, match=match):
        convert.vector3_from_msg(buf, 'raw gyro rate')


@pytest.mark.parametrize('q', [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0), (np.nan, 0, 0, 1)])
def test_serialized_bad_quaternion_is_rejected(q):
    buf = convert.QuaternionStampedWriter('lct_body').fill(T_NS, q)
    with pytest.raises(LctFfError):
        convert.quaternion_from_msg(buf, 'LCT attitude')


def test_set_parameters_request_keeps_each_value_and_its_type():
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import parameter_value_to_python
    params = {'magnification': 5.5, 'pattern': 'spiral', 'search_start_ns': 1_700_000_000_000,
              'compensate': False, 'axes': [0.1, -0.2]}
    req = convert.set_parameters_request(params)
    assert [p.name for p in req.parameters] == list(params)
    assert [p.value.type for p in req.parameters] == [
        ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING,
        ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_BOOL,
        ParameterType.PARAMETER_DOUBLE_ARRAY]
    assert [parameter_value_to_python(p.value) for p in req.parameters][:4] == [
        5.5, 'spiral', 1_700_000_000_000, False]
    assert list(parameter_value_to_python(req.parameters[4].value)) == [0.1, -0.2]
