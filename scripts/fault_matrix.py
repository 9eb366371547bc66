#!/usr/bin/env python3
"""Every fault class against a live graph, in one command; prints the table.

    .venv/bin/python scripts/fault_matrix.py [--classes future frame flood params restart merged
        clock_step saturation disk_full] [--inputs gyro_raw gyro_rate adcs lct_attitude target]
        [--restart-nodes NODE ...] [--flood-s 2] [--flood-rate-hz 5000] [--json OUT]
        [--run-dir DIR]

The graph is the simulated bench (five node processes, 200 Hz); the faults come from an
injector in this process (lct_ff.bench.faults), from the sources' fault-injection parameters
(clock_offset_s: clock steps of +-0.5 s, +-5 s, +-1 h on the ADCS and the gyro;
fault_full_scale_s: 1 s at full scale) or from a recorder filling a tmpfs mounted for it (root;
the row says why when it cannot). Columns: alive (every node process runs after the fault),
what the diagnostics said (what the nodes counted and reported on /diagnostics), output in
limits (every /fsm/command finite and within the mechanical range), commands sent with error
above bound (every /fsm/dac command of the row against /truth/attitude at its stamp: 0.2 deg
for the clock steps, 2x the no-fault p99 measured before the first fault for the saturation),
lost (grid stamps without a command), recovery (from the end of the fault to steady output:
every command for 1 s, none later than 50 ms) and the error back in the no-fault band (from the
fault until every command sent stays within 2x the no-fault p99).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lct_ff.env import apply_safe_defaults  # noqa: E402


def main() -> int:
    from lct_ff.bench import faults
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--classes', nargs='+', default=list(faults.CLASSES),
                    choices=faults.CLASSES)
    ap.add_argument('--inputs', nargs='+', default=list(faults.INPUTS),
                    choices=list(faults.INPUTS))
    ap.add_argument('--restart-nodes', nargs='+', default=list(faults.RESTART_NODES),
                    choices=faults.RESTART_NODES)
    ap.add_argument('--flood-s', type=float, default=faults.FLOOD_S)
    ap.add_argument('--flood-rate-hz', type=float, default=faults.FLOOD_RATE_HZ)
    ap.add_argument('--json', type=Path)
    ap.add_argument('--run-dir', type=Path)
    a = ap.parse_args()
    apply_safe_defaults()
    t0 = time.monotonic()
    load0 = faults.load_average()
    rows = faults.run_matrix(a.run_dir, classes=a.classes, inputs=a.inputs,
                             restart_nodes=a.restart_nodes, flood_s=a.flood_s,
                             flood_rate_hz=a.flood_rate_hz,
                             progress=lambda t: print(t, file=sys.stderr, flush=True))
    print(faults.format_table(rows))
    if any('trace' in r.extra for r in rows):
        print('\nRestart timelines (s after the restart; docs/nodes.md, "Restarts"):\n')
        print(faults.format_timelines(rows))
    print(f'\n{len(rows)} rows in {time.monotonic() - t0:.0f} s; load average before '
          f'{load0}, after {faults.load_average()}')
    if a.json:
        a.json.write_text(json.dumps({'rows': [r.to_dict() for r in rows],
                                      'load_before': load0,
                                      'load_after': faults.load_average()}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
