"""Cost per gyro sample of the estimators the ``attitude_propagator`` runs, at 200 Hz and
1 kHz, as ratios to ``quaternion`` in the same run (the node adds its message handling, the
same for every method: ``scripts/benchmark.py latency --methods ...`` times the whole node).

Each estimator object is driven exactly as the node drives it (``propagate`` per sample,
``update`` per 1 Hz ADCS attitude) on the Case 2 kind of motion with the paper's gyro noise;
the harmonic filter searches its 32 s window for lines at every update (the line search is
part of its cost). Prints CPU µs per sample (process time, so that other processes on a
loaded host slow it less than wall time), the ratio to quaternion, and the load average.

    .venv/bin/python scripts/benchmark.py estimators --duration 60 --repeat 3
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..'))

DEG = np.pi / 180.0
METHODS = ('quaternion', 'linear', 'mekf', 'mekf_rate', 'mekf_harmonic', 'auto')


def _record(rate_hz: float, duration_s: float):
    from lct_ff.core.quaternion import quat_from_rotvec, quat_multiply
    from lct_ff.sim.truth import integrate_attitude
    rng = np.random.default_rng(0)
    n = int(duration_s * rate_hz) + 1
    t = np.arange(n) / rate_hz
    w = DEG * (0.05 * np.sin(2 * np.pi * 0.35 * t[:, None] + np.array([0.0, 1.0, 2.0]))
               + 0.04 * np.sin(2 * np.pi * 0.55 * t[:, None] + np.array([2.0, 0.5, 4.0])))
    q = integrate_attitude(t, w, q0=np.array([0, 0, 0, 1.0]))
    meas = w + rng.normal(0, 0.02 * DEG * np.sqrt(rate_hz), (n, 3))
    ta = np.arange(1.0, duration_s, 1.0)
    k = np.round(ta * rate_hz).astype(int)
    qa = quat_multiply(quat_from_rotvec(rng.normal(0, 0.0005 * DEG, (ta.size, 3))), q[k])
    return t, meas, ta, qa


def _estimator(method: str):
    from lct_ff.core.auto import AutoEstimator
    from lct_ff.core.mekf import Mekf
    from lct_ff.core.mekf_config import config_from_parameters
    from lct_ff.core.propagation import LinearExtrapolator, QuaternionPropagator
    if method == 'quaternion':
        return QuaternionPropagator()
    if method == 'linear':
        return LinearExtrapolator()
    cfg = config_from_parameters({'method': 'mekf_harmonic' if method == 'auto' else method})
    return AutoEstimator(cfg) if method == 'auto' else Mekf(cfg)


def _time(method: str, rec) -> float:
    t, w, ta, qa = rec
    e = _estimator(method)
    tl, wl = t.tolist(), [tuple(r) for r in w.tolist()]
    k = 0
    t0 = time.process_time()
    for i in range(len(tl)):
        while k < ta.size and ta[k] <= tl[i]:
            if method in ('quaternion', 'linear'):
                e.reset(ta[k], qa[k])
            else:
                e.update(ta[k], qa[k])
            k += 1
        if method == 'linear':
            if e.ready:
                e.estimate(tl[i])
        else:
            e.propagate(tl[i], wl[i])
    return (time.process_time() - t0) / len(tl) * 1e6


def main(argv=None) -> int:
    from tqdm import tqdm
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--rates', type=float, nargs='+', default=[200.0, 1000.0])
    p.add_argument('--duration', type=float, default=60.0, help='record length (s)')
    p.add_argument('--repeat', type=int, default=3, help='best of this many runs')
    p.add_argument('--methods', nargs='+', default=list(METHODS))
    a = p.parse_args(argv)
    print(f'load average before: {open("/proc/loadavg").read().strip()}')
    for rate in a.rates:
        rec = _record(rate, a.duration)
        best = {m: min(_time(m, rec) for _ in range(a.repeat))
                for m in tqdm(a.methods, desc=f'{rate:g} Hz', leave=False)}
        base = best.get('quaternion', np.nan)
        print(f'{rate:g} Hz, {a.duration:g} s record, best of {a.repeat}:')
        for m in a.methods:
            print(f'  {m:14s} {best[m]:8.1f} us/sample  {best[m] / base:6.2f} x quaternion  '
                  f'({best[m] * rate / 1e4:5.1f} % of one core)')
    print(f'load average after: {open("/proc/loadavg").read().strip()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
