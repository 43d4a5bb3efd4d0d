"""The grasped payload at the ROS edge: its parameters and geometry_msgs/InertiaStamped.

The parameters are `payload.*`. Both the simulation (the part it carries) and the inverse dynamics
(the part it assumes, and the one it estimates) describe a payload the same way: ``payload.mass``
[kg], ``payload.com`` (x, y, z) [m] and ``payload.inertia`` (ixx, ixy, ixz, iyy, iyz, izz)
[kg m^2] about the centre of mass, all in the payload frame {A} (`ckcm_ros.model.payload`,
docs/payload.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from geometry_msgs.msg import InertiaStamped

from ckcm_ros.model.payload import RigidPayload
from ckcm_ros.ros.convert import set_stamp
from ckcm_ros.ros.parameters import Param

PARAMS = (
    Param(
        "payload.mass",
        float,
        0.0,
        "mass of the grasped payload (0: nothing grasped)",
        "kg",
        0.0,
        1e4,
    ),
    Param(
        "payload.com",
        list,
        [0.0, 0.0, 0.0],
        "centre of mass of the grasped payload in the payload frame",
        "m",
        -10.0,
        10.0,
        length=3,
    ),
    Param(
        "payload.inertia",
        list,
        [0.0] * 6,
        "inertia of the grasped payload about its centre of "
        "mass in the payload frame: ixx, ixy, ixz, iyy, iyz, izz",
        "kg m^2",
        -1e4,
        1e4,
        length=6,
    ),
)
NAMES = tuple(p.name for p in PARAMS)


def from_config(cfg: Mapping[str, Any]) -> RigidPayload:
    """The payload of a node's parameters (raises ValueError for one that is not finite)."""
    return RigidPayload(
        cfg["payload.mass"], tuple(cfg["payload.com"]), tuple(cfg["payload.inertia"])
    )


def check(cfg: Mapping[str, Any]) -> str | None:
    """Why the payload parameters describe no rigid body (None if they do)."""
    try:
        body = from_config(cfg)
    except ValueError as err:
        return str(err)
    if not body.is_physical(tol=1e-12 * (1.0 + body.mass)):
        return (
            "payload: not a rigid body (its inertia about the centre of mass must be positive "
            "semi-definite and satisfy the triangle inequalities)"
        )
    return None


def to_msg(t_ns: int, frame_id: str, body: RigidPayload, out: InertiaStamped) -> InertiaStamped:
    """Fill ``out`` with the payload at time t_ns, in ``frame_id`` (the payload frame)."""
    set_stamp(out.header.stamp, t_ns)
    out.header.frame_id = frame_id
    m = out.inertia
    m.m = float(body.mass)
    m.com.x, m.com.y, m.com.z = (float(v) for v in body.com)
    m.ixx, m.ixy, m.ixz, m.iyy, m.iyz, m.izz = (float(v) for v in body.inertia)
    return out
