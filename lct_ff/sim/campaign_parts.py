"""A campaign's tasks: whole cells, or cells split into trial ranges, and their joining.

A cell is the unit of a campaign's table; a *task* is the unit of work a worker gets. Cells
need not cost the same (an acquisition cell at ±0.2° searches a pattern period four times as
long as one at ±0.1°), and a campaign may have fewer cells than workers; with one task per
cell the workers then wait for the largest. An experiment whose cell is a set of independent
trials (:class:`lct_ff.sim.campaign.Experiment` with ``n_trials``, ``run_part`` and
``merge``: the acquisition Monte-Carlo) can be split into trial ranges instead:

- **The same numbers.** Trial ``i`` of a cell draws from that cell's seed alone (the draws of
  all trials made up front, then a generator per trial: :func:`lct_ff.sim.acquisition.
  simulate_trials`), so ranges joined by the experiment's ``merge`` give its single-process
  run bit for bit, whatever the ranges, their order and the workers that ran them
  (``test/test_campaign.py`` checks splits against the whole cell, and the tables of one and
  two workers).
- **The plan** (:func:`plan_tasks`). With one worker nothing is split. With ``W`` workers a
  cell is cut into ranges of about ``1 / (PARTS_PER_WORKER x W)`` of the campaign's estimated
  cost (the experiment's ``cost``), whole trials, at least one; a cell no larger than that
  stays one task. The tasks start largest first (Dask priorities), so the small ones fill in
  at the end and the workers finish together.
- **The journal.** A finished range is appended to ``cells.jsonl`` as a *part* line; when a
  cell's parts cover its trials, the joined cell line follows. A re-run keeps the parts of an
  unfinished cell and runs only its missing trials (:class:`CellAssembler`). A part a dead
  worker took with it is re-run by the scheduler, read once and written once; a part that
  covers trials already held is not added (no trial is counted twice).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
import time

from lct_ff.errors import LctFfError
from lct_ff.sim.campaign import EXPERIMENTS, Cell, finite_or_none, run_cell

__all__ = ['PARTS_PER_WORKER', 'Task', 'plan_tasks', 'run_task', 'CellAssembler']

#: a split cell's ranges are about 1 / (PARTS_PER_WORKER x workers) of the campaign's cost
PARTS_PER_WORKER = 4


@dataclass(frozen=True)
class Task:
    """One unit of work: a whole cell (``start`` None) or its trials ``start .. stop - 1``."""

    cell: Cell
    start: int | None = None
    stop: int | None = None
    cost: float = 1.0

    @property
    def key(self) -> str:
        """The Dask key: unique per cell and range, so a re-run task is the same task."""
        base = f'lct-ff-cell-{self.cell.id}'
        return base if self.start is None else f'{base}-trials-{self.start}-{self.stop}'

    def to_dict(self) -> dict:
        return {'cell': self.cell.to_dict(), 'start': self.start, 'stop': self.stop}


def cell_id_of_key(key: str) -> str:
    """The cell id of a :attr:`Task.key`."""
    return key.removeprefix('lct-ff-cell-').split('-trials-')[0]


def _n_trials(cell: Cell) -> int | None:
    exp = EXPERIMENTS[cell.experiment]
    return None if exp.n_trials is None else exp.n_trials(cell.params, cell.options)


def missing_ranges(n: int, held) -> list[tuple[int, int]]:
    """The ranges of ``0 .. n - 1`` not covered by the ``(start, stop)`` pairs ``held``."""
    covered = [False] * n
    for a, b in held:
        for i in range(max(0, a), min(n, b)):
            covered[i] = True
    out, i = [], 0
    while i < n:
        if covered[i]:
            i += 1
            continue
        j = i
        while j < n and not covered[j]:
            j += 1
        out.append((i, j))
        i = j
    return out


def split_range(start: int, stop: int, k: int) -> list[tuple[int, int]]:
    """``start .. stop - 1`` in ``k`` consecutive ranges whose sizes differ by at most one."""
    n = stop - start
    k = max(1, min(k, n))
    cuts = [start + (i * n) // k for i in range(k + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


def plan_tasks(cells, n_workers: int, held: dict | None = None) -> list[Task]:
    """The tasks computing ``cells`` on ``n_workers`` workers, largest first.

    ``held``: cell id -> ``(start, stop)`` ranges already journaled for that cell: only its
    other trials become tasks (and with none left, none). See the module docstring.
    """
    held = held or {}
    units = []                          # (cell, ranges or None, cost of the cell, n trials)
    for c in cells:
        cost = float(EXPERIMENTS[c.experiment].cost(c.params, c.options))
        n = _n_trials(c)
        if n is None:
            units.append((c, None, cost, None))
        else:
            units.append((c, missing_ranges(n, held.get(c.id, ())), cost, n))
    total = sum(cost if r is None else cost * sum(b - a for a, b in r) / n
                for c, r, cost, n in units)
    target = total / (PARTS_PER_WORKER * n_workers) if n_workers > 1 else math.inf
    tasks = []
    for c, ranges, cost, n in units:
        if ranges is None or (ranges == [(0, n)] and cost <= target):
            tasks.append(Task(c, cost=cost))
            continue
        for a, b in ranges:
            part_cost = cost * (b - a) / n
            k = 1 if math.isinf(target) else max(1, round(part_cost / target))
            for s, e in split_range(a, b, k):
                tasks.append(Task(c, s, e, cost * (e - s) / n))
    tasks.sort(key=lambda t: (-t.cost, t.cell.index, t.start or 0))
    return tasks


def run_task(task: dict) -> dict:
    """Compute one task (:meth:`Task.to_dict`) on a worker: a whole cell's result
    (:func:`lct_ff.sim.campaign.run_cell`) or a part's (``part_of``, ``index``, ``trials``,
    ``outcomes``, ``wall_s``, ``cpu_s``, ``pid``)."""
    cell = task['cell']
    if task['start'] is None:
        return run_cell(cell)
    exp = EXPERIMENTS[cell['experiment']]
    w0, c0 = time.perf_counter(), time.process_time()
    outcomes = exp.run_part(cell['params'], cell['seed'], cell['options'], task['start'],
                            task['stop'])
    return {'part_of': cell['id'], 'index': cell['index'],
            'trials': [task['start'], task['stop']], 'outcomes': outcomes,
            'wall_s': time.perf_counter() - w0, 'cpu_s': time.process_time() - c0,
            'pid': os.getpid()}


def merge_parts(cell: Cell, parts: list) -> dict:
    """The cell result (as :func:`lct_ff.sim.campaign.run_cell`'s, plus ``parts``: each
    range's trials, worker pid, wall and CPU time) of part results covering its trials."""
    exp = EXPERIMENTS[cell.experiment]
    parts = sorted(parts, key=lambda p: p['trials'][0])
    metrics = exp.merge(cell.params, cell.seed, cell.options,
                        [(p['trials'][0], p['trials'][1], p['outcomes']) for p in parts])
    return {'id': cell.id, 'index': cell.index,
            'metrics': {k: finite_or_none(v) for k, v in metrics.items()},
            'wall_s': sum(p['wall_s'] for p in parts), 'cpu_s': sum(p['cpu_s'] for p in parts),
            'parts': [{k: p[k] for k in ('trials', 'pid', 'wall_s', 'cpu_s')} for p in parts]}


class CellAssembler:
    """Collects the parts of split cells until each cell's trials are covered.

    ``held``: cell id -> part records already journaled (:meth:`ResultStore.parts`). A
    record covering a trial already held, or of a cell already joined, is dropped, here and
    in :meth:`add`.
    """

    def __init__(self, cells, held: dict | None = None):
        self._cells = {c.id: c for c in cells}
        self._parts = {}
        self._done = set()
        for cid, recs in (held or {}).items():
            if cid in self._cells:
                for r in recs:
                    self._take(r)

    def _take(self, rec: dict) -> bool:
        cid = rec['part_of']
        cell = self._cells.get(cid)
        if cell is None:
            raise LctFfError(f'a part of cell {cid} that is not in this campaign')
        if cid in self._done:                 # joined already: nothing more to take
            return False
        n = _n_trials(cell)
        a, b = rec['trials']
        have = self._parts.setdefault(cid, [])
        if not 0 <= a < b <= (n or 0) or any(a < q['trials'][1] and q['trials'][0] < b
                                             for q in have):
            return False
        have.append(rec)
        return True

    def held_ranges(self) -> dict:
        """Cell id -> the ``(start, stop)`` ranges held (for :func:`plan_tasks`)."""
        return {cid: [tuple(p['trials']) for p in ps] for cid, ps in self._parts.items()}

    def _complete(self, cid: str) -> dict | None:
        cell = self._cells[cid]
        if missing_ranges(_n_trials(cell), self.held_ranges().get(cid, ())):
            return None
        self._done.add(cid)
        return merge_parts(cell, self._parts.pop(cid))

    def complete(self) -> list[dict]:
        """Cell results of every cell whose held parts already cover its trials."""
        return [r for r in (self._complete(cid) for cid in list(self._parts)) if r]

    def add(self, rec: dict) -> tuple[bool, dict | None]:
        """Take a part result: (whether it was new, the cell's result if now complete)."""
        if not self._take(rec):
            return False, None
        return True, self._complete(rec['part_of'])
