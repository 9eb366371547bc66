"""``lct-ff calibrate``: static gyro calibration (Eq 1-2) and mounting reconstruction (Eq 24-26).

- ``lct-ff calibrate static --input FILE --output calib.yaml``: least-squares fit of the twelve
  Eq 2 parameters. ``FILE`` is a CSV with header ``t,ref_x,ref_y,ref_z,meas_x,meas_y,meas_z``
  (s, rad/s; reference = ADCS / hexapod / turntable, meas = raw gyro) or an MCAP bag (file or
  rosbag2 directory): raw rates from ``/gyro/rate_raw``, reference rates from the attitude
  increments of ``/truth/attitude`` interpolated to the gyro stamps. Prints the fit, residuals
  and 1-σ uncertainties; the YAML is the ``gyro_calibrator`` node's parameter file.
- ``lct-ff calibrate mounting --input FILE [--json OUT]``: CSV header
  ``t,fsm_x,fsm_y,gyro_x,gyro_y,gyro_z`` (s, rad/s); prints ``R_est``, the completed rotation and
  the angles ``R = Rx(α) Ry(β) Rz(γ)``.

Lines starting with ``#`` in a CSV are ignored; columns may come in any order.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from lct_ff.errors import LctFfError

STATIC_COLUMNS = ('t', 'ref_x', 'ref_y', 'ref_z', 'meas_x', 'meas_y', 'meas_z')
MOUNTING_COLUMNS = ('t', 'fsm_x', 'fsm_y', 'gyro_x', 'gyro_y', 'gyro_z')


def read_csv_columns(path, columns) -> dict[str, np.ndarray]:
    """The named float columns of a CSV with a header; refuses missing columns / bad values."""
    p = Path(path)
    if not p.is_file():
        raise LctFfError(f'input {str(p)!r} does not exist')
    lines = [ln for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith('#')]
    reader = csv.reader(lines)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise LctFfError(f'{p}: empty file') from None
    missing = [c for c in columns if c not in header]
    if missing:
        raise LctFfError(f'{p}: header must contain {",".join(columns)}; missing {missing} '
                         f'(got {header})')
    idx = [header.index(c) for c in columns]
    rows = []
    for lineno, row in enumerate(reader, start=2):
        try:
            rows.append([float(row[i]) for i in idx])
        except (ValueError, IndexError):
            raise LctFfError(f'{p}: line {lineno}: expected {len(header)} numbers, got '
                             f'{row!r}') from None
    data = np.array(rows, dtype=float).reshape(-1, len(columns))
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0][0]) + 2
        raise LctFfError(f'{p}: non-finite value on data row {bad}')
    return {c: data[:, i] for i, c in enumerate(columns)}


def _is_bag(path: Path) -> bool:
    return path.is_dir() or path.suffix == '.mcap'


def read_static_bag(path, gyro_topic='/gyro/rate_raw', truth_topic='/truth/attitude'):
    """``(t_s, omega_ref_rad_s, omega_meas_rad_s)`` from a bag (see module docstring)."""
    from lct_ff.bag.reader import iter_decoded
    from lct_ff.core.online_bias import adcs_interval_rates
    from lct_ff.nodes.convert import quaternion_batch, vector3_batch
    gyro, truth = [], []
    for raw, msg in iter_decoded(path, topics=[gyro_topic, truth_topic]):
        (gyro if raw.topic == gyro_topic else truth).append(msg)
    if len(gyro) < 20 or len(truth) < 2:
        raise LctFfError(f'{path}: need {gyro_topic} (got {len(gyro)} messages) and '
                         f'{truth_topic} (got {len(truth)})')
    tg_ns, wg = vector3_batch(gyro)
    tq_ns, q = quaternion_batch(truth)
    order = np.argsort(tq_ns, kind='stable')
    t0 = min(int(tg_ns.min()), int(tq_ns.min()))
    tq = (tq_ns[order] - t0) * 1e-9
    keep = np.concatenate([[True], np.diff(tq) > 0])
    tq, q = tq[keep], q[order][keep]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    # mean body rate of each truth increment, attributed to the increment's midpoint
    w_ref = adcs_interval_rates(tq, q)
    t_mid = 0.5 * (tq[1:] + tq[:-1])
    tg = (tg_ns - t0) * 1e-9
    inside = (tg >= t_mid[0]) & (tg <= t_mid[-1])
    tg, wg = tg[inside], wg[inside]
    ref = np.column_stack([np.interp(tg, t_mid, w_ref[:, k]) for k in range(3)])
    return tg, ref, wg


def _cmd_static(args) -> int:
    from lct_ff.core.calibration import DEG, ExcitationConfig, fit_static_calibration
    path = Path(args.input)
    if _is_bag(path):
        _, ref, meas = read_static_bag(path, args.gyro_topic, args.truth_topic)
    else:
        d = read_csv_columns(path, STATIC_COLUMNS)
        ref = np.column_stack([d['ref_x'], d['ref_y'], d['ref_z']])
        meas = np.column_stack([d['meas_x'], d['meas_y'], d['meas_z']])
    exc = ExcitationConfig(min_levels=args.min_levels)
    res = fit_static_calibration(ref, meas, excitation=exc)
    for line in res.summary_lines():
        print(line)
    if args.output:
        s = res.sigma_C
        comments = [f'lct-ff calibrate static --input {path}',
                    f'{res.n_samples} samples; rate levels per axis {res.rate_levels}',
                    'residual RMS (deg/s): ' + ', '.join(f'{v / DEG:.5f}'
                                                         for v in res.residual_rms_rad_s),
                    'sigma C (row-major): ' + ', '.join(f'{v:.2e}' for v in s.ravel()),
                    'sigma b (rad/s): ' + ', '.join(f'{v:.2e}' for v in res.sigma_b_rad_s),
                    f'det C = {res.calibration.det:.6f}'] + [f'WARNING: {w}'
                                                             for w in res.warnings]
        res.calibration.to_yaml(args.output, comments=comments)
        print(f'wrote {args.output}')
    return 0


def _parse_signs(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise LctFfError(f'--axis-signs must be three of +1/-1 like 1,1,-1, got {text!r}') \
            from None
    if len(vals) != 3:
        raise LctFfError(f'--axis-signs must be three values, got {text!r}')
    return vals


def _cmd_mounting(args) -> int:
    from lct_ff.core.mounting import reconstruct_mounting
    d = read_csv_columns(args.input, MOUNTING_COLUMNS)
    fsm = np.column_stack([d['fsm_x'], d['fsm_y']])
    gyro = np.column_stack([d['gyro_x'], d['gyro_y'], d['gyro_z']])
    signs = _parse_signs(args.axis_signs)
    if args.calibration:
        from lct_ff.core.calibration import StaticCalibration, handedness_split
        axis, s = handedness_split(StaticCalibration.from_yaml(args.calibration).C)
        if axis is not None:
            signs = tuple(float(v) for v in np.diag(s))
            print(f'static calibration {args.calibration} has det C < 0: applying axis signs '
                  f'{signs} (axis {"xyz"[axis]})')
    res = reconstruct_mounting(fsm, gyro, axis_signs=signs)
    for line in res.summary_lines():
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_json_dict(), indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


def register(subparsers) -> None:
    """Add ``calibrate static`` and ``calibrate mounting`` to the ``lct-ff`` parser."""
    p = subparsers.add_parser('calibrate', help='static gyro calibration (Eq 1-2) and '
                              'mounting reconstruction (Eq 24-26)',
                              description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='calibrate_command', required=True, metavar='KIND')
    s = sub.add_parser('static', help='fit C and b (Eq 2) by least squares',
                       description='Fit the twelve Eq 2 parameters from measured vs reference '
                                   'rates; CSV header ' + ','.join(STATIC_COLUMNS)
                                   + ' (s, rad/s) or an MCAP bag.')
    s.add_argument('--input', required=True, help='CSV file or MCAP bag (file or directory)')
    s.add_argument('--output', help='write the gyro_calibrator parameter YAML here')
    s.add_argument('--min-levels', type=int, default=3,
                   help='distinct rate levels required per axis (default 3)')
    s.add_argument('--gyro-topic', default='/gyro/rate_raw', help='bag: raw gyro topic')
    s.add_argument('--truth-topic', default='/truth/attitude', help='bag: reference attitude')
    s.set_defaults(func=_cmd_static)
    m = sub.add_parser('mounting', help='reconstruct the FSM -> gyro rotation (Eq 24-26)',
                       description='CSV header ' + ','.join(MOUNTING_COLUMNS) + ' (s, rad/s).')
    m.add_argument('--input', required=True, help='CSV file')
    m.add_argument('--json', help='write {"R_est", "R", "angles_deg", ...} here')
    m.add_argument('--axis-signs', default='1,1,1',
                   help='gyro axis sign convention, e.g. 1,1,-1 for a left-handed gyro frame')
    m.add_argument('--calibration', help='static calibration YAML: take the axis signs from '
                                         'its reflection (det C < 0), if any')
    m.set_defaults(func=_cmd_mounting)
