#!/usr/bin/env python3
"""The bench split over two hosts (network namespaces joined by a veth pair), as root.

Runs the simulated bench once with every node on one emulated host (the yardstick: the same
machine at the same time) and once split as a hardware bench splits (bench PC: adcs_source,
gyro_driver, recorder; terminal PC: gyro_calibrator, attitude_propagator, fsm_commander), with
LOCALHOST discovery and ROS_STATIC_PEERS only, captures the traffic in both namespaces and on
the machine's own interfaces, and prints rates, losses, latencies and what the captures saw
(:mod:`lct_ff.bench.two_hosts`; docs/bench.md, "Two hosts").

    sudo .venv/bin/python scripts/two_hosts.py --duration 30
    sudo .venv/bin/python scripts/two_hosts.py --duration 30 --no-baseline --json out.json
"""
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lct_ff.bench.two_hosts import main  # noqa: E402

if __name__ == '__main__':
    sys.exit(main())
