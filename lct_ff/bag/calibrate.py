"""The calibrations of ``lct-ff calibrate`` from recorded data: CSV files and bags, no ROS.

- static (Eq 1-2): :func:`fit_static` fits the twelve Eq 2 parameters to the reference and
  measured rates of a CSV (header :data:`STATIC_COLUMNS`, s and rad/s) or a bag (raw rates from
  ``/gyro/rate_raw``, reference rates from the attitude increments of ``/truth/attitude``);
  :func:`write_static_yaml` writes the ``gyro_calibrator`` parameter file;
- mounting (Eq 24-26): :func:`mounting_rates` reads the FSM and gyro rates of a CSV (header
  :data:`MOUNTING_COLUMNS`) for :func:`lct_ff.core.mounting.reconstruct_mounting`;
  :func:`axis_signs_from_calibration` gives the axis signs of a left-handed gyro frame.

Lines starting with ``#`` in a CSV are ignored; columns may come in any order. The fits
themselves are :mod:`lct_ff.core.calibration` and :mod:`lct_ff.core.mounting`.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from lct_ff.core.calibration import (
    DEG,
    ExcitationConfig,
    StaticCalibration,
    fit_static_calibration,
    handedness_split,
)
from lct_ff.core.online_bias import adcs_interval_rates
from lct_ff.core.tuning import identify_estimator
from lct_ff.errors import LctFfError

__all__ = ['MOUNTING_COLUMNS', 'STATIC_COLUMNS', 'axis_signs_from_calibration', 'fit_static',
           'is_bag', 'mounting_rates', 'read_csv_columns', 'read_static_bag',
           'static_rates', 'write_static_yaml']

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


def is_bag(path) -> bool:
    """A bag (rosbag2 directory or ``.mcap`` file) rather than a CSV file."""
    path = Path(path)
    return path.is_dir() or path.suffix == '.mcap'


def read_static_bag(path, gyro_topic='/gyro/rate_raw', truth_topic='/truth/attitude'):
    """``(t_s, omega_ref_rad_s, omega_meas_rad_s)`` from a bag.

    Raw rates from ``gyro_topic``; reference rates from the attitude increments of
    ``truth_topic`` (the mean body rate of each increment, at its midpoint) interpolated to the
    gyro stamps; times in s from the first stamp of either.
    """
    # lazy: lct_ff.bag.extract loads mcap, yaml at import; only read_static_bag() needs it
    from lct_ff.bag.extract import load_streams
    streams = load_streams(path, [gyro_topic, truth_topic])
    gyro, truth = streams.get(gyro_topic), streams.get(truth_topic)
    n_gyro, n_truth = (len(gyro) if gyro else 0), (len(truth) if truth else 0)
    if n_gyro < 20 or n_truth < 2:
        raise LctFfError(f'{path}: need {gyro_topic} (got {n_gyro} messages) and '
                         f'{truth_topic} (got {n_truth})')
    tg_ns, wg = gyro.stamp_ns, gyro.values
    tq_ns, q = truth.stamp_ns, truth.values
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


def static_rates(path, gyro_topic='/gyro/rate_raw', truth_topic='/truth/attitude'
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``(omega_ref_rad_s, omega_meas_rad_s)`` (N, 3) from a CSV (:data:`STATIC_COLUMNS`) or
    a bag (:func:`read_static_bag`)."""
    if is_bag(path):
        _, ref, meas = read_static_bag(path, gyro_topic, truth_topic)
        return ref, meas
    d = read_csv_columns(path, STATIC_COLUMNS)
    return (np.column_stack([d['ref_x'], d['ref_y'], d['ref_z']]),
            np.column_stack([d['meas_x'], d['meas_y'], d['meas_z']]))


def fit_static(path, min_levels: int = 3, gyro_topic='/gyro/rate_raw',
               truth_topic='/truth/attitude'):
    """The Eq 2 least-squares fit (:func:`lct_ff.core.calibration.fit_static_calibration`) of
    the rates in ``path`` (CSV or bag), requiring ``min_levels`` rate levels per axis."""
    ref, meas = static_rates(path, gyro_topic, truth_topic)
    return fit_static_calibration(ref, meas, excitation=ExcitationConfig(min_levels=min_levels))


def write_static_yaml(res, output, source) -> None:
    """The ``gyro_calibrator`` parameter YAML of a fit, its provenance and quality as comments."""
    s = res.sigma_C
    comments = [f'lct-ff calibrate static --input {source}',
                f'{res.n_samples} samples; rate levels per axis {res.rate_levels}',
                'residual RMS (deg/s): ' + ', '.join(f'{v / DEG:.5f}'
                                                     for v in res.residual_rms_rad_s),
                'sigma C (row-major): ' + ', '.join(f'{v:.2e}' for v in s.ravel()),
                'sigma b (rad/s): ' + ', '.join(f'{v:.2e}' for v in res.sigma_b_rad_s),
                f'det C = {res.calibration.det:.6f}'] + [f'WARNING: {w}'
                                                         for w in res.warnings]
    res.calibration.to_yaml(output, comments=comments)


def mounting_rates(path) -> tuple[np.ndarray, np.ndarray]:
    """``(omega_fsm_rad_s (N, 2), omega_gyro_rad_s (N, 3))`` from a CSV
    (:data:`MOUNTING_COLUMNS`)."""
    d = read_csv_columns(path, MOUNTING_COLUMNS)
    return (np.column_stack([d['fsm_x'], d['fsm_y']]),
            np.column_stack([d['gyro_x'], d['gyro_y'], d['gyro_z']]))


def axis_signs_from_calibration(path) -> tuple[tuple[float, float, float] | None, int | None]:
    """``(axis signs, axis)`` of the reflection in a static calibration YAML (det C < 0), or
    ``(None, None)`` when C is a proper rotation-like matrix
    (:func:`lct_ff.core.calibration.handedness_split`)."""
    axis, s = handedness_split(StaticCalibration.from_yaml(path).C)
    if axis is None:
        return None, None
    return tuple(float(v) for v in np.diag(s)), axis


def identify_estimator_from_bag(path, gyro_topic: str = '/gyro/rate',
                                adcs_topic: str | None = '/adcs/attitude',
                                adcs_noise_rad: float = 0.0005 * np.pi / 180.0,
                                adcs_jitter_s: float = 0.0):
    """:func:`lct_ff.core.tuning.identify_estimator` of the calibrated gyro stream of a bag
    (``gyro_topic``, the propagator's input: Vector3Stamped, rad/s, header stamps), with the
    ADCS attitudes of ``adcs_topic`` (QuaternionStamped; when the bag has 8 or more; their
    knowledge noise ``adcs_noise_rad`` and age jitter ``adcs_jitter_s``, the node's
    ``mekf_adcs_noise_rad`` and ``mekf_adcs_latency_jitter_s``) for a motion the gyro does not
    see (:func:`lct_ff.core.tuning.motion_from_attitudes`)."""
    # lazy: lct_ff.bag.extract loads mcap, yaml at import
    from lct_ff.bag.extract import load_streams
    streams = load_streams(path, [gyro_topic] + ([adcs_topic] if adcs_topic else []))
    gyro = streams.get(gyro_topic)
    n = len(gyro) if gyro else 0
    if n < 64:
        raise LctFfError(f'{path}: need the calibrated gyro stream {gyro_topic} (got {n} '
                         f'messages)')
    order = np.argsort(gyro.stamp_ns, kind='stable')
    t0 = gyro.stamp_ns[order][0]
    t = (gyro.stamp_ns[order] - t0) * 1e-9
    keep = np.concatenate([[True], np.diff(t) > 0])
    att = None
    adcs = streams.get(adcs_topic) if adcs_topic else None
    if adcs is not None and len(adcs) >= 8:
        o = np.argsort(adcs.stamp_ns, kind='stable')
        ta = (adcs.stamp_ns[o] - t0) * 1e-9
        k = np.concatenate([[True], np.diff(ta) > 0])
        att = (ta[k], adcs.values[o][k], adcs_noise_rad, adcs_jitter_s)
    return identify_estimator(t[keep], gyro.values[order][keep], attitudes=att)


def write_estimator_yaml(ident, output, source) -> None:
    """The ``attitude_propagator`` parameter file of an identification (the node loads it
    with ``--params-file``); the identified statistics as comments."""
    # lazy: yaml is slow to import; only write_estimator_yaml() needs it
    import yaml
    deg = 180.0 / np.pi
    head = (f'# lct-ff calibrate estimator {source}: identified from {ident.duration_s:.1f} s '
            f'of the calibrated gyro stream\n'
            f'# motion: rate RMS {ident.rate_rms_rad_s * deg:.4g} deg/s, acceleration RMS '
            f'{ident.accel_rms_rad_s2 * deg:.4g} deg/s^2, jerk RMS '
            f'{ident.jerk_rms_rad_s3 * deg:.4g} deg/s^3\n'
            f'# lines in the last window (Hz, per axis): {ident.lines_hz}\n'
            f'# the paper\'s rule on that acceleration: {ident.choice}\n')
    body = {'attitude_propagator': {'ros__parameters': {
        k: float(v) for k, v in ident.parameters().items()}}}
    Path(output).write_text(head + yaml.safe_dump(body, sort_keys=False))
