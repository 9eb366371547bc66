"""rosbag2-compatible MCAP bag writer (storage ``mcap``, profile ``ros2``, metadata version 9).

A bag is a directory ``NAME/`` holding ``NAME_0.mcap``, ``NAME_1.mcap``, ... and a
``metadata.yaml``, as ``ros2 bag record`` writes it. Messages are raw serialised CDR; each
topic becomes one MCAP channel (message encoding ``cdr``, metadata ``offered_qos_profiles``
and ``topic_type_hash``) over a schema named ``pkg/msg/Type`` with encoding ``ros2msg``
holding the full definition (:func:`lct_ff.bag.msgdef.full_definition`).

Crash safety: chunks go straight to the operating system (no user-space buffer), so a writer
killed with SIGKILL leaves every complete chunk on disk; :func:`lct_ff.bag.reader.recover`
turns such a file into a valid bag. ``flush_period_s`` bounds how much recent data a crash
can cost when traffic is slow to fill a chunk.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import time

from mcap.writer import CompressionType, Writer
import yaml

from lct_ff.bag.msgdef import full_definition, split_type_name
from lct_ff.bag.qos import dump_qos_list
from lct_ff.errors import LctFfError

METADATA_VERSION = 9
ROS_DISTRO = 'jazzy'
LIBRARY = 'lct_ff bag writer (mcap python)'
_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}


@dataclass(frozen=True)
class BagWriterSettings:
    """How a bag is written.

    Parameters
    ----------
    compression : {'zstd', 'lz4', 'none'}
        Per-chunk compression.
    chunk_size_bytes : int
        Uncompressed size at which a chunk is closed and written (> 0). At most this much
        recent data is lost when the writer is killed hard.
    max_file_size_bytes : int
        Start a new ``.mcap`` file once the current one reaches this size; 0 = never.
    max_file_duration_s : float
        Start a new file once its messages span this long (log time); 0 = never.
    flush_period_s : float
        Close the open chunk once it holds messages older than this (log time, s); 0 = only
        when full.
    """

    compression: str = 'zstd'
    chunk_size_bytes: int = 256 * 1024
    max_file_size_bytes: int = 0
    max_file_duration_s: float = 0.0
    flush_period_s: float = 1.0

    def __post_init__(self):
        if self.compression not in _COMPRESSION:
            raise LctFfError(f'compression {self.compression!r} is not one of '
                             f'{sorted(_COMPRESSION)}')
        if int(self.chunk_size_bytes) <= 0:
            raise LctFfError(f'chunk_size_bytes {self.chunk_size_bytes!r} must be > 0')
        if int(self.max_file_size_bytes) < 0:
            raise LctFfError(f'max_file_size_bytes {self.max_file_size_bytes!r} must be >= 0')
        if not float(self.max_file_duration_s) >= 0.0:
            raise LctFfError(f'max_file_duration_s {self.max_file_duration_s!r} must be >= 0')
        if not float(self.flush_period_s) >= 0.0:
            raise LctFfError(f'flush_period_s {self.flush_period_s!r} must be >= 0')


@dataclass
class TopicInfo:
    """One recorded topic: name, ``pkg/msg/Type``, offered QoS (rosbag2 v9 dicts), type hash."""

    name: str
    type: str
    offered_qos: list = field(default_factory=list)
    type_hash: str = ''
    definition: str | None = None
    message_count: int = 0


class _RawFile:
    """Unbuffered binary file: every write reaches the kernel, so SIGKILL loses nothing written.

    (mcap wraps a ``RawIOBase`` in a ``BufferedWriter``; this class is deliberately not one.)
    """

    def __init__(self, path: Path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _FileStats:
    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def add(self, t_ns: int) -> None:
        self.start_ns = t_ns if self.start_ns is None else min(self.start_ns, t_ns)
        self.end_ns = t_ns if self.end_ns is None else max(self.end_ns, t_ns)
        self.count += 1


def _time_entry(start_ns, end_ns, count) -> dict:
    start = int(start_ns or 0)
    return {'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': int((end_ns or start) - start)},
            'message_count': int(count)}


def metadata_dict(topics: list[TopicInfo], files: list, compression: str = '') -> dict:
    """The ``rosbag2_bagfile_information`` mapping (version 9) for ``metadata.yaml``.

    Parameters
    ----------
    topics : list of TopicInfo
        With their ``message_count``.
    files : list of (relative path, start_ns, end_ns, count)
    """
    starts = [f[1] for f in files if f[3]]
    ends = [f[2] for f in files if f[3]]
    start = min(starts) if starts else 0
    end = max(ends) if ends else start
    total = sum(int(f[3]) for f in files)
    info = {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(end - start)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name, 'type': t.type, 'serialization_format': 'cdr',
                'offered_qos_profiles': list(t.offered_qos),
                'type_description_hash': t.type_hash},
             'message_count': int(t.message_count)} for t in topics],
        # compression is per chunk inside MCAP (rosbag2's storage_config), not file-level
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f[0] for f in files],
        'files': [{'path': f[0], **_time_entry(f[1], f[2], f[3])} for f in files],
        'custom_data': None,
        'ros_distro': ROS_DISTRO,
    }
    return {'rosbag2_bagfile_information': info}


def dump_metadata(meta: dict) -> str:
    return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)


class BagWriter:
    """Write raw CDR messages into a rosbag2 MCAP bag directory.

    Parameters
    ----------
    bag_dir : path
        Directory to create (must not exist, or be empty).
    settings : BagWriterSettings, optional

    Examples
    --------
    >>> with BagWriter(tmp / 'run1') as w:                          # doctest: +SKIP
    ...     w.add_topic('/gyro/rate', 'geometry_msgs/msg/Vector3Stamped')
    ...     w.write('/gyro/rate', cdr_bytes, log_time_ns=t_ns, publish_time_ns=stamp_ns)
    """

    def __init__(self, bag_dir, settings: BagWriterSettings | None = None):
        self.settings = settings or BagWriterSettings()
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and (not self.bag_dir.is_dir() or any(self.bag_dir.iterdir())):
            raise LctFfError(f'bag directory {str(self.bag_dir)!r} exists and is not empty')
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.topics: dict[str, TopicInfo] = {}
        self._files: list[_FileStats] = []
        self._writer: Writer | None = None
        self._stream: _RawFile | None = None
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._chunk_first_ns: int | None = None
        self._closed = False
        self._extra_metadata: dict[str, dict[str, str]] = {}
        self._open_file()

    # -- files ------------------------------------------------------------------------------
    @property
    def current_path(self) -> Path:
        return self.bag_dir / self._files[-1].path

    def _open_file(self) -> None:
        rel = f'{self.bag_dir.name}_{len(self._files)}.mcap'
        self._files.append(_FileStats(rel))
        self._stream = _RawFile(self.bag_dir / rel)
        self._writer = Writer(self._stream, chunk_size=int(self.settings.chunk_size_bytes),
                              compression=_COMPRESSION[self.settings.compression])
        self._writer.start(profile='ros2', library=LIBRARY)
        self._channel_ids.clear()
        self._schema_ids.clear()
        self._chunk_first_ns = None
        for t in self.topics.values():
            self._register(t)
        for name, data in self._extra_metadata.items():
            self._writer.add_metadata(name, data)

    def _close_file(self) -> None:
        w = self._writer
        meta = dump_metadata(self._metadata())
        w.add_metadata('rosbag2', {'serialized_metadata': meta})
        w.finish()
        self._stream.close()
        self._writer = None

    def _register(self, t: TopicInfo) -> None:
        if t.type not in self._schema_ids:
            definition = t.definition if t.definition is not None else full_definition(t.type)
            self._schema_ids[t.type] = self._writer.register_schema(
                name=t.type, encoding='ros2msg', data=definition.encode('utf-8'))
        meta = {'offered_qos_profiles': dump_qos_list(t.offered_qos)}
        if t.type_hash:
            meta['topic_type_hash'] = t.type_hash
        self._channel_ids[t.name] = self._writer.register_channel(
            topic=t.name, message_encoding='cdr', schema_id=self._schema_ids[t.type],
            metadata=meta)

    # -- public -----------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos: list | None = None,
                  type_hash: str = '', definition: str | None = None) -> TopicInfo:
        """Declare a topic (idempotent for the same name and type).

        Parameters
        ----------
        name : str
            Topic name, ``/gyro/rate``.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos : list of dict, optional
            The publishers' QoS as rosbag2 v9 dicts (:func:`lct_ff.bag.qos.qos_dict`).
        type_hash : str
            ``RIHS01_...`` type description hash, when known.
        definition : str, optional
            The ``ros2msg`` definition; looked up from the installed ``.msg`` files if omitted.
        """
        if self._closed:
            raise LctFfError('bag writer is closed')
        pkg, ns, tname = split_type_name(type_name)
        type_name = f'{pkg}/{ns}/{tname}'
        old = self.topics.get(name)
        if old is not None:
            if old.type != type_name:
                raise LctFfError(f'topic {name!r} already recorded as {old.type!r}, '
                                 f'not {type_name!r}')
            return old
        if definition is None:
            definition = full_definition(type_name)
        t = TopicInfo(name, type_name, list(offered_qos or []), type_hash, definition)
        self.topics[name] = t
        self._sequence[name] = 0
        self._register(t)
        return t

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A named MCAP metadata record (string map), written at once into the current file
        and at the start of every later split file (e.g. the parameters of the run)."""
        if self._closed:
            raise LctFfError('bag writer is closed')
        if not name or name == 'rosbag2':
            raise LctFfError(f'metadata name {name!r} is empty or reserved')
        clean = {str(k): str(v) for k, v in data.items()}
        self._extra_metadata[name] = clean
        self._writer.add_metadata(name, clean)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialised message.

        Parameters
        ----------
        topic : str
            A topic declared with :meth:`add_topic`.
        data : bytes
            The CDR bytes, as received.
        log_time_ns : int
            Receive time, ns since the Unix epoch (rosbag2's ``recv_timestamp``).
        publish_time_ns : int, optional
            ``header.stamp`` where the message has one, else the receive time.
        """
        if self._closed:
            raise LctFfError('bag writer is closed')
        t = self.topics.get(topic)
        if t is None:
            raise LctFfError(f'topic {topic!r} was not declared with add_topic')
        log_time_ns = int(log_time_ns)
        self._maybe_split(log_time_ns)
        seq = self._sequence[topic] = self._sequence[topic] + 1
        self._writer.add_message(
            channel_id=self._channel_ids[topic], log_time=log_time_ns, data=bytes(data),
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=seq & 0xFFFF_FFFF)
        t.message_count += 1
        self._files[-1].add(log_time_ns)
        self._maybe_flush(log_time_ns)

    def _maybe_flush(self, log_time_ns: int) -> None:
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_time_ns
        period = self.settings.flush_period_s
        if period > 0 and log_time_ns - self._chunk_first_ns >= period * 1e9:
            self.flush()

    def _maybe_split(self, log_time_ns: int) -> None:
        s, f = self.settings, self._files[-1]
        if not f.count:
            return
        too_big = s.max_file_size_bytes and self._stream.tell() >= s.max_file_size_bytes
        too_long = (s.max_file_duration_s
                    and log_time_ns - f.start_ns >= s.max_file_duration_s * 1e9)
        if too_big or too_long:
            self._close_file()
            self._open_file()

    def flush(self) -> None:
        """Close the open chunk and hand it to the kernel (survives a SIGKILL after this)."""
        if self._writer is not None:
            self._writer.flush()
        self._chunk_first_ns = None

    @property
    def message_count(self) -> int:
        return sum(f.count for f in self._files)

    @property
    def files(self) -> list[Path]:
        return [self.bag_dir / f.path for f in self._files]

    def _metadata(self) -> dict:
        return metadata_dict(list(self.topics.values()),
                             [(f.path, f.start_ns, f.end_ns, f.count) for f in self._files])

    def close(self) -> Path:
        """Finish the last file and write ``metadata.yaml``; returns the bag directory."""
        if not self._closed:
            self._close_file()
            (self.bag_dir / 'metadata.yaml').write_text(dump_metadata(self._metadata()))
            self._closed = True
        return self.bag_dir

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def now_ns() -> int:
    """Wall-clock time in ns since the Unix epoch (the recorder's log time)."""
    return time.time_ns()
