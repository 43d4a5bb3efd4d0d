"""`Handover`: the control path between the nodes of one process, without DDS.

In the composed arm executable (``ckcm_arm``) the three nodes of an arm share a process. The four
control-path topics (``actuator/state``, ``platform/pose``, ``setpoint``, ``actuator/command``) are
still published over DDS for observers and the recorder, but the nodes of the process hand each
message to each other directly: a publish queues the message object for the in-process
subscribers, and the spin loop (:func:`ckcm_ros.ros.node.spin`) delivers the queue between
executor turns. The simulation also sets the other nodes' ROS clocks directly, so no node of the
process receives ``/clock``.

A composed arm started with ``-o BAG`` also records its nodes' topics in-process: the handover
then holds the recording (`ckcm_ros.bag.recording.Recording`), every publisher of the nodes hands
its messages to it, and each delivery ends by sending it on (`Feed.send`: in batches).

A node built without a handover (the separate executables) publishes and subscribes as usual.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.time import Time

#: The topics a composed arm hands over in-process (relative to the arm's namespace).
CONTROL_TOPICS: tuple[str, ...] = (
    "actuator/state",
    "platform/pose",
    "setpoint",
    "actuator/command",
)


class HandoverPublisher:
    """A DDS publisher whose messages also reach the in-process subscribers of the same topic."""

    def __init__(self, publisher, handover: Handover, topic: str) -> None:
        self._publisher = publisher
        self._handover = handover
        self._topic = topic

    def publish(self, msg: Any) -> None:
        """Publish over DDS, then queue ``msg`` for the in-process subscribers."""
        self._publisher.publish(msg)
        self._handover.post(self._topic, msg)


class Handover:
    """In-process subscribers per topic, the queue of messages for them and the clocks to drive."""

    def __init__(self, topics: tuple[str, ...] = CONTROL_TOPICS, recording=None) -> None:
        self.topics = frozenset(topics)
        #: the arm's own bag (`ckcm_ros.bag.recording.Recording`), or None
        self.recording = recording
        self._subscribers: dict[str, list[Callable[[Any], None]]] = {t: [] for t in topics}
        self._queue: deque = deque()
        self._clocks: list = []

    def carries(self, topic: str) -> bool:
        """True if ``topic`` is handed over in-process (its DDS subscription is not created)."""
        return topic in self.topics

    def subscribe(self, topic: str, callback: Callable[[Any], None]) -> None:
        """Add an in-process subscriber of ``topic`` (one of the handed-over topics)."""
        self._subscribers[topic].append(callback)

    def post(self, topic: str, msg: Any) -> None:
        """Queue ``msg`` for every in-process subscriber of ``topic``."""
        for callback in self._subscribers.get(topic, ()):
            self._queue.append((callback, msg))

    @property
    def pending(self) -> bool:
        """True while messages wait to be delivered."""
        return bool(self._queue)

    def deliver(self, limit: int = 8) -> None:
        """Deliver queued messages, and those their callbacks queue, up to ``limit`` of them.

        Delivery stops when none is left or ``limit`` were delivered: a lockstep loop never empties
        the queue, and the executor must get its turns (`ckcm_ros.ros.node.spin` gives it two
        after each delivery). A step is four messages, so the default gives the executor a turn
        per step: its events (a 250 Hz ``master/pose`` stream, as the demo's, service requests)
        keep up with a lockstep arm. A 1 kHz master stream in lockstep does not: about half of
        its samples were dropped from the subscription's queue (keep-last 10), 694 of 1364 taken
        (docs/loop_bench.md). With 64 (16 steps) a 250 Hz master stream outran the turns, and a
        service request waited behind hundreds of its events for seconds. Then what the delivered
        callbacks published goes to the recording, if the arm records (without waiting, in batches:
        `ckcm_ros.bag.feed.Feed.send`).
        """
        queue = self._queue
        for _ in range(limit):
            if not queue:
                break
            callback, msg = queue.popleft()
            callback(msg)
        if self.recording is not None:
            self.recording.feed.send()

    def drive_clock(self, clock) -> None:
        """Let the simulation set this ROS clock (instead of a ``/clock`` subscription)."""
        self._clocks.append(clock)

    def set_time(self, t_ns: int) -> None:
        """Set every driven clock to the simulated time ``t_ns``."""
        if self._clocks:
            now = Time(nanoseconds=t_ns)
            for clock in self._clocks:
                clock.set_ros_time_override(now)
