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
from collections.abc import Collection, Sequence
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


def load_bag(
    bags: Path | Sequence[Path], progress: bool = True, namespaces: Collection[str] | None = None
) -> tuple[dict[str, ArmData], dict]:
    """Read a bag, or several read together; returns ``({namespace: ArmData}, bag_info)``.

    Several bags are those of one run: each composed arm's own (``ckcm_arm -o``) beside the
    recorder's of the rest of the graph. A topic may be in one of them only. ``namespaces``: read
    the topics of these arms only (a bag without any is not scanned). Raises BagError for a bad
    bag or a topic found in two.
    """
    readers = open_bags(bags)
    dirs = [r.path for r in readers]
    wanted = [
        {t: w for t, w in _wanted(r).items() if namespaces is None or w[0] in namespaces}
        for r in readers
    ]
    seen: dict[str, Path] = {}
    for d, w in zip(dirs, wanted, strict=True):
        for name in w:
            if name in seen:
                raise BagError(
                    f"topic {name} is in two of the bags read together: {seen[name]} and {d}"
                )
            seen[name] = d
    arms: dict[str, ArmData] = {}
    for w in wanted:
        for ns, _ in w.values():
            arms.setdefault(ns, ArmData(namespace=ns))
    total = sum(r.topics[t].message_count for r, w in zip(readers, wanted, strict=True) for t in w)
    label = dirs[0].name + (f" and {len(dirs) - 1} more" if len(dirs) > 1 else "")
    bar = Progress(total, f"analysing {label}", enabled=progress and total >= 20000)
    n = 0
    first_logs = []
    for reader, w in zip(readers, wanted, strict=True):
        if not w:
            continue
        n, first_log = _read_series(reader, w, arms, bar, n)
        if first_log is not None:
            first_logs.append(first_log)
    bar.close(n)
    for arm in arms.values():
        for s in arm.series.values():
            s.finish()
        arm.events.sort(key=lambda e: e["log_time"])
    mds = [r.metadata for r in readers]
    start_ns = min(md.starting_time for md in mds)
    info = {
        "bag": ", ".join(str(d) for d in dirs),
        "messages": sum(md.message_count for md in mds),
        "duration_s": (max(md.starting_time + md.duration for md in mds) - start_ns) / 1e9,
        "start_ns": start_ns,
        "topics": sum(len(md.topics) for md in mds),
        "analysed_messages": n,
        "first_log_ns": min(first_logs) if first_logs else start_ns,
    }
    return arms, info


def open_bags(bags: Path | Sequence[Path]) -> list[BagReader]:
    """Readers of one bag or of several (BagError for none or a bad one)."""
    dirs = [Path(bags)] if isinstance(bags, (str, Path)) else [Path(b) for b in bags]
    if not dirs:
        raise BagError("no bag to read")
    return [BagReader(d) for d in dirs]


def arm_namespaces(readers: Sequence[BagReader]) -> set[str]:
    """The arm namespaces that have CKCM topics in the bags (from their metadata only)."""
    return {ns for r in readers for ns, _ in _wanted(r).values()}


def _wanted(reader: BagReader) -> dict[str, tuple[str, str]]:
    """The CKCM topics of a bag: topic -> ``(namespace, key)``; BagError for a type not here."""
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
    return wanted


def _read_series(
    reader: BagReader, wanted: dict, arms: dict[str, ArmData], bar: Progress, n: int
) -> tuple[int, int | None]:
    """Add the messages of the ``wanted`` topics to ``arms``, counting on from ``n``.

    Returns the count and the first log time [ns] (None for no message).
    """
    from rclpy.serialization import deserialize_message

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
    return n, first_log


def _level(value) -> int:
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def _bad(arm: ArmData, topic: str, reason: str) -> None:
    count, first = arm.undecodable.get(topic, (0, reason))
    arm.undecodable[topic] = (count + 1, first)
