"""The payload estimate stays physically consistent under a 10,000-message fuzz of actuator/state.

Issue 13. Two inverse_dynamics_node run in a real rclpy executor (the probe's, `Probe.host`), one
with ``payload_adapt:=estimate`` and one with ``use``, each with outputs of its own, on a simulated
clock that has not started (no stamp window: every message reaches the checks behind it), their
log at ERROR (a WARN line costs rclpy about 0.8 ms to place; the events still go to ~/status).
Both get the same 10,000 actuator/state messages: states of a moving platform that carries a
part, with the forces the part needs (the estimator has something to learn), and among them valid
but wild ones (forces scaled up to 1e5 times, rates up to 9 x ckcm.v_max that the lengths do not
follow, random lengths within the stroke), stamps going back and jumping ahead, and the malformed
messages of the general fuzzer (NaN, inf, 1e308, wrong array lengths and joint names, broken
stamps; `test_fuzz.Fuzzer`). A setpoint on the motion comes with every step of it.

Checked on everything the nodes publish: every payload/inertia message (at 100 Hz) is a rigid body
(finite, mass > 0, the inertia about the centre of mass positive definite with its principal
moments satisfying the triangle inequalities), no command carries a non-finite value
and no force exceeds ckcm.f_max, and none was computed and suppressed (no ``error`` event); the
estimator did update; no callback raised; and afterwards both nodes answer valid states with
commands again.
"""

from __future__ import annotations

import math
import random
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import InertiaStamped
from rclpy.logging import LoggingSeverity
from sensor_msgs.msg import JointState

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.payload import RigidPayload
from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos

from .harness import Probe, events, stamp, wait_until
from .test_fuzz import Fuzzer, nonfinite_fields

MODEL = CkcmModel()
P = MODEL.params
HOME = MODEL.home_pose()
#: the part the platform carries (the estimator's target): 5 kg, off-centre, non-diagonal
PART = RigidPayload(5.0, (0.03, -0.02, 0.04), (0.05, 0.004, -0.003, 0.06, 0.002, 0.04))
CARRYING = MODEL.with_payload(PART)
TOTAL = 10_000
MS = 1_000_000
#: the most messages a node may have queued (its subscription keeps 10)
BACKLOG = 6
MODES = ("estimate", "use")
#: the platform's motion: amplitude [m, rad] and frequency [Hz] per coordinate
AMPLITUDE = np.array([0.02, 0.02, 0.02, 0.08, 0.08, 0.08])
FREQUENCY = np.array([0.9, 1.1, 1.3, 0.7, 0.8, 1.0])


def _motion(t: float):
    """phi, phid, phidd of the platform at t [s] (sinusoids about home)."""
    w = 2 * math.pi * FREQUENCY
    return (
        HOME + AMPLITUDE * np.sin(w * t),
        AMPLITUDE * w * np.cos(w * t),
        -AMPLITUDE * w * w * np.sin(w * t),
    )


class _Counted(InverseDynamicsNode):
    """The node under test, counting the actuator/state messages its callback was given."""

    seen = 0

    def on_state(self, msg):
        """Count, then the node's own callback."""
        self.seen += 1
        return super().on_state(msg)


class _StateFuzzer:
    """actuator/state messages (and the setpoints of the motion's steps) for the payload fuzz."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.malformed = Fuzzer(seed + 1, MODEL)
        self.k = 0  # the motion's step

    def state(self, t_ns: int, wild: str = ""):
        phi, phid, phidd = _motion(t_ns * 1e-9)
        lengths = MODEL.inverse_kinematics(phi)
        rates = MODEL.actuator_velocities(phi, phid)
        force = CARRYING.actuator_forces(phi, phid, phidd).total
        if wild == "force":
            force = force * self.rng.choice((-1, 1)) * 10 ** self.rng.uniform(0, 5)
        elif wild == "rates":
            rates = rates + np.array([self.rng.uniform(-9, 9) * P.v_max for _ in range(6)])
        elif wild == "lengths":
            lengths = np.array([self.rng.uniform(P.l_min, P.l_max) for _ in range(6)])
        return cv.joint_state_to_msg(t_ns, lengths, rates, force)

    def next(self):
        """(setpoint or None, state) of one fuzz message."""
        r = self.rng.random()
        if r < 0.6:  # the motion goes on: a valid state, or a wild one of its step
            self.k += 1
            t = self.k * MS
            phi, phid, phidd = _motion(t * 1e-9)
            sp = cv.setpoint_to_msg(t, "ckcm_base", "ckcm_payload", phi, phid, phidd)
            wild = self.rng.choices(("", "force", "rates", "lengths"), (45, 8, 4, 3))[0]
            return sp, self.state(t, wild)
        if r < 0.66:  # back in time
            return None, self.state(max(1, self.k - self.rng.randrange(1, 300)) * MS)
        if r < 0.68:  # far ahead
            return None, self.state((self.k + self.rng.randrange(100, 20_000)) * MS)
        self.malformed.now_ns = self.k * MS
        lengths = MODEL.inverse_kinematics(_motion(self.k * 1e-3)[0])
        return None, self.malformed.joint_state(False, lengths)


def _rigid_body_problem(msg: InertiaStamped) -> str | None:
    """Why a payload/inertia message describes no rigid body with mass (None if it does).

    Finite, M > 0, the inertia about the centre of mass positive definite, and its principal
    moments satisfying the triangle inequalities strictly (a body of some extent in every
    direction).
    """
    m = msg.inertia
    values = [m.m, m.com.x, m.com.y, m.com.z, m.ixx, m.ixy, m.ixz, m.iyy, m.iyz, m.izz]
    if not np.all(np.isfinite(values)):
        return f"not finite: {values}"
    if not m.m > 0.0:
        return f"mass {m.m}"
    inertia = np.array([[m.ixx, m.ixy, m.ixz], [m.ixy, m.iyy, m.iyz], [m.ixz, m.iyz, m.izz]])
    moments = np.linalg.eigvalsh(inertia)  # ascending
    if not moments[0] > 0.0:
        return f"principal moments {moments}: not positive definite"
    if not moments[0] + moments[1] > moments[2]:
        return f"principal moments {moments}: triangle inequality"
    return None


def test_payload_estimate_stays_a_rigid_body_under_a_state_fuzz(ros_domain):
    with Probe(ros_domain) as probe:
        _fuzz(probe)


def _fuzz(probe: Probe) -> None:
    def node(mode: str) -> _Counted:
        """The node of ``mode``: its own name and outputs, the inputs shared with the other."""
        outputs = ("payload/inertia", "actuator/command", "actuator/force_terms")
        remaps = [a for o in outputs for a in ("-r", f"{o}:=/{mode}/{o}")]
        built = probe.host(
            lambda context: _Counted(
                context=context,
                cli_args=[
                    "--ros-args",
                    "-r",
                    f"__node:=idn_{mode}",
                    *remaps,
                    "-p",
                    "use_sim_time:=true",
                    "-p",
                    f"payload_adapt:={mode}",
                    "-p",
                    "payload_rate:=100.0",
                ],
            )
        )
        built.get_logger().set_level(LoggingSeverity.ERROR)
        return built

    nodes = {mode: node(mode) for mode in MODES}
    payloads = {m: probe.watch(f"/{m}/payload/inertia", InertiaStamped) for m in MODES}
    commands = {m: probe.watch(f"/{m}/actuator/command", JointState) for m in MODES}
    status = {m: probe.watch(f"/idn_{m}/status", DiagnosticStatus, qos.STATUS) for m in MODES}
    fuzz = _StateFuzzer(seed=20261215)
    t_start = time.monotonic()
    for i in range(TOTAL):
        sp, state = fuzz.next()
        if sp is not None:
            probe.publish("setpoint", sp, qos.CONTROL)
        probe.publish("actuator/state", state, qos.CONTROL)
        if min(n.seen for n in nodes.values()) < i + 1 - BACKLOG:
            wait_until(
                lambda i=i: all(n.seen >= i + 1 - BACKLOG // 2 for n in nodes.values()),
                30,
                f"the nodes to take state {i}",
                poll=0.0005,
            )
    wait_until(lambda: all(n.seen >= TOTAL for n in nodes.values()), 30, "the last states")
    fuzz_seconds = time.monotonic() - t_start
    print(f"payload fuzz: {TOTAL} states in {fuzz_seconds:.1f} s")
    for m, node in nodes.items():
        assert node.seen == TOTAL, f"{m}: {node.seen} of {TOTAL} states taken"
        assert node.ident.estimator.updates > 0, f"{m}: the estimator never updated"
        assert len(payloads[m]) > 10, f"{m}: {len(payloads[m])} payload/inertia messages"
        bad = [
            (stamp(msg), why) for _, msg in list(payloads[m]) if (why := _rigid_body_problem(msg))
        ]
        assert not bad, f"{m}: {len(bad)} payload/inertia messages are no rigid body: {bad[:5]}"
        nonfinite = [p for _, msg in list(commands[m]) for p in nonfinite_fields(msg)]
        assert not nonfinite, f"{m}: non-finite commands published: {nonfinite[:5]}"
        effort = np.array([msg.effort for _, msg in list(commands[m])])
        assert len(effort) and np.abs(effort).max() <= P.f_max
        errors = {k: v for k, v in node.report.counters.items() if k.startswith("errors/")}
        assert not errors, f"{m}: callbacks raised: {errors}"
        faults = [e["message"] for e in events(status[m], "error")]
        assert not faults, f"{m}: {faults[:3]}"  # e.g. a non-finite command computed, suppressed
    # afterwards: valid states get commands again
    for _ in range(20):
        fuzz.k += 1
        t = fuzz.k * MS
        phi, phid, phidd = _motion(t * 1e-9)
        probe.publish(
            "setpoint",
            cv.setpoint_to_msg(t, "ckcm_base", "ckcm_payload", phi, phid, phidd),
            qos.CONTROL,
        )
        probe.publish("actuator/state", fuzz.state(t), qos.CONTROL)
    for m in MODES:
        wait_until(
            lambda m=m, t=t: any(stamp(msg) == t for _, msg in list(commands[m])),
            20,
            f"{m}: a command for a valid state after the fuzz",
        )
    print(
        "; ".join(
            f"{m}: {len(payloads[m])} payload/inertia, {nodes[m].ident.estimator.updates} "
            f"updates, smallest mass {min(msg.inertia.m for _, msg in list(payloads[m])):.3g} kg"
            for m in MODES
        )
    )
