"""The bench graph and its parameters: which nodes, which topics, one merged parameter file.

:data:`GRAPH` lists the nodes (:class:`NodeSpec`) in data-flow order, :data:`STREAMS`,
:data:`GRAPH_ENDPOINTS` and :data:`CHAIN` the topics the monitor checks; :func:`merged_parameters`
merges ``config/<node>.yaml`` and ``config/bench.yaml`` (and overrides) into
``{node: {param: value}}``, which :func:`write_ros_yaml` writes as one ROS parameter file.
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib
from pathlib import Path

import yaml

from lct_ff.env import CHECKOUT_DIR, apply_safe_defaults
from lct_ff.errors import LctFfError
from lct_ff.ros.runner import declared_params

__all__ = ['CHAIN', 'GRAPH', 'GRAPH_ENDPOINTS', 'PAT', 'RECORDER', 'SOURCES', 'STREAMS',
           'NodeSpec', 'config_dir', 'merged_parameters', 'read_ros_yaml', 'reference_rate_for',
           'write_ros_yaml']


@dataclass(frozen=True)
class NodeSpec:
    """One node of the bench graph.

    Parameters
    ----------
    name : str
        Node name (the block in the parameter files).
    module : str
        Python module with ``main()`` and a node class (``python -m <module>``).
    class_name : str
        The node class in ``module`` (for ``--composed``).
    config : tuple of str
        Parameter files under ``config/`` merged, in order, under the bench file.
    chain : bool
        On the gyro-to-FSM chain: placed on the chain's CPUs (``BenchOptions.chain_cpus``) and
        run SCHED_FIFO when the bench is given ``rt_priority``.
    managed : bool
        A lifecycle node (:class:`lct_ff.ros.lifecycle.ManagedNode`): the bench starts it
        with ``autostart`` false and brings it up through configure and activate itself.
    """

    name: str
    module: str
    class_name: str
    config: tuple[str, ...] = ()
    chain: bool = False
    managed: bool = False


#: the simulated bench graph, in data-flow order
GRAPH: list[NodeSpec] = [
    NodeSpec('adcs_source', 'lct_ff.nodes.adcs_source', 'AdcsSourceNode', ('adcs_source.yaml',),
             managed=True),
    NodeSpec('gyro_driver', 'lct_ff.nodes.gyro_driver', 'GyroDriverNode', ('gyro_driver.yaml',),
             chain=True, managed=True),
    NodeSpec('gyro_calibrator', 'lct_ff.nodes.gyro_calibrator', 'GyroCalibratorNode',
             ('calibration.yaml', 'gyro_calibrator.yaml'), chain=True),
    NodeSpec('attitude_propagator', 'lct_ff.nodes.attitude_propagator',
             'AttitudePropagatorNode', ('attitude_propagator.yaml',), chain=True),
    NodeSpec('fsm_commander', 'lct_ff.nodes.fsm_commander', 'FsmCommanderNode',
             ('fsm.yaml', 'fsm_commander.yaml'), chain=True, managed=True),
    NodeSpec('optical_head', 'lct_ff.nodes.optical_head', 'OpticalHeadNode',
             ('optical_head.yaml',)),
]

#: the MCAP recorder, appended to the graph by ``lct-ff bench`` unless ``--no-record``
RECORDER = NodeSpec('recorder', 'lct_ff.nodes.recorder', 'RecorderNode', ('recorder.yaml',))

#: stream topics, the node publishing them and the parameter that sets their rate
STREAMS = {
    '/truth/attitude': ('adcs_source', 'reference_rate_hz'),
    '/adcs/attitude': ('adcs_source', 'adcs_rate_hz'),
    '/gyro/rate_raw': ('gyro_driver', 'rate_hz'),
    '/gyro/rate': ('gyro_driver', 'rate_hz'),
    '/lct/attitude': ('gyro_driver', 'rate_hz'),
    '/fsm/command': ('gyro_driver', 'rate_hz'),
    '/fsm/dac': ('gyro_driver', 'rate_hz'),
    '/gyro/bias': ('adcs_source', 'adcs_rate_hz'),
    '/optical/spot_offset': ('gyro_driver', 'rate_hz'),
    '/optical/qpd': ('gyro_driver', 'rate_hz'),
    '/pat/offset': ('gyro_driver', 'rate_hz'),
}
#: the nodes that take the common epoch
SOURCES = ('adcs_source', 'gyro_driver', 'optical_head')
#: (publishers, subscribers) of each topic among the graph's nodes (the monitor's own
#: subscriptions come on top); all must be there before the epoch is set
GRAPH_ENDPOINTS = {
    '/adcs/attitude': (1, 2), '/truth/attitude': (1, 0), '/gyro/rate_raw': (1, 1),
    '/gyro/rate': (1, 1), '/gyro/bias': (1, 0), '/lct/attitude': (1, 1), '/fsm/command': (1, 0),
    '/fsm/dac': (1, 0), '/lct/target_attitude': (0, 1),
}
#: endpoints a node adds when it is in the graph (the optical head reads the DAC codes)
NODE_ENDPOINTS = {
    'optical_head': {'/fsm/dac': (1, 1), '/optical/spot_offset': (1, 0),
                     '/optical/qpd': (1, 0)},
    # the PAT node (lct-ff bench --pat): its offset to fsm_commander (offset_source: pat)
    'pat': {'/pat/offset': (1, 1)},
}
#: the PAT node, added to the graph by ``lct-ff bench --pat``
PAT = NodeSpec('pat', 'lct_ff.nodes.pat', 'PatNode', ('pat.yaml',))


def graph_endpoints(names) -> dict:
    """(publishers, subscribers) per topic of a graph of the nodes ``names``."""
    out = dict(GRAPH_ENDPOINTS)
    for name, extra in NODE_ENDPOINTS.items():
        if name in names:
            out.update(extra)
    return out
#: per-sample chain whose hops must lose nothing (upstream, downstream)
CHAIN = [('/gyro/rate_raw', '/gyro/rate'), ('/gyro/rate', '/lct/attitude'),
         ('/lct/attitude', '/fsm/command'), ('/fsm/command', '/fsm/dac')]


def config_dir() -> Path:
    """``config/`` of the checkout, else the installed ``share/lct_ff/config``."""
    if CHECKOUT_DIR is not None and (CHECKOUT_DIR / 'config' / 'bench.yaml').is_file():
        return CHECKOUT_DIR / 'config'
    apply_safe_defaults()
    # lazy: ament_index is slow to import; only config_dir() needs it
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('lct_ff')) / 'config'


def read_ros_yaml(path: Path) -> dict:
    """``{node: ros__parameters}`` of a ROS parameter file (LctFfError naming a bad file)."""
    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise LctFfError(f'cannot read parameter file {path}: {exc}') from None
    if not isinstance(data, dict):
        raise LctFfError(f'{path}: expected a mapping of node names, got {type(data).__name__}')
    out = {}
    for node, block in data.items():
        if not isinstance(block, dict) or 'ros__parameters' not in block:
            raise LctFfError(f'{path}: block {node!r} needs a ros__parameters mapping')
        out[str(node)] = dict(block['ros__parameters'] or {})
    return out


def merged_parameters(bench_file: Path, specs, overrides: dict | None = None) -> dict:
    """``{node: {param: value}}`` for every spec: node files, then bench ``/**``, bench node
    blocks, then ``overrides`` (same shape; ``'/**'`` applies to every node)."""
    bench = read_ros_yaml(bench_file)
    cdir = Path(bench_file).parent
    overrides = overrides or {}
    out = {}
    for spec in specs:
        params: dict = {}
        for name in spec.config:
            path = cdir / name
            if not path.is_file():
                path = config_dir() / name
            if path.is_file():
                blocks = read_ros_yaml(path)
                params.update(blocks.get('/**', {}))
                params.update(blocks.get(spec.name, {}))
        for source in (bench, overrides):
            params.update(source.get('/**', {}))
            params.update(source.get(spec.name, {}))
        out[spec.name] = params
    out['bench'] = {**bench.get('bench', {}), **overrides.get('bench', {})}
    return out


def declared_only(params: dict, specs) -> dict:
    """``params`` with each node's block cut to the names that node declares: the bench
    merges the shared ``/**`` values (scenario, seed, epoch_ns) into every block, and a node
    warns about a name its own block sets but it does not declare
    (:func:`lct_ff.ros.params.check_params_files`)."""

    out = dict(params)
    for spec in specs:
        if spec.name in params:
            cls = getattr(importlib.import_module(spec.module), spec.class_name)
            names = {p.name for p in declared_params(cls)}
            out[spec.name] = {k: v for k, v in params[spec.name].items() if k in names}
    return out


def write_ros_yaml(path: Path, params: dict, namespace: str = '/') -> Path:
    """Write ``{node: {param: value}}`` as a ROS parameter file at ``path``; returns it.

    Outside the root namespace the keys are the nodes' full names (``/NS/gyro_driver``): a
    bare ``gyro_driver`` matches only the node of that name in the root namespace.
    """
    ns = namespace.strip('/')
    path.write_text(yaml.safe_dump(
        {(f'/{ns}/{n}' if ns else n): {'ros__parameters': p} for n, p in params.items()},
        sort_keys=False))
    return path


def reference_rate_for(gyro_rate_hz: float) -> float:
    """The truth rate the bench pairs with a gyro rate (the error is evaluated on common stamps).

    200 Hz (the minimum) when the two grids nest: below 200 Hz when 200 is a multiple of the
    gyro rate, above when the gyro rate is a multiple of 200 (at 1 kHz this saves 800 truth
    messages a second); otherwise the gyro rate itself.
    """
    r = float(gyro_rate_hz)
    if (r <= 200.0 and (200.0 / r).is_integer()) or (r >= 200.0 and (r / 200.0).is_integer()):
        return 200.0
    return max(r, 200.0)
