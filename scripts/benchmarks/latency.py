#!/usr/bin/env python3
"""Latency, rates, losses and CPU of the simulated bench graph (a benchmark, not a test).

For each configuration (rate x multi-process/composed) it runs ``lct-ff bench`` machinery for
``--duration`` seconds and prints:

- the latency from a gyro sample's stamp (its sample time) to the FSM command built from it,
  measured by ``fsm_commander`` as it sends the command (median, p99, max, 10 µs bins);
- the achieved /fsm/command rate by stamps, the samples lost on the way (a gyro sample lost
  anywhere in the chain is a missing command stamp) and the fraction of the nominal samples
  that became commands; the bench process watches only /fsm/command and /adcs/attitude here,
  so that it takes as little CPU as possible from the graph;
- CPU per process (% of one core) and the whole graph's total.

Targets (2 cores): 200 Hz multi-process: no loss, p99 <= 3 ms, graph < 40 % of one
core; 1 kHz composed: no loss, >= 99 % of nominal samples, p99 <= 2 ms.

    .venv/bin/python scripts/benchmark.py latency                 # all four, 20 s each
    .venv/bin/python scripts/benchmark.py latency --rates 200 --modes multi --duration 45
    .venv/bin/python scripts/benchmark.py latency --rt-priority 0 50   # without and with RT
    .venv/bin/python scripts/benchmark.py latency --chain-cpus auto none  # pinned and not
    .venv/bin/python scripts/benchmark.py latency --handoff on off   # with and without yield
    .venv/bin/python scripts/benchmark.py latency --wakeup-us 0 none # PM QoS request or not
    .venv/bin/python scripts/benchmark.py latency --rates 1000 --modes composed \
        --methods quaternion mekf        # the MEKF against the paper's propagation, same run
    .venv/bin/python scripts/benchmark.py latency --rates 1000 --modes composed \
        --methods quaternion mekf mekf_rate --adcs-latency 0.2   # late ADCS: re-propagation
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.env import apply_safe_defaults, domain_id_for_run  # noqa: E402
from lct_ff.errors import LctFfError  # noqa: E402

apply_safe_defaults(domain_id=domain_id_for_run())


#: the propagator (and the calibrator it needs) per --methods value: the MEKF estimates the
#: bias itself, so it gets statically calibrated rates
METHOD_OVERRIDES = {
    'quaternion': {},
    'mekf': {'attitude_propagator': {'method': 'mekf'}, 'gyro_calibrator': {'mode': 'static'}},
    'mekf_rate': {'attitude_propagator': {'method': 'mekf_rate'},
                  'gyro_calibrator': {'mode': 'static'}},
    'mekf_harmonic': {'attitude_propagator': {'method': 'mekf_harmonic'},
                      'gyro_calibrator': {'mode': 'static'}},
}


def _overrides(method: str, adcs_latency_s: float) -> dict:
    """The method's node settings plus, with a late ADCS, the source's latency (the stamp
    stays the sample time, so every propagator re-propagates the samples that came meanwhile)."""
    out = {k: dict(v) for k, v in METHOD_OVERRIDES[method].items()}
    if adcs_latency_s > 0:
        out.setdefault('adcs_source', {})['latency_s'] = adcs_latency_s
    return out


def run_one(rate_hz: float, composed: bool, duration_s: float, executor: str,
            rt_priority: int, chain_cpus: str, handoff: bool = True,
            wakeup_us: int | None = 0, method: str = 'quaternion',
            adcs_latency_s: float = 0.0) -> dict:
    import tempfile

    from lct_ff.bench import BenchOptions, run_bench
    # node logs and parameters of one row: nothing to keep once the figures are printed
    with tempfile.TemporaryDirectory(prefix='lct_ff_benchmark_') as run_dir:
        s = run_bench(BenchOptions(
            duration_s=duration_s, rate_hz=rate_hz, composed=composed, executor=executor,
            offline=False, quiet=True, rt_priority=rt_priority, chain_cpus=chain_cpus,
            handoff=handoff, cpu_wakeup_latency_us=wakeup_us, run_dir=Path(run_dir),
            extra_overrides=_overrides(method, adcs_latency_s),
            # the end of the chain: a sample lost anywhere is missing here
            monitor_topics=('/fsm/command', '/adcs/attitude')))
    cmd = s['topics']['/fsm/command']
    lost = cmd.get('lost', 0)
    return {'rate_hz': rate_hz, 'mode': 'composed' if composed else 'multi-process',
            'method': method,
            'executor': executor, 'rt_priority': rt_priority, 'handoff': handoff,
            'cpu_wakeup_latency_us': s['placement']['cpu_wakeup_latency_us'],
            'chain_cpus': s['placement']['chain_cpus'], 'latency_ms': s['latency_ms'],
            'achieved_hz': cmd['rate_hz'], 'commands': cmd['count'],
            'expected': cmd['expected'], 'lost_total': lost,
            'chain_lost': s['chain_lost'],
            'nominal_fraction': cmd['count'] / cmd['expected'] if cmd['expected'] else 0.0,
            'cpu_percent_of_one_core': s['cpu_percent_of_one_core'],
            'cpu_percent_total': s['cpu_percent_total'],
            'rmse_alpha_deg': s['rmse_alpha_deg']}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rates', type=float, nargs='+', default=[200.0, 1000.0])
    p.add_argument('--modes', nargs='+', choices=('multi', 'composed'),
                   default=['multi', 'composed'])
    p.add_argument('--duration', type=float, default=20.0, help='s per configuration')
    p.add_argument('--executor', choices=('events', 'single'), default='events')
    p.add_argument('--rt-priority', type=int, nargs='+', default=[50], metavar='N',
                   help="the nodes' thread_priority (SCHED_FIFO of their callback threads; "
                        '0 = normal scheduling; default 50, the nodes\' own); several values '
                        'run every configuration once per value')
    p.add_argument('--chain-cpus', nargs='+', default=['auto'], metavar='auto|none|LIST',
                   help="the chain's CPUs (lct-ff bench --chain-cpus); several values run every "
                        'configuration once per value')
    p.add_argument('--handoff', nargs='+', choices=('on', 'off'), default=['on'],
                   help='the chain nodes yield the CPU after passing a sample on (on, the '
                        'default) or not; several values run every configuration once per '
                        'value')
    p.add_argument('--wakeup-us', nargs='+', default=['0'], metavar='N|none',
                   help='CPU wake-up latency limit the bench holds (lct-ff bench '
                        '--cpu-wakeup-latency-us; none = no request); several values run '
                        'every configuration once per value')
    p.add_argument('--methods', nargs='+', choices=tuple(METHOD_OVERRIDES),
                   default=['quaternion'],
                   help='attitude_propagator method (mekf: with the calibrator in static '
                        'mode); several values run every configuration once per value, '
                        'interleaved, so they see the same host load')
    p.add_argument('--repeat', type=int, default=1,
                   help='run the whole set this many times (rounds interleave the rows)')
    p.add_argument('--adcs-latency', type=float, default=0.0, metavar='S',
                   help='publish each ADCS attitude S s after its sample time (adcs_source '
                        'latency_s; default 0): every method then re-propagates S s of samples '
                        'at each update')
    p.add_argument('--json', type=Path, default=None)
    args = p.parse_args(argv)
    try:
        wakeups = [None if w == 'none' else int(w) for w in args.wakeup_us]
    except ValueError:
        p.error(f'--wakeup-us takes integers (us) or none, got {args.wakeup_us}')
    rows = []
    for _round, rate, mode, cpus, rt, handoff, wake, method in itertools.product(
            range(args.repeat), args.rates, args.modes, args.chain_cpus, args.rt_priority,
            args.handoff, wakeups, args.methods):
        print(f'running {rate:g} Hz {mode} {method} cpus {cpus} rt {rt} hand-off {handoff} '
              f'wake-up {wake} for {args.duration:g} s ...', file=sys.stderr, flush=True)
        try:
            rows.append(run_one(rate, mode == 'composed', args.duration, args.executor, rt,
                                cpus, handoff == 'on', wake, method, args.adcs_latency))
        except LctFfError as exc:        # e.g. a node that did not answer on a starved host
            print(f'  row failed: {exc}', file=sys.stderr, flush=True)
    print(f'\nlct_ff bench latency (gyro stamp -> FSM command), {args.duration:g} s per row, '
          f'{args.executor} executor, ADCS latency {args.adcs_latency:g} s, '
          f'{os.cpu_count()} cores, load avg '
          f'{" ".join(f"{x:.1f}" for x in os.getloadavg())}')
    print(f'{"rate":>6} {"mode":<14} {"method":<10} '
          f'{"chain":>5} {"rt":>3} {"hand":>4} {"wake":>4} '
          f'{"median":>7} '
          f'{"p99":>7} '
          f'{"max":>7} {"rate Hz":>8} '
          f'{"lost":>5} {"nominal":>8} {"CPU %":>6}  CPU per process')
    for r in rows:
        lat = r['latency_ms'] or {}
        per = ', '.join(f'{k} {v:.1f}' for k, v in r['cpu_percent_of_one_core'].items())
        chain = ','.join(map(str, r['chain_cpus'])) or '-'
        print(f'{r["rate_hz"]:>6g} {r["mode"]:<14} {r["method"]:<10} '
              f'{chain:>5} {r["rt_priority"]:>3} '
              f'{"on" if r["handoff"] else "off":>4} '
              f'{"-" if r["cpu_wakeup_latency_us"] is None else r["cpu_wakeup_latency_us"]:>4} '
              f'{lat.get("median", float("nan")):>7.2f} '
              f'{lat.get("p99", float("nan")):>7.2f} {lat.get("max", float("nan")):>7.2f} '
              f'{r["achieved_hz"]:>8.2f} {r["lost_total"]:>5} '
              f'{100 * r["nominal_fraction"]:>7.2f}% {r["cpu_percent_total"]:>6.1f}  {per}')
    print('(chain = CPUs of the driver-calibrator-propagator-commander processes, - = not '
          'pinned; rt = their SCHED_FIFO priority; hand = they yield after passing a sample '
          'on; wake = the CPU wake-up latency limit held, us, - = none)')
    print('(latency in ms, measured in fsm_commander; rate by stamps of /fsm/command; lost = '
          'samples missing on any topic; nominal = commands / nominal samples)')
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
