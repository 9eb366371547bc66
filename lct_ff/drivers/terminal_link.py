"""The serial link to the terminal's microcontroller (pyserial; wire format in :mod:`.frames`).

One :class:`TerminalLink` owns one port. With ``reader=True`` a background thread blocks on the
port, stamps every chunk with the host clock *when it arrives* (the receive time the clock
mapping of :mod:`.clock_sync` needs; polling from a timer would add up to a timer period of
unobservable delay), decodes frames and queues them; :meth:`TerminalLink.drain` hands them to the
caller (a node's timer). Writers (:meth:`TerminalLink.send`) may share the port from other
processes: a tty write of one frame is one ``write()`` call and is not interleaved, and a
writer-only link opens the device without flushing the reader's input (:class:`_RawWriter`).

Faults never raise out of the link: an unplugged or vanished port closes the handle, sets the
state to ``'disconnected'`` and reopens it with exponential backoff (0.1 s doubling to 5 s,
reset on success); frames sent while disconnected are dropped and counted. Every counter is in
:meth:`TerminalLink.stats`.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
import os
import termios
import threading
import time
import tty

import serial

from lct_ff.drivers import frames as fr
from lct_ff.errors import LctFfError
from lct_ff.realtime import PROCESS


@dataclass(frozen=True)
class Backoff:
    """Exponential reconnect backoff: ``initial_s * 2**k`` capped at ``max_s``."""
    initial_s: float = 0.1
    max_s: float = 5.0

    def __post_init__(self):
        if not (math.isfinite(self.initial_s) and self.initial_s > 0):
            raise LctFfError(f'backoff initial_s must be > 0 s, got {self.initial_s!r}')
        if not (math.isfinite(self.max_s) and self.max_s >= self.initial_s):
            raise LctFfError(f'backoff max_s must be >= initial_s ({self.initial_s}), '
                             f'got {self.max_s!r}')

    def delay_s(self, failures: int) -> float:
        """Wait before the next attempt after ``failures`` consecutive failures (>= 1)."""
        return min(self.max_s, self.initial_s * 2.0 ** max(0, failures - 1))


@dataclass(frozen=True)
class LinkConfig:
    """Serial settings of the terminal link.

    Parameters
    ----------
    port : str
        Device path, e.g. ``/dev/ttyACM0`` or a stable ``/dev/serial/by-id/...`` link (the
        emulator offers such a link to its pseudo-terminal).
    baudrate : int
        Line rate, bit/s (a USB CDC device ignores it; a real UART needs >= 230400 for
        1 kHz gyro frames: 24 bytes x 10 bits x 1000 /s = 240 kbit/s).
    read_timeout_s : float
        Longest a blocking read waits before the reader re-checks for shutdown, s.
    backoff : Backoff
        Reopen schedule after a failure.
    """
    port: str
    baudrate: int = 921600
    read_timeout_s: float = 0.05
    backoff: Backoff = Backoff()

    def __post_init__(self):
        if not isinstance(self.port, str) or not self.port:
            raise LctFfError(f'serial port must be a non-empty path, got {self.port!r}')
        if int(self.baudrate) != self.baudrate or self.baudrate <= 0:
            raise LctFfError(f'baudrate must be a positive integer, got {self.baudrate!r}')
        if not (math.isfinite(self.read_timeout_s) and 0 < self.read_timeout_s <= 1.0):
            raise LctFfError(f'read_timeout_s must be in (0, 1] s, got {self.read_timeout_s!r}')

    def frame_time_s(self, n_bytes: int) -> float:
        """Transmission time of ``n_bytes`` at the line rate (8N1: 10 bits per byte), s."""
        return 10.0 * n_bytes / self.baudrate


class _RawWriter:
    """Write side of a tty that leaves the input queue alone.

    pyserial's ``open`` flushes the input buffer (``tcflush``), which on a port shared with a
    reader in another process throws away bytes of the MCU stream the reader has not read yet.
    A writer opens the device itself, non-blocking, and puts it in raw 8N1 at the line rate
    with ``TCSANOW`` (no flush), the same settings pyserial gives the reader.
    """

    def __init__(self, port: str, baudrate: int):
        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            tty.setraw(self.fd, termios.TCSANOW)
            attrs = termios.tcgetattr(self.fd)
            speed = getattr(termios, f'B{int(baudrate)}', None)
            if speed is not None:
                attrs[4] = attrs[5] = speed
            attrs[2] |= termios.CLOCAL | termios.CREAD
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(self.fd)
            raise OSError(f'{port} is not a terminal device: {exc}') from None

    def write(self, data: bytes) -> int:
        return os.write(self.fd, data)

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class TerminalLink:
    """Serial link to the terminal MCU: decoded frames in, encoded frames out (thread-safe).

    Parameters
    ----------
    config : LinkConfig
    reader : bool
        Start a reader thread (the one process that consumes the MCU's stream); writers that
        only send set ``False``.
    clock : callable
        Host clock returning seconds; ``time.time`` (the clock ROS stamps use) by default.
    max_queue : int
        Frames kept for :meth:`drain`; the oldest are dropped (and counted) beyond it.
    """

    def __init__(self, config: LinkConfig, *, reader: bool = True, clock=time.time,
                 max_queue: int = 10000):
        self.config = config
        self._clock = clock
        self._lock = threading.Lock()          # serial handle + counters
        self._ser: serial.Serial | None = None
        self._failures = 0
        self._next_attempt = 0.0
        self._queue: deque = deque()
        self._max_queue = int(max_queue)
        self._stop = threading.Event()
        self._rx_event = threading.Event()      # set by the reader thread when frames land
        self.decoder = fr.FrameDecoder()
        self.sequence = fr.SequenceTracker()
        self._tx_seq: dict[int, int] = {}
        self._reader = bool(reader)
        self._counts = dict(opens=0, open_failures=0, disconnects=0, tx_frames=0,
                            tx_dropped=0, tx_full=0, rx_queue_dropped=0, internal_errors=0)
        self.last_error = ''
        self._thread = None
        if reader:
            self._thread = threading.Thread(target=self._run, name='terminal-link-rx',
                                            daemon=True)
            self._thread.start()

    # ---------------------------------------------------------------------------- state
    @property
    def connected(self) -> bool:
        return self._ser is not None

    @property
    def state(self) -> str:
        return 'connected' if self._ser is not None else 'disconnected'

    def stats(self) -> dict:
        """Counters for diagnostics (copies; safe to read from any thread)."""
        with self._lock:
            d = dict(self._counts)
            d.update(state=self.state, port=self.config.port, last_error=self.last_error,
                     rx_frames=self.decoder.stats.frames_ok,
                     rx_bad=self.decoder.stats.frames_bad,
                     rx_recovered=self.decoder.stats.recovered,
                     rx_bytes=self.decoder.stats.bytes_in,
                     rx_bytes_dropped=self.decoder.stats.bytes_dropped,
                     rx_errors=dict(self.decoder.stats.errors),
                     seq_gaps=self.sequence.gaps, seq_missing=self.sequence.missing,
                     seq_repeats=self.sequence.repeats)
        return d

    # ---------------------------------------------------------------------------- open/close
    def _try_open(self) -> bool:
        """Open the port if the backoff allows; True when open afterwards. Holds the lock."""
        if self._ser is not None:
            return True
        now = time.monotonic()
        if now < self._next_attempt:
            return False
        try:
            if self._reader:
                ser = serial.Serial(self.config.port, self.config.baudrate,
                                    timeout=self.config.read_timeout_s)
            else:
                ser = _RawWriter(self.config.port, self.config.baudrate)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._failures += 1
            self._counts['open_failures'] += 1
            self.last_error = f'open {self.config.port}: {exc}'
            self._next_attempt = now + self.config.backoff.delay_s(self._failures)
            return False
        self._ser = ser
        self._failures = 0
        self._counts['opens'] += 1
        self.decoder.reset()       # bytes from before the reconnect belong to nothing
        self.sequence.reset()
        return True

    def _drop_port(self, exc: Exception) -> None:
        """Close after an I/O failure and schedule the reopen. Holds the lock."""
        ser, self._ser = self._ser, None
        if ser is not None:
            self._counts['disconnects'] += 1
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
        self._failures += 1
        self.last_error = f'{self.config.port}: {exc}'
        self._next_attempt = time.monotonic() + self.config.backoff.delay_s(self._failures)

    def close(self) -> None:
        """Stop the reader and close the port (idempotent)."""
        self._stop.set()
        self._rx_event.set()                 # a consumer blocked in wait_rx returns
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            if self._ser is not None:
                try:
                    self._ser.close()
                except (serial.SerialException, OSError):
                    pass
                self._ser = None

    # ---------------------------------------------------------------------------- receive
    def _run(self) -> None:
        # it delivers the gyro frames: real-time in a process that asks for it (the serial
        # gyro_driver: lct_ff.realtime)
        PROCESS.adopt_current_thread('serial-reader')
        while not self._stop.is_set():
            try:
                self._step()
            except Exception as exc:  # noqa: BLE001 - the reader must outlive any fault
                with self._lock:
                    self._counts['internal_errors'] += 1
                    self._drop_port(exc)
                self._stop.wait(0.1)

    def _step(self) -> None:
        """One read of the reader thread (open with backoff, read, decode, queue)."""
        with self._lock:
            ok = self._try_open()
            ser = self._ser
            wait = max(0.0, self._next_attempt - time.monotonic())
        if not ok:
            self._stop.wait(min(wait, 0.5) if wait > 0 else 0.01)
            return
        try:
            data = ser.read(max(1, ser.in_waiting))
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial internals after a concurrent close
            with self._lock:
                if self._ser is ser:
                    self._drop_port(exc)
            return
        if not data:
            return
        t_rx = self._clock()
        with self._lock:
            got = self.decoder.feed(data)
            for frame in got:
                self.sequence.update(frame.msg_id, frame.seq)
                if len(self._queue) >= self._max_queue:
                    self._queue.popleft()
                    self._counts['rx_queue_dropped'] += 1
                self._queue.append((t_rx, frame))
        if got:
            self._rx_event.set()

    def wait_rx(self, timeout_s: float) -> bool:
        """Block until frames were queued since the last call (True) or ``timeout_s`` passes.

        For one consumer that then calls :meth:`drain`: the flag is cleared before the drain,
        so a frame queued in between sets it again and the next wait returns at once.
        """
        got = self._rx_event.wait(timeout_s)
        self._rx_event.clear()
        return got

    def drain(self) -> list[tuple[float, fr.Frame]]:
        """All frames received since the last call, as ``(t_rx_s, frame)`` in arrival order."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def wait_for(self, predicate, timeout_s: float) -> bool:
        """Poll ``predicate(self)`` every 10 ms until it is true or ``timeout_s`` passes."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.01)
        return bool(predicate(self))

    # ---------------------------------------------------------------------------- send
    def _write_nonblocking(self, data: bytes) -> int:
        """Write what fits now, never block: bytes written (0 when the buffer is full).

        pyserial opens POSIX ports with O_NONBLOCK but its ``write`` waits (or, with
        ``write_timeout=0``, spins) on a full buffer; a 200 Hz callback must do neither, so
        the descriptor is written directly.
        """
        fd = getattr(self._ser, 'fd', None)
        if fd is None:                       # non-POSIX pyserial backends
            return self._ser.write(data)
        try:
            return os.write(fd, data)
        except BlockingIOError:
            return 0

    def send(self, message, t_mcu_us: int = 0) -> bool:
        """Encode and write one frame; False (counted in ``tx_dropped``) when it cannot go out.

        ``t_mcu_us``: the MCU time at which the content is valid (see :mod:`.frames`).
        """
        msg_id = fr._MESSAGE_TYPES.get(type(message))
        if msg_id is None:
            raise LctFfError(f'cannot send {type(message).__name__} over the terminal link')
        with self._lock:
            seq = (self._tx_seq.get(msg_id, -1) + 1) & 0xFFFF
            wire = fr.encode_frame(message, seq, t_mcu_us)
            if not self._try_open():
                self._counts['tx_dropped'] += 1
                return False
            try:
                n = self._write_nonblocking(wire)
            except (serial.SerialException, OSError) as exc:
                self._drop_port(exc)
                self._counts['tx_dropped'] += 1
                return False
            if n != len(wire):
                # output buffer full (the MCU does not read): the frame is lost, not the device;
                # a partial frame is dropped by the receiver, which still gets the next one
                self._counts['tx_dropped'] += 1
                self._counts['tx_full'] += 1
                return False
            self._tx_seq[msg_id] = seq
            self._counts['tx_frames'] += 1
            return True
