"""``lct-ff live``: the running graph in Foxglove (the ``live_bridge`` node, foxglove-sdk)."""
from __future__ import annotations

DESCRIPTION = """\
Serve every topic of the running graph over the Foxglove WebSocket protocol, plus the frame
tree (hexapod -> lct_body -> fsm -> fsm_beam), a scene (terminal and beam) and the pointing
error for Foxglove's panels. In the Foxglove app: Open connection -> Foxglove WebSocket ->
ws://localhost:8765; then import the layout config/foxglove/lct_ff_layout.json. Runs until
Ctrl-C. The same node runs as `ros2 run lct_ff live_bridge` (parameters: docs/foxglove.md).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser('live', help='serve the running graph to Foxglove (WebSocket)',
                              description=DESCRIPTION)
    p.add_argument('--port', type=int, default=8765,
                   help='WebSocket port; 0 picks a free one (default: 8765)')
    p.add_argument('--host', default='127.0.0.1',
                   help='address to bind; 0.0.0.0 serves other machines too '
                        '(default: 127.0.0.1)')
    p.add_argument('--namespace', default='',
                   help='namespace of the graph to show, as the nodes were started with '
                        '__ns:= (the frame topics resolve in it; every topic is served '
                        'anyway) (default: none)')
    p.add_argument('--fsm-config', default='', metavar='YAML',
                   help='parameter file with the fsm_commander block, for the FSM and beam '
                        'frames (default: the chain defaults, as config/fsm.yaml)')
    p.add_argument('--include', default='', metavar='REGEX',
                   help='serve only topics matching this regular expression (default: all)')
    p.add_argument('--exclude', default='', metavar='REGEX',
                   help='never serve topics matching this regular expression (default: none)')
    p.set_defaults(func=run)


def run(args) -> int:
    # lazy: lct_ff.nodes.live_bridge loads numpy, rclpy, yaml at import; only run() needs it
    from lct_ff.nodes.live_bridge import main
    argv = ['lct-ff live', '--ros-args',
            '-p', f'port:={args.port}', '-p', f'host:={args.host}']
    for name, value in (('fsm_params_file', args.fsm_config),
                        ('include_regex', args.include), ('exclude_regex', args.exclude)):
        if value:
            argv += ['-p', f'{name}:={value}']
    if args.namespace:
        argv += ['-r', f'__ns:={args.namespace}']
    return main(argv)
