"""The fault matrix: every class of fault against a live graph (``scripts/
fault_matrix.py``).

The graph is the simulated bench (:class:`lct_ff.bench.BenchGraph`: five node processes
over Fast DDS, the paper scenario at 200 Hz). An injector node in the bench process publishes
the faults on the real topics, next to the real publishers; the bench monitor watches
``/fsm/command`` (the output) and ``/diagnostics``. Each row reports:

- **alive**: every node process still runs after the fault (a restart class: runs again);
- **counted**: what the nodes counted against what was sent (``rejected/<reason>`` deltas on
  ``/diagnostics``), or the class's own evidence (exit code, restored bias, decoder counters);
- **in limits**: every command received during the row is finite and within the mechanical
  range (``theta_mech_max_deg``);
- **lost**: grid stamps ``epoch + k / rate`` in the row's window without any command;
- **recovery**: from the end of the fault (the restart for a restart class) to the first grid
  stamp from which every command of the next :data:`STEADY_S` arrived, none later than
  :data:`LATE_S` after its stamp (0 when the output never left that state).

Why this file is longer than 250 lines: each fault class is a short method of one
:class:`FaultMatrix` that shares the live graph, the output judge and the diagnostics
readers; split over modules they would pass that state around for no reader's benefit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from lct_ff.bench import BenchGraph, BenchOptions
from lct_ff.bench.config import SOURCES, declared_only, write_ros_yaml
from lct_ff.bench.graph import _commands
from lct_ff.bench.proc import stop
from lct_ff.core.quaternion import quat_angle
from lct_ff.drivers import frames as fr
from lct_ff.errors import LctFfError

#: "steady" output: every grid stamp for this long has its command, none late
STEADY_S = 1.0
#: a command received more than this after its stamp is late (the bench's p99 is ~4 ms on
#: a loaded 2-core host, its max ~17 ms)
LATE_S = 0.05
#: 2038-01-19T03:14:07Z, the largest int32 second
Y2038_NS = (2 ** 31 - 1) * 1_000_000_000

#: the flood of the issue: 5000 bad messages per second for 2 s
FLOOD_RATE_HZ = 5000.0
FLOOD_S = 2.0


@dataclass
class Row:
    """One line of the fault matrix."""

    fault: str
    target: str
    alive: bool = True
    counted: str = ''
    in_limits: bool = True
    lost: int = 0
    expected: int = 0
    recovery_s: float | None = 0.0
    note: str = ''
    extra: dict = field(default_factory=dict)
    #: commands sent (``/fsm/dac``) whose estimate was off the truth by more than
    #: ``bound_deg`` at their stamp (None: not judged)
    bad: int | None = None
    sent: int = 0
    bound_deg: float | None = None
    max_error_deg: float | None = None
    #: from the fault until every command sent stays inside the no-fault band (2x its p99)
    band_recovery_s: float | None = None

    def cells(self) -> list[str]:
        rec = 'never' if self.recovery_s is None else f'{self.recovery_s:.3f} s'
        lost = f'{self.lost} of {self.expected}' if self.expected else str(self.lost)
        if self.bad is None:
            bad = '-'
        else:
            bad = (f'{self.bad} of {self.sent} (> {self.bound_deg:.3g} deg; max '
                   f'{self.max_error_deg:.3g})' if self.max_error_deg is not None
                   else f'{self.bad} of {self.sent}')
        band = ('-' if self.bad is None else 'never' if self.band_recovery_s is None
                else f'{self.band_recovery_s:.2f} s')
        return [self.fault, self.target, 'yes' if self.alive else 'NO', self.counted,
                'yes' if self.in_limits else 'NO', bad, lost, rec, band]

    def to_dict(self) -> dict:
        return {'fault': self.fault, 'target': self.target, 'alive': self.alive,
                'counted': self.counted, 'in_limits': self.in_limits, 'lost': self.lost,
                'expected': self.expected, 'recovery_s': self.recovery_s, 'note': self.note,
                'bad_commands': self.bad, 'commands_sent': self.sent,
                'bound_deg': self.bound_deg, 'max_error_deg': self.max_error_deg,
                'band_recovery_s': self.band_recovery_s, **self.extra}


HEADER = ['fault', 'input / node', 'alive', 'what the diagnostics said (counted)',
          'output in limits', 'commands sent with error above bound', 'lost',
          'recovery (steady output)', 'error back in the no-fault band']


def format_table(rows) -> str:
    """The matrix as a Markdown table."""
    lines = ['| ' + ' | '.join(HEADER) + ' |', '|' + '---|' * len(HEADER)]
    lines += ['| ' + ' | '.join(r.cells()) + ' |' for r in rows]
    return '\n'.join(lines)


# --------------------------------------------------------------------------------------------
# inputs: topic, message type, the stamp prefix its receivers count under, receivers, frame
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Input:
    topic: str
    kind: str                    # 'vector' or 'quaternion'
    prefix: str                  # the reject-reason prefix of the receiving nodes
    nodes: tuple[str, ...]       # the nodes that subscribe it
    frame: str                   # the frame the receivers expect
    latched: bool = False
    adcs: bool = False


INPUTS = {
    'gyro_raw': Input('/gyro/rate_raw', 'vector', 'gyro', ('gyro_calibrator',), 'gyro'),
    'gyro_rate': Input('/gyro/rate', 'vector', 'gyro', ('attitude_propagator',), 'lct_body'),
    'adcs': Input('/adcs/attitude', 'quaternion', 'adcs',
                  ('gyro_calibrator', 'attitude_propagator'), 'hexapod', adcs=True),
    'lct_attitude': Input('/lct/attitude', 'quaternion', 'attitude', ('fsm_commander',),
                          'lct_body'),
    'target': Input('/lct/target_attitude', 'quaternion', 'target', ('fsm_commander',),
                    'hexapod', latched=True),
}


class Injector:
    """Publishers of bad messages on the graph's input topics, in the bench process.

    Messages are prebuilt CDR bytes (``lct_ff.ros.convert``'s writers) published raw, so a
    flood of 5000 msg/s costs the injector little; it runs in its own thread, paced on the
    wall clock.
    """

    def __init__(self, node):
        # lazy: rclpy is slow to import; only __init__() needs it
        from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

        # lazy: lct_ff.ros.qos loads rclpy at import; only __init__() needs it
        from lct_ff.ros.qos import ADCS_QOS, LATCHED_QOS, STREAM_QOS
        self.node = node
        self.pubs = {}
        for name, inp in INPUTS.items():
            mtype = Vector3Stamped if inp.kind == 'vector' else QuaternionStamped
            qos = LATCHED_QOS if inp.latched else ADCS_QOS if inp.adcs else STREAM_QOS
            self.pubs[name] = node.create_publisher(mtype, inp.topic, qos)

    def matched(self) -> bool:
        return all(p.get_subscription_count() >= len(INPUTS[n].nodes)
                   for n, p in self.pubs.items())

    @staticmethod
    def message(name: str, t_ns: int, bad: str = '', frame: str | None = None) -> bytes:
        """One serialized message for input ``name`` at ``t_ns``: ``bad`` = '' (a valid
        value), 'nan'."""
        # lazy: lct_ff.ros loads rclpy at import; only message() needs it
        from lct_ff.ros import convert
        inp = INPUTS[name]
        frame = inp.frame if frame is None else frame
        if inp.kind == 'vector':
            v = (math.nan, 0.0, 0.0) if bad == 'nan' else (0.0, 0.0, 0.0)
            return convert.Vector3StampedWriter(frame).fill(t_ns, v)
        q = (math.nan, 0.0, 0.0, 1.0) if bad == 'nan' else (0.0, 0.0, 0.0, 1.0)
        return convert.QuaternionStampedWriter(frame).fill(t_ns, q)

    def publish(self, name: str, data: bytes) -> None:
        self.pubs[name].publish(data)

    def flood(self, name: str, rate_hz: float, duration_s: float) -> dict:
        """Publish NaN messages on ``name`` at ``rate_hz`` for ``duration_s`` (own thread
        started and joined here; the caller spins meanwhile through ``spin``)."""
        period = 1.0 / rate_hz
        n_total = int(round(rate_hz * duration_s))
        sent = [0]

        def run():
            t0 = time.monotonic()
            for k in range(n_total):
                target = t0 + k * period
                while (dt := target - time.monotonic()) > 0:
                    time.sleep(min(dt, 0.001))
                # stamped now: only the NaN is wrong
                self.pubs[name].publish(self.message(name, time.time_ns(), 'nan'))
                sent[0] += 1
        th = threading.Thread(target=run, name='fault-flood', daemon=True)
        th.start()
        return {'thread': th, 'sent': sent}


# --------------------------------------------------------------------------------------------
# the output, judged on the grid
# --------------------------------------------------------------------------------------------
class Output:
    """``/fsm/command`` as the monitor received it: stamps, receipt times, values.

    The monitor stamps a command's receipt when its callback runs, in the thread that also
    runs every judgement of the matrix: while :meth:`judge` computes, commands queue and are
    stamped late by the judgement's own duration. So a judgement must cost little and the
    same whatever the length of the run: the commands are kept in growing numpy buffers
    (appended to, never rebuilt from lists) and judged with array operations. (Rebuilt from
    the run's lists and judged in Python loops, one judgement cost 90-200 ms after the
    matrix's first 230 s, against the 50 ms :data:`LATE_S`: a restart whose output started
    late then stayed "late" on the matrix's own account, 2 judgements a second, until the
    row's 60 s bound.)
    """

    def __init__(self, graph, theta_max_rad: float):
        self.g = graph
        self.theta_max_rad = theta_max_rad
        self.period_ns = int(round(1e9 / graph.rate_hz))
        self._n = 0
        self._t = np.zeros(0, np.int64)
        self._recv = np.zeros(0, np.int64)
        self._v = np.zeros((0, 3))

    def _grow(self, n: int) -> None:
        if n > self._t.size:
            cap = max(n, 2 * self._t.size, 4096)
            for name in ('_t', '_recv', '_v'):
                a = getattr(self, name)
                b = np.zeros((cap,) + a.shape[1:], a.dtype)
                b[:self._n] = a[:self._n]
                setattr(self, name, b)

    def arrays(self):
        """Stamps, receipt times (ns) and values of every command so far (views of the
        buffers; only the messages new since the last call are converted)."""
        # lazy: lct_ff.ros loads rclpy at import; only arrays() needs it
        from lct_ff.ros import convert
        msgs = self.g.monitor.msgs['/fsm/command']
        recv = self.g.monitor.recv_ns['/fsm/command']
        n0, n1 = self._n, min(len(msgs), len(recv))
        if n1 > n0:
            self._grow(n1)
            t, v = convert.vector3_batch(msgs[n0:n1])
            self._t[n0:n1] = t
            self._v[n0:n1] = v
            self._recv[n0:n1] = recv[n0:n1]
            self._n = n1
        n = self._n
        return self._t[:n], self._recv[:n], self._v[:n]

    def grid(self, t0_ns: int, t1_ns: int) -> np.ndarray:
        e, p = self.g.epoch_ns, self.period_ns
        k0 = max(0, -(-(t0_ns - e) // p))
        k1 = (t1_ns - e) // p
        return e + np.arange(k0, k1 + 1, dtype=np.int64) * p

    def judge(self, t0_ns: int, t1_ns: int, t_ref_ns: int) -> dict:
        """Lost, in-limits over [t0, t1]; recovery after ``t_ref``."""
        t, recv, v = self.arrays()
        return judge_commands(t, recv, v, self.grid(t0_ns, t1_ns), t0_ns, t1_ns, t_ref_ns,
                              self.theta_max_rad, self.period_ns)


def judge_commands(t: np.ndarray, recv: np.ndarray, v: np.ndarray, grid: np.ndarray,
                   t0_ns: int, t1_ns: int, t_ref_ns: int, theta_max_rad: float,
                   period_ns: int) -> dict:
    """:meth:`Output.judge` on arrays: commands (stamps ``t``, receipts ``recv``, ns; values
    ``v``, rad) against the grid stamps of [t0, t1].

    ``lost``: grid stamps without a command; ``in_limits``: every command of the window
    finite and within ``theta_max_rad``; ``recovery_s``: from ``t_ref`` to the first grid
    stamp from which every one of the next :data:`STEADY_S` has a command whose first receipt
    is at most :data:`LATE_S` after its stamp (None if there is none yet).
    """
    sel = (t >= t0_ns) & (t <= t1_ns)
    ts, rs = t[sel], recv[sel]
    vals = v[sel, :2]
    in_limits = bool(np.all(np.isfinite(vals))
                     and np.all(np.abs(vals) <= theta_max_rad + 1e-12))
    # per stamp the first receipt (a stamp commanded twice: the first one counts); the
    # commands of one publisher arrive in stamp order, so the sort is rarely needed
    if ts.size > 1 and not np.all(ts[1:] > ts[:-1]):
        order = np.lexsort((rs, ts))
        ts, rs = ts[order], rs[order]
        first = np.ones(ts.size, bool)
        first[1:] = ts[1:] != ts[:-1]
        ts, rs = ts[first], rs[first]
    i = np.searchsorted(ts, grid)
    present = i < ts.size
    present[present] = ts[i[present]] == grid[present]
    good = np.zeros(grid.size, bool)
    good[present] = rs[i[present]] - grid[present] <= LATE_S * 1e9
    steady_n = int(round(STEADY_S * 1e9 / period_ns))
    recovery = None
    if grid.size >= steady_n:
        runs = np.concatenate(([0], np.cumsum(good)))
        steady = (runs[steady_n:] - runs[:-steady_n]) == steady_n    # good[i:i + n] all
        cand = np.nonzero(steady & (grid[:steady.size] >= t_ref_ns))[0]
        if cand.size:
            recovery = max(0.0, float(grid[cand[0]] - t_ref_ns) * 1e-9)
    return {'lost': int((~present).sum()), 'expected': int(grid.size),
            'in_limits': in_limits, 'recovery_s': recovery}


class Pointing:
    """The commands *sent* (``/fsm/dac``: a withheld one is not published there) against the
    truth: the estimate (``/lct/attitude``) each was computed from, at its stamp, against
    ``/truth/attitude`` at the same stamp (the source publishes the reference on the gyro
    grid; the truth is never clock-stepped)."""

    def __init__(self, graph):
        self.g = graph
        self._n = {t: 0 for t in ('/fsm/dac', '/lct/attitude', '/truth/attitude')}
        self._dac: list[int] = []
        self._est: dict[int, np.ndarray] = {}
        self._truth: dict[int, np.ndarray] = {}

    def _update(self) -> None:
        # lazy: lct_ff.ros loads rclpy at import; only _update() needs it
        from lct_ff.ros import convert
        m = self.g.monitor.msgs
        for topic in self._n:
            msgs = m[topic]
            n0, n1 = self._n[topic], len(msgs)
            if n1 <= n0:
                continue
            self._n[topic] = n1
            if topic == '/fsm/dac':
                t, _ = convert.vector3_batch(msgs[n0:n1])
                self._dac.extend(int(x) for x in t)
            else:
                t, q = convert.quaternion_batch(msgs[n0:n1])
                box = self._est if topic == '/lct/attitude' else self._truth
                box.update(zip((int(x) for x in t), q))

    def errors(self, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Stamps and errors (rad) of the commands sent in [t0, t1] with a known truth."""
        self._update()
        ts = [t for t in self._dac if t0_ns <= t <= t1_ns and t in self._est
              and t in self._truth]
        if not ts:
            return np.zeros(0, np.int64), np.zeros(0)
        est = np.array([self._est[t] for t in ts])
        tru = np.array([self._truth[t] for t in ts])
        return np.asarray(ts, np.int64), np.asarray(quat_angle(est, tru), float)


def band_recovery(t: np.ndarray, err: np.ndarray, t_ref_ns: int, band_rad: float):
    """Seconds from ``t_ref`` to the first command sent after which every one stays inside
    the band (0 if none left it; None if the last one is still outside)."""
    out = np.nonzero((err > band_rad) & (t >= t_ref_ns))[0]
    if out.size == 0:
        return 0.0
    after = t[t > t[out[-1]]]
    return None if after.size == 0 else max(0.0, (after[0] - t_ref_ns) * 1e-9)


def diag_values(graph, node: str) -> dict:
    st = graph.monitor.diagnostics.get(node)
    return {kv.key: kv.value for kv in st.values} if st is not None else {}


def diag_level(graph, node: str) -> int:
    # lazy: lct_ff.ros.diagnostics loads rclpy at import; only diag_level() needs it
    from lct_ff.ros.diagnostics import level_int
    st = graph.monitor.diagnostics.get(node)
    return -1 if st is None else level_int(st.level)


def _rejected(graph, node: str, reason: str) -> int:
    return int(diag_values(graph, node).get(f'rejected/{reason}', 0))


# --------------------------------------------------------------------------------------------
# the matrix
# --------------------------------------------------------------------------------------------
class FaultMatrix:
    """Runs the classes one after the other on one live graph.

    Parameters
    ----------
    run_dir : Path
    classes : sequence of str
        Any of :data:`CLASSES`.
    flood_s, flood_rate_hz : float
        The flood (the issue's: 2 s at 5000 msg/s).
    """

    def __init__(self, run_dir: Path, classes=None, flood_s: float = FLOOD_S,
                 flood_rate_hz: float = FLOOD_RATE_HZ, inputs=None, restart_nodes=None,
                 progress=None):
        self.run_dir = Path(run_dir)
        self.classes = list(classes or CLASSES)
        unknown = set(self.classes) - set(CLASSES)
        if unknown:
            raise LctFfError(f'unknown fault classes {sorted(unknown)}; known: '
                             f'{", ".join(CLASSES)}')
        self.flood_s, self.flood_rate_hz = float(flood_s), float(flood_rate_hz)
        self.inputs = list(inputs or INPUTS)
        self.restart_nodes = list(restart_nodes or RESTART_NODES)
        self.rows: list[Row] = []
        self._progress = progress or (lambda text: None)

    def run(self) -> list[Row]:
        opts = BenchOptions(duration_s=3600.0, run_dir=self.run_dir, quiet=True,
                            monitor_topics=('/fsm/command', '/gyro/bias', '/adcs/attitude',
                                            '/fsm/dac', '/lct/attitude', '/truth/attitude'),
                            # online: every covered window is accepted, so there is a
                            # learned bias for the restart to keep (online_limited rejects
                            # most windows of the paper's motion)
                            extra_overrides={'gyro_calibrator': {
                                'mode': 'online',
                                'state_file': str(self.run_dir / 'gyro_calibrator.state.json')
                            }})
        with BenchGraph(opts) as g:
            self.g = g
            theta = math.radians(float(g.params['fsm_commander'].get('theta_mech_max_deg',
                                                                       5.0)))
            self.out = Output(g, theta)
            self.inj = Injector(g.monitor.node)
            if not g.spin_until(self.inj.matched, 60.0):
                raise LctFfError('the injector found no subscribers on the input topics')
            # output flowing before the first fault, and the first diagnostics of every node;
            # steady output (none late) if the host allows it within 60 s
            msgs = g.monitor.msgs['/fsm/command']
            if not g.spin_until(lambda: len(msgs) >= 400 and len(g.monitor.diagnostics) >= 5,
                                120.0):
                raise LctFfError(f'no output before the faults ({len(msgs)} commands, '
                                 f'diagnostics from {sorted(g.monitor.diagnostics)})')
            steady = g.spin_until(lambda: self._steady_since(time.time_ns() - int(2e9)), 60.0)
            self.note = '' if steady else 'output not steady before the faults (host load)'
            self._progress(f'before the faults: {self._last_2s()}')
            self.pointing = Pointing(g)
            self._baseline()
            for cls in self.classes:
                try:
                    getattr(self, f'_class_{cls}')()
                except LctFfError as exc:
                    # one class that cannot run (a node that does not answer on a host at
                    # load 30) must not hide the others: a row says why
                    row = Row(f'{cls} (not run)', '-', alive=self._alive(),
                              counted=f'class failed: {exc}')
                    self.rows.append(row)
                    self._progress(' | '.join(row.cells()))
        return self.rows

    # ------------------------------------------------------------------ helpers
    def _baseline(self) -> None:
        """The no-fault band: the p99 of the error of the commands sent in the 5 s before the
        first fault (``band`` = 2x it)."""
        t0 = time.time_ns()
        self._wait(BASELINE_S)
        _, err = self.pointing.errors(t0, time.time_ns() - int(0.3e9))
        self.p99_rad = float(np.quantile(err, 0.99)) if err.size else math.nan
        self.band_rad = 2.0 * self.p99_rad
        self._progress(f'no-fault band: p99 {math.degrees(self.p99_rad):.4f} deg over '
                       f'{err.size} commands sent; band (2x) {math.degrees(self.band_rad):.4f}'
                       ' deg')

    def _judge_pointing(self, row: Row, t0_ns: int, t1_ns: int, bound_rad: float) -> None:
        t, err = self.pointing.errors(t0_ns, t1_ns)
        row.sent = int(err.size)
        row.bad = int((err > bound_rad).sum())
        row.bound_deg = math.degrees(bound_rad)
        row.max_error_deg = float(np.degrees(err.max())) if err.size else None
        row.band_recovery_s = band_recovery(t, err, t0_ns, self.band_rad)
        # where the time in band_recovery_s went (JSON only): the commands sent outside the
        # band, first and last (s after t0), and the longest pause in what was sent
        out = t[err > self.band_rad]
        if out.size:
            row.extra['out_of_band_s'] = [float(out[0] - t0_ns) * 1e-9,
                                          float(out[-1] - t0_ns) * 1e-9, int(out.size)]
        # (the window's ends count: output that stopped and did not come back is a pause)
        ts = np.concatenate(([t0_ns], np.sort(t), [t1_ns]))
        i = int(np.argmax(np.diff(ts)))
        row.extra['longest_pause_s'] = [float(ts[i] - t0_ns) * 1e-9,
                                        float(ts[i + 1] - ts[i]) * 1e-9]

    def _steady_since(self, t_ns: int) -> bool:
        now = time.monotonic()
        if now < getattr(self, '_next_check', 0.0):
            return False
        self._next_check = now + 0.5            # judging costs the monitor time: 2 Hz
        if self.g.epoch_ns is None or time.time_ns() < self.g.epoch_ns + int(2.5e9):
            return False
        j = self.out.judge(t_ns, time.time_ns() - int(0.2e9), t_ns)
        return (j['recovery_s'] is not None and j['recovery_s'] <= self.out.period_ns * 1e-9
                and j['lost'] == 0)

    def _steady_since_restart(self, t_start_ns: int) -> bool:
        now = time.monotonic()
        if now < getattr(self, '_next_check', 0.0):
            return False
        self._next_check = now + 0.5
        t1 = time.time_ns() - int(0.3e9)
        return self.out.judge(t_start_ns, t1, t_start_ns)['recovery_s'] is not None

    def _last_2s(self) -> dict:
        t = time.time_ns()
        return self.out.judge(t - int(2.2e9), t - int(0.2e9), t - int(2.2e9))

    def _wait(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.g.spin_until(lambda: time.monotonic() >= end, seconds + 5.0)

    def _wait_diag(self, seconds: float = 20.0) -> None:
        """Until every node has published /diagnostics after now (1 Hz; the bound is for a
        stalled host, where a report can come seconds late)."""
        t = time.time_ns()
        at = self.g.monitor.diagnostics_at
        self.g.spin_until(lambda: all(at.get(n, 0) > t for n in _CHAIN_DIAG), seconds + 2.0)

    def _alive(self) -> bool:
        return all(p.poll() is None for p in self.g.procs.values())

    def _finish(self, row: Row, t0_ns: int, t_ref_ns: int, bound_rad: float | None = None,
                wait_s: float = STEADY_S + 2.0) -> None:
        # the window: the fault and STEADY_S + 2 s after it (recovery needs STEADY_S)
        self._wait(wait_s)
        t1 = time.time_ns() - int(0.3e9)
        j = self.out.judge(t0_ns, t1, t_ref_ns)
        row.alive = row.alive and self._alive()
        row.in_limits, row.lost, row.expected = j['in_limits'], j['lost'], j['expected']
        row.recovery_s = j['recovery_s']
        if bound_rad is not None:
            self._judge_pointing(row, t0_ns, t1, bound_rad)
        self.rows.append(row)
        self._progress(' | '.join(row.cells()))

    def _holds(self) -> tuple[int, float]:
        """The commander's holds so far (the last good command held, nothing sent) and the
        last one's length (s)."""
        v = diag_values(self.g, 'fsm_commander')
        return int(v.get('holds', 0)), float(v.get('hold_last_s', 0.0))

    def _holds_said(self, before: int) -> str:
        n, last = self._holds()
        return (f'fsm_commander: {n - before} holds of the last good command'
                + (f' (last {last:.2f} s)' if n > before else ''))

    def _counts(self, inp: Input, reason: str) -> dict:
        return {n: _rejected(self.g, n, f'{inp.prefix}_{reason}') for n in inp.nodes}

    def _counted(self, inp: Input, reason: str, before: dict, sent: int) -> str:
        # /diagnostics is 1 Hz and late on a loaded host: until every receiver counted all
        # that was sent, or 60 s (a node working through a flood's queue on a host at load
        # 10+ takes seconds; the bound costs nothing when the count is in), then one more
        # report (a flood's count may still grow)
        self._wait_diag()
        deadline = time.monotonic() + 60.0
        self.g.spin_until(lambda: time.monotonic() > deadline or all(
            self._counts(inp, reason)[n] - before[n] >= sent for n in inp.nodes), 65.0)
        self._wait_diag()
        after = self._counts(inp, reason)
        parts = [f'{after[n] - before[n]}/{sent} {n}' for n in inp.nodes]
        return f'{reason}: ' + ', '.join(parts)

    # ------------------------------------------------------------------ the classes
    def _class_future(self) -> None:
        """One message stamped 2038-01-19 on each input."""
        for name in self.inputs:
            inp = INPUTS[name]
            before = self._counts(inp, 'future')
            t0 = time.time_ns()
            self.inj.publish(name, self.inj.message(name, Y2038_NS))
            row = Row('stamp 2038-01-19', inp.topic)
            row.counted = self._counted(inp, 'future', before, 1)
            levels = {n: diag_level(self.g, n) for n in inp.nodes}
            row.extra['levels'] = levels
            row.counted += ('; ERROR' if all(v == 2 for v in levels.values())
                            else f'; levels {levels}')
            self._finish(row, t0, t0)

    def _class_frame(self) -> None:
        """One otherwise valid message with a wrong frame_id on each input."""
        for name in self.inputs:
            inp = INPUTS[name]
            before = self._counts(inp, 'frame')
            t0 = time.time_ns()
            self.inj.publish(name, self.inj.message(name, t0 - int(0.5e9), frame='wrong'))
            row = Row('wrong frame_id', inp.topic)
            row.counted = self._counted(inp, 'frame', before, 1)
            self._finish(row, t0, t0)

    def _class_flood(self) -> None:
        """5000 NaN msg/s for 2 s on each input."""
        for name in self.inputs:
            inp = INPUTS[name]
            before = self._counts(inp, 'malformed')
            t0 = time.time_ns()
            f = self.inj.flood(name, self.flood_rate_hz, self.flood_s)
            self.g.spin_until(lambda f=f: not f['thread'].is_alive(), self.flood_s + 30.0)
            t_end = time.time_ns()
            row = Row(f'NaN flood {self.flood_rate_hz:g}/s x {self.flood_s:g} s', inp.topic)
            sent = f['sent'][0]
            row.extra['flood_sent'] = sent
            row.extra['flood_achieved_hz'] = sent / ((t_end - t0) * 1e-9)
            row.counted = self._counted(inp, 'malformed', before, sent)
            self._finish(row, t0, t_end)

    def _class_restart(self) -> None:
        """SIGKILL of each chain node, restarted at once."""
        for name in self.restart_nodes:
            bias_before = self._saved_bias()
            t0 = time.time_ns()
            self.g.kill(name, signal.SIGKILL)
            t_start = time.time_ns()
            # a source needs the epoch in its file (it was -1 at the start); the others
            # restart exactly as they started

            # lazy: lct_ff.ros.node loads rclpy at import; only _class_restart() needs it
            from lct_ff.ros.node import STARTUP_TRACE_ENV
            env, self.g.env = self.g.env, {**self.g.env, STARTUP_TRACE_ENV: '1'}
            try:          # the restarted process logs its start-up events (restart_timeline)
                self.g.start(name, self._restart_command(name) if name in SOURCES else None)
            finally:
                self.g.env = env
            row = Row('SIGKILL + restart', name)
            log_from = len(self.g.log_text_full(name))
            if name == 'gyro_calibrator':
                n_bias = len(self.g.monitor.msgs['/gyro/bias'])
                self.g.spin_until(lambda n=n_bias: self._bias_after(n) is not None, 60.0)
                after = self._bias_after(n_bias)
                diff = (float(np.max(np.abs(after - bias_before)))
                        if after is not None and bias_before is not None else None)
                row.extra['bias_difference_rad_s'] = diff
                row.extra['bias_rad_s'] = (None if bias_before is None
                                           else [float(b) for b in bias_before])
                row.counted = ('bias restored, max |Δ| = '
                               f'{diff:.1e} rad/s' if diff is not None else 'no bias seen')
            else:
                row.counted = '-'
            # a restart takes the node's start-up (imports, DDS discovery): wait for the
            # output to be steady again, 60 s at most, before the row's window closes
            deadline = time.monotonic() + 60.0
            self.g.spin_until(lambda d=deadline, t=t_start: time.monotonic() > d
                              or self._steady_since_restart(t), 65.0)
            self._finish(row, t0, t_start)
            st = self.g.monitor.diagnostics.get(name)
            row.extra['status_after'] = (st.message if st is not None else 'none')
            # where the time went: the process's own start-up (its log line), the first
            # command stamped after the restart, then steady output (recovery)
            row.extra.update(restart_timeline(self.g.log_text_full(name)[log_from:],
                                              self.out, t_start, self.g.monitor))
            tl = row.extra
            parts = [f'spinning {tl["spinning_s"]:.2f} s' if tl['spinning_s'] is not None
                     else 'no start-up line',
                     f'first command {tl["first_command_s"]:.2f} s'
                     if tl['first_command_s'] is not None else 'no command']
            if tl.get('propagator_start'):
                parts.append(tl['propagator_start'])
            row.counted = (row.counted + '; ' if row.counted != '-' else '') + ', '.join(parts)

    def _class_params(self) -> None:
        """A node started into the live graph with a bad params file."""
        cases = [
            ('second params file, wrong type', 'rate_hz: "fast"', []),
            ('params file missing', None, []),
            ('params file broken YAML', '[', []),
            ('misspelt name', 'rate_hx: 200.0', []),
            ('misspelt name, --strict-params', 'rate_hx: 200.0', ['--strict-params']),
        ]
        for label, body, args in cases:
            t0 = time.time_ns()
            path = self.run_dir / f'params_case_{len(self.rows)}.yaml'
            if body is not None:
                key = '/fault_matrix/gyro_driver'
                text = (f'{key}:\n  ros__parameters:\n    {body}\n' if body != '['
                        else f'{key}: [\n')
                path.write_text(text)
            # the node named like the graph's own would be a second driver: a namespace
            cmd = [sys.executable, '-m', 'lct_ff.nodes.gyro_driver', *args, '--ros-args',
                   '-r', '__ns:=/fault_matrix', '--params-file',
                   str(self.g.run_dir / 'params.yaml'), '--params-file', str(path),
                   '-p', 'epoch_ns:=-1']
            code, err = self._start_node(cmd)
            lines = [ln for ln in err.strip().splitlines() if ln.strip()]
            ours = [ln for ln in lines if ln.startswith('gyro_driver: ')]
            row = Row('bad parameters', label)
            row.counted = f'exit {code}; ' + (ours[0] if ours else (lines[:1] or ['-'])[0])
            row.extra['stderr_lines'] = len(lines)
            row.extra['traceback'] = 'Traceback' in err
            row.alive = 'Traceback' not in err
            self._finish(row, t0, t0)

    def _class_merged(self) -> None:
        """Two adcs_attitude serial frames merged by one flipped delimiter bit."""
        q = (0.1, 0.2, 0.3, (1.0 - 0.14) ** 0.5)
        a, b = (fr.encode_frame(fr.AdcsAttitude(q), i, 1000 * i) for i in range(2))
        got = []
        for bit in range(8):
            w = bytearray(a + b)
            w[len(a) - 1] ^= 1 << bit
            dec = fr.FrameDecoder()
            got.append(([f.seq for f in dec.feed(bytes(w))], dec.stats.recovered))
        ok = all(seqs == [1] and rec == 1 for seqs, rec in got)
        t0 = time.time_ns()
        row = Row('merged serial frames', 'adcs_attitude x 2, 55 bytes')
        row.counted = ('later frame recovered for all 8 delimiter bits' if ok
                       else f'decoded {got}')
        row.extra['recovered_all_bits'] = ok
        self._finish(row, t0, t0)

    def _class_clock_step(self) -> None:
        """The clock of each source stepped by +-0.5 s, +-5 s, +-1 h (its stamps then go on
        steadily from the new value): no command sent from an estimate off by more than
        :data:`CLOCK_STEP_BOUND_DEG`; the error back inside the no-fault band within 5 s."""
        for source, inp, nodes in CLOCK_STEP_SOURCES:
            offset = 0.0
            for new in CLOCK_STEP_OFFSETS_S:
                step = new - offset
                before = {n: int(diag_values(self.g, n).get(f'events/{inp}_clock_step', 0))
                          for n in nodes}
                holds0 = self._holds()[0]
                t0 = self.g.set_parameters(source, {'clock_offset_s': float(new)})
                offset = new
                topic = '/adcs/attitude' if inp == 'adcs' else '/gyro/rate_raw'
                row = Row(f'clock step {step:+g} s', f'{source} ({topic})')
                self._finish(row, t0, t0, math.radians(CLOCK_STEP_BOUND_DEG),
                             wait_s=CLOCK_STEP_WINDOW_S)
                self._wait_diag()
                said = []
                for n in nodes:
                    v = diag_values(self.g, n)
                    k = int(v.get(f'events/{inp}_clock_step', 0)) - before[n]
                    ev = v.get('last_event', '')
                    size = ev.split('clock step of ')[1].split(' s')[0] if 'clock step of ' \
                        in ev else '?'
                    said.append(f'{n}: {k} step ({size} s)')
                said.append(self._holds_said(holds0))
                row.counted = '; '.join(said)
                row.extra['step_s'] = step

    def _class_saturation(self) -> None:
        """One second of gyro samples at full scale (``gyro_driver`` ``fault_full_scale_s``):
        flagged by the driver, the estimate marked invalid, nothing sent from it."""
        before = int(diag_values(self.g, 'attitude_propagator').get('gyro_saturated_samples',
                                                                    0))
        holds0 = self._holds()[0]
        t0 = self.g.set_parameters('gyro_driver', {'fault_full_scale_s': SATURATION_S})
        row = Row(f'gyro at full scale {SATURATION_S:g} s', 'gyro_driver (/gyro/rate_raw)')
        self._finish(row, t0, t0 + int(SATURATION_S * 1e9), self.band_rad,
                     wait_s=SATURATION_S + 4.0)
        self._wait_diag()
        drv = diag_values(self.g, 'gyro_driver')
        prop = diag_values(self.g, 'attitude_propagator')
        n = int(prop.get('gyro_saturated_samples', 0)) - before
        row.counted = (f'driver flagged {drv.get("flagged_samples", "?")}; propagator: {n} '
                       f'flagged samples, estimate invalid until the next ADCS update; '
                       + self._holds_said(holds0))
        self.g.set_parameters('gyro_driver', {'fault_full_scale_s': 0.0})

    def _class_disk_full(self) -> None:
        """A recorder writing into a small filesystem of its own (a tmpfs mounted here) until
        it is full: ERROR once, a readable bag marked incomplete, the graph keeps running."""
        row = Row('disk full (recorder)', f'tmpfs {DISK_FULL_BYTES >> 20} MiB')
        mnt = self.run_dir / 'small_disk'
        mnt.mkdir(exist_ok=True)
        r = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={DISK_FULL_BYTES}', 'tmpfs',
                            str(mnt)], capture_output=True, text=True)
        if r.returncode != 0:
            row.counted = f'skipped: cannot mount a tmpfs ({r.stderr.strip() or "not root"})'
            self.rows.append(row)
            self._progress(' | '.join(row.cells()))
            return
        bag = mnt / 'bag'
        log_path = self.run_dir / 'recorder_disk_full.log'
        try:
            with open(log_path, 'w') as log:
                t0 = time.time_ns()
                p = subprocess.Popen(
                    [sys.executable, '-m', 'lct_ff.nodes.recorder', '--ros-args',
                     '-p', f'output:={bag}', '-p', 'compression:=none',
                     '-p', 'exclude_regex:=/rosout|/parameter_events'],
                    stdout=log, stderr=subprocess.STDOUT, env=self.g.env)

                def failed():
                    st = self.g.monitor.diagnostics.get('recorder')
                    return p.poll() is not None or (st is not None and st.message.startswith(
                        'recording stopped'))
                self.g.spin_until(failed, 90.0)
                t_err = time.time_ns()
                self._wait(3.0)
                alive = p.poll() is None
                stop(p, timeout_s=30.0)
            text = log_path.read_text()
            # lazy: lct_ff.bag.reader loads mcap at import; only _class_disk_full() needs it
            from lct_ff.bag.reader import bag_info, read_metadata

            # lazy: lct_ff.bag.writer loads mcap at import; only _class_disk_full() needs it
            from lct_ff.bag.writer import RECORDING_METADATA
            errors = [ln for ln in text.splitlines() if '[ERROR]' in ln]
            try:
                n = bag_info(bag).message_count
                mark = read_metadata(bag, RECORDING_METADATA) or {}
                readable = f'bag readable, {n} messages, complete: {mark.get("complete", "?")}'
            except Exception as exc:  # noqa: BLE001 - reported in the row
                readable = f'bag NOT readable: {exc}'
            warned = 'low disk space' in text
            row.alive = alive
            row.counted = (f'{len(errors)} ERROR line(s)'
                           + (f' ("{errors[0].split("]: ", 1)[-1][:90]}...")' if errors else '')
                           + f'; {readable}; low-space WARN before: '
                           f'{"yes" if warned else "no"}; exit {p.returncode}')
            row.extra.update(error_lines=len(errors), low_space_warned=warned)
            self._finish(row, t0, t_err)
        finally:
            subprocess.run(['umount', '-l', str(mnt)], capture_output=True)
            shutil.rmtree(mnt, ignore_errors=True)

    def _start_node(self, cmd: list[str]) -> tuple:
        """Run ``cmd`` (a node); one that keeps running (a warning only) is stopped with
        SIGINT 3 s after its warning. Returns (exit code or 'ran (...)', stderr)."""
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True, env=self.g.env)
        err_lines: list[str] = []
        reader = threading.Thread(target=lambda: err_lines.extend(p.stderr), daemon=True)
        reader.start()
        deadline = time.monotonic() + 60.0
        warned: list[float] = []

        def done():
            if p.poll() is not None or time.monotonic() > deadline:
                return True
            if not warned and any(': warning: ' in ln and 'declares no parameter' in ln
                                  for ln in err_lines):
                warned.append(time.monotonic())
            return bool(warned) and time.monotonic() > warned[0] + 3.0
        self.g.spin_until(done, 65.0)
        if p.poll() is None:
            code = f'ran (stopped by SIGINT: {stop(p, timeout_s=20.0)})'
        else:
            code = p.returncode
        reader.join(5.0)
        return code, ''.join(err_lines)

    # ------------------------------------------------------------------ restart helpers
    def _restart_command(self, name: str) -> list[str]:
        """The node's command, with the epoch already set in its params file (a restarted
        source starts at once: it skips the samples of the time it was down)."""
        path = write_ros_yaml(self.g.run_dir / 'params_restart.yaml',
                              declared_only(self.g.params, self.g.opts.specs),
                              self.g.opts.namespace)
        return dict(_commands(self.g.opts, path, self.g.rate_hz))[name]

    def _saved_bias(self):
        """The calibrator's estimate as it saved it (a window may complete after the last
        /gyro/bias message: that carries the estimate in force at its ADCS update)."""
        path = self.run_dir / 'gyro_calibrator.state.json'
        try:
            return np.asarray(json.loads(path.read_text())['bias_rad_s'], float)
        except (OSError, ValueError, KeyError):
            return self._last_bias()

    def _last_bias(self):
        # lazy: lct_ff.ros loads rclpy at import; only _last_bias() needs it
        from lct_ff.ros import convert
        msgs = self.g.monitor.msgs['/gyro/bias']
        return convert.vector3_batch(msgs[-1:])[1][0] if msgs else None

    def _bias_after(self, n: int):
        # lazy: lct_ff.ros loads rclpy at import; only _bias_after() needs it
        from lct_ff.ros import convert
        msgs = self.g.monitor.msgs['/gyro/bias'][n:]
        return convert.vector3_batch(msgs[:1])[1][0] if msgs else None


_CHAIN_DIAG = ('gyro_calibrator', 'attitude_propagator', 'fsm_commander')


#: topics whose first message after a restart the timeline reports (as the monitor got it,
#: where it subscribes them)
TIMELINE_TOPICS = ('/gyro/rate_raw', '/gyro/rate', '/adcs/attitude', '/lct/attitude',
                   '/fsm/command')


def restart_timeline(log: str, out: Output, t_start_ns: int, monitor=None) -> dict:
    """A restart row's timeline (s after the restart): ``spinning_s``, the process's start-up
    as it logged it (:func:`lct_ff.ros.runner.process_age_s`: Python and imports,
    ``rclpy.init``, nodes; the rest of a recovery is discovery and the node's own wait);
    ``first_command_s``, the first ``/fsm/command`` received stamped after the restart; and
    for the propagator how it started (``propagator_start``: resumed from the histories, or
    not).

    ``trace``: the restarted process's start-up trace (``LCT_FF_STARTUP_TRACE``,
    :mod:`lct_ff.ros.node`: each subscription and publisher matched, first message in,
    first publish; process ages, s), and with ``monitor`` ``monitor_first``: per topic of
    :data:`TIMELINE_TOPICS` the first message stamped after the restart and when the
    monitor received it (s after the restart).
    """
    m = re.search(r'spinning ([0-9.]+) s after the process started \(Python and imports '
                  r'([0-9.]+) s, rclpy.init ([0-9.]+) s, nodes ([0-9.]+) s\)', log)
    tl = {'spinning_s': None, 'imports_s': None, 'rclpy_init_s': None, 'nodes_s': None}
    if m:
        tl.update(spinning_s=float(m.group(1)), imports_s=float(m.group(2)),
                  rclpy_init_s=float(m.group(3)), nodes_s=float(m.group(4)))
    t, recv, _ = out.arrays()
    after = (t > t_start_ns) & (recv > t_start_ns)
    tl['first_command_s'] = (float(recv[after].min() - t_start_ns) * 1e-9
                             if after.any() else None)
    m = re.search(r'start-up: (resumed from the history|the node publishes on live data|'
                  r'no usable history)[^\n]*', log)
    if m:
        tl['propagator_start'] = {'resumed from the history': 'resumed from the histories',
                                  'the node publishes on live data': 'on a live update',
                                  'no usable history': 'no usable history'}[m.group(1)]
        tl['propagator_start_detail'] = m.group(0)
    tl['trace'] = {ev: float(age) for ev, age in
                   re.findall(r'start-up trace: (.+?) ([0-9.]+) s\n', log)}
    if monitor is not None:
        # lazy: lct_ff.ros loads rclpy at import; only restart_timeline() needs it
        from lct_ff.ros import convert
        first = {}
        for topic in TIMELINE_TOPICS:
            msgs, recv = monitor.msgs.get(topic, []), monitor.recv_ns.get(topic, [])
            n = min(len(msgs), len(recv))
            for msg, r in zip(msgs[n - 1::-1], recv[n - 1::-1]):  # newest first, to the restart
                if r <= t_start_ns:
                    break
                t = convert.stamp_to_ns(msg.header.stamp)
                if t > t_start_ns:
                    first[topic] = {'stamp_s': (t - t_start_ns) * 1e-9,
                                    'received_s': (r - t_start_ns) * 1e-9}
        tl['monitor_first'] = first
    return tl


def format_timelines(rows) -> str:
    """The restart rows' timelines (:func:`restart_timeline`) as a markdown table: s after
    the restart, process events as the process's age."""
    out = ['| node | spinning (imports / rclpy.init / nodes) | matched (last of n) | first in '
           '| first out | first /fsm/command received | recovery |',
           '|---|---|---|---|---|---|---|']
    for r in rows:
        tl = r.extra
        if 'trace' not in tl:
            continue
        tr = tl['trace']
        matched = [v for k, v in tr.items() if k.endswith(' matched')]
        ins = [v for k, v in tr.items() if k.startswith('first message on ')
               and 'parameter' not in k and 'clock' not in k]
        outs = [v for k, v in tr.items() if k.startswith('first publish on ')
                and 'diagnostics' not in k and 'parameter_events' not in k]
        mon = tl.get('monitor_first', {})

        def f(v):
            return '-' if v is None else f'{v:.3f}'

        def rec(topic, mon=mon):
            return f(mon[topic]['received_s']) if topic in mon else '-'
        spin = (f'{tl["spinning_s"]:.2f} ({tl["imports_s"]:.2f} / {tl["rclpy_init_s"]:.2f} / '
                f'{tl["nodes_s"]:.2f})' if tl.get('spinning_s') is not None else '-')
        out.append(f'| {r.target} | {spin} | {f(max(matched) if matched else None)} '
                   f'({len(matched)}) | {f(min(ins) if ins else None)} | '
                   f'{f(min(outs) if outs else None)} | {rec("/fsm/command")} | '
                   f'{f(r.recovery_s)} |')
    return '\n'.join(out)

#: the classes, in the order they run
CLASSES = ('future', 'frame', 'flood', 'params', 'restart', 'merged', 'clock_step',
           'saturation', 'disk_full')

#: the no-fault band is measured over this long before the first fault (s)
BASELINE_S = 5.0
#: clock steps: (source node, receivers' reject prefix, receiving nodes)
CLOCK_STEP_SOURCES = (('adcs_source', 'adcs', ('gyro_calibrator', 'attitude_propagator')),
                      ('gyro_driver', 'gyro', ('gyro_calibrator',)))
#: the source's clock error set in turn: steps of +0.5, -0.5, +5, -5, +3600, -3600 s
CLOCK_STEP_OFFSETS_S = (0.5, 0.0, 5.0, 0.0, 3600.0, 0.0)
#: no command sent from an estimate off by more than this during a clock step (deg)
CLOCK_STEP_BOUND_DEG = 0.2
#: how long each clock-step row watches (s): the step confirmed (3 samples: 3 s at 1 Hz),
#: the next complete arc, and the error back in the band within 5 s
CLOCK_STEP_WINDOW_S = 8.0
#: the saturation: this long at full scale (s)
SATURATION_S = 1.0
#: the filesystem the disk-full recorder fills (bytes)
DISK_FULL_BYTES = 8 << 20
#: the chain nodes the restart class kills
RESTART_NODES = ('gyro_calibrator', 'attitude_propagator', 'fsm_commander', 'gyro_driver',
                 'adcs_source')


def run_matrix(run_dir: Path | None = None, **kwargs) -> list[Row]:
    run_dir = Path(run_dir or tempfile.mkdtemp(prefix='lct_ff_faults_'))
    run_dir.mkdir(parents=True, exist_ok=True)
    return FaultMatrix(run_dir, **kwargs).run()


def load_average() -> str:
    try:
        return ', '.join(f'{x:.2f}' for x in os.getloadavg())
    except OSError:
        return 'n/a'
