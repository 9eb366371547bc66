#!/usr/bin/env python3
"""Run the terminal (MCU) emulator on a pseudo-terminal.

Streams wire-format-v1 gyro frames from a simulated motion through the IAM-20380 model and
accepts ADCS-attitude and FSM-DAC frames, until Ctrl-C / SIGTERM. The port appears at a stable
path (a symlink to the current /dev/pts/N), which a driver opens like a real serial device:

    .venv/bin/python scripts/emulate_terminal.py --link /tmp/ttyLCT --scenario paper
    # elsewhere: gyro_driver with backend serial, serial_port /tmp/ttyLCT

``--epoch`` (host time of scenario t=0, s) lets a hexapod emulator share the motion.
``--unplug-every S`` pulls the "cable" for 1 s every S seconds (reconnect tests).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import sys
import tempfile
import threading
import time

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    from lct_ff.drivers.emulators import MotionTruth, TerminalEmulator, TerminalEmulatorConfig
    from lct_ff.errors import LctFfError
    from lct_ff.nodes.sim_backends import SCENARIOS, scenario_motion

    default_link = Path(tempfile.gettempdir()) / f'lct_ff-{os.getuid()}' / 'ttyLCT'
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--link', default=str(default_link), help='stable path of the port')
    ap.add_argument('--scenario', default='paper', choices=[s for s in SCENARIOS if s != 'file'])
    ap.add_argument('--duration', type=float, default=600.0, help='scenario length, s')
    ap.add_argument('--epoch', type=float, default=None, help='host time of scenario t=0, s')
    ap.add_argument('--rate', type=float, default=200.0, help='gyro frame rate, Hz')
    ap.add_argument('--fs-sel', type=int, default=0, help='IAM-20380 FS_SEL 0..3')
    ap.add_argument('--drift-ppm', type=float, default=40.0, help='MCU clock error, ppm')
    ap.add_argument('--corrupt', type=float, default=0.0, help='fraction of frames corrupted')
    ap.add_argument('--temperature', type=float, default=25.0, help='die temperature, degC')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--unplug-every', type=float, default=0.0)
    args = ap.parse_args(argv)
    try:
        epoch = time.time() if args.epoch is None else args.epoch
        Path(args.link).parent.mkdir(parents=True, exist_ok=True)
        truth = MotionTruth(scenario_motion(args.scenario), epoch, args.duration, dt_s=1e-3)
        cfg = TerminalEmulatorConfig(rate_hz=args.rate, fs_sel=args.fs_sel,
                                     mcu_drift_ppm=args.drift_ppm,
                                     corrupt_fraction=args.corrupt,
                                     temperature_c=args.temperature, seed=args.seed)
        emu = TerminalEmulator(args.link, truth, cfg).start()
    except (LctFfError, OSError) as exc:
        print(f'emulate_terminal: error: {exc}', file=sys.stderr)
        return 2
    print(f'terminal emulator on {args.link} -> {emu.port.slave_name} ({args.rate:g} Hz, '
          f'scenario {args.scenario}, epoch {epoch:.6f})', flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    while not done.wait(args.unplug_every or None):
        emu.unplug()
        print('unplugged', flush=True)
        if done.wait(1.0):
            break
        emu.replug()
        print(f'replugged -> {emu.port.slave_name}', flush=True)
    emu.stop()
    snap = emu.snapshot()
    print(f'sent {snap["sent"]} gyro frames ({snap["corrupted"]} corrupted), received '
          f'{snap["n_attitudes"]} attitude and {snap["n_fsm"]} FSM frames, '
          f'{snap["rx_bad"]} bad', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
