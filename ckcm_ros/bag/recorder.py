"""recorder: record ROS 2 topics into a rosbag2 MCAP bag (the command line of ``ros2 bag record``).

Usage::

    # every topic (under the node namespace, if one is given)
    ckcm_recorder -o DIR -a
    # named topics (relative names resolve in the node namespace)
    ckcm_recorder -o DIR /left/setpoint ...
    ckcm_recorder -o DIR -e '/left/.*' [-x REGEX] [--max-bag-size BYTES] [--max-bag-duration S]
             [--compression-format none|lz4|zstd] [--polling-interval MS]
             [--include-hidden-topics]
    # recover a bag whose recorder was killed (writes metadata.yaml)
    ckcm_recorder --reindex DIR

How nothing gets lost: every topic has a serialized (raw) subscription; a take thread
(:class:`~ckcm_ros.ros.take_loop.TakeLoop`) waits on them and puts ``(topic, CDR bytes, receive
time, source time, sequence number)`` on an unbounded queue; a writer thread drains the queue into
:class:`~ckcm_ros.bag.mcap_writer.BagWriter`. Both let messages gather for `GATHER_S` after each
batch: one wake-up per batch, not per message. The subscription requests the QoS its publishers
offer (reliable if all are, transient-local if all are, as rosbag2 does) with a deep history, so
DDS never discards a sample while the take thread catches up. Possible losses are counted, not
hidden: DDS "message lost" events and gaps in a single publisher's sequence numbers are reported
per topic at the end (and stored in ``metadata.yaml`` ``custom_data``).
"""

from __future__ import annotations

import argparse
import datetime
import queue
import re
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ckcm_ros.ros import signals
from ckcm_ros.ros.take_loop import TakeLoop

from . import msgdefs
from .cli import add_realtime_option, apply_realtime, split_ros_args
from .mcap_writer import BagWriteError, BagWriter, available_compressions
from .metadata import BagError, qos_to_dict

DEFAULT_DEPTH = 2000
BURST = 256  # messages taken per callback at most (keeps the topics served in turn)
#: [s] how long the take and writer threads let messages gather before they wake again: one
#: wake-up for a batch instead of one per message (see docs/loop_bench.md)
GATHER_S = 0.005


@dataclass
class TopicStats:
    """The counts of one recorded topic: received, lost (DDS events, sequence gaps), last write."""

    name: str
    msgtype: str
    received: int = 0
    lost_events: int = 0
    seq_gaps: int = 0
    last_seq: int | None = None
    last_rx: int = 0  # receive time of the newest written message [ns since epoch]
    last_write: float = 0.0  # time.monotonic() of that write
    seq_checked: bool = True  # sequence check valid while a single publisher is seen


@dataclass
class Selection:
    """Which topics to record (``ros2 bag record`` semantics)."""

    all: bool = False
    names: list[str] = field(default_factory=list)
    regex: re.Pattern | None = None
    exclude: re.Pattern | None = None
    include_hidden: bool = False
    namespace: str = "/"

    def matches(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded.

        Not excluded, and named, or (unless hidden) matching the regex or, with ``all``, in the
        namespace.
        """
        if self.exclude is not None and self.exclude.search(topic):
            return False
        if topic in self.names:
            return True
        if not self.include_hidden and any(part.startswith("_") for part in topic.split("/")):
            return False
        if self.regex is not None and self.regex.search(topic):
            return True
        if self.all:
            ns = self.namespace.rstrip("/")
            return not ns or topic.startswith(ns + "/")
        return False


def _writer_loop(
    q: queue.SimpleQueue,
    writer: BagWriter,
    stats: list[TopicStats],
    status: dict,
    on_error=lambda: None,
) -> None:
    """Drain the queue into the bag until the ``None`` sentinel.

    Topic registrations come through the same queue so they always precede the topic's first
    message. A write failure (disk full) ends the loop: it is kept in ``status["error"]`` and
    ``on_error()`` stops the recording.
    """
    try:
        _write_all(q, writer, stats, status)
    except BagWriteError as exc:
        status["error"] = exc
        on_error()


def _write_all(
    q: queue.SimpleQueue, writer: BagWriter, stats: list[TopicStats], status: dict
) -> None:
    n = 0
    while True:
        try:
            item = q.get_nowait()
        except queue.Empty:
            writer.tick()
            time.sleep(GATHER_S)  # a batch gathers; an idle queue blocks below
            try:
                item = q.get(timeout=0.05)
            except queue.Empty:
                continue
        if item is None:
            break
        if item[0] == -1:  # ("add", ...)
            _, name, msgtype, offered = item
            writer.add_topic(name, msgtype, offered)
            continue
        tid, data, rx, tx, seq = item
        writer.write(tid, data, rx, tx)
        st = stats[tid]
        st.received += 1
        st.last_rx = rx
        st.last_write = time.monotonic()
        if rx > status.get("newest_rx", 0):
            status["newest_rx"] = rx
        if st.seq_checked and seq:
            if st.last_seq is not None:
                if seq <= st.last_seq:  # a second publisher or a restart: stop judging gaps
                    st.seq_checked = False
                elif seq > st.last_seq + 1:
                    st.seq_gaps += seq - st.last_seq - 1
            st.last_seq = seq
        n += 1
        if n & 255 == 0:
            writer.tick()
            status["backlog"] = max(status.get("backlog", 0), q.qsize())


class Recorder:
    """The recording node: discovery timer, raw subscriptions, queue; a thread runs the writer."""

    def __init__(
        self,
        node,
        writer: BagWriter,
        selection: Selection,
        depth: int,
        poll_s: float,
        discovery: bool = True,
        on_error=lambda: None,
    ) -> None:
        self.node = node
        self.writer = writer
        self.selection = selection
        self.depth = depth
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.stats: list[TopicStats] = []
        self.status: dict = {"newest_rx": 0}
        self._known: dict[str, int] = {}
        self._drain_from = (0, 0.0)  # (time.time_ns(), time.monotonic()) of the stop
        self._skipped: set[str] = set()
        self._subs = []
        self._thread = threading.Thread(
            target=_writer_loop,
            name="bag-writer",
            daemon=True,
            args=(self.queue, writer, self.stats, self.status, on_error),
        )
        self._thread.start()

        def take_failed(exc: Exception) -> None:
            print(f"recorder: taking messages failed: {exc}", file=sys.stderr, flush=True)
            on_error()

        self._taken = TakeLoop(node.context, "bag-take", take_failed, gather_s=GATHER_S)
        self.discover()
        self._timer = node.create_timer(poll_s, self.discover) if discovery else None

    def discover(self) -> None:
        """Subscribe to every selected topic that has publishers and is not recorded yet."""
        for name, types in self.node.get_topic_names_and_types():
            if name in self._known or name in self._skipped or not self.selection.matches(name):
                continue
            publishers = self.node.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            msgtype = types[0]
            if len(types) > 1:
                self.node.get_logger().warning(
                    f"topic {name} has several types {types}; recording {msgtype}"
                )
            try:
                cls = msgdefs.message_class(msgtype)
            except msgdefs.UnknownMessageTypeError:
                self.node.get_logger().warning(
                    f"not recording {name}: message type {msgtype} is not installed"
                )
                self._skipped.add(name)
                continue
            self._subscribe(name, msgtype, cls, publishers)

    def _subscribe(self, name: str, msgtype: str, cls, publishers) -> None:
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        offered = [p.qos_profile for p in publishers]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        tid = len(self.stats)
        st = TopicStats(name, msgtype)
        self.stats.append(st)
        self._known[name] = tid
        self.queue.put((-1, name, msgtype, [qos_to_dict(q) for q in offered]))

        def on_lost(event, _st=st) -> None:
            _st.lost_events += int(getattr(event, "total_count_change", 1) or 1)

        events = SubscriptionEventCallbacks(message_lost=on_lost)
        group = self._taken.group
        try:
            sub = self.node.create_subscription(
                cls, name, _never, qos, raw=True, event_callbacks=events, callback_group=group
            )
        except Exception:  # rmw without the message-lost event: subscribe without it
            sub = self.node.create_subscription(
                cls, name, _never, qos, raw=True, callback_group=group
            )
        self._subs.append(sub)
        self._taken.add(sub, _taker(self.queue, cls, tid))
        self.node.get_logger().info(
            f"recording {name} [{msgtype}] "
            f"({'reliable' if reliable else 'best effort'}, "
            f"{'transient local' if latched else 'volatile'})"
        )

    @property
    def error(self) -> BagWriteError | None:
        """The write failure that ended the recording, if any."""
        return self.status.get("error")

    def begin_drain(self) -> None:
        """Mark the stop: :meth:`drained` judges what was received before this moment."""
        self.stop_discovery()
        self._drain_from = (time.time_ns(), time.monotonic())

    def drained(self, idle_s: float = 0.3) -> bool:
        """True once everything DDS had received before :meth:`begin_drain` is written.

        Per topic: it has written a message received after the stop, or it has written nothing for
        ``idle_s`` (counted from the stop at the earliest) while the writer is caught up (queue
        empty, or a message of any topic received after the stop written). So a publisher that is
        alive but quiet (a ``~/status`` topic) no longer holds the recorder for the whole drain
        timeout.
        """
        stop_ns, stop_mono = self._drain_from
        now = time.monotonic()
        caught_up = self.queue.qsize() == 0 or self.status["newest_rx"] >= stop_ns
        return all(
            s.last_rx >= stop_ns or (caught_up and now - max(s.last_write, stop_mono) >= idle_s)
            for s in self.stats
        )

    def stop_discovery(self) -> None:
        """Stop the discovery timer: no topic is subscribed from now on."""
        if self._timer is not None:
            self._timer.cancel()

    def stop(self) -> None:
        """Stop subscribing, write everything queued and close the bag."""
        self.stop_discovery()
        self._taken.stop()
        for sub in self._subs:
            self.node.destroy_subscription(sub)
        self._subs.clear()
        self.queue.put(None)
        self._thread.join()
        # Missing messages per topic: the sequence gaps of a single publisher (exact), else the DDS
        # lost-sample events (they report the same losses, so the two are never added up).
        drops = {
            s.name: {
                "missing": s.seq_gaps if s.seq_checked else s.lost_events,
                "sequence_gaps": s.seq_gaps,
                "lost_events": s.lost_events,
            }
            for s in self.stats
            if s.lost_events or s.seq_gaps
        }
        self.writer.metadata.custom_data["ckcm_ros.recorder.drops"] = str(
            sum(d["missing"] for d in drops.values())
        )
        self.writer.close()
        self.drops = drops


def _never(_msg) -> None:
    """The callback of a recorded topic: never called, the take loop takes its messages."""
    raise AssertionError("recorded topics are taken by the take loop")


def _taker(out: queue.SimpleQueue, cls, tid: int):
    """The take function of one recorded topic: queue what waits, up to BURST messages."""
    put = out.put

    def take(sub) -> None:
        take_message = sub.handle.take_message
        for _ in range(BURST):
            taken = take_message(cls, True)
            if taken is None:
                return
            data, info = taken
            put(
                (
                    tid,
                    data,
                    info["received_timestamp"] or time.time_ns(),
                    info["source_timestamp"],
                    info["publication_sequence_number"],
                )
            )

    return take


def _default_name() -> str:
    return datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``ckcm_recorder``."""
    ap = argparse.ArgumentParser(
        prog="ckcm_recorder",
        description="Record ROS 2 topics to a rosbag2 MCAP bag "
        "(the options of `ros2 bag record`).",
    )
    ap.add_argument("topics", nargs="*", help="topics to record")
    ap.add_argument("-o", "--output", type=Path, help="bag directory to create (must not exist)")
    ap.add_argument(
        "-a", "--all", action="store_true", help="record every topic (of the node namespace)"
    )
    ap.add_argument("-e", "--regex", help="record topics matching this regular expression")
    ap.add_argument(
        "-x", "--exclude", "--exclude-regex", dest="exclude", help="do not record topics matching"
    )
    ap.add_argument("--topics", dest="topic_list", nargs="+", default=[], help="topics to record")
    ap.add_argument(
        "-s", "--storage", default="mcap", choices=["mcap"], help="storage plugin (only mcap)"
    )
    ap.add_argument(
        "-b",
        "--max-bag-size",
        type=int,
        default=0,
        help="split files at this size [bytes], 0 = off",
    )
    ap.add_argument(
        "-d", "--max-bag-duration", type=float, default=0.0, help="split files after S seconds"
    )
    ap.add_argument(
        "--compression-format",
        default="none",
        choices=["none", "lz4", "zstd"],
        help=f"MCAP chunk compression (available here: {', '.join(available_compressions())})",
    )
    ap.add_argument("--chunk-size", type=int, default=768 * 1024, help="MCAP chunk size [bytes]")
    ap.add_argument(
        "--flush-interval",
        type=float,
        default=1.0,
        help="close a chunk at least this often [s] (bounds the loss on a crash)",
    )
    ap.add_argument(
        "-p", "--polling-interval", type=float, default=100.0, help="topic discovery period [ms]"
    )
    ap.add_argument(
        "--no-discovery", action="store_true", help="only subscribe to topics present at start"
    )
    ap.add_argument(
        "--include-hidden-topics", action="store_true", help="also record hidden topics (_name)"
    )
    ap.add_argument(
        "--qos-depth", type=int, default=DEFAULT_DEPTH, help="subscription history depth"
    )
    ap.add_argument(
        "--drain-timeout",
        type=float,
        default=10.0,
        help="on SIGINT/SIGTERM, up to this long [s] to write what DDS already received "
        "(a second signal stops at once)",
    )
    add_realtime_option(ap, " so that DDS and the writer keep up on a loaded machine")
    ap.add_argument(
        "--reindex",
        type=Path,
        metavar="DIR",
        help="recover DIR after a crash: rewrite unfinished .mcap files, write metadata.yaml",
    )
    return ap


def _reindex(path: Path) -> int:
    from .reader import reindex

    try:
        md = reindex(path)
    except BagError as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"recorder: reindexed {path}: {md.message_count} messages on {len(md.topics)} topics "
        f"in {len(md.files)} file(s)"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run ``ckcm_recorder`` (or its ``--reindex``); returns the exit status."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    if args.reindex is not None:
        signals.default_actions()  # a reindex cut short must not end with status 0
        return _reindex(args.reindex)
    names = list(args.topics) + list(args.topic_list)
    if not (args.all or args.regex or names):
        print("recorder: error: nothing to record: give topics, -a or -e REGEX", file=sys.stderr)
        return 2
    try:
        regex = re.compile(args.regex) if args.regex else None
        exclude = re.compile(args.exclude) if args.exclude else None
    except re.error as exc:
        print(f"recorder: error: bad regular expression ({exc})", file=sys.stderr)
        return 2
    out = args.output or Path(_default_name())
    # From the first file written on, a stop signal ends the recording as a complete bag.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        writer = BagWriter(
            out,
            compression=args.compression_format,
            chunk_size=args.chunk_size,
            max_bag_size=args.max_bag_size,
            max_bag_duration=args.max_bag_duration,
            flush_interval=args.flush_interval,
        )
    except BagError as exc:
        print(f"recorder: error: {exc}", file=sys.stderr)
        return 2

    sched = apply_realtime(args.realtime)
    rclpy.init(args=["recorder", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("recorder", start_parameter_services=False)
    selection = Selection(
        all=args.all,
        names=[node.resolve_topic_name(n) for n in names],
        regex=regex,
        exclude=exclude,
        include_hidden=args.include_hidden_topics,
        namespace=node.get_namespace(),
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = Recorder(
        node,
        writer,
        selection,
        args.qos_depth,
        args.polling_interval / 1000.0,
        discovery=not args.no_discovery,
        on_error=stop.set,
    )
    spinner = threading.Thread(target=_spin, args=(executor, stop), name="spin", daemon=True)
    spinner.start()
    print(f"recorder: recording to {out} ({sched}; Ctrl-C to stop)", flush=True)
    while not stop.wait(0.2):
        pass
    # Messages DDS already holds for us are part of the recording: keep spinning until they are
    # written.
    deadline = time.monotonic() + args.drain_timeout
    recorder.begin_drain()
    stop.clear()
    while (
        recorder.error is None
        and not recorder.drained()
        and time.monotonic() < deadline
        and not stop.is_set()
    ):
        time.sleep(0.05)
    executor.shutdown(timeout_sec=1.0)
    spinner.join(timeout=5.0)
    try:
        recorder.stop()
    except BagWriteError as exc:  # not even metadata.yaml could be written
        print(f"recorder: error: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if recorder.error is not None:
        md = writer.metadata
        print(
            f"recorder: error: {recorder.error}; recording stopped: {md.message_count} messages "
            f"kept in {out} (metadata.yaml written)",
            file=sys.stderr,
            flush=True,
        )
        return 1
    total = sum(s.received for s in recorder.stats)
    print(
        f"recorder: wrote {total} messages on {len(recorder.stats)} topics to {out} "
        f"({len(writer.metadata.files)} file(s); largest write backlog "
        f"{recorder.status.get('backlog', 0)} messages)",
        flush=True,
    )
    for s in recorder.stats:
        print(f"  {s.name}: {s.received}", flush=True)
    if recorder.drops:
        print(f"recorder: WARNING possible drops: {recorder.drops}", file=sys.stderr, flush=True)
    return 0


def _spin(executor, stop: threading.Event) -> None:
    """Spin until the executor is shut down (the discovery timer).

    The recorded messages themselves are taken by a :class:`~ckcm_ros.ros.take_loop.TakeLoop`.
    """
    try:
        executor.spin()
    except Exception as exc:  # an executor error must stop the recording loudly, not hang it
        print(f"recorder: executor stopped: {exc}", file=sys.stderr)
    finally:
        stop.set()


if __name__ == "__main__":
    sys.exit(main())
