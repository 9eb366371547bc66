"""Wire format v1: round trips (hypothesis), every corruption class, resynchronisation."""
from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from lct_ff.drivers import frames as fr
from lct_ff.errors import LctFfError

int16 = st.integers(-32768, 32767)
f32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
gyro_st = st.builds(fr.GyroSample, counts=st.tuples(int16, int16, int16), temp_counts=int16,
                    fs_sel=st.integers(0, 3), flags=st.integers(0, 255))
fsm_st = st.builds(fr.FsmDac, dac_x=f32, dac_y=f32, flags=st.integers(0, 255))
status_st = st.builds(fr.McuStatus, rx_ok=st.integers(0, 2**32 - 1),
                      rx_bad=st.integers(0, 2**32 - 1), last_adcs_seq=st.integers(0, 65535),
                      last_fsm_seq=st.integers(0, 65535))


@st.composite
def attitude_st(draw):
    v = draw(st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda t: sum(x * x for x in t) > 0.1))
    n = sum(x * x for x in v) ** 0.5
    # what survives float32 rounding is what the receiver sees
    q = struct.unpack('<ffff', struct.pack('<ffff', *(x / n for x in v)))
    return fr.AdcsAttitude(q=q)


message_st = st.one_of(gyro_st, fsm_st, status_st, attitude_st())
header_st = st.tuples(st.integers(0, 65535), st.integers(0, 2**32 - 1))


def _f32(x):
    return struct.unpack('<f', struct.pack('<f', x))[0]


def test_crc_is_ccitt_false():
    # the catalogue check value of CRC-16/CCITT-FALSE
    assert fr.crc16_ccitt_false(b'123456789') == 0x29B1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64))
def test_crc_matches_the_crc_package(data):
    from crc import Calculator, Crc16
    assert fr.crc16_ccitt_false(data) == Calculator(Crc16.IBM_3740).checksum(data)


def test_known_bytes_of_a_gyro_frame():
    """Pin the byte layout documented in docs/hardware.md."""
    msg = fr.GyroSample(counts=(1, -2, 300), temp_counts=-327, fs_sel=2, flags=0)
    body = fr.encode_body(msg, seq=0x1234, t_mcu_us=0x0A0B0C0D)
    assert body[:8] == bytes([1, 0x01, 0x34, 0x12, 0x0D, 0x0C, 0x0B, 0x0A])
    assert body[8:18] == struct.pack('<hhhhBB', 1, -2, 300, -327, 2, 0)
    assert int.from_bytes(body[18:], 'big') == fr.crc16_ccitt_false(body[:18])
    wire = fr.encode_frame(msg, 0x1234, 0x0A0B0C0D)
    assert wire.endswith(b'\x00') and b'\x00' not in wire[:-1]


@settings(max_examples=300, deadline=None)
@given(message_st, header_st)
def test_round_trip(msg, header):
    seq, t_us = header
    wire = fr.encode_frame(msg, seq, t_us)
    assert b'\x00' not in wire[:-1]
    (frame,) = fr.FrameDecoder().feed(wire)
    assert (frame.seq, frame.t_mcu_us) == (seq, t_us)
    if isinstance(msg, fr.FsmDac):
        assert frame.message == fr.FsmDac(_f32(msg.dac_x), _f32(msg.dac_y), msg.flags)
    else:
        assert frame.message == msg


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(message_st, header_st), min_size=1, max_size=20),
       st.integers(1, 64))
def test_stream_in_arbitrary_chunks(items, chunk):
    wire = b''.join(fr.encode_frame(m, s, t) for m, (s, t) in items)
    dec = fr.FrameDecoder()
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(wire[i:i + chunk])
    assert [(f.seq, f.t_mcu_us) for f in got] == [h for _, h in items]
    assert dec.stats.frames_bad == 0


def _frames(n, start=0):
    return [fr.encode_frame(fr.GyroSample((i, -i, 2 * i), 100 + i, 0), start + i, 1000 * i)
            for i in range(n)]


def _corrupt(kind, f):
    """One corruption of frame ``f`` (wire bytes incl. delimiter)."""
    if kind == 'bit_flip':
        b = bytearray(f)
        b[5] ^= 0x10
        return bytes(b)
    if kind == 'truncation':
        return f[:7] + b'\x00'
    if kind == 'garbage_between':
        return f + bytes([0x13, 0x37, 0xFF, 0x00])
    if kind == 'delimiter_dropped':
        return f[:-1]
    if kind == 'delimiter_overwritten':
        return f[:-1] + b'\x42'
    if kind == 'byte_inserted':
        return f[:4] + b'\x7e' + f[4:]
    if kind == 'byte_deleted':
        return f[:4] + f[5:]
    if kind == 'crc_error':
        body = bytearray(fr.cobs.decode(f[:-1]))
        body[-1] ^= 0x01
        return fr.cobs.encode(bytes(body)) + b'\x00'
    if kind == 'wrong_version':
        body = bytearray(fr.cobs.decode(f[:-1]))
        body[0] = 2
        data = bytes(body[:-2])
        return fr.cobs.encode(data + fr.crc16_ccitt_false(data).to_bytes(2, 'big')) + b'\x00'
    if kind == 'unknown_id':
        body = bytearray(fr.cobs.decode(f[:-1]))
        body[1] = 0x7F
        data = bytes(body[:-2])
        return fr.cobs.encode(data + fr.crc16_ccitt_false(data).to_bytes(2, 'big')) + b'\x00'
    if kind == 'wrong_length':
        body = bytearray(fr.cobs.decode(f[:-1]))
        data = bytes(body[:-3])          # payload one byte short, CRC recomputed
        return fr.cobs.encode(data + fr.crc16_ccitt_false(data).to_bytes(2, 'big')) + b'\x00'
    raise AssertionError(kind)


# kind -> counter that must register it
# (kind, counter that must register it, frames expected to arrive)
LOST_2 = [0, 1, 3, 4, 5]
CORRUPTIONS = [('bit_flip', None, LOST_2), ('truncation', None, LOST_2),
               ('garbage_between', None, [0, 1, 2, 3, 4, 5]),
               ('delimiter_dropped', None, LOST_2), ('delimiter_overwritten', None, LOST_2),
               ('byte_inserted', None, LOST_2), ('byte_deleted', None, LOST_2),
               ('crc_error', 'crc', LOST_2), ('wrong_version', 'version', LOST_2),
               ('unknown_id', 'unknown_id', LOST_2), ('wrong_length', 'length', LOST_2)]


@pytest.mark.parametrize('kind, counter, expected', CORRUPTIONS)
def test_each_corruption_loses_at_most_the_hit_frame(kind, counter, expected):
    fs = _frames(6)
    wire = b''.join(fs[:2]) + _corrupt(kind, fs[2]) + b''.join(fs[3:])
    dec = fr.FrameDecoder()
    got = [f.seq for f in dec.feed(wire)]
    # the hit frame is lost, every other one arrives: never desynchronised past one frame
    assert got == expected
    assert dec.stats.frames_bad >= 1
    if counter is not None:
        assert dec.stats.errors[counter] == 1


def test_garbage_run_longer_than_a_frame_is_discarded_then_resyncs():
    fs = _frames(3)
    garbage = bytes(range(1, 256)) * 3            # 765 non-zero bytes: no delimiter at all
    dec = fr.FrameDecoder()
    got = [f.seq for f in dec.feed(fs[0] + garbage + b'\x00' + fs[1] + fs[2])]
    assert got == [0, 1, 2]
    assert dec.stats.errors['oversize'] == 1


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 50))
def test_random_garbage_never_raises_and_next_frames_decode(garbage, chunk):
    fs = _frames(3, start=10)
    wire = garbage + b'\x00' + b''.join(fs)
    dec = fr.FrameDecoder()
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(wire[i:i + chunk])
    assert [f.seq for f in got][-3:] == [10, 11, 12]


def test_every_single_bit_flip_costs_at_most_one_frame():
    """Exhaustive: each of the 8 x 110 possible single-bit errors of a 5-frame stream."""
    wire = b''.join(_frames(5))
    for pos in range(len(wire)):
        for bit in range(8):
            w = bytearray(wire)
            w[pos] ^= 1 << bit
            got = [f.seq for f in fr.FrameDecoder().feed(bytes(w))]
            # a flip creating or destroying a delimiter splits or merges blocks; still at
            # most one frame is lost and nothing false or out of order appears
            assert len(got) >= 4 and got == sorted(got) and set(got) <= set(range(5)), \
                (pos, bit, got)


def _longest_frames(n):
    """adcs_attitude frames, the longest message of v1 (27 bytes encoded + delimiter)."""
    q = (0.1, 0.2, 0.3, (1.0 - 0.14) ** 0.5)
    return [fr.encode_frame(fr.AdcsAttitude(q), i, 1000 * i) for i in range(n)]


def test_merged_longest_frames_recover_the_later_one():
    """Two adcs_attitude frames merged by one flipped delimiter bit make a 55-byte block
    (27 + the flipped byte + 27): within MAX_MERGED, so the later frame is recovered from
    its tail as docs/hardware.md says (it was discarded as oversize at a 54-byte limit)."""
    a, b = _longest_frames(2)
    assert len(a) - 1 == fr.MAX_ENCODED and fr.MAX_MERGED == 2 * fr.MAX_ENCODED + 1
    for bit in range(8):
        w = bytearray(a + b)
        w[len(a) - 1] ^= 1 << bit
        dec = fr.FrameDecoder()
        got = dec.feed(bytes(w))
        assert [f.seq for f in got] == [1], bit
        assert dec.stats.recovered == 1 and dec.stats.errors['oversize'] == 0


@pytest.mark.parametrize('make', [_frames, _longest_frames], ids=['gyro', 'adcs_attitude'])
def test_every_single_bit_flip_costs_at_most_one_frame_of_each_length(make):
    """Exhaustive for the shortest-used and the longest frames: every single-bit error of a
    5-frame stream loses at most one frame."""
    wire = b''.join(make(5))
    for pos in range(len(wire)):
        for bit in range(8):
            w = bytearray(wire)
            w[pos] ^= 1 << bit
            got = [f.seq for f in fr.FrameDecoder().feed(bytes(w))]
            assert len(got) >= 4 and got == sorted(got) and set(got) <= set(range(5)), \
                (pos, bit, got)


@pytest.mark.parametrize('bad, match', [
    (lambda: fr.GyroSample((0, 0, 40000), 0, 0), 'int16'),
    (lambda: fr.GyroSample((0, 0, 0), 0, 4), 'fs_sel'),
    (lambda: fr.AdcsAttitude((0.0, 0.0, 0.0, 2.0)), 'unit quaternion'),
    (lambda: fr.AdcsAttitude((0.0, float('nan'), 0.0, 1.0)), 'finite'),
    (lambda: fr.FsmDac(float('inf'), 0.0), 'finite'),
    (lambda: fr.encode_frame('hello', 0, 0), 'cannot encode'),
])
def test_invalid_messages_are_refused(bad, match):
    with pytest.raises(LctFfError, match=match):
        bad()


def test_nan_quaternion_with_valid_crc_is_counted_invalid():
    data = struct.pack('<BBHI', 1, fr.MSG_ADCS_ATTITUDE, 0, 0) + struct.pack(
        '<ffff', float('nan'), 0, 0, 1)
    wire = fr.cobs.encode(data + fr.crc16_ccitt_false(data).to_bytes(2, 'big')) + b'\x00'
    dec = fr.FrameDecoder()
    assert dec.feed(wire) == []
    assert dec.stats.errors['invalid'] == 1


@pytest.mark.parametrize('seqs, gaps, missing, repeats', [
    ([1000, 0, 1, 2, 3, 4], 0, 0, 3),         # sender restarted: followed after 3 old frames
    ([1, 2, 3, 4], 0, 0, 0),
    ([1, 2, 5, 6], 1, 2, 0),
    ([65534, 65535, 0, 1], 0, 0, 0),          # wrap is not a gap
    ([65535, 2], 1, 2, 0),                    # gap across the wrap
    ([5, 5, 4, 6], 0, 0, 2),                  # duplicate and reordering
])
def test_sequence_tracker(seqs, gaps, missing, repeats):
    t = fr.SequenceTracker()
    for s in seqs:
        t.update(fr.MSG_GYRO_SAMPLE, s)
    assert (t.gaps, t.missing, t.repeats) == (gaps, missing, repeats)
