"""A measured state outside the workspace is implausible (issue 9), in a real executor.

inverse_dynamics_node runs in the probe's executor (`Probe.host`) on a simulated clock that has not
started. The probe plays the plant in lockstep: the platform turns about its vertical axis at a
constant rate through the yaw at which a universal joint reaches ``ckcm.joint_angle_max`` (the
reference geometry of test/model), and the setpoint follows it as far as the workspace goes. The
lengths beyond that yaw are valid lengths of the pose, inside the stroke, so forward kinematics
solves them exactly; the machine cannot take that pose all the same. Every such state must be
refused as implausible, with the reason on ~/status; no command may come from it; the node holds at
the last accepted pose (no NaN, no commanded-length step, no force at f_max).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState

from ckcm_ros.model import CkcmModel
from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos

from ..model.reference import joint_angles
from .harness import Probe, events, stamp, wait_until

MODEL = CkcmModel()
P = MODEL.params
HOME = MODEL.home_pose()
MS = 1_000_000
#: the platform's yaw rate [rad/s] (its legs then move below ckcm.v_max) and the yaws it turns
#: through, one per 1 ms step [rad] (0.3 rad: a joint near its limit)
RATE = 0.2
YAWS = 0.30 + RATE * 1e-3 * np.arange(100)


def _beyond(phi: np.ndarray) -> bool:
    """A universal joint beyond joint_angle_max (reference geometry)."""
    return bool(joint_angles(phi, MODEL.a, MODEL.b, np.sign(P.z_home)).max() > P.joint_angle_max)


def test_measured_state_outside_the_workspace_is_refused_and_the_node_holds(ros_domain):
    with Probe(ros_domain) as probe:
        _turn_out_of_the_workspace(probe)


def _turn_out_of_the_workspace(probe: Probe) -> None:
    node = probe.host(
        lambda context: InverseDynamicsNode(
            context=context,
            cli_args=["--ros-args", "-p", "use_sim_time:=true", "-p", "state_timeout:=0.2"],
        )
    )
    status = probe.watch("/inverse_dynamics_node/status", DiagnosticStatus, qos.STATUS)
    commands = probe.watch("actuator/command", JointState)
    phid = np.r_[0, 0, 0, 0, 0, RATE]
    poses = [HOME + np.r_[0, 0, 0, 0, 0, yaw] for yaw in YAWS]
    outside = [k for k, phi in enumerate(poses) if _beyond(phi)]
    assert outside and outside[0] > 10, "the turn must start inside and end outside"
    assert outside == list(range(outside[0], len(poses)))  # once out, it stays out
    assert all(P.l_min < l < P.l_max for phi in poses for l in MODEL.inverse_kinematics(phi))
    refused = lambda: node.report.counters["implausible/actuator/state"]  # noqa: E731
    for k, phi in enumerate(poses):
        t = (k + 1) * MS
        if k not in outside:
            sp = cv.setpoint_to_msg(t, "ckcm_base", "ckcm_payload", phi, phid, np.zeros(6))
            probe.publish("setpoint", sp, qos.CONTROL)
        before = refused()
        state = cv.joint_state_to_msg(
            t,
            MODEL.inverse_kinematics(phi),
            MODEL.actuator_velocities(phi, phid),
            np.zeros(6),
        )
        probe.publish("actuator/state", state, qos.CONTROL)
        wait_until(
            lambda t=t, before=before: (
                refused() > before or any(stamp(m) == t for _, m in list(commands))
            ),
            20,
            f"the answer to the state of step {k}",
        )
    assert refused() == len(outside)
    reasons = [
        e["reason"] for e in events(status, "rejected") if e.get("input") == "actuator/state"
    ]
    assert len(reasons) == len(outside)
    assert all("outside the workspace" in r and "universal-joint angle" in r for r in reasons)
    last = outside[0] * MS  # the stamp of the last accepted state

    def holding():
        changes = [
            e["event"]
            for e in events(status)
            if e.get("input") == "actuator/state" and e["event"] in ("stale", "resumed")
        ]
        msg = commands[-1][1] if commands else None
        held = msg is not None and stamp(msg) == last and not any(msg.velocity)
        return changes and changes[-1] == "stale" and held

    wait_until(holding, 20, "the node to hold at the last accepted pose")
    cmds = [m for _, m in list(commands)]
    assert {stamp(m) for m in cmds} == {(k + 1) * MS for k in range(outside[0])}  # none beyond
    length = np.array([m.position for m in cmds])
    effort = np.array([m.effort for m in cmds])
    assert np.all(np.isfinite(length)) and np.all(np.isfinite(effort))
    assert np.all(np.isfinite([m.velocity for m in cmds]))
    steps = np.abs(np.diff(length, axis=0)).max(axis=1)
    assert steps.max() <= 1.05 * P.v_max * 1e-3, f"commanded-length step {steps.max():.3g} m"
    assert np.abs(effort).max() < P.f_max
    np.testing.assert_allclose(length[-1], MODEL.inverse_kinematics(poses[outside[0] - 1]))
