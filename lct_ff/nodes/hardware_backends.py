"""Registers the hardware backends of :mod:`lct_ff.drivers` with the nodes (``load_plugins()``).

The drivers know nothing of the nodes; this module, on the nodes' floor, adds

- ``gyro_driver``  ``backend: serial``  -> :class:`lct_ff.drivers.backends.SerialGyroBackend`
- ``adcs_source``  ``backend: hexapod`` -> :class:`lct_ff.drivers.backends.HexapodAdcsBackend`
- ``fsm_commander`` ``output: serial``  -> :class:`lct_ff.drivers.backends.SerialFsmOutput`

to the registries of :mod:`lct_ff.nodes.backend_registry` and
:mod:`lct_ff.nodes.fsm_commander`. Each factory declares its own parameters on the node
(read-only, with descriptors, through :class:`lct_ff.ros.params.ParameterSet`), so they
appear in ``config/*.yaml`` like any other. It is imported only inside a node process.
"""
from __future__ import annotations

import socket
import sys

from lct_ff.drivers.backends import HexapodAdcsBackend, SerialFsmOutput, SerialGyroBackend
from lct_ff.drivers.clock_sync import ClockSyncConfig
from lct_ff.drivers.hexapod import DEFAULT_PORT, ROTATION_CONVENTIONS, HexapodConfig
from lct_ff.drivers.terminal_link import LinkConfig
from lct_ff.errors import LctFfError
from lct_ff.nodes.backend_registry import register_backend
from lct_ff.ros.params import Param, ParameterSet, ParameterStartupError

NS_PER_S = 1_000_000_000


def _param_set(node, specs, validate=None):
    """The backend's parameters on ``node``, declared once: a managed node declares them in its
    constructor (``factory.declare``: a bad value is a start-up error, exit 2), checks the
    device at configure (``factory.probe``) and builds the backend at activate, again after a
    cleanup."""
    cache = node.__dict__.setdefault('_backend_param_sets', {})
    key = tuple(s.name for s in specs)
    if key not in cache:
        cache[key] = ParameterSet(node, specs, validate)
    return cache[key]


def _probe_tcp(host: str, port: int, timeout_s: float, what: str) -> None:
    """Configure's check of a TCP device: it accepts a connection (closed at once)."""
    try:
        socket.create_connection((host, int(port)), timeout=max(timeout_s, 0.5)).close()
    except OSError as exc:
        raise LctFfError(f'{what} {host}:{port} does not answer ({exc.strerror or exc})') \
            from None


def _serial_params():
    return [
        Param('serial_port', '/dev/ttyACM0', 'Serial device of the terminal MCU (a stable '
              '/dev/serial/by-id/... path on the bench; the emulator prints its own).',
              read_only=True),
        Param('serial_baudrate', 921600, 'Line rate (bit/s); USB CDC devices ignore it.',
              min_value=9600, max_value=12_000_000, read_only=True),
    ]


def _flat(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update({f'{k}/{kk}': vv for kk, vv in v.items()})
        else:
            out[k] = v
    return out


# --------------------------------------------------------------------------------------------
# gyro_driver: serial
# --------------------------------------------------------------------------------------------
class _NodeGyroBackend:
    """``gyro_driver`` adapter: ``poll(now_ns)`` -> readings with ``t_s`` in host seconds."""

    def __init__(self, backend: SerialGyroBackend):
        self.inner = backend

    def poll(self, now_ns: int):
        if self.inner.started_at_s is None:
            # the node starts consuming now: what the link queued since it opened (before the
            # graph formed and the epoch was set) is a backlog, not live data
            self.inner.start(now_ns / NS_PER_S)
        return self.inner.poll(now_ns / NS_PER_S)

    def wait_for_data(self, timeout_s: float) -> bool:
        """The node's ticker waits here (:class:`lct_ff.ros.timing.DataTicker`)."""
        return self.inner.wait_for_data(timeout_s)

    def diagnostics(self) -> dict:
        return _flat(self.inner.diagnostics())

    @property
    def fault(self) -> str:
        """Why the device is not delivering ('' when it is): for the node's status level."""
        link = self.inner.link
        if not link.connected:
            return f'serial port {link.config.port} disconnected ({link.last_error})'
        if self.inner.fs_error:
            return self.inner.fs_error
        if not self.inner.clock.settled:
            return 'waiting for the MCU clock mapping (first second of samples)'
        return ''

    def start_at(self, now_ns: int) -> None:
        """Publish from now on (a re-activated node): what the link queued before is dropped."""
        self.inner.start(now_ns / NS_PER_S)

    def close(self) -> None:
        self.inner.close()


def _serial_gyro_specs():
    return _serial_params() + [
        Param('clock_min_latency_s', -1.0, 'Smallest transport delay subtracted from the '
              'receive-time envelope (s); -1 = the transmission time of one gyro frame at '
              'serial_baudrate. 0 for a pseudo-terminal.', min_value=-1.0, max_value=0.1,
              read_only=True),
        Param('clock_bin_s', 1.0, 'MCU-time bin of the clock mapping (s).', min_value=0.01,
              max_value=60.0, read_only=True),
        Param('clock_window_bins', 30, 'Bins the clock drift is fitted over.', min_value=2,
              max_value=10000, read_only=True),
        Param('max_sample_age_s', 1.0, 'A sample older than this (s) when it is released '
              '(the burst after a stall longer than this) is discarded and counted; samples '
              'taken before the node first polls (queued since the port opened) always are. '
              'Shorter bursts are kept: the propagator needs every sample to integrate '
              'through the stall (a dropped 0.1 s at the paper scenario rates costs degrees '
              'until the next ADCS update), and fsm_commander withholds their commands.',
              min_value=1e-3, max_value=60.0, read_only=True),
    ]


def serial_gyro_factory(node, params: dict, epoch_ns: int):
    p = _param_set(node, _serial_gyro_specs())
    link = LinkConfig(p['serial_port'], int(p['serial_baudrate']))
    lat = p['clock_min_latency_s']
    if lat < 0:
        lat = link.frame_time_s(SerialGyroBackend.GYRO_FRAME_BYTES)
    clock = ClockSyncConfig(bin_s=p['clock_bin_s'], window_bins=int(p['clock_window_bins']),
                            min_latency_s=lat)
    return _NodeGyroBackend(SerialGyroBackend(link, clock,
                                              max_sample_age_s=p['max_sample_age_s'],
                                              full_scale_dps=params['full_scale_dps']))


# --------------------------------------------------------------------------------------------
# adcs_source: hexapod
# --------------------------------------------------------------------------------------------
class _NodeAdcsBackend:
    def __init__(self, backend: HexapodAdcsBackend):
        self.inner = backend

    @property
    def fault(self) -> str:
        """Why the hexapod is not delivering ('' when it is): for the node's status level."""
        c = self.inner.client
        if not c.connected:
            return (f'hexapod controller {c.config.host}:{c.config.port} not connected '
                    f'({c.last_error})')
        return ''

    def poll(self, now_ns: int):
        return self.inner.poll(now_ns / NS_PER_S)

    def diagnostics(self) -> dict:
        return _flat(self.inner.diagnostics())

    def start_at(self, now_ns: int) -> None:
        """Publish from now on (a re-activated node): the readings taken meanwhile are
        dropped."""
        self.inner.poll(now_ns / NS_PER_S)

    def close(self) -> None:
        self.inner.close()


def _hexapod_specs():
    return [
        Param('hexapod_host', '127.0.0.1', 'Address of the XPS/HXP controller (the bench '
              'controller is usually 192.168.0.254; the emulator listens on 127.0.0.1).',
              read_only=True),
        Param('hexapod_port', DEFAULT_PORT, 'TCP port of the controller API.', min_value=1,
              max_value=65535, read_only=True),
        Param('hexapod_group', 'HEXAPOD', 'Hexapod group name in the controller.',
              read_only=True),
        Param('hexapod_timeout_s', 0.2, 'Connect / reply timeout (s).', min_value=0.001,
              max_value=30.0, read_only=True),
        Param('rotation_convention', 'xyz', 'How U, V, W compose into the attitude: xyz = '
              'extrinsic X, Y, Z = Eq 9 hexapod Euler angles (see docs/hardware.md).',
              choices=ROTATION_CONVENTIONS, read_only=True),
        Param('hexapod_max_round_trip_s', 0.01, 'Readings with a longer request-to-reply '
              'time are dropped (their stamp is uncertain by half of it), s.',
              min_value=1e-4, max_value=10.0, read_only=True),
        Param('hexapod_adcs_max_round_trip_s', 0.002, 'The ADCS sample of each period is '
              'the first reading with a round trip at most this long, s.', min_value=1e-4,
              max_value=10.0, read_only=True),
        Param('forward_serial_port', '', 'Serial device to forward each ADCS attitude to '
              '(the terminal MCU, as on the paper bench); empty = no forwarding.',
              read_only=True),
        Param('forward_serial_baudrate', 921600, 'Line rate of forward_serial_port (bit/s).',
              min_value=9600, max_value=12_000_000, read_only=True),
    ]


def hexapod_adcs_factory(node, params: dict, epoch_ns: int):
    p = _param_set(node, _hexapod_specs())
    try:
        cfg = HexapodConfig(host=p['hexapod_host'], port=int(p['hexapod_port']),
                            group=p['hexapod_group'], timeout_s=p['hexapod_timeout_s'],
                            rotation_convention=p['rotation_convention'])
    except LctFfError as exc:
        raise ParameterStartupError(f'hexapod parameters: {exc}') from None
    fwd = (LinkConfig(p['forward_serial_port'], int(p['forward_serial_baudrate']))
           if p['forward_serial_port'] else None)
    # the reference (truth) rate is the poll rate; ADCS samples are decimated from it
    return _NodeAdcsBackend(HexapodAdcsBackend(cfg, poll_rate_hz=params['reference_rate_hz'],
                                               adcs_rate_hz=params['adcs_rate_hz'],
                                               forward_link=fwd,
                                               max_round_trip_s=p['hexapod_max_round_trip_s'],
                                               adcs_max_round_trip_s=p[
                                                   'hexapod_adcs_max_round_trip_s']))


# --------------------------------------------------------------------------------------------
# fsm_commander: serial output
# --------------------------------------------------------------------------------------------
def serial_fsm_output_factory(node):
    p = _param_set(node, _serial_params())
    chain = getattr(node, 'params', None)
    lo = float(chain['dac_min']) if chain is not None and 'dac_min' in chain.values else 0.0
    hi = float(chain['dac_max']) if chain is not None and 'dac_max' in chain.values else 65535.0
    return SerialFsmOutput(LinkConfig(p['serial_port'], int(p['serial_baudrate'])), lo, hi)


def _probe_serial_gyro(node) -> None:
    # lazy: lct_ff.ros.lifecycle loads rclpy at import; only _probe_serial_gyro() needs it
    from lct_ff.ros.lifecycle import device_present
    device_present(_param_set(node, _serial_gyro_specs())['serial_port'], 'gyro serial port')


def _probe_hexapod(node) -> None:
    # lazy: lct_ff.ros.lifecycle loads rclpy at import; only _probe_hexapod() needs it
    from lct_ff.ros.lifecycle import device_present
    p = _param_set(node, _hexapod_specs())
    _probe_tcp(p['hexapod_host'], p['hexapod_port'], p['hexapod_timeout_s'],
               'hexapod controller')
    if p['forward_serial_port']:
        device_present(p['forward_serial_port'], 'ADCS forwarding serial port')


def _probe_serial_fsm(node) -> None:
    # lazy: lct_ff.ros.lifecycle loads rclpy at import; only _probe_serial_fsm() needs it
    from lct_ff.ros.lifecycle import device_present
    device_present(_param_set(node, _serial_params())['serial_port'], 'FSM serial port')


# what each factory declares, for the params-file check before a node starts
# (lct_ff.ros.params.check_params_files); ``declare``: the parameters on the node (its
# constructor); ``probe``: the device check of the lifecycle's configure (LctFfError: absent)
serial_gyro_factory.param_specs = _serial_gyro_specs
hexapod_adcs_factory.param_specs = _hexapod_specs
serial_fsm_output_factory.param_specs = _serial_params
serial_gyro_factory.declare = lambda node: _param_set(node, _serial_gyro_specs())
hexapod_adcs_factory.declare = lambda node: _param_set(node, _hexapod_specs())
serial_fsm_output_factory.declare = lambda node: _param_set(node, _serial_params())
serial_gyro_factory.probe = _probe_serial_gyro
hexapod_adcs_factory.probe = _probe_hexapod
serial_fsm_output_factory.probe = _probe_serial_fsm


def _register() -> None:
    register_backend('gyro', 'serial', serial_gyro_factory)
    register_backend('adcs', 'hexapod', hexapod_adcs_factory)
    try:
        # lazy: optional dependency; its absence is handled below
        from lct_ff.nodes.fsm_commander import register_output
    except ImportError:        # a node process without the commander's dependencies
        return
    register_output('serial', serial_fsm_output_factory)
    # ``python -m lct_ff.nodes.fsm_commander`` runs the node from ``__main__``, a second copy
    # of the module with its own registry: register there too
    main = sys.modules.get('__main__')
    if main is not None and hasattr(main, 'register_output') and hasattr(main, 'OUTPUTS'):
        main.register_output('serial', serial_fsm_output_factory)


_register()
