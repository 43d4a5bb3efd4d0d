"""`RecordedPublisher`: a publisher whose messages also go into the composed arm's own bag.

``ckcm_arm -o BAG`` records the topics its nodes publish in-process (:mod:`ckcm_ros.bag.feed`),
so that no recorder process needs them over DDS. Each publish takes the time (the clock of the
DDS source timestamp), publishes over DDS as before, and hands the CDR bytes to the feed: the
control path publishes bytes already (`ckcm_ros.ros.convert`), a typed message (markers, status,
diagnostics) is serialized here.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from rclpy.serialization import serialize_message

from .feed import Feed
from .metadata import qos_to_dict


class RecordedPublisher:
    """Publishes over DDS and records each message in the feed, with the time of the publish."""

    def __init__(self, publisher, feed: Feed, topic: int) -> None:
        self._publisher = publisher
        self._feed = feed
        self._topic = topic

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` (a message or its CDR bytes) and record it."""
        t_ns = time.time_ns()
        self._publisher.publish(msg)
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        self._feed.add(self._topic, data, t_ns)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._publisher, name)


class Recording:
    """The feed of a composed arm and which topics it takes (all, or the ones named)."""

    def __init__(self, feed: Feed, topics: Sequence[str] = ()) -> None:
        self.feed = feed
        self.topics = tuple(topics)
        self._handles: dict[str, int] = {}  # one bag topic per name (each node has /diagnostics)

    def wants(self, resolved: str, namespace: str) -> bool:
        """Whether the topic ``resolved`` is recorded; a relative name is in ``namespace``."""
        if not self.topics:
            return True
        ns = namespace.rstrip("/")
        return any(resolved == (t if t.startswith("/") else f"{ns}/{t}") for t in self.topics)

    def tap(self, node, publisher):
        """``publisher`` of ``node``, recorded if its topic is wanted."""
        name = publisher.topic_name
        if not self.wants(name, node.get_namespace()):
            return publisher
        topic = self._handles.get(name)
        if topic is None:
            msg_type = publisher.msg_type
            type_name = f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"
            topic = self.feed.add_topic(name, type_name, qos_to_dict(publisher.qos_profile))
            self._handles[name] = topic
        return RecordedPublisher(publisher, self.feed, topic)
