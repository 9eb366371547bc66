"""The emulated HIL bench hook: the node graph through the real drivers against the emulators.

``lct-ff bench --hil-emulated`` runs the same graph as the simulated bench, but

- ``gyro_driver`` uses ``backend: serial`` on a pseudo-terminal served by the terminal
  emulator (wire format v1, drifting MCU clock, the IAM-20380 model);
- ``adcs_source`` uses ``backend: hexapod`` against the XPS/HXP emulator on 127.0.0.1 and
  forwards every ADCS attitude to the terminal over the serial link;
- ``fsm_commander`` uses ``output: serial`` and sends its DAC codes to the terminal.

The emulators run in a child process (``python -m lct_ff.drivers.hil serve``) so their timing
does not share the bench process's interpreter. Both move with the bench's scenario from the
bench's epoch, so the estimate can be scored against the *exact* motion: :meth:`HilEmulation.
summarise` computes the pointing error RMSE α of ``/lct/attitude`` against the truth at each
estimate's stamp (slerp on a 1e-4 s truth grid), the error of the gyro stamps against the true
sample instants (the clock mapping of :mod:`lct_ff.drivers.clock_sync`, end to end), and the
emulators' frame counters (what reached the terminal).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

from lct_ff.bench.proc import stop
from lct_ff.core.quaternion import pointing_error_angle, quat_angle
from lct_ff.drivers.emulators import MotionTruth
from lct_ff.env import PARENT_PID_ENV, apply_safe_defaults
from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.realtime import DEFAULT_THREAD_PRIORITY
from lct_ff.sim.scenario import scenario_motion

__all__ = ['HilEmulation', 'format_hil']

NS_PER_S = 1_000_000_000


class HilEmulation:
    """A bench hook: starts the emulators, points the nodes at them, scores the run.

    Used by :class:`lct_ff.bench.BenchGraph` / :func:`lct_ff.bench.run_bench` through four
    calls: :meth:`prepare` (after the parameters are merged, before the nodes start; edits
    the node parameters in place), :meth:`set_epoch` (once the bench has fixed the common
    epoch), :meth:`stop` and :meth:`summarise` (with the monitor's messages).
    """

    #: lead time (s) from fixing the epoch to the epoch: the serial backend starts when the
    #: epoch is fixed and holds its samples for the clock mapping's first bin (1 s); with a
    #: longer lead the stream runs in real time from the epoch on
    LEAD_S = 3.0

    def __init__(self, drift_ppm: float = 40.0, corrupt_fraction: float = 0.0,
                 ready_timeout_s: float = 30.0):
        self.drift_ppm = float(drift_ppm)
        self.corrupt_fraction = float(corrupt_fraction)
        self.ready_timeout_s = float(ready_timeout_s)
        self.proc: subprocess.Popen | None = None
        self.stats: dict = {}
        self.run_dir: Path | None = None

    def prepare(self, params: dict, duration_s: float, run_dir: Path) -> None:
        """Start the emulator process and set the hardware backends in ``params``.

        Called before the node processes start; the motion waits for :meth:`set_epoch`.
        """
        self.run_dir = Path(run_dir)
        gyro = params.get('gyro_driver', {})
        self.scenario = gyro.get('scenario', 'paper')
        self.scenario_file = gyro.get('scenario_file', '')
        self.rate_hz = float(gyro.get('rate_hz', 200.0))
        self.duration_s = float(duration_s)
        link = self.run_dir / 'ttyLCT'
        ready = self.run_dir / 'hil_ready.json'
        self.stats_file = self.run_dir / 'hil_stats.json'
        self.epoch_file = self.run_dir / 'hil_epoch_ns'
        for f in (ready, self.stats_file, self.epoch_file):
            f.unlink(missing_ok=True)
        cmd = [sys.executable, '-m', 'lct_ff.drivers.hil', 'serve', '--link', str(link),
               '--ready-file', str(ready), '--stats-file', str(self.stats_file),
               '--epoch-file', str(self.epoch_file),
               '--scenario', self.scenario, '--scenario-file', self.scenario_file,
               '--duration', str(self.duration_s + 10.0),
               '--rate-hz', str(self.rate_hz), '--drift-ppm', str(self.drift_ppm),
               '--seed', str(int(gyro.get('seed', 1))), '--corrupt', str(self.corrupt_fraction),
               # the emulated gyro is the bench's as-built one (its calibration file fits it)
               '--gain-matrix', ','.join(repr(float(v)) for v in np.ravel(
                   gyro.get('gain_matrix', np.eye(3)))),
               '--offset-rad-s', ','.join(repr(float(v)) for v in gyro.get(
                   'offset_rad_s', (0.0, 0.0, 0.0))),
               # the emulated MCU and hexapod are part of the chain's timing: real-time as the
               # gyro driver is (its thread_priority parameter)
               '--rt-priority', str(int(gyro.get('thread_priority', DEFAULT_THREAD_PRIORITY)))]
        self._log = open(self.run_dir / 'emulators.log', 'w')
        env = apply_safe_defaults(os.environ.copy())
        env[PARENT_PID_ENV] = str(os.getpid())      # it ends if this process dies
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env)
        deadline = time.monotonic() + self.ready_timeout_s
        while not ready.is_file():
            if self.proc.poll() is not None:
                raise LctFfError(f'the emulator process exited with {self.proc.returncode}; '
                                 f'see {self.run_dir / "emulators.log"}:\n'
                                 + (self.run_dir / 'emulators.log').read_text()[-2000:])
            if time.monotonic() > deadline:
                raise LctFfError(f'the emulators were not ready within '
                                 f'{self.ready_timeout_s:g} s')
            time.sleep(0.05)
        info = json.loads(ready.read_text())
        params.setdefault('gyro_driver', {}).update(
            backend='serial', serial_port=str(link),
            clock_min_latency_s=0.0)               # a pty has no transmission time
        params.setdefault('adcs_source', {}).update(
            backend='hexapod', hexapod_host='127.0.0.1', hexapod_port=int(info['hexapod_port']),
            forward_serial_port=str(link))
        if 'fsm_commander' in params:
            params['fsm_commander'].update(output='serial', serial_port=str(link))

    def set_epoch(self, epoch_ns: int) -> None:
        """The bench's common epoch: the emulated motion starts then, on its sample grid."""
        self.epoch_ns = int(epoch_ns)
        tmp = self.epoch_file.with_suffix('.tmp')
        tmp.write_text(str(self.epoch_ns))
        os.replace(tmp, self.epoch_file)

    def stop(self) -> dict:
        """Stop the emulators; return their counters."""
        if self.proc is not None:
            stop(self.proc)
            self._log.close()
            if self.stats_file.is_file():
                self.stats = json.loads(self.stats_file.read_text())
        self.proc = None
        return self.stats

    def summarise(self, msgs: dict, t0_ns: int, t1_ns: int) -> dict:
        """Scores of the run against the exact emulated motion (see the module docstring)."""
        out: dict = {'emulators': dict(self.stats)}
        truth = _ExactTruth(self.scenario, self.scenario_file, self.epoch_ns,
                            (t1_ns - self.epoch_ns) / NS_PER_S + 1.0)
        t_l, q_l = convert.quaternion_batch(msgs.get('/lct/attitude', []))
        sel = (t_l >= t0_ns) & (t_l <= t1_ns)
        if sel.any():
            q_est = q_l[sel] / np.linalg.norm(q_l[sel], axis=1, keepdims=True)
            alpha = pointing_error_angle(q_est, truth.at(t_l[sel]))
            out['rmse_alpha_deg_vs_motion'] = float(np.degrees(np.sqrt(np.mean(alpha ** 2))))
            out['rmse_alpha_samples'] = int(sel.sum())
        t_r, q_r = convert.quaternion_batch(msgs.get('/truth/attitude', []))
        sel = (t_r >= t0_ns) & (t_r <= t1_ns)
        if sel.any():
            # the hexapod readings against the motion at their stamps: the stamping error of
            # the pose poller (midpoint of request and reply) times the rate
            ang = quat_angle(q_r[sel] / np.linalg.norm(q_r[sel], axis=1, keepdims=True),
                             truth.at(t_r[sel]))
            out['hexapod_reading_error_deg'] = {
                'median': float(np.degrees(np.median(ang))),
                'max': float(np.degrees(np.max(ang)))}
        gyro = msgs.get('/gyro/rate_raw', [])
        if gyro:
            t_g = np.array([convert.stamp_to_ns(m.header.stamp) for m in gyro], np.int64)
            t_g = t_g[(t_g >= t0_ns) & (t_g <= t1_ns)]
            period_ns = NS_PER_S / self.rate_hz
            # true sample instants are epoch + n / rate (the emulator's sensor grid); integer
            # ns since the epoch first: a float of ~1.8e18 ns resolves only 256 ns
            dt_ns = (t_g - self.epoch_ns).astype(float)
            n = np.rint(dt_ns / period_ns)
            err_us = (dt_ns - n * period_ns) * 1e-3
            if err_us.size:
                out['gyro_stamp_error_us'] = {
                    'median': float(np.median(err_us)),
                    'p99_abs': float(np.percentile(np.abs(err_us), 99)),
                    'max_abs': float(np.max(np.abs(err_us)))}
        return out


class _ExactTruth:
    """Exact attitude of the bench motion at arbitrary stamps (ns)."""

    def __init__(self, scenario: str, scenario_file: str, epoch_ns: int, duration_s: float):
        self.truth = MotionTruth(scenario_motion(scenario, scenario_file), epoch_ns / NS_PER_S,
                                 max(duration_s, 0.01), dt_s=1e-3)
        self.epoch_ns = int(epoch_ns)

    def at(self, t_ns) -> np.ndarray:
        # differences in integer ns first: float seconds since 1970 carry only ~0.2 us
        t = (np.asarray(t_ns, np.int64) - self.epoch_ns) / NS_PER_S
        return self.truth.q_at_scenario(t)


def format_hil(h: dict) -> str:
    """Lines for the bench report."""
    lines = ['emulated HIL (real drivers: serial pty + hexapod TCP on 127.0.0.1):']
    if 'rmse_alpha_deg_vs_motion' in h:
        lines.append(f'  pointing error RMSE α of /lct/attitude vs the exact emulated motion: '
                     f'{h["rmse_alpha_deg_vs_motion"]:.6f} deg over {h["rmse_alpha_samples"]} '
                     f'samples')
    g = h.get('gyro_stamp_error_us')
    if g:
        lines.append(f'  gyro stamps (MCU clock mapped to host) vs true sample times: median '
                     f'{g["median"]:.1f} us, p99 |err| {g["p99_abs"]:.1f} us, max '
                     f'{g["max_abs"]:.1f} us')
    r = h.get('hexapod_reading_error_deg')
    if r:
        lines.append(f'  hexapod readings vs motion at their stamps: median {r["median"]:.2e} '
                     f'deg, max {r["max"]:.2e} deg')
    lines.append('  (the lost/rate columns of /truth/attitude and /adcs/attitude assume the '
                 'simulation grid; hexapod readings are stamped when they are read)')
    e = h.get('emulators') or {}
    if e:
        lines.append(f'  terminal: {e.get("gyro_frames_sent")} gyro frames sent, '
                     f'{e.get("adcs_frames_received")} ADCS and {e.get("fsm_frames_received")} '
                     f'FSM frames received ({e.get("terminal_rx_bad")} bad); hexapod: '
                     f'{e.get("hexapod_calls")} calls')
    return '\n'.join(lines)
