"""Several lct_ff nodes in one process on one executor (``lct-ff bench --composed``).

``python -m lct_ff.nodes.composed --nodes module:Class,module:Class [--executor events|single]
--ros-args --params-file FILE`` constructs each node class (in the given order) in one rclpy
context and spins them all on a single executor; intra-process hops then avoid the network
stack. Shutdown as in :mod:`lct_ff.ros.runner`.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from lct_ff.errors import LctFfError
from lct_ff.ros.runner import run_nodes

#: the bench graph's node classes, used when --nodes is not given
DEFAULT_NODES = ('lct_ff.nodes.adcs_source:AdcsSourceNode',
                 'lct_ff.nodes.gyro_driver:GyroDriverNode',
                 'lct_ff.nodes.gyro_calibrator:GyroCalibratorNode',
                 'lct_ff.nodes.attitude_propagator:AttitudePropagatorNode',
                 'lct_ff.nodes.fsm_commander:FsmCommanderNode')


def node_classes(spec: str) -> list:
    out = []
    for item in spec.split(','):
        module, _, cls = item.strip().partition(':')
        if not module or not cls:
            raise LctFfError(f'--nodes entries must be module:Class, got {item!r}')
        out.append(getattr(importlib.import_module(module), cls))
    return out


def main(argv: list[str] | None = None) -> int:
    # lazy: rclpy is slow to import; only main() needs it
    from rclpy.utilities import remove_ros_args
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog='lct_ff composed', add_help=True)
    parser.add_argument('--nodes', default=','.join(DEFAULT_NODES))
    parser.add_argument('--executor', default=None)
    opts, _ = parser.parse_known_args(remove_ros_args(argv)[1:])
    # run_nodes parses (and ignores) --nodes itself
    return run_nodes(node_classes(opts.nodes), argv, prog='composed')


if __name__ == '__main__':
    sys.exit(main())
