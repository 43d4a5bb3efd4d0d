"""Bad input gets a clear error and changes nothing.

Every rejection case against the running processes.

One arm runs in hold; the probe sends each malformed message to the topic it targets and then
checks that the node reported exactly that rejection on ~/status (with the input topic and a
reason), that the loop kept running, that nothing moved, and that no output ever carried a NaN.
"""

import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, Quaternion
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event, Mode

from .harness import CONFIG, Arm, Probe, events, finite_msg, stamp

MODEL = CkcmModel(CkcmParams.from_yaml(CONFIG / "ckcm_params.yaml"))
HOME = MODEL.home_pose()
KIN, IDN, SIM = "/kinematics_node", "/inverse_dynamics_node", "/actuator_sim_node"
#: stamp of the bad setpoints / states / commands the sender injects (a time this test never
#: reaches), so that the recording probe can tell them from what the nodes publish on the same
#: topics
MARK = 4242 * 1_000_000_000


@pytest.fixture(scope="module")
def arm(module_ros_domain):
    import os

    domain = module_ros_domain
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
    )
    probe = Probe(domain)
    box = {n: probe.watch(f"{n}/status", DiagnosticStatus, qos.STATUS) for n in (KIN, IDN, SIM)}
    for topic, mtype in (
        ("setpoint", MultiDOFJointTrajectory),
        ("actuator/command", JointState),
        ("actuator/state", JointState),
        ("platform/pose", PoseStamped),
        ("/clock", Clock),
    ):
        box[topic] = probe.watch(topic, mtype)
    box["/diagnostics"] = probe.watch("/diagnostics", DiagnosticArray, qos.DIAGNOSTICS)
    procs = Arm(env, Path(tempfile.mkdtemp(prefix="ckcm-bad-input-")))
    probe.box = box
    try:
        probe.wait_for(
            lambda: all(
                len(box[t]) > 5 for t in ("actuator/command", "actuator/state", "setpoint")
            ),
            60,
            "the loop to run",
        )
    except AssertionError:
        procs.stop()
        probe.close()
        raise
    # a second node sends the bad messages, so that the recording probe only records what the nodes
    # sent
    sender = Probe(domain, "sender")
    probe.send = sender
    for topic, mtype in (
        ("master/pose", PoseStamped),
        ("goal_pose", PoseStamped),
        ("goal_path", PoseArray),
    ):
        sender.publisher(topic, mtype)
        sender.wait_subscribers(topic)
    for topic in ("setpoint", "actuator/state", "actuator/command"):
        sender.publisher(
            topic, {"setpoint": MultiDOFJointTrajectory}.get(topic, JointState), qos.CONTROL
        )
        sender.wait_subscribers(topic, 2)
    yield probe
    try:
        procs.assert_clean_exit()
    finally:
        sender.close()
        probe.close()


def now_ns(probe) -> int:
    c = probe.box["/clock"][-1][1].clock
    return c.sec * 1_000_000_000 + c.nanosec


def rejected(probe, node: str, topic: str) -> list[dict]:
    return [e for e in events(probe.box[node], Event.REJECTED) if e.get("input") == topic]


def send_and_expect(probe, node, topic, msg, why, profile=qos.INPUT):
    before = len(rejected(probe, node, topic))
    probe.send.publish(topic, msg, profile)
    got = probe.wait_for(
        lambda: rejected(probe, node, topic)[before:], 20, f"{node} to reject {topic}: {why}"
    )
    assert len(got) == 1, got
    assert why in got[0]["reason"], got[0]["reason"]
    assert got[0]["level"] == DiagnosticStatus.WARN
    return got[0]


def pose(phi, t=0, frame="ckcm_base"):
    return cv.pose_stamped_to_msg(t, frame, np.asarray(phi, dtype=float))


def with_quaternion(msg, q):
    msg.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    return msg


def test_master_stream(arm):
    probe = arm
    assert probe.set_parameters(KIN, {"mode": Mode.TELEOP})[0].successful
    bad = pose(HOME, now_ns(probe))
    bad.pose.position.x = math.nan
    send_and_expect(probe, KIN, "master/pose", bad, "non-finite")
    bad = pose(HOME, now_ns(probe))
    bad.pose.orientation.w = math.inf
    send_and_expect(probe, KIN, "master/pose", bad, "non-finite")
    send_and_expect(
        probe,
        KIN,
        "master/pose",
        with_quaternion(pose(HOME, now_ns(probe)), (0, 0, 0, 0)),
        "unit quaternion",
    )
    send_and_expect(
        probe,
        KIN,
        "master/pose",
        with_quaternion(pose(HOME, now_ns(probe)), (0, 0, 0, 1.5)),
        "unit quaternion",
    )
    send_and_expect(probe, KIN, "master/pose", pose(HOME, now_ns(probe), "world"), "frame_id")
    send_and_expect(probe, KIN, "master/pose", pose(HOME, now_ns(probe) + 10**9), "future")
    probe.wait_for(lambda: now_ns(probe) > 300_000_000, 60, "0.3 s of simulated time")
    send_and_expect(probe, KIN, "master/pose", pose(HOME, now_ns(probe) - 200_000_000), "stale")
    # an accepted one (renormalised quaternion within 1e-3), then one older than it: time travel
    t = now_ns(probe)
    ok = with_quaternion(pose(HOME, t), (0, 0, 0, 1.0005))
    n = len(rejected(probe, KIN, "master/pose"))
    probe.send.publish("master/pose", ok)
    time.sleep(0.3)
    assert len(rejected(probe, KIN, "master/pose")) == n, (
        "a quaternion within 1e-3 of unit must be accepted"
    )
    send_and_expect(probe, KIN, "master/pose", pose(HOME, t - 2_000_000), "back in time")
    assert probe.set_parameters(KIN, {"mode": Mode.HOLD})[0].successful


def test_goals_outside_the_workspace(arm):
    probe = arm
    r = send_and_expect(
        probe, KIN, "goal_pose", pose(HOME + [0, 0, -1.0, 0, 0, 0]), "outside the workspace"
    )
    assert "stroke" in r["reason"]
    r = send_and_expect(
        probe, KIN, "goal_pose", pose(HOME + [0.0, 0.0, 0.0, 0.0, 1.3, 0.0]), "outside"
    )
    assert "angle" in r["reason"] or "stroke" in r["reason"]
    # near-singular goals: test_faults.py (ckcm.cond_max is set at start-up only)
    send_and_expect(probe, KIN, "goal_pose", pose(HOME, 0, "left/ckcm_base"), "frame_id")


def test_paths(arm):
    probe = arm
    empty = PoseArray(header=Header(frame_id="ckcm_base"))
    send_and_expect(probe, KIN, "goal_path", empty, "empty")
    assert probe.set_parameters(KIN, {"max_path_length": 5})[0].successful
    six = PoseArray(header=Header(frame_id="ckcm_base"), poses=[cv.pose_to_msg(HOME)] * 6)
    send_and_expect(probe, KIN, "goal_path", six, "max_path_length")
    with_nan = PoseArray(header=Header(frame_id="ckcm_base"), poses=[cv.pose_to_msg(HOME)] * 3)
    with_nan.poses[1].position.y = math.nan
    send_and_expect(probe, KIN, "goal_path", with_nan, "non-finite")
    outside = PoseArray(
        header=Header(frame_id="ckcm_base"),
        poses=[cv.pose_to_msg(HOME), cv.pose_to_msg(HOME + [0, 0, -1.0, 0, 0, 0])],
    )
    send_and_expect(probe, KIN, "goal_path", outside, "outside the workspace")
    wrong = PoseArray(header=Header(frame_id=""), poses=[cv.pose_to_msg(HOME)])
    send_and_expect(probe, KIN, "goal_path", wrong, "frame_id")
    assert probe.set_parameters(KIN, {"max_path_length": 1000})[0].successful


def test_setpoints_states_and_commands(arm):
    probe = arm
    sp = cv.setpoint_to_msg(MARK, "ckcm_base", "ckcm_payload", HOME, np.zeros(6), np.zeros(6))
    sp.joint_names = ["other"]
    send_and_expect(probe, IDN, "setpoint", sp, "joint_names", qos.CONTROL)
    sp = cv.setpoint_to_msg(MARK, "ckcm_base", "ckcm_payload", HOME, np.zeros(6), np.zeros(6))
    sp.points[0].velocities[0].angular.z = math.nan
    send_and_expect(probe, IDN, "setpoint", sp, "non-finite", qos.CONTROL)
    sp = cv.setpoint_to_msg(MARK, "world", "ckcm_payload", HOME, np.zeros(6), np.zeros(6))
    send_and_expect(probe, IDN, "setpoint", sp, "frame_id", qos.CONTROL)

    lengths = MODEL.inverse_kinematics(HOME)
    five = cv.joint_state_to_msg(
        MARK, lengths[:5], np.zeros(5), np.zeros(5), names=cv.ACTUATOR_NAMES[:5]
    )
    send_and_expect(probe, IDN, "actuator/state", five, "actuators", qos.CONTROL)
    nan = cv.joint_state_to_msg(MARK, lengths, np.zeros(6), np.zeros(6))
    nan.position[2] = math.nan
    send_and_expect(probe, IDN, "actuator/state", nan, "non-finite", qos.CONTROL)
    names = cv.joint_state_to_msg(
        MARK, lengths, np.zeros(6), np.zeros(6), names=["a", "b", "c", "d", "e", "f"]
    )
    send_and_expect(probe, IDN, "actuator/state", names, "actuators", qos.CONTROL)

    seven = cv.joint_state_to_msg(
        MARK, np.zeros(7), np.zeros(7), np.zeros(7), names=[f"act{i}" for i in range(1, 8)]
    )
    send_and_expect(probe, SIM, "actuator/command", seven, "actuators", qos.CONTROL)
    nan = cv.joint_state_to_msg(MARK, lengths, np.zeros(6), np.full(6, 100.0))
    nan.effort[0] = -math.inf
    send_and_expect(probe, SIM, "actuator/command", nan, "non-finite", qos.CONTROL)


def test_invalid_parameters_through_the_service(arm):
    probe = arm
    for node, name, value, why in [
        (KIN, "mode", "fly", "not one of"),
        (KIN, "rate", 0.0, "rate"),
        (KIN, "teleop_timeout", "soon", "type"),
        (IDN, "kp_linear", -1.0, "kp_linear"),
        (IDN, "ckcm.l_max", 0.2, "read-only"),
        (SIM, "substeps", 0, "substeps"),
        (SIM, "ckcm.g", [0.0, 0.0], "read-only"),
    ]:
        before = len(rejected(probe, node, "parameters"))
        result = probe.set_parameters(node, {name: value})[0]
        assert not result.successful and why in result.reason, (name, result.reason)
        got = probe.wait_for(
            lambda node=node, before=before: rejected(probe, node, "parameters")[before:],
            10,
            f"{node} report",
        )
        assert name in got[0]["message"]


def test_nothing_moved_and_no_nan(arm):
    """After all of the above.

    The loop still runs, the platform holds home, no output carried a NaN.
    """
    probe = arm
    n = len(probe.box["actuator/state"])
    probe.wait_for(
        lambda: len(probe.box["actuator/state"]) > n + 50, 30, "the loop to keep running"
    )
    last = probe.box["platform/pose"][-1][1]
    assert np.allclose(cv.pose_from_msg(last.pose), HOME, atol=1e-9)
    for topic in ("setpoint", "actuator/command", "actuator/state", "platform/pose"):
        msgs = [m for _, m in list(probe.box[topic]) if stamp(m) != MARK]
        assert msgs and all(finite_msg(m) for m in msgs), topic
    probe.wait_for(
        lambda: any(
            kv.key == "rejected/master/pose"
            for _, a in probe.box["/diagnostics"]
            for s in a.status
            for kv in s.values
        ),
        10,
        "counters in /diagnostics",
    )
