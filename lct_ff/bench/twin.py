"""The bench's offline twin without a live run: a config's merged parameters and its pointing.

:func:`bench_parameters` merges a bench config as a run would (node files, bench file,
overrides, the calibration file, the optical head on the gyro grid); :func:`offline_twin` scores
it through the offline estimate, the commander's chain and the as-built plant
(:mod:`lct_ff.bench.pointing`). For tests (test/test_mutations.py) and scripts
(scripts/study.py plant_report) that compare commander configurations.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lct_ff.bench.calibration import apply_calibration
from lct_ff.bench.config import GRAPH, config_dir, merged_parameters
from lct_ff.bench.pointing import (
    WINDOW_START_S,
    _grid,
    _r,
    error_budget,
    head_configs,
    link_parameters,
)
from lct_ff.core.quaternion import IDENTITY
from lct_ff.sim.hil_experiment import FOV_CURVE_MDEG, fov_curve, pointing_metrics, pointing_offline
from lct_ff.sim.offline import offline_pipeline
from lct_ff.sim.optical_head import qpd_noise_at
from lct_ff.sim.scenario import scenario_motion
from lct_ff.sim.truth import truth_from_motion

__all__ = ['COMMANDER_MUTATIONS', 'bench_parameters', 'commander_mutations', 'offline_twin']


def bench_parameters(bench_file=None, overrides: dict | None = None) -> dict:
    """The merged parameters a bench run of ``bench_file`` gives its nodes (calibration file
    applied, the optical head on the gyro grid): what the offline twin needs, without a run."""

    path = Path(bench_file) if bench_file else config_dir() / 'bench.yaml'
    params = merged_parameters(path, GRAPH, overrides)
    link_parameters(params)
    apply_calibration(params, path)
    return params


def offline_twin(params: dict, duration_s: float, latency_s: float = 0.0,
                 budget: bool = False, compensate: bool = True,
                 residuals: bool = False, estimate: dict | None = None) -> dict:
    """The pointing figures of the offline twin of a bench (no live run): the estimates of the
    same scenario and seed through the commander's chain and the as-built plant, every command
    applied ``latency_s`` after its stamp; with ``budget``, the error budget too; with
    ``residuals``, the window's residual series (rad) and the FOV curve. ``estimate``: the
    offline estimate of these parameters (:func:`lct_ff.sim.offline.offline_pipeline` over
    ``[0, duration_s]``) when already computed (configurations that differ only in the
    commander share it)."""
    off = estimate if estimate is not None else offline_pipeline(params, [0.0, duration_s])
    t = np.asarray(off['t_ns'], np.int64) * 1e-9
    gyro = params['gyro_driver']
    motion = scenario_motion(gyro['scenario'], gyro.get('scenario_file', ''))
    period_s = _grid(params) * 1e-9
    truth = truth_from_motion(motion, duration_s + 1.0, period_s)
    k = np.rint(t / period_s).astype(np.int64)
    q_true = truth.q[k]
    fsm, head = head_configs(params)
    noise = qpd_noise_at(int(params.get('optical_head', {}).get('seed', 1)), k) \
        if head.qpd_noise > 0 else None
    window = (WINDOW_START_S, duration_s)
    res = pointing_offline(t, off['q'], q_true, fsm=fsm, head=head, latency_s=latency_s,
                           q_target=IDENTITY, noise=noise, compensate=compensate)
    out = {k2: (_r(v) if k2 != 'in_fov_fraction' else round(v, 4))
           for k2, v in pointing_metrics(res, window).items()
           if k2 in ('residual_rms_urad', 'residual_p95_urad', 'in_fov_fraction')}
    if residuals:
        sel = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
        out['residual_rad'] = res['residual_rad'][sel]
        out['fov_curve'] = fov_curve(out['residual_rad'], head.tracking_threshold,
                                     FOV_CURVE_MDEG)
    if budget:
        out['budget'] = error_budget(params, t, off['q'], q_true, fsm, head, latency_s,
                                     window, duration_s, noise, None)
    return out


def commander_mutations(params: dict) -> dict:
    """``{name: fsm_commander overrides}``: one error each on the commander's side, applied
    after the calibration file of ``params`` (the merged bench parameters). The as-built plant
    must catch every one (test/test_mutations.py): a sign flipped in the mounting (x), x and y
    swapped, the magnification ×1.10, the DAC's linear coefficient ×1.10 (both axes), the
    mounting rotation transposed."""
    fsm = params['fsm_commander']
    m = np.reshape(fsm['fsm_from_body'], (3, 3)) if np.any(fsm.get('fsm_from_body', 0)) \
        else np.asarray(fsm['axis_map'], float).reshape(3, 3)
    dac = {}
    for k in ('dac_coeffs_x', 'dac_coeffs_y'):
        c = [float(v) for v in fsm[k]]
        c[1] *= 1.10
        dac[k] = c
    return {
        # det stays +1 (a mirrored matrix is refused outright): the x error's sign flipped
        'sign flipped (x of the mounting)': {
            'fsm_from_body': (np.diag([-1.0, 1.0, -1.0]) @ m).ravel().tolist()},
        'x/y swapped': {'fsm_from_body': (np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0],
                                                    [0.0, 0.0, -1.0]]) @ m).ravel().tolist()},
        'magnification x 1.10': {'magnification': 1.10 * float(fsm['magnification'])},
        'DAC linear coefficient x 1.10': dac,
        'mounting rotation transposed': {'fsm_from_body': m.T.ravel().tolist()},
    }


#: the names of :func:`commander_mutations`, in order
COMMANDER_MUTATIONS = ('sign flipped (x of the mounting)', 'x/y swapped',
                       'magnification x 1.10', 'DAC linear coefficient x 1.10',
                       'mounting rotation transposed')
