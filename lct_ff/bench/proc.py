"""Stopping child processes: the one sequence every bench, benchmark and test helper uses.

A ROS node stopped with SIGINT shuts down in order (its bag closed, its participant gone from
the graph); one that has not exited after a bounded wait is killed, and the caller is told.
"""
from __future__ import annotations

import signal
import subprocess
import time

__all__ = ['stop', 'stop_all', 'wait_or_kill']


def stop_all(procs, sig=signal.SIGINT, timeout_s: float = 10.0) -> list:
    """Send ``sig`` to every process of ``procs`` still running, then wait for all of them
    with one deadline ``timeout_s`` (s) away; SIGKILL whichever is still running at it.

    Returns, per process, its exit code, or ``'killed (no exit T s after SIGNAME): code'``.
    """
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(sig)
    deadline = time.monotonic() + timeout_s
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout=max(0.1, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            p.kill()
            codes.append(f'killed (no exit {timeout_s:g} s after '
                         f'{signal.Signals(sig).name}): {p.wait()}')
    return codes


def stop(p, sig=signal.SIGINT, timeout_s: float = 10.0):
    """:func:`stop_all` of one process: its exit code, or the ``'killed (...)'`` text."""
    return stop_all([p], sig, timeout_s)[0]


def wait_or_kill(p, timeout_s: float):
    """Wait up to ``timeout_s`` (s) for ``p`` to end by itself; past that SIGKILL it and
    return ``'timeout'`` instead of its exit code."""
    try:
        return p.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        return 'timeout'
