"""``lct-ff bench``: run the whole node graph in simulation and print its summary."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
import sys
import time

from lct_ff.errors import LctFfError
from lct_ff.ros.topics import normalize_namespace


def register(subparsers) -> None:
    p = subparsers.add_parser(
        'bench', help='run the simulated bench (every node as its own process) and summarise',
        description='Start adcs_source, gyro_driver, gyro_calibrator, attitude_propagator, '
                    'fsm_commander and the optical head emulator in simulation (each its own '
                    'process, or all in one with '
                    '--composed), run them for --duration seconds from a common epoch, stop '
                    'them with SIGINT and print per-topic rates and losses, the pointing error '
                    'RMSE against the reference (and the offline simulation of the same '
                    'scenario and seed), FSM saturation, latency, CPU per process, and where '
                    'the beam landed (pointing: residual and time in the QPD FOV, with the '
                    'feed-forward and, in a paired run, without it). The default config is '
                    "the paper's HIL experiment (Section IV.C); the Section IV.A motion: "
                    '--config config/bench_paper.yaml. The run (node logs, parameters, bag) '
                    'goes into --output-dir, named at the end.')
    p.add_argument('--config', type=Path, default=None,
                   help='bench parameter file (default: config/bench.yaml)')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help='run length from the epoch, s (default: duration_s of the config, 45)')
    p.add_argument('--rate-hz', type=float, default=None, metavar='R',
                   help='gyro and reference rate, Hz (default: the config, 200); the gyro '
                   "noise hold time is rounded to a whole number of its periods")
    p.add_argument('--composed', action='store_true',
                   help='all nodes in one process on one executor')
    p.add_argument('--executor', choices=('events', 'single'), default='events',
                   help='rclpy executor of the node processes')
    p.add_argument('--chain-cpus', default='auto', metavar='auto|none|LIST',
                   help='CPUs of the gyro-to-FSM chain (driver, calibrator, propagator, '
                        'commander; the whole process with --composed); the other nodes get '
                        'the rest. auto (default): the last CPU when the chain fits on one '
                        'core (composed, or up to 250 Hz), else no pinning; none: no pinning')
    p.add_argument('--rt-priority', type=int, default=None, metavar='N',
                   help="the chain nodes' thread_priority parameter: their callback and "
                        'sample threads (driver, calibrator, propagator, commander, optical '
                        'head; and the HIL emulator\'s) run SCHED_FIFO at priority N (1-99; '
                        '0: normal scheduling; default: the nodes\' own, 50). Refused '
                        'without CAP_SYS_NICE, with a warning: docs/realtime.md')
    p.add_argument('--competing-load', type=int, default=0, metavar='N',
                   help='the load benchmark: run the bench quiet, then beside N CPU-bound '
                        'processes at normal priority (started and stopped by the bench), '
                        'and print withheld commands, latency p50/p99, time in FOV and node '
                        'health of both side by side (no paired feed-forward-off runs)')
    p.add_argument('--cpu-wakeup-latency-us', type=int, default=0, metavar='N',
                   help='CPU wake-up latency limit held while the bench runs (Linux PM QoS, '
                        '/dev/cpu_dma_latency; default 0: idle CPUs poll instead of halting, '
                        'so a woken node runs at once; refused with a note without root)')
    p.add_argument('--no-cpu-wakeup-latency', action='store_true',
                   help='make no CPU wake-up latency request (the kernel default idle states)')
    p.add_argument('--no-handoff', action='store_true',
                   help='the chain nodes do not yield the CPU after passing a sample on '
                        '(lct_ff.ros.timing.hand_off; for comparison)')
    p.add_argument('--json', type=Path, default=None, metavar='OUT',
                   help='write the summary as JSON')
    p.add_argument('--output-dir', '--run-dir', dest='run_dir', type=Path, default=None,
                   metavar='DIR',
                   help='where the run goes: node logs, the merged parameter file, the bag '
                        '(default: ./runs/<UTC time>[_<namespace>])')
    p.add_argument('--startup-timeout', type=float, default=90.0, metavar='S',
                   help='give up when the graph has not formed after S s')
    p.add_argument('--namespace', default='/', metavar='NS',
                   help='ROS namespace of every node and topic (/NS/gyro/rate, ...); two '
                        'benches in one domain need two (/diagnostics stays shared; each '
                        'status names its namespace). Default: the root namespace')
    p.add_argument('--no-offline', action='store_true',
                   help='skip the offline simulation of the same scenario/seed')
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    p.add_argument('--hil-emulated', action='store_true',
                   help='the emulated HIL bench: gyro over a serial pty, ADCS from the hexapod '
                        'emulator on 127.0.0.1, FSM codes to the terminal (lct_ff.bench.hil)')
    p.add_argument('--record', type=Path, default=None, metavar='DIR',
                   help='record every topic into the MCAP bag DIR (default: <run-dir>/bag)')
    p.add_argument('--no-record', action='store_true', help='do not run the recorder')
    p.add_argument('--ff-off', action='store_true',
                   help='run only with the feed-forward off (fsm_commander compensate: false): '
                        'the pointing figures without compensation')
    p.add_argument('--no-ff-off-run', action='store_true',
                   help='skip the paired run with the feed-forward off (by default the same '
                        'scenario and seed run a second time without compensation)')
    acq = p.add_argument_group(
        'acquisition through the live graph (--acquire)',
        'the search pattern with the feed-forward superposed, through the live nodes and the '
        'optical head emulator, trial after trial; reports the acquisition probability and the '
        'time to acquire beside lct-ff acquire for the same FOU, pattern, seed and trials')
    acq.add_argument('--acquire', action='store_true',
                     help='run acquisition trials instead of the pointing scenario')
    acq.add_argument('--pat', action='store_true',
                     help='pointing, acquisition and tracking: the trials searched by the PAT '
                          'node, then tracked, the beacon blocked for 2 s, with and without '
                          'the feed-forward, beside the offline twin (JSON key pat; '
                          'docs/pat.md); takes --trials (10 with --pat), --fou-deg (0.2), '
                          '--pattern, --seed, --drift')
    acq.add_argument('--trials', type=int, default=None, metavar='N',
                     help='acquisition trials (default 20; each about one pattern period)')
    acq.add_argument('--fou-deg', type=float, default=None, metavar='F',
                     help='field of uncertainty half-angle, deg (default 0.1: a 3.2 s spiral)')
    acq.add_argument('--pattern', choices=('spiral', 'grid'), default=None,
                     help='search pattern (default spiral)')
    acq.add_argument('--seed', type=int, default=None, metavar='S',
                     help="the trials' draws (beacon offset, body drift), as lct-ff acquire "
                          '--seed (default 0)')
    acq.add_argument('--drift', choices=('sinusoid', 'constant'), default=None,
                     help='body drift model, as lct-ff acquire --drift (default sinusoid)')
    acq.add_argument('--trial-periods', type=int, default=None, metavar='K',
                     help='pattern periods per trial window (default 1: the horizon of '
                          "lct-ff acquire's p_acquire)")
    p.add_argument('--static', action='store_true',
                   help='a static recording for lct-ff allan: the platform holds still '
                        '(scenario hold) and the bag keeps /gyro/rate_raw; give --duration '
                        '(an Allan fit of the bias instability wants an hour or more)')
    p.set_defaults(func=run)


def default_run_dir(namespace: str, now_s: float | None = None,
                    base: Path = Path('runs')) -> Path:
    """``runs/<UTC time>[_<namespace>]`` (``runs/20261218T041500Z_sat_a``), a new directory
    (``-2``, ``-3``, ... appended when two runs start within one second)."""
    stamp = time.strftime('%Y%m%dT%H%M%SZ', time.gmtime(now_s))
    ns = namespace.strip('/').replace('/', '_')
    name = f'{stamp}_{ns}' if ns else stamp
    path, k = base / name, 1
    while path.exists():
        k += 1
        path = base / f'{name}-{k}'
    return path


#: options that only --acquire takes, and options --acquire cannot take
ACQUIRE_ONLY = ('trials', 'fou_deg', 'pattern', 'seed', 'drift', 'trial_periods')
NOT_WITH_ACQUIRE = {'duration': '--duration (the trials set the run length)',
                    'ff_off': '--ff-off (the trials run the pattern with the feed-forward)',
                    'no_ff_off_run': '--no-ff-off-run (there is no paired run)',
                    'hil_emulated': '--hil-emulated (the trials need the simulated sources)',
                    'static': '--static',
                    'competing_load': '--competing-load (the load benchmark runs the default '
                                      'bench)'}


def _pat_options(args):
    """The :class:`lct_ff.bench.pat.PatOptions` of the arguments, or None."""
    if not getattr(args, 'pat', False):
        return None
    if args.acquire:
        raise LctFfError('--pat and --acquire are two different runs: give one')
    bad = [text for k, text in NOT_WITH_ACQUIRE.items() if getattr(args, k, None)
           and k != 'no_ff_off_run']
    if args.trial_periods is not None:
        bad.append('--trial-periods (a PAT window is one period of search, then tracking)')
    if bad:
        raise LctFfError(f'--pat cannot be combined with {", ".join(bad)}')
    # lazy: lct_ff.bench.pat loads numpy, yaml at import; only _pat_options() needs it
    from lct_ff.bench.pat import PatOptions
    kw = {'n_trials': args.trials, 'seed': args.seed, 'fou_half_angle_deg': args.fou_deg,
          'pattern': args.pattern, 'drift_model': args.drift}
    return PatOptions(**{k: v for k, v in kw.items() if v is not None},
                      offline=not args.no_offline, ff_off_run=not args.no_ff_off_run)


def _acquire_options(args):
    """The :class:`lct_ff.bench.acquisition.AcquireOptions` of the arguments, or None."""
    if getattr(args, 'pat', False):
        return None
    if not args.acquire:
        given = [f'--{k.replace("_", "-")}' for k in ACQUIRE_ONLY
                 if getattr(args, k, None) is not None]
        if given:
            raise LctFfError(f'{", ".join(given)} only with --acquire or --pat')
        return None
    bad = [text for k, text in NOT_WITH_ACQUIRE.items() if getattr(args, k, None)]
    if bad:
        raise LctFfError(f'--acquire cannot be combined with {", ".join(bad)}')
    # lazy: lct_ff.bench.acquisition loads numpy, yaml at import; only _acquire_options() needs it
    from lct_ff.bench.acquisition import AcquireOptions
    kw = {'n_trials': args.trials, 'seed': args.seed, 'fou_half_angle_deg': args.fou_deg,
          'pattern': args.pattern, 'drift_model': args.drift,
          'trial_periods': args.trial_periods}
    return AcquireOptions(**{k: v for k, v in kw.items() if v is not None},
                          offline=not args.no_offline)


def bag_problem(bag) -> str:
    """Why the bench's bag does not hold the whole run ('' if it does): the recorder stopped
    on a write error (its ``lct_ff.recording`` record), or the bag has no summary or no
    ``metadata.yaml`` (the recorder died)."""
    # lazy: lct_ff.bag.reader loads mcap, yaml at import; only bag_problem() needs it
    from lct_ff.bag.reader import bag_info, read_metadata

    # lazy: lct_ff.bag.writer loads mcap, yaml at import; only bag_problem() needs it
    from lct_ff.bag.writer import RECORDING_METADATA
    bag = Path(bag)
    mark = read_metadata(bag, RECORDING_METADATA) if bag.is_dir() else None
    if mark and mark.get('complete') == 'false':
        return f'the recorder stopped early: {mark.get("reason", "unknown reason")}'
    if not (bag / 'metadata.yaml').is_file():
        return f'no metadata.yaml in {bag} (the recorder did not close it: lct-ff bag recover)'
    try:
        bag_info(bag)
    except LctFfError as exc:
        return f'{exc} (lct-ff bag recover {bag})'
    return ''


def _format_calibration(cal: dict | None) -> str:
    """The calibration line of the printed summary."""
    if not cal or not cal.get('file'):
        return ('calibration: none (the commander on the nominal axis_map, the calibrator on '
                'its own static_c)')
    m = ((cal.get('report') or {}).get('mounting') or {})
    s = ((cal.get('report') or {}).get('static') or {})
    return (f'calibration: {cal["file"]} (gyro {cal["gyro_device"]}, plant '
            f'{cal["plant_device"]}): mounting fit {m.get("error_mdeg", float("nan")):.1f} '
            f'mdeg from the truth, static C within {s.get("c_error_max", float("nan")):.1e}')


def run(args) -> int:
    # lazy: lct_ff.bench loads numpy, yaml at import; only run() needs it
    from lct_ff.bench import GRAPH, RECORDER, BenchOptions, format_summary, run_bench, write_json
    acquire = _acquire_options(args)
    pat = _pat_options(args)
    namespace = normalize_namespace(args.namespace)
    run_dir = args.run_dir or default_run_dir(namespace)
    run_dir.mkdir(parents=True, exist_ok=True)
    specs, overrides, bag = list(GRAPH), {}, None
    if args.static:
        if args.no_record:
            raise LctFfError('--static records the gyro for lct-ff allan: drop --no-record')
        overrides['/**'] = {'scenario': 'hold', 'scenario_file': ''}
    if not args.no_record:
        # the recorder embeds the merged parameter file it is started with (for regress)
        bag = args.record or run_dir / 'bag'
        specs.append(RECORDER)
        overrides['recorder'] = {'output': str(bag)}
        if namespace != '/':
            # its own graph only (the domain may hold others), and the shared health topic
            overrides['recorder']['include_regex'] = f'{namespace}/.*|/diagnostics'
    opts = BenchOptions(config=args.config, duration_s=args.duration, rate_hz=args.rate_hz,
                        composed=args.composed, executor=args.executor, run_dir=run_dir,
                        rt_priority=args.rt_priority, chain_cpus=args.chain_cpus,
                        handoff=not args.no_handoff,
                        cpu_wakeup_latency_us=(None if args.no_cpu_wakeup_latency
                                               else args.cpu_wakeup_latency_us),
                        offline=not args.no_offline, quiet=args.quiet, specs=specs,
                        extra_overrides=overrides, namespace=namespace,
                        startup_timeout_s=args.startup_timeout)
    if pat is not None:
        # lazy: lct_ff.bench.pat loads numpy, yaml at import; only run() needs it
        from lct_ff.bench.pat import format_pat, run_pat_bench
        summary = run_pat_bench(opts, pat)
        print(format_summary(summary))
        print(format_pat(summary['pat']))
        if args.json is not None:
            write_json(summary, args.json)
            print(f'summary written to {args.json}')
        print(f'run written to {run_dir}')
        return 0
    if acquire is not None:
        # lazy: lct_ff.bench.acquisition loads numpy, yaml at import; only run() needs it
        from lct_ff.bench.acquisition import format_acquisition, run_acquire_bench
        summary = run_acquire_bench(opts, acquire)
        print(format_summary(summary))
        print(format_acquisition(summary['acquisition']))
        if bag is not None:
            print(f'bag: {bag}')
        if args.json is not None:
            write_json(summary, args.json)
            print(f'summary written to {args.json}')
        print(f'run written to {run_dir}')
        return 0
    # lazy: lct_ff.bench.pointing loads numpy, yaml at import; only run() needs it
    from lct_ff.bench.pointing import PointingHook, format_pointing, merge_ff_off

    def hooks(compensate: bool) -> dict:
        h = {}
        if args.hil_emulated:
            # lazy: lct_ff.bench.hil loads numpy, rclpy, yaml at import; only run() needs it
            from lct_ff.bench.hil import HilEmulation
            h['hil'] = HilEmulation()
        # offline pointing only in simulation: on the emulated bench the gyro stamps follow the
        # MCU clock and the noise is the emulator's, not the offline twin's
        h['pointing'] = PointingHook(offline=not (args.no_offline or args.hil_emulated),
                                     compensate=compensate)
        return h

    opts.hooks = hooks(not args.ff_off)
    if args.competing_load:
        return _load_benchmark(args, opts, hooks, run_dir)
    summary = run_bench(opts)
    if not (args.ff_off or args.no_ff_off_run or args.static):
        # the paired run: same scenario, seed and graph with the feed-forward off (not
        # recorded; the estimator figures are those of the first run)
        off_dir = run_dir / 'ff_off'
        off = run_bench(replace(opts, hooks=hooks(False), offline=False, run_dir=off_dir,
                                specs=list(GRAPH), extra_overrides={
                                    k: v for k, v in overrides.items() if k != 'recorder'}))
        summary['pointing'] = merge_ff_off(summary.get('pointing'), off.get('pointing', {}))
        summary['ff_off_run'] = {'run_dir': str(off_dir), 'nodes': off.get('nodes'),
                                 'fsm_saturated': off.get('fsm_saturated'),
                                 'fsm_commands': off.get('fsm_commands'),
                                 'exit_codes': off.get('exit_codes')}
    elif args.ff_off:
        summary['pointing'] = merge_ff_off(None, summary.get('pointing', {}))
    print(format_summary(summary))
    print(format_pointing(summary.get('pointing')))
    print(_format_calibration(summary.get('calibration')))
    if 'ff_off_run' in summary:
        print('node health (feed-forward off run): ' + ', '.join(
            f'{n} {d["level"]} ({d["message"]})'
            for n, d in sorted((summary['ff_off_run']['nodes'] or {}).items())))
    if args.hil_emulated:
        # lazy: lct_ff.bench.hil loads numpy, rclpy, yaml at import; only run() needs it
        from lct_ff.bench.hil import format_hil
        print(format_hil(summary['hil']))
    if bag is not None:
        problem = bag_problem(bag)
        if problem:
            # a bag that lost part of the run must not look like a good one
            print(f'bag: {bag} is INCOMPLETE: {problem}', file=sys.stderr)
            print(f'bag: {bag} INCOMPLETE ({problem})')
            return 1
        print(f'bag: {bag}  (lct-ff analyze {bag}; lct-ff regress {bag})')
    if args.static:
        # lazy: lct_ff.bag.allan loads numpy at import; only run() needs it
        from lct_ff.bag.allan import run_allan
        try:
            res = run_allan(bag, '/gyro/rate_raw')
            arw = ' '.join(f'{v * 180 / 3.141592653589793:.4f}'
                           for v in res.arw_rad_per_sqrt_s)
            print(f'static recording: {res.n_samples} gyro samples; ARW {arw} deg/sqrt(s) '
                  f'(x y z)')
        except LctFfError as exc:
            print(f'static recording: no Allan fit ({exc})')
        print(f'next: lct-ff allan {bag} --topic /gyro/rate_raw --plot allan.png '
              f'--json allan.json')
    if args.json is not None:
        write_json(summary, args.json)
        print(f'summary written to {args.json}')
    print(f'run written to {run_dir}')
    return 0


def _load_benchmark(args, opts, hooks, run_dir: Path) -> int:
    """``--competing-load N``: the bench quiet, then beside N CPU-bound processes; both
    summaries and the comparison (:mod:`lct_ff.bench.load`)."""

    # lazy: lct_ff.bench loads numpy, yaml at import; only _load_benchmark() needs it
    from lct_ff.bench import format_summary, run_bench, write_json

    # lazy: lct_ff.bench.load loads numpy, yaml at import; only _load_benchmark() needs it
    from lct_ff.bench.load import format_load_comparison, load_figures

    # lazy: lct_ff.bench.pointing loads numpy, yaml at import; only _load_benchmark() needs it
    from lct_ff.bench.pointing import format_pointing
    if args.competing_load < 0 or args.competing_load > 64:
        raise LctFfError(f'--competing-load must be within 0..64 processes, got '
                         f'{args.competing_load}')
    if args.ff_off or args.acquire or args.static:
        raise LctFfError('--competing-load runs the default bench: drop --ff-off, --acquire '
                         'and --static')
    runs = {}
    for name, n in (('quiet', 0), ('loaded', args.competing_load)):
        sub = run_dir / name
        o = replace(opts, hooks=hooks(True), run_dir=sub, competing_load=n,
                    offline=opts.offline and name == 'quiet')
        if o.specs and any(s.name == 'recorder' for s in o.specs):
            o.extra_overrides = {**o.extra_overrides,
                                 'recorder': {**o.extra_overrides.get('recorder', {}),
                                              'output': str(sub / 'bag')}}
        runs[name] = run_bench(o)
        print(f'--- {name} run ({n} competing process(es)) ---')
        print(format_summary(runs[name]))
        print(format_pointing(runs[name].get('pointing')))
        if args.hil_emulated:
            # lazy: lct_ff.bench.hil loads numpy, rclpy, yaml at import
            from lct_ff.bench.hil import format_hil
            print(format_hil(runs[name]['hil']))
    figs = {k: load_figures(v) for k, v in runs.items()}
    print()
    print(format_load_comparison(figs['quiet'], figs['loaded'], args.competing_load))
    if args.json is not None:
        write_json({'load_benchmark': figs, 'runs': runs}, args.json)
        print(f'summary written to {args.json}')
    print(f'runs written to {run_dir}')
    return 0
