"""``recorder``: every topic of the graph (or a selection) into a rosbag2 MCAP bag.

Subscribes raw (``raw=True``: the serialised CDR is written untouched, no deserialisation)
to each topic it discovers, re-checking the graph every ``discovery_period_s`` so topics that
appear later are picked up. Each subscription's QoS is adapted to what the topic's publishers
offer (:func:`lct_ff.bag.qos.adapt_to_offers`), so no publisher is refused, with a history of
``queue_depth``. Log time = receive time (wall clock), publish time = ``header.stamp`` where
the message starts with a Header. Writing is done by :class:`lct_ff.bag.BagWriter`;
SIGINT/SIGTERM end the spin loop and :meth:`RecorderNode.close` finishes the bag.

A full disk is an error, once: the first ``OSError`` of a write (``ENOSPC``, ``EDQUOT``,
``EIO``, ``EFBIG``) stops the recording; the bag is closed at once with its last chunk,
summary, ``metadata.yaml`` and a ``lct_ff.recording`` record saying it is incomplete
(:meth:`lct_ff.bag.BagWriter.close_after_error`, using the space the writer held back); one
ERROR line names the bag, the error and the free space; ``/diagnostics`` reports ERROR
("recording stopped") from then on, with the messages dropped since. The node and the graph
keep running. Before that, the free space is checked every ``space_check_period_s``: WARN
(logged once, then on ``/diagnostics``) when it is below ``low_space_bytes`` or below
``low_space_s`` seconds of recording at the rate measured since the last check.

Why this file is longer than 250 lines: the bag itself is :mod:`lct_ff.bag` (writer, QoS
adaptation, message definitions); what stays is the recorder's own contract that nothing
recorded is lost: discovery and QoS re-adaptation as publishers come and go, the raw
subscriptions, and the full-disk path (space checks, the first failed write closing the bag
with its metadata, the ERROR status), each short, kept together because they share the
writer and the subscriptions.
"""
from __future__ import annotations

from datetime import datetime
import importlib
import os
from pathlib import Path
import shutil
import sys
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lct_ff.bag import BagWriter, BagWriterSettings
from lct_ff.bag.msgdef import full_definition, has_header_first, header_stamp_ns
from lct_ff.bag.qos import adapt_to_offers, qos_dict
from lct_ff.bag.select import TopicFilter
from lct_ff.errors import LctFfError
from lct_ff.ros.diagnostics import ERROR, OK, WARN, Diagnostics
from lct_ff.ros.node import LctNode
from lct_ff.ros.params import Param, ParameterSet
from lct_ff.ros.realtime import OBSERVER_REALTIME_PARAMS
from lct_ff.ros.runner import main_for

#: MCAP metadata record holding the run's parameter files ({path: YAML text})
PARAMETERS_METADATA = 'lct_ff.parameters'

PARAMS = [
    Param('output', '', 'Bag directory to create; empty = rosbag2_YYYY_MM_DD-HH_MM_SS in the '
          'working directory.', read_only=True),
    Param('topics', [''], 'Exact topic names to record (empty strings ignored); with none, '
          'every topic matching include_regex.', read_only=True),
    Param('include_regex', '', 'Regular expression (full match) of further topics to record; '
          'empty = all topics when no explicit list is given.', read_only=True),
    Param('exclude_regex', '', 'Regular expression (full match) of topics never recorded.',
          read_only=True),
    Param('include_hidden', False, 'Also record hidden topics (a name part starting with _).',
          read_only=True),
    Param('compression', 'zstd', 'Chunk compression.', choices=('zstd', 'lz4', 'none'),
          read_only=True),
    Param('chunk_size_bytes', 262144, 'Uncompressed chunk size (bytes); also the most a hard '
          'kill can lose.', min_value=1024, max_value=1 << 30, read_only=True),
    Param('max_file_size_bytes', 0, 'Split into a new .mcap file at this size (bytes); 0 = '
          'never.', min_value=0, max_value=1 << 40, read_only=True),
    Param('max_file_duration_s', 0.0, 'Split into a new .mcap file after this long (s); 0 = '
          'never.', min_value=0.0, max_value=1e7, read_only=True),
    Param('flush_period_s', 1.0, 'Write the open chunk once it holds messages this old (s); '
          '0 = only full chunks.', min_value=0.0, max_value=3600.0, read_only=True),
    Param('discovery_period_s', 0.5, 'How often the graph is searched for new topics (s).',
          min_value=0.05, max_value=60.0, read_only=True),
    Param('queue_depth', 1000, 'Subscription history depth (messages) per topic.',
          min_value=1, max_value=100000, read_only=True),
    Param('low_space_bytes', 100_000_000, 'WARN when the bag\'s filesystem has less free '
          'space than this (bytes); 0 = no byte threshold.', min_value=0, max_value=1 << 50,
          read_only=True),
    Param('low_space_s', 60.0, 'WARN when the free space lasts less than this long (s) at '
          'the measured recording rate; 0 = no time threshold.', min_value=0.0,
          max_value=1e7, read_only=True),
    Param('space_check_period_s', 1.0, 'How often the free space is checked (s).',
          min_value=0.05, max_value=3600.0, read_only=True),
    Param('embed_files', [''], 'Parameter files stored in the bag (MCAP metadata '
          f'{PARAMETERS_METADATA!r}) besides every --params-file the process was started '
          'with, so `lct-ff regress` re-runs with the parameters of the run.', read_only=True),
]
# real-time below the chain, memory not locked: lct_ff.ros.realtime.OBSERVER_REALTIME_PARAMS
PARAMS += OBSERVER_REALTIME_PARAMS


def _validate(values: dict) -> None:
    TopicFilter(tuple(values['topics']), values['include_regex'], values['exclude_regex'])


def import_message_type(type_name: str):
    """``'pkg/msg/Type'`` -> the generated Python class."""
    parts = type_name.split('/')
    if len(parts) != 3:
        raise LctFfError(f'message type {type_name!r} is not pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise LctFfError(f'message type {type_name!r} is not installed: {exc}') from None


def type_hash_str(type_hash) -> str:
    """``rclpy.type_hash.TypeHash`` as rosbag2 writes it (``RIHS01_<hex>``)."""
    try:
        if type_hash.version == 1:
            return 'RIHS01_' + bytes(type_hash.value).hex()
    except AttributeError:
        pass
    return ''


def params_files(argv: list[str]) -> list[str]:
    """The ``--params-file FILE`` arguments in a command line (after ``--ros-args``)."""
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']


def default_bag_name() -> str:
    return datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


class RecorderNode(LctNode):
    """Thin node: graph discovery and raw subscriptions; the bag layer writes."""

    NODE_NAME = 'recorder'

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.params = ParameterSet(self, PARAMS, _validate)
        p = self.params
        self.filter = TopicFilter(tuple(p['topics']), p['include_regex'], p['exclude_regex'],
                                  p['include_hidden'])
        settings = BagWriterSettings(
            compression=p['compression'], chunk_size_bytes=p['chunk_size_bytes'],
            max_file_size_bytes=p['max_file_size_bytes'],
            max_file_duration_s=p['max_file_duration_s'], flush_period_s=p['flush_period_s'])
        self.writer = BagWriter(p['output'] or default_bag_name(), settings)
        self.bag_dir = self.writer.bag_dir
        self._embed_parameter_files([f for f in p['embed_files'] if f] + params_files(sys.argv))
        self.subscriptions_by_topic: dict[str, object] = {}
        self.msg_classes: dict[str, type] = {}
        self.callbacks: dict[str, object] = {}
        self.sub_qos: dict[str, dict] = {}
        self.skipped: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        #: the write error that stopped the recording (its ERROR line), else ''
        self.failed = ''
        self.dropped_after_error = 0
        self.low_space = ''
        self._space_last = (time.monotonic(), self._bytes_written())
        self.diag = Diagnostics(self, self._status)
        self.discover()
        self.create_timer(p['discovery_period_s'], self.discover)
        if p['flush_period_s'] > 0:
            # a quiet graph must not keep a chunk in memory forever
            self.create_timer(p['flush_period_s'], self._flush)
        self.create_timer(p['space_check_period_s'], self.check_space)
        self.get_logger().info(f'recording into {self.bag_dir}')
        self.check_space()

    def _bytes_written(self) -> int:
        return sum(f.stat().st_size for f in self.writer.files if f.exists())

    def free_bytes(self) -> int | None:
        try:
            return shutil.disk_usage(self.bag_dir).free
        except OSError:
            return None

    def check_space(self) -> None:
        """The low-space warning (module docstring): before the disk is full."""
        if self.failed or self._closed:
            return
        free = self.free_bytes()
        now, written = time.monotonic(), self._bytes_written()
        t0, w0 = self._space_last
        self._space_last = (now, written)
        if free is None:
            return
        rate = (written - w0) / (now - t0) if now > t0 else 0.0
        p = self.params
        usable = free           # the writer's reserve is allocated: not counted in it
        lasts_s = usable / rate if rate > 0 else float('inf')
        reasons = []
        if p['low_space_bytes'] and usable < p['low_space_bytes']:
            reasons.append(f'below {p["low_space_bytes"] / 1e6:g} MB')
        if p['low_space_s'] and lasts_s < p['low_space_s']:
            reasons.append(f'{lasts_s:.0f} s of recording at {rate / 1e3:.0f} kB/s')
        text = (f'low disk space for {self.bag_dir}: {usable / 1e6:.1f} MB free ('
                + ', '.join(reasons) + ')') if reasons else ''
        if text and not self.low_space:
            self.get_logger().warning(text)
        self.low_space = text

    def _flush(self) -> None:
        if self.failed or self._closed:
            return
        try:
            self.writer.flush()
        except OSError as exc:
            self._write_failed(exc, 'flush')

    def _write_failed(self, exc: OSError, topic: str) -> None:
        """The first write error: close the bag (readable, marked incomplete), ERROR once."""
        free = self.free_bytes()
        stopped = time.time_ns()
        reason = (f'{os.strerror(exc.errno) if exc.errno else exc} writing {topic} '
                  f'({exc.__class__.__name__} errno {exc.errno})')
        ok = self.writer.close_after_error(reason, stopped)
        n = self.writer.message_count
        state = (f'the bag is closed with its summary and metadata ({n} messages), '
                 f'marked incomplete' if ok else
                 f'the bag could not be finished either: lct-ff bag recover {self.bag_dir}')
        self.failed = (f'recording stopped: {reason} in {self.writer.current_path}; '
                       f'{"unknown" if free is None else f"{free} bytes"} free on its '
                       f'filesystem; {state}; later messages are dropped')
        self.get_logger().error(self.failed)

    def _embed_parameter_files(self, files: list[str]) -> None:
        data = {}
        for f in dict.fromkeys(files):
            try:
                data[str(Path(f).resolve())] = Path(f).read_text()
            except OSError as exc:
                self.get_logger().warning(f'cannot embed parameter file {f}: {exc}')
        if data:
            self.writer.add_metadata(PARAMETERS_METADATA, data)

    def _status(self):
        values = {'bag': str(self.bag_dir), 'messages': self.writer.message_count,
                  'free_bytes': self.free_bytes() or 0,
                  'dropped_after_error': self.dropped_after_error}
        values.update({f'skipped/{t}': r for t, r in self.skipped.items()})
        if self.failed:
            return ERROR, self.failed, values
        level = WARN if self.skipped or self.low_space else OK
        msg = (f'recording {len(self.subscriptions_by_topic)} topics'
               + (f'; {len(self.skipped)} skipped' if self.skipped else '')
               + (f'; {self.low_space}' if self.low_space else ''))
        return level, msg, values

    def discover(self) -> None:
        """Subscribe to every accepted topic that has a publisher and no subscription yet."""
        if self._closed:
            return
        for name, types in self.get_topic_names_and_types():
            if name in self.subscriptions_by_topic:
                self._readapt(name)
                continue
            if name in self.skipped:
                continue
            if not self.filter.accepts(name):
                continue
            if len(types) != 1:
                self._skip(name, f'several types on one topic: {types}')
                continue
            infos = self.get_publishers_info_by_topic(name)
            if not infos:
                continue   # subscribers only: the offered QoS is not known yet
            self._subscribe(name, types[0], infos)

    def _readapt(self, name: str) -> None:
        """A publisher that joined later with weaker QoS (best effort, volatile) would be
        refused by the current subscription: subscribe again with QoS that accepts it."""
        offers = [qos_dict(i.qos_profile) for i in self.get_publishers_info_by_topic(name)]
        if not offers:
            return
        adapted = adapt_to_offers(offers)
        old = self.sub_qos[name]
        weaker = {k: v for k, v in adapted.items()
                  if v != old[k] and v in ('best_effort', 'volatile')}
        if not weaker:
            return
        new = {**old, **weaker}
        self.destroy_subscription(self.subscriptions_by_topic[name])
        self.subscriptions_by_topic[name] = self.create_subscription(
            self.msg_classes[name], name, self.callbacks[name], self._qos(new), raw=True)
        self.sub_qos[name] = new
        self.get_logger().warning(f'{name}: a publisher offers {weaker}; subscribed again '
                                  f'with {new} (samples in between may be missing)')

    def _qos(self, adapted: dict) -> QoSProfile:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=int(self.params['queue_depth']),
            reliability=(ReliabilityPolicy.RELIABLE if adapted['reliability'] == 'reliable'
                         else ReliabilityPolicy.BEST_EFFORT),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL
                        if adapted['durability'] == 'transient_local'
                        else DurabilityPolicy.VOLATILE))

    def _skip(self, name: str, reason: str) -> None:
        self.skipped[name] = reason
        self.get_logger().warning(f'not recording {name}: {reason}')

    def _subscribe(self, name: str, type_name: str, infos) -> None:
        try:
            msg_cls = import_message_type(type_name)
            definition = full_definition(type_name)
            stamped = has_header_first(type_name)
        except LctFfError as exc:
            self._skip(name, str(exc))
            return
        offers = [qos_dict(i.qos_profile) for i in infos]
        adapted = adapt_to_offers(offers)
        self.writer.add_topic(name, type_name, offers, type_hash_str(infos[0].topic_type_hash),
                              definition)
        self.counts[name] = 0
        write = self.writer.write

        def on_raw(data: bytes, _name=name, _stamped=stamped) -> None:
            if self.failed:
                self.dropped_after_error += 1
                return
            t_ns = time.time_ns()
            publish = header_stamp_ns(data) if _stamped else None
            try:
                write(_name, data, t_ns, publish)
            except OSError as exc:      # a full disk: once (module docstring)
                self._write_failed(exc, _name)
                return
            except LctFfError as exc:   # writer closed during shutdown
                self.get_logger().warning(f'dropped a message on {_name}: {exc}',
                                          throttle_duration_sec=5.0)
                return
            self.counts[_name] += 1

        self.msg_classes[name], self.callbacks[name], self.sub_qos[name] = \
            msg_cls, on_raw, adapted
        self.subscriptions_by_topic[name] = self.create_subscription(
            msg_cls, name, on_raw, self._qos(adapted), raw=True)
        self.get_logger().info(f'recording {name} [{type_name}] '
                               f'({adapted["reliability"]}, {adapted["durability"]})')

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self.failed:
                print(f'[recorder] {self.failed}; {self.dropped_after_error} messages dropped '
                      'since', file=sys.stderr, flush=True)
                return
            try:
                bag = self.writer.close()
            except OSError as exc:      # the disk filled at the very end
                self._write_failed(exc, 'the summary')
                print(f'[recorder] {self.failed}', file=sys.stderr, flush=True)
                return
            # rclpy's context is already shut down here: /rosout is gone, print instead
            print(f'[recorder] closed {bag}: {self.writer.message_count} messages on '
                  f'{len(self.counts)} topics', file=sys.stderr, flush=True)


main = main_for(RecorderNode)

if __name__ == '__main__':
    sys.exit(main())
