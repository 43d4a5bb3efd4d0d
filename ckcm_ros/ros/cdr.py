"""`CdrImage`: the serialized form (CDR) of a message whose structure never changes.

The control path publishes four messages per step and receives as many; rclpy converts each
between its Python object and CDR field by field, which costs more than the control law (profiled
in docs/loop_bench.md). The messages of the control path have a fixed structure: the same frame,
names and sequence lengths every step, only the stamps and the float64 values change. So a node
keeps the CDR bytes of one template message, writes the new numbers into them and publishes the
bytes (``Publisher.publish(bytes)``); a raw subscription reads the numbers out of the received
bytes the same way.

A received message whose structure differs from the template (another frame, names in another
order, a big-endian sender, a damaged message) is not read here: :meth:`CdrImage.decode` returns
None and the caller deserializes it with rclpy and converts it with all its checks
(:mod:`ckcm_ros.ros.convert`).

Layout (OMG CDR, little endian, as rmw_fastrtps writes it): a 4-byte encapsulation header, then
the fields in declaration order, each primitive aligned to its size (at most 8) from the end of
the header; a string is a uint32 length (with the terminating NUL) and its bytes; a sequence a
uint32 count and its elements. So every float64 lies on a multiple of 8 from the end of the
header, and one float64 view of the bytes reaches all of them. Padding bytes carry no value (a
writer leaves them as its buffer held them), so they are not compared.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from rclpy.serialization import serialize_message

#: the encapsulation header of little-endian CDR (XCDR1)
CDR_LE = b"\x00\x01\x00\x00"
_HEADER = len(CDR_LE)
_SIZES = {
    "boolean": 1,
    "octet": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float": 4,
    "int64": 8,
    "uint64": 8,
    "double": 8,
}
#: the message types that are read and written as integer nanoseconds
_TIME_TYPES = ("builtin_interfaces/Time", "builtin_interfaces/Duration")
_STAMP = struct.Struct("<iI")
_NS = 1_000_000_000


class _Layout:
    """Walks a message and records where its stamps and float64 values lie (data offsets)."""

    def __init__(self) -> None:
        self.end = 0  # data offset after the last field walked
        self.stamps: list[int] = []
        self.doubles: list[int] = []
        self.padding: list[tuple[int, int]] = []

    def align(self, size: int) -> None:
        pad = -self.end % min(size, 8)
        if pad:
            self.padding.append((self.end, self.end + pad))
        self.end += pad

    def primitive(self, name: str, count: int = 1) -> None:
        size = _SIZES[name]
        self.align(size)
        if name == "double":
            self.doubles.extend(range(self.end, self.end + 8 * count, 8))
        self.end += size * count

    def string(self, value: str) -> None:
        self.primitive("uint32")
        self.end += len(value.encode()) + 1

    def value(self, type_name: str, value) -> None:
        if type_name.startswith("sequence<"):
            element = type_name[len("sequence<") : -1].split(",")[0].strip()
            self.primitive("uint32")  # the count
            self.elements(element, value)
        elif type_name.endswith("]"):  # a fixed-size array, no count
            self.elements(type_name[: type_name.index("[")], value)
        elif type_name in _TIME_TYPES:
            self.align(4)
            self.stamps.append(self.end)
            self.end += _STAMP.size
        elif type_name.startswith("string"):
            self.string(value)
        elif type_name in _SIZES:
            self.primitive(type_name)
        elif "/" in type_name:
            self.message(value)
        else:
            raise TypeError(f"no CDR layout for field type {type_name!r}")

    def elements(self, element: str, values) -> None:
        if element in _SIZES:
            self.primitive(element, len(values))
        else:
            for v in values:
                self.value(element, v)

    def message(self, msg) -> None:
        for name, type_name in msg.get_fields_and_field_types().items():
            self.value(type_name, getattr(msg, name))


class CdrImage:
    """The CDR bytes of ``template``; its stamps and float64 values are read and written here.

    ``encode(stamps, doubles)`` gives the bytes of the template with those stamps (integer
    nanoseconds, in field order: every ``builtin_interfaces/Time`` and ``Duration``) and float64
    values (in field order, every element of every float64 field and sequence). ``decode(data)``
    gives them back from bytes of the same structure, or None.

    >>> from sensor_msgs.msg import JointState
    >>> image = CdrImage(JointState(name=["a"], position=[0.0], velocity=[0.0], effort=[0.0]))
    >>> image.n_stamps, image.n_doubles
    (1, 3)
    >>> stamps, values = image.decode(image.encode((1_500_000_000,), [1.0, 2.0, 3.0]))
    >>> stamps, values.tolist()
    ([1500000000], [1.0, 2.0, 3.0])
    """

    def __init__(self, template) -> None:
        self.msg_type = type(template)
        self._image = bytearray(serialize_message(template))
        layout = _Layout()
        layout.message(template)
        if self._image[:_HEADER] != CDR_LE or _HEADER + layout.end != len(self._image):
            raise TypeError(
                f"the CDR layout of {self.msg_type.__name__} differs from rclpy's serialization"
            )
        self._stamps = [_HEADER + o for o in layout.stamps]
        self._index = np.array(layout.doubles, dtype=np.intp) // 8
        self._f64 = np.ndarray(
            ((len(self._image) - _HEADER) // 8,), "<f8", buffer=self._image, offset=_HEADER
        )
        self.n_stamps, self.n_doubles = len(self._stamps), len(self._index)
        # padding is whatever the writer's buffer held (rmw does not clear it): zero it here and
        # skip it in comparisons
        padding = [(_HEADER + a, _HEADER + b) for a, b in layout.padding]
        for a, b in padding:
            self._image[a:b] = bytes(b - a)
        # the bytes between the numbers and the padding: equal in every message of this structure
        variable = sorted(
            [(o, o + _STAMP.size) for o in self._stamps]
            + [(_HEADER + o, _HEADER + o + 8) for o in layout.doubles]
            + padding
        )
        self._fixed: list[tuple[int, int, bytes]] = []
        start = 0
        for a, b in variable:
            if a > start:
                self._fixed.append((start, a, bytes(self._image[start:a])))
            start = b
        if start < len(self._image):
            self._fixed.append((start, len(self._image), bytes(self._image[start:])))

    def encode(self, stamps: Sequence[int], doubles) -> bytes:
        """The message with these stamps [ns] and float64 values, as CDR bytes."""
        for offset, ns in zip(self._stamps, stamps, strict=True):
            _STAMP.pack_into(self._image, offset, *divmod(int(ns), _NS))
        self._f64[self._index] = doubles
        return bytes(self._image)

    def decode(self, data: bytes) -> tuple[list[int], np.ndarray] | None:
        """(stamps [ns], float64 values) of ``data``, or None if its structure differs."""
        if len(data) != len(self._image):
            return None
        for a, b, fixed in self._fixed:
            if data[a:b] != fixed:
                return None
        stamps = []
        for offset in self._stamps:
            sec, nsec = _STAMP.unpack_from(data, offset)
            stamps.append(sec * _NS + nsec)
        values = np.frombuffer(data, "<f8", count=len(self._f64), offset=_HEADER)[self._index]
        return stamps, values
