"""Regression comparison: outputs re-computed from a bag's inputs against the recorded outputs
and against the reference (pure numpy; the re-run itself is :mod:`lct_ff.cli.regress`).

Each output topic is joined with its recording on the header stamp. A sample *agrees* when the
difference is within the topic's tolerance (vector norm for rates, bias and FSM angles, the
rotation angle between quaternions for attitudes, the largest code difference for DAC codes
plus equal limit flags). A topic passes when (a) at least ``min_coverage`` of the recorded
samples have a re-computed sample with the same stamp and (b) at least ``min_agree`` of the
joined samples agree. The tight tolerances are float64 round-off over the chain; ``min_agree``
below 1 admits the samples whose value depends on message arrival order in the live graph
(an ADCS update racing the gyro sample of the same instant), which no offline re-run can know.
Against the reference, the re-run's ``RMSE_α`` (Eq 22) must not exceed the recorded run's by
more than ``rmse_rel``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import math

import numpy as np

from lct_ff.core.quaternion import quat_angle
from lct_ff.errors import LctFfError


@dataclass(frozen=True)
class Tolerances:
    """Bounds of :func:`compare_outputs` (see the module docstring).

    Parameters
    ----------
    rate_rad_s, bias_rad_s : float
        ``/gyro/rate``, ``/gyro/bias`` (norm of the difference, rad/s).
    attitude_rad : float
        ``/lct/attitude`` (rotation angle between the quaternions, rad).
    fsm_rad : float
        ``/fsm/command`` (norm of the x, y mechanical angle difference, rad).
    dac_code : float
        ``/fsm/dac`` (largest x, y code difference; the limit flags must be equal).
    min_agree : float
        Fraction of joined samples that must agree, (0, 1].
    min_coverage : float
        Fraction of recorded samples that must be re-computed at the same stamp, [0, 1].
    rmse_rel : float
        Allowed relative increase of ``RMSE_α`` against the reference (>= 0).
    """

    rate_rad_s: float = 1e-10
    bias_rad_s: float = 1e-10
    attitude_rad: float = 1e-9
    fsm_rad: float = 1e-9
    dac_code: float = 1e-6
    min_agree: float = 0.99
    min_coverage: float = 0.99
    rmse_rel: float = 0.02

    def __post_init__(self):
        for name in ('rate_rad_s', 'bias_rad_s', 'attitude_rad', 'fsm_rad', 'dac_code',
                     'rmse_rel'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise LctFfError(f'tolerance {name} = {v!r} must be finite and >= 0')
        if not 0 < self.min_agree <= 1:
            raise LctFfError(f'min_agree = {self.min_agree!r} must be in (0, 1]')
        if not 0 <= self.min_coverage <= 1:
            raise LctFfError(f'min_coverage = {self.min_coverage!r} must be in [0, 1]')

    @classmethod
    def loose(cls) -> Tolerances:
        """Bounds for a replay through the live graph (``--live``): inputs cross DDS and the
        player's timing, so arrival order differs more often; values still agree closely."""
        return cls(rate_rad_s=1e-9, bias_rad_s=1e-9, attitude_rad=1e-6, fsm_rad=1e-6,
                   dac_code=1.0, min_agree=0.9, min_coverage=0.95, rmse_rel=0.1)

    def with_overrides(self, items) -> Tolerances:
        """``['attitude_rad=1e-6', ...]`` applied on top of these bounds."""
        values = asdict(self)
        for item in items:
            key, sep, val = str(item).partition('=')
            if not sep or key not in values:
                raise LctFfError(f'tolerance {item!r} is not NAME=VALUE with NAME one of '
                                 f'{", ".join(values)}')
            try:
                values[key] = float(val)
            except ValueError:
                raise LctFfError(f'tolerance {item!r}: {val!r} is not a number') from None
        return Tolerances(**values)


#: output topic -> (tolerance field, difference kind)
OUTPUTS = {
    '/gyro/rate': ('rate_rad_s', 'vector'),
    '/gyro/bias': ('bias_rad_s', 'vector'),
    '/lct/attitude': ('attitude_rad', 'quaternion'),
    '/fsm/command': ('fsm_rad', 'vector2'),
    '/fsm/dac': ('dac_code', 'dac'),
}


def differences(kind: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-sample difference of two value arrays of one topic (see :data:`OUTPUTS`)."""
    if kind == 'quaternion':
        return np.asarray(quat_angle(a, b), float).reshape(-1)
    if kind == 'vector':
        return np.linalg.norm(a - b, axis=1)
    if kind == 'vector2':
        return np.linalg.norm(a[:, :2] - b[:, :2], axis=1)
    if kind == 'dac':
        d = np.max(np.abs(a[:, :2] - b[:, :2]), axis=1)
        return np.where(a[:, 2] == b[:, 2], d, np.inf)   # different limit flags never agree
    raise LctFfError(f'unknown difference kind {kind!r}')


def compare_topic(topic: str, recorded: tuple[np.ndarray, np.ndarray],
                  rerun: tuple[np.ndarray, np.ndarray], tol: Tolerances) -> dict:
    """Join ``(stamps_ns, values)`` of a recorded and a re-computed topic; statistics + verdict."""
    field, kind = OUTPUTS[topic]
    bound = getattr(tol, field)
    t_rec, v_rec = recorded
    t_new, v_new = rerun
    _, i_rec, i_new = np.intersect1d(t_rec, t_new, assume_unique=False, return_indices=True)
    n_rec = int(t_rec.size)
    out = {'topic': topic, 'tolerance': bound, 'recorded': n_rec, 'rerun': int(t_new.size),
           'joined': int(i_rec.size)}
    out['coverage'] = float(i_rec.size / n_rec) if n_rec else 1.0
    if i_rec.size:
        d = differences(kind, v_rec[i_rec], v_new[i_new])
        finite = d[np.isfinite(d)]
        out.update({
            'agree_fraction': float(np.mean(d <= bound)),
            'median': float(np.median(finite)) if finite.size else math.inf,
            'p99': float(np.percentile(finite, 99)) if finite.size else math.inf,
            'max': float(finite.max()) if finite.size else math.inf,
            'flag_mismatches': int(np.sum(~np.isfinite(d))),
            'first_disagreement_ns': (int(t_rec[i_rec][np.argmax(d > bound)])
                                      if np.any(d > bound) else None)})
    else:
        out.update({'agree_fraction': 0.0 if n_rec else 1.0, 'median': math.nan,
                    'p99': math.nan, 'max': math.nan, 'flag_mismatches': 0,
                    'first_disagreement_ns': None})
    problems = []
    if out['coverage'] < tol.min_coverage:
        problems.append(f'only {100 * out["coverage"]:.2f} % of the recorded samples were '
                        f're-computed (need {100 * tol.min_coverage:.2f} %)')
    if out['joined'] and out['agree_fraction'] < tol.min_agree:
        problems.append(f'{100 * out["agree_fraction"]:.2f} % of samples within {bound:g} '
                        f'(need {100 * tol.min_agree:.2f} %); median difference '
                        f'{out["median"]:.3g}, max {out["max"]:.3g}')
    out['ok'] = not problems
    out['problems'] = problems
    return out


def compare_reference(recorded_t2: dict, rerun_t2: dict, tol: Tolerances) -> dict:
    """Compare the Table-2 rows (:func:`lct_ff.bag.analysis.evaluate`) of the recorded and
    the re-computed attitude against the reference."""
    out = {'recorded': recorded_t2, 'rerun': rerun_t2}
    r0, r1 = recorded_t2.get('rmse_alpha_deg'), rerun_t2.get('rmse_alpha_deg')
    if r0 is None or r1 is None:
        out.update(ok=False, problems=['no attitude samples to compare with the reference'])
        return out
    limit = r0 * (1.0 + tol.rmse_rel)
    out['limit_rmse_alpha_deg'] = limit
    out['ok'] = bool(r1 <= limit + 1e-15)
    out['problems'] = [] if out['ok'] else [
        f'RMSE_α against the reference grew from {r0:.6f} to {r1:.6f} deg (limit '
        f'{limit:.6f} deg, +{100 * tol.rmse_rel:g} %)']
    return out


def format_regression(result: dict) -> str:
    """The readable report of a regression run (what ``lct-ff regress`` prints)."""
    lines = [f'regression of {result["bag"]} ({result["mode"]})',
             f'{"topic":<16}{"recorded":>9}{"re-run":>8}{"joined":>8}{"agree %":>9}'
             f'{"median":>11}{"p99":>11}{"max":>11}{"tol":>9}  verdict']
    for c in result['topics'].values():
        lines.append(f'{c["topic"]:<16}{c["recorded"]:>9}{c["rerun"]:>8}{c["joined"]:>8}'
                     f'{100 * c["agree_fraction"]:>9.2f}{c["median"]:>11.3g}{c["p99"]:>11.3g}'
                     f'{c["max"]:>11.3g}{c["tolerance"]:>9.1g}  '
                     f'{"ok" if c["ok"] else "FAIL"}')
    ref = result.get('reference')
    if ref:
        r0, r1 = ref['recorded'], ref['rerun']
        if r0.get('n') and r1.get('n'):
            lines.append(f'reference: RMSE_α recorded {r0["rmse_alpha_deg"]:.6f} deg, re-run '
                         f'{r1["rmse_alpha_deg"]:.6f} deg; ‖RMSE_ε‖ recorded '
                         f'{r0["rmse_eps_norm_deg"]:.6f}, re-run {r1["rmse_eps_norm_deg"]:.6f}'
                         f' deg  {"ok" if ref["ok"] else "FAIL"}')
    problems = [f'{c["topic"]}: {p}' for c in result['topics'].values() for p in c['problems']]
    if ref:
        problems += [f'reference: {p}' for p in ref['problems']]
    lines.append('')
    if problems:
        lines.append('REGRESSION: outputs drifted beyond tolerance')
        lines += [f'  - {p}' for p in problems]
    else:
        lines.append('PASS: every output within tolerance')
    return '\n'.join(lines)
