"""Reading lct_ff / rosbag2 MCAP bags, summarising them, and recovering truncated files.

Everything here works on raw CDR and the ``ros2msg`` schemas stored in the bag (decoded with
``mcap_ros2``), so it needs no ROS installation: analysis and regression run anywhere numpy does.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
import heapq
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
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
    """The MCAP metadata record ``name`` of a bag (first file holding it), or None."""
    for f in bag_files(path):
        with open(f, 'rb') as fh:
            try:
                for m in make_reader(fh).iter_metadata():
                    if m.name == name:
                        return dict(m.metadata)
            except (McapError, EOFError, ValueError):
                continue
    return None


@dataclass
class TopicSummary:
    name: str
    type: str
    message_count: int
    offered_qos: list = field(default_factory=list)
    type_hash: str = ''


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

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def format(self) -> str:
        lines = [f'files:      {", ".join(str(f) for f in self.files)}',
                 f'size:       {self.size_bytes / 1e6:.3f} MB',
                 f'storage:    mcap ({self.chunk_count} chunks, '
                 f'{"/".join(sorted(self.compression)) or "uncompressed"})',
                 f'duration:   {self.duration_s:.3f} s',
                 f'start:      {self.start_ns // 10**9}.{self.start_ns % 10**9:09d} s '
                 'since epoch',
                 f'messages:   {self.message_count}',
                 'topics:']
        w = max((len(t) for t in self.topics), default=0)
        for t in sorted(self.topics.values(), key=lambda t: t.name):
            rate = t.message_count / self.duration_s if self.duration_s > 0 else 0.0
            lines.append(f'  {t.name:<{w}}  {t.type:<36} {t.message_count:>8} msgs '
                         f'{rate:9.2f} Hz')
        return '\n'.join(lines)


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
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            t = topics.setdefault(ch.topic, TopicSummary(
                ch.topic, schema.name if schema else '', 0,
                load_qos_list(ch.metadata.get('offered_qos_profiles', '')),
                ch.metadata.get('topic_type_hash', '')))
            t.message_count += st.channel_message_counts.get(cid, 0)
    return BagInfo(files, start or 0, end or 0, count, topics, chunks, comp,
                   sum(f.stat().st_size for f in files))


@dataclass
class RecoveryReport:
    """What :func:`recover` found: messages and chunks kept, bytes after the last good chunk."""

    source: Path
    output: Path
    messages: int
    chunks: int
    lost_bytes: int
    stop_reason: str

    def format(self) -> str:
        return (f'recovered {self.messages} messages in {self.chunks} complete chunks from '
                f'{self.source} into {self.output}; {self.lost_bytes} trailing bytes '
                f'unreadable ({self.stop_reason})')


def scan_complete(path) -> tuple[list[Schema], list[Channel], list[Message], int, int, str]:
    """Read a possibly truncated MCAP file front to back, stopping at the first damaged record.

    Returns schemas, channels, messages of every complete (CRC-valid) chunk, the chunk count,
    the offset where good data ends and why reading stopped.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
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
                chunks += isinstance(rec, Chunk)
                good_end = fh.tell()
        except (McapError, EOFError, ValueError, OSError, RuntimeError) as exc:
            # a truncated record raises EndOfFile, a torn chunk a CRC or decompression error
            reason = f'{type(exc).__name__}: {exc}'.strip().rstrip(':')
        except Exception as exc:  # noqa: BLE001 - zstd/lz4 raise their own types on torn data
            reason = f'{type(exc).__name__}: {exc}'
        size = fh.seek(0, 2)
    return list(schemas.values()), list(channels.values()), messages, chunks, \
        max(0, size - good_end), reason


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
    schemas, channels, messages, chunks, lost, reason = scan_complete(src)
    by_schema = {s.id: s for s in schemas}
    writer = BagWriter(out, settings or BagWriterSettings(flush_period_s=0.0))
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
    return RecoveryReport(src, out, n, chunks, lost, reason)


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
    import shutil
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
                                      report.lost_bytes, report.stop_reason))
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
