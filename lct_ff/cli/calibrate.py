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

- ``lct-ff calibrate bench [--config config/bench.yaml] [--output FILE]``: both, on the
  simulated bench's own devices (the turntable profile through the gyro emulator, a tracking
  manoeuvre through the as-built optical plant): writes the calibration file ``lct-ff bench``
  loads (``bench: calibration_file``) and prints each fit's error against the truth.
- ``lct-ff calibrate estimator BAG [-o estimator.yaml]``: the motion-dependent MEKF settings
  identified from the bag's calibrated ``/gyro/rate`` (``lct_ff.core.tuning``), as the
  ``attitude_propagator`` parameter file.

Lines starting with ``#`` in a CSV are ignored; columns may come in any order.
"""
from __future__ import annotations

import json
from pathlib import Path

from lct_ff.errors import LctFfError


def _cmd_static(args) -> int:
    # lazy: lct_ff.bag.calibrate loads numpy at import; only _cmd_static() needs it
    from lct_ff.bag.calibrate import fit_static, write_static_yaml
    path = Path(args.input)
    res = fit_static(path, args.min_levels, args.gyro_topic, args.truth_topic)
    for line in res.summary_lines():
        print(line)
    if args.output:
        write_static_yaml(res, args.output, path)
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
    # lazy: lct_ff.bag.calibrate loads numpy at import; only _cmd_mounting() needs it
    from lct_ff.bag.calibrate import axis_signs_from_calibration, mounting_rates

    # lazy: lct_ff.core.mounting loads numpy, scipy at import; only _cmd_mounting() needs it
    from lct_ff.core.mounting import reconstruct_mounting
    fsm, gyro = mounting_rates(args.input)
    signs = _parse_signs(args.axis_signs)
    if args.calibration:
        reflected, axis = axis_signs_from_calibration(args.calibration)
        if reflected is not None:
            signs = reflected
            print(f'static calibration {args.calibration} has det C < 0: applying axis signs '
                  f'{signs} (axis {"xyz"[axis]})')
    res = reconstruct_mounting(fsm, gyro, axis_signs=signs)
    for line in res.summary_lines():
        print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(res.to_json_dict(), indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


def _cmd_bench(args) -> int:
    # lazy: lct_ff.bench.calibration loads numpy, yaml at import; only _cmd_bench() needs it
    from lct_ff.bench.calibration import make_calibration, write_calibration

    # lazy: lct_ff.bench.config loads yaml at import; only _cmd_bench() needs it
    from lct_ff.bench.config import GRAPH, config_dir, merged_parameters
    bench_file = Path(args.config) if args.config else config_dir() / 'bench.yaml'
    if not bench_file.is_file():
        raise LctFfError(f'bench config {bench_file} does not exist')
    params = merged_parameters(bench_file, GRAPH)
    if args.output:
        output = Path(args.output)
    else:
        # lazy: lct_ff.bench.calibration loads numpy, yaml at import; only _cmd_bench() needs it
        from lct_ff.bench.calibration import calibration_path
        output = calibration_path(bench_file, params.get('bench', {}))
        if output is None:
            raise LctFfError(f'{bench_file} names no bench: calibration_file; give --output')
    cal = make_calibration(params, seed=args.seed)
    cmd = f'lct-ff calibrate bench --config {bench_file} --output {output} --seed {args.seed}'
    write_calibration(cal, output, cmd)
    r = cal.report
    print(f'static calibration (turntable profile through the gyro emulator): max |C - C_true| '
          f'{r["static"]["c_error_max"]:.2e}, max |b - b_true| '
          f'{r["static"]["b_error_max_rad_s"]:.2e} rad/s')
    print(f'mounting (Table 3 fit on {r["mounting"]["duration_s"]:g} s of tracking data from '
          f'the plant): error {r["mounting"]["error_mdeg"]:.1f} mdeg against the truth '
          f'(as-built misalignment {r["mounting"]["misalignment_mdeg"]:.1f} mdeg from nominal)')
    print(f'wrote {output} (gyro device {cal.gyro_device}, plant device {cal.plant_device})')
    return 0


def _cmd_estimator(args) -> int:
    # lazy: lct_ff.bag.calibrate loads numpy at import; only _cmd_estimator() needs it
    from lct_ff.bag.calibrate import identify_estimator_from_bag, write_estimator_yaml
    ident = identify_estimator_from_bag(args.bag, args.gyro_topic, args.adcs_topic or None,
                                        args.adcs_noise_rad, args.adcs_jitter_s)
    deg = 180.0 / 3.141592653589793
    print(f'{args.bag}: {ident.duration_s:.1f} s of {args.gyro_topic}')
    print(f'  rate RMS {ident.rate_rms_rad_s * deg:.4g} deg/s, acceleration RMS '
          f'{ident.accel_rms_rad_s2 * deg:.4g} deg/s^2, jerk RMS '
          f'{ident.jerk_rms_rad_s3 * deg:.4g} deg/s^3')
    print(f'  mekf_angular_accel_psd_rad2_s3 {ident.angular_accel_psd_rad2_s3:.4g}, '
          f'mekf_harmonic_rate_sigma_rad_s {ident.rate_sigma_rad_s:.4g}')
    print(f'  mekf_attitude_jitter_rad {ident.attitude_jitter_rad:.4g} ({ident.note})')
    print(f'  significant lines (Hz, last window, per axis): {ident.lines_hz}')
    print(f"  the paper's rule: {ident.choice}")
    if args.output:
        write_estimator_yaml(ident, args.output, args.bag)
        print(f'wrote {args.output}')
    return 0


def register(subparsers) -> None:
    """Add ``calibrate static`` and ``calibrate mounting`` to the ``lct-ff`` parser."""
    # lazy: lct_ff.bag.calibrate loads numpy at import; only register() needs it
    from lct_ff.bag.calibrate import MOUNTING_COLUMNS, STATIC_COLUMNS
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
    b = sub.add_parser('bench', help='calibrate the simulated bench: the static gyro '
                       'calibration and the FSM mounting fitted on data from its emulated '
                       'devices; writes the file lct-ff bench loads',
                       description='Runs the turntable profile through the gyro emulator and '
                                   'fits Eq 2, then a tracking manoeuvre through the as-built '
                                   'optical plant and the gyro and fits Eq 24-26; writes '
                                   'gyro_calibrator static_c/static_b_rad_s and fsm_commander '
                                   'fsm_from_body with the devices they belong to.')
    b.add_argument('--config', help='bench config (default config/bench.yaml)')
    b.add_argument('--output', help='calibration file (default: the config\'s '
                                    'bench: calibration_file)')
    b.add_argument('--seed', type=int, default=0, help='seed of the calibration runs\' noise')
    b.set_defaults(func=_cmd_bench)
    e = sub.add_parser('estimator', help='identify the MEKF family\'s motion settings from '
                       'a bag', description='Identify the motion-dependent estimator '
                       'settings (q_alpha, the oscillator spread; the lines for information) '
                       'from the calibrated gyro stream of a bag, and write the '
                       'attitude_propagator parameter YAML.')
    e.add_argument('bag', help='MCAP bag (file or rosbag2 directory)')
    e.add_argument('--output', '-o', help='write the attitude_propagator parameter YAML here')
    e.add_argument('--gyro-topic', default='/gyro/rate', help='calibrated gyro topic')
    e.add_argument('--adcs-topic', default='/adcs/attitude',
                   help='ADCS attitudes, for a motion the gyro does not see ("": none)')
    e.add_argument('--adcs-noise-rad', type=float, default=0.0005 * 3.141592653589793 / 180,
                   help='1-sigma ADCS knowledge noise per axis (rad; the node\'s '
                        'mekf_adcs_noise_rad)')
    e.add_argument('--adcs-jitter-s', type=float, default=0.0,
                   help='1-sigma of the unknown part of the ADCS age (s; the node\'s '
                        'mekf_adcs_latency_jitter_s)')
    e.set_defaults(func=_cmd_estimator)
