"""Master QoS (issue 10) with the three nodes as real processes.

A best-effort master drives teleop, and a peer with incompatible QoS on a node's topic is reported
on ~/status and /diagnostics (topic, policy).
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event, Mode

from .harness import CONFIG, Arm, Probe, events

MODEL = CkcmModel(CkcmParams.from_yaml(CONFIG / "ckcm_params.yaml"))
KIN = "/kinematics_node"


@pytest.fixture(params=[False, True], ids=["separate", "composed"])
def arm(ros_domain, ros_env, request):
    """The arm as three processes (SingleThreadedExecutor) and as one ckcm_arm process.

    The composed ckcm_arm process runs an EventsExecutor.
    """
    probe = Probe(ros_domain)
    box = {
        "status": probe.watch(f"{KIN}/status", DiagnosticStatus, qos.STATUS),
        "setpoint": probe.watch("setpoint", MultiDOFJointTrajectory),
        "clock": probe.watch("/clock", Clock),
        "diagnostics": probe.watch("/diagnostics", DiagnosticArray, qos.DIAGNOSTICS),
    }
    logdir = Path(tempfile.mkdtemp(prefix=f"ckcm-{request.node.name[:40]}-"))
    rig = Arm(ros_env, logdir, composed=request.param)
    probe.wait_for(
        lambda: len(box["setpoint"]) > 5 and len(box["clock"]) > 0, 60, "the loop to run"
    )
    probe.box = box
    yield probe
    try:
        rig.assert_clean_exit()
    finally:
        probe.close()


def sim_now(probe) -> int:
    c = probe.box["clock"][-1][1].clock
    return c.sec * 1_000_000_000 + c.nanosec


def last_setpoint(probe) -> np.ndarray:
    return cv.setpoint_from_msg(probe.box["setpoint"][-1][1], "ckcm_base", "ckcm_payload")[1]


def test_best_effort_master_drives_teleop(arm):
    probe = arm
    assert probe.set_parameters(KIN, {"mode": Mode.TELEOP})[0].successful
    master = MODEL.home_pose() + np.array([0.01, -0.01, 0.0, 0.0, 0.0, 0.02])
    probe.publisher(
        "master/pose", PoseStamped, qos_profile_sensor_data
    )  # best-effort, as drivers do
    probe.wait_subscribers("master/pose")

    def follow():
        probe.pubs["master/pose"].publish(
            cv.pose_stamped_to_msg(sim_now(probe), "ckcm_base", master)
        )
        return np.allclose(last_setpoint(probe), master, atol=1e-6)

    probe.wait_for(follow, 90, "the setpoint to reach the best-effort master")
    assert events(probe.box["status"], Event.RESUMED)
    assert not events(probe.box["status"], Event.INCOMPATIBLE_QOS)


def test_incompatible_qos_reported_with_topic_and_policy(arm):
    probe = arm
    # a best-effort goal publisher: our reliable goal_pose subscription cannot take it
    probe.publisher("goal_pose", PoseStamped, qos_profile_sensor_data)
    # a subscriber that wants transient-local setpoints: our volatile publisher does not offer them
    latched = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    probe.node.create_subscription(MultiDOFJointTrajectory, "setpoint", lambda m: None, latched)

    def reported():
        found = {
            (e.get("topic"), e.get("policy"), e.get("peer"))
            for e in events(probe.box["status"], Event.INCOMPATIBLE_QOS)
        }
        return {
            ("/goal_pose", "RELIABILITY", "publisher"),
            ("/setpoint", "DURABILITY", "subscriber"),
        } <= found

    probe.wait_for(reported, 30, "both incompatible peers reported on ~/status")
    e = events(probe.box["status"], Event.INCOMPATIBLE_QOS)[0]
    assert e["level"] == DiagnosticStatus.WARN

    def in_diagnostics():
        for _, arr in list(probe.box["diagnostics"]):
            for st in arr.status:
                keys = {kv.key for kv in st.values}
                if (
                    st.name == KIN
                    and {
                        "incompatible_qos//goal_pose/RELIABILITY",
                        "incompatible_qos//setpoint/DURABILITY",
                    }
                    <= keys
                ):
                    return True
        return False

    probe.wait_for(in_diagnostics, 30, "the incompatibilities in /diagnostics")
