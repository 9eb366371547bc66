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

import argparse
from pathlib import Path
import signal
import sys
import threading
import time

# run from a checkout without installing: the source tree wins
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    from lct_ff.drivers.emulators import HexapodEmulator, MotionTruth
    from lct_ff.errors import LctFfError
    from lct_ff.nodes.sim_backends import SCENARIOS, scenario_motion

    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--port', type=int, default=5001, help='TCP port on 127.0.0.1 (0: any)')
    ap.add_argument('--group', default='HEXAPOD', help='hexapod group name')
    ap.add_argument('--scenario', default='paper', choices=[s for s in SCENARIOS if s != 'file'])
    ap.add_argument('--duration', type=float, default=600.0, help='scenario length, s')
    ap.add_argument('--epoch', type=float, default=None, help='host time of scenario t=0, s')
    ap.add_argument('--error-every', type=int, default=0, help='inject an error every N calls')
    ap.add_argument('--error-code', type=int, default=-17)
    args = ap.parse_args(argv)
    try:
        epoch = time.time() if args.epoch is None else args.epoch
        truth = MotionTruth(scenario_motion(args.scenario), epoch, args.duration, dt_s=1e-3)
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
    except (LctFfError, OSError) as exc:
        print(f'emulate_hexapod: error: {exc}', file=sys.stderr)
        return 2
    print(f'hexapod emulator listening on 127.0.0.1:{emu.port} (group {args.group}, '
          f'scenario {args.scenario}, epoch {epoch:.6f})', flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()
    emu.stop()
    print(f'served {emu.calls} calls on {emu.connections} connections', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
