"""Monte-Carlo campaigns: a grid of parameters x seeds over the offline experiments.

A campaign spec (YAML, :func:`load_spec`) names one experiment of :data:`EXPERIMENTS`, the
parameters it holds fixed, the parameters it sweeps (every combination of the ``grid`` values)
and the seeds; each combination x seed is a *cell*, computed by :func:`run_cell` from the
cell's definition alone (no state shared between cells), so a cell's result does not depend
on which process runs it, in what order, or how many run at once. This module holds the spec,
the cells, the experiments, the results table and the plots, and no scheduling: the
distributed execution is :mod:`lct_ff.sim.campaign_dask`.

Seeds
-----
``seeds: [0, 1, 2]`` passes each value as the experiment's own seed, so cell ``(x, seed 3)`` of
an acquisition campaign is ``lct-ff acquire --seed 3`` at ``x``; ``seeds: {count: N, entropy:
E}`` takes ``N`` seeds from ``numpy.random.SeedSequence(E).spawn(N)``. By default every grid
point of one seed gets that seed (common random numbers: the differences between grid points
are not buried in draw-to-draw noise); ``seeding: per_cell`` derives each cell's seed from
the seed and the cell's parameters instead (a SeedSequence of the seed and a hash of the
parameter key), independent draws everywhere.

Experiments
-----------
``acquisition`` (:func:`lct_ff.sim.acquisition.run_acquisition`, ``trials`` per cell),
``table4`` (:func:`lct_ff.sim.table4.run_table4`), ``paper`` (Table 2,
:func:`lct_ff.sim.paper.run_paper`), ``sweep`` (one amplitude of the linear / gyro crossover,
:func:`lct_ff.sim.sweep.sweep_point`) and ``budget`` (:func:`lct_ff.sim.budget.run_budget`).
Bad input raises :class:`lct_ff.errors.LctFfError` naming the key or value.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
import csv
from dataclasses import dataclass, field, replace
import hashlib
import io
import itertools
import json
import math
import os
from pathlib import Path
import time

import numpy as np

import lct_ff
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import (
    AcquisitionConfig,
    TrialOutcomes,
    acquisition_result,
    run_acquisition,
    simulate_trials,
)

__all__ = ['EXPERIMENTS', 'CampaignSpec', 'Cell', 'load_spec', 'parse_spec', 'run_cell',
           'ResultStore', 'write_table', 'plot_campaign', 'versions']

SPEC_KEYS = ('experiment', 'grid', 'fixed', 'seeds', 'seeding', 'trials', 'methods')
SEEDING = ('common', 'per_cell')


# --------------------------------------------------------------------------------------------
# experiments: (params, seed, options) -> flat dict of numbers
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Experiment:
    """One offline experiment a campaign can run.

    ``keys()``: the parameters a grid or ``fixed`` may set (a callable: the experiment's
    module is imported only when a spec names it); ``options``: the spec's top-level
    settings it takes (``trials``, ``methods``); ``check(params, seed, options)`` raises on a
    bad cell (cheap: builds the configuration only); ``run`` computes it; ``plot_metrics``
    the columns drawn per swept pair (a callable of the options); ``cost(params, options)``
    its relative compute cost (which cells start first, how finely to split them).

    An experiment whose cell is a set of independent trials may be split into trial ranges
    run as separate tasks (:mod:`lct_ff.sim.campaign_parts`): ``n_trials(params, options)``
    the trials of a cell (None: this cell is not split), ``run_part(params, seed, options,
    start, stop)`` the JSON-able outcomes of trials ``start .. stop - 1``, ``merge(params,
    seed, options, parts)`` the metrics from ``[(start, stop, outcomes), ...]`` covering every
    trial once: equal, bit for bit, to ``run``'s whatever the ranges.
    """

    name: str
    keys: Callable
    options: tuple
    check: Callable
    run: Callable
    plot_metrics: Callable
    required: tuple = ()
    cost: Callable = lambda params, options: 1.0
    n_trials: Callable | None = None
    run_part: Callable | None = None
    merge: Callable | None = None


def _acq_fields() -> tuple:
    return tuple(f for f in AcquisitionConfig.__dataclass_fields__
                 if f not in ('n_trials', 'seed', 'fsm'))


def _acq_config(params, seed, options):
    kw = dict(params)
    if 'drift_freq_hz' in kw and isinstance(kw['drift_freq_hz'], list):
        kw['drift_freq_hz'] = tuple(kw['drift_freq_hz'])
    return AcquisitionConfig(n_trials=options['trials'], seed=seed, **kw)


def _acq_metrics(res: dict) -> dict:
    out = {'period_s': res['config']['period_s']}
    for side in ('compensated', 'uncompensated'):
        m = res[side]
        out[f'{side}_p_acquire'] = m['p_acquire']
        out[f'{side}_p_acquire_ci95_lo'], out[f'{side}_p_acquire_ci95_hi'] = m['p_acquire_ci95']
        out[f'{side}_mean_time_s'] = m['mean_time_s']
        out[f'{side}_restricted_mean_time_s'] = m['restricted_mean_time_s']
        out[f'{side}_n_acquired_horizon'] = m['n_acquired_horizon']
        out[f'{side}_time_in_fov'] = m['time_in_fov']
    return out


def _acq_run(params, seed, options) -> dict:
    return _acq_metrics(run_acquisition(_acq_config(params, seed, options))[0])


#: CPU seconds of one trial at 200 Hz (constant, per second of the search horizon, per
#: second of the hold), fitted to getrusage of 10-trial runs; only their ratios matter (they
#: order the tasks and size the parts), so 'arw' takes 'ideal''s
ACQ_TRIAL_COST_S = {'gyro': (0.024, 0.0014, 0.00095), 'ideal': (0.0012, 0.0007, 0.00067)}


def _acq_cost(params, options) -> float:
    cfg = _acq_config(params, 0, options)
    c0, c_horizon, c_hold = ACQ_TRIAL_COST_S.get(cfg.knowledge, ACQ_TRIAL_COST_S['ideal'])
    horizon_s = cfg.n_periods * cfg.make_pattern().period_s
    return (cfg.n_trials * (c0 + c_horizon * horizon_s + c_hold * cfg.hold_s)
            * cfg.rate_hz / 200.0)


def _acq_n_trials(params, options):
    # the 'arw' stand-in draws the knowledge error of every trial at once: a part would draw
    # them all again (its cells are cheap anyway)
    return None if params.get('knowledge', 'gyro') == 'arw' else options['trials']


_SIDES = ((True, 'compensated'), (False, 'uncompensated'))


def _acq_run_part(params, seed, options, start: int, stop: int) -> dict:
    o = simulate_trials(_acq_config(params, seed, options), start, stop)
    return {'first_index': {name: o.first_index[c].tolist() for c, name in _SIDES},
            'in_fov': {name: o.in_fov[c].tolist() for c, name in _SIDES}}


def _acq_merge(params, seed, options, parts) -> dict:
    outcomes = [TrialOutcomes(a, b, {c: np.asarray(p['first_index'][name], np.int64)
                                     for c, name in _SIDES},
                              {c: np.asarray(p['in_fov'][name], np.float64)
                               for c, name in _SIDES})
                for a, b, p in parts]
    return _acq_metrics(acquisition_result(_acq_config(params, seed, options), outcomes)[0])


def _t4_values(params, seed):
    case = params.get('case')
    values = {k: v for k, v in params.items() if k != 'case'}
    return case, {**values, 'seed': seed}


def _t4_config(params, seed, options):
    # lazy: lct_ff.sim.table4 loads scipy at import; only _t4_config() needs it
    from lct_ff.sim.table4 import config_from_mapping
    case, values = _t4_values(params, seed)
    return config_from_mapping(case, values)


def _t4_run(params, seed, options) -> dict:
    # lazy: lct_ff.sim.table4 loads scipy at import; only _t4_run() needs it
    from lct_ff.sim.table4 import run_table4
    res = run_table4(_t4_config(params, seed, options), methods=options['methods'])
    out = {}
    for m, s in res.methods.items():
        out[f'{m}_mean_deg'] = s['mean_deg']
        out[f'{m}_std_deg'] = s['std_deg']
    return out


def _paper_config(params, seed, options):
    # lazy: lct_ff.sim.paper loads the estimators (~0.1 s); only paper cells need it
    from lct_ff.sim.paper import PaperScenario
    return PaperScenario.from_mapping({**params, 'seed': seed})


def _paper_run(params, seed, options) -> dict:
    # lazy: lct_ff.sim.paper loads the estimators (~0.1 s); only paper cells need it
    from lct_ff.sim.paper import run_paper
    res = run_paper(_paper_config(params, seed, options), methods=options['methods'])
    out = {}
    for m, r in res['methods'].items():
        for metric in ('rmse_eps_deg', 'rmse_alpha_deg'):
            for w, v in r[metric].items():
                out[f'{m}_{metric}_{w}'] = v
    return out


SWEEP_KEYS = ('amplitude_rad_s', 'frequency_rad_s', 'phase_rad', 'duration_s', 'eval_from_s',
              'gyro')


def _sweep_args(params, seed):
    # lazy: lct_ff.sim.paper loads the estimators (~0.1 s); only sweep cells need it
    from lct_ff.sim.paper import PaperScenario
    base_keys = {k: params[k] for k in ('frequency_rad_s', 'phase_rad', 'gyro') if k in params}
    base = PaperScenario.from_mapping(base_keys)
    if 'amplitude_rad_s' not in params:
        raise LctFfError('sweep needs amplitude_rad_s (in grid or fixed)')
    g = params['amplitude_rad_s']
    if isinstance(g, bool) or not isinstance(g, (int, float)) or not g > 0:
        raise LctFfError(f'amplitude_rad_s must be a positive number, got {g!r}')
    kw = {k: float(params[k]) for k in ('duration_s', 'eval_from_s') if k in params}
    return float(g), dict(kw, seed=seed, base=base)


def _sweep_check(params, seed, options):
    g, kw = _sweep_args(params, seed)
    d, e = kw.get('duration_s', 200.0), kw.get('eval_from_s', 10.0)
    if not 0 <= e < d:
        raise LctFfError(f'eval_from_s ({e}) must lie in [0, duration_s = {d})')
    replace(kw['base'], duration_s=d, windows_s={'eval': (e, d)})   # validates the duration


def _sweep_run(params, seed, options) -> dict:
    # lazy: lct_ff.sim.sweep loads the estimators (~0.1 s); only sweep cells need it
    from lct_ff.sim.sweep import sweep_point
    g, kw = _sweep_args(params, seed)
    return sweep_point(g, **kw)


BUDGET_KEYS = ('scenario', 'method', 'duration_s')


def _budget_base(params, seed):
    """The scenario the budget starts from: the default one, or ``duration_s`` long."""
    # lazy: lct_ff.sim.paper loads the estimators (~0.1 s); only budget cells need it
    from lct_ff.sim.paper import PaperScenario
    sc = params.get('scenario', 'case2')
    if 'duration_s' not in params:
        return None
    if sc == 'paper':
        return PaperScenario.from_mapping({'duration_s': params['duration_s'], 'seed': seed})
    # lazy: lct_ff.sim.table4 loads scipy at import; only _budget_base() needs it
    from lct_ff.sim.table4 import config_from_mapping
    return config_from_mapping(sc, {'duration_s': params['duration_s'], 'seed': seed})


def _budget_check(params, seed, options):
    sc = params.get('scenario', 'case2')
    if sc not in ('case1', 'case2', 'paper'):
        raise LctFfError(f"scenario must be 'case1', 'case2' or 'paper', got {sc!r}")
    m = params.get('method')
    if m is not None:
        if sc == 'paper':
            # lazy: name clash: sim.table4 has its own METHODS (the branch below)
            from lct_ff.sim.paper import METHODS
        else:
            # lazy: lct_ff.sim.table4 loads scipy at import; only _budget_check() needs it
            from lct_ff.sim.table4 import METHODS
        if m not in METHODS:
            raise LctFfError(f'method must be one of {METHODS} for {sc}, got {m!r}')
    _budget_base(params, seed)


def _budget_run(params, seed, options) -> dict:
    # lazy: lct_ff.sim.budget loads the estimators (~0.1 s); only budget cells need it
    from lct_ff.sim.budget import SOURCES, run_budget
    res = run_budget(params.get('scenario', 'case2'), method=params.get('method'), seed=seed,
                     base=_budget_base(params, seed))
    out = {'total_deg': res['total_deg'], 'none_deg': res['none_deg'],
           'closure': res['closure']}
    rows = {r['source']: r for r in res['rows']}
    for s in SOURCES:
        r = rows[s]
        out[f'{s}_contribution_deg'] = r.get('contribution_deg') if r['present'] else None
        out[f'{s}_share_of_total2'] = r.get('share_of_total2') if r['present'] else None
    return out


def _table4_keys() -> tuple:
    # lazy: lct_ff.sim.table4 loads scipy at import; only _table4_keys() needs it
    from lct_ff.sim.table4 import SCENARIO_KEYS
    return ('case',) + tuple(k for k in SCENARIO_KEYS if k != 'seed')


def _paper_keys() -> tuple:
    # lazy: name clash: sim.table4 has its own SCENARIO_KEYS (_table4_keys)
    from lct_ff.sim.paper import SCENARIO_KEYS
    return tuple(k for k in SCENARIO_KEYS if k != 'seed')


def _methods_plot(suffix):
    return lambda options: tuple(f'{m}_{suffix}' for m in options['methods'])


def _experiments() -> dict:
    return {
        'acquisition': Experiment(
            'acquisition', _acq_fields, ('trials',), _acq_config, _acq_run,
            lambda o: ('compensated_p_acquire', 'uncompensated_p_acquire'),
            cost=_acq_cost, n_trials=_acq_n_trials, run_part=_acq_run_part,
            merge=_acq_merge),
        'table4': Experiment(
            'table4', _table4_keys, ('methods',), _t4_config, _t4_run,
            _methods_plot('mean_deg'), required=('case',)),
        'paper': Experiment(
            'paper', _paper_keys, ('methods',), _paper_config, _paper_run,
            _methods_plot('rmse_eps_deg_full')),
        'sweep': Experiment(
            'sweep', lambda: SWEEP_KEYS, (), _sweep_check, _sweep_run,
            lambda o: ('linear_rmse_alpha_deg', 'quaternion_rmse_alpha_deg'),
            required=('amplitude_rad_s',)),
        'budget': Experiment(
            'budget', lambda: BUDGET_KEYS, (), _budget_check, _budget_run,
            lambda o: ('total_deg',)),
    }


#: experiment name -> :class:`Experiment`
EXPERIMENTS = _experiments()
#: the methods an experiment with a ``methods`` option runs when the spec names none
DEFAULT_METHODS = {'table4': ('linear', 'quaternion_static', 'quaternion_online',
                              'quaternion_online_limited'),
                   'paper': ('linear', 'quaternion')}


# --------------------------------------------------------------------------------------------
# the spec and its cells
# --------------------------------------------------------------------------------------------
def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(',', ':'))


def _plain(v):
    """YAML scalars and lists as JSON-able values (tuples to lists, numpy to Python)."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


@dataclass(frozen=True)
class Cell:
    """One grid point x seed: everything :func:`run_cell` needs, as plain values."""

    index: int
    experiment: str
    params: dict
    seed: int
    replicate_seed: int
    options: dict

    @property
    def key(self) -> str:
        """Canonical JSON of the definition (not the index): equal keys, equal results."""
        return _canonical({'experiment': self.experiment, 'params': self.params,
                           'seed': self.seed, 'options': self.options})

    @property
    def id(self) -> str:
        return hashlib.sha256(self.key.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        return {'index': self.index, 'experiment': self.experiment, 'params': self.params,
                'seed': self.seed, 'replicate_seed': self.replicate_seed,
                'options': self.options, 'id': self.id}


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign (:func:`parse_spec`)."""

    experiment: str
    grid: dict
    fixed: dict
    seeds: tuple
    seeding: str = 'common'
    options: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)

    @property
    def swept(self) -> list:
        """Grid parameters with more than one value, in the spec's order."""
        return [k for k, v in self.grid.items() if len(v) > 1]

    def cell_seed(self, params: dict, seed: int) -> int:
        if self.seeding == 'common':
            return seed
        words = np.frombuffer(hashlib.sha256(_canonical(params).encode()).digest()[:16],
                              dtype=np.uint32)
        return int(np.random.SeedSequence([seed, *words.tolist()]).generate_state(1)[0])

    def cells(self) -> list:
        """Every grid combination x seed, in a fixed order (grid order, seeds innermost)."""
        names = list(self.grid)
        out = []
        for combo in itertools.product(*(self.grid[k] for k in names)):
            params = {**self.fixed, **dict(zip(names, combo))}
            for s in self.seeds:
                out.append(Cell(len(out), self.experiment, params, self.cell_seed(params, s),
                                s, self.options))
        return out

    def to_dict(self) -> dict:
        return {'experiment': self.experiment, 'grid': self.grid, 'fixed': self.fixed,
                'seeds': list(self.seeds), 'seeding': self.seeding, **self.options}


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise LctFfError(f'{name} must be a positive integer, got {value!r}')
    return int(value)


def _seeds(value) -> tuple:
    if isinstance(value, Mapping):
        bad = sorted(set(value) - {'count', 'entropy'})
        if bad:
            raise LctFfError(f'unknown key(s) {bad} under seeds; expected count, entropy')
        n = _positive_int(value.get('count'), 'seeds.count')
        ent = value.get('entropy', 0)
        if isinstance(ent, bool) or not isinstance(ent, int) or ent < 0:
            raise LctFfError(f'seeds.entropy must be a non-negative integer, got {ent!r}')
        return tuple(int(c.generate_state(1)[0])
                     for c in np.random.SeedSequence(ent).spawn(n))
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise LctFfError(f'seeds must be a non-empty list of integers >= 0 or '
                         f'{{count: N, entropy: E}}, got {value!r}')
    for s in value:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise LctFfError(f'seeds: {s!r} is not an integer >= 0')
    if len(set(value)) != len(value):
        raise LctFfError(f'seeds: {value!r} repeats a seed (a cell would be counted twice)')
    return tuple(value)


def parse_spec(doc, source: str = 'spec') -> CampaignSpec:
    """Validate a spec mapping; every cell is checked too (its configuration is built), so a
    bad value is reported before anything runs or is written."""
    if not isinstance(doc, Mapping):
        raise LctFfError(f'{source}: a campaign spec must be a mapping of keys, got '
                         f'{type(doc).__name__}')
    unknown = sorted(set(doc) - set(SPEC_KEYS))
    if unknown:
        raise LctFfError(f'{source}: unknown key(s) {unknown}; expected some of '
                         f'{list(SPEC_KEYS)}')
    name = doc.get('experiment')
    if name not in EXPERIMENTS:
        raise LctFfError(f'{source}: unknown experiment {name!r}; known: {sorted(EXPERIMENTS)}')
    exp = EXPERIMENTS[name]
    keys = exp.keys()
    grid = doc.get('grid')
    if not isinstance(grid, Mapping) or not grid:
        raise LctFfError(f'{source}: grid is empty: it must map at least one parameter of '
                         f'{name} to a list of values (known: {list(keys)})')
    fixed = doc.get('fixed') or {}
    if not isinstance(fixed, Mapping):
        raise LctFfError(f'{source}: fixed must be a mapping of parameters, got {fixed!r}')
    for where, m in (('grid', grid), ('fixed', fixed)):
        bad = sorted(set(map(str, m)) - set(keys))
        if bad:
            raise LctFfError(f'{source}: unknown {name} parameter(s) {bad} in {where}; '
                             f'known: {list(keys)}')
    both = sorted(set(grid) & set(fixed))
    if both:
        raise LctFfError(f'{source}: parameter(s) {both} both in grid and fixed')
    g = {}
    for k, v in grid.items():
        if not isinstance(v, list):
            raise LctFfError(f'{source}: grid.{k} must be a list of values, got {v!r}')
        if not v:
            raise LctFfError(f'{source}: grid.{k} is empty: give it at least one value')
        vals = [_plain(x) for x in v]
        if len({_canonical(x) for x in vals}) != len(vals):
            raise LctFfError(f'{source}: grid.{k} repeats a value: {v!r}')
        g[str(k)] = vals
    missing = [k for k in exp.required if k not in g and k not in fixed]
    if missing:
        raise LctFfError(f'{source}: {name} needs {missing} in grid or fixed')
    options = {}
    for opt in ('trials', 'methods'):
        if opt in doc and opt not in exp.options:
            raise LctFfError(f'{source}: {opt} does not apply to {name} (it takes '
                             f'{list(exp.options) or "no options"})')
    if 'trials' in exp.options:
        options['trials'] = _positive_int(doc.get('trials', 200), 'trials')
    if 'methods' in exp.options:
        if name == 'paper':
            # lazy: name clash: METHODS names differ between sim.paper and sim.table4
            from lct_ff.sim.paper import METHODS
        else:
            # lazy: lct_ff.sim.table4 loads scipy at import; only parse_spec() needs it
            from lct_ff.sim.table4 import METHODS
        methods = doc.get('methods', list(DEFAULT_METHODS[name]))
        if not isinstance(methods, list) or not methods:
            raise LctFfError(f'{source}: methods must be a non-empty list of {list(METHODS)}, '
                             f'got {methods!r}')
        bad = [m for m in methods if m not in METHODS]
        if bad:
            raise LctFfError(f'{source}: unknown {name} method(s) {bad}; known: '
                             f'{list(METHODS)}')
        options['methods'] = list(dict.fromkeys(methods))
    seeding = doc.get('seeding', 'common')
    if seeding not in SEEDING:
        raise LctFfError(f'{source}: seeding must be one of {SEEDING}, got {seeding!r}')
    spec = CampaignSpec(experiment=name, grid=g, fixed=_plain(dict(fixed)),
                        seeds=_seeds(doc.get('seeds', [0])), seeding=seeding,
                        options=options, source=_plain(dict(doc)))
    checked = set()
    for cell in spec.cells():
        pk = _canonical(cell.params)
        if pk in checked:
            continue
        checked.add(pk)
        try:
            exp.check(cell.params, cell.seed, cell.options)
        except LctFfError as exc:
            raise LctFfError(f'{source}: cell {_describe(cell.params)}: {exc}') from None
        except (TypeError, ValueError) as exc:
            raise LctFfError(f'{source}: cell {_describe(cell.params)}: bad value: '
                             f'{exc}') from None
    return spec


def _describe(params: dict) -> str:
    return ', '.join(f'{k}={v!r}' for k, v in params.items()) or '(no parameters)'


def load_spec(path) -> CampaignSpec:
    """The :class:`CampaignSpec` of a YAML file (LctFfError on a missing or bad file)."""
    # lazy: yaml is slow to import; only load_spec() needs it
    import yaml
    p = Path(path)
    if not p.is_file():
        raise LctFfError(f'campaign spec {str(p)!r} does not exist')
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise LctFfError(f'campaign spec {str(p)!r} is not valid YAML: {exc}') from None
    return parse_spec(doc, source=str(p))


# --------------------------------------------------------------------------------------------
# running one cell (on a worker)
# --------------------------------------------------------------------------------------------
def run_cell(cell: dict) -> dict:
    """Compute one cell (``Cell.to_dict()``); returns its id, metrics and cost.

    Pure in the cell: the metrics depend on nothing but ``cell``. Runs on a Dask worker.
    """
    exp = EXPERIMENTS[cell['experiment']]
    w0, c0 = time.perf_counter(), time.process_time()
    metrics = exp.run(cell['params'], cell['seed'], cell['options'])
    return {'id': cell['id'], 'index': cell['index'],
            'metrics': {k: finite_or_none(v) for k, v in metrics.items()},
            'wall_s': time.perf_counter() - w0, 'cpu_s': time.process_time() - c0,
            'pid': os.getpid()}


def finite_or_none(v):
    if v is None:
        return None
    v = float(v) if isinstance(v, (float, np.floating)) else (
        int(v) if isinstance(v, (int, np.integer)) else v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def versions() -> dict:
    """Versions of what computes a cell (written beside the table)."""
    # lazy: platform takes ~3 ms to import; only versions() needs it
    import platform

    # lazy: scipy is slow to import; only versions() needs it
    import scipy

    out = {'lct_ff': lct_ff.__version__, 'python': platform.python_version(),
           'numpy': np.__version__, 'scipy': scipy.__version__}
    try:
        # lazy: optional dependency; its absence is handled below
        import dask

        # lazy: optional dependency; its absence is handled below
        import distributed
        out['dask'] = dask.__version__
        out['distributed'] = distributed.__version__
    except ImportError:            # pragma: no cover - pinned in requirements.txt
        pass
    return out


# --------------------------------------------------------------------------------------------
# results: the journal of finished cells, the table, the plots
# --------------------------------------------------------------------------------------------
class ResultStore:
    """A campaign's folder: ``cells.jsonl`` (one line per finished cell, and one per finished
    part of a cell split into trial ranges, appended and synced as each arrives, so an
    interrupted run keeps what it finished), and at the end ``results.csv``,
    ``results.json`` and the plots. Nothing is created before :meth:`open`."""

    JOURNAL = 'cells.jsonl'

    def __init__(self, out_dir):
        self.dir = Path(out_dir)
        self.path = self.dir / self.JOURNAL
        self._f = None

    def _records(self):
        if not self.path.is_file():
            return
        for line in self.path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(rec, dict):
                yield rec

    def finished(self) -> dict:
        """Cell id -> result of every complete cell line (a torn last line is ignored:
        its cell runs again)."""
        done = {}
        for rec in self._records():
            if 'id' in rec and 'metrics' in rec:
                done.setdefault(rec['id'], rec)
        return done

    def parts(self) -> dict:
        """Cell id -> the complete part lines of that cell (``part_of``, ``trials``
        ``[start, stop]``, ``outcomes``), in journal order; a torn line is ignored (its
        trials run again)."""
        out = {}
        for rec in self._records():
            tr = rec.get('trials')
            if ('part_of' in rec and 'outcomes' in rec and isinstance(tr, list)
                    and len(tr) == 2 and all(isinstance(x, int) for x in tr)):
                out.setdefault(rec['part_of'], []).append(rec)
        return out

    def open(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        if self.path.is_file():
            data = self.path.read_bytes()
            if data and not data.endswith(b'\n'):   # a torn line: end it, it is skipped
                with open(self.path, 'ab') as f:
                    f.write(b'\n')
        self._f = open(self.path, 'a', encoding='utf-8')

    def add(self, result: dict, key: str) -> None:
        self._f.write(json.dumps({**result, 'key': key}, allow_nan=False) + '\n')
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def _cell_text(v) -> str:
    if v is None:
        return ''
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return _canonical(v)
    return str(v)


def table_rows(spec: CampaignSpec, results: dict) -> tuple[list, list]:
    """Column names and rows (grid order) of the finished cells of ``spec``."""
    cells = spec.cells()
    pnames = list(spec.fixed) + list(spec.grid)
    metric_names = []
    for c in cells:
        r = results.get(c.id)
        if r is not None:
            for k in r['metrics']:
                if k not in metric_names:
                    metric_names.append(k)
    cols = ['cell', 'cell_id'] + pnames + ['seed', 'replicate_seed'] + metric_names
    rows = []
    for c in cells:
        r = results.get(c.id)
        if r is None:
            continue
        rows.append([c.index, c.id] + [c.params.get(k) for k in pnames]
                    + [c.seed, c.replicate_seed] + [r['metrics'].get(k) for k in metric_names])
    return cols, rows


def write_table(spec: CampaignSpec, results: dict, out_dir, extra: dict | None = None) -> Path:
    """``results.csv`` (one row per cell, grid order; floats as their shortest exact repr,
    so the text is identical whenever the numbers are) and ``results.json`` beside it: the
    spec as given and as expanded, the versions, the columns. Both written atomically."""
    out = Path(out_dir)
    cols, rows = table_rows(spec, results)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator='\n')
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell_text(v) for v in r])
    _atomic_write(out / 'results.csv', buf.getvalue())
    meta = {'table': 'results.csv', 'experiment': spec.experiment, 'spec': spec.source,
            'expanded': spec.to_dict(), 'n_cells': len(spec.cells()), 'n_rows': len(rows),
            'columns': cols, 'parameters': list(spec.fixed) + list(spec.grid),
            'swept': spec.swept, 'versions': versions(), **(extra or {})}
    _atomic_write(out / 'results.json', json.dumps(meta, indent=2) + '\n')
    return out / 'results.csv'


def _label(v) -> str:
    return _canonical(v) if isinstance(v, (list, dict)) else f'{v:g}' if isinstance(
        v, float) else str(v)


def plot_campaign(spec: CampaignSpec, results: dict, out_dir) -> list:
    """One PNG per swept pair ``(x, y)``: each plotted metric against ``x``, one line per
    value of ``y``, mean over the seeds (and any other swept parameter) with the standard
    error of that mean as error bars. A single swept parameter gets one plot against it."""
    # lazy: matplotlib is slow to import; only plot_campaign() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_campaign() needs it
    import matplotlib.pyplot as plt
    swept = spec.swept
    if not swept:
        return []
    metrics = EXPERIMENTS[spec.experiment].plot_metrics(spec.options)
    pairs = list(itertools.permutations(swept, 2)) if len(swept) > 1 else [(swept[0], None)]
    # one plot per unordered pair: the first of each pair on the x axis
    seen, chosen = set(), []
    for x, y in pairs:
        if frozenset((x, y)) not in seen:
            seen.add(frozenset((x, y)))
            chosen.append((x, y))
    cells = [c for c in spec.cells() if c.id in results]
    paths = []
    for x, y in chosen:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.6 * len(metrics), 3.8),
                                 squeeze=False, constrained_layout=True)
        xs = spec.grid[x]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs)
        ys = spec.grid[y] if y else [None]
        for ax, metric in zip(axes[0], metrics):
            for j, yv in enumerate(ys):
                mean, sem = [], []
                for xv in xs:
                    vals = [results[c.id]['metrics'].get(metric) for c in cells
                            if _canonical(c.params[x]) == _canonical(xv)
                            and (y is None or _canonical(c.params[y]) == _canonical(yv))]
                    vals = np.array([v for v in vals if v is not None], float)
                    mean.append(vals.mean() if vals.size else np.nan)
                    sem.append(vals.std(ddof=1) / math.sqrt(vals.size) if vals.size > 1
                               else 0.0)
                pos = xs if numeric else np.arange(len(xs))
                ax.errorbar(pos, mean, yerr=sem, marker='o', capsize=3, color=f'C{j}',
                            label=f'{y} = {_label(yv)}' if y else None)
            if not numeric:
                ax.set_xticks(np.arange(len(xs)), [_label(v) for v in xs])
            ax.set_xlabel(x)
            ax.set_ylabel(metric)
            if 'p_acquire' in metric:              # probabilities: one scale for all panels
                ax.set_ylim(0.0, 1.02)
            ax.grid(True, alpha=0.3)
            if y:
                ax.legend(fontsize=7)
        n_seeds = len(spec.seeds)
        fig.suptitle(f'campaign {spec.experiment}: mean over {n_seeds} seed(s)'
                     + (', ±1 standard error' if n_seeds > 1 else ''), fontsize=10)
        name = f'plot_{x}' + (f'_by_{y}' if y else '') + '.png'
        path = Path(out_dir) / name
        tmp = path.with_name(path.name + '.tmp.png')
        fig.savefig(tmp, dpi=90)
        plt.close(fig)
        os.replace(tmp, path)
        paths.append(path)
    return paths
