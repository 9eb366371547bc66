"""What a player publishes when: selection, remapping, start offset, duration, rate, loop.

Pure scheduling over the bag's log times (receive times); the player node only sleeps until
each message's wall offset and publishes its bytes. Bag time (what ``/clock`` carries) is the
message's log time, as ``ros2 bag play`` does.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
import math

from lct_ff.bag.reader import RawMessage, bag_info, iter_raw
from lct_ff.bag.select import TopicFilter
from lct_ff.errors import LctFfError


def parse_remaps(items) -> dict[str, str]:
    """``['/a:=/b', ...]`` -> ``{'/a': '/b'}`` (empty strings ignored)."""
    out: dict[str, str] = {}
    for item in items:
        if not item:
            continue
        src, sep, dst = item.partition(':=')
        if not sep or not src.startswith('/') or not dst.startswith('/'):
            raise LctFfError(f'remap {item!r} is not of the form /from:=/to')
        out[src] = dst
    return out


def parse_counts(items) -> dict[str, int]:
    """``['/a:=2', ...]`` -> ``{'/a': 2}`` (empty strings ignored): subscribers to wait for."""
    out: dict[str, int] = {}
    for item in items:
        if not item:
            continue
        topic, sep, n = item.partition(':=')
        try:
            count = int(n)
        except ValueError:
            count = -1
        if not sep or not topic.startswith('/') or count < 1:
            raise LctFfError(f'subscriber count {item!r} is not of the form /topic:=N, N >= 1')
        out[topic] = count
    return out


@dataclass(frozen=True)
class PlaybackSettings:
    """How a bag is replayed.

    Parameters
    ----------
    rate : float
        Playback speed factor (> 0): 2.0 plays twice as fast.
    start_offset_s : float
        Skip this much bag time from the first message (s, >= 0).
    duration_s : float
        Play this much bag time after the offset (s); 0 = to the end.
    topics : TopicFilter
        Which recorded topics are played.
    remap : dict
        Recorded name -> published name.
    loop : bool
        Start again from the offset after the end.
    """

    rate: float = 1.0
    start_offset_s: float = 0.0
    duration_s: float = 0.0
    topics: TopicFilter = TopicFilter()
    remap: tuple = ()
    loop: bool = False

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise LctFfError(f'rate {self.rate!r} must be a finite factor > 0')
        if not (math.isfinite(self.start_offset_s) and self.start_offset_s >= 0):
            raise LctFfError(f'start_offset_s {self.start_offset_s!r} must be >= 0')
        if not (math.isfinite(self.duration_s) and self.duration_s >= 0):
            raise LctFfError(f'duration_s {self.duration_s!r} must be >= 0 (0 = all)')
        if isinstance(self.remap, dict):
            object.__setattr__(self, 'remap', tuple(sorted(self.remap.items())))

    @property
    def remap_map(self) -> dict[str, str]:
        return dict(self.remap)


@dataclass(frozen=True)
class Scheduled:
    """One message to publish: wall offset from playback start (s), output topic, raw."""

    wall_s: float
    topic: str
    bag_time_ns: int
    raw: RawMessage
    loop_index: int


def window_ns(path, settings: PlaybackSettings) -> tuple[int, int]:
    """``(begin, end)`` bag log times (ns) of the played window; end inclusive."""
    info = bag_info(path)
    begin = info.start_ns + round(settings.start_offset_s * 1e9)
    end = info.end_ns if settings.duration_s == 0 else begin + round(settings.duration_s * 1e9)
    return begin, min(end, info.end_ns)


def played_topics(path, settings: PlaybackSettings) -> dict[str, tuple[str, list]]:
    """``{output topic: (type, offered_qos)}`` of the topics that will be played."""
    remap = settings.remap_map
    out = {}
    for t in bag_info(path).topics.values():
        if settings.topics.accepts(t.name):
            out[remap.get(t.name, t.name)] = (t.type, t.offered_qos, t.name)
    return out


def schedule(path, settings: PlaybackSettings, max_loops: int | None = None
             ) -> Iterator[Scheduled]:
    """The messages to publish, in order, with their wall offsets (rate applied).

    A loop restarts the window right after the previous pass ended (plus one mean message
    interval, so the last and first messages do not coincide).
    """
    begin, end = window_ns(path, settings)
    if end < begin:
        return
    remap = settings.remap_map
    names = [t for t in bag_info(path).topics if settings.topics.accepts(t)]
    if not names:
        return
    span_ns = end - begin
    loop = 0
    offset_s = 0.0
    while max_loops is None or loop < max_loops:
        n = 0
        for m in iter_raw(path, names):
            if m.log_time_ns < begin or m.log_time_ns > end:
                continue
            n += 1
            yield Scheduled(offset_s + (m.log_time_ns - begin) * 1e-9 / settings.rate,
                            remap.get(m.topic, m.topic), m.log_time_ns, m, loop)
        loop += 1
        if not settings.loop or n == 0:
            return
        gap_ns = span_ns / max(n - 1, 1)
        offset_s += (span_ns + gap_ns) * 1e-9 / settings.rate
