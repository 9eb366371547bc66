"""The command line the emulator scripts share (``scripts/emulate_*.py``; no ROS import).

:func:`run_emulator` is an emulator process's ``main``: it parses the emulator's own options
around the shared ``--scenario``, ``--duration`` and ``--epoch``, builds the scenario's motion
from the epoch, starts the emulator, prints its ready line, serves until SIGINT / SIGTERM, then
stops it and prints its summary. A start-up failure (:class:`LctFfError`, :class:`OSError`) is
one line ``<name>: error: ...`` on stderr and exit status 2. Both scripts are described in
``docs/hardware.md`` (section 6).
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
import signal
import sys
import threading
import time

from lct_ff.env import apply_safe_defaults
from lct_ff.errors import LctFfError

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


#: how far (s) ``--epoch`` may lie from now: a day either way
MAX_EPOCH_OFFSET_S = 86_400.0


def run_emulator(name: str, doc: str, *, endpoint: Callable, options: Callable,
                 start: Callable, close: Callable, serve: Callable | None = None,
                 argv=None) -> int:
    """Run one emulator from the command line until SIGINT / SIGTERM; the exit status.

    - ``endpoint(ap)`` / ``options(ap)`` add the emulator's options to the
      :class:`argparse.ArgumentParser` before / after the shared ones (the ``--help`` order);
    - ``start(args, truth) -> (emulator, ready_line)`` builds and starts it on ``truth`` (a
      :class:`~lct_ff.drivers.emulators.MotionTruth`, scenario time 0 at ``--epoch``, default:
      now);
    - ``serve(emulator, args, done)`` returns once ``done`` (a :class:`threading.Event`, set
      by the signals) is set; default: wait for it;
    - ``close(emulator) -> summary_line`` stops it.

    ``doc`` is the script's docstring (its first paragraph is the ``--help`` description),
    ``name`` the prefix of the error line. The signal handlers are restored on return.
    """
    apply_safe_defaults()
    # lazy: lct_ff.drivers.emulators loads numpy at import; only run_emulator() needs it
    from lct_ff.drivers.emulators import MotionTruth

    # lazy: lct_ff.sim.scenario loads numpy at import; only run_emulator() needs it
    from lct_ff.sim.scenario import SCENARIOS, scenario_motion

    ap = argparse.ArgumentParser(description=doc.split('\n\n')[0])
    endpoint(ap)
    ap.add_argument('--scenario', default='paper', choices=[s for s in SCENARIOS if s != 'file'])
    ap.add_argument('--duration', type=float, default=600.0, help='scenario length, s')
    ap.add_argument('--epoch', type=float, default=None, help='host time of scenario t=0, s')
    options(ap)
    args = ap.parse_args(argv)
    try:
        now = time.time()
        epoch = now if args.epoch is None else args.epoch
        if abs(epoch - now) > MAX_EPOCH_OFFSET_S:
            # the sensor model steps scenario time on a 0.1 ms grid: at ~1e9 s from the epoch
            # a float64 second cannot hold that step any more (the stream thread would die)
            raise LctFfError(f'--epoch {epoch:.6f} is {epoch - now:+.0f} s from now; expected a '
                             f'host time (s since 1970) within {MAX_EPOCH_OFFSET_S:g} s of now')
        truth = MotionTruth(scenario_motion(args.scenario), epoch, args.duration, dt_s=1e-3)
        emu, ready = start(args, truth)
    except (LctFfError, OSError) as exc:
        print(f'{name}: error: {exc}', file=sys.stderr)
        return 2
    done = threading.Event()
    # handlers first: whoever reads the ready line may signal at once
    previous = {sig: signal.signal(sig, lambda *_: done.set()) for sig in _SIGNALS}
    try:
        print(ready, flush=True)
        try:
            (serve or _wait)(emu, args, done)
        finally:
            print(close(emu), flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
    return 0


def _wait(emu, args, done: threading.Event) -> None:
    done.wait()
