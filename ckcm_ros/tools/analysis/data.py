"""Load the CKCM topics of a bag into numpy time series, one :class:`ArmData` per arm namespace.

Topics are grouped by their namespace prefix (the topic contract, docs/topics): ``/left/setpoint``
and ``/left/kinematics_node/status`` belong to arm ``/left``; a bag of a single un-namespaced arm
gives arm ``/``. Messages are decoded as the nodes decode them: the control-path topics with the
CDR readers of :mod:`ckcm_ros.ros.convert` (``*Wire``, one per topic, built from the topic's first
message that converts: every message of that structure is read straight from its bytes, any other
is deserialized and converted with all the checks of the ``*_from_msg`` functions, in the frame of
that first message), the status with the installed message classes. A message that does not
convert is counted in ``ArmData.undecodable`` and skipped.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ckcm_ros.bag import msgdefs
from ckcm_ros.bag.metadata import BagError
from ckcm_ros.bag.reader import BagReader

#: relative topic -> (series key, expected type)
SERIES_TOPICS = {
    "master/pose": ("master", "geometry_msgs/msg/PoseStamped"),
    "setpoint": ("setpoint", "trajectory_msgs/msg/MultiDOFJointTrajectory"),
    "platform/pose": ("pose", "geometry_msgs/msg/PoseStamped"),
    "actuator/command": ("command", "sensor_msgs/msg/JointState"),
    "actuator/state": ("state", "sensor_msgs/msg/JointState"),
    "actuator/force_terms": ("force_terms", "std_msgs/msg/Float64MultiArray"),
}
STATUS_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"


@dataclass
class Series:
    """Samples of one topic: receive, publish and header times [ns] and named value arrays.

    Receive (log) times are the recorder's, publish times the publisher's DDS source timestamps.
    """

    log_time: list = field(default_factory=list)
    stamp: list = field(default_factory=list)
    values: dict = field(default_factory=dict)
    publish_time: list = field(default_factory=list)

    def append(self, log_time: int, stamp: int, publish_time: int = 0, **values) -> None:
        """Add one sample: its times [ns] and its named values."""
        self.log_time.append(log_time)
        self.publish_time.append(publish_time)
        self.stamp.append(stamp)
        for k, v in values.items():
            self.values.setdefault(k, []).append(v)

    def finish(self) -> None:
        """Lists -> arrays (int64 times, float64 values)."""
        self.log_time = np.asarray(self.log_time, dtype=np.int64)
        self.publish_time = np.asarray(self.publish_time, dtype=np.int64)
        self.stamp = np.asarray(self.stamp, dtype=np.int64)
        self.values = {k: np.asarray(v, dtype=float) for k, v in self.values.items()}

    def __len__(self) -> int:
        return len(self.log_time)


@dataclass
class ArmData:
    """Everything recorded for one arm namespace."""

    namespace: str
    series: dict = field(default_factory=dict)  # key -> Series
    events: list = field(default_factory=list)  # status events as dicts
    undecodable: dict = field(default_factory=dict)  # topic -> (count, first reason)

    def get(self, key: str) -> Series | None:
        """The series of ``key`` if it has any samples, else None."""
        s = self.series.get(key)
        return s if s is not None and len(s) else None


def classify(topic: str, msgtype: str) -> tuple[str, str] | None:
    """``(namespace, key)`` of a CKCM topic, else None.

    ``key`` is one of the SERIES_TOPICS values or ``'status'``.
    """
    for rel, (key, expected) in SERIES_TOPICS.items():
        if (topic == "/" + rel or topic.endswith("/" + rel)) and msgtype == expected:
            return topic[: -len(rel) - 1] or "/", key
    if topic.endswith("/status") and msgtype == STATUS_TYPE:
        node = topic[: -len("/status")]
        ns = node.rsplit("/", 1)[0]
        return ns or "/", "status"
    return None


class Progress:
    """A one-line progress bar on stderr for long bags (no dependency; throttled to 5 Hz).

    Drawn on a terminal only: in a log file each redraw would be a line of its own.
    """

    def __init__(self, total: int, label: str, enabled: bool) -> None:
        self.total, self.label = max(total, 1), label
        self.enabled = enabled and total > 0 and sys.stderr.isatty()
        self._last = 0.0

    def update(self, n: int) -> None:
        """Redraw the bar at ``n`` of ``total`` done (at most every 0.2 s until the end)."""
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.2 and n < self.total:
            return
        self._last = now
        frac = min(n / self.total, 1.0)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% ({n}/{self.total})")
        sys.stderr.flush()

    def close(self, n: int) -> None:
        """Draw the final state (``n`` done) and end the line."""
        if self.enabled:
            self._last = 0.0
            self.update(self.total if n >= self.total else n)
            sys.stderr.write("\n")


def _reader(key: str, first):
    """``read(data) -> (stamp_ns, values)`` of a series topic, from its ``first`` message.

    ``read`` takes CDR bytes or a message object and decodes them with the topic's CDR reader
    (`ckcm_ros.ros.convert`), built for the structure (frame, joint) of ``first``.
    """
    from ckcm_ros.ros import convert

    if key in ("master", "pose"):
        pose = convert.PoseStampedWire(first.header.frame_id)

        def read_pose(data):
            stamp, phi = pose.decode(data)
            return stamp, {"phi": phi}

        return read_pose
    if key == "setpoint":
        joint = first.joint_names[0] if len(first.joint_names) == 1 else ""
        setpoint = convert.SetpointWire(first.header.frame_id, joint)

        def read_setpoint(data):
            stamp, phi, phid, _ = setpoint.decode(data)
            return stamp, {"phi": phi, "phid": phid}

        return read_setpoint
    if key in ("command", "state"):
        return convert.JointStateWire().decode
    if key == "force_terms":
        terms = convert.ForceTermsWire()
        return lambda data: (0, {"terms": terms.decode(data)})
    raise KeyError(key)


def load_bag(bag_dir: Path, progress: bool = True) -> tuple[dict[str, ArmData], dict]:
    """Read a bag; returns ``({namespace: ArmData}, bag_info)``. Raises BagError for a bad bag."""
    from rclpy.serialization import deserialize_message

    reader = BagReader(Path(bag_dir))
    wanted: dict[str, tuple[str, str]] = {}
    for name, info in reader.topics.items():
        where = classify(name, msgdefs.normalize_type(info.type) if info.type else "")
        if where is None:
            continue
        try:
            msgdefs.message_class(info.type)
        except msgdefs.UnknownMessageTypeError:
            raise BagError(
                f"{reader.path}: topic {name} has message type {info.type!r} "
                "that is not installed here"
            ) from None
        wanted[name] = where
    arms: dict[str, ArmData] = {}
    for ns, _ in wanted.values():
        arms.setdefault(ns, ArmData(namespace=ns))
    total = sum(reader.topics[t].message_count for t in wanted)
    bar = Progress(total, f"analysing {Path(bag_dir).name}", enabled=progress and total >= 20000)
    n = 0
    first_log = None
    readers: dict = {}  # series topic -> its `_reader`, from its first message that converts
    for m in reader.messages(list(wanted)):
        n += 1
        if n % 1000 == 0:
            bar.update(n)
        first_log = m.log_time if first_log is None else min(first_log, m.log_time)
        ns, key = wanted[m.topic]
        arm = arms[ns]
        data = m.data
        read = readers.get(m.topic)
        if read is None:  # a status message, or the first message of a series topic
            try:
                data = deserialize_message(data, msgdefs.message_class(m.msgtype))
            except Exception as exc:  # malformed CDR: rclpy raises several types
                _bad(arm, m.topic, f"CDR decode failed ({type(exc).__name__})")
                continue
            if key == "status":
                arm.events.append(
                    {
                        "log_time": m.log_time,
                        "publish_time": m.publish_time,
                        "node": m.topic[: -len("/status")],
                        "level": _level(data.level),
                        "message": data.message,
                        "values": {kv.key: kv.value for kv in data.values},
                    }
                )
                continue
            read = _reader(key, data)
        try:
            stamp, values = read(data)
        except ValueError as exc:  # convert.InputError
            _bad(arm, m.topic, str(exc))
            continue
        readers.setdefault(m.topic, read)
        arm.series.setdefault(key, Series()).append(m.log_time, stamp, m.publish_time, **values)
    bar.close(n)
    for arm in arms.values():
        for s in arm.series.values():
            s.finish()
        arm.events.sort(key=lambda e: e["log_time"])
    md = reader.metadata
    info = {
        "bag": str(bag_dir),
        "messages": md.message_count,
        "duration_s": md.duration / 1e9,
        "start_ns": md.starting_time,
        "topics": len(md.topics),
        "analysed_messages": n,
        "first_log_ns": first_log if first_log is not None else md.starting_time,
    }
    return arms, info


def _level(value) -> int:
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def _bad(arm: ArmData, topic: str, reason: str) -> None:
    count, first = arm.undecodable.get(topic, (0, reason))
    arm.undecodable[topic] = (count + 1, first)
