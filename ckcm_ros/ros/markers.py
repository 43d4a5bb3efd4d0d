"""visualization_msgs/MarkerArray of the end-effector: both platforms and the six links.

For RViz and Foxglove. Markers (namespace ``ckcm``, frame = the prefixed ``ckcm_base``): 0 base
platform disc (r_B), 1 payload platform disc (r_A) at the payload pose, 2 base joint hexagon,
3 payload joint hexagon (line strips), 4 the six links B_i -> A_i (line list).
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ckcm_ros.model import CkcmModel
from ckcm_ros.ros.convert import ns_to_stamp, pose_to_msg

_DISC_THICKNESS = 0.01


def _points(xyz: np.ndarray) -> list[Point]:
    return [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in xyz]


def platform_markers(model: CkcmModel, phi: np.ndarray, stamp_ns: int, frame: str) -> MarkerArray:
    """Markers of both platforms and the six links at pose phi."""
    header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame)
    legs = model.legs(phi)
    b = np.asarray(model.b)
    A = np.asarray(legs.Ra) + np.asarray(phi[:3])  # payload joints in {B}
    p = model.params

    def marker(mid: int, mtype: int, color: tuple, **kw) -> Marker:
        return Marker(
            header=header,
            ns="ckcm",
            id=mid,
            type=mtype,
            action=Marker.ADD,
            color=ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3]),
            lifetime=Duration(sec=0, nanosec=0),
            frame_locked=False,
            **kw,
        )

    base_pose = pose_to_msg(np.zeros(6))
    ring = lambda pts: _points(np.vstack([pts, pts[:1]]))  # noqa: E731 - closed strip
    return MarkerArray(
        markers=[
            marker(
                0,
                Marker.CYLINDER,
                (0.5, 0.5, 0.5, 0.6),
                pose=base_pose,
                scale=Vector3(x=2 * p.r_B, y=2 * p.r_B, z=_DISC_THICKNESS),
            ),
            marker(
                1,
                Marker.CYLINDER,
                (0.2, 0.4, 0.8, 0.8),
                pose=pose_to_msg(phi),
                scale=Vector3(x=2 * p.r_A, y=2 * p.r_A, z=_DISC_THICKNESS),
            ),
            marker(
                2,
                Marker.LINE_STRIP,
                (0.3, 0.3, 0.3, 1.0),
                pose=base_pose,
                scale=Vector3(x=0.01),
                points=ring(b),
            ),
            marker(
                3,
                Marker.LINE_STRIP,
                (0.1, 0.2, 0.6, 1.0),
                pose=base_pose,
                scale=Vector3(x=0.01),
                points=ring(A),
            ),
            marker(
                4,
                Marker.LINE_LIST,
                (0.9, 0.5, 0.1, 1.0),
                pose=base_pose,
                scale=Vector3(x=0.02),
                points=_points(np.stack([b, A], axis=1).reshape(-1, 3)),
            ),
        ]
    )
