"""Hardware backends the nodes plug in: serial gyro, hexapod ADCS source, serial FSM output.

The nodes (``lct_ff/nodes``) stay thin: they own parameters, topics and timers and call

- :class:`SerialGyroBackend` (``gyro_driver``, ``backend: serial``): ``poll(now_s)`` returns the
  gyro samples received since the last call, each with its sample time mapped from the MCU
  clock to host time (:mod:`.clock_sync`), the rate in rad/s (sensor axes) and the die
  temperature in °C;
- :class:`HexapodAdcsBackend` (``adcs_source``, ``backend: hexapod``): polls the hexapod
  controller (:mod:`.hexapod`) in its own thread at ``poll_rate_hz`` and returns truth samples
  (every reading) and ADCS samples (one per ``1 / adcs_rate_hz``), forwarding each ADCS
  attitude to the terminal over the serial link as the paper's bench does;
- :class:`SerialFsmOutput` (``fsm_commander``, ``output: serial``): DAC codes to the terminal,
  clamped to the DAC range again right before the wire (the limits hold whatever arrives; a
  non-finite command is replaced by the last good one and flagged).

No backend raises on a device fault: they count, report through :meth:`diagnostics` and
reconnect with backoff. This module imports no ROS; the node-side factories receive the node
only to declare their parameters.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
import threading
import time

import numpy as np

from lct_ff.drivers import frames as fr
from lct_ff.drivers.clock_sync import ClockSync, ClockSyncConfig, McuClockUnwrapper
from lct_ff.drivers.hexapod import HexapodClient, HexapodConfig
from lct_ff.drivers.iam20380 import (
    check_full_scale,
    rate_rad_s_from_counts,
    temperature_c_from_counts,
)
from lct_ff.drivers.terminal_link import LinkConfig, TerminalLink
from lct_ff.errors import LctFfError
from lct_ff.realtime import PROCESS


@dataclass(frozen=True)
class GyroReading:
    """One gyro sample as a node publishes it.

    ``t_s``: host time of the sample (MCU stamp mapped to host time); ``omega_sensor_rad_s``
    (3,) in the sensor frame; ``temperature_c``; ``seq`` the frame's sequence number.
    """
    t_s: float
    omega_sensor_rad_s: np.ndarray
    temperature_c: float
    seq: int
    fs_sel: int
    #: the frame's own status bits (:data:`lct_ff.drivers.frames.GYRO_FLAG_FIFO_OVERFLOW`)
    flags: int = 0


class SerialGyroBackend:
    """Gyro samples from the terminal over the serial link (the ``serial`` gyro backend).

    Parameters
    ----------
    link_config : LinkConfig
        The port (reader side: this backend consumes the MCU's stream).
    clock_config : ClockSyncConfig, optional
        Clock mapping settings; by default ``min_latency_s`` is the transmission time of one
        gyro frame at the configured baud rate.
    link : TerminalLink, optional
        An existing link (tests); otherwise one is opened.
    started_at_s : float, optional
        Host time the consumer started (s; or call :meth:`start` later). Samples taken before
        it were queued in the link before anyone listened (the link reads from the moment it
        opens): discarded and counted (``discarded_before_start``).
    max_sample_age_s : float, optional
        A sample older than this (s, host clock) when it is released is discarded and counted
        (``discarded_stale``): the burst after a stall, and the samples held while the clock
        mapping settles. Processing them would only produce commands from old data (the
        ``fsm_commander`` withholds those too, but the backlog would delay the live samples
        behind it). None: keep every sample.
    full_scale_dps : int, optional
        The full-scale range the gyro is configured for. A frame whose ``FS_SEL`` reports
        another range is dropped and counted (``fs_mismatch``), and :attr:`fs_error` says
        which (never a silently mis-scaled rate). None: any range, scaled by its ``FS_SEL``.
    """

    GYRO_FRAME_BYTES = fr.HEADER_SIZE + 10 + fr.CRC_SIZE + 2      # COBS overhead + delimiter

    def __init__(self, link_config: LinkConfig, clock_config: ClockSyncConfig | None = None,
                 *, link: TerminalLink | None = None, started_at_s: float | None = None,
                 max_sample_age_s: float | None = None, full_scale_dps: int | None = None):
        if clock_config is None:
            clock_config = ClockSyncConfig(
                min_latency_s=link_config.frame_time_s(self.GYRO_FRAME_BYTES))
        self.link = link if link is not None else TerminalLink(link_config, reader=True)
        self.clock = ClockSync(clock_config)
        self.unwrap = McuClockUnwrapper()
        self.status: fr.McuStatus | None = None
        self.samples = 0
        self.mcu_restarts = 0
        self.held_dropped = 0
        self._held: list = []
        self._last_opens = 0
        self.started_at_s = started_at_s
        self.full_scale_dps = None if full_scale_dps is None else int(full_scale_dps)
        self.fs_mismatch = 0
        self.fs_error = ''
        if max_sample_age_s is not None and not (math.isfinite(max_sample_age_s)
                                                 and max_sample_age_s > 0):
            raise LctFfError(f'max_sample_age_s must be a positive number of seconds or None, '
                             f'got {max_sample_age_s!r}')
        self.max_sample_age_s = max_sample_age_s
        self.discarded_before_start = 0
        self.discarded_stale = 0

    def poll(self, now_s: float | None = None) -> list[GyroReading]:
        """Samples received since the last call, oldest first (``now_s``: host time, s, for
        ``max_sample_age_s``; the current time when None).

        After start-up and after every reconnect or MCU restart, samples are held until the
        clock mapping has one complete bin (``bin_s``, 1 s): the offset found from the first few
        samples alone could drop by milliseconds as lower delays turn up, and stamps must not
        step backwards. The held samples are then released with the settled mapping.
        """
        opens = self.link.stats()['opens']
        if opens != self._last_opens:
            # a reconnect may be a different or restarted device: start the mapping afresh
            self._last_opens = opens
            self._restart_mapping()
        for t_rx, frame in self.link.drain():
            t_us, restarted = self.unwrap.unwrap(frame.t_mcu_us)
            if restarted:
                self.mcu_restarts += 1
                self._restart_mapping()
            t_mcu_s = t_us * 1e-6
            if frame.msg_id == fr.MSG_MCU_STATUS:
                self.status = frame.message
            elif frame.msg_id == fr.MSG_GYRO_SAMPLE:
                self.clock.observe(t_mcu_s, t_rx)
                self._held.append((t_mcu_s, frame))
        if not self.clock.settled:
            return []
        out = []
        for t_mcu_s, frame in self._held:
            msg = frame.message
            if self.full_scale_dps is not None:
                try:
                    check_full_scale(self.full_scale_dps, msg.fs_sel)
                except LctFfError as exc:
                    self.fs_mismatch += 1
                    self.fs_error = str(exc)
                    continue
            out.append(GyroReading(
                t_s=self.clock.to_host(t_mcu_s),
                omega_sensor_rad_s=rate_rad_s_from_counts(msg.counts, msg.fs_sel),
                temperature_c=float(temperature_c_from_counts(msg.temp_counts)),
                seq=frame.seq, fs_sel=msg.fs_sel, flags=msg.flags))
        self._held.clear()
        out = self._discard_old(out, time.time() if now_s is None else now_s)
        self.samples += len(out)
        return out

    def wait_for_data(self, timeout_s: float) -> bool:
        """Block until the link received frames (True) or ``timeout_s`` (s) passes; then
        :meth:`poll`. Lets a consumer publish each sample as it lands instead of on a timer
        whose phase is unrelated to the MCU's sampling."""
        return self.link.wait_rx(timeout_s)

    def start(self, now_s: float) -> None:
        """The consumer starts now (host time, s): samples taken before are discarded."""
        self.started_at_s = float(now_s)

    def _discard_old(self, readings: list, now_s: float) -> list:
        """Drop (and count) samples queued before the start and samples too old to use."""
        if self.started_at_s is None and self.max_sample_age_s is None:
            return readings
        keep = []
        for r in readings:
            if self.started_at_s is not None and r.t_s < self.started_at_s:
                self.discarded_before_start += 1
            elif self.max_sample_age_s is not None and now_s - r.t_s > self.max_sample_age_s:
                self.discarded_stale += 1
            else:
                keep.append(r)
        return keep

    def _restart_mapping(self) -> None:
        self.clock.reset()
        self.unwrap = McuClockUnwrapper()
        self.held_dropped += len(self._held)
        self._held.clear()

    def diagnostics(self) -> dict:
        d = self.link.stats()
        d.update(samples=self.samples, mcu_restarts=self.mcu_restarts,
                 clock_settled=self.clock.settled, held_dropped=self.held_dropped,
                 discarded_before_start=self.discarded_before_start,
                 discarded_stale=self.discarded_stale,
                 clock_drift_ppm=self.clock.drift_ppm if self.clock.synced else math.nan,
                 clock_refits=self.clock.refits, mcu_wraps=self.unwrap.wraps,
                 fs_mismatch=self.fs_mismatch)
        if self.status is not None:
            d.update(mcu_rx_ok=self.status.rx_ok, mcu_rx_bad=self.status.rx_bad)
        return d

    def close(self) -> None:
        self.link.close()


@dataclass(frozen=True)
class AttitudeReading:
    """One hexapod attitude: ``t_s`` host time, ``q`` [x, y, z, w], ``is_adcs`` for 1 Hz ones."""
    t_s: float
    q: np.ndarray
    is_adcs: bool


class HexapodAdcsBackend:
    """ADCS and truth attitudes from the hexapod controller (the ``hexapod`` ADCS backend).

    Parameters
    ----------
    config : HexapodConfig
    poll_rate_hz : float
        Pose readings per second (truth rate); the controller answers in ~1 ms on a LAN.
    adcs_rate_hz : float
        ADCS update rate (1 Hz in the paper): the first reading at or after each multiple of
        ``1 / adcs_rate_hz`` s of host time is also an ADCS sample.
    forward_link : LinkConfig, optional
        When given, each ADCS attitude is also sent to the terminal (writer-side link).
    max_round_trip_s : float
        A reading whose request-to-reply time exceeds this is dropped (counted in
        ``late_readings``): its stamp, the midpoint of request and reply, is uncertain by half
        the round trip, which at 0.2 rad/s and 50 ms would be a 0.3 deg error in the truth.
    adcs_max_round_trip_s : float
        The ADCS sample of a period is the first reading of the period with a round trip at
        most this long (later readings of the period are tried when the first ones are slow):
        every propagation interval starts from it, so its stamp error matters most.
    """

    def __init__(self, config: HexapodConfig, poll_rate_hz: float = 50.0,
                 adcs_rate_hz: float = 1.0, forward_link: LinkConfig | None = None, *,
                 max_round_trip_s: float = 0.01, adcs_max_round_trip_s: float = 0.002,
                 clock=time.time, max_queue: int = 10000):
        if not (math.isfinite(poll_rate_hz) and 0 < poll_rate_hz <= 1000):
            raise LctFfError(f'poll_rate_hz must be in (0, 1000], got {poll_rate_hz!r}')
        if not (math.isfinite(adcs_rate_hz) and 0 < adcs_rate_hz <= poll_rate_hz):
            raise LctFfError(f'adcs_rate_hz must be in (0, poll_rate_hz], '
                             f'got {adcs_rate_hz!r}')
        if not (math.isfinite(max_round_trip_s) and max_round_trip_s > 0):
            raise LctFfError(f'max_round_trip_s must be > 0 s, got {max_round_trip_s!r}')
        self.max_round_trip_s = float(max_round_trip_s)
        if not (math.isfinite(adcs_max_round_trip_s) and adcs_max_round_trip_s > 0):
            raise LctFfError(f'adcs_max_round_trip_s must be > 0 s, '
                             f'got {adcs_max_round_trip_s!r}')
        self.adcs_max_round_trip_s = float(adcs_max_round_trip_s)
        self.late_readings = 0
        self.internal_errors = 0
        self.client = HexapodClient(config, clock=clock)
        self.poll_period_s = 1.0 / poll_rate_hz
        self.adcs_period_s = 1.0 / adcs_rate_hz
        self._clock = clock
        self.forward = (TerminalLink(forward_link, reader=False, clock=clock)
                        if forward_link is not None else None)
        self._queue: deque = deque(maxlen=int(max_queue))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._next_adcs_k: int | None = None
        self.readings = 0
        self.errors = 0
        self.adcs_sent = 0
        self._thread = threading.Thread(target=self._run, name='hexapod-poller', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        # its request/reply midpoint stamps the ADCS reading: real-time in a process that
        # asks for it (adcs_source's thread_priority: lct_ff.realtime)
        PROCESS.adopt_current_thread('hexapod-poller')
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                sample = self.client.position_current()
            except Exception as exc:  # noqa: BLE001 - the poller must outlive any fault
                self.internal_errors += 1
                self.client.last_error = f'internal error: {exc!r}'
                self.client.close()
                self._stop.wait(0.1)
                continue
            if not sample.ok:
                self.errors += 1
            elif sample.round_trip_s > self.max_round_trip_s:
                self.late_readings += 1
            else:
                self._accept(sample)
            next_t += self.poll_period_s
            delay = next_t - time.monotonic()
            if delay < 0:                  # overran (timeouts): do not try to catch up
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    def _accept(self, sample) -> None:
        k = math.floor(sample.t_s / self.adcs_period_s)
        is_adcs = ((self._next_adcs_k is None or k >= self._next_adcs_k)
                   and sample.round_trip_s <= self.adcs_max_round_trip_s)
        if is_adcs:
            self._next_adcs_k = k + 1
            if self.forward is not None:
                self.forward.send(fr.AdcsAttitude(tuple(float(v) for v in sample.q)))
                self.adcs_sent += 1
        with self._lock:
            self._queue.append(AttitudeReading(sample.t_s, sample.q, is_adcs))
            self.readings += 1

    def poll(self, now_s: float | None = None) -> list[AttitudeReading]:
        """Readings since the last call, oldest first."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    def diagnostics(self) -> dict:
        d = {f'hexapod/{k}': v for k, v in self.client.counts.items()}
        d.update(readings=self.readings, errors=self.errors, adcs_forwarded=self.adcs_sent,
                 late_readings=self.late_readings, internal_errors=self.internal_errors,
                 connected=self.client.connected, last_error=self.client.last_error)
        if self.forward is not None:
            d.update({f'serial/{k}': v for k, v in self.forward.stats().items()
                      if not isinstance(v, dict)})
        return d

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0 + self.client.config.timeout_s)
        self.client.close()
        if self.forward is not None:
            self.forward.close()


class SerialFsmOutput:
    """FSM DAC codes to the terminal (``fsm_commander`` output ``serial``).

    ``send(t_ns, dac, limits)`` is the node's output hook. The codes are clamped to
    ``[dac_min, dac_max]`` here too (the last step before the wire: a bug upstream cannot
    drive the mirror out of range); a non-finite code is replaced by the last code sent (the
    range centre before any) and flagged ``FSM_FLAG_SAFE_HOLD``.
    """

    def __init__(self, link_config: LinkConfig, dac_min: float = 0.0, dac_max: float = 65535.0,
                 *, link: TerminalLink | None = None):
        lo, hi = float(dac_min), float(dac_max)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise LctFfError(f'DAC range must be finite with dac_min < dac_max, '
                             f'got [{dac_min!r}, {dac_max!r}]')
        self.dac_min, self.dac_max = lo, hi
        self.link = link if link is not None else TerminalLink(link_config, reader=False)
        self._last = np.full(2, 0.5 * (lo + hi))
        self.sent = 0
        self.clamped = 0
        self.held = 0

    def command(self, dac) -> tuple[np.ndarray, int]:
        """The codes that will go out for a requested ``dac`` (2,) and their flags."""
        req = np.asarray(dac, dtype=float).ravel()
        flags = 0
        if req.size < 2 or not np.all(np.isfinite(req[:2])):
            self.held += 1
            return self._last.copy(), fr.FSM_FLAG_SAFE_HOLD
        req = req[:2]
        out = np.clip(req, self.dac_min, self.dac_max)
        if np.any(out != req):
            self.clamped += 1
        # an axis at a range end is saturated, whether clamped here or upstream
        if out[0] in (self.dac_min, self.dac_max):
            flags |= fr.FSM_FLAG_SAT_X
        if out[1] in (self.dac_min, self.dac_max):
            flags |= fr.FSM_FLAG_SAT_Y
        return out, flags

    def send(self, t_ns: int, dac, limits=0) -> bool:
        """The output hook of ``fsm_commander``; ``t_ns`` and ``limits`` are informational."""
        out, flags = self.command(dac)
        self._last = out
        ok = self.link.send(fr.FsmDac(float(out[0]), float(out[1]), flags))
        self.sent += int(ok)
        return ok

    def diagnostics(self) -> dict:
        d = {k: v for k, v in self.link.stats().items() if not isinstance(v, dict)}
        d.update(fsm_sent=self.sent, fsm_clamped=self.clamped, fsm_held=self.held)
        return d

    def close(self) -> None:
        self.link.close()
