"""Payload identification through the nodes, in lockstep.

The simulation carries a part, the inverse-dynamics node estimates it along the excitation of
~/run_excitation and publishes payload/inertia; a reset, a release and a non-physical payload
(refused) as parameter changes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import InertiaStamped, PoseStamped
from sensor_msgs.msg import JointState

from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event, Mode

from .harness import Arm, Probe, events

KIN, IDN, SIM = "/kinematics_node", "/inverse_dynamics_node", "/actuator_sim_node"
PART = {
    "payload.mass": 10.0,
    "payload.com": [0.05, 0.02, -0.03],
    "payload.inertia": [0.0271, 0.0030, -0.0020, 0.0417, 0.0025, 0.0521],
}


def _p(values: dict) -> list[str]:
    out = []
    for k, v in values.items():
        out += [
            "-p",
            f"{k}:={v if not isinstance(v, list) else '[' + ','.join(map(repr, v)) + ']'}",
        ]
    return out


@pytest.fixture
def rig(ros_domain, ros_env, request):
    probe = Probe(ros_domain)
    box = {
        name: probe.watch(f"{name}/status", DiagnosticStatus, qos.STATUS)
        for name in (KIN, IDN, SIM)
    }
    box["payload"] = probe.watch("payload/inertia", InertiaStamped)
    box["actuator/state"] = probe.watch("actuator/state", JointState)
    box["platform/pose"] = probe.watch("platform/pose", PoseStamped)
    probe.box = box
    logdir = Path(tempfile.mkdtemp(prefix=f"ckcm-{request.node.name[:40]}-"))
    arm = Arm(ros_env, logdir, sim=_p(PART), idyn=["-p", "payload_adapt:=estimate"])
    try:
        probe.wait_for(
            lambda: len(box["actuator/state"]) > 5 and len(box["payload"]) > 0,
            60,
            "the loop to run and payload/inertia to be published",
        )
        yield probe
        arm.assert_clean_exit()
    finally:
        arm.stop()
        probe.close()


def test_estimates_the_part_along_the_excitation(rig):
    probe = rig
    res = probe.set_parameters(KIN, {"mode": Mode.AUTONOMOUS})
    assert res[0].successful, res[0].reason
    reply = probe.call_trigger(f"{KIN}/run_excitation")
    assert reply.success, reply.message
    probe.wait_for(
        lambda: any(e.get("goal") == "excitation" for e in events(probe.box[KIN], Event.REACHED)),
        600,
        "the excitation to be reached",
    )
    first = len(probe.box["payload"])
    probe.wait_for(lambda: len(probe.box["payload"]) > first + 1, 10, "a fresh payload/inertia")
    msg = probe.box["payload"][-1][1]
    assert msg.header.frame_id == "ckcm_payload"
    assert msg.inertia.m == pytest.approx(PART["payload.mass"], rel=0.01)
    com = np.array([msg.inertia.com.x, msg.inertia.com.y, msg.inertia.com.z])
    assert np.linalg.norm(com - PART["payload.com"]) <= 0.002
    # a reset goes back to the configured payload (none) and starts over
    reply = probe.call_trigger(f"{IDN}/reset_payload")
    assert reply.success, reply.message
    probe.wait_for(lambda: events(probe.box[IDN], Event.PAYLOAD_RESET), 10, "the reset event")


def test_release_and_a_non_physical_payload(rig):
    probe = rig
    bad = probe.set_parameters(SIM, {"payload.inertia": [0.1, 0.0, 0.0, 0.1, 0.0, 0.5]})
    assert not bad[0].successful and "rigid body" in bad[0].reason
    ok = probe.set_parameters(SIM, {"payload.mass": 0.0})
    assert ok[0].successful, ok[0].reason
    probe.wait_for(lambda: events(probe.box[SIM], Event.PAYLOAD), 10, "the release event")
