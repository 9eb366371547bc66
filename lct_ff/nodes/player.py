"""``player``: replay a bag onto its topics with the original timing.

Publishes the recorded CDR bytes unchanged (``publish(bytes)``), each at its recorded log
time scaled by ``rate``, after ``start_offset_s`` and for ``duration_s`` of bag time, on the
selected topics (``topics`` / ``include_regex`` / ``exclude_regex``) under their remapped names
(``remap: ['/from:=/to']``), optionally looping. ``/clock`` carries the bag time (at
``clock_rate_hz`` and with every message), so nodes started with ``use_sim_time:=true`` run on
the bag's clock. Publishers offer the recorded QoS (reliability, durability) so a recorded
latched topic is latched again. The schedule is pure (:mod:`lct_ff.bag.playback`); this node
sleeps and publishes in a thread, the executor keeps spinning for parameters and diagnostics.
"""
from __future__ import annotations

import sys
import threading
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from lct_ff.bag.playback import (
    PlaybackSettings,
    parse_counts,
    parse_remaps,
    played_topics,
    schedule,
)
from lct_ff.bag.qos import adapt_to_offers
from lct_ff.bag.select import TopicFilter
from lct_ff.errors import LctFfError
from lct_ff.nodes.recorder import import_message_type
from lct_ff.ros import convert
from lct_ff.ros.diagnostics import OK, Diagnostics
from lct_ff.ros.node import LctNode
from lct_ff.ros.params import Param, ParameterSet, ParameterStartupError
from lct_ff.ros.runner import main_for

PARAMS = [
    Param('bag', '', 'Bag directory (or .mcap file) to play.', read_only=True),
    Param('rate', 1.0, 'Playback speed factor (2.0 = twice as fast).', min_value=1e-3,
          max_value=1000.0, read_only=True),
    Param('start_offset_s', 0.0, 'Skip this much bag time from the start (s).',
          min_value=0.0, max_value=1e7, read_only=True),
    Param('duration_s', 0.0, 'Play this much bag time (s); 0 = to the end.', min_value=0.0,
          max_value=1e7, read_only=True),
    Param('topics', [''], 'Recorded topic names to play (empty strings ignored); with none, '
          'every topic matching include_regex.', read_only=True),
    Param('include_regex', '', 'Regular expression (full match) of topics to play.',
          read_only=True),
    Param('exclude_regex', '', 'Regular expression (full match) of topics not played.',
          read_only=True),
    Param('remap', [''], 'Topic renames /recorded:=/published (empty strings ignored).',
          read_only=True),
    Param('loop', False, 'Replay again from the offset after the end.', read_only=True),
    Param('publish_clock', False, 'Publish the bag time on /clock (best-effort, depth 1), as '
          'ros2 bag play --clock does.', read_only=True),
    Param('clock_rate_hz', 100.0, 'Rate of /clock between messages (Hz).', min_value=1.0,
          max_value=10000.0, read_only=True),
    Param('wait_for_subscribers_s', 0.0, 'Wait up to this long (s) until every played topic '
          'has a subscriber, and every subscriber known to the graph is matched, before '
          'starting.', min_value=0.0, max_value=600.0, read_only=True),
    Param('wait_for_counts', [''], 'With wait_for_subscribers_s: topics that need more than '
          'one matched subscriber before starting, /topic:=N (published names).',
          read_only=True),
    Param('exit_when_done', True, 'Shut the node down once playback has ended.',
          read_only=True),
]

_QOS_DEPTH = 1000
#: rosbag2's clock publisher QoS (rclcpp::ClockQoS): best-effort, keep last 1, volatile
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
#: subscriber counts must hold this long before playback starts (s)
_SETTLE_S = 0.5


def _settings(p) -> PlaybackSettings:
    return PlaybackSettings(
        rate=p['rate'], start_offset_s=p['start_offset_s'], duration_s=p['duration_s'],
        topics=TopicFilter(tuple(p['topics']), p['include_regex'], p['exclude_regex'],
                           include_hidden=True),
        remap=parse_remaps(p['remap']), loop=p['loop'])


def _validate(values: dict) -> None:
    if not values['bag']:
        raise LctFfError("parameter 'bag' is required (a bag directory or .mcap file)")
    _settings(values)
    parse_counts(values['wait_for_counts'])


class PlayerNode(LctNode):
    """Thin node over :func:`lct_ff.bag.playback.schedule`."""

    NODE_NAME = 'player'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, _validate)
        p = self.params
        self.bag = p['bag']
        self.settings = _settings(p)
        try:
            topics = played_topics(self.bag, self.settings)
        except LctFfError as exc:
            raise ParameterStartupError(f"parameter 'bag': {exc}") from None
        self.pubs = {}
        for out_name, (type_name, offers, _src) in topics.items():
            if out_name == '/clock' and p['publish_clock']:
                continue   # a recorded /clock would fight the bag time published here
            adapted = adapt_to_offers(offers)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=_QOS_DEPTH,
                reliability=(ReliabilityPolicy.RELIABLE
                             if adapted['reliability'] == 'reliable'
                             else ReliabilityPolicy.BEST_EFFORT),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL
                            if adapted['durability'] == 'transient_local'
                            else DurabilityPolicy.VOLATILE))
            try:
                cls = import_message_type(type_name)
            except LctFfError as exc:
                self.get_logger().warning(f'not playing {out_name}: {exc}')
                continue
            self.pubs[out_name] = self.create_publisher(cls, out_name, qos)
        self.clock_pub = (self.create_publisher(Clock, '/clock', CLOCK_QOS)
                          if p['publish_clock'] else None)
        self.clock_period_ns = int(1e9 / p['clock_rate_hz'])
        self.played = 0
        self.loops = 0
        self.done = False
        self.diag = Diagnostics(self, self._status)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='player', daemon=True)
        self._thread.start()

    def _status(self):
        return OK, ('done' if self.done else 'playing'), {
            'bag': self.bag, 'played': self.played, 'loops': self.loops}

    def _publish_clock(self, t_ns: int) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=convert.ns_to_stamp(t_ns)))

    def _wait_subscribers(self) -> None:
        timeout = self.params['wait_for_subscribers_s']
        end = time.monotonic() + timeout
        need = parse_counts(self.params['wait_for_counts'])
        stable_since, last_counts = None, None
        while timeout > 0 and time.monotonic() < end and not self._stop.is_set():
            # every subscription the graph knows of must be matched (a topic with two
            # subscribers must not start with one), at least one per topic, and the counts
            # unchanged for _SETTLE_S: discovery of a second subscriber may lag the first
            counts = {t: pub.get_subscription_count() for t, pub in self.pubs.items()}
            ok = all(n >= max(1, need.get(t, 1), len(self.get_subscriptions_info_by_topic(t)))
                     for t, n in counts.items())
            now = time.monotonic()
            if not ok:
                stable_since = None
            elif stable_since is None or counts != last_counts:
                stable_since = now
            last_counts = counts
            if stable_since is not None and now - stable_since >= _SETTLE_S:
                return
            self._stop.wait(0.02)

    def _run(self) -> None:
        try:
            self._wait_subscribers()
            self._play()
            for pub in self.pubs.values():
                # reliable data still in flight must reach the subscribers before we exit
                pub.wait_for_all_acked(timeout=_duration(5.0))
        except Exception as exc:  # noqa: BLE001 - report, never die silently in a thread
            self.get_logger().error(f'playback failed: {exc}')
        self.done = True
        print(f'[player] played {self.played} messages ({self.loops} passes) from {self.bag}',
              file=sys.stderr, flush=True)
        if self.params['exit_when_done'] and not self._stop.is_set():
            self.context.try_shutdown()

    def _play(self) -> None:
        rate = self.settings.rate
        t0 = time.monotonic()
        last_clock_ns = None
        for s in schedule(self.bag, self.settings):
            if s.topic not in self.pubs:
                continue
            target = t0 + s.wall_s
            while True:
                remaining = target - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    break
                if self.clock_pub is not None:
                    bag_now = s.bag_time_ns - int(remaining * rate * 1e9)
                    # abs(): after a loop the bag time jumps back, the clock follows
                    if (last_clock_ns is None
                            or abs(bag_now - last_clock_ns) >= self.clock_period_ns):
                        self._publish_clock(bag_now)
                        last_clock_ns = bag_now
                self._stop.wait(min(remaining, self.clock_period_ns * 1e-9 / rate))
            if self._stop.is_set():
                return
            if last_clock_ns is None or s.bag_time_ns != last_clock_ns:
                self._publish_clock(s.bag_time_ns)
                last_clock_ns = s.bag_time_ns
            self.pubs[s.topic].publish(s.raw.data)
            self.played += 1
            self.loops = s.loop_index + 1

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def _duration(seconds: float):
    # lazy: rclpy is slow to import; only _duration() needs it
    from rclpy.duration import Duration
    return Duration(seconds=seconds)


main = main_for(PlayerNode)

if __name__ == '__main__':
    sys.exit(main())
