"""Reading lct_ff / rosbag2 MCAP bags, summarising them, and recovering truncated files.

Everything here works on raw CDR and the ``ros2msg`` schemas stored in the bag (decoded with
``mcap_ros2``), so it needs no ROS installation: analysis and regression run anywhere numpy does.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
import heapq
from pathlib import Path
import shutil
import struct
import time as _time

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
import yaml

from lct_ff.bag.qos import load_qos_list
from lct_ff.bag.writer import (
    BagWriter,
    BagWriterSettings,
    TopicInfo,
    dump_metadata,
    metadata_dict,
)
from lct_ff.errors import LctFfError


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: topic, ``pkg/msg/Type``, times (ns since epoch) and CDR bytes."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0


def bag_files(path) -> list[Path]:
    """The ``.mcap`` files of a bag: a directory (``metadata.yaml`` order) or one file."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise LctFfError(f'bag {str(p)!r} does not exist')
    meta = p / 'metadata.yaml'
    if meta.is_file():
        info = yaml.safe_load(meta.read_text()).get('rosbag2_bagfile_information', {})
        files = [p / f for f in info.get('relative_file_paths', [])]
        if files and all(f.is_file() for f in files):
            return files
    files = sorted(p.glob('*.mcap'))
    if not files:
        raise LctFfError(f'bag directory {str(p)!r} holds no .mcap file')
    return files


def _iter_file(path: Path, topics) -> Iterator[RawMessage]:
    with open(path, 'rb') as f:
        reader = make_reader(f)
        for schema, channel, msg in reader.iter_messages(topics=topics, log_time_order=True):
            yield RawMessage(channel.topic, schema.name if schema else '', msg.log_time,
                             msg.publish_time, bytes(msg.data), msg.sequence)


def iter_raw(path, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """All messages of a bag in log-time order (files merged), optionally only ``topics``."""
    topics = None if topics is None else list(topics)
    streams = [_iter_file(f, topics) for f in bag_files(path)]
    if len(streams) == 1:
        yield from streams[0]
        return
    yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)


def iter_decoded(path, topics: Iterable[str] | None = None) -> Iterator[tuple[RawMessage, object]]:
    """``(raw, decoded)`` pairs; decoded objects carry the message fields as attributes."""
    topics = None if topics is None else list(topics)
    factory = DecoderFactory()
    for f in bag_files(path):
        with open(f, 'rb') as fh:
            reader = make_reader(fh, decoder_factories=[factory])
            for schema, channel, msg, obj in reader.iter_decoded_messages(
                    topics=topics, log_time_order=True):
                yield (RawMessage(channel.topic, schema.name, msg.log_time, msg.publish_time,
                                  bytes(msg.data), msg.sequence), obj)


def read_metadata(path, name: str) -> dict[str, str] | None:
    """The MCAP metadata record ``name`` of a bag (first file holding it), or None.

    A file without a summary (its writer was killed, or the disk filled) is read front to
    back up to its first damaged record (:func:`scan_complete`): the metadata records are
    written at the start of every file, so they survive any later damage.
    """
    for f in bag_files(path):
        with open(f, 'rb') as fh:
            try:
                for m in make_reader(fh).iter_metadata():
                    if m.name == name:
                        return dict(m.metadata)
                continue
            except (McapError, EOFError, ValueError):
                pass
        found = scan_complete(f)[6].get(name)
        if found is not None:
            return found
    return None


@dataclass
class TopicSummary:
    name: str
    type: str
    message_count: int
    offered_qos: list = field(default_factory=list)
    type_hash: str = ''
    #: log times (ns) of the topic's first and last message (0 when it has none)
    first_ns: int = 0
    last_ns: int = 0

    @property
    def rate_hz(self) -> float:
        """Messages per second over the topic's own first-to-last span (not the whole bag's:
        a topic that starts late, or a 1 Hz one in a bag with a lead, is not diluted)."""
        span = (self.last_ns - self.first_ns) * 1e-9
        return (self.message_count - 1) / span if self.message_count > 1 and span > 0 else 0.0


@dataclass
class BagInfo:
    """Summary of a bag (what ``ros2 bag info`` prints)."""

    files: list[Path]
    start_ns: int
    end_ns: int
    message_count: int
    topics: dict[str, TopicSummary]
    chunk_count: int
    compression: set[str]
    size_bytes: int
    ros_distro: str = ''

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def format(self) -> str:
        """The layout of ``ros2 bag info`` (Jazzy), plus a compression line and each topic's
        rate over its own first-to-last span (lct-ff only)."""
        pad = ' ' * 19
        names = [f.name for f in self.files]
        lines = ['', f'Files:             {names[0] if names else ""}']
        lines += [pad + n for n in names[1:]]
        lines += [f'Bag size:          {format_size(self.size_bytes)}',
                  'Storage id:        mcap',
                  f'ROS Distro:        {self.ros_distro}',
                  f'Compression:       {"/".join(sorted(self.compression)) or "none"} '
                  f'({self.chunk_count} chunks)',
                  f'Duration:          {format_ns(self.end_ns - self.start_ns)}s',
                  f'Start:             {format_time(self.start_ns)}',
                  f'End:               {format_time(self.end_ns)}',
                  f'Messages:          {self.message_count}']
        topics = sorted(self.topics.values(), key=lambda t: t.name)
        w_name = max((len(t.name) for t in topics), default=0)
        w_type = max((len(t.type) for t in topics), default=0)
        w_count = max((len(str(t.message_count)) for t in topics), default=0)
        for i, t in enumerate(topics):
            head = 'Topic information: ' if i == 0 else pad
            lines.append(f'{head}Topic: {t.name:<{w_name}} | Type: {t.type:<{w_type}} | '
                         f'Count: {t.message_count:<{w_count}} | Serialization Format: cdr | '
                         f'Rate: {t.rate_hz:.2f} Hz')
        if not topics:
            lines.append('Topic information: ')
        lines += ['Service:           0', 'Service information: ']
        return '\n'.join(lines)


def format_ns(ns: int) -> str:
    """``s.nnnnnnnnn`` of a duration in ns, as rosbag2 prints it."""
    ns = max(0, int(ns))
    return f'{ns // 10**9}.{ns % 10**9:09d}'


def format_time(ns: int) -> str:
    """``Mon dd yyyy hh:mm:ss.nnnnnnnnn (s.nnnnnnnnn)`` in local time, as rosbag2 prints it."""
    sec, nsec = divmod(int(ns), 10**9)
    t = _time.localtime(sec)
    return (f'{_time.strftime("%b", t)} {t.tm_mday:>2} {t.tm_year} '
            f'{_time.strftime("%H:%M:%S", t)}.{nsec:09d} ({sec}.{nsec:09d})')


def format_size(n: int) -> str:
    """Bytes with binary units and one decimal (``16.4 MiB``), as rosbag2 prints them."""
    size, unit = float(n), 'B'
    for u in ('KiB', 'MiB', 'GiB', 'TiB'):
        if size < 1024:
            break
        size, unit = size / 1024, u
    return f'{size:.1f} {unit}' if unit != 'B' else f'{int(size)} B'


def _channel_spans(fh, summary) -> dict[int, tuple[int, int]]:
    """``{channel id: (first, last log time)}`` from the chunks' message indexes (16 bytes per
    message, no chunk decompressed); channels of a file without indexes are missing."""
    spans: dict[int, tuple[int, int]] = {}
    for ci in summary.chunk_indexes:
        for cid, off in ci.message_index_offsets.items():
            fh.seek(off)
            head = fh.read(9 + 6)
            if len(head) < 15 or head[0] != 0x07:          # opcode MESSAGE_INDEX
                continue
            n = struct.unpack_from('<I', head, 11)[0] // 16
            data = fh.read(n * 16)
            times = struct.unpack(f'<{2 * n}Q', data[:n * 16])[0::2] if n else ()
            if times:
                lo, hi = min(times), max(times)
                a, b = spans.get(cid, (lo, hi))
                spans[cid] = (min(a, lo), max(b, hi))
    return spans


def bag_info(path) -> BagInfo:
    """Summary from the MCAP summary sections (no message is read)."""
    files = bag_files(path)
    topics: dict[str, TopicSummary] = {}
    start, end, count, chunks, comp = None, None, 0, 0, set()
    for f in files:
        with open(f, 'rb') as fh:
            try:
                summary = make_reader(fh).get_summary()
            except (McapError, EOFError, ValueError):
                summary = None   # a file without a valid footer: its writer was killed
        if summary is None or summary.statistics is None:
            raise LctFfError(f'{str(f)!r} has no summary (killed writer?): run '
                             f'`lct-ff bag recover {f}`')
        st = summary.statistics
        if st.message_count:
            start = st.message_start_time if start is None else min(start, st.message_start_time)
            end = st.message_end_time if end is None else max(end, st.message_end_time)
        count += st.message_count
        chunks += len(summary.chunk_indexes)
        comp |= {c.compression for c in summary.chunk_indexes if c.compression}
        with open(f, 'rb') as fh:
            spans = _channel_spans(fh, summary)
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            t = topics.setdefault(ch.topic, TopicSummary(
                ch.topic, schema.name if schema else '', 0,
                load_qos_list(ch.metadata.get('offered_qos_profiles', '')),
                ch.metadata.get('topic_type_hash', '')))
            n = st.channel_message_counts.get(cid, 0)
            t.message_count += n
            if n and cid in spans:
                lo, hi = spans[cid]
                t.first_ns = lo if not t.first_ns else min(t.first_ns, lo)
                t.last_ns = max(t.last_ns, hi)
    return BagInfo(files, start or 0, end or 0, count, topics, chunks, comp,
                   sum(f.stat().st_size for f in files), _ros_distro(path))


def _ros_distro(path) -> str:
    p = Path(path)
    meta = p / 'metadata.yaml' if p.is_dir() else p.parent / 'metadata.yaml'
    try:
        info = yaml.safe_load(meta.read_text()).get('rosbag2_bagfile_information', {})
        return str(info.get('ros_distro', '') or '')
    except (OSError, AttributeError, yaml.YAMLError):
        return ''


@dataclass
class RecoveryReport:
    """What :func:`recover` found: messages and chunks kept, bytes after the last good chunk."""

    source: Path
    output: Path
    messages: int
    chunks: int
    lost_bytes: int
    stop_reason: str
    #: names of the metadata records carried over (``lct_ff.parameters``: the run's files)
    metadata: tuple = ()

    def format(self) -> str:
        kept = ', '.join(self.metadata) if self.metadata else 'none'
        return (f'recovered {self.messages} messages in {self.chunks} complete chunks from '
                f'{self.source} into {self.output}; metadata kept: {kept}; '
                f'{self.lost_bytes} trailing bytes unreadable ({self.stop_reason})')


def scan_complete(path) -> tuple[list[Schema], list[Channel], list[Message], int, int, str,
                                 dict[str, dict[str, str]]]:
    """Read a possibly truncated MCAP file front to back, stopping at the first damaged record.

    Returns schemas, channels, messages of every complete (CRC-valid) chunk, the chunk count,
    the number of bytes after the last good record, why reading stopped, and the metadata
    records read (``{name: {key: value}}``, e.g. ``lct_ff.parameters``; the first of each
    name).
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: dict[str, dict[str, str]] = {}
    chunks = 0
    good_end = 0
    reason = 'end of file'
    with open(path, 'rb') as fh:
        reader = StreamReader(fh, emit_chunks=True, validate_crcs=False)
        try:
            for rec in reader.records:
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else [rec]
                for r in inner:
                    if isinstance(r, Schema):
                        schemas[r.id] = r
                    elif isinstance(r, Channel):
                        channels[r.id] = r
                    elif isinstance(r, Message):
                        messages.append(r)
                    elif isinstance(r, Metadata):
                        metadata.setdefault(r.name, dict(r.metadata))
                chunks += isinstance(rec, Chunk)
                good_end = fh.tell()
        except (McapError, EOFError, ValueError, OSError, RuntimeError) as exc:
            # a truncated record raises EndOfFile, a torn chunk a CRC or decompression error
            reason = f'{type(exc).__name__}: {exc}'.strip().rstrip(':')
        except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own types on torn data
            reason = f'{type(exc).__name__}: {exc}'
        size = fh.seek(0, 2)
    return list(schemas.values()), list(channels.values()), messages, chunks, \
        max(0, size - good_end), reason, metadata


def recover(path, output=None, settings: BagWriterSettings | None = None) -> RecoveryReport:
    """Turn an MCAP file whose writer died (no summary, torn last chunk) into a valid bag.

    Parameters
    ----------
    path : path
        The damaged ``.mcap`` file.
    output : path, optional
        Bag directory to write; default ``<file stem>_recovered`` beside the file.
    settings : BagWriterSettings, optional
        Chunking/compression of the new bag.
    """
    src = Path(path)
    if not src.is_file():
        raise LctFfError(f'{str(src)!r} is not a file')
    out = Path(output) if output else src.with_name(src.stem + '_recovered')
    schemas, channels, messages, chunks, lost, reason, metadata = scan_complete(src)
    by_schema = {s.id: s for s in schemas}
    writer = BagWriter(out, settings or BagWriterSettings(flush_period_s=0.0))
    # the run's own records (lct_ff.parameters: what `lct-ff regress` re-runs with); the
    # rosbag2 record describes the damaged file and is written afresh at close
    for name, data in metadata.items():
        if name != 'rosbag2':
            writer.add_metadata(name, data)
    topic_of: dict[int, str] = {}
    for ch in channels:
        s = by_schema.get(ch.schema_id)
        if s is None:
            continue
        writer.add_topic(ch.topic, s.name, load_qos_list(ch.metadata.get(
            'offered_qos_profiles', '')), ch.metadata.get('topic_type_hash', ''),
            definition=s.data.decode('utf-8'))
        topic_of[ch.id] = ch.topic
    messages.sort(key=lambda m: m.log_time)
    n = 0
    for m in messages:
        if m.channel_id in topic_of:
            writer.write(topic_of[m.channel_id], m.data, m.log_time, m.publish_time)
            n += 1
    writer.close()
    return RecoveryReport(src, out, n, chunks, lost, reason,
                          tuple(k for k in metadata if k != 'rosbag2'))


def _has_summary(path: Path) -> bool:
    with open(path, 'rb') as fh:
        try:
            return make_reader(fh).get_summary() is not None
        except (McapError, EOFError, ValueError):
            return False


def recover_bag_dir(bag_dir) -> list[RecoveryReport]:
    """Repair a bag directory in place: every ``.mcap`` without a summary (the file a killed
    writer was writing) is replaced by its recovered complete chunks (the original is kept
    as ``*.mcap.truncated``), then ``metadata.yaml`` is written for all files."""
    # lazy: tempfile takes ~6 ms to import; only recover_bag_dir() needs it
    import tempfile

    d = Path(bag_dir)
    files = sorted(d.glob('*.mcap'), key=lambda f: (len(f.name), f.name))
    if not files:
        raise LctFfError(f'{str(d)!r} holds no .mcap file')
    reports = []
    for f in files:
        if _has_summary(f):
            continue
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            report = recover(f, Path(tmp) / 'r')
            broken = f.with_name(f.name + '.truncated')
            f.rename(broken)
            shutil.move(str(next((Path(tmp) / 'r').glob('*.mcap'))), f)
        reports.append(RecoveryReport(f, f, report.messages, report.chunks,
                                      report.lost_bytes, report.stop_reason, report.metadata))
    topics: dict[str, TopicInfo] = {}
    rows = []
    for f in files:
        fi = bag_info(f)
        rows.append((f.name, fi.start_ns, fi.end_ns, fi.message_count))
        for t in fi.topics.values():
            ti = topics.setdefault(t.name, TopicInfo(t.name, t.type, t.offered_qos, t.type_hash))
            ti.message_count += t.message_count
    (d / 'metadata.yaml').write_text(dump_metadata(metadata_dict(list(topics.values()), rows)))
    return reports
