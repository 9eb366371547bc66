"""The bench's ``pointing`` block: where the beam landed, from the live graph and offline.

:class:`PointingHook` is a bench hook (``BenchOptions.hooks['pointing']``). Before the nodes
start it gives the ``optical_head`` node the gyro rate (its reading grid); the optical head runs
the as-built plant of its ``plant_file`` and shares nothing with the commander. After the run
it reads ``/optical/spot_offset`` and ``/optical/qpd`` as the monitor received them and
computes, over the pointing window (from ``WINDOW_START_S`` after the epoch to the end of the
analysis window):

- ``residual_rms_urad``, ``residual_p95_urad`` (the spot offset on the QPD as an angle) and
  ``in_fov_fraction`` (readings with the sum at or above the tracking threshold; a reading with
  a missing input counts as not in FOV, and a missing reading too);
- ``offline``: the same optical head model fed offline (:func:`lct_ff.sim.hil_experiment.
  pointing_offline`) with the offline twin's estimates (:func:`lct_ff.sim.offline.
  offline_pipeline`, same scenario and seed) and each command applied when the monitor received
  it on ``/fsm/dac`` (a command never received is withheld), with the same sum-signal noise;
- ``latency_price``: that offline loop at zero latency, at constant latencies and at the
  latency distribution this run measured (:func:`lct_ff.sim.hil_experiment.latency_price`);
- ``plant: as_built`` (the optical head scores the commander on config/plant.yaml's drawn
  plant) and ``fov_curve``: the in-FOV fraction of the live residuals for FOV half-angles of
  10 to 100 mdeg (:data:`lct_ff.sim.hil_experiment.FOV_CURVE_MDEG`, the noise-free QPD test at
  the tracking threshold), with the feed-forward and, after :func:`merge_ff_off`, without it;
- ``budget``: the offline loop's residual RMS with each error source turned off in turn
  (:func:`lct_ff.sim.hil_experiment.pointing_budget`): calibration (the commander given the
  true mounting and the calibrator the true static calibration), the as-built plant's other
  deviations (DAC, magnification, distortion, fold angle, hinge), estimation (the true attitude),
  latency (none) and mirror dynamics (an instant mirror); ``none`` is every source off.

:func:`merge_ff_off` folds a paired run with the feed-forward off into ``..._ff_off`` keys.
"""
from __future__ import annotations

import copy
from dataclasses import replace
import math

import numpy as np

from lct_ff.core.calibration import StaticCalibration
from lct_ff.core.quaternion import IDENTITY
from lct_ff.sim.hil_experiment import (
    FOV_CURVE_MDEG,
    fov_curve,
    latency_price,
    pointing_budget,
    pointing_metrics,
    pointing_offline,
)
from lct_ff.sim.offline import offline_pipeline
from lct_ff.sim.optical_head import qpd_noise_at
from lct_ff.sim.plant import load_plant
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.streams import gyro_model_config
from lct_ff.sim.truth import truth_from_motion

#: the pointing window starts this long after the epoch (the first ADCS update and the first
#: command are in by then; the live and offline loops start from the same state)
WINDOW_START_S = 1.0
SPOT = '/optical/spot_offset'
QPD = '/optical/qpd'


def link_parameters(params: dict) -> None:
    """Give ``optical_head`` the gyro rate (in place): it reads on the gyro grid."""
    head = params.get('optical_head')
    if head is None:
        return
    head['rate_hz'] = float(params.get('gyro_driver', {}).get('rate_hz', 200.0))


def head_configs(params: dict):
    """``(FsmChainConfig, OpticalHeadConfig)`` of the merged parameters (node defaults filled):
    the commander's chain from its block, the optical head (as-built plant) from its own."""
    # lazy: lct_ff.nodes.fsm_commander loads rclpy at import; only head_configs() needs it
    from lct_ff.nodes.fsm_commander import PARAMS as FSM_PARAMS

    # lazy: lct_ff.nodes.fsm_commander loads rclpy at import; only head_configs() needs it
    from lct_ff.nodes.fsm_commander import _chain

    # lazy: lct_ff.nodes.optical_head loads rclpy at import; only head_configs() needs it
    from lct_ff.nodes.optical_head import PARAMS, head_config
    values = {p.name: p.default for p in PARAMS}
    values.update(params.get('optical_head', {}))
    fsm_values = {p.name: p.default for p in FSM_PARAMS}
    fsm_values.update(params.get('fsm_commander', {}))
    return _chain(fsm_values), head_config(values)


class PointingHook:
    """Bench hook: links the optical head's parameters, then scores the run (module doc)."""

    def __init__(self, offline: bool = True, compensate: bool = True):
        self.offline = offline
        self.compensate = compensate
        self.params: dict | None = None

    def prepare(self, params: dict, duration_s: float, run_dir) -> None:
        link_parameters(params)
        params.setdefault('fsm_commander', {})['compensate'] = self.compensate
        self.params = params

    def set_epoch(self, epoch_ns: int) -> None:
        pass

    def stop(self) -> dict:
        return {}

    def summarise(self, msgs, t0_ns, t1_ns) -> dict:          # the hook protocol's form
        return live_pointing(msgs, t0_ns, t1_ns, self.params)

    def summarise_monitor(self, monitor, epoch_ns: int, t1_ns: int) -> dict:
        out = live_pointing(monitor.msgs, epoch_ns, t1_ns, self.params)
        if self.offline and out.get('readings'):
            out['offline'], out['latency_price'], budget = offline_pointing(
                monitor, epoch_ns, t1_ns, self.params, self.compensate)
            if budget:
                out['budget'] = budget
            live, off = out.get('residual_rms_urad'), out['offline'].get('residual_rms_urad')
            if live and off:
                out['live_vs_offline_rms_ratio'] = round(live / off, 4)
        return out


def _grid(params: dict) -> float:
    return 1e9 / float(params.get('gyro_driver', {}).get('rate_hz', 200.0))


def live_pointing(msgs: dict, epoch_ns: int, t1_ns: int, params: dict) -> dict:
    """The three figures from the optical head's readings as received (see module doc)."""
    # lazy: lct_ff.ros loads rclpy at import; only live_pointing() needs it
    from lct_ff.ros import convert
    if not msgs.get(QPD):
        return {'readings': 0, 'note': 'no optical head readings (optical_head not running?)'}
    t_q, v_q = convert.vector3_batch(msgs[QPD])
    t_s, v_s = convert.vector3_batch(msgs.get(SPOT, []))
    t0 = epoch_ns + int(WINDOW_START_S * 1e9)
    period = _grid(params)
    k0 = math.ceil((t0 - epoch_ns) / period - 1e-9)
    k1 = math.floor((t1_ns - epoch_ns) / period + 1e-9)
    expected = max(0, k1 - k0 + 1)
    sel = (t_q >= t0) & (t_q <= t1_ns)
    in_fov = v_q[sel, 1] >= 0.5
    status = v_q[sel, 2]
    sel_s = (t_s >= t0) & (t_s <= t1_ns)
    res = v_s[sel_s, 2]
    res = res[np.isfinite(res)]
    head = params.get('optical_head', {})
    thr = float(head.get('tracking_threshold', 0.3))
    all_res = v_s[sel_s, 2]
    out = {'plant': 'as_built', 'readings': int(sel.sum()), 'expected_readings': expected,
           'invalid_readings': int(np.sum(status != 0)),
           'in_fov_fraction': round(float(in_fov.sum() / expected), 4) if expected else None,
           'residual_rms_urad': round(float(np.sqrt(np.mean(res ** 2)) * 1e6), 2)
           if res.size else None,
           'residual_p95_urad': round(float(np.percentile(res, 95) * 1e6), 2)
           if res.size else None,
           'window_s': [WINDOW_START_S, (t1_ns - epoch_ns) * 1e-9]}
    if expected and all_res.size:
        out['fov_curve'] = {'half_angle_mdeg': list(FOV_CURVE_MDEG),
                            'in_fov_ff_on': [round(v, 4) for v in fov_curve(
                                all_res, thr, FOV_CURVE_MDEG, expected)],
                            'tracking_threshold': thr,
                            'paper_hil_in_fov': 0.633}
    return out


def offline_pointing(monitor, epoch_ns: int, t1_ns: int, params: dict,
                     compensate: bool = True) -> tuple[dict, dict, dict]:
    """The optical head model fed offline with the same scenario, seed and command timing."""
    # lazy: lct_ff.ros loads rclpy at import; only offline_pointing() needs it
    from lct_ff.ros import convert

    t_end_s = (t1_ns - epoch_ns) * 1e-9
    off = offline_pipeline(params, [0.0, t_end_s])
    t_ns = np.asarray(off['t_ns'], np.int64)
    t = t_ns * 1e-9
    gyro = params['gyro_driver']
    motion = scenario_motion(gyro['scenario'], gyro.get('scenario_file', ''))
    period_s = _grid(params) * 1e-9
    truth = truth_from_motion(motion, t_end_s + 1.0, period_s)
    k = np.rint(t / period_s).astype(np.int64)
    q_true = truth.q[k]
    fsm, head = head_configs(params)
    # each command applied when the monitor received it: the optical head's subscription sees
    # the same publication (its own receipt differs by the DDS hop and its executor)
    t_d, _ = convert.vector3_batch(monitor.msgs.get('/fsm/dac', []))
    recv = np.asarray(monitor.recv_ns.get('/fsm/dac', []), np.int64)
    lat = np.full(t.size, np.inf)
    if t_d.size:
        _, i_off, i_d = np.intersect1d(epoch_ns + t_ns, t_d, return_indices=True)
        lat[i_off] = (recv[i_d] - t_d[i_d]) * 1e-9
    lat = np.maximum(lat, 0.0)
    noise = qpd_noise_at(int(params.get('optical_head', {}).get('seed', 1)), k) \
        if head.qpd_noise > 0 else None
    window = (WINDOW_START_S, t_end_s)
    timeout = float(params.get('optical_head', {}).get('fsm_timeout_s', 0.1))
    res = pointing_offline(t, off['q'], q_true, fsm=fsm, head=head, latency_s=lat,
                           compensate=compensate, q_target=IDENTITY, noise=noise,
                           fsm_timeout_s=timeout)
    m = pointing_metrics(res, window)
    offline = {'residual_rms_urad': _r(m['residual_rms_urad']),
               'residual_p95_urad': _r(m['residual_p95_urad']),
               'in_fov_fraction': round(m['in_fov_fraction'], 4),
               'commands_applied': int(np.isfinite(lat).sum())}
    price = {}
    if compensate:
        finite = lat[np.isfinite(lat)]
        p = latency_price(t, off['q'], q_true, fsm=fsm, head=head, window_s=window,
                          constant_ms=(0.0, 1.0, 2.0, 5.0, 10.0, 20.0),
                          measured_latency_s=finite)
        price = {'residual_rms_urad_by_latency_ms': {
                     f'{r["latency_ms"]:g}': _r(r['residual_rms_urad']) for r in p['constant']},
                 'measured': ({k2: _r(v) for k2, v in p['measured'].items()
                               if k2 in ('residual_rms_urad', 'latency_median_ms',
                                         'latency_p99_ms')} if p['measured'] else None),
                 'urad_per_ms': _r(p['urad_per_ms'], 3)}
        # the same with ideal knowledge: what latency alone costs (the mirror lag included)
        ideal = latency_price(t, q_true, q_true, fsm=fsm, head=head, window_s=window,
                              constant_ms=(0.0, 1.0, 2.0, 5.0, 10.0, 20.0))
        price['ideal_knowledge'] = {
            'residual_rms_urad_by_latency_ms': {
                f'{r["latency_ms"]:g}': _r(r['residual_rms_urad']) for r in ideal['constant']},
            'urad_per_ms': _r(ideal['urad_per_ms'], 3)}
    budget = error_budget(params, t, off['q'], q_true, fsm, head, lat, window, t_end_s,
                          noise, timeout) if compensate else {}
    return offline, price, budget


def error_budget(params, t, q_est, q_true, fsm, head, lat, window, t_end_s, noise,
                 timeout) -> dict:
    """The ``budget`` block (module doc): each error source of the offline loop turned off."""

    gyro = gyro_model_config(params['gyro_driver'])
    truth_cal = StaticCalibration.from_error_model(np.asarray(gyro.gain_matrix),
                                                   np.asarray(gyro.offset_rad_s))
    p2 = copy.deepcopy(params)
    p2['gyro_calibrator'].update(truth_cal.to_ros_parameters())
    q_est_truecal = offline_pipeline(p2, [0.0, t_end_s])['q']
    fsm_truecal = replace(fsm, fsm_from_body=tuple(map(tuple, head.plant.opt_from_body)))
    spec = load_plant(params.get('optical_head', {}).get('plant_file') or None)
    # the plant with only its mounting as built (the part calibration is for)
    head_mount = replace(head, plant=spec.draw_only(('mounting_deg',)), beacon_lab=None)
    head_instant = replace(head, mirror_bandwidth_hz=1e5)
    base = dict(q_est=q_est, fsm=fsm, head=head, latency_s=lat, noise=noise,
                fsm_timeout_s=timeout)
    runs = {'full': base,
            'calibration': {**base, 'q_est': q_est_truecal, 'fsm': fsm_truecal},
            'plant': {**base, 'head': replace(head_mount, qpd_noise=head.qpd_noise)},
            'estimation': {**base, 'q_est': q_true},
            'latency': {**base, 'latency_s': 0.0},
            'mirror_dynamics': {**base, 'head': head_instant},
            'none': {**base, 'q_est': q_true, 'fsm': fsm_truecal, 'latency_s': 0.0,
                     'head': replace(head_mount, mirror_bandwidth_hz=1e5)}}
    b = pointing_budget(t, q_true, window, runs=runs)
    # each source alone on top of "none" (the other sources off)
    none = runs['none']
    alone_runs = {'full': none,
                  # the mounting fit's error (the static calibration's acts through the
                  # estimate, which is off here)
                  'calibration': {**none, 'fsm': fsm},
                  'plant': {**none, 'head': replace(head, mirror_bandwidth_hz=1e5)},
                  'estimation': {**none, 'q_est': q_est_truecal},
                  'latency': {**none, 'latency_s': lat},
                  'mirror_dynamics': {**none, 'head': head_mount}}
    alone = pointing_budget(t, q_true, window, runs=alone_runs)['off_urad']
    return {'residual_rms_urad': _r(b['full_urad']),
            'without_urad': {k: _r(v) for k, v in b['off_urad'].items()},
            'share_urad': {k: _r(v) for k, v in b['share_urad'].items()},
            'alone_urad': {k: _r(v) for k, v in alone.items()},
            'note': 'offline twin; without: that source off; share = sqrt(full^2 - '
                    'without^2); alone: only that source on; none = every source off (the '
                    'chain\'s own small-angle geometry, Eq 9-10: roll about the beam)'}


def _r(v, nd: int = 2):
    return None if v is None else round(float(v), nd)


FF_OFF_KEYS = ('residual_rms_urad', 'residual_p95_urad', 'in_fov_fraction')


def merge_ff_off(on: dict | None, off: dict) -> dict:
    """One ``pointing`` block: the feed-forward run's figures and the paired run's as
    ``..._ff_off`` (``on`` None: only the FF-off run)."""
    out = dict(on or {})
    for k in FF_OFF_KEYS:
        out[f'{k}_ff_off'] = off.get(k)
    if off.get('fov_curve'):
        curve = dict(out.get('fov_curve') or off['fov_curve'])
        curve['in_fov_ff_off'] = off['fov_curve']['in_fov_ff_on']
        if not on or not on.get('fov_curve'):
            curve['in_fov_ff_on'] = None
        out['fov_curve'] = curve
    if off.get('offline'):
        out.setdefault('offline', {})
        for k in FF_OFF_KEYS:
            out['offline'][f'{k}_ff_off'] = off['offline'].get(k)
    return out


def format_pointing(p: dict) -> str:
    """Lines for the printed summary."""
    if not p or not p.get('readings') and 'residual_rms_urad_ff_off' not in p:
        return 'pointing: no optical head readings'

    def fig(d, suffix=''):
        rms, p95, fov = (d.get(f'{k}{suffix}') for k in FF_OFF_KEYS)
        if rms is None and fov is None:
            return 'n/a'
        return (f'residual RMS {rms:.1f} µrad, p95 {p95:.1f} µrad, in FOV '
                f'{100 * fov:.1f} % of the time' if rms is not None else
                f'in FOV {100 * fov:.1f} %')
    lines = [f'pointing (plant: {p.get("plant", "as_built")}, the optical head\'s spot on the '
             f'QPD from {p.get("window_s", [WINDOW_START_S])[0]:g} s; the paper\'s HIL: 63.3 % '
             'in FOV, for a QPD FOV the paper does not give):']
    if p.get('readings'):
        lines.append(f'  feed-forward on:  {fig(p)}')
    if 'residual_rms_urad_ff_off' in p:
        lines.append(f'  feed-forward off: {fig(p, "_ff_off")}')
    off = p.get('offline')
    if off:
        lines.append(f'  offline model of the same scenario/seed/command timing: on {fig(off)}'
                     + (f'; off {fig(off, "_ff_off")}' if 'in_fov_fraction_ff_off' in off
                        else ''))
    if p.get('live_vs_offline_rms_ratio'):
        lines.append(f'  live / offline residual RMS: {p["live_vs_offline_rms_ratio"]:.4f}')
    curve = p.get('fov_curve')
    if curve:
        def row(vals):
            return ' '.join('   -  ' if v is None else f'{100 * v:5.1f}' for v in vals)
        lines.append('  in FOV (%) by QPD FOV half-angle (mdeg): '
                     + ' '.join(f'{a:5g}' for a in curve['half_angle_mdeg']))
        if curve.get('in_fov_ff_on') is not None:
            lines.append('    feed-forward on                          ' + row(
                curve['in_fov_ff_on']))
        if curve.get('in_fov_ff_off') is not None:
            lines.append('    feed-forward off                         ' + row(
                curve['in_fov_ff_off']))
    budget = p.get('budget')
    if budget:
        lines.append(f'  error budget (offline twin, residual RMS {budget["residual_rms_urad"]}'
                     ' µrad): without ' + ', '.join(
                         f'{k.replace("_", " ")} {v} µrad' for k, v in
                         budget['without_urad'].items()))
        if budget.get('alone_urad'):
            lines.append('    each source alone (the others off): ' + ', '.join(
                f'{k.replace("_", " ")} {v} µrad' for k, v in budget['alone_urad'].items()))
    price = p.get('latency_price') or {}
    if price.get('residual_rms_urad_by_latency_ms'):
        by = price['residual_rms_urad_by_latency_ms']
        meas = price.get('measured') or {}
        lines.append('  price of latency (offline): residual RMS ' + ', '.join(
            f'{v:.1f} µrad at {k} ms' for k, v in by.items())
            + (f'; at this run\'s latencies (median {meas.get("latency_median_ms")} ms, p99 '
               f'{meas.get("latency_p99_ms")} ms) {meas.get("residual_rms_urad")} µrad'
               if meas else '')
            + f'; {price.get("urad_per_ms")} µrad per ms')
        ideal = price.get('ideal_knowledge') or {}
        if ideal:
            lines.append('  ... with ideal attitude knowledge (latency and mirror lag only): '
                         + ', '.join(f'{v:.1f} µrad at {k} ms' for k, v in
                                     ideal['residual_rms_urad_by_latency_ms'].items())
                         + f'; {ideal.get("urad_per_ms")} µrad per ms')
    return '\n'.join(lines)

