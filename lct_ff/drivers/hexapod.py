"""Client for the Newport XPS / HXP hexapod controller's TCP command interface.

Protocol (Newport XPS programmer's manual; HXP50 controllers speak the same API on TCP port
5001): the client sends one ASCII function call, e.g.::

    GroupPositionCurrentGet(HEXAPOD,double *,double *,double *,double *,double *,double *)

and the controller answers ``<error>,<value>,...,EndOfAPI``: ``0`` for success followed by the
values, or a negative error code (table :data:`XPS_ERRORS`; ``ErrorStringGet(code,char *)``
asks the controller for the text). The six values of the hexapod group are the pose of the
moving platform in the work frame: ``X, Y, Z`` in mm and ``U, V, W`` in degrees, rotations about
the X, Y and Z axes.

Pose → attitude. :func:`quat_from_uvw` turns ``U, V, W`` into the scalar-last quaternion of the
platform (the terminal's body) relative to the hexapod frame, ``Λ(q)`` mapping hexapod-frame
vectors into the body frame. The rotation convention is a parameter (:data:`ROTATION_CONVENTIONS`):

- ``'xyz'`` (default): extrinsic rotations U about X, then V about Y, then W about Z, i.e.
  ``R_body→hxp = Rz(W) Ry(V) Rx(U)``, ``Λ = R1(U) R2(V) R3(W)``. This is exactly the
  paper's "hexapod Euler angles" of Eq 9 (``θx = U, θy = V, θz = W``), so
  :func:`lct_ff.core.quaternion.euler_321_from_quat` returns ``(U, V, W)`` again.
- ``'XYZ'``: intrinsic (moving-axes) U, then V, then W.
- ``'zyx'`` / ``'ZYX'``: the reversed orders, for controllers configured that way.

Check the convention of a real controller once with a pure V then a pure U move followed by a
combined one (``docs/hardware.md``). The client never raises on controller or network faults:
it returns a :class:`Reply` / :class:`PoseSample` with the error code (``-2`` timeout, ``-1000``
connection lost, see :data:`CLIENT_ERRORS`), closes the connection after a timeout (a late reply
would otherwise be read as the answer to the next call) and reconnects with backoff.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import socket
import time

import numpy as np

from lct_ff.core.quaternion import quat_canonical, quat_from_euler_321
from lct_ff.drivers.terminal_link import Backoff
from lct_ff.errors import LctFfError

DEFAULT_PORT = 5001
END_OF_API = 'EndOfAPI'

#: controller error codes (subset of the XPS manual's table that a pose poller can meet)
XPS_ERRORS = {
    0: 'success',
    -1: 'busy socket (previous command not yet finished)',
    -2: 'TCP timeout',
    -3: 'string command too long',
    -4: 'unknown command',
    -5: 'not allowed due to a positioner error or hardware status',
    -7: 'wrong format in the command string',
    -8: 'wrong object type for this command',
    -9: 'wrong number of parameters in the command',
    -17: 'parameter out of range or incorrect',
    -19: 'group name does not exist or unknown command',
    -22: 'not allowed action',
    -24: 'not available in this configuration',
}
#: errors produced by this client (not by the controller)
ERR_TIMEOUT = -2
ERR_DISCONNECTED = -1000
ERR_MALFORMED = -1001
ERR_NOT_CONNECTED = -1002
CLIENT_ERRORS = {ERR_DISCONNECTED: 'connection lost', ERR_MALFORMED: 'malformed reply',
                 ERR_NOT_CONNECTED: 'not connected (waiting for reconnect backoff)'}

ROTATION_CONVENTIONS = ('xyz', 'XYZ', 'zyx', 'ZYX')


def error_text(code: int) -> str:
    return XPS_ERRORS.get(code) or CLIENT_ERRORS.get(code) or f'controller error {code}'


def quat_from_uvw(uvw_deg, convention: str = 'xyz') -> np.ndarray:
    """Attitude quaternion(s) ``[x, y, z, w]`` of hexapod rotations ``U, V, W`` (deg).

    ``uvw_deg`` has shape ``(..., 3)``. For the default ``'xyz'`` this is Eq 9's Euler set:
    ``quat_from_euler_321(radians([U, V, W]))``. Results are canonical (``w >= 0``).
    """
    if convention not in ROTATION_CONVENTIONS:
        raise LctFfError(f'rotation convention must be one of {ROTATION_CONVENTIONS}, '
                         f'got {convention!r}')
    uvw = np.asarray(uvw_deg, dtype=float)
    if uvw.ndim == 0 or uvw.shape[-1] != 3 or not np.all(np.isfinite(uvw)):
        raise LctFfError(f'U, V, W must be finite with shape (..., 3), got {uvw!r}')
    rad = np.radians(uvw)
    if convention == 'xyz':
        return quat_from_euler_321(rad)
    # scipy: the rotation that takes body vectors to the hexapod frame; its quaternion is ours
    # (Λ(q) = R.as_matrix().T, see lct_ff.core.quaternion). Imported here, not with the
    # module: every source node loads this module (lct_ff.nodes.hardware_backends) and
    # scipy.spatial costs 0.3-1 s of start-up, the largest part of a restarted driver's;
    # HexapodConfig imports it when it is configured (not at the first sample)
    # lazy: scipy.spatial costs 0.3-1 s of a source node's start-up (above)
    from scipy.spatial.transform import Rotation
    flat = rad.reshape(-1, 3)
    if convention in ('zyx', 'ZYX'):
        flat = flat[:, ::-1]      # angle order follows the axis order: W, V, U
    q = Rotation.from_euler(convention, flat).as_quat()
    return quat_canonical(q.reshape(uvw.shape[:-1] + (4,)))


@dataclass(frozen=True)
class Reply:
    """One controller answer: ``error`` (0 = success), the values as strings, the raw text."""
    error: int
    values: tuple[str, ...]
    raw: str

    @property
    def ok(self) -> bool:
        return self.error == 0


def parse_reply(text: str) -> Reply:
    """Parse ``'<error>,<v1>,...,EndOfAPI'``; a malformed reply gives ``ERR_MALFORMED``."""
    body = text.strip()
    if not body.endswith(END_OF_API):
        return Reply(ERR_MALFORMED, (), text)
    fields = body[:-len(END_OF_API)].rstrip(',').split(',')
    try:
        code = int(fields[0])
    except ValueError:
        return Reply(ERR_MALFORMED, (), text)
    return Reply(code, tuple(f.strip() for f in fields[1:]), text)


@dataclass(frozen=True)
class HexapodConfig:
    """Connection and conversion settings of :class:`HexapodClient`.

    Parameters
    ----------
    host : str
        Controller address (the bench's XPS is usually 192.168.0.254; the emulator 127.0.0.1).
    port : int
        TCP port (5001 on XPS/HXP controllers).
    group : str
        Hexapod group name configured in the controller (``HEXAPOD`` by default).
    timeout_s : float
        Longest wait for a connect or a reply, s.
    rotation_convention : str
        How U, V, W compose into an attitude (see :func:`quat_from_uvw`).
    backoff : Backoff
        Reconnect schedule after a failure.
    """
    host: str = '127.0.0.1'
    port: int = DEFAULT_PORT
    group: str = 'HEXAPOD'
    timeout_s: float = 0.2
    rotation_convention: str = 'xyz'
    backoff: Backoff = Backoff()

    def __post_init__(self):
        if not isinstance(self.host, str) or not self.host:
            raise LctFfError(f'hexapod host must be a non-empty string, got {self.host!r}')
        if int(self.port) != self.port or not 0 < self.port < 65536:
            raise LctFfError(f'hexapod port must be 1..65535, got {self.port!r}')
        if not self.group or any(c in self.group for c in ',()\n'):
            raise LctFfError(f'hexapod group must be a plain name, got {self.group!r}')
        if not (math.isfinite(self.timeout_s) and 0 < self.timeout_s <= 30):
            raise LctFfError(f'timeout_s must be in (0, 30] s, got {self.timeout_s!r}')
        if self.rotation_convention not in ROTATION_CONVENTIONS:
            raise LctFfError(f'rotation_convention must be one of {ROTATION_CONVENTIONS}, '
                             f'got {self.rotation_convention!r}')
        if self.rotation_convention != 'xyz':
            # lazy: scipy.spatial only for a non-xyz convention; loaded here, before the first pose
            import scipy.spatial.transform  # noqa: F401 - quat_from_uvw's


@dataclass(frozen=True)
class PoseSample:
    """One pose reading. ``t_s``: host time of the reading (midpoint of request and reply)."""
    t_s: float
    error: int
    xyz_mm: np.ndarray | None = None
    uvw_deg: np.ndarray | None = None
    q: np.ndarray | None = None
    round_trip_s: float = math.nan

    @property
    def ok(self) -> bool:
        return self.error == 0


class HexapodClient:
    """Blocking XPS/HXP client with timeouts and reconnect-with-backoff (one call at a time).

    Not thread-safe; :class:`lct_ff.drivers.backends.HexapodAdcsBackend` runs it in its own
    polling thread.
    """

    def __init__(self, config: HexapodConfig = HexapodConfig(), *, clock=time.time):
        self.config = config
        self._clock = clock
        self._sock: socket.socket | None = None
        self._rx = b''
        self._failures = 0
        self._next_attempt = 0.0
        self.counts = dict(connects=0, connect_failures=0, disconnects=0, timeouts=0,
                           controller_errors=0, malformed=0, calls=0, ok=0)
        self.last_error = ''

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> bool:
        """Connect now if the backoff allows; True when connected afterwards."""
        if self._sock is not None:
            return True
        now = time.monotonic()
        if now < self._next_attempt:
            return False
        try:
            sock = socket.create_connection((self.config.host, self.config.port),
                                            timeout=self.config.timeout_s)
        except OSError as exc:
            self._fail(f'connect {self.config.host}:{self.config.port}: {exc}')
            self.counts['connect_failures'] += 1
            return False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self.config.timeout_s)
        self._sock, self._rx = sock, b''
        self._failures = 0
        self.counts['connects'] += 1
        return True

    def _fail(self, why: str) -> None:
        self._failures += 1
        self.last_error = why
        self._next_attempt = time.monotonic() + self.config.backoff.delay_s(self._failures)

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None
            self._rx = b''

    def _drop(self, why: str) -> None:
        if self._sock is not None:
            self.counts['disconnects'] += 1
        self.close()
        self._fail(why)

    def call(self, command: str) -> Reply:
        """Send one function call and wait for its ``EndOfAPI`` reply (never raises on I/O)."""
        self.counts['calls'] += 1
        if not self.connect():
            return Reply(ERR_NOT_CONNECTED, (), '')
        deadline = time.monotonic() + self.config.timeout_s
        try:
            self._sock.sendall(command.encode('ascii'))
            while END_OF_API.encode() not in self._rx:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError
                self._sock.settimeout(left)
                chunk = self._sock.recv(4096)
                if not chunk:
                    self._drop('controller closed the connection')
                    return Reply(ERR_DISCONNECTED, (), '')
                self._rx += chunk
                if len(self._rx) > 65536:
                    self._drop('reply without EndOfAPI longer than 64 KiB')
                    self.counts['malformed'] += 1
                    return Reply(ERR_MALFORMED, (), '')
        except TimeoutError:
            # a late reply would be taken for the answer to the next call: start afresh
            self.counts['timeouts'] += 1
            self._drop(f'no reply to {command.split("(")[0]} within {self.config.timeout_s} s')
            return Reply(ERR_TIMEOUT, (), '')
        except OSError as exc:
            self._drop(f'connection error: {exc}')
            return Reply(ERR_DISCONNECTED, (), '')
        end = self._rx.index(END_OF_API.encode()) + len(END_OF_API)
        text, self._rx = self._rx[:end].decode('ascii', 'replace'), self._rx[end:]
        reply = parse_reply(text)
        if reply.error == ERR_MALFORMED:
            self.counts['malformed'] += 1
            self.last_error = f'malformed reply {text[:60]!r}'
        elif reply.error != 0:
            self.counts['controller_errors'] += 1
            self.last_error = f'{command.split("(")[0]}: error {reply.error} ' \
                              f'({error_text(reply.error)})'
        else:
            self.counts['ok'] += 1
        return reply

    def position_current(self) -> PoseSample:
        """``GroupPositionCurrentGet`` of the hexapod group, converted to an attitude."""
        cmd = (f'GroupPositionCurrentGet({self.config.group},'
               + ','.join(['double *'] * 6) + ')')
        t0 = self._clock()
        reply = self.call(cmd)
        t1 = self._clock()
        t_mid = 0.5 * (t0 + t1)
        if not reply.ok:
            return PoseSample(t_s=t_mid, error=reply.error, round_trip_s=t1 - t0)
        try:
            vals = np.array([float(v) for v in reply.values], dtype=float)
        except ValueError:
            vals = np.array([])
        if vals.shape != (6,) or not np.all(np.isfinite(vals)):
            self.counts['malformed'] += 1
            self.counts['ok'] -= 1
            self.last_error = f'pose reply with values {reply.values!r}, expected 6 numbers'
            return PoseSample(t_s=t_mid, error=ERR_MALFORMED, round_trip_s=t1 - t0)
        q = quat_from_uvw(vals[3:], self.config.rotation_convention)
        return PoseSample(t_s=t_mid, error=0, xyz_mm=vals[:3], uvw_deg=vals[3:], q=q,
                          round_trip_s=t1 - t0)

    def error_string(self, code: int) -> str:
        """The controller's text for an error code (``ErrorStringGet``), or the local table's."""
        reply = self.call(f'ErrorStringGet({int(code)},char *)')
        if reply.ok and reply.values:
            return ','.join(reply.values)
        return error_text(code)
