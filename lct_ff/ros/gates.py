"""Input gates: every node input is decoded, checked (frame, size, stamp) and counted
before it reaches the estimate (:func:`accept_input`, :class:`StampGate`).

Why this file is longer than 250 lines: the stamp gate's rules (monotonic, future, resync,
clock steps of a sparse source) are one state machine that reads best in one place; the
dense-source step rule is its own module (:mod:`lct_ff.ros.dense_steps`)."""
from __future__ import annotations

from lct_ff.errors import LctFfError
from lct_ff.ros import convert
from lct_ff.ros.convert import frame_id_bytes
from lct_ff.ros.dense_steps import DenseStepDetector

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

#: default of every node's ``clock_step_samples``: consecutive samples on a new, steady time
#: line (each refused as backwards or ahead) that confirm a clock step of the source
CLOCK_STEP_SAMPLES = 3
#: the samples of a step must agree on their offset from the node clock to this (s): arrival
#: jitter on a loaded host is tens of ms; a burst of old samples does not agree (its offsets
#: grow by one period per sample)
CLOCK_STEP_TOLERANCE_S = 0.1
#: accepted samples whose offset from the node clock the gate remembers (the least delayed of
#: them is the source's offset before a step) and whose increments give its period
_HISTORY = 16


class StampGate:
    """Accept only strictly increasing stamps on one input, none far ahead of the node clock;
    detect a clock step of the source and map its stamps back onto the node's time line.

    ``check(t_ns)`` returns ``None`` if the stamp is accepted (it then advances the gate), else
    the reject reason: ``'future'`` (more than ``max_future_ns`` ahead of ``clock_ns()``),
    ``'duplicate'``, ``'backwards'``, ``'step_pending'`` (a dense source's sample on a new
    time line not yet confirmed, see below), or ``'resync'`` / ``'step'`` (accepted). The
    accepted stamp is :attr:`mapped_ns` (``t_ns`` minus the source's measured clock step,
    :attr:`step_ns`; 0 until a step).

    Clock steps. A source whose clock is stepped (the ADCS computer's clock corrected by 5 s)
    goes on stamping steadily from the new value: every stamp is then refused, as backwards
    (a step back) or as ahead of the node clock (a step forward beyond ``max_future_ns``). When
    ``step_samples`` consecutive refused stamps are strictly increasing and agree on their
    offset from the node clock to :data:`CLOCK_STEP_TOLERANCE_S` (a steady new time line,
    not one stray stamp, not a burst of old samples), the step is confirmed: its size is the
    change of the source's offset from the node clock (the least delayed sample before the step
    against the least delayed of the new ones), snapped so that the mapped stamps continue the
    source's own sample period when that period is regular (the step is then exact to well
    under a period, whatever the arrival jitter). That holds for a sparse source (the 1 Hz
    ADCS); a dense regular one (period at most twice the tolerance: the 200 Hz gyro, whose
    arrival jitter on a loaded host spans tens of periods) follows
    :mod:`lct_ff.ros.dense_steps` instead: the step from the stamps' own grid, the new line
    confirmed after it ran steadily for ``DENSE_WINDOW_S`` of node clock (and at least
    ``step_samples`` samples). ``check`` returns ``'step'`` for the sample
    that confirms it, which is accepted with its mapped stamp; the node reports the step
    (``/diagnostics``, WARN naming its size, counted) and re-initialises what it built on the
    input (it does not propagate across the refused samples). Every later stamp is mapped the
    same way; a further step (the clock corrected back) is detected the same way on the mapped
    stamps. Without a valid node clock (``use_sim_time`` before the first ``/clock``) no step
    is detected.

    A gate cannot lock. A far-future stamp is refused, so it never becomes the "last" stamp
    that every later real one would be older than. Should the last accepted stamp still end
    up contradicted, because the clock was not valid yet when it came (``clock_ns()`` is 0
    under ``use_sim_time`` before the first ``/clock``) or because the node clock went back (a
    replay restarted), then :data:`RESYNC_AFTER` consecutive backwards stamps, each at a time
    when the last accepted stamp is more than ``max_future_ns`` ahead of the evidence, make the
    gate accept the current stamp and count a re-synchronisation (``resyncs``; the node logs it,
    resets what it built on the old time line and reports ERROR for a while). The evidence is
    the node clock when it is valid, otherwise the newest stamp any other gate of the same
    ``group`` accepted (the node's other inputs).

    Without ``clock_ns`` (or with ``max_future_ns`` None) it is the plain monotonic gate.
    """

    def __init__(self, clock_ns=None, max_future_ns: int | None = None,
                 group: list | None = None, resync_after: int = RESYNC_AFTER,
                 step_samples: int = CLOCK_STEP_SAMPLES):
        self.last_ns: int | None = None
        self.clock_ns = clock_ns
        self.max_future_ns = max_future_ns
        self.resync_after = int(resync_after)
        self.step_samples = int(step_samples)
        self.resyncs = 0
        self.steps = 0
        #: the source's clock step in force (ns, subtracted from its stamps)
        self.step_ns = 0
        #: the size of the last step detected (ns; + forward)
        self.last_step_ns = 0
        #: the accepted (mapped) stamp of the last ``check``
        self.mapped_ns: int | None = None
        self._run = 0
        self._cand: list[tuple[int, int]] = []       # (raw stamp, node clock) of a new line
        self._ref_ns: int | None = None              # the last stamp of the source's history
        self._offsets: list[int] = []                # accepted: mapped stamp - node clock
        self._incs: list[int] = []                   # accepted: stamp increments
        self._period_of: list | None = None           # the _incs _period was computed for
        self._period: int | None = None
        self._rel: list[int] = []                    # accepted: offset against the group
        self._group = group
        if group is not None:
            group.append(self)
        self._dense = DenseStepDetector(int(CLOCK_STEP_TOLERANCE_S * 1e9), self.step_samples)
        #: samples lost across the last step, counted from arrival times (0: the step is
        #: exact, from the stamps' own grid); see :mod:`lct_ff.ros.dense_steps`
        self.last_step_lost = 0

    def check(self, t_ns: int) -> str | None:
        limit = self.max_future_ns
        now = self.clock_ns() if (limit is not None and self.clock_ns is not None) else 0
        raw, t_ns = t_ns, t_ns - self.step_ns
        self.mapped_ns = t_ns
        period = self._dense_period() if now > 0 and self.step_samples > 0 else None
        if period:
            return self._check_dense(raw, t_ns, now, limit, period)
        if now > 0 and t_ns > now + limit:
            return self._candidate(raw, now) or 'future'
        last = self.last_ns
        if last is not None and t_ns <= last:
            if t_ns == last:
                return 'duplicate'
            if limit is not None and self._contradicted(last, now, limit):
                return self._backwards_or_resync(t_ns, now)
            self._run = 0
            if now > 0 and self.step_samples > 0:
                return self._candidate(raw, now) or 'backwards'
            return 'backwards'
        self._run = 0
        if self._late(t_ns, now):
            # a sparse source (period well above the tolerance) whose stamps suddenly look
            # old on arrival: a delay or a small step back; accepted, and a step if steady
            step = self._candidate(raw, now)
            if step:
                return step
            self.last_ns = t_ns         # accepted, but not part of the source's history
            return None
        self._cand.clear()
        self._accept(t_ns, now)
        return None

    def _late(self, t_ns: int, now: int) -> bool:
        """An increasing stamp more than the tolerance older on arrival, *relative to the
        node's other inputs*, than the source's recent samples were, on a source sparse enough
        (period above twice the tolerance) that a burst of catch-up samples cannot look like
        a steady new line. Relative: a node that lags behind its inputs sees every stamp
        older by the same amount, a source whose clock stepped back sees only its own."""
        if now <= 0 or self.step_samples <= 0 or not self._rel:
            return False
        period = self._regular_period()
        rel = self._relative(t_ns, now)
        tol = CLOCK_STEP_TOLERANCE_S * 1e9
        return bool(period and period > 2 * tol and rel is not None
                    and rel < max(self._rel) - tol)

    def _relative(self, t_ns: int, now: int) -> int | None:
        """This input's offset from the node clock minus the latest offset of the busiest
        other input of the group (None without one)."""
        peers = [g for g in self._group or () if g is not self and g._offsets]
        if not peers:
            return None
        peer = max(peers, key=lambda g: g.last_ns or 0)
        return (t_ns - now) - peer._offsets[-1]

    def _accept(self, t_ns: int, now: int, reset: bool = False) -> None:
        if reset:
            self._offsets.clear()
            self._incs = []
            self._rel.clear()
        elif self._ref_ns is not None:
            self._incs = (self._incs + [t_ns - self._ref_ns])[-_HISTORY:]
        if reset:
            self._dense.clear()
        if now > 0:
            self._dense.accepted(t_ns, now)
            self._offsets = (self._offsets + [t_ns - now])[-_HISTORY:]
            rel = self._relative(t_ns, now)
            if rel is not None:
                self._rel = (self._rel + [rel])[-_HISTORY:]
        self.last_ns = self._ref_ns = t_ns

    def _candidate(self, raw: int, now: int) -> str | None:
        """One refused (or late) stamp as a sample of a possible new time line; 'step' when
        it is the ``step_samples``-th consistent one (the step is then in force)."""
        if self.step_samples <= 0 or not self._offsets:
            return None
        tol = CLOCK_STEP_TOLERANCE_S * 1e9
        if self._cand:
            r0, n0 = self._cand[0]
            r1, n1 = self._cand[-1]
            # steady: increasing, the same offset from the node clock, and each stamp
            # increment matched by the arrival increment to half of it (a burst of old
            # samples arrives at once)
            # (the last only where the offsets cannot tell: a dense source, whose burst
            # spreads its offsets by less than the tolerance)
            inc = raw - r1
            if (raw <= r1 or abs((raw - now) - (r0 - n0)) > tol
                    or (inc < 2 * tol and abs(inc - (now - n1)) > 0.5 * inc)):
                self._cand.clear()       # not the same steady line: start again from here
        self._cand.append((raw, now))
        if len(self._cand) < self.step_samples:
            return None
        # on the time line now in force (a step already mapped out): the further step
        cur = self.step_ns
        # the source's offset from the node clock, before and after: the least delayed
        # samples (a delay only ever makes a stamp look older)
        before = max(self._offsets)
        after = max(r - cur - n for r, n in self._cand)
        step = after - before
        if abs(step) < CLOCK_STEP_TOLERANCE_S * 1e9:
            # the same offset as before: no step (stamps refused for another reason)
            self._cand.clear()
            return None
        first = self._cand[0][0] - cur
        period = self._regular_period()
        ref = self._ref_ns          # the last stamp of the old line (late ones not counted)
        if period and ref is not None:
            # the mapped stamps continue the source's own grid: the step is a whole number
            # of periods off the measured one, and it is exact if the grid held
            k = round((first - step - ref) / period)
            step = first - (ref + max(k, 1) * period)
            if step == 0:
                # on the source's own grid after all: late samples, no step
                self._cand.clear()
                return None
        self.last_step_lost = 0
        return self._confirm(raw, now, step)

    def _regular_period(self) -> int | None:
        """The source's sample period (ns) if its recent increments agree to 10 %."""
        incs = self._incs
        if self._period_of is incs:
            return self._period            # computed for this history already
        self._period_of, self._period = incs, None
        if len(incs) < 3:
            return None
        incs = sorted(incs)
        med = incs[len(incs) // 2]
        if med <= 0 or incs[-1] - incs[0] > 0.1 * med:
            return None
        self._period = med
        return med

    def _contradicted(self, last: int, now: int, limit: int) -> bool:
        if now > 0:
            return last > now + limit
        others = [g.last_ns for g in self._group or () if g is not self and g.last_ns]
        return bool(others) and last > max(others) + limit

    def reset(self) -> None:
        self.last_ns = self._ref_ns = None
        self._run = 0
        self._cand.clear()
        self._incs = []
        self._dense.clear()

    # ------------------------------------------------------------------ dense sources
    def _dense_period(self) -> int | None:
        """The period (ns) of a dense regular source (at most twice the tolerance: a burst
        of its samples can look like a steady line), else None."""
        period = self._regular_period()
        return period if period and period <= 2 * CLOCK_STEP_TOLERANCE_S * 1e9 else None

    def _backwards_or_resync(self, t_ns: int, now: int) -> str:
        """A stamp behind the last one whose arrival contradicts the old line: 'backwards',
        until ``resync_after`` of them in a row take the new line ('resync')."""
        self._run += 1
        if self._run >= self.resync_after:
            self._run = 0
            self.resyncs += 1
            self._accept(t_ns, now, reset=True)
            return 'resync'
        return 'backwards'

    def _check_dense(self, raw: int, t_ns: int, now: int, limit: int | None,
                     period: int) -> str | None:
        """:meth:`check` on a dense regular source (:mod:`lct_ff.ros.dense_steps`): the
        step from the stamps' grid, the new line confirmed over a window of arrivals."""
        last = self.last_ns
        dense = self._dense
        if limit is not None and t_ns > now + limit:
            return self._dense_step(raw, t_ns, now, period) or 'future'
        if last is not None and t_ns < last and limit is not None \
                and self._contradicted(last, now, limit):
            return self._backwards_or_resync(t_ns, now)
        self._run = 0
        if dense.line and dense.continues(t_ns, now, period) and (
                not dense.near_old(t_ns, now) or dense.steady(t_ns, now, period)):
            # the new line goes on, also past the old line's last stamp (a step back shorter
            # than the window): held until it confirms. Where the old line could have had
            # this stamp too, the new line wins if it is its very next one and the line ran
            # steadily (the source went to it); a stray stamp does not hold the live stream
            return self._dense_step(raw, t_ns, now, period) or (
                'backwards' if last is not None and t_ns < last else 'step_pending')
        if last is not None and t_ns <= last:
            if t_ns == last:
                return 'duplicate'
            return self._dense_step(raw, t_ns, now, period) or 'backwards'
        self._cand.clear()
        self._accept(t_ns, now)
        return None

    def _dense_step(self, raw: int, t_ns: int, now: int, period: int) -> str | None:
        step = self._dense.add(t_ns, now, self._ref_ns, period)
        if step is None:
            return None
        if step == 0:
            return None        # on the old grid after all: samples were lost, no step
        self.last_step_lost = self._dense.lost
        return self._confirm(raw, now, step)

    def _confirm(self, raw: int, now: int, step: int) -> str:
        self._cand.clear()
        self.step_ns += step
        self.last_step_ns = step
        self.steps += 1
        t_ns = raw - self.step_ns
        self.mapped_ns = t_ns
        self._accept(t_ns, now, reset=True)
        return 'step'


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
                 max_value=3600.0, read_only=True),
           Param('clock_step_samples', CLOCK_STEP_SAMPLES, 'Consecutive samples of an input '
                 'on a new steady time line (each refused as backwards or ahead of the node '
                 'clock) that confirm a clock step of its source: the step is reported (WARN, '
                 'counted), the stamps are mapped back by it and the node re-initialises on '
                 'the input; 0 = no step detection (the stamps stay refused).', min_value=0,
                 max_value=10000, read_only=True)]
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
    steps = int(node.params.values.get('clock_step_samples', CLOCK_STEP_SAMPLES))
    return [StampGate(node.now_ns, limit, group, step_samples=steps) for _ in range(n)]


def frame_of(expected: str) -> bytes | None:
    """An expected-frame parameter as :func:`accept_input` takes it (None: any frame)."""
    return expected.encode() if expected else None


def accept_input(diag, gate: StampGate, msg, decode, what: str, prefix: str, topic: str,
                 max_abs: float | None = None, frame: bytes | None = None,
                 on_resync=None, saturation: bool = False, on_step=None):
    """The one path every node input takes: decode, frame, size check, stamp gate, count.

    Returns ``(t_ns, value)``, or ``None`` for a rejected message, which is counted on
    ``/diagnostics`` as ``<prefix>_malformed`` (``decode`` raised), ``<prefix>_frame`` (a
    ``frame_id`` other than ``frame``, when given), ``<prefix>_out_of_range`` (a component
    beyond ``max_abs``) or ``<prefix>_future|duplicate|backwards`` (the stamp gate), so a bad
    message never reaches (or corrupts) the estimate. The stamp returned is the gate's mapped
    one (:class:`StampGate`: the source's clock steps taken out). A future stamp and a
    re-synchronisation of the gate are faults (the node reports ERROR for a while); a
    confirmed clock step is an event (``events/<prefix>_clock_step``, a WARN naming its size).
    After either, ``on_resync(t_ns)`` runs before the message is accepted, so the node can drop
    what it built on the old time line (``on_step(t_ns)`` instead after a clock step, when
    given: what does not depend on the time line, a gyro bias, can be kept). With
    ``saturation`` a rate carrying the driver's saturation mark (``±inf``,
    :func:`lct_ff.ros.convert.rate_from_msg`) passes the size check: the node handles the
    flagged sample (its stamp is valid). The reject path is cheap (no formatting beyond the
    reason's detail, the log throttled by the node's
    :class:`~lct_ff.ros.diagnostics.Diagnostics`): a flood of bad messages costs little more
    than the messages themselves.
    """
    try:
        t_ns, value = decode(msg, what)
    except LctFfError as exc:
        diag.reject(f'{prefix}_malformed', exc.args[0] if exc.args else None)
        return None
    if frame is not None and frame_id_bytes(msg) != frame:
        diag.reject(f'{prefix}_frame', frame_id_bytes(msg))
        return None
    if max_abs is not None and max(abs(value[0]), abs(value[1]), abs(value[2])) > max_abs \
            and not (saturation and convert.is_saturated(value)):
        diag.reject(f'{prefix}_out_of_range', value)
        return None
    reason = gate.check(t_ns)
    t_ns = gate.mapped_ns
    if reason:
        if reason == 'step':
            step_s = gate.last_step_ns * 1e-9
            lost = (f'; {gate.last_step_lost} samples lost across it, counted from arrival '
                    f'times (good to their jitter, {gate._dense.jitter_ns * 1e-9:.3f} s)'
                    if gate.last_step_lost else '')
            diag.event(f'{what}: clock step of {step_s:+.6f} s detected (the source\'s stamps '
                       f'jumped {"back" if step_s < 0 else "forward"} and went on steadily'
                       f'{lost}); its stamps are mapped back by '
                       f'{gate.step_ns * 1e-9:+.6f} s and the node re-initialised on it '
                       f'({gate.steps} steps so far)', f'{prefix}_clock_step')
            if (on_step or on_resync) is not None:
                (on_step or on_resync)(t_ns)
        elif reason == 'resync':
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
