#!/usr/bin/env python3
"""Numbers and figures of docs/calibration.md (static fit, Table 3, Fig 6, Table 4).

    .venv/bin/python scripts/study.py calibration_figures [--seeds 8] [--outdir docs/img]

Prints every table quoted in docs/calibration.md and writes four PNGs:
static_recovery.png, table3_mounting.png, fig6_temperature_drift.png, table4.png.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.env import apply_safe_defaults  # noqa: E402

apply_safe_defaults()

import matplotlib  # noqa: E402

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lct_ff.core.calibration import DEG, paper_eq23  # noqa: E402
from lct_ff.core.mounting import angle_errors_deg, reconstruct_mounting  # noqa: E402
from lct_ff.env import progress_bar as tqdm  # noqa: E402  (a bar only on a terminal)
from lct_ff.sim.cases import (  # noqa: E402
    BenchConfig,
    mounting_record,
    static_calibration_run,
    temperature_drift_run,
)
from lct_ff.sim.table4 import METHODS, PAPER_TABLE4, Table4Config, run_table4  # noqa: E402
from lct_ff.sim.turntable import TurntableProfile  # noqa: E402

TABLE3 = np.array([30.0, 75.0, 130.0])


def static_recovery(seeds: int, outdir: Path) -> None:
    truth = paper_eq23()
    holds = (10.0, 15.0, 20.0, 40.0)
    rows = []
    for hold in tqdm(holds, desc='static fit vs record length'):
        prof = TurntableProfile(hold_s=hold)
        ec, eb, sc, sb = [], [], [], []
        for s in range(seeds):
            r = static_calibration_run(BenchConfig(), np.random.default_rng(100 + s), prof)
            ec.append(np.abs(r.calibration.C - truth.C).max())
            eb.append(np.abs(r.calibration.b_rad_s - truth.b_rad_s).max() / DEG)
            sc.append(r.sigma_C.max())
            sb.append(r.sigma_b_rad_s.max() / DEG)
        rows.append((hold, prof.duration_s, np.sqrt(np.mean(np.square(ec))), np.mean(sc),
                     np.sqrt(np.mean(np.square(eb))), np.mean(sb)))
    print('\n## Static calibration: Eq 23 unit through the IAM-20380 model, paper noise, '
          f'{seeds} seeds')
    print('| hold (s) | record (s) | RMS of max|dC| | reported sigma C | RMS of max|db| (deg/s) '
          '| reported sigma b (deg/s) |')
    print('|---|---|---|---|---|---|')
    for h, d, ec, sc, eb, sb in rows:
        print(f'| {h:g} | {d:.0f} | {ec:.2e} | {sc:.2e} | {eb:.2e} | {sb:.2e} |')
    rows = np.array(rows)
    fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
    ax.loglog(rows[:, 1], rows[:, 2], 'o-', label='max |ΔC| (RMS over seeds)')
    ax.loglog(rows[:, 1], rows[:, 4] * DEG * 100, 's-', label='max |Δb| (rad/s ×100)')
    ax.loglog(rows[:, 1], rows[0, 2] * np.sqrt(rows[0, 1] / rows[:, 1]), 'k:',
              label='∝ 1/√T')
    ax.set_xlabel('turntable record length (s)')
    ax.set_ylabel('recovery error')
    ax.set_title('Static calibration (Eq 2) recovery of Eq 23, paper noise')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(outdir / 'static_recovery.png', dpi=110)
    plt.close(fig)


def table3(seeds: int, outdir: Path) -> None:
    print('\n## Table 3: reconstruction of (30, 75, 130) deg')
    for motion in ('swept', 'turntable'):
        kw = {}
        if motion == 'turntable':
            prof = TurntableProfile(axes=(0, 1))
            kw = {'motion': prof, 'duration_s': prof.duration_s}
        f, g = mounting_record(TABLE3, noise_scale=0.0, **kw)
        err = angle_errors_deg(reconstruct_mounting(f, g).angles_deg, TABLE3) * 1e3
        print(f'noise-free, 16-bit quantisation, {motion} motion: errors (mdeg) '
              + ', '.join(f'{e:+.3f}' for e in err))
    scales = (0.25, 0.5, 1.0, 2.0)
    lengths = (90.0, 180.0, 360.0, 720.0)
    rms = np.zeros((len(scales), len(lengths), 3))
    jobs = [(i, j) for i in range(len(scales)) for j in range(len(lengths))]
    for i, j in tqdm(jobs, desc='Table 3 noise x length'):
        e = []
        for s in range(seeds):
            f, g = mounting_record(TABLE3, duration_s=lengths[j], noise_scale=scales[i],
                                   rng=np.random.default_rng(1000 * i + 10 * j + s))
            e.append(angle_errors_deg(reconstruct_mounting(f, g).angles_deg, TABLE3))
        rms[i, j] = np.sqrt(np.mean(np.square(e), axis=0)) * 1e3
    print(f'RMS error (mdeg) over {seeds} seeds, swept motion; noise as a multiple of the '
          "paper's 0.02 dps/sqrt(Hz)")
    print('| noise | record (s) | alpha | beta | gamma |')
    print('|---|---|---|---|---|')
    for i, sc in enumerate(scales):
        for j, ln in enumerate(lengths):
            print(f'| {sc:g}x | {ln:g} | {rms[i, j, 0]:.1f} | {rms[i, j, 1]:.1f} | '
                  f'{rms[i, j, 2]:.1f} |')
    # gimbal amplification: same noise, beta = 0 instead of 75
    e0, e75 = [], []
    for s in range(seeds):
        for ang, store in (((30.0, 0.0, 130.0), e0), (TABLE3, e75)):
            f, g = mounting_record(ang, noise_scale=1.0, rng=np.random.default_rng(77 + s))
            store.append(angle_errors_deg(reconstruct_mounting(f, g).angles_deg, ang))
    amp = np.sqrt(np.mean(np.square(e75), 0)) / np.sqrt(np.mean(np.square(e0), 0))
    print(f'beta = 75 vs beta = 0 (paper noise, 180 s): RMS error ratio alpha {amp[0]:.2f}, '
          f'beta {amp[1]:.2f}, gamma {amp[2]:.2f} (1/cos 75 = {1 / np.cos(np.radians(75)):.2f})')
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    j180 = lengths.index(180.0)
    for k, name in enumerate(('α', 'β', 'γ')):
        axes[0].loglog(scales, rms[:, j180, k], 'o-', label=name)
        axes[1].loglog(lengths, rms[scales.index(1.0), :, k], 'o-', label=name)
    axes[0].set_xlabel("noise / paper's 0.02 dps/√Hz (180 s record)")
    axes[1].set_xlabel('record length (s), paper noise')
    for ax in axes:
        ax.axhline(15.0, color='k', ls=':', lw=1, label='15 mdeg (Table 3)')
        ax.set_ylabel('RMS angle error (mdeg)')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle('Table 3 reconstruction error, angles (30, 75, 130) deg')
    fig.savefig(outdir / 'table3_mounting.png', dpi=110)
    plt.close(fig)


def fig6(outdir: Path) -> None:
    run = temperature_drift_run(seed=0)
    s = run.summary()
    print('\n## Fig 6: heat gun to ~50 degC and cool-down, platform still (seed 0)')
    print(', '.join(f'{k} = {v:.4f}' for k, v in s.items()))
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
    axes[0].plot(run.t_s, run.temperature_c, 'k')
    axes[0].set_ylabel('gyro temperature, °C')
    for k in range(3):
        axes[1].plot(run.t_s, run.bias_true_rad_s[:, k] / DEG, color=f'C{k}', lw=1,
                     label=f'true {"xyz"[k]}')
        axes[1].plot(run.t_s, run.bias_est_rad_s[:, k] / DEG, color=f'C{k}', lw=0.6, ls='--',
                     label=f'online {"xyz"[k]}')
    axes[1].set_ylabel('bias to add, deg/s')
    axes[1].legend(fontsize=7, ncol=3)
    axes[2].plot(run.t_s, np.linalg.norm(run.rate_static_rad_s, axis=1) / DEG, 'C3', lw=0.8,
                 label='static calibration only')
    axes[2].plot(run.t_s, np.linalg.norm(run.rate_online_rad_s, axis=1) / DEG, 'C0', lw=0.8,
                 label='static + online bias')
    axes[2].set_ylabel('|1 s mean rate|, deg/s')
    axes[2].set_xlabel('time, s')
    axes[2].legend(fontsize=8)
    fig.suptitle('Fig 6 in simulation: online bias during a temperature cycle')
    fig.savefig(outdir / 'fig6_temperature_drift.png', dpi=110)
    plt.close(fig)


def table4(seeds: int, outdir: Path) -> None:
    print(f'\n## Table 4 (simulation, seeds 0..{seeds - 1}; mean over seeds, spread = '
          'min..max of mu)')
    data = {}
    for case in ('case1', 'case2'):
        runs = [run_table4(Table4Config(case=case, seed=s))
                for s in tqdm(range(seeds), desc=f'Table 4 {case}')]
        mu = np.array([[r.methods[m]['mean_deg'] for m in METHODS] for r in runs])
        sd = np.array([[r.methods[m]['std_deg'] for m in METHODS] for r in runs])
        data[case] = (mu, sd)
        acc = np.mean([r.accepted['quaternion_online_limited'] for r in runs])
        print(f'\n{case}: online-limited accepted {acc:.0f} of '
              f'{runs[0].accepted["quaternion_online"]} updates')
        print('| method | mu_theta (deg) | sigma_theta (deg) | mu spread | paper HIL mu / sigma |')
        print('|---|---|---|---|---|')
        for k, m in enumerate(METHODS):
            p = PAPER_TABLE4[case].get(m)
            ptxt = f'{p[0]:.4f} / {p[1]:.4f}' if p else '-'
            print(f'| {m} | {mu[:, k].mean():.5f} | {sd[:, k].mean():.5f} | '
                  f'{mu[:, k].min():.5f}..{mu[:, k].max():.5f} | {ptxt} |')
        if case == 'case1':
            r = mu[:, 2] / mu[:, 0]
            print(f'online / linear: {r.min():.3f}..{r.max():.3f}; online / static: '
                  f'{(mu[:, 2] / mu[:, 1]).max():.3f} max')
        else:
            print(f'limited / linear: {(mu[:, 3] / mu[:, 0]).min():.3f}..'
                  f'{(mu[:, 3] / mu[:, 0]).max():.3f}; limited / online: '
                  f'{(mu[:, 3] / mu[:, 2]).min():.4f}..{(mu[:, 3] / mu[:, 2]).max():.4f}')
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    x = np.arange(len(METHODS))
    for ax, case in zip(axes, ('case1', 'case2')):
        mu, sd = data[case]
        ax.bar(x - 0.2, mu.mean(0), 0.4, yerr=sd.mean(0), capsize=3, label='simulation μθ ± σθ')
        paper = PAPER_TABLE4[case]
        ax.bar(x + 0.2, [paper.get(m, (np.nan,))[0] for m in METHODS], 0.4, color='C1',
               alpha=0.6, label='paper HIL μθ')
        ax.set_xticks(x, ['linear', 'static', 'online', 'online-lim.'])
        ax.set_yscale('log')
        ax.set_ylabel('|Euler error|, deg')
        ax.set_title(f'Table 4 {case}')
        ax.legend(fontsize=8)
    fig.savefig(outdir / 'table4.png', dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seeds', type=int, default=8)
    ap.add_argument('--outdir', default='docs/img')
    args = ap.parse_args(argv)
    out = Path(args.outdir)
    out.mkdir(parents=True, exist_ok=True)
    static_recovery(args.seeds, out)
    table3(2 * args.seeds, out)
    fig6(out)
    table4(min(args.seeds, 5), out)
    print(f'\nwrote {out}/static_recovery.png, table3_mounting.png, fig6_temperature_drift.png, '
          'table4.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
