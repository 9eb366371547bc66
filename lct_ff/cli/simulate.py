"""``lct-ff simulate``: offline simulation experiments (Section IV.A Table 2, ...).

Scenarios register in :data:`SCENARIOS`: a name mapped to a callable that takes the parsed
arguments and returns a dict with

- ``"table"``: the text printed to stdout,
- ``"json"``: the JSON-serialisable result written by ``--json``,
- ``"plot"`` (optional): a callable ``plot(path)`` writing the PNG for ``--plot``.

Bad input (unknown scenario key, wrong shape, negative duration, ...) raises
:class:`lct_ff.errors.LctFfError`; the ``lct-ff`` dispatcher prints it and exits with code 2.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable
import dataclasses
import json
import math
from pathlib import Path
import sys

from lct_ff.errors import LctFfError


def _paper_yaml() -> Path:
    """The shipped paper scenario file: the checkout's, else the installed share/ copy."""
    src = Path(__file__).resolve().parents[2] / 'config' / 'scenarios' / 'paper.yaml'
    if src.is_file():
        return src
    return Path(sys.prefix) / 'share' / 'lct_ff' / 'config' / 'scenarios' / 'paper.yaml'


PAPER_YAML = _paper_yaml()


def load_scenario_file(path) -> dict:
    """The ``scenario:`` mapping of a YAML file (LctFfError on a missing/bad file)."""
    # lazy: yaml is slow to import; only load_scenario_file() needs it
    import yaml
    p = Path(path)
    if not p.is_file():
        raise LctFfError(f'scenario file {str(p)!r} does not exist')
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise LctFfError(f'scenario file {str(p)!r} is not valid YAML: {exc}') from None
    if not isinstance(doc, dict) or 'scenario' not in doc:
        raise LctFfError(f'scenario file {str(p)!r} must hold a top-level "scenario:" mapping')
    extra = sorted(set(doc) - {'scenario'})
    if extra:
        raise LctFfError(f'scenario file {str(p)!r}: unknown top-level key(s) {extra}; '
                         f'only "scenario" is read')
    if not isinstance(doc['scenario'], dict):
        raise LctFfError(f'scenario file {str(p)!r}: "scenario" must be a mapping')
    return doc['scenario']


def _paper(args: argparse.Namespace) -> dict:
    # lazy: lct_ff.sim.paper loads numpy at import; only _paper() needs it
    from lct_ff.sim.paper import PaperScenario, format_table2, run_paper

    values = load_scenario_file(args.scenario_file) if args.scenario_file else {}
    if args.seed is not None:
        values = {**values, 'seed': args.seed}
    try:
        sc = PaperScenario.from_mapping(values)
    except TypeError as exc:                              # e.g. a list where a number belongs
        raise LctFfError(f'bad scenario value: {exc}') from None
    reading = args.full_reading
    if reading == 'auto':
        reading = '800' if {'duration_s', 'windows_s'} & set(values) else 'both'
    if reading in ('1000', 'both'):
        windows = dict(sc.windows_s)
        if reading == '1000':
            windows['full'] = (0.0, 1000.0)
        else:
            windows['full_1000s'] = (0.0, 1000.0)
        sc = dataclasses.replace(sc, duration_s=max(sc.duration_s, 1000.0), windows_s=windows)
    res = run_paper(sc, progress=not args.no_progress, series=bool(args.plot),
                    methods=_methods(args, PAPER_DEFAULT_METHODS, 'paper'))
    series = res.pop('series', None)
    table = format_table2(res)
    table += ('\ntime, s (wall / CPU): '
              + ', '.join(f'{k} {v:.3f}/{res["cpu_s"][k]:.3f}'
                          for k, v in res['timing_s'].items()))
    out = {'table': table, 'json': res}
    if series is not None:
        out['plot'] = lambda path: plot_pointing_errors(series, sc.windows_s, path)
    return out


def _table4(case: str) -> Callable[[argparse.Namespace], dict]:
    """Table 4 Case 1 / Case 2 (:mod:`lct_ff.sim.table4`, imported when run)."""
    def run(args: argparse.Namespace) -> dict:
        # lazy: lct_ff.sim.table4 loads numpy, scipy at import; only _table4() needs it
        from lct_ff.sim.table4 import config_from_mapping, plot_table4, run_table4
        values = load_scenario_file(args.scenario_file) if args.scenario_file else {}
        if args.seed is not None:
            values = {**values, 'seed': args.seed}
        if getattr(args, 'motion_seed', None) is not None:
            values = {**values, 'motion_seed': args.motion_seed}
        elif args.seed is not None:
            # --seed redraws the motion too, unless --motion-seed says otherwise
            values = {**values, 'motion_seed': args.seed}
        # lazy: lct_ff.sim.table4 loads numpy, scipy at import; only _table4() needs it
        from lct_ff.sim.table4 import METHODS
        res = run_table4(config_from_mapping(case, values),
                         methods=_methods(args, METHODS, case))
        return {'table': res.format_table(), 'json': res.to_json_dict(),
                'plot': lambda path: plot_table4(res, path)}
    return run


#: the paper scenario's estimators unless ``--methods`` says otherwise: the two of Table 2.
#: The MEKF family runs per sample (``lct_ff.core.mekf``) and costs ~20x the rest of the run,
#: so it is opt-in (``--methods all`` or by name).
PAPER_DEFAULT_METHODS = ('linear', 'quaternion')


def _methods(args: argparse.Namespace, default: tuple, scenario: str) -> tuple:
    """``--methods`` of ``scenario`` (``all``: every method it has), else ``default``."""
    chosen = getattr(args, 'methods', None)
    if not chosen:
        return tuple(default)
    if scenario == 'paper':
        # lazy: lct_ff.sim.paper loads numpy at import; only _methods() needs it
        from lct_ff.sim.paper import METHODS as known
    else:
        # lazy: lct_ff.sim.table4 loads numpy, scipy at import; only _methods() needs it
        from lct_ff.sim.table4 import METHODS as known
    names = [m for item in chosen for m in item.split(',') if m]
    if names == ['all']:
        return tuple(known)
    bad = [m for m in names if m not in known]
    if bad or not names:
        raise LctFfError(f'--methods {" ".join(chosen)!r}: unknown method(s) {bad} for '
                         f'{scenario}; expected some of {list(known)} or all')
    return tuple(dict.fromkeys(names))


#: scenario name -> callable(args) -> {"table": str, "json": dict, "plot": callable(path)}
SCENARIOS: dict[str, Callable[[argparse.Namespace], dict]] = {
    'paper': _paper,
    'case1': _table4('case1'),
    'case2': _table4('case2'),
}


def plot_pointing_errors(series: dict, windows: dict, path) -> None:
    """Both methods' pointing error α and |ε| over time (log scale), dynamic/tracking marked.

    ``series`` is ``run_paper(..., series=True)["series"]``: per ADCS interval the RMS of the
    200 Hz estimates' errors against the truth at the end of each 5 ms hold.
    """
    # lazy: matplotlib is slow to import; only plot_pointing_errors() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_pointing_errors() needs it
    import matplotlib.pyplot as plt

    # lazy: numpy is slow to import; only plot_pointing_errors() needs it
    import numpy as np

    t = series['t_s']
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    colours = {'linear': 'tab:red', 'quaternion': 'tab:blue'}
    names = {'linear': 'linear extrapolation (Eq 4-5)', 'quaternion':
             'quaternion propagation (Eq 6-7)'}
    for ax, key, label in ((axes[0], 'alpha_deg', 'RMS pointing error α, deg'),
                           (axes[1], 'eps_norm_deg', 'RMS |ε|, deg')):
        for m in ('linear', 'quaternion'):
            ax.plot(t, np.maximum(series[m][key], 1e-9), lw=1.0, color=colours[m],
                    label=names[m])
        ax.set_yscale('log')
        ax.set_ylabel(label)
        ax.grid(True, which='both', alpha=0.3)
    split = windows.get('dynamic', (None, None))[1]
    for ax in axes:
        if split is not None:
            ax.axvline(split, color='k', ls='--', lw=1.0)
            ax.text(split / 2, 0.97, 'dynamic', transform=ax.get_xaxis_transform(),
                    ha='center', va='top')
            ax.text(split * 1.5, 0.97, 'tracking', transform=ax.get_xaxis_transform(),
                    ha='center', va='top')
    axes[0].legend(loc='lower left')
    axes[1].set_xlabel('time, s')
    fig.suptitle('Section IV.A: 200 Hz estimates (held) vs truth, RMS over each 1 s ADCS '
                 'interval')
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _budget(args: argparse.Namespace) -> dict:
    """``--budget``: the error budget of the scenario (:mod:`lct_ff.sim.budget`)."""
    # lazy: lct_ff.sim.budget loads numpy at import; only _budget() needs it
    from lct_ff.sim.budget import format_budget, plot_budget, run_budget
    values = load_scenario_file(args.scenario_file) if args.scenario_file else {}
    if args.seed is not None:
        values = {**values, 'seed': args.seed}
    if args.scenario == 'paper':
        # lazy: lct_ff.sim.paper loads numpy at import; only _budget() needs it
        from lct_ff.sim.paper import PaperScenario
        base = PaperScenario.from_mapping(values)
    elif args.scenario in ('case1', 'case2'):
        # lazy: lct_ff.sim.table4 loads numpy, scipy at import; only _budget() needs it
        from lct_ff.sim.table4 import config_from_mapping
        base = config_from_mapping(args.scenario, values)
    else:
        raise LctFfError(f'--budget runs on paper, case1 or case2, not {args.scenario!r}')
    res = run_budget(args.scenario, method=args.method, seed=base.seed, base=base,
                     progress=not args.no_progress and sys.stderr.isatty())
    return {'table': format_budget(res), 'json': res,
            'plot': lambda path: plot_budget(res, path)}


def _run(args: argparse.Namespace) -> int:
    fn = _budget if args.budget else SCENARIOS.get(args.scenario)
    if fn is None:
        raise LctFfError(f'unknown scenario {args.scenario!r}; known: {sorted(SCENARIOS)}')
    result = fn(args)
    print(result['table'])
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(result['json']), indent=2) + '\n')
        print(f'wrote {args.json}')
    if args.plot:
        plot = result.get('plot')
        if plot is None:
            raise LctFfError(f'scenario {args.scenario!r} has no plot')
        plot(args.plot)
        print(f'wrote {args.plot}')
    return 0


def _jsonable(obj):
    # lazy: numpy is slow to import; only _jsonable() needs it
    import numpy as np
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'simulate', help='offline simulation experiments (Table 2 of the paper, ...)',
        description='Run an offline experiment and print its table (e.g. Table 2 of the '
                    'paper with the paper values and ratios).')
    p.add_argument('--scenario', default='paper',
                   help=f'experiment to run; registered: {", ".join(sorted(SCENARIOS))} '
                        '(default: paper)')
    p.add_argument('--scenario-file', metavar='FILE.yaml',
                   help='YAML with a "scenario:" mapping overriding the scenario values '
                        '(see config/scenarios/paper.yaml, installed under share/lct_ff)')
    p.add_argument('--seed', type=int, help='noise seed (overrides the scenario file); for '
                   'case1/case2 also the motion draw unless --motion-seed is given')
    p.add_argument('--motion-seed', type=int, default=None,
                   help='case1/case2: the motion draw (default: --seed, else the scenario '
                        "file's motion.seed, else its seed); see docs/estimation.md, "
                        '"Motions as data"')
    p.add_argument('--full-reading', choices=('auto', '800', '1000', 'both'), default='auto',
                   help="reading of Table 2's 'Full' column: 800 = [0, 800) s of the 800 s "
                        'run; 1000 = [0, 1000) s of a 1000 s run; both = 800 plus '
                        "'full_1000s'; auto = both unless the scenario file sets duration_s "
                        'or windows_s (default: auto)')
    p.add_argument('--json', metavar='OUT.json', help='write the results as JSON')
    p.add_argument('--plot', metavar='OUT.png', help='write a figure of the pointing errors')
    p.add_argument('--no-progress', action='store_true', help='no tqdm progress bar')
    p.add_argument('--budget', action='store_true',
                   help='error budget instead: the RMSE with each error source off in turn '
                        'and alone (ARW, bias and drift, scale and misalignment, sensor '
                        'dynamics, quantisation, ADCS noise, ADCS latency); --plot draws the '
                        'bars')
    p.add_argument('--method', default=None,
                   help='estimator of the budget (default: quaternion_online_limited for '
                        'case1/case2, quaternion for paper; mekf and the others work too)')
    p.add_argument('--methods', nargs='+', metavar='NAME',
                   help='estimators to run (names or comma lists; all = every one). Default: '
                        'paper: linear quaternion (Table 2; the MEKFs mekf, mekf_rate, '
                        'mekf_harmonic take ~20x longer, so they run on request only); '
                        'case1/case2: all')
    p.set_defaults(func=_run)
