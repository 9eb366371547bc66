"""The emulator process of the emulated HIL bench (``python -m lct_ff.drivers.hil serve``).

``lct-ff bench --hil-emulated`` (:mod:`lct_ff.bench.hil`) runs the node graph through the real
drivers: ``gyro_driver`` on a pseudo-terminal served by the terminal emulator (wire format v1,
drifting MCU clock, the IAM-20380 model), ``adcs_source`` against the XPS/HXP emulator on
127.0.0.1 (forwarding each ADCS attitude to the terminal), ``fsm_commander`` sending its DAC
codes to the terminal. The emulators run here, in a child process, so their timing does not
share the bench process's interpreter; both move with the bench's scenario from the epoch the
bench writes into ``--epoch-file``. On SIGINT / SIGTERM the emulators' counters go to
``--stats-file`` as JSON. No ROS import.
"""
from __future__ import annotations

import argparse
import faulthandler
import json
import os
from pathlib import Path
import signal
import sys
import threading

import numpy as np

from lct_ff.drivers.emulators import (
    HexapodEmulator,
    MotionTruth,
    TerminalEmulator,
    TerminalEmulatorConfig,
)
from lct_ff.env import PARENT_PID_ENV, apply_safe_defaults, die_with_parent
from lct_ff.errors import LctFfError
from lct_ff.realtime import PROCESS, RealtimeConfig
from lct_ff.sim.scenario import scenario_motion

#: seconds the emulators have to end after SIGINT/SIGTERM (or their parent's death) before the
#: process ends itself with every thread's stack on stderr: a teardown that hung would leave
#: the pseudo-terminal and the hexapod port serving for the next graph
EXIT_DEADLINE_S = 10.0

NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------------------------
# the emulator process
# --------------------------------------------------------------------------------------------
def serve(argv=None) -> int:
    """Child process: both emulators until SIGINT/SIGTERM; ready/stats files as JSON."""
    ap = argparse.ArgumentParser(prog='python -m lct_ff.drivers.hil serve')
    ap.add_argument('--link', required=True)
    ap.add_argument('--ready-file', required=True)
    ap.add_argument('--stats-file', required=True)
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--scenario-file', default='')
    ap.add_argument('--epoch-file', required=True,
                    help='the bench writes the common epoch (ns) here once it is fixed')
    ap.add_argument('--duration', type=float, required=True)
    ap.add_argument('--rate-hz', type=float, default=200.0)
    ap.add_argument('--drift-ppm', type=float, default=40.0)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--corrupt', type=float, default=0.0)
    ap.add_argument('--gain-matrix', default='1,0,0,0,1,0,0,0,1',
                    help="the gyro's as-built Eq 1 gain, 9 numbers row-major")
    ap.add_argument('--offset-rad-s', default='0,0,0', help="the gyro's Eq 1 offset (rad/s)")
    ap.add_argument('--rt-priority', type=int, default=0, metavar='N',
                    help='SCHED_FIFO priority of the emulator threads that stream the gyro '
                         'and answer the hexapod poller, with the memory locked (0: normal '
                         'scheduling); refused with a note without the privilege')
    args = ap.parse_args(argv)
    die_with_parent()          # a bench killed hard must not leave the emulators serving
    try:
        rt = RealtimeConfig(thread_priority=args.rt_priority,
                            lock_memory=args.rt_priority > 0, exit_deadline_s=0.0)
    except LctFfError as exc:
        print(f'lct_ff.drivers.hil: error: --rt-priority: {exc}', file=sys.stderr)
        return 2
    # before the emulators start: their threads adopt the policy as they start (the same
    # per-thread scheduling and watchdog as the chain's nodes: lct_ff.realtime). This thread
    # too: it runs Python code 200 times a second (the epoch poll below), and a thread at
    # normal priority preempted while it holds the interpreter lock would hold up the
    # real-time ones waiting for that lock
    PROCESS.adopt_current_thread('main')
    refused = PROCESS.configure(rt, on_demote=lambda text: print(
        f'lct_ff.drivers.hil: real-time watchdog: {text}; normal scheduling now',
        file=sys.stderr, flush=True))
    print(f'lct_ff.drivers.hil: {refused or "real time: " + PROCESS.report()}',
          file=sys.stderr, flush=True)

    # at rest until the bench fixes its epoch (after every node has joined the graph)
    truth = MotionTruth(scenario_motion(args.scenario, args.scenario_file), None,
                        args.duration, dt_s=1e-3)
    hexapod = HexapodEmulator(truth.pose_at).start()
    terminal = TerminalEmulator(args.link, truth, TerminalEmulatorConfig(
        rate_hz=args.rate_hz, mcu_drift_ppm=args.drift_ppm, seed=args.seed,
        corrupt_fraction=args.corrupt,
        gain_matrix=tuple(float(v) for v in args.gain_matrix.split(',')),
        offset_rad_s=tuple(float(v) for v in args.offset_rad_s.split(',')))).start()
    tmp = Path(args.ready_file + '.tmp')
    tmp.write_text(json.dumps({'hexapod_port': hexapod.port, 'link': args.link,
                               'pty': terminal.port.slave_name}))
    os.replace(tmp, args.ready_file)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    parent = os.environ.get(PARENT_PID_ENV, '')
    parent_pid = int(parent) if parent.isdigit() else None
    epoch_file = Path(args.epoch_file)
    while not done.wait(0.005):
        if truth.t_epoch_s is None and epoch_file.is_file():
            truth.set_epoch(int(epoch_file.read_text()) / NS_PER_S)
        if parent_pid is not None and os.getppid() != parent_pid:
            # beside the parent-death signal, a check that does not depend on its delivery
            # (getppid every 5 ms costs nothing)
            print('lct_ff.drivers.hil: the bench is gone; stopping', file=sys.stderr, flush=True)
            break
    deadline = threading.Timer(EXIT_DEADLINE_S, _exit_hung)
    deadline.daemon = True
    deadline.start()
    realtime_report = PROCESS.report()        # while its threads still run
    terminal.stop()
    hexapod.stop()
    snap = terminal.snapshot()
    fsm = [f.message for _, f in snap['fsm_commands']]
    stats = {'gyro_frames_sent': snap['sent'], 'gyro_frames_corrupted': snap['corrupted'],
             'adcs_frames_received': snap['n_attitudes'],
             'fsm_frames_received': snap['n_fsm'], 'terminal_rx_bad': snap['rx_bad'],
             'fsm_dac_min': [min(m.dac_x for m in fsm), min(m.dac_y for m in fsm)] if fsm
             else None,
             'fsm_dac_max': [max(m.dac_x for m in fsm), max(m.dac_y for m in fsm)] if fsm
             else None,
             'hexapod_calls': hexapod.calls, 'hexapod_connections': hexapod.connections,
             'terminal_write_lateness_us': _pct_us(snap['write_lateness_s']),
             'pty_bytes_dropped': terminal.port.bytes_dropped,
             'realtime': realtime_report}
    Path(args.stats_file).write_text(json.dumps(stats))
    return 0


def _exit_hung() -> None:
    print(f'lct_ff.drivers.hil: the emulators did not end within {EXIT_DEADLINE_S:g} s of the '
          f'stop; ending the process (exit status 1). Stacks of its threads:', file=sys.stderr,
          flush=True)
    try:
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    finally:
        os._exit(1)


def _pct_us(x_s) -> dict | None:
    if not x_s:
        return None
    x = np.asarray(x_s) * 1e6
    return {'min': float(x.min()), 'median': float(np.median(x)),
            'p99': float(np.percentile(x, 99))}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] != 'serve':
        print('usage: python -m lct_ff.drivers.hil serve ...', file=sys.stderr)
        return 2
    apply_safe_defaults()
    return serve(argv[1:])


if __name__ == '__main__':
    rc = main()
    # the work is done and the stats written: end without the interpreter's finalization,
    # which waits on nothing here but runs while the emulators' daemon threads (real-time)
    # may still hold the interpreter lock
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)
