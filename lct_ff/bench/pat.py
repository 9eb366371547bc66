"""``lct-ff bench --pat``: pointing, acquisition and tracking through the live graph (Fig 2).

The acquisition trials of ``--acquire`` (:class:`lct_ff.sim.acquisition_trials.AcquisitionTrials`:
Monte-Carlo trial ``i``'s beacon offset in the FOU and body drift, back to back), each window
now one pattern period of search followed by ``track_s`` of tracking, with the beacon blocked
for ``block_s`` (the optical head's ``block_windows_s``: a fault the bench injects)
``block_after_s`` after the search period. The graph has the PAT node
(:mod:`lct_ff.nodes.pat`) on the QPD's read-out and ``fsm_commander`` with ``offset_source:
pat``: the PAT offset (search pattern around its centre, or the tracking controller's output)
summed with the feed-forward compensation. Half way through each gap the bench sets the
commander's target attitude and the PAT node's ``search_start_ns`` (the window start: the
search restarts from the FOU centre there).

Two runs: with the feed-forward (``compensate: true``) and without. Per run and trial, from the
topics as the monitor received them (``pat/offset``'s z = the state, ``optical/spot_offset``,
``optical/qpd``), :func:`lct_ff.sim.pat.score_trial` gives the acquisition time, the tracking
residual and time in FOV during ``track`` (the block and the time until re-acquisition left
out), the re-acquisition time after the block, and the link losses; the offline twin
(:func:`lct_ff.sim.pat.pat_trials`: the same trials, PAT settings and loop delay through the
offline loop on the as-built plant) gives the same figures, compared within their Monte-Carlo
standard errors. The Section IV.C HIL manoeuvre is tracked offline
(:func:`lct_ff.sim.pat.tracking_runs`): with/without the feed-forward and with/without the
loop. The summary key is ``pat``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
import sys
import time

import numpy as np

from lct_ff.bench.acquisition import AcquisitionHook
from lct_ff.bench.config import PAT
from lct_ff.bench.graph import BenchGraph
from lct_ff.bench.stats import summarise
from lct_ff.core.pat import PatSettings, design_pi, loop_margins
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition_trials import AcquisitionTrials
from lct_ff.sim.pat import PatSimConfig, aggregate, pat_trials, score_trial, tracking_runs

__all__ = ['PatOptions', 'format_pat', 'offline_pat', 'run_pat_bench']

OFFSET = '/pat/offset'
SPOT = '/optical/spot_offset'
QPD = '/optical/qpd'


@dataclass(frozen=True)
class PatOptions:
    """What ``lct-ff bench --pat`` was asked for."""

    n_trials: int = 10
    seed: int = 0
    fou_half_angle_deg: float = 0.2
    pattern: str = 'spiral'
    drift_model: str = 'sinusoid'
    track_s: float = 6.0
    block_after_s: float = 1.0
    block_s: float = 2.0
    #: the loop delay the PI is designed for: the optical head's read-out (5 ms) and the
    #: node hops and command period on a loaded host
    loop_delay_s: float = 0.025
    offline: bool = True
    ff_off_run: bool = True
    hil_runs: int = 3

    def __post_init__(self):
        n = self.n_trials
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10_000:
            raise LctFfError(f'--trials must be an integer within 1..10000, got {n!r}')
        fou = self.fou_half_angle_deg
        if not (isinstance(fou, (int, float)) and math.isfinite(fou) and 0 < fou <= 1.0):
            raise LctFfError(f'--fou-deg must be within (0, 1] deg, got {fou!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise LctFfError(f'--seed must be an integer >= 0, got {self.seed!r}')
        h = self.hil_runs
        if isinstance(h, bool) or not isinstance(h, int) or not 0 <= h <= 1000:
            raise LctFfError(f'--hil-runs must be an integer within 0..1000, got {h!r}')
        if not self.block_after_s + self.block_s + 1.0 <= self.track_s:
            raise LctFfError(f'track_s ({self.track_s:g}) must leave 1 s after the block '
                             f'({self.block_after_s:g} + {self.block_s:g} s)')


def _log(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def _block(trials, pat: PatOptions) -> tuple[float, float]:
    """The block, in seconds from a window start."""
    b0 = trials.period_s + pat.block_after_s
    return b0, b0 + pat.block_s


def pat_parameters(trials, pat: PatOptions, head: dict) -> dict:
    """The PAT node's parameters for these trials: the Monte-Carlo's pattern and QPD, and a
    PI designed (:func:`lct_ff.core.pat.design_pi`) for the optical head's mirror and the
    loop delay."""
    cfg = trials.config
    pitch = 2.0 * cfg.detection_radius_rad * (1.0 - cfg.overlap)
    bw = float(head.get('mirror_bandwidth_hz', 100.0))
    zeta = float(head.get('mirror_damping', 0.7))
    loop, _ = design_pi(trials.rate_hz, bw, zeta, pat.loop_delay_s)
    reacq = min(math.radians(cfg.fou_half_angle_deg), max(math.radians(0.05), 1.5 * pitch))
    return {'pattern': cfg.pattern, 'fou_half_angle_deg': cfg.fou_half_angle_deg,
            'pattern_pitch_deg': math.degrees(pitch), 'pattern_period_s': trials.period_s,
            'reacq_fou_deg': math.degrees(reacq), 'acquire_threshold': cfg.qpd_threshold,
            'kp': loop.kp, 'ki_per_s': loop.ki_per_s, 'rate_hz': trials.rate_hz,
            'mirror_bandwidth_hz': bw, 'mirror_damping': zeta,
            'loop_delay_s': pat.loop_delay_s, 'search_start_ns': 0}


class PatHook:
    """Bench hook: the trials' scenario for the sources, the PAT wiring and the block."""

    def __init__(self, trials, pat: PatOptions, compensate: bool):
        self.acq = AcquisitionHook(trials)
        self.trials, self.pat, self.compensate = trials, pat, compensate
        self.pat_params: dict | None = None

    def prepare(self, params: dict, duration_s: float, run_dir) -> None:
        self.acq.prepare(params, duration_s, run_dir)
        fsm = params.setdefault('fsm_commander', {})
        fsm.update({'pattern': 'none', 'offset_source': 'pat', 'compensate': self.compensate,
                    'pattern_start_ns': 0})
        head = params.setdefault('optical_head', {})
        b0, b1 = _block(self.trials, self.pat)
        windows = []
        for ws in self.trials.window_start_s:
            windows += [float(ws + b0), float(ws + b1)]
        # each reading handed on when due (5 ms behind): the tracking loop closes through it
        head.update({'eval_delay_s': 0.005, 'ticks_every': 1, 'block_windows_s': windows})
        self.pat_params = pat_parameters(self.trials, self.pat, head)
        params.setdefault('pat', {}).update(self.pat_params)

    def set_epoch(self, epoch_ns: int) -> None:
        pass

    def stop(self) -> dict:
        return {}


def _request(client, params: dict) -> dict:
    """Send a parameter request without waiting (a loaded host may take seconds to answer);
    the answer's host arrival time is recorded when it comes (``box['t_ns']``)."""
    # lazy: lct_ff.ros loads rclpy at import; only _request() needs it
    from lct_ff.ros import convert
    req = convert.set_parameters_request(params)
    box = {'params': sorted(params)}
    fut = client.call_async(req)
    fut.add_done_callback(lambda f: box.__setitem__('t_ns', time.time_ns()))
    box['future'] = fut
    return box


def _one_run(opts, trials, pat: PatOptions, compensate: bool) -> dict:
    """One live run of every trial; returns the bench summary and the scored trials."""
    # lazy: rclpy is slow to import; only _one_run() needs it
    from rcl_interfaces.srv import SetParameters

    # the PAT node takes the chain's real-time parameters like the others (SCHED_FIFO 50 by
    # default, --rt-priority sets it); it runs beside the optical head, off the chain's core
    # (PAT is not NodeSpec.chain): 11-17 % of a core at 200 Hz, the same under SCHED_FIFO as
    # under normal scheduling, and nothing once the QPD stream stops (docs/realtime.md)
    o = replace(opts, specs=[*opts.specs, PAT], hooks={
        **opts.hooks, 'pat': PatHook(trials, pat, compensate)}, offline=False)
    g = BenchGraph(o)
    g.duration_s = trials.duration_s + 0.5
    starts_ns, late = [], []
    with g:
        epoch = g.epoch_ns
        starts_ns = [epoch + int(round(s * 1e9)) for s in trials.window_start_s]
        node = g.monitor.node
        c_fsm = node.create_client(SetParameters, 'fsm_commander/set_parameters')
        c_pat = node.create_client(SetParameters, 'pat/set_parameters')
        for c, name in ((c_fsm, 'fsm_commander'), (c_pat, 'pat')):
            if not g.spin_until(c.service_is_ready, 30.0):
                raise LctFfError(f'{name} offers no parameter service')
        # a node that has announced its service may still be importing on a loaded host,
        # and a server's first answer to a new client can be lost (BenchGraph.call): one
        # request of each client answered before the first trial
        g.set_parameters('pat', {'search_start_ns': 0}, timeout_s=90.0, client=c_pat)
        g.set_parameters('fsm_commander', {'target_attitude': [
            float(v) for v in g.params['fsm_commander'].get('target_attitude',
                                                             [0.0, 0.0, 0.0, 1.0])]},
                         timeout_s=90.0, client=c_fsm)
        t_wall0 = time.monotonic()
        sent = []
        for i in range(trials.n_trials):
            switch_ns = epoch + int(round(trials.switch_s[i] * 1e9))
            g.spin_until(lambda t=switch_ns: time.time_ns() >= t, trials.duration_s + 60.0)
            sent.append((i, 'fsm_commander', _request(c_fsm, {
                'target_attitude': [float(v) for v in trials.start_attitudes[i]]})))
            sent.append((i, 'pat', _request(c_pat, {'search_start_ns': int(starts_ns[i])})))
            if (i + 1) % 5 == 0 or i + 1 == trials.n_trials:
                _log(opts.quiet, f'pat ({"FF on" if compensate else "FF off"}): trial '
                                 f'{i + 1}/{trials.n_trials} started '
                                 f'({time.monotonic() - t_wall0:.0f} s)')
        g.spin_until(lambda: time.time_ns() >= g.end_ns, trials.window_s + 60.0)
        g.spin_until(lambda: all(b['future'].done() for _, _, b in sent), 30.0)
        for i, name, b in sent:
            fut = b['future']
            if not fut.done():
                # a stalled host: the trial ran with the previous target or search start
                _log(opts.quiet, f'pat: WARNING {name} never answered the parameter request '
                                 f'of trial {i} (listed in control_late)')
                if i not in late:
                    late.append(i)
                continue
            for r in fut.result().results:
                if not r.successful:
                    raise LctFfError(f'{name} refused {b["params"]}: {r.reason}')
            if b.get('t_ns', math.inf) >= starts_ns[i] and i not in late:
                late.append(i)
        node.destroy_client(c_fsm)
        node.destroy_client(c_pat)
        g.spin_until(lambda: time.time_ns() >= g.end_ns, trials.window_s + 60.0)
        g.drain()
    summary = summarise(g.monitor, g.params, g.epoch_ns, g.duration_s)
    summary['exit_codes'] = g.exit_codes
    summary['run_dir'] = str(g.run_dir)
    rows = live_rows(g.monitor, g.epoch_ns, trials, pat)
    return {'summary': summary, 'rows': rows, 'control_late': late,
            'pat_params': o.hooks['pat'].pat_params}


def live_rows(monitor, epoch_ns: int, trials, pat: PatOptions) -> list:
    """:func:`lct_ff.sim.pat.score_trial` of every trial from the monitored topics."""
    # lazy: lct_ff.ros loads rclpy at import; only live_rows() needs it
    from lct_ff.ros import convert
    rate = trials.rate_hz
    n_k = int(round(trials.duration_s * rate)) + 1

    def grid(topic):
        msgs = monitor.msgs.get(topic, [])
        if not msgs:
            raise LctFfError(f'no messages on {topic}: is the node publishing it running?')
        t, v = convert.vector3_batch(msgs)
        k = np.rint((t - epoch_ns) * 1e-9 * rate).astype(np.int64)
        ok = (k >= 0) & (k < n_k)
        return k[ok], v[ok]
    state = np.full(n_k, -1, int)
    k, v = grid(OFFSET)
    state[k] = v[:, 2].astype(int)
    rho = np.full(n_k, np.nan)
    k, v = grid(SPOT)
    rho[k] = v[:, 2]
    fov = np.zeros(n_k, bool)
    k, v = grid(QPD)
    fov[k] = v[:, 1] >= 0.5
    k_ws = np.rint(trials.window_start_s * rate).astype(np.int64)
    n_win = int(round(trials.window_s * rate))
    rows = []
    for k0 in k_ws:
        sl = slice(int(k0), int(k0) + n_win)
        t_rel = np.arange(n_win) / rate
        rows.append(score_trial(t_rel, state[sl], rho[sl], fov[sl], trials.period_s,
                                _block(trials, pat)))
    return rows


def _compare(live: dict, off: dict) -> dict:
    """Differences live − offline with their Monte-Carlo standard errors."""
    n_l, n_o = live['n_trials'], off['n_trials']
    p_l, p_o = live['acquired_fraction'], off['acquired_fraction']
    p = (p_l * n_l + p_o * n_o) / (n_l + n_o)
    se_p = math.sqrt(max(p * (1 - p), 1e-12) * (1 / n_l + 1 / n_o))
    out = {'acquired_fraction_difference': round(p_l - p_o, 4),
           'acquired_fraction_se': round(se_p, 4)}
    m_l, m_o = live['acquisition_time_s']['median'], off['acquisition_time_s']['median']
    s_l, s_o = live['acquisition_time_median_se_s'], off['acquisition_time_median_se_s']
    if None not in (m_l, m_o, s_l, s_o):
        out['median_time_difference_s'] = round(m_l - m_o, 4)
        out['median_time_se_s'] = round(math.hypot(s_l, s_o), 4)
    z = [abs(out['acquired_fraction_difference']) / max(se_p, 1e-9)]
    if 'median_time_se_s' in out:
        z.append(abs(out['median_time_difference_s']) / max(out['median_time_se_s'], 1e-9))
    out['max_abs_z'] = round(max(z), 3)
    out['agree'] = bool(max(z) <= 2.0)
    return out


def _median_all(col: dict) -> float:
    """Median time to acquire over every trial, a failure counting as never (inf)."""
    t = np.array([math.inf if v is None else v for v in col['times_s']], float)
    return float(np.median(t))


def _ratios(ff: dict, no: dict) -> dict:
    out = {'acquired_fraction_ff': ff['acquired_fraction'],
           'acquired_fraction_no_ff': no['acquired_fraction']}
    a, b = _median_all(ff), _median_all(no)
    out['median_time_all_trials_ff_s'] = round(a, 4) if math.isfinite(a) else None
    out['median_time_all_trials_no_ff_s'] = round(b, 4) if math.isfinite(b) else None
    # None when either median is a failure (more than half the trials not acquired)
    out['median_time_ratio_ff_over_no_ff'] = (round(a / b, 4) if math.isfinite(a)
                                              and math.isfinite(b) and b > 0 else None)
    ra, rb = ff['restricted_mean_time_s'], no['restricted_mean_time_s']
    out['restricted_mean_time_ff_s'], out['restricted_mean_time_no_ff_s'] = ra, rb
    out['restricted_mean_ratio_ff_over_no_ff'] = round(ra / rb, 4) if ra and rb else None
    return out


def make_trials(pat: PatOptions):
    return AcquisitionTrials(
        n_trials=pat.n_trials, seed=pat.seed, fou_half_angle_deg=pat.fou_half_angle_deg,
        pattern=pat.pattern, drift_model=pat.drift_model, rate_hz=200.0, track_s=pat.track_s)


def _config(trials, pat: PatOptions) -> dict:
    b0, b1 = _block(trials, pat)
    return {'n_trials': pat.n_trials, 'seed': pat.seed,
            'fou_half_angle_deg': pat.fou_half_angle_deg, 'pattern': pat.pattern,
            'drift_model': pat.drift_model, 'period_s': trials.period_s,
            'track_s': pat.track_s, 'block_s': [b0, b1], 'loop_delay_s': pat.loop_delay_s}


def offline_pat(pat: PatOptions, columns=(True, False), params: dict | None = None,
                quiet: bool = True) -> dict:
    """The offline twin of ``--pat`` (no ROS): the same trials and PAT settings through the
    offline loop (:func:`lct_ff.sim.pat.pat_trials`), and the HIL manoeuvre tracked
    (:func:`lct_ff.sim.pat.tracking_runs`). ``params``: the PAT node's parameters (default:
    :func:`pat_parameters` for the optical head's defaults)."""
    trials = make_trials(pat)
    params = params or pat_parameters(trials, pat, {})
    settings = PatSettings.from_params(params)
    b0, b1 = _block(trials, pat)
    sim = PatSimConfig(command_delay=max(0, int(round(pat.loop_delay_s * 200.0)) - 1))
    out = {'config': _config(trials, pat), 'pat_params': params,
           'loop_margins': loop_margins(settings.loop).to_dict(), 'offline': {}}
    for ff in columns:
        _log(quiet, f'pat offline: {pat.n_trials} trials, feed-forward {"on" if ff else "off"}')
        r = pat_trials(sim, pat.fou_half_angle_deg, pat.n_trials, pat.seed, pat.pattern,
                       track_s=pat.track_s, block=(b0, b1), settings=settings, compensate=ff)
        r.pop('rows')
        out['offline']['ff' if ff else 'no_ff'] = r
    if 'no_ff' in out['offline']:
        out['ratios_offline'] = _ratios(out['offline']['ff'], out['offline']['no_ff'])
    if pat.hil_runs:
        _log(quiet, f'pat offline: the HIL manoeuvre tracked ({pat.hil_runs} x 20 s, '
                    'with/without FF and loop)')
        hil = tracking_runs(PatSimConfig(command_delay=sim.command_delay), pat.hil_runs,
                            duration_s=20.0, seed=pat.seed, fou_deg=pat.fou_half_angle_deg)
        hil.pop('_keep')
        out['hil_tracking_offline'] = hil
    return out


def run_pat_bench(opts, pat: PatOptions) -> dict:
    """Both live runs, the offline twin and the offline HIL tracking; the bench summary with
    ``pat``."""
    trials = make_trials(pat)
    _log(opts.quiet, f'pat: {pat.n_trials} trials, {pat.pattern} over ±'
                     f'{pat.fou_half_angle_deg:g}° FOU (period {trials.period_s:g} s) + '
                     f'{pat.track_s:g} s tracking, beacon blocked {pat.block_s:g} s; '
                     f'{trials.duration_s:.0f} s of graph time per run')
    runs = {}
    for ff in ((True, False) if pat.ff_off_run else (True,)):
        runs[ff] = _one_run(opts, trials, pat, ff)
    period = trials.period_s
    live = {('ff' if ff else 'no_ff'): aggregate(r['rows'], period) for ff, r in runs.items()}
    summary = runs[True]['summary']
    summary['mode'] = 'composed' if opts.composed else 'multi-process'
    if False in runs:
        summary['run_dir_ff_off'] = runs[False]['summary']['run_dir']
        summary['nodes_ff_off'] = runs[False]['summary'].get('nodes')
        summary['exit_codes_ff_off'] = runs[False]['summary'].get('exit_codes')
    params = runs[True]['pat_params']
    out = {'config': _config(trials, pat), 'pat_params': params,
           'loop_margins': loop_margins(PatSettings.from_params(params).loop).to_dict(),
           'control_late': {('ff' if ff else 'no_ff'): r['control_late']
                            for ff, r in runs.items()},
           'live': live}
    if 'no_ff' in live:
        out['ratios'] = _ratios(live['ff'], live['no_ff'])
    if pat.offline:
        _log(opts.quiet, 'pat: the offline twin of the same trials ...')
        off = offline_pat(pat, tuple(runs), params, opts.quiet)
        for k in ('offline', 'ratios_offline', 'hil_tracking_offline'):
            if k in off:
                out[k] = off[k]
        out['comparison'] = {k: _compare(live[k], out['offline'][k]) for k in live}
    summary['pat'] = out
    return summary


def _f(v, nd=3) -> str:
    return '—' if v is None else (f'{v:.{nd}f}' if isinstance(v, (int, float)) else str(v))


def format_pat(p: dict) -> str:
    """Lines for the printed summary."""
    c = p['config']
    where = 'the live graph' if 'live' in p else 'the offline loop'
    lines = [f'PAT through {where} ({c["n_trials"]} trials, seed {c["seed"]}, '
             f'{c["pattern"]} over ±{c["fou_half_angle_deg"]:g}° FOU, period '
             f'{c["period_s"]:g} s, then {c["track_s"]:g} s tracking, beacon blocked '
             f'{c["block_s"][0]:g}-{c["block_s"][1]:g} s into each window):']
    m = p.get('loop_margins', {})
    pp = p['pat_params']
    lines.append(f'  tracking PI kp {pp["kp"]:.3g}, ki {pp["ki_per_s"]:.3g}/s for a '
                 f'{c["loop_delay_s"] * 1e3:g} ms loop: crossover '
                 f'{_f(m.get("crossover_hz"), 2)} Hz, phase margin '
                 f'{_f(m.get("phase_margin_deg"), 1)}°, gain margin '
                 f'{_f(m.get("gain_margin_db"), 1)} dB')
    cols = [(k, src) for src in ('live', 'offline') for k in ('ff', 'no_ff')
            if k in p.get(src, {})]
    head = '  ' + f'{"":<34}' + ''.join(f'{src + (" FF" if k == "ff" else " noFF"):>13}'
                                         for k, src in cols)
    lines.append(head)
    rows = [('acquired fraction', lambda a: a['acquired_fraction'], 3),
            ('time to acquire, median (s)', lambda a: a['acquisition_time_s']['median'], 3),
            ('time to acquire, p90 (s)', lambda a: a['acquisition_time_s']['p90'], 3),
            ('restricted mean E[min(T, period)]', lambda a: a['restricted_mean_time_s'], 3),
            ('track residual RMS (µrad)', lambda a: a['tracking_residual_rms_urad'], 1),
            ('time in FOV during track', lambda a: a['time_in_fov_fraction'], 4),
            ('re-acquisition, median (s)', lambda a: a['reacquisition_time_s']['median'], 3),
            ('re-acquisition, max (s)', lambda a: a['reacquisition_time_s']['max'], 3),
            ('link losses per minute', lambda a: a['link_losses_per_min'], 2)]
    for label, get, nd in rows:
        lines.append(f'  {label:<34}' + ''.join(f'{_f(get(p[src][k]), nd):>13}'
                                                for k, src in cols))
    r = p.get('ratios')
    if r:
        lines.append(f'  feed-forward (live): acquired fraction {r["acquired_fraction_ff"]:.3f} '
                     f'vs {r["acquired_fraction_no_ff"]:.3f}; median time over all trials '
                     f'{_f(r["median_time_all_trials_ff_s"])} vs '
                     f'{_f(r["median_time_all_trials_no_ff_s"])} s (ratio '
                     f'{_f(r["median_time_ratio_ff_over_no_ff"])}), restricted mean ratio '
                     f'{_f(r["restricted_mean_ratio_ff_over_no_ff"])}')
    r = p.get('ratios_offline')
    if r:
        lines.append(f'  feed-forward (offline): acquired fraction '
                     f'{r["acquired_fraction_ff"]:.3f} vs {r["acquired_fraction_no_ff"]:.3f}; '
                     f'median time over all trials {_f(r["median_time_all_trials_ff_s"])} vs '
                     f'{_f(r["median_time_all_trials_no_ff_s"])} s (ratio '
                     f'{_f(r["median_time_ratio_ff_over_no_ff"])}), restricted mean ratio '
                     f'{_f(r["restricted_mean_ratio_ff_over_no_ff"])}')
    for k, cmp in (p.get('comparison') or {}).items():
        lines.append(f'  live − offline ({k}): acquired fraction '
                     f'{cmp["acquired_fraction_difference"]:+.3f} (SE '
                     f'{cmp["acquired_fraction_se"]:.3f}), median time '
                     f'{_f(cmp.get("median_time_difference_s"))} s (SE '
                     f'{_f(cmp.get("median_time_se_s"))} s): '
                     + ('agree within 2 SE' if cmp['agree'] else
                        f'differ by {cmp["max_abs_z"]:.2f} SE'))
    h = p.get('hil_tracking_offline')
    if h:
        lines.append(f'  HIL manoeuvre tracked offline ({h["n_runs"]} x {h["duration_s"]:g} s, '
                     f'block {h["block_s"]:g} s): residual RMS / time in FOV')
        for key, label in (('ff_loop', 'FF + loop'), ('loop_only', 'loop only'),
                           ('ff_only', 'FF only (no loop)'), ('neither', 'neither')):
            v = h[key]
            lines.append(f'    {label:<20} {_f(v["tracking_residual_rms_urad"], 1):>9} µrad '
                         f'{_f(v["time_in_fov_fraction"], 4):>8}')
        lines.append(f'    FF only / FF + loop: {_f(h["residual_ratio_ff_only_over_ff_loop"], 2)}'
                     f'x; re-acquisition median {_f(h["reacquisition_time_s"]["median"])} s, '
                     f'link losses {_f(h["link_losses_per_min"], 2)}/min')
    for k, late in (p.get('control_late') or {}).items():
        if late:
            lines.append(f'  WARNING ({k}): trials {late} were set after their window started')
    return '\n'.join(lines)
