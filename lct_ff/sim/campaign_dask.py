"""Running a campaign's cells on Dask (``dask.distributed``).

- **Cluster.** By default a :class:`distributed.LocalCluster` of worker *processes* on this
  machine (``workers`` of them, one thread each, bound to 127.0.0.1, no dashboard): no set-up.
  Its workers are forked from a fork server started first (:func:`start_fork_server`), which
  imports distributed and the experiments once while this process imports distributed: a
  worker's start-up is paid once however many there are, not once per worker.
  With ``scheduler="tcp://HOST:PORT"`` the cells go to an existing cluster (``dask scheduler``
  and ``dask worker`` started by the user, every worker with the same lct_ff importable).
- **Reaching the scheduler.** The address is probed first with a bounded handshake (Dask's own
  connect waits for ever on a port that accepts but never answers): a scheduler that does not
  answer within ``connect_timeout_s`` is an :class:`~lct_ff.errors.LctFfError` naming the
  address, raised before anything is written.
- **Tasks** (:mod:`lct_ff.sim.campaign_parts`): a whole cell, or a range of a split cell's
  trials, keyed by the cell's id (and the range), planned once the number of workers is
  known and submitted largest first (Dask priorities). A local cluster hands a worker its
  next task only when it is free (``worker-saturation`` 1.0), so the last, smallest tasks go
  to whichever worker finishes first. A worker that dies takes its running tasks with it;
  the scheduler gives them to another worker (up to Dask's
  ``distributed.scheduler.allowed-failures`` times per task). Each future is read once and
  each result written once, so no cell is counted twice.
- Every worker must report the client's lct_ff, numpy and scipy versions (the results depend on
  them); a mismatch is an error.
"""
from __future__ import annotations

import asyncio
import logging
import os
import threading
import time

from lct_ff.env import process_age_s, progress_bar
from lct_ff.errors import LctFfError

__all__ = ['probe_scheduler', 'run_tasks']

#: a worker that does not show up on an existing scheduler within this long is an error
WAIT_FOR_WORKERS_S = 30.0


def _first_bytes(address: str, timeout_s: float) -> None:
    """A Dask scheduler speaks first (its handshake) on a new TCP connection: wait for that
    with the socket module alone, before paying for ``distributed``'s import (seconds on a
    loaded machine), so a dead address fails fast."""
    # lazy: socket takes ~6 ms to import; only _first_bytes() needs it
    import socket

    # lazy: urllib takes ~10 ms to import; only _first_bytes() needs it
    from urllib.parse import urlsplit
    u = urlsplit(address)
    if u.scheme not in ('tcp', 'tls') or not u.hostname or u.port is None:
        raise LctFfError(f'bad scheduler address {address!r}: expected tcp://HOST:PORT')
    t_end = time.monotonic() + timeout_s
    try:
        with socket.create_connection((u.hostname, u.port), timeout=timeout_s) as s:
            s.settimeout(max(0.01, t_end - time.monotonic()))
            if not s.recv(1):
                raise ConnectionResetError('closed the connection at once')
    except (OSError, TimeoutError) as exc:
        why = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
        raise LctFfError(f'scheduler {address} does not answer (no Dask scheduler reached in '
                         f'{timeout_s:g} s; {why}); start one with "dask scheduler" or leave '
                         f'--scheduler out for a local cluster') from None


def probe_scheduler(address: str, timeout_s: float = 5.0) -> dict:
    """Connect to ``address``, ask its identity, return it; LctFfError if it does not answer
    within ``timeout_s`` or is not a Dask scheduler."""
    if address.startswith('tcp://'):
        _first_bytes(address, timeout_s)
    # lazy: dask.distributed is slow to import; only probe_scheduler() needs it
    from distributed.comm import connect

    async def go():
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({'op': 'identity', 'reply': True})
            return await comm.read()
        finally:
            comm.abort()

    try:
        ident = asyncio.run(asyncio.wait_for(go(), timeout_s))
    except (OSError, TimeoutError) as exc:
        why = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
        raise LctFfError(f'scheduler {address} does not answer (no Dask scheduler reached in '
                         f'{timeout_s:g} s; {why}); start one with "dask scheduler" or leave '
                         f'--scheduler out for a local cluster') from None
    except ValueError as exc:           # a malformed address
        raise LctFfError(f'bad scheduler address {address!r}: {exc}') from None
    if not isinstance(ident, dict) or ident.get('type') != 'Scheduler':
        raise LctFfError(f'{address} answered but is not a Dask scheduler ({ident!r:.80})')
    return ident


def _worker_versions() -> dict:
    # lazy: lct_ff.sim.campaign loads numpy at import; only _worker_versions() needs it
    from lct_ff.sim.campaign import versions
    v = versions()
    return {k: v[k] for k in ('lct_ff', 'numpy', 'scipy')}


def _worker_check() -> dict:
    """On a worker: its versions (:func:`_worker_versions`, which also imports the
    experiments) and its process's age once they are loaded (``ready_age_s``, from
    ``/proc``: how long the worker took from its start to ready)."""
    return {'versions': _worker_versions(), 'ready_age_s': process_age_s()}


#: what the fork server imports once, before it forks each worker of a local cluster (with
#: what the first acquisition trial would load: numpy's generators), and last the module
#: that freezes all of it out of the garbage collector's walks
FORK_SERVER_PRELOAD = ('distributed', 'lct_ff.sim.campaign_parts', 'numpy.random',
                       'lct_ff.sim.campaign_forkserver_ready')
#: the environment dask's nanny sets before it starts a worker process
#: (``distributed.nanny.pre-spawn-environ``, dask's defaults, and the hash seed the nanny
#: fixes): the fork server starts before distributed is imported, so it gets them from here.
#: Not dask's ``MALLOC_TRIM_THRESHOLD_`` (:data:`LOCAL_CLUSTER_CONFIG`).
WORKER_ENV = {'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1',
              'PYTHONHASHSEED': '6640'}
#: the local cluster's dask settings (beside the workers' start method): one task per worker
#: at a time (the scheduler keeps the rest queued in priority order, so the last tasks go to
#: whichever worker is free first), and no
#: ``MALLOC_TRIM_THRESHOLD_`` for spawned workers either. Dask sets that variable so that a
#: long-lived worker hands freed memory back to the system; setting it also stops glibc from
#: raising its mmap threshold, so every multi-megabyte array a cell allocates is a fresh
#: mapping whose pages fault in zeroed: an acquisition cell then costs 60-75 % more CPU
#: (measured with ``getrusage``: 0.3-0.6 million page faults, ~1 s of system time per
#: 20-trial cell). A campaign worker lives for one campaign. A value in this process's
#: environment still wins (dask's rule).
LOCAL_CLUSTER_CONFIG = {'distributed.scheduler.worker-saturation': 1.0,
                        'distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_': None}


def start_fork_server() -> bool:
    """Start the process the local cluster's workers are forked from, now; False where
    this platform has no fork server (the workers are then spawned, Dask's default).

    It imports :data:`FORK_SERVER_PRELOAD` once, while this process goes on importing
    distributed and starting the scheduler (on another core, where there is one); each worker
    is then a fork of it with everything loaded, so N workers cost about one start-up
    instead of N interpreters importing the same modules side by side, and a worker ends
    without an interpreter teardown. The environment the nanny would set before a worker
    process starts (:data:`WORKER_ENV`, where not set already) is set here, before the
    server starts, since forked workers inherit the server's.
    """
    # lazy: only a local cluster forks its workers from the server
    import multiprocessing

    # lazy: only a local cluster forks its workers from the server
    from multiprocessing import forkserver
    if 'forkserver' not in multiprocessing.get_all_start_methods():
        return False
    for k, v in WORKER_ENV.items():
        if os.environ.get(k) in (None, '') or (k == 'PYTHONHASHSEED' and os.environ[k] == '0'):
            os.environ[k] = v
    multiprocessing.get_context('forkserver').set_forkserver_preload(list(FORK_SERVER_PRELOAD))
    forkserver.ensure_running()
    return True


def stop_fork_server_soon() -> None:
    """Ask the fork server to end, in a thread of its own (non-daemon: this process reaps it
    before it exits). Its interpreter teardown then runs beside the table and the plots
    instead of after this process has ended, where whoever reads this process's output waits
    for it (the server holds the same stdout). Uses the standard library's own stop
    (``ForkServer._stop``); where that is missing the server ends with this process, as
    before."""
    # lazy: only a local cluster forks its workers from the server
    from multiprocessing import forkserver
    stop = getattr(getattr(forkserver, '_forkserver', None), '_stop', None)
    if stop is not None:
        threading.Thread(target=stop, name='fork-server-stop').start()


def run_tasks(plan, on_result, *, scheduler: str | None = None,
              workers: int | None = None, connect_timeout_s: float = 5.0,
              progress: bool = True, on_ready=None) -> dict:
    """Compute the tasks (:class:`lct_ff.sim.campaign_parts.Task`) ``plan(n_workers)``
    returns once the cluster is up, on Dask, in their order of priority.

    ``on_ready(info)`` is called once the cluster is up and the tasks planned (before the
    first is submitted: the caller creates its output there); ``on_result(task, result)``
    once per finished task, in completion order. Returns ``{"workers": n, "scheduler":
    address, "tasks": n, "timing": {...}}``, ``timing`` the wall time (s) of each phase:
    ``import_s`` (distributed), ``cluster_s`` (the local cluster's scheduler and workers
    started and registered, or the connection to an existing one), ``check_s`` (every
    worker's versions, which imports the experiments there), ``worker_ready_s`` (the slowest
    worker's process start to the end of that check), ``cells_s`` (first submit to last
    result) and ``close_s`` (client and cluster shut down).
    """
    timing = {}
    t = time.perf_counter()
    # first: the workers' server imports while this process imports distributed
    forked = scheduler is None and start_fork_server()
    # lazy: dask.distributed is slow to import; only run_tasks() needs it
    from distributed import Client, LocalCluster, as_completed

    # lazy: lct_ff.sim.campaign_parts loads numpy at import; only run_tasks() needs it
    from lct_ff.sim.campaign_parts import run_task
    timing['import_s'] = time.perf_counter() - t
    t = time.perf_counter()
    cluster = None
    if scheduler is not None:
        probe_scheduler(scheduler, connect_timeout_s)
        try:
            client = Client(scheduler, timeout=connect_timeout_s)
        except OSError as exc:
            raise LctFfError(f'scheduler {scheduler} does not answer: {exc}') from None
    else:
        n = int(workers or os.cpu_count() or 1)
        # lazy: dask comes with distributed (imported above); only a local cluster needs it
        import dask
        method = 'forkserver' if forked else 'spawn'
        with dask.config.set({'distributed.worker.multiprocessing-method': method,
                              **LOCAL_CLUSTER_CONFIG}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host='127.0.0.1', dashboard_address=None,
                                   silence_logs=logging.ERROR)
        client = Client(cluster)
    info = {}
    try:
        if scheduler is not None:
            try:
                client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
            except TimeoutError:
                raise LctFfError(f'scheduler {scheduler} has no workers (none within '
                                 f'{WAIT_FOR_WORKERS_S:g} s); start some with "dask worker '
                                 f'{scheduler}"') from None
        timing['cluster_s'] = time.perf_counter() - t
        t = time.perf_counter()
        mine = _worker_versions()
        checks = client.run(_worker_check)
        for addr, v in checks.items():
            if v['versions'] != mine:
                raise LctFfError(f'worker {addr} runs {v["versions"]}, this client {mine}: '
                                 f'every worker needs the same lct_ff, numpy and scipy')
        timing['check_s'] = time.perf_counter() - t
        ages = [v['ready_age_s'] for v in checks.values() if v['ready_age_s'] is not None]
        timing['worker_ready_s'] = max(ages, default=float('nan'))
        info.update(scheduler=client.scheduler.address,
                    workers=len(client.scheduler_info()['workers']), timing=timing)
        tasks = plan(info['workers'])
        info['tasks'] = len(tasks)
        if on_ready is not None:
            on_ready(info)
        t = time.perf_counter()
        by_key = {}
        futures = []
        for rank, task in enumerate(tasks):
            f = client.submit(run_task, task.to_dict(), key=task.key, pure=False,
                              priority=len(tasks) - rank)
            by_key[f.key] = task
            futures.append(f)
        bar = progress_bar(total=len(futures), desc=f'campaign ({info["workers"]} workers)',
                           unit='task', disable=not progress)
        try:
            for fut in as_completed(futures):
                task = by_key[fut.key]
                try:
                    res = fut.result()
                except Exception as exc:    # the experiment raised (or the task's workers died)
                    what = '' if task.start is None else f' trials {task.start}-{task.stop - 1}'
                    raise LctFfError(f'cell {task.cell.index} ({task.cell.id}){what} failed: '
                                     f'{type(exc).__name__}: {exc}') from None
                on_result(task, res)
                bar.update(1)
        finally:
            bar.close()
        timing['cells_s'] = time.perf_counter() - t
    finally:
        t = time.perf_counter()
        client.close()
        if cluster is not None:
            cluster.close()
        if forked:
            stop_fork_server_soon()
        timing['close_s'] = time.perf_counter() - t
    return info
