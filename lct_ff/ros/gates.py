"""Input gates: every node input is decoded, checked (frame, size, stamp) and counted
before it reaches the estimate (:func:`accept_input`, :class:`StampGate`)."""
from __future__ import annotations

from lct_ff.errors import LctFfError
from lct_ff.ros.convert import frame_id_bytes

#: default of every node's ``max_future_s`` parameter: a stamp further ahead of the node clock
#: is rejected (s). Stamps are sample times, never ahead of the clock of the host that made
#: them; the margin covers clock offsets between hosts (PTP/NTP: well under 10 ms) and /clock
#: published by a player ahead of its messages (10 ms at 100 Hz)
MAX_FUTURE_S = 0.1

#: consecutive "backwards" stamps, each contradicting the last accepted one, before a gate
#: re-synchronises to the input (see :class:`StampGate`)
RESYNC_AFTER = 3

#: text of the stamp-gate faults that also turn the node's level to ERROR for a while
STAMP_FAULTS = ('future', 'resync')


class StampGate:
    """Accept only strictly increasing stamps on one input, none far ahead of the node clock.

    ``check(t_ns)`` returns ``None`` if the stamp is accepted (it then advances the gate), else
    the reject reason: ``'future'`` (more than ``max_future_ns`` ahead of ``clock_ns()``),
    ``'duplicate'`` or ``'backwards'``.

    A gate cannot lock. A far-future stamp is refused, so it never becomes the "last" stamp
    that every later real one would be older than. Should the last accepted stamp still end
    up contradicted, because the clock was not valid yet when it came (``clock_ns()`` is 0
    under ``use_sim_time`` before the first ``/clock``) or because the clock went back (a
    replay restarted), then :data:`RESYNC_AFTER` consecutive backwards stamps, each at a time
    when the last accepted stamp is more than ``max_future_ns`` ahead of the evidence, make the
    gate accept the current stamp and count a re-synchronisation (``resyncs``; the node logs it,
    resets what it built on the old time line and reports ERROR for a while). The evidence is
    the node clock when it is valid, otherwise the newest stamp any other gate of the same
    ``group`` accepted (the node's other inputs).

    Without ``clock_ns`` (or with ``max_future_ns`` None) it is the plain monotonic gate.
    """

    def __init__(self, clock_ns=None, max_future_ns: int | None = None,
                 group: list | None = None, resync_after: int = RESYNC_AFTER):
        self.last_ns: int | None = None
        self.clock_ns = clock_ns
        self.max_future_ns = max_future_ns
        self.resync_after = int(resync_after)
        self.resyncs = 0
        self._run = 0
        self._group = group
        if group is not None:
            group.append(self)

    def check(self, t_ns: int) -> str | None:
        limit = self.max_future_ns
        now = self.clock_ns() if (limit is not None and self.clock_ns is not None) else 0
        if now > 0 and t_ns > now + limit:
            return 'future'
        last = self.last_ns
        if last is not None and t_ns <= last:
            if t_ns == last:
                return 'duplicate'
            if limit is not None and self._contradicted(last, now, limit):
                self._run += 1
                if self._run >= self.resync_after:
                    self._run = 0
                    self.resyncs += 1
                    self.last_ns = t_ns
                    return 'resync'
            else:
                self._run = 0
            return 'backwards'
        self._run = 0
        self.last_ns = t_ns
        return None

    def _contradicted(self, last: int, now: int, limit: int) -> bool:
        if now > 0:
            return last > now + limit
        others = [g.last_ns for g in self._group or () if g is not self and g.last_ns]
        return bool(others) and last > max(others) + limit

    def reset(self) -> None:
        self.last_ns = None
        self._run = 0


def input_params(frames: dict[str, tuple[str, str]]) -> list:
    """The input-checking parameters of a node: ``max_future_s`` and, per input, the
    expected ``frame_id`` (``frames``: parameter name -> (default, what arrives there)).

    An empty expected frame accepts any (hand-made bags); the check itself is
    :func:`accept_input`.
    """
    # lazy: lct_ff.ros.params loads rclpy at import; only input_params() needs it
    from lct_ff.ros.params import Param
    out = [Param('max_future_s', MAX_FUTURE_S, 'An input stamped more than this (s) ahead of '
                 'the node clock (ROS time: /clock under use_sim_time) is rejected, counted '
                 'and reported as ERROR for a while; 0 = no limit.', min_value=0.0,
                 max_value=3600.0, read_only=True)]
    for name, (default, what) in frames.items():
        out.append(Param(name, default, f'Expected frame_id of {what}; a message with another '
                         'is rejected and counted. Empty: any frame (hand-made bags).',
                         read_only=True))
    return out


def make_gates(node, n: int) -> list[StampGate]:
    """``n`` :class:`StampGate` of one node: its clock, its ``max_future_s`` parameter (0 =
    no future check), one group (each input is evidence for the others)."""
    group: list = []
    max_future_s = node.params['max_future_s']
    limit = int(round(max_future_s * 1e9)) if max_future_s > 0 else None
    return [StampGate(node.now_ns, limit, group) for _ in range(n)]


def frame_of(expected: str) -> bytes | None:
    """An expected-frame parameter as :func:`accept_input` takes it (None: any frame)."""
    return expected.encode() if expected else None


def accept_input(diag, gate: StampGate, msg, decode, what: str, prefix: str, topic: str,
                 max_abs: float | None = None, frame: bytes | None = None,
                 on_resync=None):
    """The one path every node input takes: decode, frame, size check, stamp gate, count.

    Returns ``(t_ns, value)``, or ``None`` for a rejected message, which is counted on
    ``/diagnostics`` as ``<prefix>_malformed`` (``decode`` raised), ``<prefix>_frame`` (a
    ``frame_id`` other than ``frame``, when given), ``<prefix>_out_of_range`` (a component
    beyond ``max_abs``) or ``<prefix>_future|duplicate|backwards`` (the stamp gate), so a bad
    message never reaches (or corrupts) the estimate. A future stamp and a re-synchronisation
    of the gate are faults (the node reports ERROR for a while); after a re-synchronisation
    ``on_resync(t_ns)`` runs before the message is accepted, so the node can drop what it
    built on the old time line. The reject path is cheap (no formatting beyond the reason's
    detail, the log throttled by the node's :class:`~lct_ff.ros.diagnostics.Diagnostics`):
    a flood of bad messages costs little more than the messages themselves.
    """
    try:
        t_ns, value = decode(msg, what)
    except LctFfError as exc:
        diag.reject(f'{prefix}_malformed', exc.args[0] if exc.args else None)
        return None
    if frame is not None and frame_id_bytes(msg) != frame:
        diag.reject(f'{prefix}_frame', frame_id_bytes(msg))
        return None
    if max_abs is not None and max(abs(value[0]), abs(value[1]), abs(value[2])) > max_abs:
        diag.reject(f'{prefix}_out_of_range', value)
        return None
    reason = gate.check(t_ns)
    if reason:
        if reason == 'resync':
            diag.fault(f'{what}: stamps went back to {t_ns} ns, contradicting the last '
                       f'accepted one; re-synchronised ({gate.resyncs} so far)',
                       f'{prefix}_resync')
            if on_resync is not None:
                on_resync(t_ns)
        else:
            if reason == 'future':
                diag.fault(f'{what} stamped {t_ns} ns, more than the allowed '
                           f'{gate.max_future_ns * 1e-9:g} s ahead of the node clock',
                           None)
            diag.reject(f'{prefix}_{reason}', t_ns)
            return None
    diag.count(topic, t_ns)
    return t_ns, value
