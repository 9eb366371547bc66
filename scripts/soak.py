#!/usr/bin/env python3
"""Soak of the simulated bench graph: minutes of running, zero loss, memory and descriptors.

For each configuration (default: 1 kHz composed, then 200 Hz multi-process) it starts the
graph of ``lct-ff bench`` (:class:`lct_ff.bench.BenchGraph`, the same node runner, parameters,
common epoch, placement and wake-up limit) and runs it for ``--minutes``. Meanwhile it:

- samples every node process (and the soak process itself, which runs the monitor) every
  ``--sample-s``: resident memory (RSS), open file descriptors, threads;
- checks every minute of /fsm/command against the nominal sample grid (a gyro sample lost
  anywhere on the chain is a missing command stamp) and /adcs/attitude likewise, and gives the
  minute's latency from the gyro sample's stamp to the command's receipt by the monitor
  (median, p99, p99.9, max); the commander's own cumulative latency (gyro stamp -> command
  sent) is read from its /diagnostics at each minute's end;
- keeps no message past its minute, so the monitor's memory stays flat.

It prints a per-minute table and a per-process table: RSS after the warm-up minute and at the
end, the growth between them (goal < 5 MiB), the slope of a line fitted to the samples after
the warm-up (MiB/min), and descriptors after the warm-up and at the end (goal: no growth).
Exit status 1 when a goal is missed (loss, growth, descriptor growth), 0 otherwise.

    .venv/bin/python scripts/soak.py --minutes 10                 # both configurations
    .venv/bin/python scripts/soak.py --minutes 10 --configs 200:multi --json soak.json
    .venv/bin/python scripts/soak.py --minutes 1 --configs 1000:composed   # a quick look
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lct_ff.env import apply_safe_defaults, domain_id_for_run  # noqa: E402

apply_safe_defaults(domain_id=domain_id_for_run())

import numpy as np  # noqa: E402

MIB = 1024.0 * 1024.0
#: the soak's goals (docs/bench.md)
RSS_GROWTH_GOAL_MIB = 5.0
#: samples of the first minute are the warm-up (allocator pools, histograms, discovery caches)
WARMUP_S = 60.0


def _parse_config(text: str) -> tuple[float, bool]:
    try:
        rate, mode = text.split(':')
        rate_hz = float(rate)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'configuration {text!r}: expected RATE:MODE, e.g. 1000:composed or 200:multi'
        ) from None
    if mode not in ('composed', 'multi'):
        raise argparse.ArgumentTypeError(
            f'configuration {text!r}: mode must be composed or multi, got {mode!r}')
    return rate_hz, mode == 'composed'


def _pct(x_ms: np.ndarray) -> dict:
    if x_ms.size == 0:
        return {}
    p50, p99, p999 = np.percentile(x_ms, [50, 99, 99.9])
    return {'median': round(float(p50), 3), 'p99': round(float(p99), 3),
            'p99.9': round(float(p999), 3), 'max': round(float(x_ms.max()), 3),
            'n': int(x_ms.size)}


class ProcessSampler:
    """RSS, open descriptors and threads of a set of processes, sampled over time."""

    def __init__(self, pids: dict[str, int]):
        import psutil
        self.procs = {name: psutil.Process(pid) for name, pid in pids.items()}
        self.samples: dict[str, list[tuple[float, int, int, int]]] = {n: [] for n in pids}

    def sample(self, t_s: float) -> None:
        for name, p in self.procs.items():
            try:
                with p.oneshot():
                    self.samples[name].append((t_s, p.memory_info().rss, p.num_fds(),
                                               p.num_threads()))
            except Exception:  # noqa: BLE001 - a process that died is reported by the graph
                pass

    def report(self, warmup_s: float) -> dict:
        out = {}
        for name, rows in self.samples.items():
            if not rows:
                out[name] = {'samples': 0}
                continue
            a = np.array(rows, dtype=np.float64)
            t, rss, fds, thr = a[:, 0], a[:, 1] / MIB, a[:, 2], a[:, 3]
            after = t >= warmup_s
            if after.sum() < 2:       # a run shorter than the warm-up: use all of it
                after = np.ones_like(t, dtype=bool)
            i0 = int(np.argmax(after))
            slope = (float(np.polyfit(t[after] / 60.0, rss[after], 1)[0])
                     if after.sum() >= 3 else float('nan'))
            out[name] = {
                'samples': int(t.size),
                'rss_mib_first': round(float(rss[0]), 2),
                'rss_mib_after_warmup': round(float(rss[i0]), 2),
                'rss_mib_end': round(float(rss[-1]), 2),
                'rss_mib_max': round(float(rss.max()), 2),
                'rss_growth_mib': round(float(rss[-1] - rss[i0]), 3),
                'rss_growth_mib_from_first': round(float(rss[-1] - rss[0]), 3),
                'rss_slope_mib_per_min': round(slope, 4),
                # a leak grows steadily; a stall's catch-up raises the high-water mark once:
                # the second half of the run shows which
                'rss_growth_mib_second_half': round(float(
                    rss[-1] - rss[int(np.searchsorted(t, t[-1] / 2))]), 3),
                'fds_first': int(fds[0]), 'fds_after_warmup': int(fds[i0]),
                'fds_end': int(fds[-1]), 'fds_max': int(fds.max()),
                'fds_growth': int(fds[-1] - fds[i0]),
                'threads_after_warmup': int(thr[i0]), 'threads_end': int(thr[-1]),
                # the samples themselves: [s since the epoch, RSS MiB, descriptors]
                'series': [[round(float(a), 1), round(float(b), 3), int(c)]
                           for a, b, c in zip(t, rss, fds)],
            }
        return out


class MinuteChecker:
    """Per-minute loss and latency of the monitored streams; forgets what it has checked."""

    def __init__(self, graph, streams: dict[str, float]):
        self.g = graph
        self.streams = streams             # topic -> nominal rate (Hz)
        self.rows: list[dict] = []
        self.next_minute = 0

    def due(self, now_ns: int, end_ns: int) -> bool:
        start = self.g.epoch_ns + self.next_minute * 60_000_000_000
        if start >= end_ns:
            return False
        stop = min(start + 60_000_000_000, end_ns - 200_000_000)
        # 1 s after the minute's end: everything in flight has arrived
        return now_ns >= stop + 1_000_000_000

    def check(self, end_ns: int) -> dict:
        from lct_ff.bench import grid_losses
        from lct_ff.ros import convert
        from lct_ff.ros.diagnostics import status_to_dict
        m = self.next_minute
        t0 = self.g.epoch_ns + m * 60_000_000_000
        # [t0, t0 + 60 s): the grid point at t0 + 60 s is the next minute's (1 ms less: the
        # grid check allows 1e-9 of a period, which at 1 Hz would reach it); the last window
        # ends 0.2 s before the run does (in flight at the stop is no loss)
        t1 = min(t0 + 60_000_000_000, end_ns - 200_000_000) - 1_000_000
        row = {'minute': m + 1, 'window_s': [round((t0 - self.g.epoch_ns) * 1e-9, 3),
                                             round((t1 - self.g.epoch_ns) * 1e-9, 3)],
               'load_avg_1min': round(os.getloadavg()[0], 2), 'topics': {}}
        for topic, rate_hz in self.streams.items():
            msgs = self.g.monitor.msgs[topic]
            recv = self.g.monitor.recv_ns[topic]
            n = len(msgs)                  # callbacks append meanwhile only on this thread
            t_ns = np.fromiter((convert.stamp_to_ns(msg.header.stamp) for msg in msgs[:n]),
                               dtype=np.int64, count=n)
            r_ns = np.asarray(recv[:n], dtype=np.int64)
            inside = (t_ns >= t0) & (t_ns <= t1)
            expected, missing = grid_losses(t_ns[inside], self.g.epoch_ns, 1e9 / rate_hz,
                                            t0, t1)
            entry = {'count': int(inside.sum()), 'expected': expected, 'lost': missing,
                     'duplicates': int(inside.sum() - np.unique(t_ns[inside]).size)}
            if topic == '/fsm/command':
                entry['latency_ms'] = _pct((r_ns[inside] - t_ns[inside]) * 1e-6)
            row['topics'][topic] = entry
            # forget what is checked (messages stamped before the next window)
            keep_from = int(np.searchsorted(np.maximum.accumulate(t_ns), t1, side='right')) \
                if n else 0
            del msgs[:keep_from]
            del recv[:keep_from]
        # every node's last /diagnostics values (counters: rejected, gaps, callback errors)
        row['diagnostics'] = {
            name: {'level': d['level'], 'message': d['message'], 'values': d['values']}
            for name, d in ((n, status_to_dict(st))
                            for n, st in self.g.monitor.diagnostics.items())}
        st = self.g.monitor.diagnostics.get('fsm_commander')
        if st is not None:
            v = status_to_dict(st)['values']
            row['commander_cumulative_latency_ms'] = {
                k.split('/')[1]: float(v[k]) for k in v if k.startswith('latency_ms/')}
            # the commander's own count since the epoch (its last report, <= 1 s old): with
            # minute * 60 * rate it tells a loss in the chain from one at the observer
            if 'commands' in v:
                row['commander_commands_cumulative'] = int(v['commands'])
        self.rows.append(row)
        self.next_minute += 1
        return row


class Stop:
    """SIGINT / SIGTERM end the soak early but cleanly: the run loop sees the flag, the
    graph stops its node processes as at the end of a run, and the minutes so far are
    reported (exit status 130). Installed before rclpy, whose handlers call these after
    shutting their contexts down."""

    def __init__(self):
        self.signum = None

    def install(self) -> None:
        import signal
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, _frame) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum is not None


STOP = Stop()


def run_config(rate_hz: float, composed: bool, minutes: float, sample_s: float,
               chain_cpus: str, wakeup_us: int | None, quiet: bool) -> dict:
    from lct_ff.bench import BenchGraph, BenchOptions
    duration_s = minutes * 60.0
    mode = 'composed' if composed else 'multi-process'
    with tempfile.TemporaryDirectory(prefix='lct_ff_soak_') as run_dir:
        opts = BenchOptions(duration_s=duration_s, rate_hz=rate_hz, composed=composed,
                            offline=False, quiet=True, chain_cpus=chain_cpus,
                            cpu_wakeup_latency_us=wakeup_us, run_dir=Path(run_dir),
                            monitor_topics=('/fsm/command', '/adcs/attitude'))
        with BenchGraph(opts) as g:
            adcs_hz = float(g.params['adcs_source'].get('adcs_rate_hz', 1.0))
            checker = MinuteChecker(g, {'/fsm/command': g.rate_hz, '/adcs/attitude': adcs_hz})
            pids = {name: p.pid for name, p in g.procs.items()}
            pids['soak (monitor)'] = os.getpid()
            sampler = ProcessSampler(pids)
            g.spin_until(lambda: time.time_ns() >= g.epoch_ns, g.lead_s + 60.0)
            next_sample = [time.monotonic()]
            t_epoch = time.monotonic()

            def step() -> bool:
                now = time.monotonic()
                if now >= next_sample[0]:
                    sampler.sample(now - t_epoch)
                    next_sample[0] += sample_s
                if checker.due(time.time_ns(), g.end_ns):
                    row = checker.check(g.end_ns)
                    if not quiet:
                        _print_minute(rate_hz, mode, row)
                return bool(STOP) or checker.next_minute * 60.0 >= duration_s or \
                    (time.time_ns() >= g.end_ns + 1_500_000_000)

            g.spin_until(step, duration_s + 120.0)
            if not STOP:
                while checker.due(time.time_ns() + 10**12, g.end_ns):   # a last part-minute
                    checker.check(g.end_ns)
            sampler.sample(time.monotonic() - t_epoch)
            nodes = {}
            from lct_ff.ros.diagnostics import status_to_dict
            for name, st in g.monitor.diagnostics.items():
                d = status_to_dict(st)
                nodes[name] = {'level': d['level'], 'message': d['message']}
            placement = {'chain_cpus': sorted(g.placement[0]),
                         'cpu_wakeup_latency': g.wakeup_report}
        exit_codes = g.exit_codes
    lost = {t: sum(r['topics'][t]['lost'] for r in checker.rows) for t in checker.streams}
    expected = {t: sum(r['topics'][t]['expected'] for r in checker.rows)
                for t in checker.streams}
    return {'rate_hz': rate_hz, 'mode': mode, 'minutes': minutes, 'sample_s': sample_s,
            'placement': placement, 'per_minute': checker.rows,
            'expected': expected, 'lost': lost,
            'processes': sampler.report(min(WARMUP_S, duration_s / 2)),
            'nodes': nodes, 'exit_codes': exit_codes}


def _print_minute(rate_hz, mode, row) -> None:
    c = row['topics']['/fsm/command']
    lat = c.get('latency_ms') or {}
    print(f'  {rate_hz:g} Hz {mode} minute {row["minute"]:>2}: {c["count"]} commands, '
          f'lost {c["lost"]}, latency median {lat.get("median", float("nan")):.2f} '
          f'p99 {lat.get("p99", float("nan")):.2f} max {lat.get("max", float("nan")):.2f} ms, '
          f'load {row["load_avg_1min"]}', file=sys.stderr, flush=True)


def goals(result: dict) -> list[str]:
    """The goals a configuration missed (empty: all met)."""
    missed = []
    for topic, n in result['lost'].items():
        if n:
            missed.append(f'{topic}: {n} samples lost')
    for name, p in result['processes'].items():
        if name.startswith('soak'):
            continue                       # the observer, reported but not a node
        if not p.get('samples'):
            missed.append(f'{name}: never sampled')
            continue
        if p['rss_growth_mib'] >= RSS_GROWTH_GOAL_MIB:
            missed.append(f'{name}: RSS grew {p["rss_growth_mib"]:.2f} MiB')
        if p['fds_growth'] > 0:
            missed.append(f'{name}: {p["fds_growth"]} more open descriptors')
    for name, code in result['exit_codes'].items():
        if code != 0:
            missed.append(f'{name}: exit status {code}')
    return missed


def print_report(results: list[dict]) -> None:
    print(f'\nlct_ff soak, {os.cpu_count()} cores, load avg now '
          f'{" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    for r in results:
        print(f'\n{r["rate_hz"]:g} Hz {r["mode"]}, {r["minutes"]:g} min '
              f'(chain CPUs {r["placement"]["chain_cpus"] or "-"}; '
              f'{r["placement"]["cpu_wakeup_latency"]})')
        print(f'{"min":>4} {"commands":>9} {"lost":>5} {"adcs":>5} {"lost":>5} '
              f'{"median":>7} {"p99":>7} {"p99.9":>7} {"max":>7} {"load":>5}  '
              'commander: commands, latency median/p99 (cumulative)')
        for row in r['per_minute']:
            c, a = row['topics']['/fsm/command'], row['topics']['/adcs/attitude']
            lat = c.get('latency_ms') or {}
            cum = row.get('commander_cumulative_latency_ms') or {}
            print(f'{row["minute"]:>4} {c["count"]:>9} {c["lost"]:>5} {a["count"]:>5} '
                  f'{a["lost"]:>5} {lat.get("median", float("nan")):>7.2f} '
                  f'{lat.get("p99", float("nan")):>7.2f} '
                  f'{lat.get("p99.9", float("nan")):>7.2f} '
                  f'{lat.get("max", float("nan")):>7.2f} {row["load_avg_1min"]:>5.2f}  '
                  f'{row.get("commander_commands_cumulative", "-")}, '
                  f'{cum.get("median", float("nan")):.2f}/{cum.get("p99", float("nan")):.2f}')
        last = r['per_minute'][-1] if r['per_minute'] else {}
        if 'commander_commands_cumulative' in last:
            grid = int(round(last['window_s'][1] * r['rate_hz']))
            print(f'chain: the commander sent {last["commander_commands_cumulative"]} commands '
                  f'by its last report (<= 1 s before the last check; the grid to the end of '
                  f'the last window: {grid}): a gap between the two is a loss in the chain, '
                  'the rest of "lost" above one at the observer')
        print(f'{"process":<22} {"RSS MiB":>8} {"->":>2} {"end":>7} {"growth":>7} '
              f'{"2nd half":>8} {"slope/min":>9} {"fds":>4} {"->":>2} {"end":>4} '
              f'{"threads":>7}')
        for name, p in r['processes'].items():
            if not p.get('samples'):
                print(f'{name:<22} (no samples)')
                continue
            print(f'{name:<22} {p["rss_mib_after_warmup"]:>8.1f} {"":>2} '
                  f'{p["rss_mib_end"]:>7.1f} {p["rss_growth_mib"]:>+7.2f} '
                  f'{p["rss_growth_mib_second_half"]:>+8.2f} '
                  f'{p["rss_slope_mib_per_min"]:>+9.3f} {p["fds_after_warmup"]:>4} {"":>2} '
                  f'{p["fds_end"]:>4} {p["threads_end"]:>7}')
        missed = goals(r)
        print('goals (zero loss, RSS growth < 5 MiB, no descriptor growth): '
              + ('met' if not missed else 'MISSED: ' + '; '.join(missed)))
    print('(latency: gyro sample stamp -> /fsm/command received by the soak monitor, ms; '
          'commander cumulative: stamp -> command sent, in fsm_commander, since start; '
          'RSS and descriptors: after the first minute (warm-up) and at the end; 2nd half: '
          'RSS growth from the middle of the run to its end)')


def plot(results: list[dict], path: Path) -> None:
    """RSS of every process against time, one panel per configuration (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(results), 1, figsize=(8, 3.2 * len(results)), squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        for name, p in r['processes'].items():
            if p.get('samples'):
                a = np.array(p['series'])
                ax.plot(a[:, 0] / 60.0, a[:, 1] - a[0, 1], label=name)
        ax.axvline(WARMUP_S / 60.0, color='0.6', lw=0.8, ls='--')
        ax.set_title(f'{r["rate_hz"]:g} Hz {r["mode"]}, {r["minutes"]:g} min')
        ax.set_xlabel('minutes since the epoch')
        ax.set_ylabel('RSS - first sample, MiB')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--minutes', type=float, default=10.0, help='minutes per configuration')
    p.add_argument('--configs', type=_parse_config, nargs='+',
                   default=[(1000.0, True), (200.0, False)], metavar='RATE:MODE',
                   help='configurations to run in turn (default: 1000:composed 200:multi)')
    p.add_argument('--sample-s', type=float, default=5.0,
                   help='seconds between RSS/descriptor samples')
    p.add_argument('--chain-cpus', default='auto', metavar='auto|none|LIST')
    p.add_argument('--wakeup-us', default='0', metavar='N|none',
                   help='CPU wake-up latency limit held (lct-ff bench); none = no request')
    p.add_argument('--json', type=Path, default=None)
    p.add_argument('--plot', type=Path, default=None, metavar='OUT.png',
                   help='RSS of every process against time')
    p.add_argument('--quiet', action='store_true', help='no per-minute progress lines')
    args = p.parse_args(argv)
    if not 0.1 <= args.minutes <= 24 * 60:
        p.error(f'--minutes must be within 0.1..1440, got {args.minutes:g}')
    if not 0.5 <= args.sample_s <= 60:
        p.error(f'--sample-s must be within 0.5..60, got {args.sample_s:g}')
    try:
        wakeup = None if args.wakeup_us == 'none' else int(args.wakeup_us)
    except ValueError:
        p.error(f'--wakeup-us takes an integer (us) or none, got {args.wakeup_us!r}')
    STOP.install()
    results = []
    for rate_hz, composed in args.configs:
        if STOP:
            break
        print(f'soak: {rate_hz:g} Hz {"composed" if composed else "multi-process"} for '
              f'{args.minutes:g} min ...', file=sys.stderr, flush=True)
        results.append(run_config(rate_hz, composed, args.minutes, args.sample_s,
                                  args.chain_cpus, wakeup, args.quiet))
        if args.json:                      # after each configuration: a long run keeps its part
            args.json.write_text(json.dumps(results, indent=2) + '\n')
    print_report(results)
    if args.plot:
        plot(results, args.plot)
    if STOP:
        print(f'soak: stopped by signal {STOP.signum} (the minutes above ran)', file=sys.stderr)
        return 130
    return 1 if any(goals(r) for r in results) else 0


if __name__ == '__main__':
    sys.exit(main())
