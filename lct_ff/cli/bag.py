"""``lct-ff bag``: record, play, inspect and recover rosbag2 MCAP bags without ros2cli.

- ``lct-ff bag record [-a] [-o DIR] [TOPIC ...] [--include RE] [--exclude RE] [--compression
  zstd|lz4|none] [--chunk-size B] [--max-bag-size B] [--max-bag-duration S]``: the recorder
  node in this process until Ctrl-C / SIGTERM (``-a``: every topic).
- ``lct-ff bag play BAG [--rate R] [--start-offset S] [--duration S] [--topics T ...]
  [--remap /a:=/b ...] [--loop] [--clock [HZ]] [--wait-for-subscribers S]``: the player node.
- ``lct-ff bag info BAG``: ``ros2 bag info``'s layout, with each topic's rate.
- ``lct-ff bag recover FILE [-o DIR]``: turn an .mcap whose writer was killed (no summary,
  torn last chunk) into a valid bag holding every complete chunk; ``lct-ff bag recover DIR``
  repairs a split bag directory in place (broken file replaced, ``metadata.yaml`` written).
"""
from __future__ import annotations

from pathlib import Path
import sys

from lct_ff.bag import bag_info, recover
from lct_ff.errors import LctFfError
from lct_ff.ros.runner import run_nodes


def _yaml_list(items) -> str:
    # quoted YAML flow list: safe for names holding ':=' (remaps)
    return '[' + ', '.join("'" + str(i).replace("'", "''") + "'" for i in items) + ']'


def _run_node(cls, params: dict[str, object]) -> int:
    argv = [f'lct-ff bag {cls.NODE_NAME}', '--ros-args']
    for k, v in params.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        elif isinstance(v, list):
            v = _yaml_list(v)
        elif isinstance(v, str):
            v = "'" + v.replace("'", "''") + "'"
        argv += ['-p', f'{k}:={v}']
    return run_nodes([cls], argv)


def cmd_record(args) -> int:
    # lazy: lct_ff.nodes.recorder loads rclpy, yaml at import; only cmd_record() needs it
    from lct_ff.nodes.recorder import RecorderNode
    if args.all and args.topics:
        raise LctFfError(f'-a/--all records every topic; do not name topics too '
                         f'(got {" ".join(args.topics)})')
    if not (args.all or args.topics or args.include):
        raise LctFfError('name the topics to record, or -a/--all for every topic, or '
                         '--include RE (as ros2 bag record requires)')
    params: dict[str, object] = {
        'output': args.output or '', 'topics': list(args.topics) or [''],
        'include_regex': args.include or '', 'exclude_regex': args.exclude or '',
        'compression': args.compression, 'chunk_size_bytes': int(args.chunk_size),
        'max_file_size_bytes': int(args.max_bag_size),
        'max_file_duration_s': float(args.max_bag_duration)}
    return _run_node(RecorderNode, params)


def cmd_play(args) -> int:
    # lazy: lct_ff.nodes.player loads mcap, numpy, rclpy, yaml at import; only cmd_play() needs it
    from lct_ff.nodes.player import PlayerNode
    params: dict[str, object] = {
        'bag': str(args.bag), 'rate': float(args.rate),
        'start_offset_s': float(args.start_offset), 'duration_s': float(args.duration),
        'topics': list(args.topics) or [''], 'exclude_regex': args.exclude or '',
        'remap': list(args.remap) or [''], 'loop': bool(args.loop),
        'publish_clock': args.clock > 0, 'clock_rate_hz': float(args.clock or 100.0),
        'wait_for_subscribers_s': float(args.wait_for_subscribers)}
    return _run_node(PlayerNode, params)


def cmd_info(args) -> int:
    print(bag_info(args.bag).format())
    return 0


def cmd_recover(args) -> int:

    # lazy: lct_ff.bag.reader loads mcap, yaml at import; only cmd_recover() needs it
    from lct_ff.bag.reader import recover_bag_dir
    if Path(args.file).is_dir():
        if args.output:
            print('lct-ff bag recover: -o applies to a single file, not a bag directory',
                  file=sys.stderr)
            return 2
        reports = recover_bag_dir(args.file)
        for r in reports:
            print(r.format())
        print(f'{args.file}: {len(reports)} file(s) recovered, metadata.yaml written')
        return 0
    report = recover(args.file, args.output)
    print(report.format())
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser('bag', help='record, play, inspect and recover MCAP bags',
                              description=__doc__.split('\n\n')[0])
    sub = p.add_subparsers(dest='bag_command', required=True, metavar='ACTION')

    r = sub.add_parser('record', help='record topics into a bag until Ctrl-C',
                       description='Record into an MCAP bag (rosbag2 layout) until Ctrl-C. '
                       'Differences from ros2 bag record: no services or actions are '
                       'recorded (-a means every topic, as --all-topics), --include/--exclude '
                       'are full-match regular expressions (ros2: --regex/--exclude-regex), '
                       'and the storage is always mcap.')
    r.add_argument('topics', nargs='*', help='exact topic names')
    r.add_argument('-a', '--all', '--all-topics', dest='all', action='store_true',
                   help='record every topic (hidden ones excepted)')
    r.add_argument('-o', '--output', help='bag directory (default rosbag2_<date>-<time>)')
    r.add_argument('--include', help='regular expression (full match) of topics to record')
    r.add_argument('--exclude', help='regular expression (full match) of topics to skip')
    r.add_argument('--compression', default='zstd', choices=('zstd', 'lz4', 'none'))
    r.add_argument('--chunk-size', type=int, default=262144, help='chunk size, bytes')
    r.add_argument('--max-bag-size', type=int, default=0, help='split at this size, bytes')
    r.add_argument('--max-bag-duration', type=float, default=0.0, help='split after S s')
    r.set_defaults(func=cmd_record)

    pl = sub.add_parser('play', help='replay a bag onto its topics',
                        description='Replay a bag with its recorded timing and QoS. As in '
                        'rosbag2, /clock is published only with --clock (best-effort, depth '
                        '1); unlike rosbag2 it is also published with every message, so a '
                        'use_sim_time node never sees a message ahead of the clock.')
    pl.add_argument('bag', help='bag directory or .mcap file')
    pl.add_argument('-r', '--rate', type=float, default=1.0, help='speed factor')
    pl.add_argument('--start-offset', type=float, default=0.0, help='skip S s of bag time')
    pl.add_argument('--duration', type=float, default=0.0, help='play S s (0 = all)')
    pl.add_argument('--topics', nargs='*', default=[], help='recorded topics to play')
    pl.add_argument('--exclude', help='regular expression of topics not to play')
    pl.add_argument('--remap', nargs='*', default=[], help='/recorded:=/published ...')
    pl.add_argument('-l', '--loop', action='store_true', help='loop until Ctrl-C')
    pl.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                    help='publish the bag time on /clock at HZ (40 when given without a '
                    'value, as rosbag2; 0: no /clock)')
    pl.add_argument('--no-clock', action='store_const', const=0.0, dest='clock',
                    help='no /clock (the default; kept for old scripts)')
    pl.add_argument('--wait-for-subscribers', type=float, default=0.0,
                    help='wait up to S s for every topic to have a subscriber')
    pl.set_defaults(func=cmd_play)

    i = sub.add_parser('info', help='summary of a bag')
    i.add_argument('bag', help='bag directory or .mcap file')
    i.set_defaults(func=cmd_info)

    rc = sub.add_parser('recover', help='make a valid bag from a killed writer\'s file')
    rc.add_argument('file', help='the .mcap file, or a bag directory to repair in place')
    rc.add_argument('-o', '--output', help='bag directory to write (default FILE_recovered)')
    rc.set_defaults(func=cmd_recover)
