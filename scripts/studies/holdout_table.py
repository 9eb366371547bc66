"""The estimators on motion families their settings never saw: mean ± spread per family and
method, as ratios to ``quaternion_online_limited`` of the same run, and a PNG.

Every estimator setting that depends on the motion comes from the calibrated gyro record
(:func:`lct_ff.sim.table4.estimator_configs`); each family is drawn ``--draws`` times (motion
and noise from the seed), and a separate seed range (``--aside``, from 1000) is reported
apart.

    .venv/bin/python scripts/study.py holdout_table --duration 100 --draws 5 --case2-draws 10 \\
        --aside 2 --json holdout.json --plot docs/img/holdout.png

(``--families`` splits the runs over processes, ``--merge a.json b.json ...`` joins them.)
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..'))

#: family -> (Table 4 case, motion mapping)
FAMILIES = {
    'case1': ('case1', {'kind': 'sinusoids'}),
    'case2': ('case2', {'kind': 'bursts'}),
    'bursts_below_0.08-0.2Hz': ('case2', {'kind': 'bursts',
                                          'freq_hz': [[0.08, 0.2], [0.08, 0.2]]}),
    'bursts_above_1-2Hz': ('case2', {'kind': 'bursts', 'freq_hz': [[1.0, 2.0], [1.0, 2.0]]}),
    'random_walk': ('case2', {'kind': 'random_walk', 'rate_rms_deg_s': 0.05,
                              'corr_time_s': 5.0}),
    'eq19': ('case1', {'kind': 'eq19', 'amplitude_rad_s': 0.2,
                       'frequency_rad_s': [0.08, 0.12], 'damping_per_s': 0.01}),
    'hil': ('case2', {'kind': 'hil'}),
}
METHODS = ('linear', 'quaternion_online_limited', 'mekf_rate', 'mekf_harmonic', 'auto')
BASE = 'quaternion_online_limited'


def run(family: str, seed: int, duration_s: float) -> dict:
    from lct_ff.sim.table4 import Table4Config, run_table4
    case, spec = FAMILIES[family]
    r = run_table4(Table4Config(case=case, seed=seed, duration_s=duration_s,
                                motion_spec=spec), methods=METHODS)
    return {m: {k: v for k, v in r.methods[m].items()} for m in METHODS}


def summarise(runs: list) -> dict:
    out = {}
    for m in METHODS:
        ratio = np.array([r[m]['mean_deg'] / r[BASE]['mean_deg'] for r in runs])
        maxr = np.array([r[m]['max_deg'] / r[BASE]['max_deg'] for r in runs])
        d = {'ratio_mean': float(ratio.mean()), 'ratio_std': float(ratio.std()),
             'ratio_max': float(ratio.max()), 'max_ratio_max': float(maxr.max()),
             'mean_deg': float(np.mean([r[m]['mean_deg'] for r in runs]))}
        if 'nees_in_bounds_fraction' in runs[0][m]:
            d['nees_in_bounds_min'] = float(min(r[m]['nees_in_bounds_fraction'] for r in runs))
            d['nees_in_bounds_mean'] = float(np.mean([r[m]['nees_in_bounds_fraction']
                                                      for r in runs]))
        out[m] = d
    return out


def table(summary: dict, title: str) -> str:
    lines = [f'### {title}', '', '| family | ' + ' | '.join(METHODS) + ' |',
             '|---|' + '---|' * len(METHODS)]
    for fam, s in summary.items():
        cells = []
        for m in METHODS:
            c = f'{s[m]["ratio_mean"]:.3f} ± {s[m]["ratio_std"]:.3f}'
            if 'nees_in_bounds_min' in s[m]:
                c += f' ({100 * s[m]["nees_in_bounds_min"]:.0f} %)'
            cells.append(c)
        lines.append(f'| {fam} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def plot(summary: dict, path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fams = list(summary)
    x = np.arange(len(fams))
    w = 0.8 / len(METHODS)
    fig, ax = plt.subplots(figsize=(10, 4), constrained_layout=True)
    for i, m in enumerate(METHODS):
        ax.bar(x + (i - len(METHODS) / 2 + 0.5) * w, [summary[f][m]['ratio_mean'] for f in fams],
               w, yerr=[summary[f][m]['ratio_std'] for f in fams], capsize=2, label=m)
    ax.axhline(1.0, color='k', lw=0.8)
    ax.set_xticks(x, fams, rotation=15, fontsize=8)
    ax.set_ylabel('mean |Euler error| / online-limited')
    ax.set_yscale('log')
    ax.legend(fontsize=7, ncol=3)
    ax.set_title('Hold-out motion families (settings identified from the gyro record only)')
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    from tqdm import tqdm
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, default=100.0, help='run length (s)')
    p.add_argument('--draws', type=int, default=5, help='motion draws per family')
    p.add_argument('--case2-draws', type=int, default=10, help='draws of the case2 family')
    p.add_argument('--aside', type=int, default=2, help='draws kept aside (seeds 1000+)')
    p.add_argument('--families', nargs='*', default=list(FAMILIES))
    p.add_argument('--json')
    p.add_argument('--plot')
    p.add_argument('--merge', nargs='+', metavar='JSON',
                   help='no runs: merge the --json files of runs split by --families')
    a = p.parse_args(argv)
    if a.merge:
        res = {'test': {}, 'aside': {}}
        for path in a.merge:
            with open(path) as fh:
                d = json.load(fh)
            for part in res:
                res[part].update(d['runs'][part])
            a.duration = d['duration_s']
        return _report(a, res)
    jobs = []
    for fam in a.families:
        n = a.case2_draws if fam == 'case2' else a.draws
        jobs += [(fam, s, 'test') for s in range(n)]
        jobs += [(fam, 1000 + s, 'aside') for s in range(a.aside)]
    res = {'test': {}, 'aside': {}}
    for fam, seed, part in tqdm(jobs, desc='runs', unit='run'):
        res[part].setdefault(fam, []).append(run(fam, seed, a.duration))
    return _report(a, res)


def _report(a, res) -> int:
    summary = {part: {f: summarise(r) for f, r in res[part].items()} for part in res}
    print(table(summary['test'], f'draws 0.. ({a.duration:g} s runs), ratio to {BASE}, '
                                 '(min NEES in bounds)'))
    if summary['aside']:
        print()
        print(table(summary['aside'], 'draws kept aside (seeds 1000..)'))
    print(f'load average: {open("/proc/loadavg").read().strip()}')
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump({'summary': summary, 'runs': res, 'duration_s': a.duration}, fh, indent=1)
    if a.plot:
        plot(summary['test'], a.plot)
        print(f'wrote {a.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
