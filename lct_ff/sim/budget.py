"""Error budget: which error source costs how much attitude accuracy.

For one scenario and one estimator the experiment is run with every error source on (the
total), with none on (what the estimator itself leaves: discretisation, the extrapolation of
linear motion, ...), with each source *off in turn* and with each source *alone*. Sources:

- ``arw``: the white rate noise (angle random walk) of the gyro;
- ``bias``: the Eq 1 offset and its temperature drift (and any bias instability / rate random
  walk of the model);
- ``scale_misalignment``: the Eq 1 gain matrix (scale factors, non-orthogonality, mounting);
- ``dynamics``: the sensor's H(s) (the ~1.1 ms lag of the 1000 Hz / 177 Hz chain);
- ``quantisation``: 16-bit quantisation and saturation;
- ``adcs_noise``: the ADCS knowledge noise;
- ``adcs_latency``: the age of the ADCS quaternion at its stamp (and its jitter).

Independent sources add in mean square: with ``c_s² = RMSE(s alone)² − RMSE(none)²`` the
budget closes when ``RMSE(none)² + Σ c_s² = RMSE(all)²``. Two further columns say where it
does not: the *marginal* ``RMSE(all)² − RMSE(all but s)²`` equals ``c_s²`` for a source that
does not interact, so a source whose two differ by more than 10 % of ``RMSE(all)²`` is marked
as interacting (e.g. the bias and the ADCS latency both act through the online bias estimate).
The Table 4 scenarios score the RMS of the Eq 9 Euler errors (all axes pooled) at the 200 Hz
outputs; the paper scenario scores ``‖RMSE ε‖`` over its Full window.
"""
from __future__ import annotations

from dataclasses import replace
import math

import numpy as np

from lct_ff.errors import LctFfError

__all__ = ['SOURCES', 'run_budget', 'format_budget', 'plot_budget']

SOURCES = ('arw', 'bias', 'scale_misalignment', 'dynamics', 'quantisation', 'adcs_noise',
           'adcs_latency')
LABELS = {'arw': 'ARW (white rate noise)', 'bias': 'bias and its drift',
          'scale_misalignment': 'scale and misalignment', 'dynamics': 'sensor dynamics / lag',
          'quantisation': 'quantisation and saturation', 'adcs_noise': 'ADCS noise',
          'adcs_latency': 'ADCS latency'}
#: budget closes when the squares add up within this fraction of the total's square
CLOSE_TOL = 0.10


def _gyro_with(gyro, on: frozenset):
    kw = {}
    if 'arw' not in on:
        kw['noise_psd_dps2_per_hz'] = 0.0
    if 'bias' not in on:
        kw.update(offset_rad_s=(0.0, 0.0, 0.0), offset_temp_coeff_rad_s_per_k=(0.0, 0.0, 0.0),
                  bias_instability_dps=0.0, rate_random_walk_dps_per_sqrt_s=0.0)
    if 'scale_misalignment' not in on:
        kw['gain_matrix'] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    if 'dynamics' not in on:
        kw['dynamics'] = False
    if 'quantisation' not in on:
        kw.update(quantise=False, saturate=False)
    return replace(gyro, **kw)


def _present_case(cfg) -> frozenset:
    """Sources that exist in a Table 4 configuration."""
    g, b = cfg.bench.gyro, cfg.bench
    have = set()
    if g.noise_psd_dps2_per_hz > 0:
        have.add('arw')
    if (any(g.offset_rad_s) or any(g.offset_temp_coeff_rad_s_per_k) or g.bias_instability_dps
            or g.rate_random_walk_dps_per_sqrt_s):
        have.add('bias')
    if not np.array_equal(np.asarray(g.gain_matrix), np.eye(3)):
        have.add('scale_misalignment')
    if g.dynamics:
        have.add('dynamics')
    if g.quantise or g.saturate:
        have.add('quantisation')
    if b.adcs_noise_deg > 0:
        have.add('adcs_noise')
    if b.adcs_latency_s > 0 or b.adcs_jitter_s > 0:
        have.add('adcs_latency')
    return frozenset(have)


def _case_runner(case: str, seed: int, method: str, base=None):
    # lazy: lct_ff.sim.table4 loads scipy at import; only _case_runner() needs it
    from lct_ff.sim.table4 import METHODS, Table4Config, run_table4
    if method not in METHODS:
        raise LctFfError(f'method must be one of {METHODS} for {case}, got {method!r}')
    cfg0 = base if base is not None else Table4Config(case=case, seed=seed)

    def run(on: frozenset) -> float:
        bench = replace(cfg0.bench, gyro=_gyro_with(cfg0.bench.gyro, on),
                        adcs_noise_deg=cfg0.bench.adcs_noise_deg if 'adcs_noise' in on else 0.0,
                        adcs_latency_s=cfg0.bench.adcs_latency_s if 'adcs_latency' in on
                        else 0.0,
                        adcs_jitter_s=cfg0.bench.adcs_jitter_s if 'adcs_latency' in on
                        else 0.0)
        res = run_table4(replace(cfg0, bench=bench), methods=(method,))
        return float(np.sqrt(np.mean(np.square(res.errors_deg[method]))))
    return run, _present_case(cfg0), 'RMS of the Eq 9 Euler errors (deg), all axes pooled'


def _paper_runner(seed: int, method: str, base=None):
    # lazy: name clash: sim.table4 has its own METHODS (_case_runner)
    from lct_ff.sim.paper import METHODS, PaperScenario, run_paper
    if method not in METHODS:
        raise LctFfError(f'method must be one of {METHODS} for paper, got {method!r}')
    sc0 = base if base is not None else PaperScenario(seed=seed)
    g = sc0.gyro
    have = {s for s in ('arw', 'dynamics', 'quantisation')
            if (s == 'arw' and g.noise_psd_dps2_per_hz > 0) or (s == 'dynamics' and g.dynamics)
            or (s == 'quantisation' and (g.quantise or g.saturate))}
    if any(g.offset_rad_s) or g.bias_instability_dps or g.rate_random_walk_dps_per_sqrt_s:
        have.add('bias')
    if not np.array_equal(np.asarray(g.gain_matrix), np.eye(3)):
        have.add('scale_misalignment')
    window = 'full' if 'full' in sc0.windows_s else next(iter(sc0.windows_s))

    def run(on: frozenset) -> float:
        res = run_paper(replace(sc0, gyro=_gyro_with(g, on)), methods=(method,))
        return float(res['methods'][method]['rmse_eps_deg'][window])
    return run, frozenset(have), f'||RMSE eps|| over the {window!r} window (deg)'


def run_budget(scenario: str = 'case2', *, method: str | None = None, seed: int = 0,
               base=None, progress: bool = False) -> dict:
    """Run the budget (see the module docstring).

    Parameters
    ----------
    scenario : {'case1', 'case2', 'paper'}
    method : str, optional
        Estimator; default ``quaternion_online_limited`` (Table 4) or ``quaternion`` (paper).
    seed : int
    base : Table4Config or PaperScenario, optional
        Scenario to start from (e.g. from a scenario file).
    """
    if scenario in ('case1', 'case2'):
        method = method or 'quaternion_online_limited'
        run, present, metric = _case_runner(scenario, seed, method, base)
    elif scenario == 'paper':
        method = method or 'quaternion'
        run, present, metric = _paper_runner(seed, method, base)
    else:
        raise LctFfError(f"scenario must be 'case1', 'case2' or 'paper', got {scenario!r}")
    active = [s for s in SOURCES if s in present]
    jobs = [('all', present), ('none', frozenset())]
    jobs += [(f'off:{s}', present - {s}) for s in active]
    jobs += [(f'alone:{s}', frozenset({s})) for s in active]
    bar = None
    if progress:
        # lazy: tqdm is slow to import; only run_budget() needs it
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc=f'budget {scenario}', unit='run', leave=False)
    rmse = {}
    for name, on in jobs:
        rmse[name] = run(on)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    total2, none2 = rmse['all'] ** 2, rmse['none'] ** 2
    rows = []
    for s in SOURCES:
        if s not in present:
            rows.append({'source': s, 'present': False})
            continue
        c2 = rmse[f'alone:{s}'] ** 2 - none2
        m2 = total2 - rmse[f'off:{s}'] ** 2
        rows.append({'source': s, 'present': True, 'alone_deg': rmse[f'alone:{s}'],
                     'off_deg': rmse[f'off:{s}'], 'contribution2_deg2': c2,
                     'marginal2_deg2': m2,
                     'contribution_deg': math.copysign(math.sqrt(abs(c2)), c2),
                     'share_of_total2': c2 / total2,
                     'interacts': abs(c2 - m2) > CLOSE_TOL * total2})
    sum2 = none2 + sum(r['contribution2_deg2'] for r in rows if r['present'])
    return {'scenario': scenario, 'method': method, 'seed': seed, 'metric': metric,
            'total_deg': rmse['all'], 'none_deg': rmse['none'], 'rows': rows,
            'sum_of_squares_deg2': sum2, 'total2_deg2': total2,
            'closure': sum2 / total2, 'closes': abs(sum2 / total2 - 1.0) <= CLOSE_TOL,
            'runs_deg': rmse}


def format_budget(res: dict) -> str:
    lines = [f'Error budget: {res["scenario"]}, method {res["method"]}, seed {res["seed"]}; '
             f'{res["metric"]}',
             f'  {"source":30s} {"alone":>9} {"all but":>9} {"contrib.":>9} {"share":>7} '
             f'{"marginal":>9}  note']
    for r in res['rows']:
        if not r['present']:
            lines.append(f'  {LABELS[r["source"]]:30s} {"-":>9} {"-":>9} {"-":>9} {"-":>7} '
                         f'{"-":>9}  not in this scenario')
            continue
        m = r['marginal2_deg2']
        note = 'interacts: alone and marginal differ by > 10 % of total^2' if r['interacts'] \
            else ''
        lines.append(f'  {LABELS[r["source"]]:30s} {r["alone_deg"]:9.5f} {r["off_deg"]:9.5f} '
                     f'{r["contribution_deg"]:9.5f} {100 * r["share_of_total2"]:6.1f}% '
                     f'{math.copysign(math.sqrt(abs(m)), m):9.5f}  {note}')
    lines.append(f'  {"no error source (estimator)":30s} {res["none_deg"]:9.5f}')
    lines.append(f'  {"all sources (total)":30s} {res["total_deg"]:9.5f}')
    verdict = ('the squares add up within 10 %' if res['closes'] else
               'the squares do NOT add up within 10 %: the sources marked above interact')
    lines.append(f'  none^2 + sum of contributions^2 = {res["sum_of_squares_deg2"]:.4g} deg^2 '
                 f'vs total^2 = {res["total2_deg2"]:.4g} deg^2 (ratio {res["closure"]:.3f}): '
                 f'{verdict}')
    lines.append('  contrib. = sqrt(alone^2 - none^2); marginal = sqrt(total^2 - all-but^2); '
                 'negative values: the source reduces the error')
    return '\n'.join(lines)


def plot_budget(res: dict, path) -> None:
    """Horizontal bars: each source's contribution (alone) and marginal cost, deg."""
    # lazy: matplotlib is slow to import; only plot_budget() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_budget() needs it
    import matplotlib.pyplot as plt
    rows = [r for r in res['rows'] if r['present']]
    y = np.arange(len(rows))
    c = [r['contribution_deg'] for r in rows]
    m = [math.copysign(math.sqrt(abs(r['marginal2_deg2'])), r['marginal2_deg2']) for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, 0.5 * len(rows) + 1.8), constrained_layout=True)
    ax.barh(y - 0.2, c, 0.4, label='alone: √(RMSE² − RMSE²(none))')
    ax.barh(y + 0.2, m, 0.4, label='marginal: √(RMSE²(all) − RMSE²(all but it))', alpha=0.7)
    ax.set_yticks(y, [LABELS[r['source']] + (' *' if r['interacts'] else '') for r in rows])
    ax.invert_yaxis()
    ax.axvline(res['total_deg'], color='k', ls='--', lw=1,
               label=f'total {res["total_deg"]:.4f} deg')
    ax.set_xlabel('deg (' + res['metric'].split(' (')[0] + ')')
    ax.set_title(f'Error budget: {res["scenario"]}, {res["method"]} (closure '
                 f'{res["closure"]:.2f}; * interacts)', fontsize=10)
    ax.legend(fontsize=7, loc='best')
    fig.savefig(path, dpi=110)
    plt.close(fig)
