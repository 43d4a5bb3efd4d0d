"""A bag fed through a pipe by the process whose messages it records (``ckcm_arm -o BAG``).

A recorder in another process receives every message over DDS, and on a two-core machine those
sends cost the composed arm a quarter to a third of its control step (docs/loop_bench.md). The arm
records its own topics instead: its publishers hand each message's CDR bytes to a :class:`Feed`
together with the time of the publish, and the feed passes them through a pipe to a writer process
(:func:`main`, ``python -m ckcm_ros.bag.feed BAG``) that writes the rosbag2 MCAP bag with
:class:`~ckcm_ros.bag.mcap_writer.BagWriter`. The writing, pure Python, runs in that process and
never holds the control thread's GIL.

The control thread never waits for the writer: :meth:`Feed.flush` writes what the pipe takes
without blocking and keeps the rest in memory for the next flush. Each delivery of the arm's
handover calls :meth:`Feed.send`, which flushes only once `BATCH_BYTES` are held or `BATCH_NS`
have passed since the last write: a write per control step woke the writer process every step and
cost the arm a tenth of its step (docs/loop_bench.md). Nothing is dropped unless the writer process
is gone (its disk filled up, say); then the feed counts what it could not deliver in ``lost`` and
says why in ``error``.

The writer ignores SIGINT and SIGTERM (a Ctrl-C in a terminal reaches the whole process group): it
writes until the pipe closes, when the feeding process ends or dies, then closes the bag
(``metadata.yaml``). Each message's publish time is the time of its publish
(``time.time_ns()``, the clock of the DDS source timestamp), and so is its log time: the feed
receives it at that moment.

The pipe carries frames: ``<IHq`` (data length, topic handle, time [ns since epoch]) and the data.
Handle 0xFFFF registers a topic; its data is JSON ``{"name", "type", "qos"}``, and the topics are
numbered in the order of registration, as :meth:`BagWriter.add_topic` numbers them. Handle 0xFFFE,
the last frame of a clean close, carries JSON ``{"lost": n}``, the messages the feed could not
deliver, which the bag keeps as ``custom_data`` ``ckcm_ros.recorder.drops`` (as ``ckcm_recorder``
does). A bag whose feeding process died has no such entry.
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

from .metadata import BagError

_FRAME = struct.Struct("<IHq")
_ADD = 0xFFFF
_END = 0xFFFE
DROPS_KEY = "ckcm_ros.recorder.drops"
#: the pipe's buffer the feed asks for [bytes] (Linux: up to /proc/sys/fs/pipe-max-size, 1 MiB)
PIPE_SIZE = 1 << 20
#: `Feed.send` writes once the feed holds this many bytes (about 15 control steps of the four
#: control-path topics) ...
BATCH_BYTES = 32 << 10
#: ... or once this long [ns] has passed since the last write
BATCH_NS = 20_000_000
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
_F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux), not exported by Python 3.11's fcntl


class Feed:
    """The feeding side: topics, messages and their times go to the writer process.

    ``bag_dir`` must not exist; ``python`` is the interpreter of the writer process.
    """

    def __init__(self, bag_dir: Path, python: str = sys.executable) -> None:
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists():
            raise BagError(
                f"{self.bag_dir}: output directory already exists (refusing to overwrite)"
            )
        # the writer starts with the stop signals blocked (a signal mask survives exec), so one
        # that arrives before it ignores them waits, and is then discarded (`main`)
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
        try:
            self._proc = subprocess.Popen(
                [python, "-m", "ckcm_ros.bag.feed", str(self.bag_dir)], stdin=subprocess.PIPE
            )
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        assert self._proc.stdin is not None
        self._fd = self._proc.stdin.fileno()
        try:
            import fcntl

            fcntl.fcntl(self._fd, _F_SETPIPE_SZ, PIPE_SIZE)
        except OSError:
            pass  # the default 64 KiB: the feed keeps the excess in memory
        os.set_blocking(self._fd, False)
        self._buf = bytearray()
        self._topics = 0
        #: messages that could not be delivered (the writer is gone), and why
        self.lost = 0
        self.error: str | None = None
        #: the most bytes ever held back for a later flush (the writer lagging behind)
        self.backlog_max = 0
        self._flushed_ns = time.monotonic_ns()

    def add_topic(self, name: str, msgtype: str, qos: dict) -> int:
        """Register a topic (``qos``: the offered profile, :func:`metadata.qos_to_dict`)."""
        data = json.dumps({"name": name, "type": msgtype, "qos": qos}).encode()
        self._buf += _FRAME.pack(len(data), _ADD, 0)
        self._buf += data
        self._topics += 1
        return self._topics - 1

    def add(self, topic: int, data: bytes, t_ns: int) -> None:
        """Queue one serialized message of ``topic`` published at ``t_ns`` (sent at `flush`)."""
        if self.error is not None:
            self.lost += 1
            return
        self._buf += _FRAME.pack(len(data), topic, t_ns)
        self._buf += data

    @property
    def held(self) -> int:
        """Bytes held for a later write."""
        return len(self._buf)

    def send(self) -> None:
        """`flush` if `BATCH_BYTES` are held or `BATCH_NS` passed since the last flush."""
        if len(self._buf) >= BATCH_BYTES or time.monotonic_ns() - self._flushed_ns >= BATCH_NS:
            self.flush()

    def flush(self) -> None:
        """Write to the pipe what it takes now, without waiting; the rest waits for the next."""
        self._flushed_ns = time.monotonic_ns()
        if not self._buf or self.error is not None:
            return
        try:
            n = os.write(self._fd, self._buf)
        except BlockingIOError:
            n = 0
        except OSError as exc:  # EPIPE: the writer process ended
            self._fail(f"the bag writer ended ({exc.strerror}); recording stopped")
            return
        del self._buf[:n]
        if len(self._buf) > self.backlog_max:
            self.backlog_max = len(self._buf)

    def _fail(self, why: str) -> None:
        self.error = why
        self.lost += _count_messages(self._buf)
        self._buf.clear()

    def close(self, timeout: float = 60.0) -> int:
        """Deliver what is left, close the pipe, wait for the writer; returns its exit status."""
        if self.error is None:
            end = json.dumps({"lost": self.lost}).encode()
            self._buf += _FRAME.pack(len(end), _END, 0)
            self._buf += end
            os.set_blocking(self._fd, True)
            try:
                rest = memoryview(bytes(self._buf))
                self._buf.clear()
                while rest:
                    rest = rest[os.write(self._fd, rest) :]
            except OSError as exc:
                self._fail(f"the bag writer ended ({exc.strerror}); recording stopped")
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            return self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            return self._proc.wait()


def _count_messages(buf: bytes) -> int:
    """The message frames (not registrations) in ``buf``, a whole number of frames."""
    n, pos = 0, 0
    while pos + _FRAME.size <= len(buf):
        size, topic, _ = _FRAME.unpack_from(buf, pos)
        n += topic < _END
        pos += _FRAME.size + size
    return n


def write_frames(buf: bytearray, writer) -> None:
    """Write the whole frames at the start of ``buf`` to ``writer``; remove them from ``buf``."""
    pos = 0
    view = memoryview(buf)
    while pos + _FRAME.size <= len(buf):
        size, topic, t_ns = _FRAME.unpack_from(buf, pos)
        end = pos + _FRAME.size + size
        if end > len(buf):
            break
        data = bytes(view[pos + _FRAME.size : end])
        if topic == _ADD:
            info = json.loads(data)
            writer.add_topic(info["name"], info["type"], [info["qos"]])
        elif topic == _END:
            writer.metadata.custom_data[DROPS_KEY] = str(json.loads(data)["lost"])
        else:
            writer.write(topic, data, t_ns, t_ns)
        pos = end
    view.release()
    del buf[:pos]


def main(argv: list[str] | None = None) -> int:
    """The writer process: frames from stdin into the bag ``argv[0]`` until the pipe closes."""
    from .mcap_writer import BagWriteError, BagWriter

    argv = sys.argv[1:] if argv is None else argv
    for sig in _STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    bag = Path(argv[0])
    try:
        writer = BagWriter(bag, custom_data={"ckcm_ros.recorder": "ckcm_arm in-process feed"})
    except BagError as exc:
        print(f"feed: {exc}", file=sys.stderr, flush=True)
        return 2
    fd = sys.stdin.fileno()
    buf = bytearray()
    status = 0
    try:
        while True:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                chunk = os.read(fd, PIPE_SIZE)
                if not chunk:
                    break
                buf += chunk
                write_frames(buf, writer)
            writer.tick()
    except BagWriteError as exc:
        print(f"feed: {exc}; recording stopped", file=sys.stderr, flush=True)
        status = 1
    finally:
        meta = writer.close()
    if buf and status == 0:
        print(f"feed: {len(buf)} bytes of an unfinished message at the end", file=sys.stderr)
    print(
        f"feed: {meta.message_count} messages written to {bag} ({time.strftime('%H:%M:%S')})",
        file=sys.stderr,
        flush=True,
    )
    return status


if __name__ == "__main__":
    raise SystemExit(main())
