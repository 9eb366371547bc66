"""``lct-ff campaign``: spec validation, worker-count independence, resuming, a worker killed
mid-campaign, an unreachable scheduler.

The campaigns run as real processes on real Dask clusters on 127.0.0.1 (a LocalCluster of
worker processes, or a ``dask scheduler`` and ``dask worker`` processes started here); the
cells are tiny (few trials, short holds) so the file stays fast.
"""
import csv
import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

import pytest
from ros_helpers import child_env, run_cli, wait_until
import yaml

from lct_ff.cli import main
from lct_ff.sim.acquisition import AcquisitionConfig, run_acquisition
from lct_ff.sim.campaign import EXPERIMENTS, load_spec, parse_spec, run_cell
from lct_ff.sim.campaign_parts import (
    CellAssembler,
    cell_id_of_key,
    merge_parts,
    plan_tasks,
    run_task,
    split_range,
)

#: acquisition cells of a few ms each: 'arw' knowledge, short hold, two trials
FAST = {'experiment': 'acquisition', 'trials': 2, 'seeds': [0, 1],
        'fixed': {'knowledge': 'arw', 'hold_s': 2.0},
        'grid': {'fou_half_angle_deg': [0.1, 0.2], 'pattern': ['spiral', 'grid']}}


def _spec(tmp_path, doc, name='spec.yaml'):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _rows(out: Path) -> list[dict]:
    with open(out / 'results.csv', newline='') as f:
        return list(csv.DictReader(f))


def _journal(out: Path) -> list[dict]:
    """The journal's complete lines (cells and parts of split cells)."""
    recs = []
    for line in (out / 'cells.jsonl').read_text().splitlines():
        try:
            recs.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return recs


def _journal_ids(out: Path) -> list[str]:
    """Cell ids of the journal's complete cell lines, repeats kept."""
    return [r['id'] for r in _journal(out) if 'part_of' not in r]


def _parts_cover_once(out: Path) -> dict:
    """Cell id -> its trials as the part lines hold them: each exactly once, or fail."""
    held = {}
    for r in _journal(out):
        if 'part_of' in r:
            held.setdefault(r['part_of'], []).extend(range(*r['trials']))
    for cid, trials in held.items():
        assert sorted(trials) == list(range(len(trials))), (cid, sorted(trials))
    return held


@pytest.mark.parametrize('change,match', [
    ({'experiment': 'acquisitions'}, "unknown experiment 'acquisitions'"),
    ({'experiment': None}, 'unknown experiment None'),
    ({'trails': 3}, "unknown key(s) ['trails']"),
    ({'grid': {}}, 'grid is empty'),
    ({'grid': {'fou_half_angle_deg': []}}, 'grid.fou_half_angle_deg is empty'),
    ({'grid': {'fou_deg': [0.1]}}, "unknown acquisition parameter(s) ['fou_deg'] in grid"),
    ({'fixed': {'knowledg': 'arw'}}, "['knowledg'] in fixed"),
    ({'grid': {'fou_half_angle_deg': 0.1}}, 'grid.fou_half_angle_deg must be a list'),
    ({'grid': {'fou_half_angle_deg': [0.1, 0.1]}}, 'grid.fou_half_angle_deg repeats'),
    ({'trials': 0}, 'trials must be a positive integer, got 0'),
    ({'trials': -5}, 'trials must be a positive integer, got -5'),
    ({'trials': 2.5}, 'trials must be a positive integer, got 2.5'),
    ({'seeds': []}, 'seeds must be a non-empty list'),
    ({'seeds': {'count': 0}}, 'seeds.count must be a positive integer, got 0'),
    ({'seeds': [1, 1]}, 'repeats a seed'),
    ({'seeds': [-1]}, 'seeds: -1 is not an integer >= 0'),
    ({'seeding': 'random'}, "seeding must be one of ('common', 'per_cell')"),
    ({'methods': ['linear']}, 'methods does not apply to acquisition'),
    ({'grid': {'fou_half_angle_deg': [0.1, -0.2]}},
     'fou_half_angle_deg=-0.2: fou_half_angle_deg must be a positive number'),
    ({'grid': {'pattern': ['spiral', 'zigzag']}}, "pattern must be 'spiral' or 'grid'"),
    ({'experiment': 'table4', 'trials': None, 'fixed': {}, 'grid': {'case': ['case3']}},
     "case must be one of ('case1', 'case2')"),
    ({'experiment': 'table4', 'trials': None, 'fixed': {}, 'grid': {'duration_s': [60]}},
     "table4 needs ['case']"),
    ({'experiment': 'table4', 'trials': None, 'fixed': {}, 'grid': {'case': ['case1']},
      'methods': ['linear', 'kalman']}, "unknown table4 method(s) ['kalman']"),
    ({'experiment': 'sweep', 'trials': None, 'fixed': {},
      'grid': {'amplitude_rad_s': [0.01, 0]}}, 'amplitude_rad_s must be a positive number'),
])
def test_bad_specs_exit_2_naming_the_problem(tmp_path, capsys, change, match):
    doc = {**FAST, **change}
    doc = {k: v for k, v in doc.items() if v is not None or k == 'experiment'}
    out = tmp_path / 'out'
    rc = main(['campaign', str(_spec(tmp_path, doc)), '--out', str(out), '--no-progress'])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith('lct-ff campaign: error:') and err.count('\n') == 1, err
    assert match in err, err
    assert not out.exists()                                     # nothing written


def test_missing_and_invalid_files_and_options(tmp_path, capsys):
    assert main(['campaign', str(tmp_path / 'nope.yaml')]) == 2
    assert 'does not exist' in capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text('grid: [unclosed\n')
    assert main(['campaign', str(bad)]) == 2
    assert 'not valid YAML' in capsys.readouterr().err
    f = _spec(tmp_path, FAST)
    assert main(['campaign', str(f), '--workers', '0']) == 2
    assert '--workers must be >= 1, got 0' in capsys.readouterr().err


def test_every_shipped_spec_is_valid():
    specs = sorted((Path(__file__).resolve().parents[1] / 'config' / 'campaigns').glob('*.yaml'))
    assert len(specs) >= 2
    for p in specs:
        assert load_spec(p).cells()


def test_cells_are_seeded_by_their_key_and_match_lct_ff_acquire():
    spec = load_spec(Path(__file__).resolve().parents[1] / 'config' / 'campaigns'
                     / 'acquisition_fou_arw.yaml')
    cells = spec.cells()
    assert len(cells) == 2 * 3 * 2 and len({c.id for c in cells}) == len(cells)
    # common random numbers: a cell's seed is the spec's; per_cell: derived from the key
    c = cells[3]
    assert c.seed == c.replicate_seed == spec.seeds[c.index % 2]
    per = parse_spec({**spec.source, 'seeding': 'per_cell'})
    seeds = [x.seed for x in per.cells()]
    assert len(set(seeds)) == len(seeds) and per.cells()[3].id != c.id
    assert seeds == [x.seed for x in per.cells()]                 # deterministic
    # a cell is `lct-ff acquire` at that grid point and seed (same draws, same numbers)
    small = parse_spec({**FAST, 'seeds': [3]})
    cell = small.cells()[1]
    got = run_cell(cell.to_dict())['metrics']
    ref, _ = run_acquisition(AcquisitionConfig(n_trials=2, seed=3, knowledge='arw', hold_s=2.0,
                                               fou_half_angle_deg=cell.params[
                                                   'fou_half_angle_deg'],
                                               pattern=cell.params['pattern']))
    assert got['compensated_p_acquire'] == ref['compensated']['p_acquire']
    assert got['uncompensated_time_in_fov'] == ref['uncompensated']['time_in_fov']


#: acquisition cells with the gyro knowledge model (the default), a few trials, short hold
SPLIT = {'experiment': 'acquisition', 'trials': 5, 'seeds': [0],
         'fixed': {'hold_s': 2.0}, 'grid': {'fou_half_angle_deg': [0.1, 0.2]}}


@pytest.mark.parametrize('knowledge', ['gyro', 'ideal'])
def test_a_cell_split_into_trial_ranges_is_the_whole_cell_bit_for_bit(knowledge):
    # every split, in any order, through the journal's JSON, joins to the single-process run
    cell = parse_spec({**SPLIT, 'trials': 6, 'seeds': [7],
                       'fixed': {**SPLIT['fixed'], 'knowledge': knowledge}}).cells()[1]
    whole = run_cell(cell.to_dict())['metrics']
    assert whole['compensated_p_acquire'] > whole['uncompensated_p_acquire']   # not trivial
    for ranges in ([(0, 6)], [(4, 6), (0, 1), (1, 4)], [(i, i + 1) for i in range(6)][::-1]):
        parts = [json.loads(json.dumps(run_task({'cell': cell.to_dict(), 'start': a,
                                                 'stop': b}), allow_nan=False))
                 for a, b in ranges]
        joined = merge_parts(cell, parts)
        assert joined['metrics'] == whole, ranges
        assert [p['trials'] for p in joined['parts']] == sorted([a, b] for a, b in ranges)


def test_plan_splits_only_with_workers_to_share_and_largest_first():
    spec = parse_spec({**SPLIT, 'trials': 20, 'seeds': [0, 1]})
    cells = spec.cells()
    cost = [EXPERIMENTS['acquisition'].cost(c.params, c.options) for c in cells]
    assert cost[2] > 1.5 * cost[0]                        # ±0.2° searches 4x as long
    one = plan_tasks(cells, 1)
    assert [(t.cell.index, t.start) for t in one] == [(2, None), (3, None), (0, None),
                                                      (1, None)]
    for workers in (2, 3, 8):
        tasks = plan_tasks(cells, workers)
        assert [t.cost for t in tasks] == sorted((t.cost for t in tasks), reverse=True)
        largest = max(t.cost for t in tasks)
        assert largest <= 1.5 * sum(cost) / (4 * workers), workers
        for c in cells:                                   # each trial in exactly one task
            trials = sorted(i for t in tasks if t.cell.id == c.id
                            for i in (range(20) if t.start is None else range(t.start, t.stop)))
            assert trials == list(range(20)), (workers, c.index)
        assert len({t.key for t in tasks}) == len(tasks)
    # held ranges: only the other trials; a cell held entirely: no task
    held = {cells[0].id: [(0, 7), (12, 20)], cells[1].id: [(0, 20)]}
    tasks = plan_tasks(cells[:2], 2, held)
    assert {t.cell.index for t in tasks} == {0}
    assert sorted(i for t in tasks for i in range(t.start, t.stop)) == list(range(7, 12))
    # not split: the 'arw' stand-in (it draws every trial's knowledge error at once) and
    # experiments without trials
    arw = parse_spec({**SPLIT, 'trials': 20, 'fixed': {'knowledge': 'arw'}}).cells()
    assert all(t.start is None for t in plan_tasks(arw, 4))
    t4 = parse_spec({'experiment': 'table4', 'grid': {'case': ['case1', 'case2']}}).cells()
    assert [t.start for t in plan_tasks(t4, 4)] == [None, None]
    assert split_range(3, 10, 3) == [(3, 5), (5, 7), (7, 10)]
    assert split_range(0, 2, 5) == [(0, 1), (1, 2)]


def test_assembler_joins_a_cell_once_and_never_counts_a_trial_twice():
    cell = parse_spec({**SPLIT, 'trials': 4, 'fixed': {'knowledge': 'ideal',
                                                       'hold_s': 1.0}}).cells()[0]
    part = {r: run_task({'cell': cell.to_dict(), 'start': r[0], 'stop': r[1]})
            for r in ((0, 2), (2, 4), (1, 3))}
    asm = CellAssembler([cell], {cell.id: [part[(0, 2)]]})         # journaled by a past run
    assert asm.held_ranges() == {cell.id: [(0, 2)]} and asm.complete() == []
    assert asm.add(part[(0, 2)]) == (False, None)                  # the same trials again
    assert asm.add(part[(1, 3)]) == (False, None)                  # overlapping: dropped
    new, joined = asm.add(part[(2, 4)])
    assert new and joined['metrics'] == run_cell(cell.to_dict())['metrics']
    assert asm.add(part[(2, 4)]) == (False, None)                  # the cell is complete
    bad = dict(part[(2, 4)], trials=[3, 9])
    assert CellAssembler([cell]).add(bad) == (False, None)         # beyond the cell's trials


def test_split_cells_same_table_on_one_or_two_workers_and_a_rerun_keeps_their_parts(tmp_path):
    f = _spec(tmp_path, SPLIT)
    one, two, three = tmp_path / 'w1', tmp_path / 'w2', tmp_path / 'w3'
    r = run_cli('campaign', str(f), '--out', str(one), '--workers', '1', '--no-progress',
                timeout=240)
    assert r.returncode == 0, r.stderr
    assert '2 cell(s) (2 tasks)' in r.stdout and not _parts_cover_once(one)   # not split
    r = run_cli('campaign', str(f), '--out', str(two), '--workers', '2', '--no-progress',
                timeout=240)
    assert r.returncode == 0, r.stderr
    text = (one / 'results.csv').read_text()
    assert (two / 'results.csv').read_text() == text                # byte for byte
    held = _parts_cover_once(two)
    assert sorted(len(v) for v in held.values()) == [5, 5]          # both cells split
    parts = [x for x in _journal(two) if 'part_of' in x]
    assert len({p['pid'] for p in parts}) == 2                      # on both workers
    assert sorted(_journal_ids(two)) == sorted(_journal_ids(one))
    # an interrupted run: the first part lines kept, the next one torn; a re-run runs only
    # the trials they do not hold, and the table is the same
    lines = (two / 'cells.jsonl').read_text().splitlines(keepends=True)
    part_lines = [ln for ln in lines if '"part_of"' in ln]
    three.mkdir()
    (three / 'cells.jsonl').write_text(''.join(part_lines[:2]) + part_lines[2][:50])
    kept = [json.loads(ln) for ln in part_lines[:2]]
    r = run_cli('campaign', str(f), '--out', str(three), '--workers', '2', '--no-progress',
                timeout=240)
    assert r.returncode == 0, r.stderr
    assert (three / 'results.csv').read_text() == text
    _parts_cover_once(three)
    new = [x for x in _journal(three) if 'part_of' in x][2:]
    for k in kept:                                                  # none of them re-run
        assert not any(n['part_of'] == k['part_of'] and n['trials'][0] < k['trials'][1]
                       and k['trials'][0] < n['trials'][1] for n in new), (k, new)
    assert len(_journal_ids(three)) == 2


def test_one_or_two_workers_same_table_and_a_rerun_skips_finished_cells(tmp_path):
    # 12 cells on 1 worker; then a folder holding 7 of them (and a line torn by a crash) is
    # finished on 2 workers: it runs only the 5 missing cells, and the tables are identical
    spec = {**FAST, 'grid': {**FAST['grid'], 'fou_half_angle_deg': [0.1, 0.2, 0.3]}}
    f = _spec(tmp_path, spec)
    one, two = tmp_path / 'w1', tmp_path / 'w2'
    r = run_cli('campaign', str(f), '--out', str(one), '--workers', '1', '--no-progress',
                timeout=240)
    assert r.returncode == 0, r.stderr
    assert 'with 1 worker(s)' in r.stdout and '12 to run' in r.stdout
    lines = (one / 'cells.jsonl').read_text().splitlines(keepends=True)
    two.mkdir()
    (two / 'cells.jsonl').write_text(''.join(lines[:7]) + lines[7][:40])
    r = run_cli('campaign', str(f), '--out', str(two), '--workers', '2', '--no-progress',
                timeout=240)
    assert r.returncode == 0, r.stderr
    assert 'with 2 worker(s)' in r.stdout and '7 already in' in r.stdout \
        and '5 to run' in r.stdout
    assert sum(ln.startswith('timing: start-up ') for ln in r.stdout.splitlines()) == 1, r.stdout
    text = (one / 'results.csv').read_text()
    assert (two / 'results.csv').read_text() == text                # byte for byte
    ids = _journal_ids(two)
    assert len(ids) == len(set(ids)) == 12                          # the torn line skipped
    pids = {json.loads(x)['pid'] for x in (two / 'cells.jsonl').read_text().splitlines()[8:]}
    assert len(pids) == 2                                          # both workers computed
    rows = _rows(one)
    assert [int(x['cell']) for x in rows] == list(range(12))
    assert {x['pattern'] for x in rows} == {'spiral', 'grid'}
    meta = json.loads((one / 'results.json').read_text())
    assert meta['spec'] == spec and meta['versions']['distributed'] and meta['n_rows'] == 12
    assert (one / 'plot_fou_half_angle_deg_by_pattern.png').read_bytes()[:4] == b'\x89PNG'
    # where the time went: consecutive phases of the run, so together no longer than it; each
    # cell's compute inside the cells phase
    run = meta['last_run']
    phases = ('import_s', 'cluster_s', 'check_s', 'cells_s', 'close_s')
    assert all(run['timing'][k] >= 0 for k in phases), run
    assert sum(run['timing'][k] for k in phases) <= run['wall_s'], run
    assert len(run['timing']['cell_compute_s']) == 12, run
    assert 0 < max(run['timing']['cell_compute_s']) <= run['timing']['cells_s'], run
    # the same spec again: nothing to run, no cluster started, the same table
    r = run_cli('campaign', str(f), '--out', str(one), '--no-progress', timeout=60)
    assert r.returncode == 0 and '12 already in' in r.stdout and '0 to run' in r.stdout
    assert 'cluster:' not in r.stdout
    assert (one / 'results.csv').read_text() == text
    assert len(_journal_ids(one)) == 12                             # nothing appended


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_within_10_s_and_writes_nothing(tmp_path):
    f = _spec(tmp_path, FAST)
    silent = socket.socket()                  # accepts connections, never says a word
    silent.bind(('127.0.0.1', 0))
    silent.listen()
    try:
        for port, what in ((_free_port(), 'nothing listens'),
                           (silent.getsockname()[1], 'a silent listener')):
            out = tmp_path / f'out{port}'
            t0 = time.monotonic()
            r = run_cli('campaign', str(f), '--out', str(out), '--scheduler',
                        f'tcp://127.0.0.1:{port}', '--no-progress', timeout=30)
            took = time.monotonic() - t0
            assert r.returncode == 2, (what, r.stderr)
            err = r.stderr.strip().splitlines()
            assert len(err) == 1 and f'scheduler tcp://127.0.0.1:{port} does not answer' \
                in err[0], (what, r.stderr)
            assert took <= 10.0, (what, took)
            assert not out.exists(), what
    finally:
        silent.close()


def test_a_worker_killed_mid_campaign_has_its_cells_rerun_once(tmp_path):
    # 6 cells of ~0.3-1 s on an existing cluster: a scheduler and two workers without a
    # nanny (a killed worker stays dead), all on 127.0.0.1
    doc = {'experiment': 'acquisition', 'trials': 3, 'seeds': [0, 1, 2],
           'fixed': {'knowledge': 'gyro', 'hold_s': 4.0},
           'grid': {'fou_half_angle_deg': [0.1, 0.15]}}
    f = _spec(tmp_path, doc)
    sched_file = tmp_path / 'scheduler.json'
    env = child_env()
    procs = []
    try:
        procs.append(subprocess.Popen(
            [sys.executable, '-m', 'distributed.cli.dask_scheduler', '--host', '127.0.0.1',
             '--port', '0', '--no-dashboard', '--scheduler-file', str(sched_file)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        wait_until(lambda: sched_file.is_file() and sched_file.stat().st_size > 0, 30,
                   what='the scheduler file')
        address = json.loads(sched_file.read_text())['address']
        for i in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, '-m', 'distributed.cli.dask_worker', address, '--nthreads',
                 '1', '--no-nanny', '--host', '127.0.0.1', '--no-dashboard', '--name',
                 f'w{i}'], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout=10) as client:
            client.wait_for_workers(2, timeout=60)
            pids = client.run(os.getpid)                 # worker address -> pid
            out = tmp_path / 'out'
            camp = subprocess.Popen(
                [sys.executable, '-m', 'lct_ff.cli', 'campaign', str(f), '--out', str(out),
                 '--scheduler', address, '--no-progress'], env=env, stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True)
            procs.append(camp)
            # kill the first worker seen running a cell
            victim = {}

            def busy():
                for addr, keys in client.processing().items():
                    if keys and addr in pids:
                        victim['addr'], victim['keys'] = addr, list(keys)
                        return True
                return camp.poll() is not None
            wait_until(busy, 120, what='a worker running a cell')
            assert camp.poll() is None, camp.communicate()
            os.kill(pids[victim['addr']], signal.SIGKILL)
            stdout, stderr = camp.communicate(timeout=240)
            assert camp.returncode == 0, stderr
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
    rows = _rows(out)
    ids = _journal_ids(out)
    assert len(rows) == 6 and len(ids) == len(set(ids)) == 6       # every cell, once
    assert len(_journal(out)) > 6                      # cells were split into parts
    _parts_cover_once(out)                              # and none of their trials twice
    killed = {cell_id_of_key(k) for k in victim['keys']}
    assert killed <= set(ids)                           # the killed worker's cells were re-run
    spec = load_spec(f)
    by_id = {r['cell_id']: r for r in rows}
    for c in spec.cells():        # and their numbers are those of the cell run on its own
        if c.id in killed:
            ref = run_cell(c.to_dict())['metrics']
            assert float(by_id[c.id]['compensated_p_acquire']) == ref['compensated_p_acquire']
            assert float(by_id[c.id]['compensated_time_in_fov']) == \
                ref['compensated_time_in_fov']


def test_table4_paper_and_sweep_cells_are_their_experiments():
    from lct_ff.sim.paper import PaperScenario, run_paper
    from lct_ff.sim.sweep import run_sweep
    from lct_ff.sim.table4 import config_from_mapping, run_table4
    t4 = parse_spec({'experiment': 'table4', 'seeds': [4], 'methods': ['linear',
                                                                      'quaternion_online'],
                     'fixed': {'duration_s': 40.0, 'eval_from_s': 5.0},
                     'grid': {'case': ['case1', 'case2']}}).cells()[1]
    got = run_cell(t4.to_dict())['metrics']
    ref = run_table4(config_from_mapping('case2', {'duration_s': 40.0, 'eval_from_s': 5.0,
                                                   'seed': 4}),
                     methods=('linear', 'quaternion_online')).methods
    assert got == {f'{m}_{k}_deg': ref[m][f'{k}_deg'] for m in ref for k in ('mean', 'std')}
    pa = parse_spec({'experiment': 'paper', 'seeds': [2], 'grid': {'amplitude_rad_s': [0.1]},
                     'fixed': {'duration_s': 20.0}}).cells()[0]
    got = run_cell(pa.to_dict())['metrics']
    ref = run_paper(PaperScenario.from_mapping({'amplitude_rad_s': 0.1, 'duration_s': 20.0,
                                                'seed': 2}), methods=('linear', 'quaternion'))
    assert got['quaternion_rmse_eps_deg_full'] == \
        ref['methods']['quaternion']['rmse_eps_deg']['full']
    assert got['linear_rmse_alpha_deg_dynamic'] == \
        ref['methods']['linear']['rmse_alpha_deg']['dynamic']
    sw = parse_spec({'experiment': 'sweep', 'seeds': [1], 'grid': {'amplitude_rad_s': [
        0.003, 0.012]}, 'fixed': {'duration_s': 30.0, 'eval_from_s': 5.0}}).cells()
    rows = run_sweep([0.003, 0.012], duration_s=30.0, eval_from_s=5.0, seed=1)['rows']
    for cell, row in zip(sw, rows):
        got = run_cell(cell.to_dict())['metrics']
        assert got['linear_rmse_alpha_deg'] == row['linear']
        assert got['quaternion_rmse_alpha_deg'] == row['quaternion']
        assert got['peak_accel_deg_s2'] == row['peak_accel_deg_s2']
