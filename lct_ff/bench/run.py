"""One standard bench run: :func:`run_bench` = the graph run, its statistics, the hooks'
scores and the offline comparison, in one summary dict."""
from __future__ import annotations

import numpy as np

from lct_ff.bench.graph import BenchGraph, BenchOptions, realtime_specs
from lct_ff.bench.load import loadavg
from lct_ff.bench.stats import compare_with_offline, offline_reference, summarise

__all__ = ['run_bench']


def run_bench(opts: BenchOptions) -> dict:
    """Run the simulated bench and return the summary (see :func:`summarise`)."""
    with BenchGraph(opts) as g:
        cpu = g.run()
        load = loadavg()                  # at the end of the run, the load still running
    summary = summarise(g.monitor, g.params, g.epoch_ns, g.duration_s)
    summary['cpu_percent_of_one_core'] = {k: round(v, 2) for k, v in cpu.items()}
    summary['cpu_percent_total'] = round(sum(cpu.values()), 2)
    summary['exit_codes'] = g.exit_codes
    summary['calibration'] = g.calibration
    summary['loadavg'] = load
    summary['competing_load'] = opts.competing_load
    summary['foreign_publishers'] = {t: sorted(who) for t, who in g.foreign.items()}
    summary['mode'] = 'composed' if opts.composed else 'multi-process'
    summary['executor'] = opts.executor
    chain, other = g.placement
    summary['placement'] = {'chain_cpus': sorted(chain), 'other_cpus': sorted(other),
                            'rt_priority': _thread_priority(g.params, opts),
                            'handoff': opts.handoff,
                            'cpu_wakeup_latency_us': (opts.cpu_wakeup_latency_us
                                                      if g.wakeup_held else None),
                            'cpu_wakeup_latency': g.wakeup_report}
    summary['run_dir'] = str(g.run_dir)
    summary['namespace'] = opts.namespace
    t1_ns = g.epoch_ns + int(summary['window_s'][1] * 1e9)
    for key, hook in opts.hooks.items():
        if hasattr(hook, 'summarise_monitor'):        # a hook that needs receipt times too
            summary[key] = hook.summarise_monitor(g.monitor, g.epoch_ns, t1_ns)
        else:
            summary[key] = hook.summarise(g.monitor.msgs, g.epoch_ns, t1_ns)
    if opts.offline:
        off = offline_reference(g.params, summary['window_s'])
        summary['rmse_alpha_offline_deg'] = off['rmse_alpha_deg']
        summary['offline'] = {k: v for k, v in off.items()
                              if not isinstance(v, np.ndarray)}
        summary['offline_match'] = compare_with_offline(g.monitor, g.epoch_ns, off)
    return summary


def _thread_priority(params: dict, opts: BenchOptions) -> int:
    """The nodes' ``thread_priority`` as the run set it (the nodes' default when
    neither the options nor the config file name it)."""
    # lazy: lct_ff.ros.realtime loads rclpy at import; only _thread_priority() needs it
    from lct_ff.ros.realtime import DEFAULT_THREAD_PRIORITY
    values = [int(params.get(s.name, {}).get('thread_priority', DEFAULT_THREAD_PRIORITY))
              for s in realtime_specs(opts.specs)]
    return max(values, default=0)
