"""``lct-ff bench --acquire``: acquisition through the live graph, beside ``lct-ff acquire``.

The search pattern with the feed-forward superposed runs through the real node processes:
the simulated gyro and ADCS sources move through the acquisition trials
(:class:`lct_ff.sim.acquisition_trials.AcquisitionTrials`: Monte-Carlo trial ``i``'s body drift,
back to back), the calibrator and propagator estimate the attitude, ``fsm_commander``
superposes the pattern and the compensation and sends DAC codes, and the optical head emulator
moves its mirror and reads its QPD against the trial's beacon. The graph is started once; for
each trial the bench sets, half way through the gap before the window,
``fsm_commander``'s ``target_attitude`` (the attitude at the window start) and
``pattern_start_ns`` (the window start: the pattern restarts there) through the parameter
service, and waits for the answer, which must come before the window starts (else the trial is
counted in ``control_late``). A trial is acquired when the optical head reports
``detect_samples`` consecutive in-FOV readings (sum at or above the tracking threshold) in its
window, the Monte-Carlo's rule; its time is that reading's, from the window start.

The same FOU, pattern, seed and trial count are then run by the Monte-Carlo
(:func:`lct_ff.sim.acquisition.run_acquisition`), trial ``i`` there with trial ``i``'s beacon
and drift here, and the two columns are compared against the Monte-Carlo standard error
(:func:`lct_ff.sim.acquisition_trials.compare_trials`). The summary key is ``acquisition``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import sys
import time

import numpy as np
import yaml

from lct_ff.bench.graph import BenchGraph
from lct_ff.bench.stats import summarise
from lct_ff.errors import LctFfError
from lct_ff.sim.acquisition import run_acquisition
from lct_ff.sim.acquisition_trials import AcquisitionTrials, _column, compare_trials, trial_times

__all__ = ['AcquireOptions', 'AcquisitionHook', 'format_acquisition', 'run_acquire_bench']

QPD = '/optical/qpd'


@dataclass(frozen=True)
class AcquireOptions:
    """What ``lct-ff bench --acquire`` was asked for (``lct-ff acquire``'s options)."""

    n_trials: int = 20
    seed: int = 0
    fou_half_angle_deg: float = 0.1
    pattern: str = 'spiral'
    drift_model: str = 'sinusoid'
    trial_periods: int = 1
    offline: bool = True

    def __post_init__(self):
        n = self.n_trials
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise LctFfError(f'--trials must be an integer >= 1, got {n!r}')
        if n > 10_000:
            raise LctFfError(f'--trials must be <= 10000 (hours of graph time), got {n}')
        tp = self.trial_periods
        if isinstance(tp, bool) or not isinstance(tp, int) or not 1 <= tp <= 10:
            raise LctFfError(f'--trial-periods must be an integer within 1..10, got {tp!r}')
        fou = self.fou_half_angle_deg
        if not (isinstance(fou, (int, float)) and math.isfinite(fou) and 0 < fou <= 1.0):
            raise LctFfError(f'--fou-deg must be within (0, 1] deg, got {fou!r}')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise LctFfError(f'--seed must be an integer >= 0, got {self.seed!r}')


class AcquisitionHook:
    """Bench hook: the trial scenario for every source, the pattern for the commander."""

    def __init__(self, trials):
        self.trials = trials
        self.scenario_file: Path | None = None

    def prepare(self, params: dict, duration_s: float, run_dir) -> None:
        cfg = self.trials.config
        self.scenario_file = Path(run_dir) / 'acquisition_trials.yaml'
        self.scenario_file.write_text(yaml.safe_dump(self.trials.to_dict(), sort_keys=False))
        for node in ('adcs_source', 'gyro_driver', 'optical_head'):
            if node in params:
                params[node]['scenario'] = 'file'
                params[node]['scenario_file'] = str(self.scenario_file)
        # the Monte-Carlo's knowledge and QPD (lct_ff.sim.acquisition.AcquisitionConfig)
        params.setdefault('adcs_source', {})['knowledge_noise_rad'] = \
            math.radians(cfg.adcs_sigma_deg)
        params['adcs_source']['adcs_rate_hz'] = float(cfg.adcs_rate_hz)
        params.setdefault('gyro_driver', {})['noise_psd_dps2_per_hz'] = \
            cfg.gyro_arw_deg_rt_s ** 2
        head = params.setdefault('optical_head', {})
        head.update({'fov_half_angle_deg': cfg.qpd_fov_half_deg,
                     'tracking_threshold': cfg.qpd_threshold, 'qpd_noise': cfg.qpd_noise})
        pat = cfg.make_pattern()
        params.setdefault('fsm_commander', {}).update({
            'pattern': cfg.pattern, 'fou_half_angle_deg': cfg.fou_half_angle_deg,
            'pattern_footprint_deg': math.degrees(2.0 * cfg.detection_radius_rad),
            'pattern_overlap': cfg.overlap, 'pattern_period_s': pat.period_s,
            'compensate': True, 'pattern_start_ns': 0,
            'target_attitude': [0.0, 0.0, 0.0, 1.0]})

    def set_epoch(self, epoch_ns: int) -> None:
        pass

    def stop(self) -> dict:
        return {}


def _log(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, file=sys.stderr, flush=True)


def run_acquire_bench(opts, acq: AcquireOptions) -> dict:
    """Run the trials through the live graph; the bench summary with ``acquisition``."""
    # lazy: rclpy is slow to import; only run_acquire_bench() needs it
    from rcl_interfaces.srv import SetParameters


    opts.offline = False
    g = BenchGraph(opts)
    fsm = g.params.get('fsm_commander', {})
    axis_map = fsm.get('axis_map')
    trials = AcquisitionTrials(
        n_trials=acq.n_trials, seed=acq.seed, fou_half_angle_deg=acq.fou_half_angle_deg,
        pattern=acq.pattern, drift_model=acq.drift_model, trial_periods=acq.trial_periods,
        rate_hz=g.rate_hz, **({'axis_map': tuple(axis_map)} if axis_map else {}))
    # the run: every trial, and the optical head's reading delay for the last window
    g.duration_s = trials.duration_s + 0.5
    opts.hooks = {**opts.hooks, 'acquisition': AcquisitionHook(trials)}
    _log(opts.quiet, f'acquire: {acq.n_trials} trials, {acq.pattern} over ±'
                     f'{acq.fou_half_angle_deg:g}° FOU, windows of {trials.window_s:g} s every '
                     f'{trials.spacing_s:g} s ({trials.duration_s:.0f} s of graph time)')
    starts_ns = None
    answered_ns = []
    with g:
        epoch = g.epoch_ns
        starts_ns = [epoch + int(round(s * 1e9)) for s in trials.window_start_s]
        client = g.monitor.node.create_client(SetParameters, 'fsm_commander/set_parameters')
        if not g.spin_until(client.service_is_ready, 30.0):
            raise LctFfError('fsm_commander offers no parameter service')
        t_wall0 = time.monotonic()
        for i in range(acq.n_trials):
            switch_ns = epoch + int(round(trials.switch_s[i] * 1e9))
            g.spin_until(lambda t=switch_ns: time.time_ns() >= t, trials.duration_s + 60.0)
            answered_ns.append(g.set_parameters('fsm_commander', {
                'target_attitude': [float(v) for v in trials.start_attitudes[i]],
                'pattern_start_ns': int(starts_ns[i])}, f'the switch to trial {i}',
                timeout_s=10.0, client=client))
            if (i + 1) % 10 == 0 or i + 1 == acq.n_trials:
                _log(opts.quiet, f'acquire: trial {i + 1}/{acq.n_trials} started '
                                 f'({time.monotonic() - t_wall0:.0f} s)')
        g.monitor.node.destroy_client(client)
        g.spin_until(lambda: time.time_ns() >= g.end_ns, trials.window_s + 60.0)
        g.drain()
    summary = summarise(g.monitor, g.params, g.epoch_ns, g.duration_s)
    summary['exit_codes'] = g.exit_codes
    summary['mode'] = 'composed' if opts.composed else 'multi-process'
    summary['executor'] = opts.executor
    summary['run_dir'] = str(g.run_dir)
    summary['namespace'] = opts.namespace
    summary['foreign_publishers'] = {t: sorted(who) for t, who in
                                     getattr(g, 'foreign', {}).items()}
    summary['acquisition'] = score(g.monitor, g.epoch_ns, trials, starts_ns, answered_ns,
                                   acq.offline, opts.quiet)
    return summary


def live_times(monitor, epoch_ns: int, trials) -> tuple[np.ndarray, dict]:
    """Acquisition time per trial from the optical head's readings as the monitor got them."""
    # lazy: lct_ff.ros loads rclpy at import; only live_times() needs it
    from lct_ff.ros import convert
    cfg = trials.config
    rate = trials.rate_hz
    msgs = monitor.msgs.get(QPD, [])
    if not msgs:
        raise LctFfError('no optical head readings on /optical/qpd: is optical_head running?')
    t_q, v_q = convert.vector3_batch(msgs)
    k = np.rint((t_q - epoch_ns) * 1e-9 * rate).astype(np.int64)
    n_k = int(round(trials.duration_s * rate)) + 1
    ok = (k >= 0) & (k < n_k)
    in_fov = np.zeros(n_k, bool)
    in_fov[k[ok]] = v_q[ok, 1] >= 0.5
    seen = np.zeros(n_k, bool)
    seen[k[ok]] = True
    invalid = np.zeros(n_k, bool)
    invalid[k[ok]] = v_q[ok, 2] != 0
    k_ws = np.rint(trials.window_start_s * rate).astype(np.int64)
    n_window = int(round(trials.window_s * rate)) + 1     # t = 0 .. window (inclusive)
    times = trial_times(in_fov, k_ws, n_window, rate, cfg.detect_samples)
    win = (k_ws[:, None] + np.arange(n_window)[None, :])
    missing = int((~seen[win]).sum())
    bad = int(invalid[win].sum())
    # commands fsm_commander withheld as stale (z = 1 on /fsm/command): the mirror held
    held = np.zeros(n_k, bool)
    cmds = [m for m in monitor.msgs.get('/fsm/command', []) if m.vector.z == 1.0]
    if cmds:
        t_c = np.array([convert.stamp_to_ns(m.header.stamp) for m in cmds], np.int64)
        kc = np.rint((t_c - epoch_ns) * 1e-9 * rate).astype(np.int64)
        held[kc[(kc >= 0) & (kc < n_k)]] = True
    disturbed = [int(i) for i in np.flatnonzero(
        (~seen[win]).any(1) | invalid[win].any(1) | held[win].any(1))]
    return times, {'readings_missing_in_windows': missing,
                   'readings_invalid_in_windows': bad,
                   'commands_withheld_in_windows': int(held[win].sum()),
                   'trials_disturbed_by_the_host': disturbed}


def score(monitor, epoch_ns: int, trials, starts_ns, answered_ns, offline: bool = True,
          quiet: bool = True) -> dict:
    """The ``acquisition`` block: live figures, per-trial results and the Monte-Carlo's."""
    cfg = trials.config
    live, health = live_times(monitor, epoch_ns, trials)
    late = [i for i, (a, s) in enumerate(zip(answered_ns, starts_ns)) if a >= s]
    lead_ms = [(s - a) * 1e-6 for a, s in zip(answered_ns, starts_ns)]
    col = _column(live, trials.window_s)
    out = {'config': {'n_trials': trials.n_trials, 'seed': trials.seed,
                      'fou_half_angle_deg': trials.fou_half_angle_deg,
                      'pattern': trials.pattern, 'drift_model': trials.drift_model,
                      'period_s': trials.period_s, 'window_s': trials.window_s,
                      'trial_spacing_s': trials.spacing_s,
                      'detect_samples': cfg.detect_samples,
                      'qpd_fov_half_deg': cfg.qpd_fov_half_deg,
                      'qpd_threshold': cfg.qpd_threshold, 'qpd_noise': cfg.qpd_noise},
           **col, **health,
           'control_late': late,
           'control_lead_ms_min': round(min(lead_ms), 1) if lead_ms else None}
    per_trial = [{'trial': i, 'beacon_offset_deg': [round(math.degrees(v), 5)
                                                     for v in trials.beacon_fsm_rad[i]],
                  'live_time_s': (round(float(live[i]), 4) if np.isfinite(live[i]) else None)}
                 for i in range(trials.n_trials)]
    if offline:
        _log(quiet, f'acquire: the Monte-Carlo of the same {trials.n_trials} trials '
                    '(lct-ff acquire) ...')
        res, details = run_acquisition(cfg, progress=not quiet and sys.stderr.isatty())
        off = details.time_s[True]
        cmp = compare_trials(live, off, trials.window_s)
        out['offline'] = cmp['offline']
        out['comparison'] = {k: v for k, v in cmp.items() if k not in ('live', 'offline')}
        # the same over the trials the host left alone (a stall is independent of the trial's
        # geometry: leaving those trials out of both columns keeps the pairing unbiased)
        bad = set(health['trials_disturbed_by_the_host']) | set(late)
        clean = np.array([i not in bad for i in range(trials.n_trials)])
        if bad and clean.any():
            c2 = compare_trials(live[clean], off[clean], trials.window_s)
            out['comparison_undisturbed'] = {
                'n_trials': int(clean.sum()),
                'live_probability': c2['live']['acquisition_probability'],
                'offline_probability': c2['offline']['acquisition_probability'],
                'live_time_mean_s': c2['live']['time_to_acquire_mean_s'],
                'offline_time_mean_s': c2['offline']['time_to_acquire_mean_s'],
                **{k: v for k, v in c2.items() if k not in ('live', 'offline')}}
        out['lct_ff_acquire'] = {k: res['compensated'][k] for k in (
            'p_acquire', 'p_acquire_ci95', 'mean_time_s', 'n_acquired_horizon', 'n_trials')}
        out['lct_ff_acquire']['horizon_s'] = res['config']['horizon_s']
        for row, t in zip(per_trial, off):
            row['offline_time_s'] = round(float(t), 4) if np.isfinite(t) else None
    out['trials'] = per_trial
    return out


def _f(v, nd=3) -> str:
    return '—' if v is None else f'{v:.{nd}f}'


def format_acquisition(a: dict) -> str:
    """Lines for the printed summary: both columns and the agreement."""
    c = a['config']
    lines = [f'acquisition through the live graph ({c["n_trials"]} trials, seed {c["seed"]}, '
             f'{c["pattern"]} over ±{c["fou_half_angle_deg"]:g}° FOU, period '
             f'{c["period_s"]:g} s, window {c["window_s"]:g} s; acquired = '
             f'{c["detect_samples"]} consecutive in-FOV readings):']
    off = a.get('offline')
    cmp = a.get('comparison') or {}
    rows = [('acquisition probability', 'acquisition_probability', 3),
            ('time to acquire, mean (s)', 'time_to_acquire_mean_s', 3),
            ('time to acquire, median (s)', 'time_to_acquire_median_s', 3),
            ('time to acquire, p90 (s)', 'time_to_acquire_p90_s', 3),
            ('time to acquire, max (s)', 'time_to_acquire_max_s', 3)]
    lines.append(f'  {"":<30} {"live":>8} {"offline":>8}' if off else f'  {"":<30} {"live":>8}')
    for label, key, nd in rows:
        lines.append(f'  {label:<30} {_f(a.get(key), nd):>8}'
                     + (f' {_f(off.get(key), nd):>8}' if off else ''))
    if cmp:
        dp = cmp['probability_difference']
        lines.append(f'  difference live − offline: probability {dp:+.3f} (Monte-Carlo '
                     f'standard error of the difference {cmp["probability_se"]:.3f}), mean '
                     f'time {_f(cmp.get("time_difference_s"), 3)} s (standard error '
                     f'{_f(cmp.get("time_se_s"), 3)} s): '
                     + ('agree within the standard error' if cmp['agree']
                        else f'differ by up to {cmp["max_abs_z"]:.2f} standard errors'))
        p = cmp['paired']
        lines.append(f'  trial by trial: same outcome in {p["same_outcome"]} of {c["n_trials"]}; '
                     f'where both acquired ({p["both_acquired"]}) live − offline time median '
                     f'{_f(p["time_difference_median_s"], 3)} s, largest '
                     f'{_f(p["time_difference_abs_max_s"], 3)} s')
    u = a.get('comparison_undisturbed')
    if u:
        lines.append(f'  over the {u["n_trials"]} trials the host did not disturb: probability '
                     f'{u["live_probability"]:.3f} live, {u["offline_probability"]:.3f} '
                     f'offline ({u["probability_difference"]:+.3f}, SE '
                     f'{u["probability_se"]:.3f}), mean time {_f(u["live_time_mean_s"])} / '
                     f'{_f(u["offline_time_mean_s"])} s (SE {_f(u.get("time_se_s"))} s)')
    if a.get('control_late'):
        lines.append(f'  WARNING: the target/pattern of trials {a["control_late"]} were set '
                     'after their window had started')
    if a.get('trials_disturbed_by_the_host'):
        lines.append(f'  WARNING: trials {a["trials_disturbed_by_the_host"]} had readings '
                     'missing or invalid, or commands withheld as stale, in their window '
                     f'({a.get("commands_withheld_in_windows")} commands withheld): the host '
                     'stalled the graph')
    if a.get('readings_missing_in_windows'):
        lines.append(f'  readings missing in the windows: {a["readings_missing_in_windows"]} '
                     '(counted as not in FOV)')
    return '\n'.join(lines)
