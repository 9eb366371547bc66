"""Fig 7 analogue: spot offset on the QPD and in-FOV over time, with and without feed-forward.

The default bench scenario (config/bench.yaml: the Section IV.C HIL manoeuvres) through the
bench's offline twin (lct_ff.sim.offline.offline_pipeline: the same scenario, seed and rates as
the nodes) and the optical head model (lct_ff.sim.hil_experiment.pointing_offline), commands
applied at zero latency. Prints the pointing figures and writes the PNG.

    .venv/bin/python scripts/study.py pointing_figure --duration 30 \
        --plot docs/img/pointing_hil.png
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.bench.config import config_dir  # noqa: E402
from lct_ff.bench.pointing import WINDOW_START_S, head_configs  # noqa: E402
from lct_ff.bench.twin import bench_parameters  # noqa: E402
from lct_ff.sim.hil_experiment import pointing_metrics, pointing_offline  # noqa: E402
from lct_ff.sim.offline import offline_pipeline  # noqa: E402
from lct_ff.sim.optical_head import qpd_noise_at  # noqa: E402
from lct_ff.sim.scenario import scenario_motion  # noqa: E402
from lct_ff.sim.truth import truth_from_motion  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--config', type=Path, default=config_dir() / 'bench.yaml')
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--plot', type=Path, default=None)
    args = ap.parse_args(argv)
    params = bench_parameters(args.config)        # with the bench's calibration file
    params.pop('bench')
    off = offline_pipeline(params, [0.0, args.duration])
    t = np.asarray(off['t_ns']) * 1e-9
    gyro = params['gyro_driver']
    period = 1.0 / float(gyro['rate_hz'])
    truth = truth_from_motion(scenario_motion(gyro['scenario'], gyro.get('scenario_file', '')),
                              args.duration + 1.0, period)
    k = np.rint(t / period).astype(np.int64)
    fsm, head = head_configs(params)
    noise = qpd_noise_at(int(params['optical_head'].get('seed', 1)), k)
    runs = {}
    for comp in (True, False):
        runs[comp] = pointing_offline(t, off['q'], truth.q[k], fsm=fsm, head=head,
                                      compensate=comp, noise=noise)
        m = pointing_metrics(runs[comp], (WINDOW_START_S, args.duration))
        print(f'feed-forward {"on " if comp else "off"}: residual RMS '
              f'{m["residual_rms_urad"]:.1f} urad, p95 {m["residual_p95_urad"]:.1f} urad, '
              f'in FOV {100 * m["in_fov_fraction"]:.1f} %')
    if args.plot:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
        fov = np.degrees(head.fov_half_angle_rad) * 1e3
        radius = np.degrees(head.tracking_radius_rad) * 1e3
        for comp, color, label in ((True, 'C0', 'feed-forward on'),
                                   (False, 'C3', 'feed-forward off')):
            r = runs[comp]
            ax[0].plot(t, np.degrees(r['residual_rad']) * 1e3, color=color, lw=0.8,
                       label=label)
            ax[1].plot(t, r['sum_signal'], color=color, lw=0.6, label=label)
            ax[2].step(t, r['in_fov'] + (0.0 if comp else -1.2), color=color, lw=0.8,
                       where='post', label=label)
        ax[0].axhline(radius, color='k', ls='--', lw=0.8,
                      label=f'tracking radius {radius:.1f} mdeg')
        ax[0].axhline(fov, color='k', ls=':', lw=0.8, label=f'QPD FOV {fov:.0f} mdeg')
        ax[0].set_yscale('log')
        ax[0].set_ylim(1e-1, 2e3)
        ax[0].set_ylabel('spot offset, mdeg')
        ax[0].legend(fontsize=8, loc='lower right', ncol=2)
        ax[1].axhline(head.tracking_threshold, color='k', ls='--', lw=0.8,
                      label='tracking threshold')
        ax[1].set_ylabel('QPD sum (normalised)')
        ax[1].legend(fontsize=8, loc='upper right')
        ax[2].set_yticks([-1.2, -0.2, 0, 1])
        ax[2].set_yticklabels(['off: out', 'off: in', 'on: out', 'on: in'])
        ax[2].set_ylabel('in FOV')
        ax[2].set_xlabel('time from the epoch, s')
        fig.suptitle('HIL manoeuvre (Section IV.C, within 1°, ≤ 0.1°/s, ≤ 0.4°/s²): '
                     'spot on the QPD (offline model of the default bench)', fontsize=10)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f'figure written to {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
