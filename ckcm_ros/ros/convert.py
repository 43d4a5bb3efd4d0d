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
import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Transform, Twist, Vector3
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ckcm_ros.model import ForceSplit, wire
from ckcm_ros.model.names import ACTUATOR_NAMES, FORCE_TERMS  # re-exported: convert.FORCE_TERMS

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


class MessageRing:
    """The outgoing messages of one hot publisher, reused in turn instead of built every step.

    Building a message builds every default sub-message first, which costs more than filling one. A
    ``*_to_msg(..., out=ring.next())`` call refills a message an earlier call built (its names and
    frames are kept). ``size`` messages are in turn, so a published message stays intact while it
    may still wait in a composed arm's handover queue (:mod:`ckcm_ros.ros.handover`).
    """

    def __init__(self, factory, size: int = 4) -> None:
        self._msgs = [factory() for _ in range(size)]
        self._next = 0

    def next(self):
        """The message to refill now: the one used ``size`` calls ago."""
        msg = self._msgs[self._next]
        self._next = (self._next + 1) % len(self._msgs)
        return msg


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
    values = _pose_values(pose)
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


def pose_stamped_to_msg(stamp_ns: int, frame: str, phi: np.ndarray, out=None):
    """(stamp, frame, phi) -> geometry_msgs/PoseStamped.

    ``out``: refill that message (frame kept).
    """
    if out is None:
        return PoseStamped(
            header=Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame), pose=pose_to_msg(phi)
        )
    set_stamp(out.header.stamp, stamp_ns)
    p, q = out.pose.position, out.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = wire.pose_to_wire(np.asarray(phi, dtype=float)).tolist()
    return out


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
    out=None,
):
    """Pose, Euler rates and accelerations -> trajectory_msgs/MultiDOFJointTrajectory (one point).

    The twist carries the base-frame angular velocity (eq 32) and the acceleration its time
    derivative (eq 35). ``time_from_start`` carries ``input_age_ns``: in teleop the age of the
    master sample the setpoint follows (stamp minus master stamp), so a latency measurement can
    match outputs to inputs; else 0. ``out``: refill that message (an earlier result; frame and
    joint kept).
    """
    w = wire.state_to_wire(phi, phid, phidd).tolist()
    if out is not None:
        set_stamp(out.header.stamp, stamp_ns)
        pt = out.points[0]
        tr, tw, ac = pt.transforms[0], pt.velocities[0], pt.accelerations[0]
        p, q, v, om, a, omd = (
            tr.translation,
            tr.rotation,
            tw.linear,
            tw.angular,
            ac.linear,
            ac.angular,
        )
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
            om.x,
            om.y,
            om.z,
            a.x,
            a.y,
            a.z,
            omd.x,
            omd.y,
            omd.z,
        ) = w
        pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(
            int(input_age_ns), 1_000_000_000
        )
        return out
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
    phi, phid, phidd, status = wire.state_from_wire(values, QUAT_TOLERANCE)
    if status != wire.OK:
        raise _wire_error("setpoint", status, values)
    return stamp_to_ns(msg.header.stamp), phi, phid, phidd


# --------------------------------------------------------------------------------------- actuators
def joint_state_to_msg(
    stamp_ns: int,
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
    names: Sequence[str] = ACTUATOR_NAMES,
    out=None,
):
    """Lengths, rates, forces -> sensor_msgs/JointState.

    ``out``: refill that message (names kept).
    """
    if out is None:
        return JointState(
            header=Header(stamp=ns_to_stamp(stamp_ns)),
            name=list(names),
            position=_doubles(position),
            velocity=_doubles(velocity),
            effort=_doubles(effort),
        )
    set_stamp(out.header.stamp, stamp_ns)
    out.position, out.velocity, out.effort = (
        _doubles(position),
        _doubles(velocity),
        _doubles(effort),
    )
    return out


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
        if not np.isfinite(vals).all():
            raise InputError(f"{f} contains a non-finite value ({vals[~np.isfinite(vals)][0]})")
        out[f] = vals if order is None else vals[order]
    return stamp_to_ns(msg.header.stamp), out


def force_terms_to_msg(split: ForceSplit, out=None):
    """The force split of actuator forces -> std_msgs/Float64MultiArray.

    A `ForceSplit` becomes 4 x 6 row-major (rows FORCE_TERMS); ``out``: refill that message (its
    layout kept).
    """
    rows = np.stack([np.asarray(getattr(split, t), dtype=float) for t in FORCE_TERMS])
    if out is not None:
        out.data = _doubles(rows.ravel())
        return out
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
    reasons = model.workspace_reasons(phi)
    if reasons:
        raise InputError(f"{what} outside the workspace: " + "; ".join(reasons))


def all_finite(*arrays: np.ndarray | None) -> bool:
    """True if every given array is finite (the last guard before publishing)."""
    return all(a is None or bool(np.all(np.isfinite(a))) for a in arrays)


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return np.asarray(a) - 2 * math.pi * np.round(np.asarray(a) / (2 * math.pi))
