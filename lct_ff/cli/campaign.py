"""``lct-ff campaign SPEC.yaml``: a grid of parameters x seeds over an offline experiment, on Dask.

The spec and the experiments: :mod:`lct_ff.sim.campaign`; the tasks (whole cells, or trial
ranges of a split cell): :mod:`lct_ff.sim.campaign_parts`; the cluster:
:mod:`lct_ff.sim.campaign_dask`; the user's guide: docs/campaigns.md. Writes into ``--out``
(default ``campaigns/<spec name>``): ``cells.jsonl`` as cells (and parts of split cells)
finish, then ``results.csv``, ``results.json`` (spec, versions, columns) and one
``plot_*.png`` per swept pair. A re-run with the same folder computes only the cells (and
trials) it does not hold yet.
"""
from __future__ import annotations

import gc
from pathlib import Path
import sys
import time

from lct_ff.env import process_age_s
from lct_ff.errors import LctFfError
from lct_ff.sim.campaign_dask import run_tasks


def _run(args) -> int:
    started_s = process_age_s()          # the interpreter's start and the imports until now
    # lazy: lct_ff.sim.campaign loads numpy at import; only _run() needs it
    from lct_ff.sim.campaign import (
        ResultStore,
        load_spec,
        plot_campaign,
        write_table,
    )

    # lazy: lct_ff.sim.campaign_parts loads numpy at import; only _run() needs it
    from lct_ff.sim.campaign_parts import CellAssembler, plan_tasks
    if args.workers is not None and args.workers < 1:
        raise LctFfError(f'--workers must be >= 1, got {args.workers}')
    if args.workers is not None and args.scheduler:
        raise LctFfError('--workers sets the size of the local cluster; with --scheduler the '
                         'cluster has the workers it has')
    if args.connect_timeout <= 0 or args.connect_timeout > 60:
        raise LctFfError(f'--connect-timeout must be in (0, 60] s, got {args.connect_timeout}')
    t_spec = time.perf_counter()
    spec = load_spec(args.spec)
    t_spec = time.perf_counter() - t_spec
    out = Path(args.out) if args.out else Path('campaigns') / Path(args.spec).stem
    store = ResultStore(out)
    cells = spec.cells()
    done = store.finished()
    todo = [c for c in cells if c.id not in done]
    results = {c.id: done[c.id] for c in cells if c.id in done}
    # parts of split cells an interrupted run journaled: kept, only their other trials run
    parts = CellAssembler(todo, store.parts())
    joined = parts.complete()           # every trial held, the cell line not yet written
    if joined:
        store.open()
        for res in joined:
            cell = next(c for c in todo if c.id == res['id'])
            store.add(res, cell.key)
            results[cell.id] = res
        store.close()
        todo = [c for c in todo if c.id not in results]
    print(f'campaign {args.spec}: {spec.experiment}, {len(cells)} cells '
          f'({len(cells) // len(spec.seeds)} grid points x {len(spec.seeds)} seeds); '
          f'{len(cells) - len(todo)} already in {out}, {len(todo)} to run', flush=True)
    t0 = time.perf_counter()
    info = {}
    if todo:

        def ready(i):
            info.update(i, cluster_start_s=time.perf_counter() - t0)
            store.open()
            print(f'cluster: {i["scheduler"]} with {i["workers"]} worker(s)', flush=True)

        def got(task, res):
            cell = task.cell
            if task.start is not None:        # a range of a split cell: the cell once complete
                new, joined = parts.add(res)
                if new:
                    store.add(res, cell.key)
                if joined is None:
                    return
                res = joined
            store.add(res, cell.key)
            results[cell.id] = res

        try:
            run_tasks(lambda n: plan_tasks(todo, n, parts.held_ranges()), got,
                      scheduler=args.scheduler, workers=args.workers,
                      connect_timeout_s=args.connect_timeout,
                      progress=not args.no_progress, on_ready=ready)
        except KeyboardInterrupt:
            err = LctFfError(f'interrupted: {len(results)} of {len(cells)} cells are kept in '
                             f'{store.path}; the same command resumes the campaign')
            err.signum = 2                      # exit 130, as a shell expects after Ctrl-C
            raise err from None
        finally:
            store.close()
    elif not out.is_dir():
        out.mkdir(parents=True)
    wall = time.perf_counter() - t0
    timing = info.setdefault('timing', {})
    timing['spec_s'] = t_spec
    timing['startup_s'] = started_s
    ran = [results[c.id] for c in todo if c.id in results]
    timing['cell_compute_s'] = [r['wall_s'] for r in ran]
    per_pid = {}
    for r in ran:                       # a split cell's parts ran where they ran
        for part in r.get('parts', [r]):
            per_pid[part['pid']] = per_pid.get(part['pid'], 0.0) + part['wall_s']
    timing['busiest_worker_compute_s'] = max(per_pid.values(), default=0.0)
    t = time.perf_counter()
    table = write_table(spec, results, out, extra={'last_run': {
        'cells_run': len(todo), 'wall_s': wall, **info}})
    plots = plot_campaign(spec, results, out)
    timing['outputs_s'] = time.perf_counter() - t     # printed only: the sidecar is written
    up = info.get('cluster_start_s')
    print(f'{len(todo)} cell(s)' + (f' ({info["tasks"]} tasks)' if 'tasks' in info else '')
          + f' run in {wall:.2f} s'
          + (f' (cluster up after {up:.2f} s, cells {wall - up:.2f} s)' if up is not None
             else '') + f'; table: {table}')
    if todo:
        print(_timing_line(timing))
    for p in plots:
        print(f'plot: {p}')
    # everything is written and closed, and the process ends next: freeze the objects of
    # the libraries loaded (distributed, numpy, matplotlib) so that the interpreter's exit
    # does not walk them in its last collections (about 0.3 s of teardown, to a few ms)
    gc.freeze()
    return 0


def _timing_line(t: dict) -> str:
    """Where the time went, one line (the same figures are in results.json's last_run)."""
    cells = ', '.join(f'{x:.2f}' for x in t['cell_compute_s'])
    up = '' if t['startup_s'] is None else f'start-up {t["startup_s"]:.2f} s, '
    return (f'timing: {up}spec {t["spec_s"]:.2f} s, dask import {t["import_s"]:.2f} s, cluster '
            f'start {t["cluster_s"]:.2f} s, worker check {t["check_s"]:.2f} s (slowest worker '
            f'start -> ready {t["worker_ready_s"]:.2f} s), cells {t["cells_s"]:.2f} s '
            f'(compute per cell {cells} s, busiest worker {t["busiest_worker_compute_s"]:.2f} '
            f's), cluster close {t["close_s"]:.2f} s, table + plots {t["outputs_s"]:.2f} s')


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'campaign', help='a grid of parameters x seeds over an offline experiment, on Dask',
        description='Run every cell (grid point x seed) of a campaign spec on Dask: a local '
                    'cluster of processes by default, or an existing cluster (--scheduler). '
                    'Results: one CSV table (+ JSON sidecar with the spec and versions) and a '
                    'plot per swept pair; a re-run skips finished cells. Spec format: '
                    'docs/campaigns.md, example config/campaigns/acquisition_fou_arw.yaml.')
    p.add_argument('spec', metavar='SPEC.yaml', help='the campaign spec')
    p.add_argument('--out', metavar='DIR',
                   help='output folder (default: campaigns/<spec file name without .yaml>)')
    p.add_argument('--workers', type=int, metavar='N',
                   help='worker processes of the local cluster (default: one per CPU core)')
    p.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                   help='use the existing Dask cluster of this scheduler instead')
    p.add_argument('--connect-timeout', type=float, default=5.0, metavar='S',
                   help='seconds to wait for --scheduler to answer')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.set_defaults(func=_run)


if __name__ == '__main__':          # pragma: no cover
    sys.exit('run as: lct-ff campaign SPEC.yaml')
