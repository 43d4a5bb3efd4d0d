"""The control path's CDR bytes (`ckcm_ros.ros.cdr`, the ``*Wire`` classes of `convert`).

The judge is rclpy's own serialization: what a node publishes must deserialize to the message the
typed converters build, and what rclpy serializes (padding and all) must read back as the typed
converters read it. Anything of another structure takes the typed path, with its checks.
"""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ckcm_ros.model import CkcmModel, ForceSplit
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros.cdr import CdrImage

pytestmark = pytest.mark.unit

FRAME, JOINT = "left/ckcm_base", "left/ckcm_payload"
RNG = np.random.default_rng(11)
HOME = CkcmModel().home_pose()


def _state():
    return HOME + RNG.uniform(-0.02, 0.02, 6), RNG.uniform(-0.1, 0.1, 6), RNG.uniform(-1, 1, 6)


def _wires():
    """The wires of actuator/state, platform/pose and setpoint in FRAME (for JOINT)."""
    return cv.JointStateWire(), cv.PoseStampedWire(FRAME), cv.SetpointWire(FRAME, JOINT)


def _stamp():
    return int(RNG.integers(0, 2**31 - 1)) * 1_000_000_000 + int(RNG.integers(0, 10**9))


def test_encoded_bytes_are_the_typed_messages():
    joints, pose, setpoint = _wires()
    for _ in range(50):
        t, age = _stamp(), int(RNG.integers(0, 10**10))
        a = RNG.uniform(-1e3, 1e3, (4, 6))
        got = deserialize_message(joints.encode(t, *a[:3]), JointState)
        assert got == cv.joint_state_to_msg(t, *a[:3])
        phi, phid, phidd = _state()
        got = deserialize_message(pose.encode(t, phi), pose.image.msg_type)
        assert got == cv.pose_stamped_to_msg(t, FRAME, phi)
        got = deserialize_message(
            setpoint.encode(t, phi, phid, phidd, age), setpoint.image.msg_type
        )
        assert got == cv.setpoint_to_msg(t, FRAME, JOINT, phi, phid, phidd, age)
        split = ForceSplit(*a)
        got = deserialize_message(cv.ForceTermsWire().encode(split), cv.Float64MultiArray)
        assert got == cv.force_terms_to_msg(split)
        clock = deserialize_message(cv.ClockWire().encode(t), Clock).clock
        assert cv.stamp_to_ns(clock) == t


def test_rclpy_bytes_read_back_as_the_typed_converters_read_them():
    """The padding bytes that rclpy leaves as its buffer held them must not matter."""
    joints, pose, setpoint = _wires()
    for _ in range(50):
        t = _stamp()
        phi, phid, phidd = _state()
        msg = cv.setpoint_to_msg(t, FRAME, JOINT, phi, phid, phidd, 7)
        data = serialize_message(msg)
        assert setpoint.image.decode(data) is not None  # the direct path, not the fallback
        for got, want in zip(
            setpoint.decode(data), cv.setpoint_from_msg(msg, FRAME, JOINT), strict=True
        ):
            np.testing.assert_array_equal(got, want)
        msg = cv.pose_stamped_to_msg(t, FRAME, phi)
        data = serialize_message(msg)
        assert pose.image.decode(data) is not None
        t_got, phi_got = pose.decode(data)
        assert t_got == t
        np.testing.assert_array_equal(phi_got, cv.pose_stamped_from_msg(msg, FRAME)[1])
        msg = cv.joint_state_to_msg(t, phi, phid, phidd)
        data = serialize_message(msg)
        assert joints.image.decode(data) is not None
        t_got, d = joints.decode(data, ("position", "effort"))
        assert t_got == t and set(d) == {"position", "effort"}
        np.testing.assert_array_equal(d["position"], phi)
        np.testing.assert_array_equal(d["effort"], phidd)


def test_other_structures_take_the_typed_path_with_its_checks():
    joints, pose = cv.JointStateWire(), cv.PoseStampedWire(FRAME)
    a = RNG.uniform(-1, 1, (3, 6))
    # the actuators in another order: read by name
    order = [5, 4, 3, 2, 1, 0]
    msg = cv.joint_state_to_msg(3, *(row[order] for row in a), [f"act{i + 1}" for i in order])
    data = serialize_message(msg)
    assert joints.image.decode(data) is None
    _, d = joints.decode(data)
    np.testing.assert_array_equal(d["velocity"], a[1])
    # another frame: rejected as the typed converter rejects it
    data = serialize_message(cv.pose_stamped_to_msg(3, "world", HOME))
    with pytest.raises(cv.InputError, match="frame_id 'world'"):
        pose.decode(data)
    # bytes that are no message at all
    for bad in (b"", b"\x00\x01\x00\x00\x07", serialize_message(msg)[:-9]):
        with pytest.raises(cv.InputError, match="malformed JointState"):
            joints.decode(bad)
    # a message object is converted as it is
    assert joints.decode(cv.joint_state_to_msg(9, *a))[0] == 9


def test_force_terms_read_back_on_both_paths():
    """The tools read actuator/force_terms as rows inertial, velocity, gravity, total (4, 6)."""
    terms = cv.ForceTermsWire()
    a = RNG.uniform(-1e3, 1e3, (4, 6))
    msg = cv.force_terms_to_msg(ForceSplit(*a))
    data = serialize_message(msg)
    assert terms.image.decode(data) is not None  # rclpy's bytes take the direct path
    np.testing.assert_array_equal(terms.decode(data), a)
    np.testing.assert_array_equal(terms.decode(msg), a)  # a message object: the typed path
    msg.layout.dim[0].label = "terms"  # another structure: the typed path and its layout check
    data = serialize_message(msg)
    assert terms.image.decode(data) is None
    with pytest.raises(cv.InputError, match="unexpected force_terms layout"):
        terms.decode(data)
    a[3, 2] = math.nan
    with pytest.raises(cv.InputError, match="force_terms contains a non-finite value"):
        terms.decode(terms.encode(ForceSplit(*a)))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_are_rejected_on_the_direct_path(bad):
    joints, setpoint = cv.JointStateWire(), cv.SetpointWire(FRAME, JOINT)
    a = np.zeros((3, 6))
    a[2, 4] = bad
    with pytest.raises(cv.InputError, match="effort contains a non-finite value"):
        joints.decode(serialize_message(cv.joint_state_to_msg(1, *a)))
    phi, phid, phidd = _state()
    phid[1] = bad
    data = setpoint.encode(1, phi, phid, phidd)
    assert setpoint.image.decode(data) is not None
    with pytest.raises(cv.InputError, match="non-finite"):
        setpoint.decode(data)


def test_the_layout_of_a_small_message():
    """One stamp and three float64 values; bytes of another length are not of its structure."""
    image = CdrImage(cv.joint_state_to_msg(0, [1.0], [2.0], [3.0], ["a"]))
    assert (image.n_stamps, image.n_doubles) == (1, 3)
    assert image.decode(b"\x00\x01\x00\x00") is None  # too short: not this structure
