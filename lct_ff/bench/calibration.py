"""The bench's calibration file: made by ``lct-ff calibrate bench``, loaded by ``lct-ff bench``.

A bench config names its calibration in ``bench: calibration_file`` (relative to the bench file,
else to config/). :func:`make_calibration` runs the project's calibrations on the bench's
emulated devices (:func:`lct_ff.sim.calibration_loop.calibrate_bench`) and
:func:`write_calibration` writes the result: a ROS parameter block per node it configures
(``gyro_calibrator``: ``static_c``, ``static_b_rad_s``; ``fsm_commander``: ``fsm_from_body``)
and an ``lct_ff_calibration`` block with the devices it was measured on and the fit's report
against the truth. :func:`apply_calibration` loads it into the merged bench parameters and stops
(:class:`lct_ff.errors.LctFfError`) when the file is missing, is not a calibration file, or
belongs to another gyro or another optical plant.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from lct_ff.bench.config import config_dir
from lct_ff.bench.pointing import head_configs
from lct_ff.errors import LctFfError
from lct_ff.sim.plant import load_plant

__all__ = ['apply_calibration', 'calibration_path', 'make_calibration', 'write_calibration']

#: the nodes a calibration file configures, and the parameters it sets in each
CALIBRATED = {'gyro_calibrator': ('static_c', 'static_b_rad_s'),
              'fsm_commander': ('fsm_from_body',)}


def calibration_path(bench_file: Path, bench_block: dict) -> Path | None:
    """The calibration file a bench config names (None: it names none)."""
    name = bench_block.get('calibration_file')
    if not name:
        return None
    p = Path(name)
    if p.is_absolute():
        return p
    local = Path(bench_file).parent / p
    if local.is_file():
        return local
    shipped = config_dir() / p
    return shipped if shipped.is_file() else local


def _devices(params: dict) -> tuple[str, str]:
    """Fingerprints ``(gyro, plant)`` of the devices the merged parameters describe."""
    # lazy: lct_ff.sim.calibration_loop loads scipy at import; only _devices() needs it
    from lct_ff.sim.calibration_loop import gyro_fingerprint
    plant = load_plant(params.get('optical_head', {}).get('plant_file') or None).draw()
    return gyro_fingerprint(params.get('gyro_driver', {})), plant.fingerprint()


def make_calibration(params: dict, seed: int = 0):
    """Run both calibrations on the devices of the merged bench parameters."""
    # lazy: lct_ff.sim.calibration_loop loads scipy at import; only make_calibration() needs it
    from lct_ff.sim.calibration_loop import calibrate_bench
    chain, head = head_configs(params)
    gyro = dict(params.get('gyro_driver', {}))
    gyro.setdefault('rate_hz', 200.0)
    # the nominal chain: what the terminal knows before its mounting is calibrated
    return calibrate_bench(gyro, head.plant, replace(chain, fsm_from_body=None), seed=seed)


def write_calibration(cal, path: Path, command: str) -> Path:
    """Write a calibration file (module doc); ``command`` is recorded as how to remake it."""
    path = Path(path)
    out = {'lct_ff_calibration': {'gyro_device': cal.gyro_device,
                                  'plant_device': cal.plant_device,
                                  'made_by': command, 'report': _plain(cal.report)}}
    for node, params in cal.node_parameters().items():
        out[node] = {'ros__parameters': params}
    header = ('# Bench calibration: the static gyro calibration (Eq 2) and the FSM mounting '
              '(Table 3,\n# Eq 24-26) fitted on data from the emulated gyro and optical plant. '
              'Remake it with\n#   ' + command + '\n')
    path.write_text(header + yaml.safe_dump(out, sort_keys=False, default_flow_style=None,
                                            width=99))
    return path


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in np.asarray(v).tolist()] if isinstance(v, np.ndarray) \
            else [_plain(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def apply_calibration(params: dict, bench_file: Path) -> dict:
    """Load the bench's calibration file into ``params`` (in place); returns what the summary
    reports (``{'file', 'gyro_device', 'plant_device', 'report'}`` or ``{'file': None}``)."""
    path = calibration_path(bench_file, params.get('bench', {}))
    if path is None:
        return {'file': None, 'note': 'no calibration_file: the commander uses the nominal '
                                      'axis_map and the calibrator its own static_c'}
    remake = f'lct-ff calibrate bench --config {bench_file} --output {path}'
    if not path.is_file():
        raise LctFfError(f'calibration file {path} (bench: calibration_file) does not exist: '
                         f'make it with `{remake}`')
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise LctFfError(f'cannot read calibration file {path}: {exc}') from None
    block = data.get('lct_ff_calibration') if isinstance(data, dict) else None
    if not isinstance(block, dict):
        raise LctFfError(f'{path} is not a bench calibration file (no lct_ff_calibration '
                         f'block): make one with `{remake}`')
    gyro, plant = _devices(params)
    for what, have, want in (('gyro', block.get('gyro_device'), gyro),
                             ('optical plant', block.get('plant_device'), plant)):
        if have != want:
            raise LctFfError(f'calibration file {path} was made for another {what} (device '
                             f'{have}, this bench has {want}): remake it with `{remake}`')
    for node, keys in CALIBRATED.items():
        got = (data.get(node) or {}).get('ros__parameters') or {}
        missing = [k for k in keys if k not in got]
        if missing:
            raise LctFfError(f'calibration file {path}: {node} lacks {", ".join(missing)}')
        if node in params:
            params[node].update({k: got[k] for k in keys})
    return {'file': str(path), 'gyro_device': gyro, 'plant_device': plant,
            'report': block.get('report')}
