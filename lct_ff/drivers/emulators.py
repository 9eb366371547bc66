"""Device emulators that speak the bench's real bytes: terminal MCU (pty) and hexapod (TCP).

- :class:`PtyPort` is a real pseudo-terminal pair standing in for the MCU's USB serial port.
  The slave is reachable through a stable symlink (like ``/dev/serial/by-id/...``), so
  :meth:`PtyPort.unplug` / :meth:`PtyPort.plug` can model pulling and re-inserting the cable:
  the master closes (the host's reads fail with EIO), a new pty appears behind the same path.
- :class:`TerminalEmulator` streams wire-format-v1 gyro frames (:mod:`.frames`) at the sensor
  rate from a simulated motion through the IAM-20380 sensor model
  (:class:`lct_ff.sim.gyro_model.GyroSensor`), stamped with a drifting MCU clock, and accepts
  the host's attitude and FSM frames (kept for inspection, acknowledged in 1 Hz status frames).
- :class:`HexapodEmulator` serves the XPS/HXP TCP API (:mod:`.hexapod`) on 127.0.0.1 from the
  same motion, with fault injection (error codes, slow replies, dropped connections).
- :class:`MotionTruth` is the shared motion: exact attitude truth on a fine grid
  (:func:`lct_ff.sim.truth.truth_from_motion`) against host time, so both emulators agree.

Emulators run in background threads; ``scripts/emulate_terminal.py`` and
``scripts/emulate_hexapod.py`` run them as processes.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import errno
import math
import os
from pathlib import Path
import socket
import threading
import time
import tty

import numpy as np

from lct_ff.core.quaternion import euler_321_from_quat
from lct_ff.drivers import frames as fr
from lct_ff.drivers import iam20380 as iam
from lct_ff.errors import LctFfError
from lct_ff.realtime import PROCESS
from lct_ff.sim import gyro_model
from lct_ff.sim.truth import truth_from_motion

LOCALHOST = '127.0.0.1'


# --------------------------------------------------------------------------------------------
# the shared motion
# --------------------------------------------------------------------------------------------
class MotionTruth:
    """Exact truth of a motion, indexed by host time ``t_host_s = t_epoch_s + t_scenario_s``.

    The attitude is integrated exactly on a uniform grid
    (:func:`lct_ff.sim.truth.truth_from_motion`) and interpolated between grid points by slerp
    (error ~ ``(|ω| dt)² / 8`` rad: 5e-9 rad at 0.2 rad/s on the default 1 ms grid), so a
    reading at an arbitrary instant is not biased by a hold.

    Parameters
    ----------
    motion : Motion
        Anything with ``omega_body_rad_s(t_s)`` (see :mod:`lct_ff.sim.scenario`).
    t_epoch_s : float
        Host time at which scenario time 0 happens.
    duration_s : float
        Scenario length; after it the attitude holds and the rate is zero.
    dt_s : float
        Truth grid step, s.
    """

    def __init__(self, motion, t_epoch_s: float | None, duration_s: float,
                 dt_s: float = 1e-3, q0=(0.0, 0.0, 0.0, 1.0)):
        # lazy: scipy is slow to import; only __init__() needs it
        from scipy.spatial.transform import Rotation, Slerp

        self.motion = motion
        self.t_epoch_s = None if t_epoch_s is None else float(t_epoch_s)
        self.duration_s = float(duration_s)
        self.truth = truth_from_motion(motion, duration_s, dt_s, q0=np.asarray(q0, float))
        self.dt_s = self.truth.dt_s
        self._t_end = float(self.truth.t_s[-1])
        # scipy's quaternions are the same four numbers (lct_ff.core.quaternion conventions)
        self._slerp = Slerp(self.truth.t_s, Rotation.from_quat(self.truth.q))

    def set_epoch(self, t_epoch_s: float) -> None:
        """Start the motion at host time ``t_epoch_s`` (until then: at rest in ``q0``)."""
        self.t_epoch_s = float(t_epoch_s)

    def _scenario_time(self, t_host_s) -> np.ndarray:
        t = np.asarray(t_host_s, float)
        if self.t_epoch_s is None:               # no epoch yet: always before the motion
            return np.full(t.shape, -1.0)
        return t - self.t_epoch_s

    def q_at(self, t_host_s) -> np.ndarray:
        """True attitude at host time(s) (held before the epoch and after the end)."""
        return self.q_at_scenario(self._scenario_time(t_host_s))

    def q_at_scenario(self, t_s) -> np.ndarray:
        """True attitude at scenario time(s) ``t_s`` (s since the epoch)."""
        return self._slerp(np.clip(np.asarray(t_s, float), 0.0, self._t_end)).as_quat()

    def omega_at(self, t_host_s) -> np.ndarray:
        """True body rate (rad/s) at host time(s); zero outside the scenario."""
        t = np.atleast_1d(self._scenario_time(t_host_s))
        inside = (t >= 0) & (t < self.duration_s)
        w = np.zeros((t.size, 3))
        if inside.any():
            w[inside] = self.motion.omega_body_rad_s(t[inside])
        return w

    def pose_at(self, t_host_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Hexapod pose ``(xyz_mm, uvw_deg)``: no translation, U, V, W = Eq 9's angles."""
        uvw = np.degrees(euler_321_from_quat(self.q_at(t_host_s)))
        return np.zeros(3), uvw


# --------------------------------------------------------------------------------------------
# pseudo-terminal
# --------------------------------------------------------------------------------------------
class PtyPort:
    """A pseudo-terminal behind a stable path; the emulator holds the master side.

    The slave is put in raw mode (no echo, no line editing, no CR/LF translation: the bytes
    are binary frames) and kept open by the emulator, so its master can be read before a host
    opens the port. Writes are non-blocking: when the host does not read and the pty buffer is
    full, bytes are dropped and counted, as a UART without flow control loses them.
    """

    def __init__(self, link_path: str | os.PathLike):
        self.link_path = Path(link_path)
        self._master: int | None = None
        self._slave: int | None = None
        self.slave_name = ''
        self.bytes_dropped = 0
        self.plugs = 0
        self._lock = threading.Lock()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        """Create a new pty and point the stable path at its slave."""
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self.slave_name = os.ttyname(slave)
            tmp = self.link_path.with_name(self.link_path.name + '.tmp')
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link_path)         # atomic: the path is never missing
            self._master, self._slave = master, slave
            self.plugs += 1

    def unplug(self) -> None:
        """Close the pty (the host side sees EIO/hang-up) and remove the stable path."""
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None
            try:
                self.link_path.unlink()
            except FileNotFoundError:
                pass

    def write(self, data: bytes) -> int:
        """Write what fits now; returns bytes written (0 when unplugged or full)."""
        with self._lock:
            if self._master is None:
                return 0
            try:
                n = os.write(self._master, data)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.EAGAIN):
                    raise
                n = 0
        self.bytes_dropped += len(data) - n
        return n

    def read(self, n: int = 4096) -> bytes:
        with self._lock:
            if self._master is None:
                return b''
            try:
                return os.read(self._master, n)
            except (BlockingIOError, OSError):
                return b''

    def fileno(self) -> int | None:
        return self._master


# --------------------------------------------------------------------------------------------
# terminal MCU emulator
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TerminalEmulatorConfig:
    """Settings of :class:`TerminalEmulator`.

    Parameters
    ----------
    rate_hz : float
        Gyro sample (= frame) rate.
    fs_sel : int
        IAM-20380 full-scale setting 0..3 (±250/500/1000/2000 dps).
    mcu_drift_ppm : float
        MCU crystal error: the MCU clock advances ``1 + ppm·1e-6`` s per host second.
    mcu_start_us : int
        MCU counter at host time ``t_start``; near 2**32 to exercise the wrap.
    temperature_c : float
        Die temperature reported (constant).
    corrupt_fraction : float
        Fraction of gyro frames with one bit flipped before sending (seeded).
    seed : int
        Seed of the sensor noise and the fault injection.
    chunk_s : float
        Sensor model chunk: the emulator simulates this much motion per step (s).
    sensor_dt_s : float
        Fine grid of the sensor dynamics (s); the sample period must be a multiple of it.
    history : int
        Samples and host frames kept for inspection (older ones are forgotten).
    gain_matrix, offset_rad_s : 9 and 3 floats
        The emulated gyro's as-built Eq 1 errors (row-major ``A``; ``o`` in rad/s): the bench
        passes the ``gyro_driver`` block's, so a static calibration fitted on that gyro fits
        this one too. Identity and zero by default.
    """
    rate_hz: float = 200.0
    fs_sel: int = 0
    mcu_drift_ppm: float = 40.0
    mcu_start_us: int = 1_000_000
    temperature_c: float = 25.0
    corrupt_fraction: float = 0.0
    seed: int = 0
    chunk_s: float = 0.05
    sensor_dt_s: float = 1e-4
    history: int = 200_000
    gain_matrix: tuple = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    offset_rad_s: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 8000.0):
            raise LctFfError(f'rate_hz must be in [1, 8000] Hz, got {self.rate_hz!r}')
        if self.fs_sel not in (0, 1, 2, 3):
            raise LctFfError(f'fs_sel must be 0..3, got {self.fs_sel!r}')
        if not (math.isfinite(self.mcu_drift_ppm) and abs(self.mcu_drift_ppm) < 1e4):
            raise LctFfError(f'mcu_drift_ppm must be finite and < 1e4, '
                             f'got {self.mcu_drift_ppm!r}')
        ratio = 1.0 / (self.rate_hz * self.sensor_dt_s)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise LctFfError(f'sensor_dt_s ({self.sensor_dt_s} s) must divide the sample '
                             f'period (1/{self.rate_hz} s)')
        if not 0.0 <= self.corrupt_fraction <= 1.0:
            raise LctFfError(f'corrupt_fraction must be in [0, 1], '
                             f'got {self.corrupt_fraction!r}')


class TerminalEmulator:
    """The terminal's microcontroller on a pseudo-terminal (see the module docstring).

    Parameters
    ----------
    link_path : path
        Stable path of the emulated serial port (a symlink to the current pty slave).
    truth : MotionTruth
        The motion the terminal experiences.
    config : TerminalEmulatorConfig
    sensor : object, optional
        Gyro model with ``step(t_chunk_s, omega_true_chunk, temperature_c) -> (t, omega)``;
        by default :class:`lct_ff.sim.gyro_model.GyroSensor` at ``rate_hz``, seeded.
    clock : callable
        Host clock (``time.time``).
    """

    def __init__(self, link_path, truth: MotionTruth,
                 config: TerminalEmulatorConfig = TerminalEmulatorConfig(), *, sensor=None,
                 clock=time.time):
        self.config = config
        self.truth = truth
        self.port = PtyPort(link_path)
        self._clock = clock
        self._rng = np.random.default_rng(config.seed)
        self._sensor_rng = np.random.default_rng(config.seed)
        self.sensor_is_default = sensor is None
        self.sensor = self._make_sensor() if sensor is None else sensor
        self.decoder = fr.FrameDecoder()
        self.rx_sequence = fr.SequenceTracker()
        self._seq = 0
        self._status_seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.t_start_s = math.nan
        self.sent = 0
        self.corrupted = 0
        # bounded histories (the script may run for hours); counters are totals
        hist = int(config.history)
        #: host frames received: (host receive time, Frame)
        self.attitudes: deque = deque(maxlen=hist)
        self.fsm_commands: deque = deque(maxlen=hist)
        self.n_attitudes = 0
        self.n_fsm = 0
        #: recent gyro samples sent: (t_host_true_s, t_mcu_us_unwrapped, omega_meas_rad_s)
        self.samples_sent: deque = deque(maxlen=hist)
        #: host time each sample's frame was written minus its sample time (s)
        self.write_lateness_s: deque = deque(maxlen=hist)

    # ------------------------------------------------------------------ clock
    def mcu_time_us(self, t_host_s: float) -> int:
        """The MCU counter (unwrapped) at host time ``t_host_s``."""
        return int(round(self.config.mcu_start_us
                         + (t_host_s - self.t_start_s) * 1e6
                         * (1.0 + self.config.mcu_drift_ppm * 1e-6)))

    # ------------------------------------------------------------------ run
    def start(self, t_start_s: float | None = None) -> TerminalEmulator:
        """Plug the port and start streaming; scenario time follows ``truth``'s epoch."""
        self.t_start_s = self._clock() if t_start_s is None else float(t_start_s)
        self.port.plug()
        self._thread = threading.Thread(target=self._run, name='terminal-emulator',
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.port.unplug()

    def unplug(self) -> None:
        self.port.unplug()

    def replug(self) -> None:
        self.port.plug()

    def _make_sensor(self):
        # band-limited noise held for one sample period (the paper's Ts = 5 ms at 200 Hz)
        gcfg = gyro_model.GyroModelConfig(sample_rate_hz=self.config.rate_hz,
                                          noise_ts_s=1.0 / self.config.rate_hz,
                                          gain_matrix=np.reshape(self.config.gain_matrix,
                                                                 (3, 3)),
                                          offset_rad_s=tuple(self.config.offset_rad_s),
                                          full_scale_dps=gyro_model.FS_SEL_DPS[
                                              self.config.fs_sel])
        return gyro_model.GyroSensor(gcfg, self._sensor_rng)

    def _run(self) -> None:
        # the MCU's sampling clock: real-time when the process asks for it (lct_ff.realtime)
        PROCESS.adopt_current_thread('terminal-emulator')
        cfg = self.config
        dt = cfg.sensor_dt_s
        n_chunk = max(2, int(round(cfg.chunk_s / dt)))
        # the sensor's time origin: the epoch when known, else a whole millisecond now; the
        # fine-grid index k counts from it, so chunks continue the grid exactly
        grid_t0 = (self.truth.t_epoch_s if self.truth.t_epoch_s is not None
                   else math.ceil(self.t_start_s * 1000.0) / 1000.0)
        on_epoch_grid = self.truth.t_epoch_s is not None
        k_sim = math.ceil((self.t_start_s - grid_t0) / dt - 1e-9)
        pending: deque = deque()              # (t_host, omega_meas) not yet sent
        last_sent = -math.inf
        next_status = self.t_start_s + 1.0
        while not self._stop.is_set():
            now = self._clock()
            epoch = self.truth.t_epoch_s
            # the bench has fixed its epoch: keep streaming on the old grid up to it, then
            # sample on the epoch's grid (a fresh sensor model, at rest as before), like the
            # simulated gyro does; a gap in the stream would look like one huge time step
            k_epoch = (None if on_epoch_grid or epoch is None
                       else math.floor((epoch - grid_t0) / dt + 1e-9))
            if k_epoch is not None and k_sim >= k_epoch:
                while pending and pending[-1][0] >= epoch:
                    pending.pop()
                if self.sensor_is_default:
                    self.sensor = self._make_sensor()
                grid_t0, on_epoch_grid, k_epoch = epoch, True, None
                k_sim = max(0, math.ceil((max(now, last_sent) - epoch) / dt - 1e-9))
            # simulate ahead in chunks so that samples exist before they are due
            while grid_t0 + k_sim * dt < now + cfg.chunk_s:
                n = n_chunk if k_epoch is None else min(n_chunk, k_epoch - k_sim)
                if n < 1 or (n < 2 and k_sim == 0):
                    break                         # the epoch's grid takes over next pass
                t_rel = (k_sim + np.arange(n)) * dt
                w = self.truth.omega_at(grid_t0 + t_rel)
                ts, wm = self.sensor.step(t_rel, w, temperature_c=cfg.temperature_c)
                for t, x in zip(np.asarray(ts) + grid_t0, np.asarray(wm)):
                    if t > last_sent and (epoch is None or on_epoch_grid or t < epoch):
                        pending.append((t, x))
                k_sim += n
            due = []
            while pending and pending[0][0] <= now:
                due.append(pending.popleft())
            if due:
                last_sent = due[-1][0]
                self._send_samples(due)
            if now >= next_status:
                next_status += 1.0
                self._send_status(now)
            self._receive(now)
            nxt = pending[0][0] if pending else now + 0.001
            self._stop.wait(max(0.0, min(nxt - self._clock(), 0.005)))

    def _send_samples(self, due) -> None:
        cfg = self.config
        out = bytearray()
        for t_host, w in due:
            # the emulated sensor's own scaling (lct_ff.sim.gyro_model), not the driver's
            counts = gyro_model.counts_from_rate(w, gyro_model.FS_SEL_DPS[cfg.fs_sel])
            temp = iam.temp_counts_from_c(cfg.temperature_c)
            t_mcu = self.mcu_time_us(t_host)
            msg = fr.GyroSample(counts=tuple(int(c) for c in counts), temp_counts=int(temp),
                                fs_sel=cfg.fs_sel)
            wire = fr.encode_frame(msg, self._seq, t_mcu)
            if cfg.corrupt_fraction and self._rng.random() < cfg.corrupt_fraction:
                b = bytearray(wire)
                pos = int(self._rng.integers(0, len(b) - 1))    # never the delimiter
                b[pos] ^= 1 << int(self._rng.integers(0, 8))
                wire = bytes(b)
                self.corrupted += 1
            out += wire
            with self._lock:
                self.samples_sent.append((t_host, t_mcu, np.array(w, float)))
            self._seq = (self._seq + 1) & 0xFFFF
            self.sent += 1
        self.port.write(bytes(out))
        t_w = self._clock()
        with self._lock:
            self.write_lateness_s.extend(t_w - t for t, _ in due)

    def _send_status(self, now: float) -> None:
        st = self.decoder.stats
        last_a = self.attitudes[-1][1].seq if self.attitudes else 0
        last_f = self.fsm_commands[-1][1].seq if self.fsm_commands else 0
        msg = fr.McuStatus(rx_ok=st.frames_ok, rx_bad=st.frames_bad, last_adcs_seq=last_a,
                           last_fsm_seq=last_f)
        self.port.write(fr.encode_frame(msg, self._status_seq, self.mcu_time_us(now)))
        self._status_seq = (self._status_seq + 1) & 0xFFFF

    def _receive(self, now: float) -> None:
        while True:
            data = self.port.read()
            if not data:
                return
            for frame in self.decoder.feed(data):
                self.rx_sequence.update(frame.msg_id, frame.seq)
                with self._lock:
                    if frame.msg_id == fr.MSG_ADCS_ATTITUDE:
                        self.attitudes.append((now, frame))
                        self.n_attitudes += 1
                    elif frame.msg_id == fr.MSG_FSM_DAC:
                        self.fsm_commands.append((now, frame))
                        self.n_fsm += 1

    def snapshot(self) -> dict:
        """Copies of what the emulator sent and received (thread-safe)."""
        with self._lock:
            return dict(samples_sent=list(self.samples_sent), attitudes=list(self.attitudes),
                        write_lateness_s=list(self.write_lateness_s),
                        fsm_commands=list(self.fsm_commands), sent=self.sent,
                        n_attitudes=self.n_attitudes, n_fsm=self.n_fsm,
                        corrupted=self.corrupted,
                        rx_bad=self.decoder.stats.frames_bad)


# --------------------------------------------------------------------------------------------
# hexapod controller emulator
# --------------------------------------------------------------------------------------------
class HexapodEmulator:
    """XPS/HXP controller emulator: the TCP ASCII API on 127.0.0.1, pose from a motion.

    Parameters
    ----------
    pose_fn : callable
        ``pose_fn(t_host_s) -> (xyz_mm (3,), uvw_deg (3,))``, e.g. :meth:`MotionTruth.pose_at`.
    port : int
        TCP port; 0 picks a free ephemeral port (read :attr:`port` after :meth:`start`).
    group : str
        Name of the hexapod group.

    Fault injection (set attributes at any time): ``force_error`` (an error code returned by the
    next ``force_error_count`` calls), ``reply_delay_s`` (every reply waits this long),
    ``drop_next`` (close the connection instead of answering the next call).
    """

    def __init__(self, pose_fn, *, port: int = 0, group: str = 'HEXAPOD', clock=time.time):
        self.pose_fn = pose_fn
        self.group = group
        self._requested_port = int(port)
        self.port = 0
        self._clock = clock
        self._srv: socket.socket | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self.force_error: int | None = None
        self.force_error_count = 0
        self.reply_delay_s = 0.0
        self.drop_next = False
        self.calls = 0
        self.connections = 0

    def start(self) -> HexapodEmulator:
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind((LOCALHOST, self._requested_port or self.port))   # 127.0.0.1 only, always
        srv.listen(4)
        srv.settimeout(0.1)
        self._srv = srv
        self.port = srv.getsockname()[1]
        self._stop.clear()
        t = threading.Thread(target=self._accept, name='hexapod-emulator', daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def stop(self) -> None:
        """Close the server and every connection (clients see a dropped connection)."""
        self._stop.set()
        if self._srv is not None:
            self._srv.close()
            self._srv = None
        with self._lock:
            for c in self._conns:
                try:
                    c.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                c.close()
            self._conns.clear()
        for t in self._threads:
            t.join(timeout=2.0)
        self._threads.clear()

    def restart(self) -> None:
        """Stop, then listen again on the same port (a controller reboot)."""
        self.stop()
        self.start()

    def _accept(self) -> None:
        PROCESS.adopt_current_thread('hexapod')     # Python code 10 times a second
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.1)
            with self._lock:
                self._conns.append(conn)
                self.connections += 1
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            t.start()
            self._threads.append(t)

    def _serve(self, conn: socket.socket) -> None:
        PROCESS.adopt_current_thread('hexapod')     # its replies stamp the ADCS readings
        buf = b''
        try:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(4096)
                except TimeoutError:
                    continue
                if not chunk:
                    return
                buf += chunk
                while b')' in buf:
                    end = buf.index(b')') + 1
                    cmd, buf = buf[:end].decode('ascii', 'replace').strip(), buf[end:]
                    if self.drop_next:
                        self.drop_next = False
                        conn.shutdown(socket.SHUT_RDWR)
                        return
                    reply = self.handle(cmd)
                    if self.reply_delay_s > 0 and self._stop.wait(self.reply_delay_s):
                        return
                    conn.sendall(reply.encode('ascii'))
        except OSError:
            return
        finally:
            with self._lock:
                if conn in self._conns:
                    self._conns.remove(conn)
            conn.close()

    def handle(self, cmd: str) -> str:
        """The reply text to one function call."""
        self.calls += 1
        if self.force_error is not None and self.force_error_count > 0:
            self.force_error_count -= 1
            return f'{int(self.force_error)},EndOfAPI'
        name, _, rest = cmd.partition('(')
        args = [a.strip() for a in rest.rstrip(')').split(',')] if rest.rstrip(')') else []
        name = name.strip()
        if name == 'GroupPositionCurrentGet':
            if len(args) != 7:
                return '-9,EndOfAPI'
            if args[0] != self.group:
                return '-19,EndOfAPI'
            if any(a != 'double *' for a in args[1:]):
                return '-7,EndOfAPI'
            xyz, uvw = self.pose_fn(self._clock())
            vals = [*np.asarray(xyz, float).ravel(), *np.asarray(uvw, float).ravel()]
            return '0,' + ','.join(f'{v:.9f}' for v in vals) + ',EndOfAPI'
        if name == 'GroupStatusGet':
            if len(args) != 2 or args[0] != self.group:
                return '-19,EndOfAPI'
            return '0,12,EndOfAPI'                 # 12: ready state from homing
        if name == 'FirmwareVersionGet':
            return '0,HXP emulator (lct_ff),EndOfAPI'
        if name == 'ErrorStringGet':
            # lazy: lct_ff.drivers.hexapod loads pyserial at import; only handle() needs it
            from lct_ff.drivers.hexapod import XPS_ERRORS
            try:
                code = int(args[0])
            except (ValueError, IndexError):
                return '-7,EndOfAPI'
            return f'0,{XPS_ERRORS.get(code, "unknown error code")},EndOfAPI'
        return '-4,EndOfAPI'
