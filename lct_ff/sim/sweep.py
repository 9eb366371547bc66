"""Crossover of linear extrapolation and gyro propagation over the motion amplitude.

The paper (Section IV.A) states that gyro propagation beats linear extrapolation once the
angular acceleration exceeds about 0.04 deg/s². This experiment checks it: the *undamped*
Eq 19 motion ``ω_i = G sin(f t + Φ_i)`` (``f = 0.1 rad/s``, the paper's phases) for a sweep of
amplitudes ``G``, the paper's gyro and 1 Hz exact ADCS, RMSE of both estimators over
``[eval_from_s, duration_s)`` (the first seconds, where linear extrapolation holds ``q₀``,
are left out). Linear extrapolation's error grows with ``G`` (its error is the acceleration
over the 1 s interval, ``½ G f τ²``), gyro propagation's stays at the ARW level; the crossover
``G*`` is interpolated in log-log between the two sweep points that bracket it, and its peak
acceleration is ``G* f`` per axis (the paper states its 0.04 deg/s² without saying per axis or
as a norm; the three phases differ, so the norm is up to √3 times larger).
"""
from __future__ import annotations

from dataclasses import replace
import math

import numpy as np

from lct_ff.errors import LctFfError
from lct_ff.sim.paper import PaperScenario, run_paper

__all__ = ['PAPER_CROSSOVER_DEG_S2', 'run_sweep', 'sweep_point', 'format_sweep', 'plot_sweep']

#: the paper's claim (Section IV.A): gyro propagation wins above ~0.04 deg/s²
PAPER_CROSSOVER_DEG_S2 = 0.04
DEFAULT_AMPLITUDES_RAD_S = tuple(np.round(np.geomspace(1e-3, 5e-2, 9), 6))


def sweep_point(amplitude_rad_s: float, *, duration_s: float = 200.0,
                eval_from_s: float = 10.0, seed: int = 1,
                base: PaperScenario | None = None) -> dict:
    """One point of the sweep: both estimators' ``rmse_alpha_deg`` and ``rmse_eps_deg`` over
    ``[eval_from_s, duration_s)`` for the undamped motion of amplitude ``G`` (rad/s), keyed
    ``linear_rmse_alpha_deg``, ..., and its peak acceleration ``G f`` (deg/s² per axis)."""
    base = base or PaperScenario()
    if not 0 <= eval_from_s < duration_s:
        raise LctFfError(f'eval_from_s ({eval_from_s}) must lie in [0, duration_s = '
                         f'{duration_s})')
    motion = replace(base.motion, amplitude_rad_s=float(amplitude_rad_s), damping_per_s=0.0)
    sc = replace(base, motion=motion, duration_s=duration_s, seed=seed,
                 windows_s={'eval': (eval_from_s, duration_s)})
    res = run_paper(sc, methods=('linear', 'quaternion'))
    out = {'peak_accel_deg_s2': math.degrees(float(amplitude_rad_s)
                                             * base.motion.frequency_rad_s)}
    for m in ('linear', 'quaternion'):
        for metric in ('rmse_alpha_deg', 'rmse_eps_deg'):
            out[f'{m}_{metric}'] = res['methods'][m][metric]['eval']
    return out


def run_sweep(amplitudes_rad_s=DEFAULT_AMPLITUDES_RAD_S, *, duration_s: float = 200.0,
              eval_from_s: float = 10.0, seed: int = 1, metric: str = 'rmse_alpha_deg',
              progress: bool = False, base: PaperScenario | None = None) -> dict:
    """RMSE of both estimators for each amplitude and the crossover.

    Parameters
    ----------
    amplitudes_rad_s : sequence of float
        ``G`` values (rad/s), at least two, positive.
    duration_s, eval_from_s : float
        Run length and start of the evaluation window (s).
    seed : int
        Gyro noise seed (the same for every amplitude).
    metric : {'rmse_alpha_deg', 'rmse_eps_deg'}
    base : PaperScenario, optional
        Scenario whose gyro and frequency are used (the paper's by default).
    """
    amps = np.asarray(amplitudes_rad_s, dtype=float)
    if amps.ndim != 1 or amps.size < 2 or not np.all(np.isfinite(amps)) or np.any(amps <= 0):
        raise LctFfError(f'amplitudes must be at least two positive values (rad/s), got '
                         f'{list(np.atleast_1d(amplitudes_rad_s))}')
    if metric not in ('rmse_alpha_deg', 'rmse_eps_deg'):
        raise LctFfError(f"metric must be 'rmse_alpha_deg' or 'rmse_eps_deg', got {metric!r}")
    if not 0 <= eval_from_s < duration_s:
        raise LctFfError(f'eval_from_s ({eval_from_s}) must lie in [0, duration_s = '
                         f'{duration_s})')
    amps = np.sort(amps)
    base = base or PaperScenario()
    f = base.motion.frequency_rad_s
    rows = []
    bar = None
    if progress:
        # lazy: tqdm is slow to import; only run_sweep() needs it
        from tqdm import tqdm
        bar = tqdm(total=amps.size, desc='sweep', unit='run', leave=False)
    for g in amps:
        point = sweep_point(float(g), duration_s=duration_s, eval_from_s=eval_from_s,
                            seed=seed, base=base)
        rows.append({'amplitude_rad_s': float(g),
                     'peak_accel_deg_s2': point['peak_accel_deg_s2'],
                     'linear': point[f'linear_{metric}'],
                     'quaternion': point[f'quaternion_{metric}']})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    lin = np.array([r['linear'] for r in rows])
    quat = np.array([r['quaternion'] for r in rows])
    diff = np.log(lin) - np.log(quat)
    cross = None
    idx = np.nonzero((diff[:-1] < 0) & (diff[1:] >= 0))[0]
    if idx.size:
        i = int(idx[0])
        la, lb = np.log(amps[i]), np.log(amps[i + 1])
        frac = -diff[i] / (diff[i + 1] - diff[i])
        g_star = float(np.exp(la + frac * (lb - la)))
        rmse = float(np.exp(np.log(quat[i]) + frac * (np.log(quat[i + 1]) - np.log(quat[i]))))
        cross = {'amplitude_rad_s': g_star, 'amplitude_deg_s': math.degrees(g_star),
                 'peak_accel_deg_s2': math.degrees(g_star * f), 'rmse_deg': rmse}
    return {'metric': metric, 'frequency_rad_s': f, 'duration_s': duration_s,
            'eval_from_s': eval_from_s, 'seed': seed, 'rows': rows, 'crossover': cross,
            'paper_crossover_deg_s2': PAPER_CROSSOVER_DEG_S2}


def format_sweep(res: dict) -> str:
    lines = [f'Crossover sweep: undamped Eq 19, f = {res["frequency_rad_s"]:g} rad/s, '
             f'{res["duration_s"]:g} s, evaluated over [{res["eval_from_s"]:g}, '
             f'{res["duration_s"]:g}) s, seed {res["seed"]}; {res["metric"]}',
             f'  {"G rad/s":>10} {"G deg/s":>9} {"accel deg/s2":>13} {"linear":>10} '
             f'{"quaternion":>11}  better']
    for r in res['rows']:
        best = 'linear' if r['linear'] < r['quaternion'] else 'quaternion'
        lines.append(f'  {r["amplitude_rad_s"]:10.5f} {math.degrees(r["amplitude_rad_s"]):9.4f} '
                     f'{r["peak_accel_deg_s2"]:13.5f} {r["linear"]:10.5f} '
                     f'{r["quaternion"]:11.5f}  {best}')
    c = res['crossover']
    if c is None:
        lines.append('  no crossover inside the sweep (widen --amplitudes)')
    else:
        lines.append(f'  crossover: G = {c["amplitude_rad_s"]:.5f} rad/s '
                     f'({c["amplitude_deg_s"]:.4f} deg/s), peak acceleration '
                     f'{c["peak_accel_deg_s2"]:.4f} deg/s^2 per axis (paper: about '
                     f'{res["paper_crossover_deg_s2"]:g} deg/s^2), RMSE there '
                     f'{c["rmse_deg"]:.4f} deg')
    return '\n'.join(lines)


def plot_sweep(res: dict, path) -> None:
    """Both RMSE curves over the peak acceleration, the crossover and the paper's 0.04."""
    # lazy: matplotlib is slow to import; only plot_sweep() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_sweep() needs it
    import matplotlib.pyplot as plt
    acc = np.array([r['peak_accel_deg_s2'] for r in res['rows']])
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    ax.loglog(acc, [r['linear'] for r in res['rows']], 'o-', color='tab:red',
              label='linear extrapolation (Eq 4-5)')
    ax.loglog(acc, [r['quaternion'] for r in res['rows']], 's-', color='tab:blue',
              label='quaternion propagation (Eq 6-7)')
    ax.axvline(res['paper_crossover_deg_s2'], color='k', ls=':', label='paper: ~0.04 deg/s²')
    c = res['crossover']
    if c is not None:
        ax.plot([c['peak_accel_deg_s2']], [c['rmse_deg']], 'k*', ms=12,
                label=f'crossover here: {c["peak_accel_deg_s2"]:.3f} deg/s²')
    ax.set_xlabel('peak angular acceleration G·f per axis, deg/s²')
    ax.set_ylabel(res['metric'].replace('_deg', '') + ', deg')
    ax.grid(True, which='both', alpha=0.3)
    sec = ax.secondary_xaxis('top', functions=(
        lambda a: a / res['frequency_rad_s'], lambda g: g * res['frequency_rad_s']))
    sec.set_xlabel('amplitude G, deg/s')
    ax.legend(fontsize=8)
    ax.set_title('Where gyro propagation starts to beat linear extrapolation', fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
