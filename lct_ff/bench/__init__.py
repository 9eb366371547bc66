"""The simulated bench: start the whole node graph, run it, stop it, summarise it.

``lct-ff bench`` (:mod:`lct_ff.cli.bench`) calls :func:`run_bench`. The graph is a list of
:class:`NodeSpec` (:data:`GRAPH`); each runs as its own process, as on the hardware bench, or
all in one process on one executor (``composed``). The bench process itself runs a monitor
node that subscribes to every topic and, after the run, computes per-topic rates by stamps and
losses against the nominal sample grid, the propagator's pointing error against the reference
(RMSE α) and its offline twin, FSM saturation and the gyro-stamp to FSM-command latency (from
the commander's diagnostics), and the CPU used by each process.

One job a module: :mod:`.config` (the graph's nodes and topics, the parameter merge),
:mod:`.graph` (:class:`BenchOptions`, :class:`BenchGraph`: launch, placement, epoch, stop),
:mod:`.monitor` (the rclpy monitor node), :mod:`.stats` (the summary), :mod:`.report` (the
printed table, the JSON file), :mod:`.run` (:func:`run_bench`); imported on their own:
:mod:`.hil` (the emulated HIL hook), :mod:`.acquisition` (``--acquire``: acquisition trials
through the live graph) and :mod:`.regress` (a bag re-run through the current node
code, ``lct-ff regress``). ``lct_ff.cli.bench`` is the argparse glue.

Common epoch
------------
The simulated ADCS source and gyro driver share the motion through a common epoch. The bench
starts every node with ``epoch_ns: -1`` (wait), waits until the graph has formed (every topic
has its publishers and subscribers, :data:`GRAPH_ENDPOINTS`), then sets ``epoch_ns`` (``lead_s``
ahead, a whole millisecond) on both sources through their parameter services. Scenario time is
``(stamp - epoch_ns) / 1e9`` in both and every stamp is ``epoch_ns + k * period``: all topics
share one sample grid, and no sample is published before its subscribers are matched.

Extending the graph
-------------------
Pass ``BenchOptions(specs=GRAPH + [NodeSpec(...)])`` (``lct-ff bench`` appends the recorder
this way); the extra node's parameters come from the merged parameter file like the others',
and the epoch is set only once every node of ``specs`` has joined the graph.
"""
from lct_ff.bench.config import (
    CHAIN,
    GRAPH,
    GRAPH_ENDPOINTS,
    RECORDER,
    SOURCES,
    STREAMS,
    NodeSpec,
    config_dir,
    merged_parameters,
    read_ros_yaml,
    reference_rate_for,
    write_ros_yaml,
)
from lct_ff.bench.graph import CHAIN_ONE_CORE_MAX_HZ, BenchGraph, BenchOptions, placement
from lct_ff.bench.report import format_summary, write_json
from lct_ff.bench.run import run_bench
from lct_ff.bench.stats import compare_with_offline, grid_losses, offline_reference, summarise

__all__ = ['CHAIN', 'CHAIN_ONE_CORE_MAX_HZ', 'GRAPH', 'GRAPH_ENDPOINTS', 'RECORDER', 'SOURCES',
           'STREAMS', 'BenchGraph', 'BenchOptions', 'NodeSpec', 'compare_with_offline',
           'config_dir', 'format_summary', 'grid_losses', 'merged_parameters',
           'offline_reference', 'placement', 'read_ros_yaml', 'reference_rate_for', 'run_bench',
           'summarise', 'write_json', 'write_ros_yaml']
