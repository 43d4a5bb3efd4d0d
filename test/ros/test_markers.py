"""The RViz markers: their geometry is the machine's, and their CDR bytes are rclpy's message."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros.markers import MarkerWire, platform_markers

pytestmark = pytest.mark.unit

MODEL = CkcmModel(CkcmParams())


def _poses(n: int = 20) -> np.ndarray:
    rng = np.random.default_rng(3)
    phi = MODEL.home_pose() + rng.uniform(-1, 1, (n, 6)) * np.r_[0.05, 0.05, 0.05, 0.3, 0.2, 0.2]
    return phi[MODEL.check_workspace(phi).ok]


def test_the_links_join_the_joints_at_the_leg_lengths_of_the_pose():
    for phi in _poses():
        m = platform_markers(MODEL, phi, 5, "left/ckcm_base").markers
        assert [k.id for k in m] == [0, 1, 2, 3, 4]
        assert m[4].type == Marker.LINE_LIST and len(m[4].points) == 12
        ends = np.array([[q.x, q.y, q.z] for q in m[4].points]).reshape(6, 2, 3)
        np.testing.assert_allclose(ends[:, 0], MODEL.b, atol=1e-15)  # B_i in the base frame
        lengths = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
        np.testing.assert_allclose(lengths, MODEL.inverse_kinematics(phi), rtol=1e-12)
        payload = np.array([[q.x, q.y, q.z] for q in m[3].points])
        np.testing.assert_array_equal(payload[:6], ends[:, 1])  # the payload hexagon, closed
        np.testing.assert_array_equal(payload[6], payload[0])
        pose = m[1].pose
        np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], phi[:3])
        assert m[1].scale.x == pytest.approx(2 * MODEL.params.r_A)
        assert m[0].scale.x == pytest.approx(2 * MODEL.params.r_B)


def test_the_wire_gives_the_message():
    """Its bytes read back as rclpy's serialization of the same message does, field by field."""
    wire = MarkerWire(MODEL, "left/ckcm_base")
    for k, phi in enumerate(_poses()):
        t = 1_700_000_000_123_456_789 + k
        back = deserialize_message(wire.encode(MODEL, phi, t), MarkerArray)
        typed = platform_markers(MODEL, phi, t, "left/ckcm_base")
        assert back == deserialize_message(serialize_message(typed), MarkerArray)
        assert back.markers[1].pose.position.x == phi[0]
