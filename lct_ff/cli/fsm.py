"""``lct-ff fsm``: FSM chain utilities (Eq 8-18).

- ``lct-ff fsm fit-dac --input table.csv --output fsm.yaml [--base config/fsm.yaml]``: fit the
  Eq 18 polynomial per axis to a measured angle/DAC table and write a parameter file.
- ``lct-ff fsm command --error-deg θx θy θz [--config fsm.yaml]``: run one hexapod-frame
  pointing error through the chain and print every stage (bench sanity check).

Table format (CSV with a header): ``axis,theta_mech_rad,dac`` (or ``theta_mech_deg``), one row
per measured point, ``axis`` being ``x`` or ``y``. Lines starting with ``#`` are ignored.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from lct_ff.core.fsm import FsmChainConfig, FsmFeedForward, dac_from_mech, fit_dac_polynomial
from lct_ff.core.quaternion import IDENTITY, quat_from_euler_321
from lct_ff.errors import LctFfError

NODE_KEY = 'fsm_commander'


def load_params(path: str | Path | None) -> dict:
    """The ``fsm_commander: ros__parameters:`` dict of an FSM YAML file ({} for None)."""
    if path is None:
        return {}
    # lazy: yaml is slow to import; only load_params() needs it
    import yaml
    p = Path(path)
    if not p.is_file():
        raise LctFfError(f'FSM parameter file {str(p)!r} does not exist')
    try:
        doc = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise LctFfError(f'{p}: not valid YAML ({exc})') from None
    for key in (NODE_KEY, '/**'):
        block = doc.get(key) if isinstance(doc, dict) else None
        if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
            return dict(block['ros__parameters'])
    raise LctFfError(f'{p}: expected a "{NODE_KEY}: ros__parameters:" block')


def read_table(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-axis ``(theta_mech_rad, dac)`` arrays from a measurement CSV (format above)."""
    p = Path(path)
    if not p.is_file():
        raise LctFfError(f'table {str(p)!r} does not exist')
    lines = [ln for ln in p.read_text().splitlines() if ln.strip() and not ln.startswith('#')]
    reader = csv.DictReader(lines)
    cols = set(reader.fieldnames or [])
    if 'axis' not in cols or 'dac' not in cols or not cols & {'theta_mech_rad',
                                                               'theta_mech_deg'}:
        raise LctFfError(f'{p}: header must be axis,theta_mech_rad,dac (or theta_mech_deg), '
                         f'got {sorted(cols)}')
    deg = 'theta_mech_rad' not in cols
    data: dict[str, list] = {'x': [], 'y': []}
    for i, row in enumerate(reader, start=2):
        axis = (row['axis'] or '').strip().lower()
        if axis not in data:
            raise LctFfError(f'{p}:{i}: axis must be x or y, got {row["axis"]!r}')
        try:
            th = float(row['theta_mech_deg' if deg else 'theta_mech_rad'])
            code = float(row['dac'])
        except (TypeError, ValueError):
            raise LctFfError(f'{p}:{i}: angle and dac must be numbers, got {row}') from None
        data[axis].append((math.radians(th) if deg else th, code))
    out = {}
    for axis, rows in data.items():
        if not rows:
            raise LctFfError(f'{p}: no rows for axis {axis}')
        arr = np.array(rows)
        out[axis] = (arr[:, 0], arr[:, 1])
    return out


def _fit_dac(args) -> int:
    # lazy: yaml is slow to import; only _fit_dac() needs it
    import yaml

    table = read_table(args.input)
    params = load_params(args.base)
    report = {}
    for axis in ('x', 'y'):
        th, code = table[axis]
        coef = fit_dac_polynomial(th, code, args.degree)
        resid = code - dac_from_mech(np.stack([th, th], -1), np.stack([coef, coef]))[:, 0]
        params[f'dac_coeffs_{axis}'] = [float(c) for c in coef]
        report[axis] = {'coeffs': [float(c) for c in coef], 'n_points': int(th.size),
                        'rms_residual': float(np.sqrt(np.mean(resid ** 2))),
                        'max_abs_residual': float(np.abs(resid).max()),
                        'theta_range_rad': [float(th.min()), float(th.max())]}
    cfg = FsmChainConfig.from_params(params)  # validates: monotonic over the mechanical range
    for axis in ('x', 'y'):
        lo, hi = report[axis]['theta_range_rad']
        if lo > -cfg.theta_mech_max_rad or hi < cfg.theta_mech_max_rad:
            report[axis]['warning'] = ('table does not span the mechanical range '
                                       f'±{cfg.theta_mech_max_rad:g} rad: the fit extrapolates')
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = (f'# written by lct-ff fsm fit-dac from {args.input}\n'
              f'# rms residual x {report["x"]["rms_residual"]:.4g}, '
              f'y {report["y"]["rms_residual"]:.4g} (DAC units)\n')
    out.write_text(header + yaml.safe_dump({NODE_KEY: {'ros__parameters': params}},
                                           sort_keys=False))
    print(json.dumps(report, indent=2))
    return 0


def _command(args) -> int:
    cfg = FsmChainConfig.from_params(load_params(args.config))
    q = quat_from_euler_321(np.radians(args.error_deg))
    cmd = FsmFeedForward(cfg).step(0.0, q, IDENTITY)
    print(json.dumps({
        'theta_error_fsm_deg': np.degrees(cmd.theta_error_rad).tolist(),
        'theta_optical_deg': np.degrees(cmd.theta_optical_rad).tolist(),
        'theta_mech_deg': np.degrees(cmd.theta_mech_rad).tolist(),
        'dac': cmd.dac.tolist(),
        'limits': [f.name for f in type(cmd.limits) if f and f in cmd.limits],
    }, indent=2))
    return 0


def register(subparsers) -> None:
    parser = subparsers.add_parser('fsm', help='FSM chain: fit the DAC polynomial, test a '
                                   'command (Eq 8-18)', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='fsm_command', required=True, metavar='ACTION')
    fit = sub.add_parser('fit-dac', help='fit Eq 18 per axis to a measured angle/DAC table')
    fit.add_argument('--input', required=True, help='CSV: axis,theta_mech_rad|theta_mech_deg,dac')
    fit.add_argument('--output', required=True, help='parameter YAML to write')
    fit.add_argument('--base', default=None,
                     help='parameter YAML whose other settings are kept (e.g. config/fsm.yaml)')
    fit.add_argument('--degree', type=int, default=3, help='polynomial degree (default 3)')
    fit.set_defaults(func=_fit_dac)
    com = sub.add_parser('command', help='print the chain stages for one pointing error')
    com.add_argument('--error-deg', type=float, nargs=3, required=True,
                     metavar=('TX', 'TY', 'TZ'), help='hexapod Euler angles of the error (deg)')
    com.add_argument('--config', default=None, help='parameter YAML (default: built-ins)')
    com.set_defaults(func=_command)
