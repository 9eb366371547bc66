"""run_emulator, the main both emulator scripts share, in-process with a stand-in emulator.

The scripts themselves run as processes in test_emulators_scripts.py.
"""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from ros_helpers import poll_until

from lct_ff.drivers.emulator_cli import run_emulator
from lct_ff.errors import LctFfError

DOC = 'Run a stand-in emulator.\n\nMore text that is not the --help description.'


class _Emu:
    def __init__(self, truth):
        self.truth = truth
        self.stopped = False


def _run(argv, *, start=None, serve=None, log=None):
    log = [] if log is None else log

    def endpoint(ap):
        ap.add_argument('--where', default='here')

    def options(ap):
        ap.add_argument('--knob', type=int, default=1)

    def default_start(args, truth):
        emu = _Emu(truth)
        log.append(('start', args.where, args.knob, args.scenario, args.duration))
        return emu, f'stand-in on {args.where}, epoch {truth.t_epoch_s:.6f}'

    def close(emu):
        emu.stopped = True
        log.append('close')
        return 'closed cleanly'

    rc = run_emulator('emulate_standin', DOC, endpoint=endpoint, options=options,
                      start=start or default_start, close=close,
                      serve=serve or (lambda emu, args, done: log.append('serve')), argv=argv)
    return rc, log


def test_options_are_ordered_endpoint_shared_own(capsys):
    with pytest.raises(SystemExit) as exc:
        _run(['--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert 'Run a stand-in emulator.' in out and 'More text' not in out
    order = [out.index(o) for o in ('--where', '--scenario', '--duration', '--epoch', '--knob')]
    assert order == sorted(order)
    assert 'file' not in out.split('--scenario {')[1].split('}')[0]   # no scenario file here


def test_starts_serves_and_closes_in_order(capsys):
    epoch = round(time.time()) - 10.5
    rc, log = _run(['--where', 'there', '--knob', '3', '--scenario', 'hold',
                    '--duration', '5', '--epoch', str(epoch)])
    assert rc == 0
    assert log == [('start', 'there', 3, 'hold', 5.0), 'serve', 'close']
    assert capsys.readouterr().out == f'stand-in on there, epoch {epoch:.6f}\nclosed cleanly\n'


@pytest.mark.parametrize('offset_s', [-2e5, 2e5])
def test_an_epoch_far_from_now_is_refused_before_starting(offset_s, capsys):
    epoch = time.time() + offset_s
    rc, log = _run(['--epoch', str(epoch)])
    assert rc == 2 and log == []
    err = capsys.readouterr().err
    assert err.startswith('emulate_standin: error: --epoch ') and 'within 86400 s of now' in err


def test_start_failure_is_one_error_line_and_status_2(capsys):
    def start(args, truth):
        raise OSError('port busy')
    before = signal.getsignal(signal.SIGINT)
    rc, log = _run([], start=start)
    assert rc == 2 and log == []                               # nothing to close
    assert capsys.readouterr() == ('', 'emulate_standin: error: port busy\n')
    assert signal.getsignal(signal.SIGINT) is before

    def start(args, truth):
        raise LctFfError('bad config')
    assert _run([], start=start)[0] == 2


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_ends_serving_and_handlers_are_restored(sig, capsys):
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    seen = {}

    def serve(emu, args, done):
        os.kill(os.getpid(), sig)
        seen['set'] = done.wait(5.0)

    rc, _ = _run([], serve=serve)
    assert rc == 0 and seen['set']
    assert capsys.readouterr().out.endswith('closed cleanly\n')
    assert {s: signal.getsignal(s) for s in before} == before


def test_close_runs_even_when_serving_fails(capsys):
    log = []

    def serve(emu, args, done):
        raise RuntimeError('serving broke')

    with pytest.raises(RuntimeError):
        _run([], serve=serve, log=log)
    assert log[-1] == 'close'


def test_default_serve_waits_for_a_signal(capsys):
    pytest_handler = signal.getsignal(signal.SIGINT)

    def interrupt_once_handled():      # only once run_emulator's handler is in place
        assert poll_until(lambda: signal.getsignal(signal.SIGINT) is not pytest_handler, 30.0)
        os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=interrupt_once_handled)
    sender.start()
    rc = run_emulator('emulate_standin', DOC, endpoint=lambda ap: None,
                      options=lambda ap: None, start=lambda args, truth: (None, 'ready'),
                      close=lambda emu: 'bye', argv=['--scenario', 'hold', '--duration', '1'])
    sender.join(5.0)
    assert rc == 0 and capsys.readouterr().out == 'ready\nbye\n'
