"""Message <-> numpy conversions with validation: the only place that knows message layouts.

Every ``*_from_msg`` function either returns finite float64 arrays or raises :class:`InputError`
with a reason a user can act on (which field, which value). Nothing here touches node state, so a
rejected message changes nothing.

Conventions (see docs/nodes.md): pose phi = (x, y, z, alpha, beta, gamma) with
R = Rz(alpha) Ry(beta) Rx(gamma) (paper eq 19); quaternions (x, y, z, w) on the wire; angular
velocity and acceleration on the wire are base-frame vectors (REP 103), converted to and from
Euler-angle rates with the model's geometry helpers (eq 32).
"""

from __future__ import annotations

import array
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Transform, Twist, Vector3
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ckcm_ros.model import ForceSplit, wire
from ckcm_ros.model.names import ACTUATOR_NAMES, FORCE_TERMS  # re-exported: convert.FORCE_TERMS

from .cdr import CdrImage

#: Tolerance on |q| - 1 within which a quaternion is silently renormalised.
QUAT_TOLERANCE = 1e-3


#: Longest text of an input that a rejection quotes (``~/status``, the log): an input's strings are
#: unbounded, a status event is not.
QUOTE_LIMIT = 200


class InputError(ValueError):
    """An input message was rejected; ``str(err)`` is the reason."""


class ImplausibleInputError(InputError):
    """An input no actuator or clock can produce (a length jump, an absurd force, a far stamp)."""


def bounded(text: str, limit: int = QUOTE_LIMIT) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def quote(value, limit: int = 60) -> str:
    """Repr of an input value, bounded (a 10 MB frame_id is quoted by its first characters)."""
    if isinstance(value, str) and len(value) > limit:
        return f"{value[:limit]!r}... ({len(value)} characters)"
    return bounded(repr(value), limit)


# --------------------------------------------------------------------------------------- time
def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int):
    """Integer nanoseconds -> builtin_interfaces/Time."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into an existing builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def _doubles(values) -> array.array:
    """A float64 sequence as the array.array a message field holds (no per-element conversion)."""
    return array.array("d", np.asarray(values, dtype=float).tobytes())


# --------------------------------------------------------------------------------------- checks
def _wire_error(name: str, status: int, values: np.ndarray) -> InputError:
    """The InputError for a failed `ckcm_ros.model.wire` conversion of ``values``."""
    if status == wire.NOT_FINITE:
        return InputError(
            f"{name} contains a non-finite value ({values[~np.isfinite(values)][0]})"
        )
    if status == wire.NOT_UNIT:
        n = float(np.linalg.norm(values[3:7]))
        return InputError(
            f"{name} orientation is not a unit quaternion (|q| = {n:.6g}, allowed 1 +- "
            f"{QUAT_TOLERANCE:g})"
        )
    return InputError(f"{name} not representable (orientation too close to beta = +-90 deg)")


def check_frame(header, expected: str, what: str = "header.frame_id") -> None:
    """Reject a message whose frame_id is not ``expected`` (an empty frame_id is rejected too)."""
    if header.frame_id != expected:
        raise InputError(f"unknown {what} {quote(header.frame_id)} (expected {expected!r})")


# --------------------------------------------------------------------------------------- poses
def _pose_values(pose) -> np.ndarray:
    p, q = pose.position, pose.orientation
    return np.array((p.x, p.y, p.z, q.x, q.y, q.z, q.w))


def pose_from_msg(pose, name: str = "pose") -> np.ndarray:
    """geometry_msgs/Pose -> phi (6,) = (x, y, z, alpha, beta, gamma).

    A quaternion within QUAT_TOLERANCE of unit length is renormalised, else rejected.
    """
    return _pose_from_values(_pose_values(pose), name)


def _pose_from_values(values: np.ndarray, name: str) -> np.ndarray:
    """Position and quaternion (7,) -> phi (6,), checked as `pose_from_msg` says."""
    phi, status = wire.pose_from_wire(values, QUAT_TOLERANCE)
    if status != wire.OK:
        raise _wire_error(name, status, values)
    return phi


def pose_to_msg(phi: np.ndarray):
    """Phi (6,) -> geometry_msgs/Pose."""
    x, y, z, qx, qy, qz, qw = wire.pose_to_wire(np.asarray(phi, dtype=float)).tolist()
    return Pose(position=Point(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def pose_stamped_from_msg(msg, frame: str) -> tuple[int, np.ndarray]:
    """geometry_msgs/PoseStamped in ``frame`` -> (stamp_ns, phi)."""
    check_frame(msg.header, frame)
    return stamp_to_ns(msg.header.stamp), pose_from_msg(msg.pose)


def pose_stamped_to_msg(stamp_ns: int, frame: str, phi: np.ndarray):
    """(stamp, frame, phi) -> geometry_msgs/PoseStamped."""
    return PoseStamped(
        header=Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame), pose=pose_to_msg(phi)
    )


def cdr_pose_array_length(raw: bytes) -> int:
    """The number of poses of a serialized geometry_msgs/PoseArray (CDR), read from its header.

    It is read without deserializing the message: a 100,000-pose path takes seconds to become
    Python objects.
    """
    order = "little" if raw[1:2] == b"\x01" else "big"
    o = 12  # encapsulation (4) + stamp (8)
    if len(raw) < o + 4:
        raise InputError(f"goal_path: a message of {len(raw)} bytes is too short for a PoseArray")
    o += 4 + int.from_bytes(raw[o : o + 4], order)  # frame_id: length, characters
    o = 4 + (o - 4 + 3) // 4 * 4  # the sequence length is 4-byte aligned
    if len(raw) < o + 4:
        raise InputError(f"goal_path: a message of {len(raw)} bytes ends inside its header")
    return int.from_bytes(raw[o : o + 4], order)


def pose_array_from_msg(msg, frame: str, max_len: int) -> np.ndarray:
    """geometry_msgs/PoseArray -> (N, 6); rejects a wrong frame, an empty or an oversized path."""
    check_frame(msg.header, frame)
    n = len(msg.poses)
    if n == 0:
        raise InputError("goal_path is empty")
    if n > max_len:
        raise InputError(f"goal_path has {n} poses, more than max_path_length = {max_len}")
    return np.stack([pose_from_msg(p, f"poses[{i}]") for i, p in enumerate(msg.poses)])


# --------------------------------------------------------------------------------------- setpoint
def setpoint_to_msg(
    stamp_ns: int,
    frame: str,
    joint: str,
    phi: np.ndarray,
    phid: np.ndarray,
    phidd: np.ndarray,
    input_age_ns: int = 0,
):
    """Pose, Euler rates and accelerations -> trajectory_msgs/MultiDOFJointTrajectory (one point).

    The twist carries the base-frame angular velocity (eq 32) and the acceleration its time
    derivative (eq 35). ``time_from_start`` carries ``input_age_ns``: in teleop the age of the
    master sample the setpoint follows (stamp minus master stamp), so a latency measurement can
    match outputs to inputs; else 0.
    """
    w = wire.state_to_wire(phi, phid, phidd).tolist()
    point = MultiDOFJointTrajectoryPoint(
        transforms=[
            Transform(
                translation=Vector3(x=w[0], y=w[1], z=w[2]),
                rotation=Quaternion(x=w[3], y=w[4], z=w[5], w=w[6]),
            )
        ],
        velocities=[
            Twist(
                linear=Vector3(x=w[7], y=w[8], z=w[9]), angular=Vector3(x=w[10], y=w[11], z=w[12])
            )
        ],
        accelerations=[
            Twist(
                linear=Vector3(x=w[13], y=w[14], z=w[15]),
                angular=Vector3(x=w[16], y=w[17], z=w[18]),
            )
        ],
        time_from_start=Duration(
            sec=int(input_age_ns) // 1_000_000_000, nanosec=int(input_age_ns) % 1_000_000_000
        ),
    )
    return MultiDOFJointTrajectory(
        header=Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame),
        joint_names=[joint],
        points=[point],
    )


def setpoint_from_msg(
    msg, frame: str, joint: str
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """A setpoint message -> (stamp_ns, phi, phid, phidd) with Euler rates/accelerations.

    The message is a trajectory_msgs/MultiDOFJointTrajectory of one point.
    """
    check_frame(msg.header, frame)
    if list(msg.joint_names) != [joint]:
        raise InputError(
            f"setpoint joint_names {quote(list(msg.joint_names))} (expected [{joint!r}])"
        )
    if len(msg.points) != 1:
        raise InputError(f"setpoint has {len(msg.points)} points (expected 1)")
    pt = msg.points[0]
    if len(pt.transforms) != 1 or len(pt.velocities) != 1 or len(pt.accelerations) != 1:
        raise InputError("setpoint point needs exactly one transform, velocity and acceleration")
    tr, tw, ac = pt.transforms[0], pt.velocities[0], pt.accelerations[0]
    p, q, v, w, a, wd = tr.translation, tr.rotation, tw.linear, tw.angular, ac.linear, ac.angular
    values = np.array(
        (
            p.x,
            p.y,
            p.z,
            q.x,
            q.y,
            q.z,
            q.w,
            v.x,
            v.y,
            v.z,
            w.x,
            w.y,
            w.z,
            a.x,
            a.y,
            a.z,
            wd.x,
            wd.y,
            wd.z,
        )
    )
    return _setpoint_from_values(stamp_to_ns(msg.header.stamp), values)


def _setpoint_from_values(
    stamp_ns: int, values: np.ndarray
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Stamp and the 19 numbers of a setpoint's point -> (stamp_ns, phi, phid, phidd), checked."""
    phi, phid, phidd, status = wire.state_from_wire(values, QUAT_TOLERANCE)
    if status != wire.OK:
        raise _wire_error("setpoint", status, values)
    return stamp_ns, phi, phid, phidd


# --------------------------------------------------------------------------------------- actuators
def joint_state_to_msg(
    stamp_ns: int,
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
    names: Sequence[str] = ACTUATOR_NAMES,
):
    """Lengths, rates, forces -> sensor_msgs/JointState."""
    return JointState(
        header=Header(stamp=ns_to_stamp(stamp_ns)),
        name=list(names),
        position=_doubles(position),
        velocity=_doubles(velocity),
        effort=_doubles(effort),
    )


def joint_state_from_msg(
    msg,
    fields: Sequence[str] = ("position", "velocity", "effort"),
    names: Sequence[str] = ACTUATOR_NAMES,
) -> tuple[int, dict[str, np.ndarray]]:
    """sensor_msgs/JointState -> (stamp_ns, {field: (6,) array in act1..act6 order}).

    The names must be exactly the six actuators (any order); each requested field must have one
    finite value per name.
    """
    got = list(msg.name)
    if got == list(names):
        order = None  # the usual case: already in act1..act6 order
    elif len(got) != len(names) or sorted(got) != sorted(names):
        raise InputError(
            f"expected the {len(names)} actuators {', '.join(names)}, got "
            f"{len(got)} names {quote(got)}"
        )
    else:
        order = [got.index(n) for n in names]
    out = {}
    for f in fields:
        vals = np.array(getattr(msg, f), dtype=float)
        if vals.shape != (len(names),):
            raise InputError(f"{f} has {len(vals)} values for {len(names)} actuators")
        out[f] = _finite(f, vals if order is None else vals[order])
    return stamp_to_ns(msg.header.stamp), out


def _finite(name: str, values: np.ndarray) -> np.ndarray:
    """``values``, or `InputError` naming the field and its first non-finite value."""
    if not np.isfinite(values).all():
        raise InputError(f"{name} contains a non-finite value ({values[~np.isfinite(values)][0]})")
    return values


def force_terms_to_msg(split: ForceSplit):
    """The force split of actuator forces -> std_msgs/Float64MultiArray.

    A `ForceSplit` becomes 4 x 6 row-major (rows FORCE_TERMS).
    """
    rows = np.stack([np.asarray(getattr(split, t), dtype=float) for t in FORCE_TERMS])
    n = rows.shape[1]
    layout = MultiArrayLayout(
        dim=[
            MultiArrayDimension(label="term", size=len(FORCE_TERMS), stride=rows.size),
            MultiArrayDimension(label="actuator", size=n, stride=n),
        ],
        data_offset=0,
    )
    return Float64MultiArray(layout=layout, data=rows.ravel().tolist())


def force_terms_from_msg(msg) -> dict[str, np.ndarray]:
    """Inverse of :func:`force_terms_to_msg` (used by tools and tests)."""
    dims = [(d.label, d.size) for d in msg.layout.dim]
    if dims != [("term", len(FORCE_TERMS)), ("actuator", len(ACTUATOR_NAMES))]:
        raise InputError(f"unexpected force_terms layout {dims}")
    a = np.asarray(msg.data, dtype=float).reshape(len(FORCE_TERMS), len(ACTUATOR_NAMES))
    return dict(zip(FORCE_TERMS, a, strict=True))


def require_in_workspace(model, phi: np.ndarray, what: str) -> None:
    """Raise `InputError` naming every limit a pose (6,) violates.

    The limits are stroke, joint angle and near-singularity.
    """
    if bool(model.in_workspace(phi)):
        return
    reasons = model.workspace_reasons(phi)
    raise InputError(f"{what} outside the workspace: " + "; ".join(reasons))


def all_finite(*arrays: np.ndarray | None) -> bool:
    """True if every given array (None: skipped) is finite (the last guard before publishing).

    One check over all of them, flattened by the concatenation itself: the control step calls it
    with nine small vectors, and a numpy reduction per vector cost about 5 us each (a ``ravel``
    per vector another 0.5 us: 9.0 -> 4.5 us for nine, ``timeit``).
    """
    given = [a for a in arrays if a is not None]
    return not given or bool(np.isfinite(np.concatenate(given, axis=None)).all())


# ------------------------------------------------------------------- the control path as CDR bytes
class _Wire:
    """The messages of one control-path topic as CDR bytes (`ckcm_ros.ros.cdr.CdrImage`).

    ``decode`` takes the bytes of a raw subscription (or a message object): bytes of the template's
    structure are read directly, anything else is deserialized and converted with every check of
    the ``*_from_msg`` functions.
    """

    def __init__(self, template) -> None:
        self.image = CdrImage(template)

    def _parse(self, data) -> tuple[list[int], np.ndarray] | None:
        """The stamps and values of ``data`` if it has the template's structure, else None."""
        return self.image.decode(data) if isinstance(data, bytes) else None

    def _message(self, data):
        """``data`` as a message object (deserialized if it is bytes)."""
        if not isinstance(data, bytes):
            return data
        try:
            return deserialize_message(data, self.image.msg_type)
        except Exception as err:  # rclpy raises several types for malformed bytes
            raise InputError(
                f"malformed {self.image.msg_type.__name__} ({len(data)} bytes): {err}"
            ) from None


class JointStateWire(_Wire):
    """actuator/state and actuator/command: sensor_msgs/JointState of the six actuators."""

    FIELDS = ("position", "velocity", "effort")

    def __init__(self, names: Sequence[str] = ACTUATOR_NAMES) -> None:
        zero = np.zeros(len(names))
        super().__init__(joint_state_to_msg(0, zero, zero, zero, names))
        self.names = tuple(names)

    def encode(self, stamp_ns: int, position, velocity, effort) -> bytes:
        """The bytes of `joint_state_to_msg` (stamp_ns, position, velocity, effort)."""
        return self.image.encode((stamp_ns,), np.concatenate((position, velocity, effort)))

    def decode(self, data, fields: Sequence[str] = FIELDS) -> tuple[int, dict[str, np.ndarray]]:
        """As `joint_state_from_msg`."""
        parsed = self._parse(data)
        if parsed is None:
            return joint_state_from_msg(self._message(data), fields, self.names)
        (stamp,), values = parsed
        n = len(self.names)
        rows = {f: values[k * n : (k + 1) * n] for k, f in enumerate(self.FIELDS)}
        if np.isfinite(values).all():  # one check for all three fields: the control step's case
            return stamp, {f: rows[f] for f in fields}
        return stamp, {f: _finite(f, rows[f]) for f in fields}


class PoseStampedWire(_Wire):
    """platform/pose: geometry_msgs/PoseStamped in ``frame``."""

    def __init__(self, frame: str) -> None:
        super().__init__(pose_stamped_to_msg(0, frame, np.zeros(6)))
        self.frame = frame

    def encode(self, stamp_ns: int, phi: np.ndarray) -> bytes:
        """The bytes of `pose_stamped_to_msg` (stamp_ns, frame, phi)."""
        return self.image.encode((stamp_ns,), wire.pose_to_wire(np.asarray(phi, dtype=float)))

    def decode(self, data) -> tuple[int, np.ndarray]:
        """As `pose_stamped_from_msg`."""
        parsed = self._parse(data)
        if parsed is None:
            return pose_stamped_from_msg(self._message(data), self.frame)
        (stamp,), values = parsed
        return stamp, _pose_from_values(values, "pose")


class SetpointWire(_Wire):
    """setpoint: trajectory_msgs/MultiDOFJointTrajectory, one point, ``frame`` and ``joint``."""

    def __init__(self, frame: str, joint: str) -> None:
        zero = np.zeros(6)
        super().__init__(setpoint_to_msg(0, frame, joint, zero, zero, zero))
        self.frame, self.joint = frame, joint

    def encode(self, stamp_ns: int, phi, phid, phidd, input_age_ns: int = 0) -> bytes:
        """The bytes of `setpoint_to_msg` (stamp_ns, frame, joint, phi, phid, phidd, age)."""
        return self.image.encode((stamp_ns, input_age_ns), wire.state_to_wire(phi, phid, phidd))

    def decode(self, data) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """As `setpoint_from_msg`."""
        parsed = self._parse(data)
        if parsed is None:
            return setpoint_from_msg(self._message(data), self.frame, self.joint)
        (stamp, _), values = parsed
        return _setpoint_from_values(stamp, values)


class ForceTermsWire(_Wire):
    """actuator/force_terms: std_msgs/Float64MultiArray, 4 x 6 (see `force_terms_to_msg`)."""

    def __init__(self) -> None:
        zero = np.zeros(len(ACTUATOR_NAMES))
        super().__init__(force_terms_to_msg(ForceSplit(zero, zero, zero, zero)))

    def encode(self, split: ForceSplit) -> bytes:
        """The bytes of `force_terms_to_msg` (split)."""
        return self.image.encode((), np.concatenate(split))

    def decode(self, data) -> np.ndarray:
        """As `force_terms_from_msg`, the terms as rows of one (4, 6) array; all finite."""
        parsed = self._parse(data)
        if parsed is None:
            terms = force_terms_from_msg(self._message(data))
            values = np.concatenate([terms[k] for k in FORCE_TERMS])
        else:
            values = parsed[1]
        return _finite("force_terms", values).reshape(len(FORCE_TERMS), len(ACTUATOR_NAMES))


class ClockWire(_Wire):
    """/clock: rosgraph_msgs/Clock."""

    def __init__(self) -> None:
        super().__init__(Clock())

    def encode(self, stamp_ns: int) -> bytes:
        """The bytes of a Clock message at ``stamp_ns``."""
        return self.image.encode((stamp_ns,), ())
