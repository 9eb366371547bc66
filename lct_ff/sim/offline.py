"""The bench's offline twin: the node graph of a bench run simulated in batch, without ROS.

:func:`offline_pipeline` takes the merged bench parameters (``{node: {param: value}}``) and runs
the same scenario, seed and rates through the batch forms of the same core the nodes run per
sample; the bench compares its RMSE and its estimates with what the nodes published.
"""
from __future__ import annotations

import numpy as np

from lct_ff.core.calibration import StaticCalibration
from lct_ff.core.mekf_batch import mekf_batch
from lct_ff.core.mekf_config import config_from_parameters
from lct_ff.core.online_bias import OnlineBiasConfig, estimate_bias_batch
from lct_ff.core.propagation import linear_extrapolation_batch, quaternion_propagation_batch
from lct_ff.core.quaternion import pointing_error_angle
from lct_ff.errors import LctFfError
from lct_ff.sim.gyro_model import simulate_gyro
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.streams import NS_PER_S, gyro_model_config
from lct_ff.sim.truth import truth_from_motion

__all__ = ['offline_pipeline']


def offline_pipeline(params: dict, window_s) -> dict:
    """The bench graph of ``params`` (``{node: {param: value}}``) simulated offline in batch.

    Same scenario, seed and rates as the nodes, through the batch forms of the same core:
    truth (:func:`lct_ff.sim.truth.truth_from_motion` on the reference grid), gyro
    (:func:`lct_ff.sim.gyro_model.simulate_gyro`, the batch twin of the driver's stream),
    static calibration (Eq 2), online bias (:func:`lct_ff.core.online_bias.estimate_bias_batch`,
    Eq 3), propagation reset at every ADCS sample
    (:func:`lct_ff.core.propagation.quaternion_propagation_batch`,
    :func:`~lct_ff.core.propagation.linear_extrapolation_batch` or, for ``method: mekf``,
    :func:`lct_ff.core.mekf_batch.mekf_batch`, also for ``mekf_rate`` and ``mekf_harmonic``).
    Returns the RMSE of the pointing error α (deg, Eq 21-22) at the gyro sample times within
    ``window_s = [t0, t1]`` (s from the epoch).
    """

    src, gyro = params['adcs_source'], params['gyro_driver']
    cal, prop = params['gyro_calibrator'], params['attitude_propagator']
    if src['scenario'] != gyro['scenario']:
        raise LctFfError(f"adcs_source scenario {src['scenario']!r} differs from gyro_driver "
                         f"scenario {gyro['scenario']!r}")
    note = ('ADCS knowledge noise / latency are not reproduced offline'
            if src.get('knowledge_noise_rad', 0.0) or src.get('latency_s', 0.0) else '')
    motion = scenario_motion(gyro['scenario'], gyro.get('scenario_file', ''))
    t_end = float(window_s[1]) + 1.0
    ref_dt = 1.0 / float(src['reference_rate_hz'])
    truth = truth_from_motion(motion, t_end, ref_dt)
    every = round(float(src['reference_rate_hz']) / float(src['adcs_rate_hz']))
    t_adcs, q_adcs = truth.t_s[::every], truth.q[::every]
    # the driver's fine grid, in one batch
    fine = float(gyro.get('fine_step_s', 1e-4))
    n_fine = int(round(t_end / fine)) + 1
    t_fine = np.arange(n_fine) * fine
    w_true = (motion.omega_on_grid(0.0, fine, n_fine) if hasattr(motion, 'omega_on_grid')
              else motion.omega_body_rad_s(t_fine))
    t_g, w_raw = simulate_gyro(t_fine, w_true, gyro_model_config(gyro),
                               np.random.default_rng(gyro['seed']),
                               gyro.get('temperature_c', 25.0))
    static = StaticCalibration(np.reshape(cal.get('static_c', np.eye(3).ravel()), (3, 3)),
                               np.asarray(cal.get('static_b_rad_s', np.zeros(3)), float))
    w_cal = static.apply(w_raw)
    d = OnlineBiasConfig()
    track = estimate_bias_batch(t_g, w_cal, t_adcs, q_adcs, OnlineBiasConfig(
        mode=cal.get('mode', d.mode), window_updates=cal.get('window_updates',
                                                               d.window_updates),
        rate_change_threshold_rad_s=cal.get('rate_change_threshold_rad_s',
                                            d.rate_change_threshold_rad_s),
        max_gap_s=cal.get('max_gap_s', d.max_gap_s),
        max_interval_s=cal.get('max_interval_s', d.max_interval_s)))
    w_body = w_cal + track.bias_at(t_g)                       # Eq 3: the bias is added
    method = prop.get('method', 'quaternion')
    q_prev_arc = None
    if method == 'quaternion':
        q_out = quaternion_propagation_batch(t_adcs, q_adcs, t_g, w_body)
        q_prev_arc = _previous_arc(t_adcs, q_adcs, t_g, w_body)
    elif method in ('mekf', 'mekf_rate', 'mekf_harmonic'):
        q_out = mekf_batch(t_g, w_body, t_adcs, q_adcs, config_from_parameters(prop)).q
    else:
        q_out = linear_extrapolation_batch(t_adcs, q_adcs, t_g)
    k = np.rint(t_g / ref_dt).astype(np.int64)
    sel = (t_g >= window_s[0] - 1e-9) & (t_g <= window_s[1] + 1e-9) & ~np.isnan(q_out[:, 0])
    alpha = pointing_error_angle(q_out[sel], truth.q[k[sel]])
    alpha_prev = None
    if q_prev_arc is not None:
        alpha_prev = np.full(alpha.size, np.nan)         # the first arc has no previous one
        has = ~np.isnan(q_prev_arc[sel][:, 0])
        alpha_prev[has] = pointing_error_angle(q_prev_arc[sel][has], truth.q[k[sel]][has])
    return {'rmse_alpha_deg': float(np.degrees(np.sqrt(np.mean(alpha ** 2)))),
            'samples': int(sel.sum()), 'method': method, 'note': note,
            'bias_updates_accepted': int(np.sum(track.accepted)),
            # the estimates themselves, for a per-sample comparison (stamps from the epoch)
            't_ns': np.rint(t_g[sel] * NS_PER_S).astype(np.int64), 'q': q_out[sel],
            # what a node publishes for a sample that reached it before its arc's update
            # (quaternion method; None otherwise), and the update stamps
            'q_prev_arc': None if q_prev_arc is None else q_prev_arc[sel],
            'alpha_rad': alpha, 'alpha_prev_arc_rad': alpha_prev,
            't_adcs_ns': np.rint(t_adcs * NS_PER_S).astype(np.int64)}


def _previous_arc(t_adcs, q_adcs, t_g, w_body) -> np.ndarray:
    """Each sample's estimate propagated from the update *before* its arc's, across that
    arc's own update without a reset (NaN in the first arc): what the propagator node
    publishes for a sample that reaches it before the update stamped at or before it (it then
    re-propagates, but what it published stays). Two batch propagations, each reset at every
    other update, give it for the odd and the even arcs."""
    arc = np.searchsorted(t_adcs, t_g, side='right') - 1
    out = np.full((t_g.size, 4), np.nan)
    for parity in (0, 1):
        keep = np.arange(parity, t_adcs.size, 2)       # resets at updates of this parity
        q = quaternion_propagation_batch(t_adcs[keep], q_adcs[keep], t_g, w_body)
        sel = (arc >= 1) & (arc % 2 == 1 - parity)     # arcs starting at the other parity
        out[sel] = q[sel]
    return out
