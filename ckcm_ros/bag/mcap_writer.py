"""Write a rosbag2 bag directory: ``metadata.yaml`` plus ``<name>_<i>.mcap`` files.

The ``.mcap`` files follow the MCAP ROS 2 profile. Each file starts with the header profile
``ros2``; every topic is a channel (message encoding ``cdr``, metadata ``offered_qos_profiles``
YAML and ``topic_type_hash``) with a schema of encoding ``ros2msg`` holding the full concatenated
message definition (:mod:`ckcm_ros.bag.msgdefs`). Messages carry the receive time as log time and
the publisher's source time as publish time, as rosbag2 does.

Crash safety: the MCAP library builds each chunk in memory and hands it to our unbuffered
:class:`_OsFile` in one ``write`` as soon as it is complete, so after a SIGKILL every finished
chunk is in the file. A chunk is also closed after ``flush_interval`` seconds so at most that much
is lost; :func:`ckcm_ros.bag.reader.reindex` rebuilds ``metadata.yaml`` of such a bag.

A failed write (disk full, file too large, I/O error) raises :class:`BagWriteError` and ends the
recording: the file is cut back to its last whole record, closed by an empty summary (DataEnd and
Footer, 42 bytes) if that still fits, and ``close()`` writes ``metadata.yaml`` from what the files
really hold. Such a bag plays as it is; ``ckcm_recorder --reindex`` gives its last file a full
index.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from . import msgdefs
from .metadata import BagError, BagMetadata, FileInfo, TopicInfo, dump_qos_profiles

PROFILE = "ros2"
LIBRARY = "ckcm_ros-recorder"
DEFAULT_CHUNK_SIZE = 768 * 1024  # rosbag2 / mcap C++ default


def available_compressions() -> list[str]:
    """Chunk compressions the installed ``mcap`` writer can produce."""
    out = ["none"]
    try:
        import lz4.frame  # noqa: F401

        out.append("lz4")
    except ImportError:
        pass
    try:
        import zstandard  # noqa: F401

        out.append("zstd")
    except ImportError:
        pass
    return out


def _empty_summary() -> bytes:
    """Return DataEnd and a Footer without summary, then the closing magic: ends a file validly."""
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    return builder.end() + MCAP0_MAGIC


_COMPRESSION = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


class BagWriteError(BagError):
    """Writing the bag failed (``ENOSPC``, ``EFBIG``, ``EIO``, ...); the recording cannot go on."""


class _OsFile:
    """A minimal unbuffered binary file: every ``write`` goes straight to the kernel.

    So what was written survives a SIGKILL. A ``write`` that fails part-way is undone (the file is
    cut back to where it began), so the file always ends on a whole record.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        start = self._pos
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._pos += n
        except OSError:
            self._pos = start
            try:
                os.ftruncate(self._fd, start)
                os.lseek(self._fd, start, os.SEEK_SET)
            except OSError:
                pass
            raise
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing buffered here; data already sits in the OS page cache."""

    def fsync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


@dataclass
class _Topic:
    info: TopicInfo
    definition: str
    channel: int = 0  # channel id in the current file
    message_count: int = 0


class BagWriter:
    """Writes messages of registered topics into a new bag directory, splitting files on demand.

    >>> import tempfile
    >>> from rclpy.serialization import serialize_message
    >>> from std_msgs.msg import String
    >>> w = BagWriter(Path(tempfile.mkdtemp()) / "run1")
    >>> t = w.add_topic("/chatter", "std_msgs/msg/String")
    >>> w.write(t, serialize_message(String(data="hello")), log_time=1_000_000_000)
    >>> w.close().message_count
    1
    """

    def __init__(
        self,
        bag_dir: Path,
        *,
        compression: str = "none",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
        flush_interval: float = 1.0,
        custom_data: dict | None = None,
    ) -> None:
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists():
            raise BagError(
                f"{self.bag_dir}: output directory already exists (refusing to overwrite)"
            )
        if compression not in _COMPRESSION:
            raise BagError(f"unknown compression {compression!r} (choose from none, lz4, zstd)")
        if compression not in available_compressions():
            raise BagError(
                f"compression {compression!r} is not available here "
                f"(available: {', '.join(available_compressions())})"
            )
        try:
            self.bag_dir.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"{self.bag_dir}: cannot create ({exc.strerror})") from None
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration * 1e9)
        self.flush_interval = float(flush_interval)
        self.metadata = BagMetadata(
            compression_format="", compression_mode="", custom_data=dict(custom_data or {})
        )
        self._topics: list[_Topic] = []
        self._schemas: dict[str, int] = {}
        self._file: _OsFile | None = None
        self._mcap: Writer | None = None
        self._current: FileInfo | None = None
        self._last_flush = time.monotonic()
        self._closed = False
        self.error: BagWriteError | None = None
        self._open_file()

    # ---------------------------------------------------------------- files
    def _failed(self, exc: OSError) -> BagWriteError:
        """Record the first write failure: no more writes; ``close()`` keeps what is on disk."""
        if self.error is None:
            where = self._file.path if self._file is not None else self.bag_dir
            self.error = BagWriteError(f"{where}: write failed ({exc.strerror or exc})")
        return self.error

    @contextlib.contextmanager
    def _writing(self):
        """Around everything that writes: refuse after a failure, turn an OSError into one."""
        if self.error is not None:
            raise self.error
        try:
            yield
        except OSError as exc:
            raise self._failed(exc) from None

    def _open_file(self) -> None:
        index = len(self.metadata.files)
        name = f"{self.bag_dir.name}_{index}.mcap"
        self._current = FileInfo(path=name)
        self.metadata.files.append(self._current)
        with self._writing():
            self._file = _OsFile(self.bag_dir / name)
            self._mcap = Writer(
                self._file, chunk_size=self.chunk_size, compression=_COMPRESSION[self.compression]
            )
            self._mcap.start(profile=PROFILE, library=LIBRARY)
            self._schemas = {}
            for topic in self._topics:
                self._register(topic)
            self._mcap.flush()  # header, schemas and channels are on disk before any message

    def _register(self, topic: _Topic) -> None:
        assert self._mcap is not None
        info = topic.info
        schema = self._schemas.get(info.type)
        if schema is None:
            encoding = "ros2msg" if topic.definition else ""
            schema = self._mcap.register_schema(info.type, encoding, topic.definition.encode())
            self._schemas[info.type] = schema
        topic.channel = self._mcap.register_channel(
            info.name,
            info.serialization_format,
            schema,
            {
                "offered_qos_profiles": dump_qos_profiles(info.offered_qos_profiles),
                "topic_type_hash": info.type_description_hash,
            },
        )

    def _finish_file(self) -> None:
        assert self._mcap is not None and self._file is not None
        self._update_summary()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": self.metadata.dump()})
        self._mcap.finish()
        self._file.fsync()
        self._file.close()
        self._mcap = None
        self._file = None

    def split(self) -> None:
        """Close the current file and continue in ``<name>_<i+1>.mcap``."""
        with self._writing():
            self._finish_file()
        self._open_file()

    # ---------------------------------------------------------------- topics and messages
    def add_topic(
        self,
        name: str,
        msgtype: str,
        offered_qos_profiles: list[dict] | None = None,
        *,
        type_hash: str | None = None,
        definition: str | None = None,
        serialization_format: str = "cdr",
    ) -> int:
        """Register a topic; returns the handle for :meth:`write`.

        The ``ros2msg`` definition is looked up from the installed ``.msg`` files unless given
        (``''`` if the type is unknown).
        """
        msgtype = msgdefs.normalize_type(msgtype)
        if definition is None:
            try:
                definition = msgdefs.full_definition(msgtype)
            except msgdefs.UnknownMessageTypeError:
                definition = ""
        if type_hash is None:
            type_hash = msgdefs.type_hash(msgtype)
        info = TopicInfo(
            name=name,
            type=msgtype,
            serialization_format=serialization_format,
            offered_qos_profiles=list(offered_qos_profiles or []),
            type_description_hash=type_hash,
        )
        topic = _Topic(info=info, definition=definition)
        with self._writing():
            self._topics.append(topic)
            self.metadata.topics.append(info)
            self._register(topic)
        return len(self._topics) - 1

    def write(
        self, topic: int, data: bytes, log_time: int, publish_time: int | None = None
    ) -> None:
        """Append one serialized message (times in ns since epoch)."""
        cur = self._current
        if cur.message_count and self._should_split(log_time):
            self.split()
            cur = self._current
        t = self._topics[topic]
        with self._writing():
            self._mcap.add_message(
                t.channel, log_time, data, log_time if publish_time is None else publish_time
            )
        t.message_count += 1
        if cur.message_count == 0 or log_time < cur.starting_time:
            if cur.message_count:
                cur.duration += cur.starting_time - log_time
            cur.starting_time = log_time
        elif log_time - cur.starting_time > cur.duration:
            cur.duration = log_time - cur.starting_time
        cur.message_count += 1

    def _should_split(self, log_time: int) -> bool:
        if (
            self.max_bag_duration_ns
            and log_time - self._current.starting_time >= self.max_bag_duration_ns
        ):
            return True
        return bool(self.max_bag_size) and self._file.tell() >= self.max_bag_size

    def tick(self) -> None:
        """Close the open chunk if it is older than ``flush_interval`` (call regularly)."""
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk now and hand it to the OS."""
        with self._writing():
            self._mcap.flush()
        self._last_flush = time.monotonic()

    # ---------------------------------------------------------------- summary
    def _update_summary(self) -> None:
        md = self.metadata
        for t in self._topics:
            t.info.message_count = t.message_count
        used = [f for f in md.files if f.message_count]
        md.message_count = sum(f.message_count for f in md.files)
        if used:
            md.starting_time = min(f.starting_time for f in used)
            md.duration = max(f.starting_time + f.duration for f in used) - md.starting_time

    def close(self) -> BagMetadata:
        """Finish the current file and write ``metadata.yaml``; safe to call twice.

        After a write failure, keep what the files hold (see the module docstring);
        :class:`BagWriteError` if even ``metadata.yaml`` cannot be written.
        """
        if self._closed:
            return self.metadata
        self._closed = True
        if self.error is None:
            try:
                self._finish_file()
                self._update_summary()
                self.metadata.write(self.bag_dir)
                return self.metadata
            except OSError as exc:
                self._failed(exc)
        return self._close_failed()

    def _close_failed(self) -> BagMetadata:
        from .reader import describe_files

        f = self._file
        if f is not None:
            if f.tell() > 0:  # the header is there: end the file validly if it fits
                with contextlib.suppress(OSError):
                    f.write(_empty_summary())
            f.close()
        self._mcap = self._file = None
        files = [self.bag_dir / info.path for info in self.metadata.files]
        md = describe_files([p for p in files if p.is_file() and p.stat().st_size > 0])
        md.custom_data = dict(self.metadata.custom_data)
        md.custom_data["ckcm_ros.recorder.error"] = str(self.error)
        self.metadata = md
        try:
            md.write(self.bag_dir)
        except OSError as exc:
            raise BagWriteError(
                f"{self.error}; {self.bag_dir / 'metadata.yaml'} not written "
                f"either ({exc.strerror}): run `ckcm_recorder --reindex "
                f"{self.bag_dir}` once there is room"
            ) from None
        return md

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
