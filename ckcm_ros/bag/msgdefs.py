"""Message definitions for the MCAP ROS 2 profile: ``ros2msg`` schema text, type hash, class.

The full ``ros2msg`` schema text, the type hash and the Python class of a message type. The
``ros2msg`` schema encoding (rosbag2 ``docs/message_definition_encoding.md``) is the top-level
``.msg`` text followed by every dependency, each preceded by a line of 80 ``=`` and a line
``MSG: <pkg>/<Type>``. Dependencies are visited depth first, in sorted order, each once, which is
the order rosbag2 produces, so a schema written here is byte-identical to what ``ros2 bag record``
stores.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import re
import sys
from pathlib import Path

DELIMITER = "=" * 80
PRIMITIVES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)
_TYPE_RE = re.compile(r"^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$")


class UnknownMessageTypeError(LookupError):
    """A message type whose definition or Python class is not installed here."""


def split_type(msgtype: str) -> tuple[str, str]:
    """Split a type name into package and type.

    ``'geometry_msgs/msg/Pose'`` or ``'geometry_msgs/Pose'`` -> ``('geometry_msgs', 'Pose')``.
    """
    match = _TYPE_RE.match(msgtype)
    if not match:
        raise UnknownMessageTypeError(f"message type name not understood: {msgtype!r}")
    return match.group(1), match.group(2)


def _share_roots() -> list[Path]:
    """Install prefixes' ``share`` folders.

    From AMENT_PREFIX_PATH, this interpreter's prefix, and the prefix of any site-packages on
    sys.path (wheels install ``share/`` beside ``lib/``).
    """
    roots: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            roots.append(Path(prefix) / "share")
    roots.append(Path(sys.prefix) / "share")
    for entry in sys.path:
        parts = Path(entry).parts
        if "lib" in parts:
            roots.append(Path(*parts[: parts.index("lib")]) / "share")
    seen: list[Path] = []
    for root in roots:
        if root not in seen and root.is_dir():
            seen.append(root)
    return seen


@functools.cache
def share_directory(package: str) -> Path:
    """The ``share/<package>`` folder holding ``msg/*.msg``.

    Looked up in the ament index first, then in the install prefixes.
    """
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory(package))
        if path.is_dir():
            return path
    except Exception:  # ament index unset (plain venv) or package not indexed: search prefixes
        pass
    for root in _share_roots():
        if (root / package / "msg").is_dir():
            return root / package
    raise UnknownMessageTypeError(f"no installed share directory for package {package!r}")


def _msg_file(package: str, name: str, ext: str) -> Path:
    path = share_directory(package) / "msg" / f"{name}{ext}"
    if not path.is_file():
        raise UnknownMessageTypeError(f"no definition {path}")
    return path


def dependencies(text: str, package: str) -> list[str]:
    """Sorted non-primitive field types used in a .msg text, as ``pkg/Type``.

    Relative type names are resolved against ``package``.
    """
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]
        ftype = re.sub(r"\[.*\]$", "", ftype)  # arrays: Type[], Type[3], Type[<=3]
        ftype = re.sub(r"<=\d+$", "", ftype)  # bounded strings: string<=10
        if ftype in PRIMITIVES:
            continue
        if "/" not in ftype:
            ftype = f"{package}/{ftype}"
        deps.add(ftype)
    return sorted(deps)


@functools.cache
def full_definition(msgtype: str) -> str:
    """The complete ``ros2msg`` text of ``msgtype`` (``pkg/msg/Type``) with all dependencies."""
    seen: set[str] = set()

    def expand(package: str, name: str) -> str:
        text = _msg_file(package, name, ".msg").read_text()
        out = text
        for dep in dependencies(text, package):
            dpkg, dname = split_type(dep)
            key = f"{dpkg}/{dname}"
            if key in seen:
                continue
            seen.add(key)
            out += f"\n{DELIMITER}\nMSG: {dep}\n" + expand(dpkg, dname)
        return out

    package, name = split_type(msgtype)
    return expand(package, name)


@functools.cache
def type_hash(msgtype: str) -> str:
    """The RIHS01 type description hash of ``msgtype``.

    Read from the installed ``<Type>.json``; ``''`` if absent.
    """
    package, name = split_type(msgtype)
    try:
        data = json.loads(_msg_file(package, name, ".json").read_text())
    except (UnknownMessageTypeError, OSError, ValueError):
        return ""
    full = f"{package}/msg/{name}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


@functools.cache
def message_class(msgtype: str) -> type:
    """The generated Python class of ``msgtype`` (e.g. ``geometry_msgs.msg.PoseStamped``)."""
    package, name = split_type(msgtype)
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)
    except (ImportError, AttributeError):
        raise UnknownMessageTypeError(f"message type {msgtype} is not installed") from None


def normalize_type(msgtype: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    package, name = split_type(msgtype)
    return f"{package}/msg/{name}"
