#!/usr/bin/env python3
"""Numbers for docs/hardware.md: frame codec cost, clock-mapping accuracy, pty end to end.

    .venv/bin/python scripts/benchmark.py drivers [--pty-seconds 20]

1. Encode / decode cost per gyro frame, clean and with 10 % of frames hit by a bit flip.
2. Clock mapping over a 10 min simulated record at 200 Hz: MCU crystal 40 ppm off with a
   +-10 ppm thermal swing (period 300 s), exponential receive jitter (mean 1 ms) and 1 % 20 ms
   stalls; error of the mapped sample times after the first 5 s, against stamping on arrival.
3. The terminal emulator on a real pty read by the serial gyro backend: mapped stamp minus true
   sample time, and the emulator's own write lateness (the floor one-way timing cannot see).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def codec() -> None:
    from lct_ff.drivers import frames as fr
    n = 20000
    msgs = [fr.GyroSample((i % 300, -i % 300, 7), 100, 0) for i in range(n)]
    t = time.perf_counter()
    wire = b''.join(fr.encode_frame(m, i, 1000 * i) for i, m in enumerate(msgs))
    enc = (time.perf_counter() - t) / n
    t = time.perf_counter()
    got = fr.FrameDecoder().feed(wire)
    dec = (time.perf_counter() - t) / n
    rng = np.random.default_rng(0)
    b = bytearray(wire)
    for k in rng.integers(0, len(b), n // 10):
        b[k] ^= 1 << int(rng.integers(0, 8))
    d = fr.FrameDecoder()
    t = time.perf_counter()
    ok = d.feed(bytes(b))
    bad = (time.perf_counter() - t) / n
    print(f'codec: encode {enc * 1e6:.1f} us/frame, decode {dec * 1e6:.1f} us/frame '
          f'({len(got)}/{n} ok); with {n // 10} bit flips: {bad * 1e6:.1f} us/frame, '
          f'{len(ok)} ok, {d.stats.frames_bad} dropped, {d.stats.recovered} recovered')


def clock() -> None:
    from lct_ff.drivers.clock_sync import ClockSync, ClockSyncConfig
    rng = np.random.default_rng(2)
    t_host = 1000.0 + np.arange(0.0, 600.0, 1 / 200)
    ppm = 40.0 + 10.0 * np.sin(2 * np.pi * (t_host - 1000.0) / 300.0)
    # the MCU clock integrates its rate error
    t_mcu = 5.0 + np.concatenate([[0.0], np.cumsum(np.diff(t_host) * (1 + ppm[1:] * 1e-6))])
    jitter = rng.exponential(1e-3, t_host.size)
    jitter[rng.random(t_host.size) < 0.01] += 0.02
    t_rx = t_host + 0.24e-3 + jitter
    cs = ClockSync(ClockSyncConfig(min_latency_s=0.24e-3))
    err = np.empty(t_host.size)
    t0 = time.perf_counter()
    for i in range(t_host.size):
        cs.observe(t_mcu[i], t_rx[i])
        err[i] = cs.to_host(t_mcu[i]) - t_host[i]
    per = (time.perf_counter() - t0) / t_host.size
    s = t_host - t_host[0] > 5.0
    e = np.abs(err[s]) * 1e6
    naive = np.abs(t_rx - t_host)[s] * 1e6
    print(f'clock mapping (600 s, 40+-10 ppm, jitter exp 1 ms + 1 % 20 ms): |error| median '
          f'{np.median(e):.1f} us, p99 {np.percentile(e, 99):.1f} us, max {e.max():.1f} us; '
          f'stamping on arrival: median {np.median(naive):.0f} us, p99 '
          f'{np.percentile(naive, 99):.0f} us; {per * 1e6:.1f} us per sample')


def pty(seconds: float) -> None:
    from lct_ff.drivers.backends import SerialGyroBackend
    from lct_ff.drivers.clock_sync import ClockSyncConfig
    from lct_ff.drivers.emulators import MotionTruth, TerminalEmulator, TerminalEmulatorConfig
    from lct_ff.drivers.terminal_link import LinkConfig
    from lct_ff.sim.scenario import DampedSinusoid
    link = Path(tempfile.mkdtemp()) / 'ttyLCT'
    truth = MotionTruth(DampedSinusoid(), time.time(), seconds + 5.0)
    emu = TerminalEmulator(link, truth, TerminalEmulatorConfig(mcu_drift_ppm=40.0)).start()
    be = SerialGyroBackend(LinkConfig(str(link)), ClockSyncConfig(min_latency_s=0.0))
    got = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        got += be.poll()
        time.sleep(0.02)
    d = be.diagnostics()
    be.close()
    emu.stop()
    snap = emu.snapshot()
    by_seq = {i & 0xFFFF: s for i, s in enumerate(snap['samples_sent'])}
    err = np.array([r.t_s - by_seq[r.seq][0] for r in got]) * 1e6
    late = np.asarray(snap['write_lateness_s']) * 1e6
    s = slice(len(err) // 4, None)
    print(f'pty end to end ({seconds:g} s, 200 Hz, MCU 40 ppm): {len(got)} samples, '
          f'{d["rx_bad"]} bad; stamp - true sample time (last 3/4): median '
          f'{np.median(err[s]):.0f} us, p99 |err| {np.percentile(np.abs(err[s]), 99):.0f} us; '
          f'emulator write lateness min {late.min():.0f} / median {np.median(late):.0f} us; '
          f'drift estimate {d["clock_drift_ppm"]:.1f} ppm')


def main() -> int:
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--pty-seconds', type=float, default=20.0)
    args = ap.parse_args()
    codec()
    clock()
    pty(args.pty_seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
