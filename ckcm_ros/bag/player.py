"""player: republish a rosbag2 MCAP bag with its original timing and QoS (``ros2 bag play``).

The options are those of ``ros2 bag play``::

    ckcm_player BAG [--rate R] [--loop] [--topics T ...] [--remap FROM:=TO ...] [--clock [HZ]]
               [--start-offset S] [--delay S] [--wait-for-subscribers N] [--playback-duration S]

Messages are published in log-time order (the receive time the recorder stored) at
``start + (t - t_first - offset) / rate``; the CDR bytes go out unchanged through serialized
publishers whose QoS is the one the original publishers offered (``offered_qos_profiles``), or
rosbag2's default (reliable, volatile, keep-last 10) when the recorded offers disagree. ``--clock``
publishes ``rosgraph_msgs/Clock`` with the bag time at HZ (default 40, like rosbag2) on ``/clock``
(remappable). A reader thread decodes chunks ahead so chunk boundaries do not delay publishing.
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import sys
import threading
import time
from pathlib import Path

from . import msgdefs
from .cli import add_realtime_option, apply_realtime, split_ros_args
from .metadata import BagError, TopicInfo, qos_from_dict
from .reader import BagReader

PREFETCH = 20000
SPIN_NS = 100_000  # finish the last 0.1 ms of each wait by polling the clock (sleep overshoots)
LATENESS_SAMPLES = 1_000_000  # the lateness report covers the last million messages (long loops)
PUBLISHER_DEPTH = 1000  # reliable publishers keep this many unacknowledged messages per topic
SETTLE_S = 0.3  # after subscribers matched, let discovery settle on their side too


def publisher_qos(info: TopicInfo):
    """The QoS for republishing a topic: the recorded offer if publishers agreed, else a default.

    The recorded offer is used if all publishers agreed on the policies that matter for
    compatibility (reliability, durability, deadline, liveliness), else rosbag2's default.
    """
    from rclpy.qos import HistoryPolicy, QoSProfile

    keys = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    offers = info.offered_qos_profiles
    if offers and all(all(o[k] == offers[0][k] for k in keys) for o in offers):
        qos = qos_from_dict(
            offers[0], depth=max(int(offers[0].get("depth") or 0), PUBLISHER_DEPTH)
        )
        qos.history = HistoryPolicy.KEEP_LAST
        return qos
    return QoSProfile(depth=PUBLISHER_DEPTH)


def parse_remaps(items: list[str]) -> dict[str, str]:
    """``FROM:=TO`` items -> ``{FROM: TO}``; :class:`BagError` for an item without ``:=``."""
    out = {}
    for item in items:
        if ":=" not in item:
            raise BagError(f"bad --remap {item!r} (expected FROM:=TO)")
        src, dst = item.split(":=", 1)
        out[src] = dst
    return out


def lower_own_priority() -> None:
    """A real-time (SCHED_FIFO) calling thread drops one priority level.

    The publishing thread must preempt the reader, never wait for it.
    """
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            prio = os.sched_getparam(0).sched_priority
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(prio - 1, 1)))
    except (AttributeError, OSError):
        pass


class _Prefetch:
    """Reads messages ahead in a thread.

    ``get()`` returns the next one, or None at the end of the bag, on a read error (then in
    ``error``) or once ``stopped`` is set. The reader always ends the buffer with None, whatever
    happens to it, and every wait here also watches ``stopped``.
    """

    def __init__(
        self,
        reader: BagReader,
        topics: list[str],
        start: int | None,
        stop: int | None,
        stopped: threading.Event,
    ) -> None:
        self._buf: collections.deque = collections.deque()
        self._space = threading.Semaphore(PREFETCH)
        self._ready = threading.Semaphore(0)
        self._cancel = False
        self._primed = threading.Event()
        self._stopped = stopped
        self.error: BagError | None = None
        self._thread = threading.Thread(
            target=self._run, args=(reader, topics, start, stop), daemon=True
        )
        self._thread.start()

    def _run(self, reader, topics, start, stop) -> None:
        lower_own_priority()
        try:
            for m in reader.messages(topics, start=start, stop=stop):
                self._space.acquire()
                if self._cancel:
                    return
                self._buf.append(m)
                self._ready.release()
                if len(self._buf) >= PREFETCH // 2:
                    self._primed.set()
        except BagError as exc:
            self.error = exc
        except Exception as exc:  # noqa: BLE001 - a reader bug must end playback, not hang it
            self.error = BagError(f"{reader.path}: read failed ({type(exc).__name__}: {exc})")
        finally:
            self._buf.append(None)
            self._ready.release()
            self._primed.set()

    def wait_primed(self) -> None:
        """Block until the buffer is half full (or the bag ends).

        Playback then never waits on reading.
        """
        while not self._primed.wait(0.1) and not self._stopped.is_set():
            pass

    def get(self):
        while not self._ready.acquire(timeout=0.1):
            if self._stopped.is_set():
                return None
        m = self._buf.popleft()
        self._space.release()
        return m

    def cancel(self) -> None:
        self._cancel = True
        self._space.release()


class Player:
    """Publishes the messages of a bag on a node.

    ``play()`` returns the per-message lateness [ns].
    """

    def __init__(
        self,
        node,
        bag: BagReader,
        topics: list[str] | None,
        remap: dict[str, str],
        clock_hz: float | None,
        stopped: threading.Event | None = None,
    ) -> None:
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock

        self.node, self.bag = node, bag
        names = list(bag.topics) if not topics else [t for t in topics if t in bag.topics]
        if topics:
            missing = [t for t in topics if t not in bag.topics]
            if missing:
                node.get_logger().warning(f"not in the bag: {', '.join(missing)}")
        self.pubs = {}
        for name in names:
            info = bag.topics[name]
            if info.serialization_format != "cdr":
                raise BagError(
                    f"{bag.path}: topic {name} uses serialization "
                    f"{info.serialization_format!r} (cdr only)"
                )
            try:
                cls = msgdefs.message_class(info.type)
            except msgdefs.UnknownMessageTypeError:
                raise BagError(
                    f"{bag.path}: topic {name} has message type {info.type!r} that is not "
                    "installed here (leave it out with --topics)"
                ) from None
            self.pubs[name] = node.create_publisher(
                cls, remap.get(name, name), publisher_qos(info)
            )
        self.clock_pub = None
        if clock_hz:
            self.clock_pub = node.create_publisher(
                Clock, remap.get("/clock", "/clock"), QoSProfile(depth=10)
            )
            self.clock_period = int(1e9 / clock_hz)
            self._clock_msg = Clock()
        self.stopped = stopped or threading.Event()
        self.spin_ns = SPIN_NS

    def wait_for_subscribers(self, n: int, timeout: float) -> bool:
        """Wait until every topic with messages has ``n`` subscribers, then let discovery settle.

        Returns False on ``timeout`` seconds or once ``stopped`` is set.
        """
        deadline = time.monotonic() + timeout
        pubs = [p for name, p in self.pubs.items() if self.bag.topics[name].message_count != 0]
        while any(p.get_subscription_count() < n for p in pubs):
            if time.monotonic() > deadline or self.stopped.is_set():
                return False
            time.sleep(0.02)
        self.stopped.wait(SETTLE_S)
        return True

    def _publish_clock(self, bag_ns: int) -> None:
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
        self.clock_pub.publish(self._clock_msg)

    def _wait_until(self, target: int, first: int, t0: int, rate: float, state: dict) -> None:
        """Sleep until perf-counter time ``target`` [ns], publishing /clock meanwhile."""
        while not self.stopped.is_set():
            now = time.perf_counter_ns()
            if self.clock_pub is not None and now - state["clock"] >= self.clock_period:
                self._publish_clock(first + int((now - t0) * rate))
                state["clock"] = now
            left = target - now
            if left <= 0:
                return
            if left > self.spin_ns:
                step = left - self.spin_ns
                if self.clock_pub is not None:
                    step = min(step, self.clock_period)
                time.sleep(step / 1e9)

    def play_once(self, rate: float, start_offset: float, duration: float | None) -> list[int]:
        """One pass over the bag; returns the lateness of every publish [ns]."""
        first = self.bag.metadata.starting_time + int(start_offset * 1e9)
        stop = first + int(duration * 1e9) if duration else None
        pre = _Prefetch(self.bag, list(self.pubs), first, stop, self.stopped)
        pre.wait_primed()
        late: list[int] = []
        t0 = time.perf_counter_ns()
        state = {"clock": t0 - 10**12}
        try:
            while not self.stopped.is_set():
                m = pre.get()
                if m is None:
                    break
                target = t0 + int((m.log_time - first) / rate)
                self._wait_until(target, first, t0, rate, state)
                if self.stopped.is_set():
                    break
                self.pubs[m.topic].publish(m.data)
                late.append(time.perf_counter_ns() - target)
        finally:
            pre.cancel()
        if pre.error is not None and not self.stopped.is_set():  # the damage was reached
            raise pre.error
        return late

    def finish(self, timeout: float = 2.0) -> None:
        """Let reliable subscribers acknowledge the last messages.

        ``timeout`` seconds for all publishers together, a quarter of it once stopped by a signal.
        """
        from rclpy.duration import Duration

        deadline = time.monotonic() + (timeout / 4 if self.stopped.is_set() else timeout)
        for p in self.pubs.values():
            try:
                p.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.0)))
            except Exception:  # best effort publishers have nothing to acknowledge
                pass


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``ckcm_player``."""
    ap = argparse.ArgumentParser(
        prog="ckcm_player",
        description="Republish a rosbag2 MCAP bag (the options of `ros2 bag play`).",
    )
    ap.add_argument(
        "bag", type=Path, help="bag directory (metadata.yaml + .mcap) or one .mcap file"
    )
    ap.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor")
    ap.add_argument("-l", "--loop", action="store_true", help="play again and again")
    ap.add_argument("--topics", nargs="+", default=None, help="only these topics")
    ap.add_argument("-m", "--remap", nargs="+", default=[], help="FROM:=TO topic renames")
    ap.add_argument(
        "--clock",
        nargs="?",
        type=float,
        const=40.0,
        default=None,
        metavar="HZ",
        help="publish /clock with the bag time at HZ (default 40)",
    )
    ap.add_argument(
        "--start-offset", type=float, default=0.0, help="skip the first S seconds of the bag"
    )
    ap.add_argument(
        "--playback-duration", type=float, default=None, help="play only S seconds of the bag"
    )
    ap.add_argument("-d", "--delay", type=float, default=0.0, help="wait S seconds before playing")
    ap.add_argument(
        "--wait-for-subscribers",
        type=int,
        default=0,
        metavar="N",
        help="before playing, wait (up to 30 s) until every topic with messages has N subscribers",
    )
    add_realtime_option(ap, ": keeps the timing on a loaded machine")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run ``ckcm_player``; returns the exit status."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(own)
    if args.rate <= 0:
        print("player: error: --rate must be positive", file=sys.stderr)
        return 2
    try:
        remap = parse_remaps(args.remap)
        bag = BagReader(args.bag)  # a single .mcap file is scanned here: may take a while
    except BagError as exc:
        print(f"player: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # SIGINT while opening the bag: nothing was published
        return 130
    stopped = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopped.set())
    sys.setswitchinterval(0.0005)  # the reader thread must not hold the GIL for long
    sched = apply_realtime(args.realtime)
    rclpy.init(args=["player", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("player", start_parameter_services=False)
    code = 0
    try:
        player = Player(node, bag, args.topics, remap, args.clock, stopped)
        if sched.startswith("SCHED_FIFO"):
            player.spin_ns = 0  # real-time threads sleep precisely; never busy-wait at RT priority
        if args.wait_for_subscribers and not player.wait_for_subscribers(
            args.wait_for_subscribers, 30.0
        ):
            node.get_logger().warning("not every topic has its subscribers; playing anyway")
        if args.delay > 0:
            player.stopped.wait(args.delay)
        late: collections.deque = collections.deque(maxlen=LATENESS_SAMPLES)
        published = 0
        while not player.stopped.is_set():
            one = player.play_once(args.rate, args.start_offset, args.playback_duration)
            published += len(one)
            late.extend(one)
            if not args.loop:
                break
        player.finish()
        if late:
            late = sorted(late)
            p = lambda q: late[min(int(q * len(late)), len(late) - 1)] / 1e6  # noqa: E731
            print(
                f"player: published {published} messages; lateness p50 {p(0.5):.3f} ms, "
                f"p99 {p(0.99):.3f} ms, max {late[-1] / 1e6:.3f} ms ({sched})",
                flush=True,
            )
        else:
            print("player: nothing to publish", flush=True)
    except BagError as exc:
        print(f"player: error: {exc}", file=sys.stderr)
        code = 2
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
