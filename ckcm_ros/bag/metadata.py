"""rosbag2 bag metadata (``metadata.yaml``, format version 9 of ROS 2 Jazzy) and QoS profiles.

Layout (rosbag2_storage ``yaml.hpp``)::

    rosbag2_bagfile_information:
      version: 9
      storage_identifier: mcap
      duration: {nanoseconds: N}
      starting_time: {nanoseconds_since_epoch: N}
      message_count: N
      topics_with_message_count:
        - topic_metadata: {name, type, serialization_format, offered_qos_profiles: [..],
                           type_description_hash}
          message_count: N
      compression_format: ''
      compression_mode: ''
      relative_file_paths: [bag_0.mcap, ...]
      files: [{path, starting_time: {nanoseconds_since_epoch}, duration: {nanoseconds},
               message_count}]
      custom_data: {}
      ros_distro: jazzy

A QoS profile is a mapping ``history, depth, reliability, durability, deadline {sec, nsec},
lifespan, liveliness, liveliness_lease_duration, avoid_ros_namespace_conventions`` with policy
names as strings (version 9) or as rmw enum integers (versions <= 8, stored there as one YAML
string). This module is ROS-free; ``qos_to_dict``/``qos_from_dict`` convert rclpy ``QoSProfile``
objects by attribute access.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

METADATA_FILE = "metadata.yaml"
VERSION = 9
ROOT_KEY = "rosbag2_bagfile_information"
INFINITE_NS = 2**63 - 1

# rmw enum values of bags written before version 9 (offered_qos_profiles stored as integers).
_POLICY_NAMES = {
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "reliability": {
        0: "system_default",
        1: "reliable",
        2: "best_effort",
        3: "unknown",
        4: "best_available",
    },
    "durability": {
        0: "system_default",
        1: "transient_local",
        2: "volatile",
        3: "unknown",
        4: "best_available",
    },
    "liveliness": {
        0: "system_default",
        1: "automatic",
        2: "manual_by_node",
        3: "manual_by_topic",
        4: "unknown",
        5: "best_available",
    },
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
# Durations rmw implementations used for "infinite" before rmw had RMW_DURATION_INFINITE
# (Foxy bags).
_OLD_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF), (9223372036, 854775807)}


class BagError(Exception):
    """A bag that cannot be read or written; the message names the offending file."""


@dataclass
class TopicInfo:
    """One topic of a bag: what rosbag2 calls ``topic_metadata`` plus its message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileInfo:
    """One storage file of a bag (path relative to the bag directory)."""

    path: str
    starting_time: int = 0  # ns since epoch
    duration: int = 0  # ns
    message_count: int = 0


@dataclass
class BagMetadata:
    """The content of a bag's ``metadata.yaml``."""

    topics: list[TopicInfo] = field(default_factory=list)
    files: list[FileInfo] = field(default_factory=list)
    starting_time: int = 0
    duration: int = 0
    message_count: int = 0
    storage_identifier: str = "mcap"
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict = field(default_factory=dict)
    ros_distro: str = "jazzy"
    version: int = VERSION
    relative_file_paths: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """The ``metadata.yaml`` mapping (always written as version 9)."""
        return {
            ROOT_KEY: {
                "version": VERSION,
                "storage_identifier": self.storage_identifier,
                "duration": {"nanoseconds": int(self.duration)},
                "starting_time": {"nanoseconds_since_epoch": int(self.starting_time)},
                "message_count": int(self.message_count),
                "topics_with_message_count": [
                    {
                        "topic_metadata": {
                            "name": t.name,
                            "type": t.type,
                            "serialization_format": t.serialization_format,
                            "offered_qos_profiles": [
                                normalize_qos(q) for q in t.offered_qos_profiles
                            ],
                            "type_description_hash": t.type_description_hash,
                        },
                        "message_count": int(t.message_count),
                    }
                    for t in self.topics
                ],
                "compression_format": self.compression_format,
                "compression_mode": self.compression_mode,
                "relative_file_paths": [f.path for f in self.files]
                or list(self.relative_file_paths),
                "files": [
                    {
                        "path": f.path,
                        "starting_time": {"nanoseconds_since_epoch": int(f.starting_time)},
                        "duration": {"nanoseconds": int(f.duration)},
                        "message_count": int(f.message_count),
                    }
                    for f in self.files
                ],
                "custom_data": dict(self.custom_data),
                "ros_distro": self.ros_distro,
            }
        }

    def dump(self) -> str:
        """YAML text of :meth:`to_dict`."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def write(self, bag_dir: Path) -> Path:
        """Write ``bag_dir/metadata.yaml`` atomically (temporary file + rename)."""
        path = Path(bag_dir) / METADATA_FILE
        tmp = path.with_suffix(".yaml.tmp")
        tmp.write_text(self.dump())
        tmp.replace(path)
        return path

    @classmethod
    def from_dict(cls, data: Any, source: str = METADATA_FILE) -> BagMetadata:
        """Parse a ``metadata.yaml`` mapping of any rosbag2 version >= 4."""
        try:
            info = data[ROOT_KEY]
            version = int(info["version"])
            topics = []
            for entry in info.get("topics_with_message_count") or []:
                meta = entry["topic_metadata"]
                topics.append(
                    TopicInfo(
                        name=str(meta["name"]),
                        type=str(meta["type"]),
                        serialization_format=str(meta.get("serialization_format", "cdr")),
                        offered_qos_profiles=parse_qos_profiles(meta.get("offered_qos_profiles")),
                        type_description_hash=str(meta.get("type_description_hash") or ""),
                        message_count=int(entry.get("message_count", 0)),
                    )
                )
            files = [
                FileInfo(
                    path=str(f["path"]),
                    starting_time=int(f["starting_time"]["nanoseconds_since_epoch"]),
                    duration=int(f["duration"]["nanoseconds"]),
                    message_count=int(f["message_count"]),
                )
                for f in info.get("files") or []
            ]
            rel = [str(p) for p in info.get("relative_file_paths") or []]
            return cls(
                topics=topics,
                files=files,
                relative_file_paths=rel,
                starting_time=int(info["starting_time"]["nanoseconds_since_epoch"]),
                duration=int(info["duration"]["nanoseconds"]),
                message_count=int(info["message_count"]),
                storage_identifier=str(info.get("storage_identifier", "")),
                compression_format=str(info.get("compression_format") or ""),
                compression_mode=str(info.get("compression_mode") or ""),
                custom_data=dict(info.get("custom_data") or {}),
                ros_distro=str(info.get("ros_distro") or ""),
                version=version,
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise BagError(
                f"{source}: not a rosbag2 metadata file ({type(exc).__name__}: {exc})"
            ) from None

    @classmethod
    def read(cls, bag_dir: Path) -> BagMetadata:
        """Read ``bag_dir/metadata.yaml``.

        Raises:
            BagError: naming the file, if it is absent or malformed.
        """
        path = Path(bag_dir) / METADATA_FILE
        if not path.is_file():
            raise BagError(f"{path}: no such file (not a rosbag2 bag directory)")
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise BagError(f"{path}: unreadable YAML ({type(exc).__name__})") from None
        return cls.from_dict(data, str(path))

    def file_paths(self) -> list[str]:
        """Storage file names in recording order.

        From ``files`` if present, else from ``relative_file_paths``.
        """
        return [f.path for f in self.files] or list(self.relative_file_paths)


def _duration(value: Any) -> dict:
    sec, nsec = int(value["sec"]), int(value["nsec"])
    if (sec, nsec) in _OLD_INFINITE:
        sec, nsec = divmod(INFINITE_NS, 10**9)
    return {"sec": sec, "nsec": nsec}


def normalize_qos(profile: dict) -> dict:
    """One QoS mapping in version-9 form.

    Policy names become lower-case strings, durations ``{sec, nsec}``.
    """
    out: dict = {}
    for key in (
        "history",
        "depth",
        "reliability",
        "durability",
        "deadline",
        "lifespan",
        "liveliness",
        "liveliness_lease_duration",
        "avoid_ros_namespace_conventions",
    ):
        value = profile.get(key)
        if key in _POLICY_NAMES:
            if isinstance(value, int):
                value = _POLICY_NAMES[key].get(value, "unknown")
            out[key] = str(value or "system_default").lower()
        elif key in _DURATIONS:
            out[key] = _duration(value) if value is not None else {"sec": 0, "nsec": 0}
        elif key == "depth":
            out[key] = int(value or 0)
        else:
            out[key] = bool(value)
    return out


def parse_qos_profiles(value: Any) -> list[dict]:
    """``offered_qos_profiles`` as found in a bag -> list of version-9 mappings.

    The value is a list in metadata.yaml of version 9, a YAML string in MCAP channel metadata and
    in older metadata.
    """
    if value is None or value == "":
        return []
    if isinstance(value, str):
        value = yaml.safe_load(value)
        if value is None:
            return []
    if not isinstance(value, list):
        raise ValueError("offered_qos_profiles is not a list")
    return [normalize_qos(p) for p in value]


def dump_qos_profiles(profiles: list[dict]) -> str:
    """``offered_qos_profiles`` as the YAML string of MCAP channel metadata (rosbag2 Jazzy)."""
    if not profiles:
        return ""
    return yaml.safe_dump(
        [normalize_qos(p) for p in profiles], sort_keys=False, default_flow_style=False
    )


def _ns(duration: Any) -> int:
    ns = int(getattr(duration, "nanoseconds", duration))
    return min(ns, INFINITE_NS)


def qos_to_dict(profile: Any) -> dict:
    """An rclpy ``QoSProfile`` (duck-typed) -> version-9 mapping."""
    out = {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "liveliness": profile.liveliness.name.lower(),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }
    for key in _DURATIONS:
        sec, nsec = divmod(_ns(getattr(profile, key)), 10**9)
        out[key] = {"sec": sec, "nsec": nsec}
    return normalize_qos(out)


def qos_from_dict(profile: dict, depth: int | None = None):
    """A version-9 mapping -> rclpy ``QoSProfile`` (imports rclpy).

    ``depth``, if given, overrides the depth.
    """
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    p = normalize_qos(profile)

    def policy(enum, name: str):
        value = enum.__members__.get(name.upper())
        if value is None or value.name in ("UNKNOWN",):
            return enum.SYSTEM_DEFAULT
        return value

    def duration(d: dict) -> Duration:
        ns = d["sec"] * 10**9 + d["nsec"]
        return Duration(nanoseconds=0 if ns >= INFINITE_NS else ns)

    history = policy(HistoryPolicy, p["history"])
    return QoSProfile(
        history=history,
        depth=int(depth if depth is not None else max(p["depth"], 1)),
        reliability=policy(ReliabilityPolicy, p["reliability"]),
        durability=policy(DurabilityPolicy, p["durability"]),
        deadline=duration(p["deadline"]),
        lifespan=duration(p["lifespan"]),
        liveliness=policy(LivelinessPolicy, p["liveliness"]),
        liveliness_lease_duration=duration(p["liveliness_lease_duration"]),
        avoid_ros_namespace_conventions=p["avoid_ros_namespace_conventions"],
    )
