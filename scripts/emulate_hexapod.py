#!/usr/bin/env python3
"""Run the Newport XPS/HXP hexapod controller emulator on 127.0.0.1.

Serves the TCP ASCII API (``GroupPositionCurrentGet(HEXAPOD,double *,...)`` ->
``0,X,Y,Z,U,V,W,EndOfAPI``) with the pose of a simulated motion, until Ctrl-C / SIGTERM.

    .venv/bin/python scripts/emulate_hexapod.py --port 5001 --scenario paper
    .venv/bin/python scripts/emulate_hexapod.py --port 0          # any free port, printed

Scenario time 0 is ``--epoch`` (host time in s, default: now), so that a terminal emulator
started with the same epoch moves the same way. Fault injection for manual tests:
``--error-every N`` answers every N-th call with ``--error-code``.
"""
from __future__ import annotations

from pathlib import Path
import sys

# run from a checkout without installing: the source tree wins
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _endpoint(ap) -> None:
    ap.add_argument('--port', type=int, default=5001, help='TCP port on 127.0.0.1 (0: any)')
    ap.add_argument('--group', default='HEXAPOD', help='hexapod group name')


def _options(ap) -> None:
    ap.add_argument('--error-every', type=int, default=0, help='inject an error every N calls')
    ap.add_argument('--error-code', type=int, default=-17)


def _start(args, truth):
    from lct_ff.drivers.emulators import HexapodEmulator
    emu = HexapodEmulator(truth.pose_at, port=args.port, group=args.group)
    if args.error_every > 0:
        base = emu.handle
        calls = [0]

        def handle(cmd):
            calls[0] += 1
            if calls[0] % args.error_every == 0:
                emu.calls += 1
                return f'{args.error_code},EndOfAPI'
            return base(cmd)
        emu.handle = handle
    emu.start()
    return emu, (f'hexapod emulator listening on 127.0.0.1:{emu.port} (group {args.group}, '
                 f'scenario {args.scenario}, epoch {truth.t_epoch_s:.6f})')


def _close(emu) -> str:
    emu.stop()
    return f'served {emu.calls} calls on {emu.connections} connections'


def main(argv=None) -> int:
    from lct_ff.drivers.emulator_cli import run_emulator
    return run_emulator('emulate_hexapod', __doc__, endpoint=_endpoint, options=_options,
                        start=_start, close=_close, argv=argv)


if __name__ == '__main__':
    sys.exit(main())
