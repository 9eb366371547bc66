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

import os
from pathlib import Path
import sys
import tempfile

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _endpoint(ap) -> None:
    default_link = Path(tempfile.gettempdir()) / f'lct_ff-{os.getuid()}' / 'ttyLCT'
    ap.add_argument('--link', default=str(default_link), help='stable path of the port')


def _options(ap) -> None:
    ap.add_argument('--rate', type=float, default=200.0, help='gyro frame rate, Hz')
    ap.add_argument('--fs-sel', type=int, default=0, help='IAM-20380 FS_SEL 0..3')
    ap.add_argument('--drift-ppm', type=float, default=40.0, help='MCU clock error, ppm')
    ap.add_argument('--corrupt', type=float, default=0.0, help='fraction of frames corrupted')
    ap.add_argument('--temperature', type=float, default=25.0, help='die temperature, degC')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--unplug-every', type=float, default=0.0)


def _start(args, truth):
    from lct_ff.drivers.emulators import TerminalEmulator, TerminalEmulatorConfig
    Path(args.link).parent.mkdir(parents=True, exist_ok=True)
    cfg = TerminalEmulatorConfig(rate_hz=args.rate, fs_sel=args.fs_sel,
                                 mcu_drift_ppm=args.drift_ppm, corrupt_fraction=args.corrupt,
                                 temperature_c=args.temperature, seed=args.seed)
    emu = TerminalEmulator(args.link, truth, cfg).start()
    return emu, (f'terminal emulator on {args.link} -> {emu.port.slave_name} ({args.rate:g} Hz, '
                 f'scenario {args.scenario}, epoch {truth.t_epoch_s:.6f})')


def _serve(emu, args, done) -> None:
    """Until ``done``; with ``--unplug-every S``, pull the "cable" for 1 s every S seconds."""
    while not done.wait(args.unplug_every or None):
        emu.unplug()
        print('unplugged', flush=True)
        if done.wait(1.0):
            break
        emu.replug()
        print(f'replugged -> {emu.port.slave_name}', flush=True)


def _close(emu) -> str:
    emu.stop()
    snap = emu.snapshot()
    return (f'sent {snap["sent"]} gyro frames ({snap["corrupted"]} corrupted), received '
            f'{snap["n_attitudes"]} attitude and {snap["n_fsm"]} FSM frames, '
            f'{snap["rx_bad"]} bad')


def main(argv=None) -> int:
    from lct_ff.drivers.emulator_cli import run_emulator
    return run_emulator('emulate_terminal', __doc__, endpoint=_endpoint, options=_options,
                        start=_start, serve=_serve, close=_close, argv=argv)


if __name__ == '__main__':
    sys.exit(main())
