"""lct_ff.bench.proc: the stop sequence on real child processes (one that stops on SIGINT, one
that ignores it, one already gone) and the bounded wait."""
from __future__ import annotations

import ast
from pathlib import Path
import signal
import subprocess
import sys
import time

from lct_ff.bench.proc import stop, stop_all, wait_or_kill

#: prints "ready" once its SIGINT handler is in place, then waits; exits 3 on SIGINT
POLITE = ('import signal, sys, time\n'
          'signal.signal(signal.SIGINT, lambda *a: sys.exit(3))\n'
          'print("ready", flush=True)\n'
          'time.sleep(60)\n')
#: ignores SIGINT
STUBBORN = ('import signal, time\n'
            'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
            'print("ready", flush=True)\n'
            'time.sleep(60)\n')


def _start(code: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == 'ready'
    return p


def test_stop_all_signals_each_then_kills_what_stays():
    polite, stubborn = _start(POLITE), _start(STUBBORN)
    done = subprocess.Popen([sys.executable, '-c', 'pass'])
    done.wait(timeout=30)
    t0 = time.monotonic()
    codes = stop_all([polite, stubborn, done], timeout_s=1.0)
    # one deadline for all: the stubborn one is killed about 1 s after the signal, not later
    assert 1.0 <= time.monotonic() - t0 < 10.0
    assert codes[0] == 3 and codes[2] == 0
    assert codes[1] == f'killed (no exit 1 s after SIGINT): {-signal.SIGKILL}'
    assert stubborn.returncode == -signal.SIGKILL
    for p in (polite, stubborn):
        p.stdout.close()


def test_stop_and_wait_or_kill():
    p = _start(POLITE)
    assert stop(p, signal.SIGTERM, timeout_s=5.0) == -signal.SIGTERM
    p.stdout.close()
    q = _start(STUBBORN)
    assert wait_or_kill(q, 0.2) == 'timeout' and q.returncode == -signal.SIGKILL
    q.stdout.close()
    r = subprocess.Popen([sys.executable, '-c', 'import sys; sys.exit(4)'])
    assert wait_or_kill(r, 30.0) == 4


ROOT = Path(__file__).resolve().parents[1]
#: the one place that sends a child the polite stop signal (then waits, bounded, and kills)
STOP_SEQUENCE = 'lct_ff/bench/proc.py'


def polite_stops(root: Path) -> list[str]:
    """``file:line`` of every ``x.send_signal(signal.SIGINT | signal.SIGTERM)`` under
    ``root``'s lct_ff/ and scripts/, outside :data:`STOP_SEQUENCE`: a stop sequence written
    again by hand (each copy had its own wait, and some none, or no kill after it)."""
    out = []
    for path in sorted([*(root / 'lct_ff').rglob('*.py'), *(root / 'scripts').rglob('*.py')]):
        rel = path.relative_to(root).as_posix()
        if rel == STOP_SEQUENCE:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == 'send_signal' and node.args
                    and isinstance(node.args[0], ast.Attribute)
                    and node.args[0].attr in ('SIGINT', 'SIGTERM')):
                out.append(f'{rel}:{node.lineno}')
    return out


def test_the_stop_sequence_is_written_once():
    assert polite_stops(ROOT) == [], 'use lct_ff.bench.proc.stop / stop_all'


def test_the_stop_sequence_check_sees_a_copy(tmp_path):
    (tmp_path / 'lct_ff').mkdir()
    (tmp_path / 'scripts' / 'benchmarks').mkdir(parents=True)
    (tmp_path / 'lct_ff' / 'ok.py').write_text('p.send_signal(signal.SIGSTOP)\n')
    (tmp_path / 'scripts' / 'benchmarks' / 'x.py').write_text(
        'import signal\n\ndef f(p):\n    p.send_signal(signal.SIGINT)\n    p.wait(10)\n')
    assert polite_stops(tmp_path) == ['scripts/benchmarks/x.py:4']
