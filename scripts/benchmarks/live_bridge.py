#!/usr/bin/env python3
"""What watching the graph in Foxglove costs: the live bridge's CPU with a client on every channel.

Per round: ``lct-ff bench`` (five processes, no recorder) runs for ``--duration`` s; the bridge
(``live_bridge``) serves it and Foxglove's own client (test/node/live_client.mjs) subscribes
to every channel and decodes every message for a window inside the run. Printed per round: the
bridge's CPU (% of one core) over the window, the same for the bench's five nodes from its
summary (the baseline of the same run, so the ratio holds on a busy host), the messages the
client decoded per second, and whether the bench lost anything. Run from the checkout:

    .venv/bin/python scripts/benchmark.py live_bridge --duration 30 --repeat 3
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import tempfile
import time

import psutil

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from lct_ff.bench.proc import stop  # noqa: E402

CLI = 'import sys; from lct_ff.cli import main; sys.exit(main())'


def wait_for(pred, timeout_s: float, what: str):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise SystemExit(f'timed out waiting for {what}')


def one_round(duration_s: float, window_s: float, tmp: Path) -> dict:
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    log = tmp / 'bridge.log'
    bridge = subprocess.Popen([sys.executable, '-m', 'lct_ff.nodes.live_bridge', '--ros-args',
                               '-p', 'port:=0'], cwd=ROOT, env=env, stdout=open(log, 'w'),
                              stderr=subprocess.STDOUT)
    bench = None
    try:
        port = wait_for(lambda: (re.findall(r'ws://127\.0\.0\.1:(\d+)', log.read_text())
                                 or [None])[0], 60, 'the bridge')
        summary = tmp / 'bench.json'
        bench = subprocess.Popen([sys.executable, '-c', CLI, 'bench', '--duration',
                                  str(duration_s), '--no-offline', '--quiet', '--no-record',
                                  '--json', str(summary), '--run-dir', str(tmp / 'run')],
                                 cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.STDOUT)
        wait_for(lambda: 'channel /fsm/command' in log.read_text(), 120, 'the bench graph')
        time.sleep(2.0)     # let the epoch pass: measure the running graph, not its start
        proc = psutil.Process(bridge.pid)
        c0, t0 = proc.cpu_times(), time.monotonic()
        client = subprocess.run(['node', str(ROOT / 'test/node/live_client.mjs'),
                                 f'ws://127.0.0.1:{port}', '*', '0', str(int(window_s * 1000))],
                                cwd=ROOT / 'test/node', capture_output=True, text=True,
                                timeout=window_s + 60)
        c1, t1 = proc.cpu_times(), time.monotonic()
        result = json.loads(client.stdout)
        bench.wait(timeout=duration_s + 240)
        report = json.loads(summary.read_text())
        cpu = (c1.user + c1.system - c0.user - c0.system) / (t1 - t0) * 100.0
        return {'bridge_cpu_pct': cpu, 'client_msgs_per_s': sum(result['counts'].values())
                / window_s, 'channels': len(result['counts']), 'errors': result['errors'],
                'bench': report}
    finally:
        if bench is not None:
            stop(bench, timeout_s=60.0)           # it stops its nodes; a SIGKILL orphans them
        stop(bridge, timeout_s=20.0)


def _bench_cpu(report: dict):
    """The bench's five nodes, % of one core, over its whole run (its own summary)."""
    return report.get('cpu_percent_total')


def _lost(report: dict):
    return sum(int(t.get('lost', 0) or 0) for t in report.get('topics', {}).values())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=30.0, help='bench run, s (default: 30)')
    ap.add_argument('--window', type=float, default=15.0,
                    help='client window inside the run, s (default: 15)')
    ap.add_argument('--repeat', type=int, default=3, help='rounds (default: 3)')
    args = ap.parse_args()
    if shutil.which('node') is None:
        raise SystemExit('node is needed (Node.js 20; scripts/setup.sh installs test/node)')
    from lct_ff.env import apply_safe_defaults
    apply_safe_defaults()
    print(f'load average before: {os.getloadavg()[0]:.2f} (2 cores)')
    print('round | bridge CPU % | bench nodes CPU % | ratio | client msgs/s | channels | lost')
    for k in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix='lct_ff_bridge_bench_') as d:
            r = one_round(args.duration, args.window, Path(d))
        base = _bench_cpu(r['bench'])
        ratio = f'{r["bridge_cpu_pct"] / base:.2f}' if base else '-'
        base_txt = f'{base:.1f}' if base is not None else '-'
        print(f'{k + 1} | {r["bridge_cpu_pct"]:.1f} | {base_txt} | {ratio} | '
              f'{r["client_msgs_per_s"]:.0f} | {r["channels"]} | {_lost(r["bench"])}'
              + (f' | errors {r["errors"]}' if r['errors'] else ''), flush=True)
    print(f'load average after: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
