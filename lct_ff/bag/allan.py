"""Allan analysis of a recorded static gyro run: read a bag or a CSV, fit, plot.

``read_rates(path, topic)`` gives the stamps (s) and rates (rad/s) of one ``Vector3Stamped``
topic of a bag (a rosbag2 directory or an ``.mcap`` file; header stamps, not receive times)
or of a CSV file with the header ``t,x,y,z`` (s and rad/s). The fit itself is
:func:`lct_ff.core.allan.allan_deviation`; :func:`plot_allan` draws the standard log-log
figure with the fitted lines.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from lct_ff.core.allan import AllanResult, allan_deviation
from lct_ff.errors import LctFfError

__all__ = ['read_rates', 'run_allan', 'plot_allan']

CSV_HEADER = ['t', 'x', 'y', 'z']


def _read_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with path.open(newline='') as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise LctFfError(f'{path} is empty; expected a CSV with the header t,x,y,z') from None
        if header != CSV_HEADER:
            raise LctFfError(f'{path}: header must be t,x,y,z (s, rad/s), got '
                             f'{",".join(header)}')
        rows = []
        for i, row in enumerate(reader, start=2):
            if not row:
                continue
            try:
                rows.append([float(v) for v in row])
            except ValueError:
                raise LctFfError(f'{path}:{i}: not a number in {row!r}') from None
            if len(rows[-1]) != 4:
                raise LctFfError(f'{path}:{i}: expected 4 values (t,x,y,z), got {len(row)}')
    data = np.asarray(rows, dtype=float).reshape(-1, 4)
    return data[:, 0], data[:, 1:]


def read_rates(path, topic: str = '/gyro/rate_raw', progress: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s (N,), omega_rad_s (N, 3))`` of a CSV file or of ``topic`` in a bag."""
    p = Path(path)
    if not p.exists():
        raise LctFfError(f'{str(p)!r} does not exist (expected a bag or a t,x,y,z CSV)')
    if p.is_file() and p.suffix.lower() == '.csv':
        return _read_csv(p)
    # lazy: lct_ff.bag.extract loads mcap, yaml at import; only read_rates() needs it
    from lct_ff.bag.extract import load_streams

    # lazy: lct_ff.bag.reader loads mcap, yaml at import; only read_rates() needs it
    from lct_ff.bag.reader import bag_info
    info = bag_info(p)
    if topic not in info.topics:
        raise LctFfError(f'topic {topic!r} is not in {str(p)!r}; it has '
                         f'{sorted(info.topics)}')
    s = load_streams(p, [topic], progress=progress)[topic]
    if s.values.shape[1] != 3:
        raise LctFfError(f'topic {topic!r} is {s.type}, expected geometry_msgs/Vector3Stamped')
    return (s.stamp_ns - s.stamp_ns[0]) * 1e-9 if len(s) else s.stamp_ns * 1e-9, s.values


def run_allan(path, topic: str = '/gyro/rate_raw', *, nominal_rate_hz=None,
              progress: bool = False) -> AllanResult:
    """Read ``path`` and fit (see :func:`lct_ff.core.allan.allan_deviation`)."""
    t, w = read_rates(path, topic, progress)
    return allan_deviation(t, w, nominal_rate_hz=nominal_rate_hz)


def plot_allan(res: AllanResult, path, title: str = '') -> None:
    """Log-log ADEV per axis (deg/h and deg/s), the fitted curve and its N, B, K lines."""
    # lazy: matplotlib is slow to import; only plot_allan() needs it
    import matplotlib
    matplotlib.use('Agg')
    # lazy: matplotlib is slow to import; only plot_allan() needs it
    import matplotlib.pyplot as plt
    deg = 180.0 / math.pi
    tau = res.tau_s
    fine = np.geomspace(tau[0], tau[-1], 200)
    fig, ax = plt.subplots(figsize=(7.5, 5), constrained_layout=True)
    colours = ('tab:red', 'tab:green', 'tab:blue')
    for a, name in enumerate('xyz'):
        c = colours[a]
        ax.loglog(tau, res.adev_rad_s[:, a] * deg, 'o', ms=3, color=c,
                  label=f'{name}: N = {res.arw_rad_per_sqrt_s[a] * deg:.4f} deg/√s, '
                        f'B = {res.bias_instability_rad_s[a] * deg:.2e} deg/s, '
                        f'K = {res.rrw_rad_per_s_sqrt_s[a] * deg:.1e} deg/s/√s')
        ax.loglog(fine, res.model_adev(fine, a) * deg, '-', lw=1, color=c)
        n, b, k = (res.arw_rad_per_sqrt_s[a] * deg, res.bias_instability_rad_s[a] * deg,
                   res.rrw_rad_per_s_sqrt_s[a] * deg)
        if n > 0:
            ax.loglog(fine, n / np.sqrt(fine), ':', lw=0.8, color=c)
        if b > 0:
            ax.loglog(fine, np.full_like(fine, 0.664 * b), '--', lw=0.8, color=c)
        if k > 0:
            ax.loglog(fine, k * np.sqrt(fine / 3.0), '-.', lw=0.8, color=c)
    ax.set_xlabel('averaging time τ, s')
    ax.set_ylabel('Allan deviation σ(τ), deg/s')
    ax.grid(True, which='both', alpha=0.3)
    ax.set_ylim(np.min(res.adev_rad_s) * deg / 3, np.max(res.adev_rad_s) * deg * 2)
    ax.legend(fontsize=7, title='dots: overlapping ADEV; lines: fit; dotted τ^-1/2 (ARW), '
              'dashed floor 0.664 B, dash-dot τ^+1/2 (RRW)', title_fontsize=7)
    ax.set_title(title or f'Allan deviation, {res.n_samples} samples at '
                 f'{res.sample_rate_hz:.4g} Hz', fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
