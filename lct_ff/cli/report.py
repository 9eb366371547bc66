"""``lct-ff report``: run the measurements and write ``docs/results.md`` (tables and figures).

``lct-ff report [--quick] [--output docs/results.md] [--img-dir docs/img/results]
[--only KEY ...]`` runs every registered section (:data:`SECTIONS`) and writes one Markdown
file whose header names the machine, the load average, the date and the ``git describe`` of
the run. ``--quick`` runs each section at a small size (for CI: the same code paths and the
same keys, fewer seconds and trials). ``lct-ff report --check README.md`` checks, without
running anything, that every figure the README cites exists in the results file.

A section is one small function registered with :func:`section`; it gets a :class:`Run`
(quick or full, where to put figures) and returns a :class:`Part`: its Markdown, the figure
files it wrote, and its *keys* (``section.name`` -> the value as printed). Every section ends
with a table of its keys; a README cites a figure as ``<!--result:KEY-->VALUE`` (see
docs/testing.md), and :func:`check_citations` finds the cited keys missing from a results
file.
"""
from __future__ import annotations

from collections.abc import Callable
import dataclasses
from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time

from lct_ff.cli.simulate import plot_pointing_errors
from lct_ff.env import progress_bar
from lct_ff.errors import LctFfError

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Run:
    """What a section is asked for: ``quick`` (CI size) or full, and where figures go."""

    quick: bool
    img_dir: Path
    progress: bool = True
    out_dir: Path = Path('.')       # where the results file goes (figure links are relative)


@dataclass
class Part:
    """What a section returns: its Markdown, the figures it wrote, and its keys."""

    markdown: str
    keys: dict[str, str] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)


@dataclass(frozen=True)
class Section:
    key: str
    title: str
    fn: Callable[[Run], Part]


#: key -> section, in the order they appear in the results file
SECTIONS: dict[str, Section] = {}


def section(key: str, title: str):
    """Register ``fn(run) -> Part`` as the section ``key`` (its keys start with ``key.``)."""
    if not re.fullmatch(r'[a-z][a-z0-9_]*', key):
        raise ValueError(f'section key must be [a-z][a-z0-9_]*, got {key!r}')

    def deco(fn: Callable[[Run], Part]):
        SECTIONS[key] = Section(key, title, fn)
        return fn
    return deco


def _f(x, fmt: str = '.4f') -> str:
    if x is None or (isinstance(x, float) and x != x):
        return 'n/a'
    return format(x, fmt)


def _table(head: list[str], rows: list[list[str]]) -> str:
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    out += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(out)


# ============================================================================================
# sections
# ============================================================================================
@section('table2', 'Table 2: the Section IV.A simulation (`lct-ff simulate --scenario paper`)')
def _table2(run: Run) -> Part:

    # lazy: lct_ff.sim.paper loads numpy at import; only _table2() needs it
    from lct_ff.sim.paper import METHODS, PAPER_TABLE2, PaperScenario, run_paper
    sc = PaperScenario()
    if run.quick:       # 30 s of the same motion (every method: the same keys as a full run)
        sc = dataclasses.replace(sc, duration_s=30.0, windows_s={
            'full': (0.0, 30.0), 'dynamic': (0.0, 15.0), 'tracking': (15.0, 30.0)})
    res = run_paper(sc, progress=run.progress, series=True, methods=METHODS)
    fig = run.img_dir / 'table2_pointing_errors.png'
    plot_pointing_errors(res.pop('series'), sc.windows_s, fig)
    keys, rows = {}, []
    for m, r in res['methods'].items():
        for w in r['rmse_eps_deg']:
            e, a = r['rmse_eps_deg'][w], r['rmse_alpha_deg'][w]
            pe = PAPER_TABLE2.get(m, {}).get('rmse_eps_deg', {}).get(w)
            pa = PAPER_TABLE2.get(m, {}).get('rmse_alpha_deg', {}).get(w)
            keys[f'table2.{m}.{w}.eps_deg'] = _f(e)
            keys[f'table2.{m}.{w}.alpha_deg'] = _f(a)
            rows.append([m, f'{w} [{sc.windows_s[w][0]:g}, {sc.windows_s[w][1]:g}) s', _f(e),
                         _f(pe), _f(e / pe if pe else None, '.3f'), _f(a), _f(pa),
                         _f(a / pa if pa else None, '.3f')])
    md = _table(['method', 'window', '‖RMSE ε‖ deg', 'paper', 'ratio', 'RMSE α deg', 'paper',
                 'ratio'], rows)
    md += f'\n\nseed {sc.seed}, {sc.duration_s:g} s, truth step {sc.dt_truth_s:g} s.'
    return Part(md, keys, [fig])


@section('table4', 'Table 4: Case 1 and Case 2 on the simulated bench '
                   '(`lct-ff simulate --scenario case1|case2`)')
def _table4(run: Run) -> Part:
    # lazy: lct_ff.sim.table4 loads numpy, scipy at import; only _table4() needs it
    from lct_ff.sim.table4 import METHODS, PAPER_TABLE4, Table4Config, plot_table4, run_table4
    keys, md, figs = {}, [], []
    for case in ('case1', 'case2'):
        # quick: 20 s evaluated after the 20 s the online window takes to fill
        cfg = Table4Config(case=case, seed=0, duration_s=40.0 if run.quick else 600.0)
        res = run_table4(cfg, methods=METHODS)
        rows = []
        for m, st in res.methods.items():
            p = PAPER_TABLE4[case].get(m)
            keys[f'table4.{case}.{m}.mean_deg'] = _f(st['mean_deg'], '.5f')
            keys[f'table4.{case}.{m}.std_deg'] = _f(st['std_deg'], '.5f')
            rows.append([m, _f(st['mean_deg'], '.5f'), _f(st['std_deg'], '.5f'),
                         f'{p[0]:.4f} / {p[1]:.4f}' if p else '-'])
        fig = run.img_dir / f'table4_{case}.png'
        plot_table4(res, fig)
        figs.append(fig)
        md.append(f'**{case}** (seed 0, {cfg.duration_s:g} s, evaluated from '
                  f'{cfg.eval_from_s:g} s)\n\n'
                  + _table(['method', 'μθ deg', 'σθ deg', 'paper HIL μ / σ'], rows))
    return Part('\n\n'.join(md), keys, figs)


@section('calibration', 'Calibration: the static fit (Eq 2) and Table 3 (mounting, Eq 24-26)')
def _calibration(run: Run) -> Part:
    # lazy: numpy is slow to import; only _calibration() needs it
    import numpy as np

    # lazy: lct_ff.core.calibration loads numpy at import; only _calibration() needs it
    from lct_ff.core.calibration import DEG, paper_eq23

    # lazy: lct_ff.core.mounting loads numpy, scipy at import; only _calibration() needs it
    from lct_ff.core.mounting import angle_errors_deg, reconstruct_mounting

    # lazy: lct_ff.sim.cases loads numpy, scipy at import; only _calibration() needs it
    from lct_ff.sim.cases import BenchConfig, mounting_record, static_calibration_run

    # lazy: lct_ff.sim.turntable loads numpy at import; only _calibration() needs it
    from lct_ff.sim.turntable import TurntableProfile
    truth = paper_eq23()
    hold_s = 3.0 if run.quick else 20.0
    prof = TurntableProfile(hold_s=hold_s)
    r = static_calibration_run(BenchConfig(), np.random.default_rng(100), prof)
    dC = float(np.abs(r.calibration.C - truth.C).max())
    db = float(np.abs(r.calibration.b_rad_s - truth.b_rad_s).max() / DEG)
    angles = np.array([30.0, 75.0, 130.0])
    length = 90.0 if run.quick else 180.0
    f, g = mounting_record(angles, duration_s=length, noise_scale=1.0,
                           rng=np.random.default_rng(0))
    est = reconstruct_mounting(f, g).angles_deg
    err = angle_errors_deg(est, angles) * 1e3
    keys = {'calibration.static.max_dC': _f(dC, '.2e'),
            'calibration.static.sigma_C': _f(float(r.sigma_C.max()), '.2e'),
            'calibration.static.max_db_deg_s': _f(db, '.2e'),
            'calibration.static.sigma_b_deg_s': _f(float(r.sigma_b_rad_s.max() / DEG), '.2e')}
    for name, e in zip(('alpha', 'beta', 'gamma'), err):
        keys[f'calibration.table3.{name}_error_mdeg'] = _f(float(e), '+.1f')
    md = (f'Static fit of the Eq 23 unit through the IAM-20380 model (paper noise, turntable '
          f'holds of {hold_s:g} s, {prof.duration_s:.0f} s record, seed 100):\n\n'
          + _table(['', 'largest error', 'largest reported 1-σ'],
                   [['C (a.u.)', keys['calibration.static.max_dC'],
                     keys['calibration.static.sigma_C']],
                    ['b (deg/s)', keys['calibration.static.max_db_deg_s'],
                     keys['calibration.static.sigma_b_deg_s']]])
          + f'\n\nTable 3: mounting angles (30, 75, 130) deg reconstructed from a {length:g} s '
            'swept record at the paper\'s noise (seed 0):\n\n'
          + _table(['angle', 'true deg', 'estimated deg', 'error mdeg'],
                   [[n, f'{t:g}', f'{e:.4f}', f'{d:+.1f}']
                    for n, t, e, d in zip(('α', 'β', 'γ'), angles, est, err)]))
    return Part(md, keys)


def _python(argv: list[str], timeout_s: float, what: str) -> subprocess.CompletedProcess:
    """``python *argv`` with this checkout first on the path; output captured, a failure
    raised with its tail under the name ``what``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    r = subprocess.run([sys.executable, *argv], env=env, text=True, capture_output=True,
                       timeout=timeout_s)
    if r.returncode != 0:
        raise LctFfError(f'{what} failed ({r.returncode}): {(r.stderr or r.stdout)[-1500:]}')
    return r


def _cli(args: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    return _python(['-m', 'lct_ff.cli', *args], timeout_s, f'lct-ff {" ".join(args)}')


@section('bench', 'The live bench (`lct-ff bench`): pointing with and without feed-forward, '
                  'latency, losses')
def _bench(run: Run) -> Part:
    duration = 4.0 if run.quick else 60.0
    with tempfile.TemporaryDirectory(prefix='lct_ff_report_') as tmp:
        out = Path(tmp) / 'bench.json'
        args = ['bench', '--duration', str(duration), '--json', str(out), '--run-dir',
                str(Path(tmp) / 'run'), '--no-record', '--quiet']
        _cli(args, timeout_s=600.0 + 4 * duration)
        s = json.loads(out.read_text())
    p = s['pointing']
    lat = s.get('latency_ms') or {}
    lost = sum(int(t.get('lost') or 0) for t in s['topics'].values())
    keys = {
        'bench.duration_s': _f(s['duration_s'], 'g'),
        'bench.in_fov_ff_on': _f(p.get('in_fov_fraction'), '.3f'),
        'bench.in_fov_ff_off': _f(p.get('in_fov_fraction_ff_off'), '.3f'),
        'bench.residual_rms_urad_ff_on': _f(p.get('residual_rms_urad'), '.1f'),
        'bench.residual_rms_urad_ff_off': _f(p.get('residual_rms_urad_ff_off'), '.1f'),
        'bench.rmse_alpha_deg': _f(s.get('rmse_alpha_deg'), '.5f'),
        'bench.rmse_alpha_offline_deg': _f(s.get('rmse_alpha_offline_deg'), '.5f'),
        'bench.latency_median_ms': _f(lat.get('median'), '.3f'),
        'bench.latency_p99_ms': _f(lat.get('p99'), '.3f'),
        'bench.messages_lost': str(lost),
        'bench.stale_commands_withheld': str(s.get('stale_commands_withheld') or 0),
    }
    curve = p.get('fov_curve') or {}
    for i, a in enumerate(curve.get('half_angle_mdeg') or []):
        for side in ('ff_on', 'ff_off'):
            vals = curve.get(f'in_fov_{side}')
            if vals is not None:
                keys[f'bench.fov{a:g}mdeg.in_fov_{side}'] = _f(vals[i], '.3f')
    budget = p.get('budget') or {}
    for kind in ('without', 'alone'):
        for k, v in (budget.get(f'{kind}_urad') or {}).items():
            keys[f'bench.budget.{kind}.{k}_urad'] = _f(v, '.1f')
    rows = [[t, _f(e.get('rate_hz'), '.2f'), str(e.get('count')), str(e.get('lost'))]
            for t, e in s['topics'].items()]
    stalled = int(keys['bench.stale_commands_withheld']) + int(p.get('invalid_readings') or 0)
    keys['bench.host_stalled'] = str(int(stalled > 0))
    warn = (f'**The host stalled this run** ({keys["bench.stale_commands_withheld"]} commands '
            f'withheld as stale, {p.get("invalid_readings") or 0} readings without a command, '
            f'load average {_load()}): its pointing and latency figures are the host\'s.\n\n'
            if stalled else '')
    md = warn + (f'{duration:g} s run of the default graph ({s.get("mode")}, {s.get("executor")} '
          'executor). In FOV is the fraction of optical-head readings with the spot on the '
          "QPD (the paper's HIL: 63.3 % with feed-forward); latency is gyro stamp -> FSM "
          'command sent. Commands withheld as stale mean the host stalled the graph: read '
          'the pointing figures of such a run as the host\'s, not the loop\'s.\n\n'
          + _table(['topic', 'rate Hz', 'received', 'lost'], rows))
    return Part(md, keys)


def _benchmark_script(section: str, benchmark: str) -> Path:
    """``scripts/benchmark.py`` of this checkout, which ``section`` runs as ``benchmark``."""
    script = ROOT / 'scripts' / 'benchmark.py'
    if not script.is_file():
        raise LctFfError(f'the {section} section times scripts/benchmark.py {benchmark}, which '
                         f'is not here ({script}): run lct-ff report from a checkout')
    return script


@section('realtime', 'Real time and speed: the bench beside CPU hogs '
                     '(`lct-ff bench --competing-load 2`), the offline paper run '
                     '(`scripts/benchmark.py offline`)')
def _realtime(run: Run) -> Part:
    duration = 4.0 if run.quick else 30.0
    repeat = 1 if run.quick else 5
    script = _benchmark_script('realtime', 'offline')
    with tempfile.TemporaryDirectory(prefix='lct_ff_report_') as tmp:
        out = Path(tmp) / 'load.json'
        _cli(['bench', '--competing-load', '2', '--duration', str(duration), '--json',
              str(out), '--run-dir', str(Path(tmp) / 'run'), '--no-record', '--quiet'],
             timeout_s=1200.0 + 8 * duration)
        figs = json.loads(out.read_text())['load_benchmark']
        off_json = Path(tmp) / 'offline.json'
        _python([str(script), 'offline', '--repeat', str(repeat), '--json', str(off_json)],
                600.0 * repeat, 'scripts/benchmark.py offline')
        off = json.loads(off_json.read_text())
    keys = {}
    for name in ('quiet', 'loaded'):
        f = figs[name]
        keys[f'realtime.load2.{name}.withheld_percent'] = _f(f['withheld_percent'], '.3f')
        keys[f'realtime.load2.{name}.latency_p50_ms'] = _f(f['latency_p50_ms'], '.2f')
        keys[f'realtime.load2.{name}.latency_p99_ms'] = _f(f['latency_p99_ms'], '.2f')
        keys[f'realtime.load2.{name}.in_fov_percent'] = _f(f['in_fov_percent'], '.2f')
        keys[f'realtime.load2.{name}.nodes_not_ok'] = str(len(f['nodes_not_ok'] or {}))
    q, lo = figs['quiet']['in_fov_percent'], figs['loaded']['in_fov_percent']
    keys['realtime.load2.in_fov_points_vs_quiet'] = _f(
        None if q is None or lo is None else lo - q, '+.2f')
    # the medians as the benchmark prints them (statistics.median)
    ratios = off['wall_ratio']
    keys['realtime.offline.wall_ratio_median'] = _f(statistics.median(ratios), '.3f')
    keys['realtime.offline.wall_ratio_min'] = _f(min(ratios), '.3f')
    keys['realtime.offline.wall_ratio_max'] = _f(max(ratios), '.3f')
    keys['realtime.offline.lct_ff_wall_s_median'] = _f(statistics.median(off['wall_s']['ours']),
                                                       '.2f')
    rows = [[label] + [_f(figs[n][k], fmt) for n in ('quiet', 'loaded')]
            for label, k, fmt in (('FSM commands computed', 'fsm_commands', 'd'),
                                  ('withheld as stale %', 'withheld_percent', '.3f'),
                                  ('latency p50 ms', 'latency_p50_ms', '.2f'),
                                  ('latency p99 ms', 'latency_p99_ms', '.2f'),
                                  ('in FOV %', 'in_fov_percent', '.2f'))]
    rows.append(['nodes not OK'] + [', '.join(figs[n]['nodes_not_ok'] or {}) or 'none'
                                    for n in ('quiet', 'loaded')])
    md = (f'The default bench for {duration:g} s, quiet and then beside 2 CPU-bound processes at '
          'normal priority (goals on 2 cores: under 0.1 % withheld, p99 at most 5 ms, in FOV '
          'within one point of the quiet run, every node OK):\n\n'
          + _table(['', 'quiet', 'beside 2 CPU hogs'], rows)
          + f'\n\nThe offline paper run (`lct-ff simulate --scenario paper --full-reading 800`, '
            f'whole process) against a straightforward numpy run of the same experiment, '
            f'{repeat} alternated pair(s) (goal: wall ratio at most 0.2); the two runs\' RMSEs '
            f'agree to {off["largest_rmse_difference"]:.1e}:\n\n'
          + _table(['', 'lct-ff', 'numpy baseline'],
                   [['wall s, median', keys['realtime.offline.lct_ff_wall_s_median'],
                     _f(statistics.median(off['wall_s']['base']), '.2f')],
                    ['wall ratio, median (min-max)',
                     f'{keys["realtime.offline.wall_ratio_median"]} '
                     f'({keys["realtime.offline.wall_ratio_min"]}-'
                     f'{keys["realtime.offline.wall_ratio_max"]})', '1']]))
    return Part(md, keys)


@section('campaign', 'Campaigns on Dask (`scripts/benchmark.py campaign`): 1 and 2 local '
                     'workers')
def _campaign(run: Run) -> Part:
    repeat = 1 if run.quick else 5
    trials = 4 if run.quick else 20
    script = _benchmark_script('campaign', 'campaign')
    with tempfile.TemporaryDirectory(prefix='lct_ff_report_') as tmp:
        out = Path(tmp) / 'campaign.json'
        _python([str(script), 'campaign', '--repeat', str(repeat), '--trials', str(trials),
                 '--json', str(out)], 300.0 * repeat, 'scripts/benchmark.py campaign')
        c = json.loads(out.read_text())
    keys = {}
    for what in ('wall', 'cells'):
        r = c[f'{what}_ratio']
        keys[f'campaign.{what}_ratio_median'] = _f(statistics.median(r), '.3f')
        keys[f'campaign.{what}_ratio_min'] = _f(min(r), '.3f')
        keys[f'campaign.{what}_ratio_max'] = _f(max(r), '.3f')
        for n in ('1', '2'):
            keys[f'campaign.{what}_s_{n}_workers'] = _f(statistics.median(c[f'{what}_s'][n]),
                                                        '.2f')
    ph = c['phases_median_s']
    rows = [[k, _f(ph['1'][k], '.2f'), _f(ph['2'][k], '.2f')] for k in ph['1']]
    md = (f'The same {trials}-trial x 2-cell acquisition campaign as a whole `lct-ff campaign` '
          f'process on 1 and on 2 local workers, {repeat} alternated pair(s) on '
          f'{c["cores"]} cores (load average {" ".join(c["load_average"]["start"])} at the '
          f'start, {" ".join(c["load_average"]["end"])} at the end); the two tables were '
          f'identical. Goal: 2 workers at most 0.6x the time of 1 worker.\n\n'
          + _table(['', '1 worker', '2 workers', 'ratio 2/1, median (min-max)'],
                   [[f'{label} s, median', keys[f'campaign.{what}_s_1_workers'],
                     keys[f'campaign.{what}_s_2_workers'],
                     f'{keys[f"campaign.{what}_ratio_median"]} '
                     f'({keys[f"campaign.{what}_ratio_min"]}-'
                     f'{keys[f"campaign.{what}_ratio_max"]})']
                    for label, what in (('whole process', 'wall'),
                                        ('cells (cluster up to last result)', 'cells'))])
          + '\n\nWhere the time goes (median s):\n\n'
          + _table(['phase', '1 worker', '2 workers'], rows))
    return Part(md, keys)


@section('acquisition', 'Acquisition trials (`lct-ff acquire`): with and without feed-forward')
def _acquisition(run: Run) -> Part:
    # lazy: lct_ff.sim.acquisition loads numpy at import; only _acquisition() needs it
    from lct_ff.sim.acquisition import TABLE_CASES, markdown_table, run_cases
    cases, _ = run_cases(TABLE_CASES, progress=run.progress, keep=TABLE_CASES[0],
                         n_trials=5 if run.quick else 100, seed=0)
    keys = {}
    for c in cases:
        cfg = c['config']
        tag = f'fou{round(cfg["fou_half_angle_deg"] * 1000):d}mdeg_{cfg["pattern"]}'
        for side, short in (('compensated', 'ff'), ('uncompensated', 'no_ff')):
            keys[f'acquisition.{tag}.{short}.p_acquire'] = _f(c[side]['p_acquire'], '.3f')
            keys[f'acquisition.{tag}.{short}.mean_time_s'] = _f(c[side].get('mean_time_s'),
                                                                 '.3f')
    return Part(f'{cfg["n_trials"]} trials per case, seed 0.\n\n' + markdown_table(cases), keys)


@section('pat', 'PAT (`lct-ff pat`): acquisition, tracking and re-acquisition, offline loop')
def _pat(run: Run) -> Part:
    # lazy: lct_ff.bench.pat loads numpy at import; only _pat() needs it
    from lct_ff.bench.pat import PatOptions, offline_pat
    n = 6 if run.quick else 60
    keys, rows, results = {}, [], {}
    for fou in (0.2, 0.1):
        out = offline_pat(PatOptions(n_trials=n, fou_half_angle_deg=fou,
                                     hil_runs=(1 if run.quick else 3) if fou == 0.2 else 0))
        results[fou] = out
        tag = f'fou{round(fou * 1000):d}mdeg'
        for side in ('ff', 'no_ff'):
            a = out['offline'][side]
            pre = f'pat.{tag}.{side}'
            keys[f'{pre}.acquired_fraction'] = _f(a['acquired_fraction'], '.3f')
            keys[f'{pre}.median_time_s'] = _f(a['acquisition_time_s']['median'], '.3f')
            keys[f'{pre}.residual_rms_urad'] = _f(a['tracking_residual_rms_urad'], '.1f')
            keys[f'{pre}.time_in_fov'] = _f(a['time_in_fov_fraction'], '.4f')
            keys[f'{pre}.reacquisition_max_s'] = _f(a['reacquisition_time_s']['max'], '.3f')
            keys[f'{pre}.link_losses_per_min'] = _f(a['link_losses_per_min'], '.2f')
            rows.append([f'±{fou:g}°', 'on' if side == 'ff' else 'off', keys[
                f'{pre}.acquired_fraction'], keys[f'{pre}.median_time_s'],
                keys[f'{pre}.residual_rms_urad'], keys[f'{pre}.time_in_fov'],
                keys[f'{pre}.reacquisition_max_s'], keys[f'{pre}.link_losses_per_min']])
        r = out['ratios_offline']
        keys[f'pat.{tag}.median_time_ratio_ff_over_no_ff'] = _f(
            r['median_time_ratio_ff_over_no_ff'], '.3f')
        keys[f'pat.{tag}.restricted_mean_ratio_ff_over_no_ff'] = _f(
            r['restricted_mean_ratio_ff_over_no_ff'], '.3f')
    h = results[0.2]['hil_tracking_offline']
    hil_rows = []
    for k, label in (('ff_loop', 'FF + loop'), ('loop_only', 'loop only'),
                     ('ff_only', 'FF only (no loop)'), ('neither', 'neither')):
        keys[f'pat.hil.{k}.residual_rms_urad'] = _f(h[k]['tracking_residual_rms_urad'], '.1f')
        keys[f'pat.hil.{k}.time_in_fov'] = _f(h[k]['time_in_fov_fraction'], '.4f')
        hil_rows.append([label, keys[f'pat.hil.{k}.residual_rms_urad'],
                         keys[f'pat.hil.{k}.time_in_fov']])
    keys['pat.hil.residual_ratio_ff_only_over_ff_loop'] = _f(
        h['residual_ratio_ff_only_over_ff_loop'], '.2f')
    keys['pat.hil.reacquisition_median_s'] = _f(h['reacquisition_time_s']['median'], '.3f')
    fig = run.img_dir / 'pat_acquisition.png'
    _pat_figure(results, fig)
    c = results[0.2]['config']
    md = (f'{n} trials per FOU (seed {c["seed"]}, {c["pattern"]}, period {c["period_s"]:g} s '
          f'at ±0.2°), each searched for one pattern period, then tracked for '
          f'{c["track_s"]:g} s with the beacon blocked 2 s; the offline loop on the as-built '
          'plant with a PI designed for a '
          f'{c["loop_delay_s"] * 1e3:g} ms loop (the live graph gives the same trial within '
          'two readings: test/test_bench_pat.py).\n\n'
          + _table(['FOU', 'FF', 'acquired', 'median time s', 'track residual µrad',
                    'in FOV', 're-acq max s', 'losses/min'], rows)
          + f'\n\nThe HIL manoeuvre tracked ({h["n_runs"]} x {h["duration_s"]:g} s, block '
          f'{h["block_s"]:g} s):\n\n'
          + _table(['configuration', 'residual RMS µrad', 'in FOV'], hil_rows)
          + f'\n\nFF only / FF + loop: {keys["pat.hil.residual_ratio_ff_only_over_ff_loop"]}x.')
    return Part(md, keys, [fig])


@section('two_terminals', 'Two terminals (`lct-ff pat --two-terminals`): T-PAT spiral and '
         'T-DAT grid acquiring each other, offline')
def _two_terminals(run: Run) -> Part:
    # lazy: lct_ff.sim.two_terminals loads numpy at import; only _two_terminals() needs it
    from lct_ff.sim.two_terminals import TwoTerminalConfig, two_terminal_trials
    n = 3 if run.quick else 40
    keys, rows = {}, []
    for fou in (0.1, 0.2):
        cfg = TwoTerminalConfig(fou_deg=fou)
        out = two_terminal_trials(cfg, n, 0)
        tag = f'fou{round(fou * 1000):d}mdeg'
        for side in ('ff', 'no_ff'):
            c = out[side]
            pre = f'two_terminals.{tag}.{side}'
            keys[f'{pre}.both_track_fraction'] = _f(c['both_track_fraction'], '.3f')
            keys[f'{pre}.median_time_s'] = _f(c['time_both_track_s']['median'], '.2f')
            keys[f'{pre}.restricted_mean_time_s'] = _f(c['restricted_mean_time_s'], '.2f')
            rows.append([f'±{fou:g}°', 'on' if side == 'ff' else 'off',
                         f'{keys[pre + ".both_track_fraction"]} ± '
                         f'{_f(c["both_track_fraction_se"], ".3f")}',
                         keys[f'{pre}.median_time_s'], keys[f'{pre}.restricted_mean_time_s']])
        r = out['ratios']
        keys[f'two_terminals.{tag}.restricted_mean_ratio_ff_over_no_ff'] = _f(
            r['restricted_mean_ratio_ff_over_no_ff'], '.3f')
        pp = r['paired']
        keys[f'two_terminals.{tag}.mcnemar_p'] = _f(pp['mcnemar_exact_p'], '.3f')
        keys[f'two_terminals.{tag}.periods_s'] = '/'.join(
            f'{v:g}' for v in out['config']['periods_s'].values())
        rows[-1].append('')
        rows[-2].append(f'{pp["ff_only"]} / {pp["no_ff_only"]}, p '
                        f'{_f(pp["mcnemar_exact_p"], ".3f")}')
        cfg_d = out['config']
    md = (f'{n} trials per FOU (seed 0), the same draws with and without feed-forward; beam '
          f'{cfg_d["divergence_deg"]:g}° (1/e² half-angle); spiral / grid periods '
          f'{keys["two_terminals.fou100mdeg.periods_s"]} s at ±0.1° (Fig 1), '
          f'{keys["two_terminals.fou200mdeg.periods_s"]} s at ±0.2°; a trial runs one grid '
          'period, one spiral period and the track confirmation. "Both track" is the first '
          'time both terminals are in `track` at once; the median is over the trials that '
          'got there, the restricted mean is E[min(T, run)] over all. The paired column '
          'counts the trials only FF / only no-FF got to both-track, with the exact McNemar '
          'p-value.\n\n'
          + _table(['FOU', 'FF', 'both track', 'median s', 'restricted mean s',
                    'paired FF only / no-FF only'], rows))
    return Part(md, keys)


def _pat_figure(results: dict, path: Path) -> None:
    """Acquired fraction and the restricted mean time with and without feed-forward, per FOU.

    The restricted mean E[min(T, period)] counts a trial not acquired as a whole period, so
    it compares the columns fairly; the median over the acquired trials alone would not (the
    feed-forward acquires trials that would otherwise be failures, and late ones)."""
    # lazy: matplotlib is slow to import; only the figure needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only the figure needs it
    import matplotlib.pyplot as plt
    fous = sorted(results)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for j, (side, label) in enumerate((('ff', 'with feed-forward'),
                                       ('no_ff', 'without'))):
        x = [i + (j - 0.5) * 0.36 for i in range(len(fous))]
        a = [results[f]['offline'][side] for f in fous]
        axes[0].bar(x, [v['acquired_fraction'] for v in a], 0.34, label=label)
        axes[1].bar(x, [v['restricted_mean_time_s'] / results[f]['config']['period_s']
                        for v, f in zip(a, fous)], 0.34, label=label)
    for ax, ylab in zip(axes, ('acquired within one period',
                               'E[min(T, period)] / period')):
        ax.set_xticks(range(len(fous)), [f'±{f:g}° FOU' for f in fous])
        ax.set_ylabel(ylab)
        ax.grid(axis='y', alpha=0.3)
    for ax in axes:
        ax.set_ylim(0, 1.15)
    axes[0].legend(loc='upper center', ncol=2, fontsize='small')
    fig.suptitle('PAT trials, offline loop on the as-built plant')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ============================================================================================
# the file
# ============================================================================================
def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{platform.system()} {platform.release()}, {cpu}, {os.cpu_count()} CPUs'


def _describe() -> str:
    try:
        return subprocess.run(['git', 'describe', '--always', '--dirty', '--tags'], cwd=ROOT,
                              capture_output=True, text=True, timeout=10).stdout.strip() or '?'
    except (OSError, subprocess.SubprocessError):
        return '?'


def _load() -> str:
    return ' '.join(f'{x:.2f}' for x in os.getloadavg())


def generate(run: Run, only=None) -> tuple[str, dict]:
    """The results file's text and ``{section: seconds}`` for the sections ``only`` (all)."""
    run.img_dir.mkdir(parents=True, exist_ok=True)
    keys = list(only or SECTIONS)
    unknown = [k for k in keys if k not in SECTIONS]
    if unknown:
        raise LctFfError(f'unknown section {unknown[0]!r}; expected one of {", ".join(SECTIONS)}')
    load0, t_start = _load(), time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    describe = _describe()          # of the tree the run starts from
    body, seconds = [], {}
    for k in progress_bar(keys, desc='lct-ff report', unit='section', disable=not run.progress):
        sec = SECTIONS[k]
        t0 = time.monotonic()
        load_k = _load()
        part = sec.fn(run)
        seconds[k] = time.monotonic() - t0
        bad = [n for n in part.keys if not n.startswith(f'{k}.')]
        if bad:
            raise LctFfError(f'section {k!r} returned keys outside it: {bad}')
        text = [f'## {sec.title}', '', part.markdown, '']
        for fig in part.figures:
            text += [f'![{fig.stem}]({os.path.relpath(fig, run.out_dir)})', '']
        text += ['Keys (cite as `<!--result:KEY-->VALUE`):', '',
                 _table(['key', 'value'], [[f'`{n}`', v] for n, v in part.keys.items()]),
                 f'\n_{seconds[k]:.0f} s; run {time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}'
                 f' from {describe}, load average {load_k} at its start_', '']
        body.append('\n'.join(text))
    head = ['# Results', '',
            'Generated by `lct-ff report' + (' --quick' if run.quick else '') + '`; do not '
            'edit by hand (run the command again). Timings depend on the machine and its '
            'load; correctness figures do not.', '',
            _table(['', ''], [['date', t_start], ['git describe', describe],
                              ['machine', _machine()],
                              ['load average (1, 5, 15 min) at start', load0],
                              ['load average at end', _load()],
                              ['mode', 'quick (CI size)' if run.quick else 'full'],
                              ['sections', ', '.join(f'{k} ({s:.0f} s)'
                                                     for k, s in seconds.items())]]), '']
    return '\n'.join(head + body), seconds


# ============================================================================================
# citations
# ============================================================================================
_KEY_ROW = re.compile(r'^\| `([a-z0-9_.+-]+)` \| (.*?) \|$', re.M)
#: ``<!--result:KEY-->VALUE``: VALUE is the number written right after the marker (signed,
#: decimal, exponent: ``0.0262``, ``-6.4``, ``+65.5``, ``6.88e-04``) or ``n/a``
_CITE = re.compile(r'<!--result:([a-z0-9_.+-]+)-->([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?|n/a)?')


def _split(text: str) -> tuple[str, dict[str, str]]:
    """A results file as (its header, {section title: that section's text})."""
    head, *parts = re.split(r'^(?=## )', text, flags=re.M)
    return head, {p.split('\n', 1)[0][3:]: p for p in parts}


def merge_sections(old_text: str, new_text: str) -> str:
    """``old_text`` with the sections ``new_text`` has replaced by its versions (new ones
    added in registry order), under ``new_text``'s header; the header's ``sections`` row
    says which sections this run made and which come from the earlier file."""
    _, old = _split(old_text)
    head, new = _split(new_text)
    order = [sec.title for sec in SECTIONS.values()]
    merged = {**old, **new}
    kept = [t for t in old if t not in new]
    if kept:
        head = head.rstrip('\n') + ('\n\nSections not re-run by this command, kept from the '
                                    'earlier file (the last line of each says when it ran): '
                                    + ', '.join(k for k, sec in SECTIONS.items()
                                                if sec.title in kept) + '.\n\n')
    titles = sorted(merged, key=lambda t: order.index(t) if t in order else len(order))
    return head + ''.join(merged[t] if merged[t].endswith('\n') else merged[t] + '\n'
                          for t in titles)


def result_keys(results_text: str) -> dict[str, str]:
    """Every key of a results file (its sections' key tables) -> its value."""
    return dict(_KEY_ROW.findall(results_text))


def citations(text: str) -> list[tuple[str, str]]:
    """Every ``<!--result:KEY-->VALUE`` of ``text`` as (KEY, VALUE)."""
    return _CITE.findall(text)


def check_citations(text: str, results_text: str, *, values: bool = False) -> list[str]:
    """Problems of the citations in ``text`` against a results file: a cited key it does not
    have, and with ``values`` a cited value that differs from the one it gives."""
    have = result_keys(results_text)
    out = []
    for key, value in citations(text):
        if key not in have:
            out.append(f'{key}: cited, not in the results file')
        elif values and value != have[key]:
            out.append(f'{key}: cited as {value!r}, the results file gives {have[key]!r}')
    return out


# ============================================================================================
# command
# ============================================================================================
def _run(args) -> int:
    out = Path(args.output)
    if args.check is not None:
        if not out.is_file():
            raise LctFfError(f'--check needs the results file {out}; run lct-ff report first')
        problems = check_citations(Path(args.check).read_text(), out.read_text(),
                                   values=args.values)
        for p in problems:
            print(p)
        print(f'{len(citations(Path(args.check).read_text()))} citations in {args.check}, '
              f'{len(problems)} problems')
        return 1 if problems else 0
    img = Path(args.img_dir) if args.img_dir else out.parent / 'img' / 'results'
    run = Run(quick=args.quick, img_dir=img, progress=not args.quiet, out_dir=out.parent)
    text, seconds = generate(run, args.only)
    if args.only and out.is_file():
        text = merge_sections(out.read_text(), text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f'wrote {out} ({len(result_keys(text))} keys; '
          + ', '.join(f'{k} {s:.0f} s' for k, s in seconds.items()) + ')')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser('report', help='run the measurements and write docs/results.md',
                              description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true',
                   help='CI size: every section, at a small size (shorter runs, fewer trials)')
    p.add_argument('--output', default=str(Path('docs') / 'results.md'), metavar='FILE.md',
                   help='results file (default: docs/results.md)')
    p.add_argument('--img-dir', default=None, metavar='DIR',
                   help='figures (default: img/results beside the results file)')
    p.add_argument('--only', nargs='+', metavar='SECTION',
                   help=f'only these sections, of: {", ".join(SECTIONS)}')
    p.add_argument('--check', metavar='README.md', default=None,
                   help='run nothing: check that every <!--result:KEY--> cited in this file '
                        'is a key of --output (exit 1 if not)')
    p.add_argument('--values', action='store_true',
                   help='with --check: the cited values must also equal the results file\'s')
    p.add_argument('--quiet', action='store_true', help='no progress bars')
    p.set_defaults(func=_run)
