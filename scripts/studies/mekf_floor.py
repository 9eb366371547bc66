#!/usr/bin/env python3
"""What any causal estimator can reach on the Table 4 bench: the ARW floor, against the MEKF.

Between two ADCS updates nothing but the gyro says how the attitude moved, so the white
rate noise integrated since the last fix is an error no causal estimator removes (a motion
model aside). This script prints, per case and seed, the mean |Euler error| (Table 4's μθ) of:

- ``oracle, fix at t_k``: reset to the *true* attitude at every ADCS stamp, propagated with the
  rate corrected by the *true* bias (no ADCS noise, no latency): the floor of the 1 Hz ADCS
  and the ARW alone;
- ``oracle, causal with latency``: the true attitude at ``t_k − 0.225 s`` (the bench's mean
  ADCS age), used from ``t_k`` on and propagated with the true bias: the floor when the
  ADCS quaternion is 0.225 s old on arrival, as on the bench;
- the same two oracles for the *rate model* (``mekf_rate``: the MEKF with angular-rate states,
  ``q_α`` from the scenario's acceleration statistics, as in Table 4): the filter itself fed
  with the true attitude as a near-exact ADCS (1e-6 deg) at every stamp, or 0.225 s old and
  applied at its validity time, and the rate corrected by the true bias with the bias states
  pinned (initial σ 1e-9 deg/s, no walk). The rate model smooths the gyro against its motion
  model, so its floor is below the raw-gyro one; what it cannot remove is the motion it cannot
  predict over the ADCS age;
- the paper methods and both MEKFs from ``lct_ff.sim.table4.run_table4``.

    .venv/bin/python scripts/study.py mekf_floor [--cases case1 case2] [--seeds 0 1 2 3 4]
        [--psd 1e-6 3e-6 1e-5]   # also mekf_rate on the bench with these q_α (rad²/s³)
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def _oracle_rate_config(cfg):
    """The rate model with q_α from the true motion's statistics (an oracle: this script
    measures floors; the simulation identifies q_α from the gyro record)."""
    from dataclasses import replace

    from lct_ff.sim.scenario import acceleration_statistics
    from lct_ff.sim.table4 import mekf_config_for
    st = acceleration_statistics(cfg.motion(), 0.0, cfg.duration_s)
    return replace(mekf_config_for(cfg.bench), rate_states=True, identify_online=False,
                   angular_accel_psd_rad2_s3=st['angular_accel_psd_rad2_s3'],
                   initial_rate_sigma_rad_s=max(st['accel_rms_rad_s2'], 1e-4))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--cases', nargs='+', default=['case1', 'case2'])
    ap.add_argument('--seeds', type=int, nargs='+', default=[0])
    ap.add_argument('--psd', type=float, nargs='*', default=[],
                    help='also run mekf_rate on the bench inputs with these q_alpha '
                         '(rad^2/s^3) instead of the one from the acceleration statistics')
    args = ap.parse_args(argv)
    from dataclasses import replace

    from lct_ff.core.mekf_batch import mekf_batch
    from lct_ff.core.propagation import euler_step, quaternion_propagation_batch
    from lct_ff.sim.cases import simulate_bench
    from lct_ff.sim.table4 import Table4Config, euler_error_deg, run_table4
    deg = np.pi / 180.0
    for case in args.cases:
        for seed in args.seeds:
            cfg = Table4Config(case=case, seed=seed)
            res = run_table4(cfg)
            rng_bench = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
            rec = simulate_bench(cfg.motion(), cfg.duration_s, cfg.bench, rng_bench,
                                 cfg.temperature)
            w = res.calibration.apply(rec.omega_raw_rad_s) + res.bias_true_rad_s
            dt = cfg.bench.truth_dt_s
            tg, ta = rec.t_gyro_s, rec.t_adcs_s
            qt = rec.q_truth[np.round(tg / dt).astype(np.int64)]
            ev = tg >= cfg.eval_from_s
            q_fix = rec.q_truth[np.round(ta / dt).astype(np.int64)]
            oracle = quaternion_propagation_batch(ta, q_fix, tg, w)
            age = cfg.bench.adcs_latency_s + 0.5 * cfg.bench.adcs_jitter_s
            causal = np.full((tg.size, 4), np.nan)
            for k in range(ta.size):
                t_fix = ta[k] - age
                if t_fix < 0:
                    continue
                end = ta[k + 1] if k + 1 < ta.size else np.inf
                idx = np.nonzero((tg > t_fix) & (tg < end))[0]
                q, t_prev = rec.q_truth[int(round(t_fix / dt))], t_fix
                for i in idx:
                    q = euler_step(q, w[i - 1], tg[i] - t_prev)
                    t_prev = tg[i]
                    if tg[i] >= ta[k]:
                        causal[i] = q
            ok = ev & np.isfinite(causal[:, 0])
            # the rate model with oracle inputs: exact attitude, known bias
            rate_cfg = replace(_oracle_rate_config(cfg),
                               adcs_noise_rad=1e-6 * deg, adcs_latency_jitter_s=0.0,
                               initial_bias_sigma_rad_s=1e-9 * deg,
                               bias_rw_rad_per_s_sqrt_s=0.0)
            r_fix = mekf_batch(tg, w, ta, q_fix, replace(rate_cfg, adcs_latency_s=0.0)).q
            k_old = np.clip(np.round((ta - age) / dt).astype(np.int64), 0, None)
            r_lat = mekf_batch(tg, w, ta, rec.q_truth[k_old],
                               replace(rate_cfg, adcs_latency_s=age)).q
            okr = ev & np.isfinite(r_fix[:, 0]) & np.isfinite(r_lat[:, 0])
            print(f'{case} seed {seed}: oracle fix at t_k '
                  f'{euler_error_deg(oracle[ev], qt[ev]).mean():.5f}, oracle causal with '
                  f'{age:.3f} s latency {euler_error_deg(causal[ok], qt[ok]).mean():.5f}; '
                  f'rate model: oracle fix at t_k '
                  f'{euler_error_deg(r_fix[okr], qt[okr]).mean():.5f}, oracle with '
                  f'{age:.3f} s latency {euler_error_deg(r_lat[okr], qt[okr]).mean():.5f}; '
                  + ', '.join(f'{m} {v["mean_deg"]:.5f}' for m, v in res.methods.items()),
                  flush=True)
            w_cal = res.calibration.apply(rec.omega_raw_rad_s)
            bench_cfg = _oracle_rate_config(cfg)
            for psd in args.psd:
                q = mekf_batch(tg, w_cal, ta, rec.q_adcs,
                               replace(bench_cfg, angular_accel_psd_rad2_s3=psd)).q
                print(f'  {case} seed {seed}: mekf_rate with q_alpha {psd:.2e} '
                      f'(statistics: {bench_cfg.angular_accel_psd_rad2_s3:.2e}) '
                      f'{euler_error_deg(q[ev], qt[ev]).mean():.5f}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
