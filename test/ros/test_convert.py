"""Message <-> numpy conversions.

Validation and physics of the angular-rate conversion (no ROS graph).
"""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, Quaternion
from std_msgs.msg import Header

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.geometry import rotation_zyx
from ckcm_ros.ros import convert as cv

FRAME = "ckcm_base"


def _pose_msg(phi, frame=FRAME):
    return cv.pose_stamped_to_msg(123, frame, np.asarray(phi, dtype=float))


def test_pose_round_trip_and_frame():
    phi = np.array([0.01, -0.02, -0.6, 0.1, -0.05, 0.2])
    t, back = cv.pose_stamped_from_msg(_pose_msg(phi), FRAME)
    assert t == 123 and np.allclose(back, phi, atol=1e-12)
    with pytest.raises(cv.InputError, match="frame_id"):
        cv.pose_stamped_from_msg(_pose_msg(phi, "world"), FRAME)


@pytest.mark.parametrize("field", ["x", "y", "z"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_position_rejected(field, bad):
    msg = _pose_msg([0, 0, -0.6, 0, 0, 0])
    setattr(msg.pose.position, field, bad)
    with pytest.raises(cv.InputError, match="non-finite"):
        cv.pose_stamped_from_msg(msg, FRAME)


def test_quaternion_renormalised_within_tolerance_rejected_outside():
    q = Quaternion(x=0.0, y=0.0, z=math.sin(0.1), w=math.cos(0.1))
    scale = 1.0 + 0.9e-3
    near = Quaternion(x=q.x * scale, y=q.y * scale, z=q.z * scale, w=q.w * scale)
    msg = _pose_msg([0, 0, -0.6, 0, 0, 0])
    msg.pose.orientation = near
    _, phi = cv.pose_stamped_from_msg(msg, FRAME)
    assert np.allclose(phi[3:], [0.2, 0.0, 0.0], atol=1e-12)  # the rotation of q, renormalised
    far = Quaternion(x=q.x * 1.002, y=q.y * 1.002, z=q.z * 1.002, w=q.w * 1.002)
    for bad, why in (
        (far, "unit quaternion"),
        (Quaternion(x=0.0, y=0.0, z=0.0, w=0.0), "unit quaternion"),
        (Quaternion(x=math.nan, y=0.0, z=0.0, w=1.0), "non-finite"),
    ):
        msg.pose.orientation = bad
        with pytest.raises(cv.InputError, match=why):
            cv.pose_stamped_from_msg(msg, FRAME)


def test_path_limits():
    msg = PoseArray(header=Header(frame_id=FRAME))
    with pytest.raises(cv.InputError, match="empty"):
        cv.pose_array_from_msg(msg, FRAME, 10)
    msg.poses = [cv.pose_to_msg(np.array([0, 0, -0.6, 0, 0, 0.0]))] * 11
    with pytest.raises(cv.InputError, match="max_path_length"):
        cv.pose_array_from_msg(msg, FRAME, 10)
    assert cv.pose_array_from_msg(msg, FRAME, 11).shape == (11, 6)


def test_setpoint_angular_velocity_is_the_base_frame_omega():
    """The wire carries omega with skew(omega) = Rdot R^T (REP 103).

    Checked by finite differences.
    """
    rng = np.random.default_rng(1)
    phi = np.array([0.01, 0.02, -0.6, 0.2, -0.1, 0.3])
    phid = rng.normal(size=6) * 0.3
    phidd = rng.normal(size=6)
    msg = cv.setpoint_to_msg(5, FRAME, "ckcm_payload", phi, phid, phidd)
    w = msg.points[0].velocities[0].angular
    h = 1e-6
    Rdot = (rotation_zyx(phi[3:] + h * phid[3:]) - rotation_zyx(phi[3:] - h * phid[3:])) / (2 * h)
    W = Rdot @ rotation_zyx(phi[3:]).T
    assert np.allclose([w.x, w.y, w.z], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)
    t, p2, v2, a2 = cv.setpoint_from_msg(msg, FRAME, "ckcm_payload")
    assert t == 5 and np.allclose(p2, phi) and np.allclose(v2, phid) and np.allclose(a2, phidd)
    with pytest.raises(cv.InputError, match="joint_names"):
        cv.setpoint_from_msg(msg, FRAME, "left/ckcm_payload")


def test_joint_state_names_counts_and_order():
    msg = cv.joint_state_to_msg(7, np.arange(6.0), np.zeros(6), np.ones(6))
    msg.name = list(reversed(msg.name))
    msg.position = list(reversed(msg.position))
    _, d = cv.joint_state_from_msg(msg)
    assert np.allclose(d["position"], np.arange(6.0))  # reordered by name
    five = cv.joint_state_to_msg(
        7, np.zeros(5), np.zeros(5), np.zeros(5), names=cv.ACTUATOR_NAMES[:5]
    )
    with pytest.raises(cv.InputError, match="actuators"):
        cv.joint_state_from_msg(five)
    wrong = cv.joint_state_to_msg(
        7, np.zeros(6), np.zeros(6), np.zeros(6), names=[f"j{i}" for i in range(6)]
    )
    with pytest.raises(cv.InputError):
        cv.joint_state_from_msg(wrong)
    short = cv.joint_state_to_msg(7, np.zeros(6), np.zeros(6), np.zeros(6))
    short.effort = [0.0] * 4
    with pytest.raises(cv.InputError, match="effort"):
        cv.joint_state_from_msg(short)
    nan = cv.joint_state_to_msg(7, np.zeros(6), np.zeros(6), np.zeros(6))
    nan.velocity[3] = math.nan
    with pytest.raises(cv.InputError, match="non-finite"):
        cv.joint_state_from_msg(nan)


def test_force_terms_layout_round_trip():
    model = CkcmModel()
    split = model.actuator_forces(model.home_pose(), np.zeros(6), np.ones(6))
    msg = cv.force_terms_to_msg(split)
    assert [(d.label, d.size) for d in msg.layout.dim] == [("term", 4), ("actuator", 6)]
    back = cv.force_terms_from_msg(msg)
    assert np.allclose(back["total"], back["inertial"] + back["velocity"] + back["gravity"])
    assert np.allclose(back["gravity"], split.gravity)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_all_finite_finds_one_bad_value_anywhere(bad):
    arrays = [np.zeros(6), np.ones(3), np.full((2, 3), 2.0), np.float64(4.0)]
    assert cv.all_finite(*arrays) and cv.all_finite(None, *arrays, None)
    for k, a in enumerate(arrays):
        for i in range(np.size(a)):
            spoiled = [np.array(x, dtype=float, copy=True) for x in arrays]
            spoiled[k].reshape(-1)[i] = bad
            assert not cv.all_finite(*spoiled), (k, i)
    assert cv.all_finite() and cv.all_finite(None)
