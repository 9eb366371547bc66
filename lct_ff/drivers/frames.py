"""Wire format v1 of the serial link between the host and the terminal's microcontroller.

Every message is one *frame*::

    wire  = COBS(body) + b'\\x00'                  (0x00 only ever appears as the delimiter)
    body  = header (8 bytes) + payload (fixed length per message id) + CRC (2 bytes)
    header: u8 version (=1) | u8 msg_id | u16 seq | u32 t_mcu_us        (little-endian)
    CRC   : CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0) over
            header + payload, transmitted big-endian (MSB first)

COBS (Cheshire & Baker 1999, the ``cobs`` package) removes every zero byte from the body, so the
zero delimiter resynchronises the receiver at the next frame boundary whatever happened before.
CRC-16/CCITT-FALSE is the standard library's C ``binascii.crc_hqx(data, 0xFFFF)`` (poly 0x1021,
non-reflected; check value 0x29B1): the ``crc`` package computes the same value
(``Crc16.IBM_3740``, the tests cross-check them) but in pure Python at ~40 µs per frame, a
visible share of a core at 1 kHz.
The byte-by-byte description, the message table and the counters are in ``docs/hardware.md``.

``t_mcu_us`` is the microcontroller's free-running 32-bit microsecond counter (wraps every
71.6 min; :class:`lct_ff.drivers.clock_sync.McuClockUnwrapper` extends it). In MCU→host frames
it is the sample instant; in host→MCU frames it is the host's estimate of the MCU time at which
the content is valid (0 when the host has no clock estimate yet).

This module is bytes in, dataclasses out: no I/O, no ROS.
"""
from __future__ import annotations

import binascii
from dataclasses import dataclass, field
import math
import struct

from cobs import cobs

from lct_ff.errors import LctFfError

WIRE_VERSION = 1
DELIMITER = b'\x00'

#: message ids (u8)
MSG_GYRO_SAMPLE = 0x01     # MCU -> host, 200 Hz..1 kHz
MSG_MCU_STATUS = 0x02      # MCU -> host, ~1 Hz
MSG_ADCS_ATTITUDE = 0x10   # host -> MCU, ADCS rate (1 Hz)
MSG_FSM_DAC = 0x11         # host -> MCU, FSM rate

_HEADER = struct.Struct('<BBHI')
HEADER_SIZE = _HEADER.size          # 8
CRC_SIZE = 2

#: payload layouts (little-endian)
_PAYLOADS: dict[int, struct.Struct] = {
    # gx, gy, gz raw counts (int16), temperature raw counts (int16), FS_SEL (0..3), flags
    MSG_GYRO_SAMPLE: struct.Struct('<hhhhBB'),
    # frames received ok, frames rejected, seq of the last ADCS and FSM frames accepted
    MSG_MCU_STATUS: struct.Struct('<IIHH'),
    # quaternion x, y, z, w (float32, scalar-last)
    MSG_ADCS_ATTITUDE: struct.Struct('<ffff'),
    # DAC value x, y (float32, units of the FSM chain's Eq 18 output), flags
    MSG_FSM_DAC: struct.Struct('<ffB'),
}
MSG_NAMES = {MSG_GYRO_SAMPLE: 'gyro_sample', MSG_MCU_STATUS: 'mcu_status',
             MSG_ADCS_ATTITUDE: 'adcs_attitude', MSG_FSM_DAC: 'fsm_dac'}

#: gyro flags
GYRO_FLAG_FIFO_OVERFLOW = 0x01
#: FSM flags (set by the host: which hard limit acted on this command)
FSM_FLAG_SAT_X = 0x01
FSM_FLAG_SAT_Y = 0x02
FSM_FLAG_SAFE_HOLD = 0x04

#: shortest / longest body of v1 plus COBS overhead; anything longer without a delimiter
#: is garbage
MIN_BODY = HEADER_SIZE + min(s.size for s in _PAYLOADS.values()) + CRC_SIZE
MAX_BODY = HEADER_SIZE + max(s.size for s in _PAYLOADS.values()) + CRC_SIZE
MIN_ENCODED = MIN_BODY + 1
MAX_ENCODED = MAX_BODY + MAX_BODY // 254 + 1
#: the longest block two frames make when the delimiter between them is overwritten (a bit
#: flip turns the 0x00 into another byte, which stays in the block): both frames and that byte
MAX_MERGED = 2 * MAX_ENCODED + 1

def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (check value of b'123456789' is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


# --------------------------------------------------------------------------------------------
# messages
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GyroSample:
    """Raw IAM-20380 sample: rate counts per sensor axis, temperature counts, FS_SEL."""
    counts: tuple[int, int, int]
    temp_counts: int
    fs_sel: int
    flags: int = 0

    def __post_init__(self):
        if len(self.counts) != 3 or not all(-32768 <= int(c) <= 32767 for c in self.counts):
            raise LctFfError(f'gyro counts must be three int16 values, got {self.counts!r}')
        if not -32768 <= int(self.temp_counts) <= 32767:
            raise LctFfError(f'temp_counts must be int16, got {self.temp_counts!r}')
        if int(self.fs_sel) not in (0, 1, 2, 3):
            raise LctFfError(f'fs_sel must be 0..3 (±250..±2000 dps), got {self.fs_sel!r}')
        if not 0 <= int(self.flags) <= 255:
            raise LctFfError(f'flags must be a u8, got {self.flags!r}')

    def pack(self) -> bytes:
        return _PAYLOADS[MSG_GYRO_SAMPLE].pack(*(int(c) for c in self.counts),
                                               int(self.temp_counts), int(self.fs_sel),
                                               int(self.flags))


@dataclass(frozen=True)
class McuStatus:
    """The microcontroller's own link counters (what it accepted from the host)."""
    rx_ok: int
    rx_bad: int
    last_adcs_seq: int
    last_fsm_seq: int

    def pack(self) -> bytes:
        return _PAYLOADS[MSG_MCU_STATUS].pack(self.rx_ok & 0xFFFFFFFF, self.rx_bad & 0xFFFFFFFF,
                                              self.last_adcs_seq & 0xFFFF,
                                              self.last_fsm_seq & 0xFFFF)


@dataclass(frozen=True)
class AdcsAttitude:
    """ADCS attitude forwarded to the terminal, scalar-last ``[x, y, z, w]`` (float32 on wire)."""
    q: tuple[float, float, float, float]

    def __post_init__(self):
        if len(self.q) != 4 or not all(math.isfinite(float(v)) for v in self.q):
            raise LctFfError(f'attitude q must be 4 finite numbers [x, y, z, w], got {self.q!r}')
        norm = math.sqrt(sum(float(v) ** 2 for v in self.q))
        # float32 on the wire keeps |norm - 1| near 1e-7; anything past 1e-4 is a fault
        if abs(norm - 1.0) > 1e-4:
            raise LctFfError(f'attitude q must be a unit quaternion, got norm {norm:.9g}')

    def pack(self) -> bytes:
        return _PAYLOADS[MSG_ADCS_ATTITUDE].pack(*(float(v) for v in self.q))


@dataclass(frozen=True)
class FsmDac:
    """DAC command for the two FSM axes (after the host's hard limits) and the limit flags."""
    dac_x: float
    dac_y: float
    flags: int = 0

    def __post_init__(self):
        if not (math.isfinite(float(self.dac_x)) and math.isfinite(float(self.dac_y))):
            raise LctFfError(f'FSM DAC values must be finite, got ({self.dac_x!r}, '
                             f'{self.dac_y!r})')
        if not 0 <= int(self.flags) <= 255:
            raise LctFfError(f'flags must be a u8, got {self.flags!r}')

    def pack(self) -> bytes:
        return _PAYLOADS[MSG_FSM_DAC].pack(float(self.dac_x), float(self.dac_y),
                                           int(self.flags))


_MESSAGE_TYPES = {GyroSample: MSG_GYRO_SAMPLE, McuStatus: MSG_MCU_STATUS,
                  AdcsAttitude: MSG_ADCS_ATTITUDE, FsmDac: MSG_FSM_DAC}


def _unpack_payload(msg_id: int, payload: bytes):
    vals = _PAYLOADS[msg_id].unpack(payload)
    if msg_id == MSG_GYRO_SAMPLE:
        return GyroSample(counts=vals[0:3], temp_counts=vals[3], fs_sel=vals[4], flags=vals[5])
    if msg_id == MSG_MCU_STATUS:
        return McuStatus(*vals)
    if msg_id == MSG_ADCS_ATTITUDE:
        return AdcsAttitude(q=vals)
    return FsmDac(dac_x=vals[0], dac_y=vals[1], flags=vals[2])


@dataclass(frozen=True)
class Frame:
    """One decoded frame: header fields and the typed message."""
    msg_id: int
    seq: int
    t_mcu_us: int
    message: object
    version: int = WIRE_VERSION


# --------------------------------------------------------------------------------------------
# encode / decode one frame
# --------------------------------------------------------------------------------------------
def encode_body(message, seq: int, t_mcu_us: int) -> bytes:
    """Header + payload + CRC (before COBS) of ``message``."""
    try:
        msg_id = _MESSAGE_TYPES[type(message)]
    except KeyError:
        raise LctFfError(f'cannot encode {type(message).__name__}; expected one of '
                         f'{[t.__name__ for t in _MESSAGE_TYPES]}') from None
    seq = int(seq) & 0xFFFF                  # sequence and time wrap by design
    t_mcu_us = int(t_mcu_us) & 0xFFFFFFFF
    data = _HEADER.pack(WIRE_VERSION, msg_id, seq, t_mcu_us) + message.pack()
    return data + crc16_ccitt_false(data).to_bytes(2, 'big')


def encode_frame(message, seq: int, t_mcu_us: int) -> bytes:
    """The complete wire bytes of one frame: ``COBS(body) + b'\\x00'``."""
    return cobs.encode(encode_body(message, seq, t_mcu_us)) + DELIMITER


class FrameError(LctFfError):
    """A body that is not a valid v1 frame; ``kind`` names the counter it goes to."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def decode_body(body: bytes) -> Frame:
    """Parse a COBS-decoded body; raise :class:`FrameError` (with ``kind``) if invalid.

    Checks in order: minimum length, CRC, version, known message id, payload length.
    """
    if len(body) < HEADER_SIZE + CRC_SIZE:
        raise FrameError('truncated', f'frame body of {len(body)} bytes is shorter than the '
                                      f'{HEADER_SIZE + CRC_SIZE}-byte header + CRC')
    data, crc_rx = body[:-CRC_SIZE], int.from_bytes(body[-CRC_SIZE:], 'big')
    if crc16_ccitt_false(data) != crc_rx:
        raise FrameError('crc', 'CRC-16/CCITT-FALSE mismatch')
    version, msg_id, seq, t_mcu_us = _HEADER.unpack_from(data)
    if version != WIRE_VERSION:
        raise FrameError('version', f'wire version {version}, expected {WIRE_VERSION}')
    layout = _PAYLOADS.get(msg_id)
    if layout is None:
        raise FrameError('unknown_id', f'unknown message id 0x{msg_id:02x}')
    payload = data[HEADER_SIZE:]
    if len(payload) != layout.size:
        raise FrameError('length', f'{MSG_NAMES[msg_id]} payload of {len(payload)} bytes, '
                                   f'expected {layout.size}')
    try:
        message = _unpack_payload(msg_id, payload)
    except LctFfError as exc:   # e.g. a NaN quaternion that passed the CRC
        raise FrameError('invalid', str(exc)) from None
    return Frame(msg_id=msg_id, seq=seq, t_mcu_us=t_mcu_us, message=message, version=version)


def decode_frame(encoded: bytes) -> Frame:
    """Decode one COBS block (without the delimiter)."""
    try:
        body = cobs.decode(bytes(encoded))
    except cobs.DecodeError as exc:
        raise FrameError('cobs', f'COBS decode failed: {exc}') from None
    return decode_body(body)


# --------------------------------------------------------------------------------------------
# streaming decoder
# --------------------------------------------------------------------------------------------
ERROR_KINDS = ('cobs', 'crc', 'truncated', 'version', 'unknown_id', 'length', 'invalid',
               'oversize')


@dataclass
class DecoderStats:
    """Counters of a :class:`FrameDecoder` (monotonic; read by diagnostics)."""
    frames_ok: int = 0
    bytes_in: int = 0
    bytes_dropped: int = 0
    #: frames recovered from the tail of a block whose delimiter was lost
    recovered: int = 0
    errors: dict = field(default_factory=lambda: dict.fromkeys(ERROR_KINDS, 0))

    @property
    def frames_bad(self) -> int:
        return sum(self.errors.values())


class FrameDecoder:
    """Incremental decoder: feed arbitrary byte chunks, get the valid frames back.

    Invalid blocks are dropped and counted by kind (``stats.errors``), never raised. Because
    COBS guarantees that 0x00 only delimits, a corruption costs at most the frame it hits:

    - bit flips / bad CRC / truncation / garbage between delimiters: that block is dropped;
    - a lost or overwritten delimiter merges two blocks; the decoder then searches the merged
      block for a valid frame at its tail (the later frame), so the stream loses only the
      frame whose delimiter was hit;
    - a run of more than :data:`MAX_MERGED` bytes (two frames and the byte their delimiter
      became) without a delimiter is discarded (``oversize``) and decoding restarts at the
      next delimiter.
    """

    def __init__(self, max_encoded: int = MAX_ENCODED):
        self._buf = bytearray()
        self._max = int(max_encoded)
        self._hunting = False     # discarding an oversize run until the next delimiter
        self.stats = DecoderStats()

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect: the bytes before it are unrelated)."""
        if self._buf:
            self.stats.bytes_dropped += len(self._buf)
            self.stats.errors['truncated'] += 1
        self._buf.clear()
        self._hunting = False

    def feed(self, data: bytes) -> list[Frame]:
        """Consume ``data``; return the frames completed by it, in order."""
        out: list[Frame] = []
        self.stats.bytes_in += len(data)
        start = 0
        while start < len(data):
            end = data.find(DELIMITER, start)
            if end < 0:
                self._append(data[start:])
                break
            self._append(data[start:end])
            if self._hunting:
                self._hunting = False
            elif self._buf:
                frame = self._decode_block(bytes(self._buf))
                if frame is not None:
                    out.append(frame)
            self._buf.clear()
            start = end + 1
        return out

    def _append(self, chunk: bytes) -> None:
        if self._hunting:
            self.stats.bytes_dropped += len(chunk)
            return
        self._buf += chunk
        if len(self._buf) > 2 * self._max + 1:
            # longer than two frames merged by an overwritten delimiter (MAX_MERGED):
            # garbage, wait for a delimiter
            self.stats.errors['oversize'] += 1
            self.stats.bytes_dropped += len(self._buf)
            self._buf.clear()
            self._hunting = True

    def _decode_block(self, block: bytes) -> Frame | None:
        try:
            frame = decode_frame(block)
        except FrameError as exc:
            kind = exc.kind
        else:
            self.stats.frames_ok += 1
            return frame
        # lost delimiter: the later frame, complete, is the tail of the block; its COBS block
        # is MIN_ENCODED..MAX_ENCODED bytes long, so at most 8 suffixes need a CRC check
        n = len(block)
        for j in range(max(1, n - self._max), n - MIN_ENCODED + 1):
            try:
                frame = decode_frame(block[j:])
            except FrameError:
                continue
            self.stats.errors[kind] += 1          # the head of the block is lost
            self.stats.bytes_dropped += j
            self.stats.frames_ok += 1
            self.stats.recovered += 1
            return frame
        self.stats.errors[kind] += 1
        self.stats.bytes_dropped += len(block)
        return None


class SequenceTracker:
    """Counts frames missing from a 16-bit wrapping sequence (per message id).

    A duplicate or a frame older than the last one is a ``repeat`` and does not move the
    reference; :data:`RESYNC_AFTER` consecutive old frames mean the sender restarted its
    sequence (an MCU reset), and the tracker follows it.
    """

    RESYNC_AFTER = 3

    def __init__(self):
        self._last: dict[int, int] = {}
        self._backward: dict[int, int] = {}
        self.gaps = 0          # number of discontinuities
        self.missing = 0       # frames lost inside them
        self.repeats = 0       # duplicate or out-of-order frames
        self.resyncs = 0       # sequence restarts followed

    def update(self, msg_id: int, seq: int) -> int:
        """Register ``seq``; return how many frames were missed before it (0 when in order)."""
        last = self._last.get(msg_id)
        if last is None:
            self._last[msg_id] = seq
            return 0
        step = (seq - last) & 0xFFFF
        if step == 0 or step > 0x8000:
            self.repeats += 1
            self._backward[msg_id] = self._backward.get(msg_id, 0) + 1
            if self._backward[msg_id] >= self.RESYNC_AFTER:
                self.resyncs += 1
                self._last[msg_id] = seq
                self._backward[msg_id] = 0
            return 0
        self._backward[msg_id] = 0
        self._last[msg_id] = seq
        if step == 1:
            return 0
        self.gaps += 1
        self.missing += step - 1
        return step - 1

    def reset(self) -> None:
        self._last.clear()
        self._backward.clear()
