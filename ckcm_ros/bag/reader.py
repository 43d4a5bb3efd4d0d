"""Read rosbag2 MCAP bags (ours and ``ros2 bag record``'s), including files cut short by a crash.

The files are read sequentially, record by record, with ``mcap``'s record parser; chunks are
decompressed here (zstd through ``zstandard`` or ``backports.zstd``, lz4) so a bag never depends on
the optional decompressors of the ``mcap`` package. A file cut inside its data section (the
recorder was killed, the disk filled up) is an error for :class:`BagReader` unless
``allow_truncated=True``; a file cut after its data section (inside the summary or the footer)
still holds every message and is read in full. Whatever the damage, a reader raises
:class:`BagError` with one line naming the file, never a parser's exception. :func:`reindex`
recovers a damaged bag: it rewrites every unfinished file from its complete chunks and writes
``metadata.yaml``.
"""

from __future__ import annotations

import heapq
import io
import itertools
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .metadata import METADATA_FILE, BagError, BagMetadata, FileInfo, TopicInfo, parse_qos_profiles

MCAP_MAGIC = b"\x89MCAP0\r\n"


def _zstd_decompress():
    try:
        import zstandard

        return lambda data, size: zstandard.ZstdDecompressor().decompress(
            data, max_output_size=size
        )
    except ImportError:
        pass
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        try:
            from backports import zstd
        except ImportError:
            return None
    return lambda data, size: zstd.decompress(data)


def _lz4_decompress():
    try:
        import lz4.frame

        return lambda data, size: lz4.frame.decompress(data)
    except ImportError:
        return None


_DECOMPRESS = {"zstd": _zstd_decompress(), "lz4": _lz4_decompress()}


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: raw CDR bytes and the two MCAP times [ns since epoch]."""

    topic: str
    msgtype: str
    data: bytes
    log_time: int
    publish_time: int


@dataclass
class McapContent:
    """What a sequential scan of one MCAP file found."""

    path: Path
    profile: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    complete: bool = False  # footer and closing magic present
    data_end: bool = False  # the data section is whole (any cut came after it)
    indexed: bool = False  # the footer points to a summary (chunk indexes, ...)
    chunks: int = 0
    truncated_at: int | None = None  # byte offset where an incomplete record starts


def _chunk_records(chunk: Chunk, path: Path) -> list:
    if chunk.compression:
        decompress = _DECOMPRESS.get(chunk.compression)
        if decompress is None:
            raise BagError(
                f"{path}: chunk compression {chunk.compression!r} is not supported here"
            )
        try:
            data = decompress(chunk.data, chunk.uncompressed_size)
        # corrupt compressed data: the decompressors raise their own types
        except Exception as exc:
            raise BagError(f"{path}: corrupt {chunk.compression} chunk ({exc})") from None
    else:
        data = chunk.data
    try:
        return _records_of(data)
    except Exception as exc:  # noqa: BLE001 - any parser failure here means a corrupt chunk
        raise BagError(f"{path}: corrupt chunk ({type(exc).__name__})") from None


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length of the record's content
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _records_of(data: bytes) -> list:
    """The Schema, Channel and Message records of a chunk's uncompressed ``data``, in order.

    What ``mcap``'s ``breakup_chunk`` gives, but each Message record (nearly every record of a
    chunk) is unpacked with one struct call: mcap's stream reader reads its fields one by one,
    and that was 40 % of the time to read a demo bag. Schema and Channel records go to mcap's
    own readers; records of other opcodes are skipped. ValueError or struct.error for a record
    that runs past the end of the chunk.
    """
    records: list = []
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        pos += _RECORD_HEAD.size
        stop = pos + length
        if stop > end:
            raise ValueError(f"record of {length} bytes at {pos} runs past the chunk's {end}")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, pos)
            body = pos + _MESSAGE_HEAD.size
            if body > stop:
                raise ValueError(f"message record of {length} bytes at {pos}: too short")
            records.append(
                Message(
                    channel_id=channel_id,
                    log_time=log_time,
                    data=data[body:stop],
                    publish_time=publish_time,
                    sequence=sequence,
                )
            )
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            kind = Schema if opcode == Opcode.SCHEMA else Channel
            records.append(kind.read(ReadDataStream(io.BytesIO(data[pos:stop]))))
        pos = stop
    return records


def scan_mcap(
    path: Path, allow_truncated: bool = False, content: McapContent | None = None
) -> Iterator[tuple[McapContent, object]]:
    """Yield ``(content, record)`` for every Schema, Channel, Message and Metadata record.

    The records of ``path`` come in file order (chunk contents expanded). ``content`` (pass your
    own to inspect it after the scan) is updated as the scan goes; once exhausted,
    ``content.complete`` tells whether the footer was there.

    Raises :class:`BagError` naming the file for a missing, empty, non-MCAP or (unless
    ``allow_truncated``) truncated file. A cut after the DataEnd record (in the summary or footer)
    loses no message: the scan ends there without an error, ``content.complete`` stays False.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        handle = open(path, "rb")
    except FileNotFoundError:
        raise BagError(f"{path}: no such file") from None
    except OSError as exc:
        raise BagError(f"{path}: cannot open ({exc.strerror})") from None
    with handle:
        if size == 0:
            raise BagError(f"{path}: empty file")
        if handle.read(8) != MCAP_MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic)")
        handle.seek(0)
        content = content if content is not None else McapContent(path=path)
        reader = StreamReader(handle, emit_chunks=True, record_size_limit=size)
        records = reader.records
        while True:
            offset = handle.tell()
            try:
                record = next(records)
            except StopIteration:
                if not (content.complete or content.data_end):  # ends on a record boundary
                    content.truncated_at = offset
                    if not allow_truncated:
                        raise _cut(path, offset, size, "no footer") from None
                break
            except Exception as exc:  # noqa: BLE001 - McapError, struct.error, ...: all mean cut
                content.truncated_at = offset
                if allow_truncated or content.data_end:
                    break
                raise _cut(path, offset, size, type(exc).__name__) from None
            if isinstance(record, Chunk):
                content.chunks += 1
                for inner in _chunk_records(record, path):
                    yield from _handle(content, inner)
            elif isinstance(record, Header):
                content.profile = record.profile
            elif isinstance(record, Footer):
                content.complete = True
                content.indexed = record.summary_start != 0
            elif isinstance(record, DataEnd):
                content.data_end = True
            else:
                yield from _handle(content, record)


def _cut(path: Path, offset: int, size: int, why: str) -> BagError:
    return BagError(
        f"{path}: truncated or corrupt at byte {offset} of {size} ({why}); "
        f"recover with `ckcm_recorder --reindex {path.parent}`"
    )


def _handle(content: McapContent, record) -> Iterator[tuple[McapContent, object]]:
    if isinstance(record, Schema):
        content.schemas[record.id] = record
    elif isinstance(record, Channel):
        content.channels[record.id] = record
    elif not isinstance(record, (Message, Metadata)):
        return
    yield content, record


def _channel_topic(content: McapContent, channel: Channel) -> TopicInfo:
    schema = content.schemas.get(channel.schema_id)
    try:
        qos = parse_qos_profiles(channel.metadata.get("offered_qos_profiles"))
    except Exception:  # unparseable QoS text: record the topic without offered profiles
        qos = []
    return TopicInfo(
        name=channel.topic,
        type=schema.name if schema else "",
        serialization_format=channel.message_encoding,
        offered_qos_profiles=qos,
        type_description_hash=channel.metadata.get("topic_type_hash", ""),
    )


class BagReader:
    """Messages of a bag directory (``metadata.yaml`` + files) or of a single ``.mcap`` file.

    >>> import tempfile
    >>> from rclpy.serialization import serialize_message
    >>> from std_msgs.msg import String
    >>> from ckcm_ros.bag.mcap_writer import BagWriter
    >>> w = BagWriter(Path(tempfile.mkdtemp()) / "run1")
    >>> topic = w.add_topic("/chatter", "std_msgs/msg/String")
    >>> w.write(topic, serialize_message(String(data="hi")), 42)
    >>> metadata = w.close()
    >>> [(m.topic, m.log_time) for m in BagReader(w.bag_dir).messages(["/chatter"])]
    [('/chatter', 42)]
    """

    def __init__(self, path: Path, allow_truncated: bool = False) -> None:
        path = Path(path)
        self.allow_truncated = allow_truncated
        if path.is_dir():
            self.metadata = BagMetadata.read(path)
            if self.metadata.storage_identifier not in ("mcap", ""):
                raise BagError(
                    f"{path / METADATA_FILE}: storage {self.metadata.storage_identifier!r} "
                    "is not supported (only mcap)"
                )
            if self.metadata.compression_mode:
                raise BagError(
                    f"{path / METADATA_FILE}: rosbag2 {self.metadata.compression_mode}-mode "
                    "compression is not supported (MCAP chunk compression is)"
                )
            self.files = [path / p for p in self.metadata.file_paths()]
            if not self.files:
                raise BagError(f"{path / METADATA_FILE}: lists no storage files")
        elif path.exists() or path.suffix == ".mcap":
            self.files = [path]
            self.metadata = summarize(path, allow_truncated=allow_truncated)
        else:
            raise BagError(f"{path}: no such bag directory or file")
        for f in self.files:
            if not f.is_file():
                raise BagError(f"{f}: no such file (listed in {METADATA_FILE})")
        self.path = path
        self.topics = {t.name: t for t in self.metadata.topics}

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start: int | None = None,
        stop: int | None = None,
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (merged across chunks and files).

        Optionally filtered by topic name and by log time ``start <= t < stop`` [ns].
        """
        heap: list[tuple[int, int, BagMessage]] = []
        try:
            yield from self._merged(heap, set(topics) if topics is not None else None, start, stop)
        except BagError:  # a damaged file: what was read before the damage still comes out first
            while heap:
                yield heapq.heappop(heap)[2]
            raise
        while heap:
            yield heapq.heappop(heap)[2]

    def _merged(
        self, heap: list, wanted: set | None, start: int | None, stop: int | None
    ) -> Iterator[BagMessage]:
        counter = itertools.count()
        for path in self.files:
            for content, record in scan_mcap(path, self.allow_truncated):
                if not isinstance(record, Message):
                    continue
                channel = content.channels.get(record.channel_id)
                if channel is None:
                    raise BagError(f"{path}: message on unknown channel {record.channel_id}")
                if wanted is not None and channel.topic not in wanted:
                    continue
                t = record.log_time
                if (start is not None and t < start) or (stop is not None and t >= stop):
                    continue
                schema = content.schemas.get(channel.schema_id)
                msg = BagMessage(
                    channel.topic,
                    schema.name if schema else "",
                    record.data,
                    t,
                    record.publish_time,
                )
                heapq.heappush(heap, (t, next(counter), msg))
                # Writers append in arrival order; a small window restores strict log-time order.
                while len(heap) > 4096:
                    yield heapq.heappop(heap)[2]

    def message_count(self) -> int:
        """The number of messages in the bag, from its metadata."""
        return self.metadata.message_count


def summarize(path: Path, allow_truncated: bool = False) -> BagMetadata:
    """Bag metadata of one MCAP file computed from its content (topics, counts, times)."""
    topics: dict[str, TopicInfo] = {}
    info = FileInfo(path=Path(path).name)
    first, last = None, None
    counts: dict[str, int] = {}
    for content, record in scan_mcap(path, allow_truncated):
        if isinstance(record, Channel):
            topics.setdefault(record.topic, _channel_topic(content, record))
        elif isinstance(record, Message):
            channel = content.channels.get(record.channel_id)
            if channel is None:
                continue
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            t = record.log_time
            first = t if first is None else min(first, t)
            last = t if last is None else max(last, t)
    for name, t in topics.items():
        t.message_count = counts.get(name, 0)
    info.message_count = sum(counts.values())
    info.starting_time = first or 0
    info.duration = (last - first) if first is not None else 0
    return BagMetadata(
        topics=list(topics.values()),
        files=[info],
        starting_time=info.starting_time,
        duration=info.duration,
        message_count=info.message_count,
    )


def _rewrite_complete(src: Path, dst: Path) -> None:
    """Copy every complete record of the unfinished MCAP file ``src`` into finished ``dst``."""
    from mcap.writer import CompressionType, Writer

    with open(dst, "xb") as out:
        writer = Writer(out, compression=CompressionType.NONE)
        started = False
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for content, record in scan_mcap(src, allow_truncated=True):
            if not started:
                writer.start(profile=content.profile or "ros2", library="ckcm_ros-reindex")
                started = True
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    dict(record.metadata),
                )
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[record.channel_id],
                    record.log_time,
                    record.data,
                    record.publish_time,
                    record.sequence,
                )
        if not started:
            writer.start(profile="ros2", library="ckcm_ros-reindex")
        writer.finish()


def reindex(bag_dir: Path) -> BagMetadata:
    """Recover a damaged bag (its recorder died, its disk filled up, a copy was cut short).

    Rewrite each unfinished ``*.mcap`` (cut short, or closed without a summary) from its complete
    chunks (the original is kept as ``<file>.truncated``) and write ``metadata.yaml`` from the
    files' content (keeping the ``custom_data`` of an existing one). Refuses to touch a directory
    whose ``metadata.yaml`` exists and whose files are all complete.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagError(f"{bag_dir}: no such bag directory")
    files = sorted(bag_dir.glob("*.mcap"), key=lambda p: (len(p.stem), p.stem))
    if not files:
        raise BagError(f"{bag_dir}: no .mcap files to reindex")
    unfinished = {path for path in files if not scan_status(path).indexed}
    custom_data: dict = {}
    if (bag_dir / METADATA_FILE).exists():
        if not unfinished:
            raise BagError(
                f"{bag_dir / METADATA_FILE}: already exists and every file is "
                "complete; the bag needs no reindexing"
            )
        try:
            custom_data = dict(BagMetadata.read(bag_dir).custom_data)
        except BagError:
            pass  # unreadable metadata: rebuilt from the files alone
    for path in sorted(unfinished):
        fixed = path.with_suffix(".mcap.recovering")
        if fixed.exists():
            fixed.unlink()
        try:
            _rewrite_complete(path, fixed)
        except OSError as exc:  # e.g. the disk is still full: leave the original untouched
            fixed.unlink(missing_ok=True)
            raise BagError(f"{fixed}: cannot write the recovered copy ({exc.strerror})") from None
        os.replace(path, path.with_suffix(".mcap.truncated"))
        os.replace(fixed, path)
    merged = describe_files(files)
    merged.custom_data = custom_data
    merged.write(bag_dir)
    return merged


def describe_files(files: list[Path]) -> BagMetadata:
    """Bag metadata of the MCAP ``files`` of one bag (in order) from their content.

    A file cut short counts with what it holds.
    """
    merged = BagMetadata()
    topics: dict[str, TopicInfo] = {}
    for path in files:
        part = summarize(path, allow_truncated=True)
        merged.files.extend(part.files)
        for t in part.topics:
            if t.name in topics:
                topics[t.name].message_count += t.message_count
            else:
                topics[t.name] = t
    merged.topics = list(topics.values())
    used = [f for f in merged.files if f.message_count]
    merged.message_count = sum(f.message_count for f in merged.files)
    if used:
        merged.starting_time = min(f.starting_time for f in used)
        merged.duration = max(f.starting_time + f.duration for f in used) - merged.starting_time
    return merged


def scan_status(path: Path) -> McapContent:
    """Scan all of ``path`` (tolerating a cut-off end) and return what was found."""
    content = McapContent(path=Path(path))
    for _ in scan_mcap(path, allow_truncated=True, content=content):
        pass
    return content
