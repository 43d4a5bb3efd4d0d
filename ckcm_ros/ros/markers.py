"""visualization_msgs/MarkerArray of the end-effector: both platforms and the six links.

For RViz and Foxglove. Markers (namespace ``ckcm``, frame = the prefixed ``ckcm_base``): 0 base
platform disc (r_B), 1 payload platform disc (r_A) at the payload pose, 2 base joint hexagon,
3 payload joint hexagon (line strips), 4 the six links B_i -> A_i (line list).

`platform_markers` builds the message object. The simulation publishes the same message as CDR
bytes (`MarkerWire`): rclpy took about 0.3 ms to build the object and 0.13 ms to convert it, in the
step that published it (every 33rd at 30 Hz); the bytes take a few tens of microseconds. Both come
from `_geometry`, the markers' poses, scales and points.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, Pose, Quaternion, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ckcm_ros.model import CkcmModel, wire
from ckcm_ros.model.geometry import rotation_zyx
from ckcm_ros.ros.cdr import CdrImage
from ckcm_ros.ros.convert import ns_to_stamp

_DISC_THICKNESS = 0.01
#: id, type and colour (RGBA) of each marker
_STYLES = (
    (0, Marker.CYLINDER, (0.5, 0.5, 0.5, 0.6)),
    (1, Marker.CYLINDER, (0.2, 0.4, 0.8, 0.8)),
    (2, Marker.LINE_STRIP, (0.3, 0.3, 0.3, 1.0)),
    (3, Marker.LINE_STRIP, (0.1, 0.2, 0.6, 1.0)),
    (4, Marker.LINE_LIST, (0.9, 0.5, 0.1, 1.0)),
)
#: the pose of the markers drawn in the base frame: position, quaternion (x, y, z, w)
_BASE_POSE = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
_NO_POINTS = np.empty((0, 3))


def _geometry(
    model: CkcmModel, phi: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(pose (7,): position and quaternion, scale (3,), points (n, 3)) of each marker at phi."""
    phi = np.asarray(phi, dtype=float)
    b = np.asarray(model.b)
    A = phi[:3] + np.asarray(model.a) @ rotation_zyx(phi[3:]).T  # payload joints in {B}
    p = model.params

    def disc(r: float) -> np.ndarray:
        return np.array([2.0 * r, 2.0 * r, _DISC_THICKNESS])

    def line(width: float) -> np.ndarray:
        return np.array([width, 0.0, 0.0])

    return [
        (_BASE_POSE, disc(p.r_B), _NO_POINTS),
        (wire.pose_to_wire(phi), disc(p.r_A), _NO_POINTS),
        (_BASE_POSE, line(0.01), np.vstack([b, b[:1]])),  # closed strips
        (_BASE_POSE, line(0.01), np.vstack([A, A[:1]])),
        (_BASE_POSE, line(0.02), np.stack([b, A], axis=1).reshape(-1, 3)),
    ]


def platform_markers(model: CkcmModel, phi: np.ndarray, stamp_ns: int, frame: str) -> MarkerArray:
    """Markers of both platforms and the six links at pose phi."""
    header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=frame)
    markers = []
    for (mid, mtype, color), (pose, scale, points) in zip(
        _STYLES, _geometry(model, phi), strict=True
    ):
        x, y, z, qx, qy, qz, qw = pose.tolist()
        markers.append(
            Marker(
                header=header,
                ns="ckcm",
                id=mid,
                type=mtype,
                action=Marker.ADD,
                pose=Pose(
                    position=Point(x=x, y=y, z=z),
                    orientation=Quaternion(x=qx, y=qy, z=qz, w=qw),
                ),
                scale=Vector3(x=scale[0], y=scale[1], z=scale[2]),
                color=ColorRGBA(r=color[0], g=color[1], b=color[2], a=color[3]),
                lifetime=Duration(sec=0, nanosec=0),
                frame_locked=False,
                points=[Point(x=px, y=py, z=pz) for px, py, pz in points.tolist()],
            )
        )
    return MarkerArray(markers=markers)


class MarkerWire:
    """`platform_markers` as CDR bytes (`ckcm_ros.ros.cdr.CdrImage`) for one frame.

    The template is the message of the home pose; each message writes the stamp and the float64
    values of its pose into it. Each marker's stamps are its header's, its lifetime (0) and its
    texture's (0); its float64 values are its pose, scale and points, in that order.
    """

    def __init__(self, model: CkcmModel, frame: str) -> None:
        self.image = CdrImage(platform_markers(model, model.home_pose(), 0, frame))

    def encode(self, model: CkcmModel, phi: np.ndarray, stamp_ns: int) -> bytes:
        """The bytes of `platform_markers` (model, phi, stamp_ns, frame)."""
        values = np.concatenate([v for marker in _geometry(model, phi) for v in marker], axis=None)
        return self.image.encode((stamp_ns, 0, 0) * len(_STYLES), values)
