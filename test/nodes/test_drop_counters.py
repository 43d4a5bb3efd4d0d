"""Malformed inputs are counted, in /diagnostics (issue 9: count what is dropped).

Each node runs alone in a real rclpy executor (the probe's: `Probe.host`), on a simulated clock
that has not started (no stamp is judged, no loop runs); the probe publishes malformed messages to
each of its inputs, one at a time: wrong array lengths, NaN, infinities, unknown names and frames,
an empty path. The probe reads the node's /diagnostics: ``rejected/<topic>`` counts every one of
them and nothing else, and no callback failed (``errors/<topic>``).

What the middleware loses before a callback sees it is counted as ``dropped/<topic>`` from rclpy's
``message_lost`` event. rmw_fastrtps raises that event for samples that never reached the
subscriber (a gap in the stream), not for one that the subscriber's own keep-last history
overwrites before the executor takes it (2000 messages into a depth-10 history: 10 taken, no
event), so that case has no counter (docs/nodes.md).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray

from ckcm_ros.model import CkcmModel
from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
from ckcm_ros.nodes.kinematics import KinematicsNode
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos

from .harness import Probe, wait_until

MODEL = CkcmModel()
HOME = MODEL.home_pose()
LENGTHS = MODEL.inverse_kinematics(HOME)
ZERO6 = np.zeros(6)


def _state(positions=LENGTHS, velocities=ZERO6, efforts=ZERO6, names=cv.ACTUATOR_NAMES):
    """A JointState of the actuators (malformed by its arguments)."""
    n = len(positions)
    return cv.joint_state_to_msg(
        0, np.asarray(positions, float), np.asarray(velocities, float)[:n], efforts[:n], names[:n]
    )


def _with(values, index, value):
    out = np.array(values, dtype=float)
    out[index] = value
    return out


def _setpoint(phi=HOME, points=1):
    msg = cv.setpoint_to_msg(0, "ckcm_base", "ckcm_payload", np.asarray(phi), ZERO6, ZERO6)
    msg.points = list(msg.points) * points
    return msg


def _pose(phi=HOME, frame="ckcm_base"):
    return cv.pose_stamped_to_msg(0, frame, np.asarray(phi, dtype=float))


def _path(*poses):
    msg = PoseArray()
    msg.header.frame_id = "ckcm_base"
    msg.poses = [cv.pose_to_msg(np.asarray(p, dtype=float)) for p in poses]
    return msg


STATES = [
    _state(LENGTHS[:5]),  # five actuators
    _state(_with(LENGTHS, 2, math.nan)),
    _state(velocities=_with(ZERO6, 0, math.inf)),
    _state(efforts=_with(ZERO6, 5, -math.inf)),
    _state(names=["a", "b", "c", "d", "e", "f"]),
]
#: node class -> (topic, QoS, malformed messages)
CASES = {
    InverseDynamicsNode: [
        ("actuator/state", qos.CONTROL, STATES),
        (
            "setpoint",
            qos.CONTROL,
            [_setpoint(_with(HOME, 0, math.nan)), _setpoint(points=2), _setpoint(points=0)],
        ),
    ],
    ActuatorSimNode: [
        (
            "actuator/command",
            qos.CONTROL,
            [
                _state(np.zeros(7), np.zeros(7), np.zeros(7), [f"act{i}" for i in range(1, 8)]),
                _state(efforts=_with(ZERO6, 0, math.nan)),
                _state(names=list(reversed(cv.ACTUATOR_NAMES))[:5] + ["act7"]),
            ],
        ),
    ],
    KinematicsNode: [
        (
            "master/pose",
            qos.MASTER,
            [
                _pose(_with(HOME, 1, math.nan)),
                _pose(frame="world"),
                _pose(_with(HOME, 3, -math.inf)),
            ],
        ),
        ("goal_pose", qos.INPUT, [_pose(_with(HOME, 2, math.inf))]),
        ("goal_path", qos.INPUT, [_path(), _path(HOME, _with(HOME, 0, math.nan))]),
        ("platform/pose", qos.CONTROL, [_pose(_with(HOME, 4, math.nan))]),
    ],
}


@pytest.mark.parametrize("cls", list(CASES), ids=lambda c: c.__name__)
def test_malformed_inputs_are_counted_in_diagnostics(ros_domain, cls):
    probe = Probe(ros_domain)
    try:
        _count_malformed(probe, cls)
    finally:
        probe.close()


def _count_malformed(probe: Probe, cls) -> None:
    args = [] if cls is ActuatorSimNode else ["--ros-args", "-p", "use_sim_time:=true"]
    node = probe.host(lambda context: cls(context=context, cli_args=args))
    name = node.get_fully_qualified_name()
    diagnostics: list[dict] = []

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == name:
                diagnostics.append({kv.key: kv.value for kv in status.values})

    probe.node.create_subscription(
        DiagnosticArray, "/diagnostics", on_diagnostics, qos.DIAGNOSTICS
    )
    sent: Counter[str] = Counter()
    for topic, profile, messages in CASES[cls]:
        for k, msg in enumerate(messages):
            key = f"rejected/{topic}"
            before = node.report.counters[key]
            probe.publish(topic, msg, profile)
            sent[key] += 1
            wait_until(
                lambda key=key, before=before: node.report.counters[key] > before,
                20,
                f"{name} to count malformed {topic} message {k}",
            )
    wanted = {key: str(n) for key, n in sent.items()}

    def counted():
        last = diagnostics[-1] if diagnostics else {}
        return last if all(last.get(k) == v for k, v in wanted.items()) else None

    try:
        values = wait_until(counted, 20, f"the counts {wanted} in {name}'s /diagnostics")
    except AssertionError as err:
        raise AssertionError(f"{err}; last: {diagnostics[-1:]}") from None
    rejected = {k: v for k, v in values.items() if k.startswith("rejected/")}
    assert rejected == wanted, f"counted what was not sent: {rejected}"
    assert not [k for k in values if k.startswith("errors/")], values
