"""``lct-ff allan BAG|CSV``: Allan deviation of a static gyro recording and its noise terms.

Prints the fitted angle random walk, bias instability and rate random walk per axis and a YAML
block the gyro model (``GyroModelConfig``), the MEKF and the calibrator's gate can load;
``--json`` writes the numbers (keys ``arw_rad_per_sqrt_s``, ``bias_instability_rad_s``,
``rrw_rad_per_s_sqrt_s``, each a list of three axes), ``--plot`` the log-log figure.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
import sys


def _run(args) -> int:
    # lazy: lct_ff.bag.allan loads numpy at import; only _run() needs it
    from lct_ff.bag.allan import plot_allan, run_allan
    res = run_allan(args.input, args.topic, nominal_rate_hz=args.rate_hz,
                    progress=sys.stderr.isatty())
    for w in res.warnings:
        print(f'lct-ff allan: warning: {w}', file=sys.stderr)
    deg = 180.0 / math.pi
    print(f'{args.input}: {res.n_samples} samples at {res.sample_rate_hz:.6g} Hz '
          f'({res.n_samples / res.sample_rate_hz:.1f} s), {res.tau_s.size} tau values '
          f'{res.tau_s[0]:.3g}-{res.tau_s[-1]:.3g} s')
    print(f'  {"axis":4} {"ARW deg/sqrt(s)":>16} {"ARW deg/sqrt(h)":>16} {"B deg/s":>11} '
          f'{"B deg/h":>9} {"RRW deg/s/sqrt(s)":>18} {"min ADEV deg/s":>15} {"at tau s":>9}')
    for a, name in enumerate('xyz'):
        n, b = res.arw_rad_per_sqrt_s[a] * deg, res.bias_instability_rad_s[a] * deg
        print(f'  {name:4} {n:16.5f} {n * 60:16.4f} {b:11.3e} {b * 3600:9.3f} '
              f'{res.rrw_rad_per_s_sqrt_s[a] * deg:18.3e} {res.adev_min_rad_s[a] * deg:15.3e} '
              f'{res.tau_min_s[a]:9.3g}')
    print(res.yaml_block(), end='')
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_json_dict(), indent=2) + '\n')
        print(f'wrote {args.json}')
    if args.plot:
        plot_allan(res, args.plot, title=f'Allan deviation of {Path(args.input).name}')
        print(f'wrote {args.plot}')
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'allan', help='Allan deviation of a static gyro recording (ARW, bias instability, RRW)',
        description='Overlapping Allan deviation per axis (allantools) of a static recording '
                    'and the IEEE 952 fit of quantisation, angle random walk, bias instability '
                    'and rate random walk. Fewer than 100 samples or stamps that do not '
                    'increase are an error; gaps are a stated warning.')
    p.add_argument('input', metavar='BAG|CSV',
                   help='a rosbag2 directory or .mcap file, or a CSV with the header t,x,y,z '
                        '(s, rad/s)')
    p.add_argument('--topic', default='/gyro/rate_raw',
                   help='Vector3Stamped topic of the bag (default: /gyro/rate_raw)')
    p.add_argument('--rate-hz', type=float, default=None,
                   help='nominal sample rate: warn when the recording is 5 %% off it')
    p.add_argument('--plot', metavar='OUT.png', help='write the log-log figure')
    p.add_argument('--json', metavar='OUT.json', help='write the fitted terms as JSON')
    p.set_defaults(func=_run)
