"""Offline analysis of a recorded run: Table-2 / Table-4 style errors, topic health, figures.

- Attitude error of the estimate (``/lct/attitude``) against the reference (``/truth/attitude``)
  at the estimate's stamps: ``ε`` of Eq 20 (small-angle error vector of ``Λ̃ = Λ̂ Λᵀ``) and the
  pointing error ``α`` of Eq 21-22 (boresight ``r = [0, 0, 1]``), RMSE per window as in Table 2
  (``‖RMSE_ε‖`` = norm of the per-axis RMSE, ``RMSE_α``), in degrees.
- Euler-angle errors (Eq 9, 3-2-1) as in Table 4: mean absolute error ``μ_θ`` and standard
  deviation ``σ_θ`` per axis and pooled, in degrees.
- Topic rates (by header stamps), gaps, stamp order (per publisher where a topic has several),
  and latency (receive time - stamp; topics with a header only).

As for the paper's Table 2 (``docs/reproduction-notes.md#table-2-modelling-choices``), estimates
are held (zero-order hold) onto the reference grid (:mod:`lct_ff.core.metrics`); on the simulated
bench every stream shares one grid, so each reference sample meets the estimate of the same stamp.
Window times are seconds from the first reference stamp.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from lct_ff.bag.extract import Stream, load_streams
from lct_ff.core import metrics
from lct_ff.core.metrics import error_vectors
from lct_ff.core.quaternion import euler_321_from_quat, quat_canonical
from lct_ff.errors import LctFfError

DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Window:
    """An evaluation window ``[start_s, end_s)`` in seconds from the first reference stamp."""

    name: str
    start_s: float = 0.0
    end_s: float = math.inf

    def __post_init__(self):
        if not self.name:
            raise LctFfError('a window needs a name')
        if not (self.start_s >= 0 and self.end_s > self.start_s):
            raise LctFfError(f'window {self.name!r}: need 0 <= start_s < end_s, got '
                             f'{self.start_s}..{self.end_s}')

    @classmethod
    def parse(cls, text: str) -> Window:
        """``'name:start:end'`` (s; end may be empty = to the end)."""
        parts = text.split(':')
        if len(parts) != 3:
            raise LctFfError(f'window {text!r} is not of the form name:start_s:end_s')
        try:
            start = float(parts[1]) if parts[1] else 0.0
            end = float(parts[2]) if parts[2] else math.inf
        except ValueError:
            raise LctFfError(f'window {text!r}: start and end must be numbers (s)') from None
        return cls(parts[0], start, end)


def attitude_errors(q_est: np.ndarray, q_ref: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample ``ε`` (Eq 20, rad, (N, 3)), ``α`` (Eq 21-22, rad) and Euler errors (Eq 9).

    ``ε`` and ``α`` come from :func:`lct_ff.core.metrics.error_vectors`.
    """
    eps, alpha = error_vectors(q_est, q_ref)
    d_euler = euler_321_from_quat(q_est) - euler_321_from_quat(q_ref)
    d_euler = (d_euler + math.pi) % (2 * math.pi) - math.pi   # wrap to [-π, π)
    return {'eps_rad': eps, 'alpha_rad': alpha, 'euler_err_rad': d_euler}


def table4_stats(euler_err_rad: np.ndarray) -> dict:
    """Table-4 statistics (deg): μ_θ = mean |Δθ|, σ_θ = std of Δθ, per axis and pooled.

    (The paper does not say whether σ_θ is of the signed or absolute error; both are given.)
    """
    if euler_err_rad.shape[0] == 0:
        return {'n': 0}
    e = euler_err_rad * DEG
    a = np.abs(e)
    return {'n': int(e.shape[0]),
            'mean_abs_deg': a.mean(axis=0).tolist(), 'std_deg': e.std(axis=0).tolist(),
            'std_abs_deg': a.std(axis=0).tolist(),
            'pooled_mean_abs_deg': float(a.mean()), 'pooled_std_deg': float(e.std()),
            'pooled_std_abs_deg': float(a.std())}


def _interval_stats(t: np.ndarray, gap_factor: float) -> dict:
    """Rate, median interval, largest gap, gaps (> ``gap_factor`` x median), order of stamps."""
    dt = np.diff(t) * 1e-9
    span = (t.max() - t.min()) * 1e-9
    med = float(np.median(dt))
    return {'rate_hz': float((t.size - 1) / span) if span > 0 else math.inf,
            'median_interval_s': med, 'max_gap_s': float(dt.max()),
            'gaps': int(np.sum(dt > gap_factor * med)) if med > 0 else 0,
            'out_of_order': int(np.sum(dt < 0)), 'duplicates': int(np.sum(dt == 0))}


def topic_stats(s: Stream, gap_factor: float = 1.5) -> dict:
    """Count, rate by stamps, gaps (> ``gap_factor`` × median interval), order, latency.

    A topic with several publishers that its messages name (``/diagnostics``: one array per
    node, ``/rosout``: one logger per node) is judged per publisher: interleaved 1 Hz streams
    are not one irregular stream, so gaps, order and duplicates are those of each publisher's
    own messages (summed; ``publishers`` holds each one's figures), while the rate is the
    topic's. Latency (receive time - header stamp) only for topics with a header.
    """
    n = len(s)
    out: dict = {'type': s.type, 'count': n}
    if n == 0:
        return out
    t = s.stamp_ns
    out['first_stamp_ns'] = int(t[0])
    out['last_stamp_ns'] = int(t[-1])
    if n >= 2:
        out.update(_interval_stats(t, gap_factor))
    if s.publisher is not None:
        groups = {}
        for key in dict.fromkeys(s.publisher):
            tk = t[s.publisher == key]
            g = {'count': int(tk.size)}
            if tk.size >= 2:
                g.update(_interval_stats(tk, gap_factor))
            groups[str(key)] = g
        out['publishers'] = groups
        for k in ('gaps', 'out_of_order', 'duplicates'):
            out[k] = int(sum(g.get(k, 0) for g in groups.values()))
        out['max_gap_s'] = max((g.get('max_gap_s', 0.0) for g in groups.values()), default=0.0)
        out['median_interval_s'] = float(np.median(
            [g['median_interval_s'] for g in groups.values() if 'median_interval_s' in g]
            or [math.nan]))
    if s.has_header:
        lat = (s.log_ns - s.stamp_ns) * 1e-6
        out['latency_ms'] = {'mean': float(lat.mean()), 'p50': float(np.percentile(lat, 50)),
                             'p99': float(np.percentile(lat, 99)), 'max': float(lat.max())}
    return out


@dataclass
class AnalysisConfig:
    """What :func:`analyze` compares."""

    estimate_topic: str = '/lct/attitude'
    reference_topic: str = '/truth/attitude'
    windows: tuple[Window, ...] = (Window('full'),)


def evaluate(est: Stream, ref: Stream, cfg: AnalysisConfig) -> dict:
    """Errors of ``est`` against ``ref`` per window (Table 2 and Table 4 blocks).

    As for Table 2 (``docs/reproduction-notes.md#table-2-modelling-choices``): the estimates are
    held (zero-order hold) onto the reference grid and every reference sample after the first
    estimate counts; the RMSE come from :func:`lct_ff.core.metrics.evaluate`.
    """
    if len(ref) == 0:
        raise LctFfError(f'reference topic {ref.topic!r} has no messages')
    if len(est) == 0:
        raise LctFfError(f'estimate topic {est.topic!r} has no messages')
    t0 = int(ref.stamp_ns.min())
    rt, first = np.unique(ref.stamp_ns, return_index=True)
    t_ref = (rt - t0) * 1e-9
    q_ref = ref.values[first]
    order = np.argsort(est.stamp_ns, kind='stable')
    t_est = (est.stamp_ns[order] - t0) * 1e-9
    q_est = est.values[order]
    horizon = float(max(t_ref[-1], t_est[-1])) + 1.0
    windows = {w.name: (w.start_s, min(w.end_s, horizon)) for w in cfg.windows}
    rows = metrics.evaluate(t_ref, q_ref, t_est, q_est, windows)
    j = metrics.hold_indices(t_est, t_ref)
    held = j >= 0
    errs = attitude_errors(quat_canonical(q_est[j[held]]), quat_canonical(q_ref[held]))
    t_ok = t_ref[held]
    result = {'reference_samples': int(t_ref.size), 'held_samples': int(held.sum()),
              'exact_stamp_matches': int(np.isin(rt, est.stamp_ns).sum()), 't0_ns': t0,
              'windows': {}}
    for w in cfg.windows:
        m = (t_ok >= w.start_s) & (t_ok < w.end_s)
        t2 = rows[w.name].to_dict()
        t2['max_alpha_deg'] = float(errs['alpha_rad'][m].max() * DEG) if m.any() else None
        result['windows'][w.name] = {
            'start_s': w.start_s, 'end_s': None if math.isinf(w.end_s) else w.end_s,
            'table2': t2, 'table4': table4_stats(errs['euler_err_rad'][m])}
    result['_series'] = {'t_s': t_ok, **errs}
    return result


def analyze(path, cfg: AnalysisConfig | None = None, progress: bool = False) -> dict:
    """The full report of a bag as a JSON-able dict (series for plotting under ``_series``)."""
    cfg = cfg or AnalysisConfig()
    streams = load_streams(path, progress=progress)
    report: dict = {'bag': str(path),
                    'topics': {t: topic_stats(s) for t, s in sorted(streams.items())}}
    est, ref = streams.get(cfg.estimate_topic), streams.get(cfg.reference_topic)
    if est is None or ref is None:
        missing = [t for t in (cfg.estimate_topic, cfg.reference_topic) if t not in streams]
        report['attitude'] = {'error': f'topics not in the bag: {missing}'}
    else:
        report['attitude'] = evaluate(est, ref, cfg)
    fsm_dac = streams.get('/fsm/dac')
    if fsm_dac is not None and len(fsm_dac):
        flags = fsm_dac.values[:, 2].astype(np.int64)
        report['fsm'] = {'commands': len(fsm_dac), 'limited': int(np.sum(flags != 0)),
                         'limited_fraction': float(np.mean(flags != 0))}
    report['_streams'] = streams
    return report


def strip_private(report: dict) -> dict:
    """The report without the arrays kept for plotting (keys starting with ``_``)."""
    if isinstance(report, dict):
        return {k: strip_private(v) for k, v in report.items() if not str(k).startswith('_')}
    return report


def format_report(report: dict) -> str:
    """Human-readable text of :func:`analyze`'s result."""
    lines = [f'bag: {report["bag"]}', '',
             f'{"topic":<22}{"type":<38}{"count":>7}{"rate Hz":>9}{"gaps":>6}'
             f'{"max gap s":>11}{"lat p50 ms":>11}{"lat p99 ms":>11}']
    for t, s in report['topics'].items():
        lat = s.get('latency_ms')
        # no header, no latency: '-' rather than nan
        p50, p99 = (f'{lat["p50"]:>11.2f}', f'{lat["p99"]:>11.2f}') if lat else \
            (f'{"-":>11}', f'{"-":>11}')
        lines.append(f'{t:<22}{s["type"]:<38}{s["count"]:>7}{s.get("rate_hz", 0):>9.2f}'
                     f'{s.get("gaps", 0):>6}{s.get("max_gap_s", 0):>11.4f}{p50}{p99}')
        for name, g in s.get('publishers', {}).items() if len(s.get('publishers', {})) > 1 \
                else ():
            lines.append(f'  {name:<58}{g["count"]:>7}{g.get("rate_hz", 0):>9.2f}'
                         f'{g.get("gaps", 0):>6}{g.get("max_gap_s", 0):>11.4f}')
    att = report.get('attitude', {})
    lines.append('')
    if 'error' in att:
        lines.append(f'attitude: {att["error"]}')
    else:
        lines.append(f'attitude: {att["held_samples"]} of {att["reference_samples"]} '
                     f'reference samples have an estimate (zero-order hold; '
                     f'{att["exact_stamp_matches"]} at equal stamps)')
        lines.append(f'{"window":<12}{"n":>8}{"‖RMSE_ε‖ deg":>15}{"RMSE_α deg":>13}'
                     f'{"max α deg":>12}{"μ_θ deg":>11}{"σ_θ deg":>11}')
        for name, w in att['windows'].items():
            t2, t4 = w['table2'], w['table4']
            if not t2.get('n'):
                lines.append(f'{name:<12}{0:>8}  (no samples)')
                continue
            lines.append(f'{name:<12}{t2["n"]:>8}{t2["rmse_eps_norm_deg"]:>15.6f}'
                         f'{t2["rmse_alpha_deg"]:>13.6f}{t2["max_alpha_deg"]:>12.6f}'
                         f'{t4["pooled_mean_abs_deg"]:>11.6f}{t4["pooled_std_deg"]:>11.6f}')
    if 'fsm' in report:
        f = report['fsm']
        lines.append('')
        lines.append(f'FSM: {f["commands"]} commands, {f["limited"]} limited '
                     f'({100 * f["limited_fraction"]:.1f} %)')
    return '\n'.join(lines)


def plot_report(report: dict, out_dir) -> list[Path]:
    """PNG figures: error over time, FSM command and saturation, bias estimate over time."""
    # lazy: matplotlib is slow to import; only plot_report() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_report() needs it
    import matplotlib.pyplot as plt
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    att = report.get('attitude', {})
    streams = report.get('_streams', {})
    t0 = att.get('t0_ns')
    if t0 is None:
        t0 = min((int(s.stamp_ns.min()) for s in streams.values() if len(s)), default=0)
    if '_series' in att:
        s = att['_series']
        ts, eps, alpha = _break_gaps(s['t_s'], s['eps_rad'], s['alpha_rad'])
        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
        for k, name in enumerate('xyz'):
            ax[0].plot(ts, eps[:, k] * DEG, lw=0.7, label=f'ε_{name}')
        ax[0].set_ylabel('ε (Eq 20), deg')
        ax[0].legend(loc='upper right')
        ax[1].plot(ts, alpha * DEG, lw=0.7, color='k')
        ax[1].set_ylabel('α (Eq 22), deg')
        ax[1].set_xlabel('time since first reference stamp, s')
        fig.suptitle('attitude error of /lct/attitude against the reference')
        files.append(_save(fig, out / 'attitude_error.png'))
    cmd, dac = streams.get('/fsm/command'), streams.get('/fsm/dac')
    if cmd is not None and len(cmd):
        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
        t, v = _break_gaps((cmd.stamp_ns - t0) * 1e-9, cmd.values)
        ax[0].plot(t, v[:, 0] * 1e3, lw=0.7, label='θx mech')
        ax[0].plot(t, v[:, 1] * 1e3, lw=0.7, label='θy mech')
        ax[0].set_ylabel('FSM command, mrad')
        ax[0].legend(loc='upper right')
        if dac is not None and len(dac):
            td = (dac.stamp_ns - t0) * 1e-9
            ax[1].step(td, (dac.values[:, 2] != 0).astype(float), where='post', lw=0.7)
        ax[1].set_ylabel('limited (1 = yes)')
        ax[1].set_ylim(-0.1, 1.1)
        ax[1].set_xlabel('time since first reference stamp, s')
        fig.suptitle('FSM command and saturation')
        files.append(_save(fig, out / 'fsm_command.png'))
    bias = streams.get('/gyro/bias')
    if bias is not None and len(bias):
        fig, ax = plt.subplots(figsize=(9, 4))
        t = (bias.stamp_ns - t0) * 1e-9
        for k, name in enumerate('xyz'):
            ax.step(t, bias.values[:, k] * DEG * 3600, where='post', lw=0.8, label=f'b_{name}')
        ax.set_ylabel('bias estimate (Eq 3), deg/h')
        ax.set_xlabel('time since first reference stamp, s')
        ax.legend(loc='upper right')
        fig.suptitle('online gyro bias estimate (/gyro/bias)')
        files.append(_save(fig, out / 'gyro_bias.png'))
    return files


def _break_gaps(t: np.ndarray, *ys: np.ndarray, factor: float = 3.0):
    """Insert NaN rows where the time step exceeds ``factor`` x median, so lines break."""
    if t.size < 3:
        return (t, *ys)
    dt = np.diff(t)
    cut = np.flatnonzero(dt > factor * np.median(dt)) + 1
    return (np.insert(t.astype(float), cut, np.nan),
            *(np.insert(y.astype(float), cut, np.nan, axis=0) for y in ys))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    # lazy: matplotlib is slow to import; only _save() needs it
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path
