#!/usr/bin/env python3
"""Per-sample cost of the MEKF against the paper's quaternion propagation (same process).

What the attitude_propagator node adds per gyro sample when ``method: mekf``: CPU time of
``Mekf.propagate`` (attitude, 6x6 covariance) and of the reference-axes covariance for the
``/lct/attitude_covariance`` message, of ``method: mekf_rate`` (9 states, a gyro update per
sample) and of ``method: mekf_harmonic`` (18 states, its default 0.25-0.7 Hz band and 16 s
window: the frequencies are identified at every update from 16 s on, which counts in the update
cost), against ``QuaternionPropagator.propagate``, and the cost
of one ADCS update that re-propagates ``--latency`` s of samples at ``--rate-hz``. CPU time
(``process_time``) and the ratio are the figures that hold on a busy machine.

    .venv/bin/python scripts/benchmark.py mekf [--rate-hz 1000] [--seconds 20] [--latency 0.2]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import statistics
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rate-hz', type=float, default=1000.0)
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--latency', type=float, default=0.2)
    ap.add_argument('--repeat', type=int, default=3)
    args = ap.parse_args(argv)
    from lct_ff.core.mekf import Mekf, covariance_in_reference_axes
    from lct_ff.core.mekf_config import MekfConfig
    from lct_ff.core.propagation import QuaternionPropagator
    fs = args.rate_hz
    n = int(args.seconds * fs)
    rng = np.random.default_rng(0)
    w = 0.01 + rng.normal(0, 0.005, (n, 3))
    t = np.arange(n) / fs
    print(f'load average at start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs); '
          f'{n} samples at {fs:g} Hz, ADCS at 1 Hz, MEKF latency {args.latency:g} s')
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    res = {'quaternion': [], 'mekf': [], 'mekf+cov': [], 'mekf_rate': [], 'mekf_harmonic': []}
    upd = {'mekf': [], 'mekf_rate': [], 'mekf_harmonic': []}
    for _ in range(args.repeat):
        qp = QuaternionPropagator()
        qp.reset(0.0, q0)
        c0 = time.process_time()
        for i in range(n):
            if i and i % int(fs) == 0:
                qp.reset(t[i], q0)
            qp.propagate(t[i], w[i])
        res['quaternion'].append((time.process_time() - c0) / n * 1e6)
        for key in ('mekf', 'mekf+cov', 'mekf_rate', 'mekf_harmonic'):
            f = Mekf(MekfConfig(adcs_latency_s=args.latency,
                                rate_states=key in ('mekf_rate', 'mekf_harmonic'),
                                rate_model='harmonic' if key == 'mekf_harmonic' else
                                'random_walk', angular_accel_psd_rad2_s3=3.5e-6))
            lag = int(round(args.latency * fs))
            c0 = time.process_time()
            u = 0.0
            for i in range(n):
                if i % int(fs) == lag:             # the update of the last full second arrives
                    cu = time.process_time()
                    f.update(t[i], q0)
                    u += time.process_time() - cu
                q = f.propagate(t[i], w[i])
                if key == 'mekf+cov' and q is not None:
                    covariance_in_reference_axes(q, f.attitude_covariance_rad2)
            total = time.process_time() - c0
            res[key].append((total - u) / n * 1e6)
            if key in upd:
                upd[key].append(u / max(1, f.updates) * 1e3)
    for k, v in res.items():
        print(f'{k:12s} per sample: CPU best {min(v):6.1f} us, median {statistics.median(v):6.1f} '
              f'us (x{statistics.median(v) / statistics.median(res["quaternion"]):.1f} '
              f'quaternion)')
    for key, v in upd.items():
        print(f'{key}: one ADCS update re-propagating {args.latency:g} s '
              f'({int(args.latency * fs)} samples): CPU median {statistics.median(v):.2f} ms')
    extra = statistics.median(res['mekf+cov']) - statistics.median(res['quaternion'])
    print(f'mekf: extra CPU at {fs:g} Hz: {extra * fs / 1e4:.1f} % of one core '
          f'(+ {statistics.median(upd["mekf"]) / 10:.2f} % for the updates)')
    print(f'load average at end: {os.getloadavg()[0]:.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
