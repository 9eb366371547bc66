"""The as-built plant's figures from the bench's offline twin: FOV curve, error budget, mutations.

The default bench (config/bench.yaml and its calibration file) through the offline twin
(lct_ff.bench.pointing.offline_twin: the same scenario, seed and rates as the nodes, the
commander's chain, the as-built optical plant of config/plant.yaml), commands applied 2 ms
after their stamp. Prints

- the in-FOV fraction with and without the feed-forward for QPD FOV half-angles of 10 to
  100 mdeg (the paper does not give its QPD's FOV), and writes the curve as a PNG with the
  paper's 63.3 % marked;
- the residual's error budget with the bench's calibration, and without any calibration (the
  commander on the nominal axis map, the calibrator on the identity);
- the mutation table: each mutation of the commander's side and its residual against the
  default (test/test_mutations.py asserts >= 1.5x).

    .venv/bin/python scripts/study.py plant_report --plot docs/img/fov_curve.png
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from lct_ff.bench.twin import bench_parameters, commander_mutations, offline_twin  # noqa: E402
from lct_ff.sim.hil_experiment import FOV_CURVE_MDEG  # noqa: E402

PAPER_IN_FOV = 0.633


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--config', type=Path, default=None)
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--latency-ms', type=float, default=2.0)
    ap.add_argument('--plot', type=Path, default=None)
    ap.add_argument('--json', type=Path, default=None)
    args = ap.parse_args(argv)
    lat = args.latency_ms * 1e-3
    params = bench_parameters(args.config)
    on = offline_twin(params, args.duration, lat, budget=True, residuals=True)
    off = offline_twin(params, args.duration, lat, compensate=False, residuals=True)
    print(f'offline twin, {args.duration:g} s, commands {args.latency_ms:g} ms after their '
          f'stamp: residual RMS {on["residual_rms_urad"]} µrad with the feed-forward, '
          f'{off["residual_rms_urad"]} µrad without')
    print('in FOV (%) by FOV half-angle (mdeg): '
          + ' '.join(f'{a:5g}' for a in FOV_CURVE_MDEG))
    print('  feed-forward on                    ' + ' '.join(
        f'{100 * v:5.1f}' for v in on['fov_curve']))
    print('  feed-forward off                   ' + ' '.join(
        f'{100 * v:5.1f}' for v in off['fov_curve']))
    uncal = offline_twin(bench_parameters(args.config, {'bench': {'calibration_file': ''}}),
                         args.duration, lat, budget=True)
    for name, b in (('with the bench calibration', on['budget']),
                    ('without calibration (nominal axis map, identity C)', uncal['budget'])):
        print(f'error budget {name}: residual RMS {b["residual_rms_urad"]} µrad')
        print('  without each source: ' + json.dumps(b['without_urad']))
        print('  quadrature share:    ' + json.dumps(b['share_urad']))
        print('  each source alone:   ' + json.dumps(b['alone_urad']))
    rows = []
    base = on['residual_rms_urad']
    for name, overrides in commander_mutations(params).items():
        p = bench_parameters(args.config)
        p['fsm_commander'].update(overrides)
        m = offline_twin(p, args.duration, lat)
        rows.append((name, m['residual_rms_urad'], m['in_fov_fraction']))
    print(f'mutation table (default: {base} µrad, in FOV {100 * on["in_fov_fraction"]:.1f} %):')
    for name, rms, fov in rows:
        print(f'  {name:36s} {rms:8.1f} µrad  {rms / base:5.2f}x  in FOV {100 * fov:5.1f} %')
    if args.json:
        args.json.write_text(json.dumps({
            'fov_curve': {'half_angle_mdeg': list(FOV_CURVE_MDEG), 'ff_on': on['fov_curve'],
                          'ff_off': off['fov_curve']},
            'budget': on['budget'], 'budget_uncalibrated': uncal['budget'],
            'mutations': [{'mutation': n, 'residual_rms_urad': r, 'ratio': r / base,
                           'in_fov_fraction': f} for n, r, f in rows]}, indent=1))
    if args.plot:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4.2))
        x = np.asarray(FOV_CURVE_MDEG)
        ax.plot(x, 100 * np.asarray(on['fov_curve']), 'o-', label='feed-forward on')
        ax.plot(x, 100 * np.asarray(off['fov_curve']), 's--', label='feed-forward off')
        ax.axhline(100 * PAPER_IN_FOV, color='k', lw=0.8, ls=':')
        ax.text(x[-1], 100 * PAPER_IN_FOV + 1.5, "paper's HIL: 63.3 % (QPD FOV not given)",
                ha='right', fontsize=8)
        ax.set_xlabel('QPD FOV half-angle, ex-aperture (mdeg)')
        ax.set_ylabel('time in FOV (%)')
        ax.set_ylim(0, 102)
        ax.set_title('In-FOV fraction against the QPD FOV (bench offline twin, as-built plant)',
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc='lower right')
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=120)
        print(f'wrote {args.plot}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
