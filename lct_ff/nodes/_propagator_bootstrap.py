"""The restart path of ``attitude_propagator``: a propagator started into a running graph
rebuilds its state from the publishers' histories (:class:`_Bootstrap`; the rules are in the
docstring of :mod:`lct_ff.nodes.attitude_propagator`, "Restart").

Start-up bookkeeping of that one node, kept out of its file so that the node reads in one
sitting; it reaches into the node's state (its input path, gates and arcs), so it lives beside
the node, not in :mod:`lct_ff.ros`. ``node`` is the :class:`~lct_ff.nodes.attitude_propagator.
AttitudePropagatorNode` (typed as its base class: the node module imports this one).
"""
from __future__ import annotations

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped

from lct_ff.ros import convert
from lct_ff.ros.node import LctNode
from lct_ff.ros.qos import BOOTSTRAP_ADCS_QOS, BOOTSTRAP_GYRO_QOS
from lct_ff.ros.topics import Topics

#: how long a (re)started propagator looks into the publishers' histories (s of the node
#: clock, from its first live gyro sample; a reliable late joiner gets the history after a
#: heartbeat round trip, 0.1-1 s on the loaded 2-core host)
BOOTSTRAP_WAIT_S = 2.0

#: how long the ADCS history must have been quiet (s of the node clock) before the rebuild
#: picks its newest update: the publisher sends its history in one burst, but the node takes
#: the messages one per callback, other callbacks between them, so the first update of the
#: burst is not the newest (a rebuild on it propagated a whole arc past the next update)
HISTORY_SETTLE_S = 0.05


class _Mute:
    """A diagnostics sink for the rebuild: the inputs fed again were counted when they came."""

    def count(self, *args) -> None:
        pass

    reject = fault = count


class _Bootstrap:
    """The restart path of :class:`AttitudePropagatorNode` (module docstring, "Restart").

    While ``active`` it keeps copies of the live inputs and collects the publishers' histories
    (``hist_*``); at every history message it checks whether they now allow the rebuild
    (:meth:`_usable`). It ends with the rebuild, once the node has published on live data
    alone (nothing left to gain), or :data:`BOOTSTRAP_WAIT_S` after the first live sample.
    """

    def __init__(self, node: LctNode):
        self.node = node
        self.active = True
        self.publish_from_ns = -1          # estimates stamped earlier are not published
        self.live_adcs: list[tuple[int, bytes]] = []
        self.live_gyro: list[tuple[int, bytes]] = []
        self.hist_adcs: list[tuple[int, bytes]] = []
        self.hist_gyro: list[tuple[int, bytes]] = []
        self.first_live_ns: int | None = None
        self.first_live_clock_ns = 0
        self.outcome = 'waiting for the first gyro sample'
        self.replayed = 0
        self.adcs_age_s: float | None = None
        self._next_check_ns = 0
        self._adcs_settled_ns = 0
        self._drop_timer = None
        self._settle_timer = node.create_timer(HISTORY_SETTLE_S, self._on_settled)
        self._settle_timer.cancel()
        self.subs = [
            node.create_subscription(QuaternionStamped, Topics.ADCS, self.on_hist_adcs,
                                     BOOTSTRAP_ADCS_QOS, raw=True),
            node.create_subscription(Vector3Stamped, Topics.GYRO_RATE, self.on_hist_gyro,
                                     BOOTSTRAP_GYRO_QOS, raw=True)]
        for sub in self.subs:            # composed (lct_ff.ros.inprocess): not linked
            sub.lct_history_of = self._composed

    @staticmethod
    def _stamp(msg: bytes, n: int = 3) -> int | None:
        """The stamp of a serialized gyro rate (``n`` = 3) or ADCS attitude (4), or None."""
        try:
            return convert.stamped_from_cdr(
                msg, n, 'gyro rate' if n == 3 else 'ADCS attitude',
                Vector3Stamped if n == 3 else QuaternionStamped)[0]
        except Exception:           # noqa: BLE001 - malformed: the normal path counts it
            return None

    def on_live_adcs(self, msg: bytes) -> None:
        """Before the node handles ``msg``: keep a copy for the rebuild."""
        t = self._stamp(msg, 4)
        if t is not None:
            self.live_adcs.append((t, msg))

    def on_hist_adcs(self, msg: bytes) -> None:
        if self.active:
            t = self._stamp(msg, 4)
            if t is not None:
                self.hist_adcs.append((t, msg))
            # the rest of the burst first (HISTORY_SETTLE_S), then the check on the timer
            self._adcs_settled_ns = self.node.now_ns() + int(HISTORY_SETTLE_S * 1e9)
            self._settle_timer.reset()

    def _on_settled(self) -> None:
        if not self.active:
            # ended: the timer may be destroyed already (the executor can hand out a timer
            # that was ready in the same wait as the one destroying it; on a loaded host it
            # did, and cancel() on it raised)
            return
        self._settle_timer.cancel()
        self._adcs_settled_ns = 0            # the timer is the node clock's too
        self._check(force=True)

    def on_hist_gyro(self, msg: bytes) -> None:
        if not self.active:
            return
        t = self._stamp(msg)
        if t is not None:
            self.hist_gyro.append((t, msg))
            self._check()

    def on_live_gyro(self, msg: bytes) -> None:
        """Before the node handles ``msg``: keep a copy, end when nothing is left to gain."""
        t = self._stamp(msg)
        if t is None:
            return
        self.live_gyro.append((t, msg))
        if self.first_live_ns is None:
            self.first_live_ns = t
            self.first_live_clock_ns = self.node.now_ns()
        if self.node.last_pub_ns is not None:
            self.end(f'the node publishes on live data (a live update came first; history so '
                     f'far: {self._why() if self.hist_gyro or self.hist_adcs else "none"})')
        elif self.node.now_ns() - self.first_live_clock_ns > BOOTSTRAP_WAIT_S * 1e9:
            self.end(f'no usable history within {BOOTSTRAP_WAIT_S:g} s ({self._why()})')

    def _check(self, force: bool = False) -> None:
        # sorting the history costs ~1 ms: at most every 20 ms, and at every ADCS update
        now = self.node.now_ns()
        if (self.first_live_ns is None or now < self._adcs_settled_ns
                or (not force and now < self._next_check_ns)):
            return
        self._next_check_ns = now + 20_000_000
        t_k = self._usable()
        if t_k is not None:
            self.rebuild(t_k)

    def _usable(self) -> int | None:
        """The newest history update the gyro history covers, or None: a sample before it, and
        none missing from it to the first live sample (no gap beyond ``gyro_max_gap_s``)."""
        first = self.first_live_ns
        stamps = sorted({t for t, _ in self.hist_gyro if t <= first})
        if len(stamps) < 2 or stamps[-1] != first:
            return None
        gap_ns = self.node.params['gyro_max_gap_s'] * 1e9
        start = len(stamps) - 1        # the oldest sample of the contiguous run up to first
        while start > 0 and stamps[start] - stamps[start - 1] <= gap_ns:
            start -= 1
        for t_k in sorted((t for t, _ in self.hist_adcs), reverse=True):
            if stamps[start] < t_k < first:
                return t_k
        return None

    def _why(self) -> str:
        if not self.hist_adcs:
            return f'no ADCS update in the history, {len(self.hist_gyro)} gyro samples'
        if not self.hist_gyro:
            return 'no gyro history'
        first = self.first_live_ns
        ages = ', '.join(f'{(first - t) * 1e-9:.3f}'
                         for t, _ in self.hist_adcs[-3:])
        older = [t for t, _ in self.hist_gyro if t < first]
        span = (f'{(first - min(older)) * 1e-9:.3f}-{(first - max(older)) * 1e-9:.3f} s'
                if older else 'none')
        return (f'the updates in it ({ages} s before the first live sample) are not covered by '
                f'the gyro history ({len(older)} samples, {span} before it)')

    def rebuild(self, t_k: int) -> None:
        """A fresh state from the history update ``t_k`` on: the update and every gyro sample
        since (history, then what arrived live), fed through the node's input path; nothing
        already received is published."""
        node = self.node
        first = self.first_live_ns
        newest = self.live_gyro[-1][0] if self.live_gyro else first
        window_ns = node.params['replay_window_s'] * 1e9
        gyro = {t: m for t, m in self.hist_gyro if t_k - window_ns <= t < first}
        gyro.update((t, m) for t, m in self.live_gyro)
        adcs = dict(self.hist_adcs + self.live_adcs)
        adcs = {t: m for t, m in adcs.items() if t >= t_k}
        node._new_arc()
        node.adcs_gate.reset()
        node.gyro_gate.reset()
        self.publish_from_ns = newest + 1
        diag, node.diag = node.diag, _Mute()
        try:
            for t in sorted(adcs):
                node.on_adcs(adcs[t])
            for t in sorted(gyro):
                node.on_gyro(gyro[t])
        finally:
            node.diag = diag
        self.replayed = sum(1 for t in gyro if t < first)
        self.adcs_age_s = (first - t_k) * 1e-9
        self.end(f'resumed from the history: ADCS update {self.adcs_age_s:.3f} s before the '
                 f'first live sample, {self.replayed} history and {len(self.live_gyro)} live '
                 'gyro samples re-propagated, none of them published')

    def _composed(self) -> None:
        if self.active:
            self.end('composed with its publishers: no history to take')

    def end(self, outcome: str) -> None:
        self.active = False
        self.outcome = outcome
        self.node.get_logger().info(f'start-up: {outcome}')
        self.live_adcs, self.live_gyro, self.hist_adcs, self.hist_gyro = [], [], [], []
        # destroyed from a timer: this may run inside the history subscription's own callback
        self._drop_timer = self.node.create_timer(0.0, self._drop_history_subscriptions)

    def _drop_history_subscriptions(self) -> None:
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.subs = []
        self.node.destroy_timer(self._drop_timer)
        self.node.destroy_timer(self._settle_timer)

    def status(self) -> dict:
        return {'restart/state': ('looking into the histories' if self.active
                                  and self.first_live_ns is not None else self.outcome),
                'restart/replayed_samples': self.replayed,
                'restart/adcs_age_s': 'none' if self.adcs_age_s is None else self.adcs_age_s}
