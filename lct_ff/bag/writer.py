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

A full disk (``ENOSPC``, or any ``OSError`` of a write): a failed write is cut back off the
file (``ftruncate`` to where it began; a failed message index takes its chunk with it), so the
file holds only whole records and the writer's own state still matches it; the message being
written stays in the open chunk. :meth:`BagWriter.close_after_error` then frees the space held
back at the start (``reserve_bytes``, a preallocated file beside the bag) and finishes the
bag normally: the last chunk, the summary, ``metadata.yaml``, and a metadata record
``lct_ff.recording`` saying the recording is incomplete and why (:data:`RECORDING_METADATA`).
MCAP data-section CRCs are not written (0, "not computed", as rosbag2's MCAP writer does by
default): a cut-back write would otherwise have been counted into it; every chunk keeps its
own CRC.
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
#: metadata record of a recording that stopped early (``complete: 'false'``, ``reason``,
#: ``stopped_at_ns``): written by :meth:`BagWriter.close_after_error`
RECORDING_METADATA = 'lct_ff.recording'
#: name of the space held back in the bag directory until the bag is closed
RESERVE_NAME = '.lct_ff_reserve'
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
    reserve_bytes : int or None
        Disk space held back (a preallocated file in the bag directory) so that a bag can
        still be closed with its last chunk and summary when the disk fills; None = four
        chunks and 1 MiB (the summary of ~10,000 chunks), 0 = none.
    """

    compression: str = 'zstd'
    chunk_size_bytes: int = 256 * 1024
    max_file_size_bytes: int = 0
    max_file_duration_s: float = 0.0
    flush_period_s: float = 1.0
    reserve_bytes: int | None = None

    @property
    def reserve(self) -> int:
        if self.reserve_bytes is not None:
            return int(self.reserve_bytes)
        return 4 * int(self.chunk_size_bytes) + (1 << 20)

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
        if self.reserve_bytes is not None and int(self.reserve_bytes) < 0:
            raise LctFfError(f'reserve_bytes {self.reserve_bytes!r} must be >= 0 or None')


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
        #: the first OSError of a write; from then on the bytes wait in ``_pending``
        self.error: OSError | None = None
        self._pending: list[bytes] = []

    def _write_all(self, view: memoryview) -> None:
        while view:
            try:
                n = os.write(self._fd, view)
            except OSError as exc:
                # the rest waits in memory, so the stream mcap knows stays whole: its
                # offsets, the chunk it already took out of its builder, the CRCs
                self.error = exc
                self._pending.append(bytes(view))
                return
            view = view[n:]

    def write(self, data) -> int:
        if self.error is None:
            self._write_all(memoryview(data))
        else:
            self._pending.append(bytes(data))
        self._pos += len(data)
        return len(data)

    def retry(self) -> None:
        """Write what waits since the error (after space was freed); raises OSError if the
        disk still refuses it."""
        pending, self._pending, self.error = self._pending, [], None
        for i, data in enumerate(pending):
            self._write_all(memoryview(data))
            if self.error is not None:
                self._pending.extend(pending[i + 1:])
                raise self.error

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
        #: the first OSError of a write (the recording stopped there), else None
        self.error: OSError | None = None
        #: after :meth:`close_after_error`: whether the bag could be finished
        self.closed_ok = True
        self._reserve_path = self.bag_dir / RESERVE_NAME
        self.reserved = self._reserve(self.settings.reserve)
        self._open_file()

    def _reserve(self, n: int) -> int:
        """Hold ``n`` bytes of the bag's filesystem back (0 if none could be held)."""
        if n <= 0:
            return 0
        try:
            fd = os.open(self._reserve_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                os.posix_fallocate(fd, 0, n)
            finally:
                os.close(fd)
            return n
        except (OSError, AttributeError):
            self._release_reserve()
            return 0

    def _release_reserve(self) -> None:
        try:
            self._reserve_path.unlink()
        except OSError:
            pass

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
        self._writer = None
        if self._stream.error is None:      # else it waits for close_after_error
            self._stream.close()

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
        if self.error is not None:
            raise LctFfError(f'bag writer stopped after a write error ({self.error})')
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
        self._check_stream()

    def _check_stream(self) -> None:
        """Raise the stream's write error (once): the message is in the bag's stream, held in
        memory until :meth:`close_after_error` writes it."""
        if self.error is None and self._stream is not None and self._stream.error is not None:
            self.error = self._stream.error
            raise self.error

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
            if self._stream.error is not None:
                self.error = self._stream.error
                raise self.error
            self._open_file()

    def flush(self) -> None:
        """Close the open chunk and hand it to the kernel (survives a SIGKILL after this)."""
        if self._writer is not None and self.error is None:
            self._writer.flush()
            self._check_stream()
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
        """Finish the last file and write ``metadata.yaml``; returns the bag directory.

        After a write error (or one while finishing) this is :meth:`close_after_error`."""
        if self.error is None and not self._closed:
            self._close_file()
            if self._stream.error is None:
                (self.bag_dir / 'metadata.yaml').write_text(dump_metadata(self._metadata()))
                self._closed = True
                self._release_reserve()
            else:
                self.error = self._stream.error
        if self.error is not None:
            self.close_after_error()
        return self.bag_dir

    def close_after_error(self, reason: str = '', stopped_at_ns: int | None = None) -> bool:
        """Finish the bag after a write error: free the reserve, write what waited in memory
        (the open chunk, the message that met the full disk), a :data:`RECORDING_METADATA`
        record (incomplete: ``reason``), the summary and ``metadata.yaml``. True if the bag is
        complete and readable; False if even that failed (the file then holds every chunk
        written before: ``lct-ff bag recover``)."""
        if self._closed:
            return self.closed_ok
        self._closed = True
        self._release_reserve()
        self.closed_ok = False
        try:
            self._stream.retry()
            if self._writer is not None:
                self._writer.add_metadata(RECORDING_METADATA, {
                    'complete': 'false',
                    'reason': reason or f'write error: {self.error}',
                    'stopped_at_ns': str(int(stopped_at_ns if stopped_at_ns is not None
                                             else time.time_ns()))})
                self._close_file()
                self._stream.retry()
            (self.bag_dir / 'metadata.yaml').write_text(dump_metadata(self._metadata()))
            self.closed_ok = True
        except Exception:  # noqa: BLE001 - OSError, or mcap refusing a half-finished file
            pass
        finally:
            self._stream.close()
            self._writer = None
        return self.closed_ok

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def now_ns() -> int:
    """Wall-clock time in ns since the Unix epoch (the recorder's log time)."""
    return time.time_ns()
