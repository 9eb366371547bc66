"""The fault matrix's output judge (``lct_ff.bench.faults.Output``) without a live graph.

1. Its verdicts (lost, in limits, recovery) against a plain per-stamp reference, on seeded
   random command streams and table-driven edge cases.
2. The judge must not make the output it judges late. The bench monitor stamps a command's
   receipt when its callback runs, in the thread that runs the judgements, so every command
   that arrives while a judgement computes is stamped late by the judgement's duration. A
   restart row judges twice a second until the output is steady (60 s at most). Replayed
   here on a virtual clock with the matrix's history (400 s of commands at 200 Hz, what the
   full matrix has gathered by its last rows): the output is late for the first 3.5 s after
   the restart (a loaded host starting a process), on time after that; each judgement
   stalls the monitor for its CPU time (this process's, so the test host's load does not
   enter) times :data:`HOST_SHARE_FACTOR` (the bench process's share of the loaded 2-core
   host the matrix ran on), delaying the commands that arrive meanwhile. The row must see
   the output steady from 3.5 s on. It did not when a judgement cost more than ``LATE_S``
   (50 ms): the full matrix's ``adcs_source`` restart row then took exactly its 60 s bound.
"""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from lct_ff.bench import faults

RATE_HZ = 200.0
PERIOD_NS = 5_000_000
EPOCH_NS = 1_700_000_000 * 10 ** 9
#: a judgement's wall time on the matrix's host per second of this process's CPU: the live
#: run was at a load average of 3-7 on 2 cores beside the graph's five node processes, which
#: leaves the bench process a quarter of a core or more
HOST_SHARE_FACTOR = 4.0


def _msg(t_ns: int, v=(0.0, 0.0, 0.0)):
    stamp = SimpleNamespace(sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9)
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp),
                           vector=SimpleNamespace(x=v[0], y=v[1], z=v[2]))


class _Graph:
    rate_hz = RATE_HZ
    epoch_ns = EPOCH_NS

    def __init__(self):
        self.monitor = SimpleNamespace(msgs={'/fsm/command': []},
                                       recv_ns={'/fsm/command': []})

    def add(self, t_ns: int, recv_ns: int, v=(0.0, 0.0, 0.0)) -> None:
        self.monitor.msgs['/fsm/command'].append(_msg(t_ns, v))
        self.monitor.recv_ns['/fsm/command'].append(recv_ns)


def _reference(t, recv, v, grid, t0, t1, t_ref, theta, steady_n):
    """The judge's definition, one stamp at a time."""
    sel = [(ti, ri, vi) for ti, ri, vi in zip(t, recv, v) if t0 <= ti <= t1]
    in_limits = all(math.isfinite(x) and abs(x) <= theta + 1e-12
                    for _, _, vi in sel for x in vi[:2])
    first = {}
    for ti, ri, _ in sel:
        first[ti] = min(first.get(ti, ri), ri)
    good = [g in first and first[g] - g <= faults.LATE_S * 1e9 for g in grid]
    recovery = None
    for i, g in enumerate(grid):
        if i + steady_n > len(grid):
            break
        if g >= t_ref and all(good[i:i + steady_n]):
            recovery = max(0.0, (g - t_ref) * 1e-9)
            break
    return {'lost': sum(g not in first for g in grid), 'expected': len(grid),
            'in_limits': in_limits, 'recovery_s': recovery}


def _judge(g: _Graph, t0, t1, t_ref, theta=0.1):
    out = faults.Output(g, theta)
    return out, out.judge(t0, t1, t_ref)


@pytest.mark.parametrize('seed', range(6))
def test_judge_agrees_with_the_per_stamp_reference(seed):
    rng = np.random.default_rng(seed)
    g = _Graph()
    n = 1500
    stamps = EPOCH_NS + np.arange(n, dtype=np.int64) * PERIOD_NS
    keep = rng.random(n) > 0.03                      # some stamps lost
    late = rng.random(n) < 0.02                      # some late beyond LATE_S
    delay = np.where(late, rng.integers(51, 300, n), rng.integers(0, 50, n)) * 1_000_000
    rows = [(int(s), int(s + d)) for s, d, k in zip(stamps, delay, keep) if k]
    dup = rng.choice(len(rows), 20, replace=False)    # a stamp commanded twice, later
    rows += [(rows[i][0], rows[i][1] + int(rng.integers(1, 200)) * 1_000_000) for i in dup]
    rows.sort(key=lambda r: r[1])                     # the monitor appends in receipt order
    vals = rng.uniform(-0.05, 0.05, (len(rows), 3))
    if seed % 2:
        vals[len(rows) // 2, 0] = 0.2                 # one command beyond the limit
    for (t, r), v in zip(rows, vals):
        g.add(t, r, v)
    t0 = EPOCH_NS + 100 * PERIOD_NS + 1
    t1 = EPOCH_NS + 1400 * PERIOD_NS
    t_ref = EPOCH_NS + 300 * PERIOD_NS
    out, got = _judge(g, t0, t1, t_ref)
    t, recv, v = out.arrays()
    want = _reference(t.tolist(), recv.tolist(), v.tolist(), out.grid(t0, t1).tolist(),
                      t0, t1, t_ref, 0.1, 200)
    assert got == want


@pytest.mark.parametrize('case, delays_ms, recovery_s', [
    # stamps 0..599 (3 s) judged from stamp 0; None: no command for that stamp
    ('always on time', [3] * 600, 0.0),
    ('late for 0.5 s, then on time', [120] * 100 + [3] * 500, 0.5),
    ('exactly LATE_S is on time', [50] * 600, 0.0),
    ('1 ms past LATE_S is late', [51] * 600, None),
    ('a late command every 0.5 s never steady', ([3] * 99 + [80]) * 6, None),
    ('lost for 1 s, then steady', [None] * 200 + [3] * 400, 1.0),
    ('steady for less than STEADY_S at the end', [None] * 401 + [3] * 199, None),
])
def test_judge_edge_cases(case, delays_ms, recovery_s):
    g = _Graph()
    for k, d in enumerate(delays_ms):
        if d is not None:
            t = EPOCH_NS + k * PERIOD_NS
            g.add(t, t + d * 1_000_000)
    t1 = EPOCH_NS + (len(delays_ms) - 1) * PERIOD_NS
    _, got = _judge(g, EPOCH_NS, t1, EPOCH_NS)
    assert got['expected'] == len(delays_ms)
    assert got['lost'] == sum(d is None for d in delays_ms)
    if recovery_s is None:
        assert got['recovery_s'] is None, case
    else:
        assert got['recovery_s'] == pytest.approx(recovery_s, abs=1e-9), case


def test_restart_row_judging_does_not_make_the_output_late():
    history_s, late_s, late_ns = 400.0, 3.5, 120_000_000
    g = _Graph()
    out = faults.Output(g, 0.1)
    n_hist = int(history_s * RATE_HZ)
    for k in range(n_hist):
        t = EPOCH_NS + k * PERIOD_NS
        g.add(t, t + 3_000_000)
    out.arrays()        # the matrix judged every earlier row: the history is converted
    t_restart = EPOCH_NS + n_hist * PERIOD_NS
    # natural receipt of each command after the restart: late while the host starts the
    # process, then on time
    k_next = n_hist
    now = t_restart
    check_at = now + int(0.5e9)
    stalls = []
    recovery = None
    while now < t_restart + int(60e9):
        # the monitor spins until the next check: every command that arrived by then
        while True:
            t = EPOCH_NS + k_next * PERIOD_NS
            natural = t + (late_ns if t < t_restart + int(late_s * 1e9) else 3_000_000)
            if natural > check_at:
                break
            # stamped when the monitor's callback ran: after a judgement that covered it
            stalled = [s1 for s0, s1 in stalls if s0 <= natural < s1]
            g.add(t, stalled[0] if stalled else natural)
            k_next += 1
        now = check_at
        c0 = time.process_time()
        j = out.judge(t_restart, now - int(0.3e9), t_restart)      # _steady_since_restart
        took_ns = int((time.process_time() - c0) * HOST_SHARE_FACTOR * 1e9)
        stalls.append((now, now + took_ns))
        if j['recovery_s'] is not None:
            recovery = j['recovery_s']
            break
        check_at = now + took_ns + int(0.5e9)
    longest_ms = max(s1 - s0 for s0, s1 in stalls) * 1e-6
    assert recovery is not None, (
        f'never steady within 60 s: the judgements stalled the monitor up to '
        f'{longest_ms:.0f} ms each, more than LATE_S {faults.LATE_S * 1e3:.0f} ms')
    # the first stamp on time after the late start: exact to the grid
    assert recovery == pytest.approx(late_s, abs=PERIOD_NS * 1e-9), longest_ms
