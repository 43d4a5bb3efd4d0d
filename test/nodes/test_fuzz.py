"""Fuzz: >= 10,000 random and malformed messages to every input of every node of one running arm.

Inputs (all in /fuzz): master/pose, goal_pose, goal_path, platform/pose (kinematics_node);
setpoint, actuator/state (inverse_dynamics_node); actuator/command (actuator_sim_node). The
messages carry NaN / Inf / huge values in any field, zero and non-unit quaternions, unknown
frame_ids, empty and oversized arrays, wrong joint names and counts, time-travelling and malformed
stamps, interleaved with valid ones near the current state; the kinematics node's mode is switched
and invalid parameter values are offered along the way.

Checked: every node process stays alive and keeps publishing (clock, setpoint, command, state,
pose, and /diagnostics), no node ever publishes a non-finite float on any output (every float of
every message is checked), every input's rejections are counted in /diagnostics, no input raised an
unexpected exception (``errors/<topic>`` counters), invalid parameter values are refused with a
reason, and every node exits 0 on SIGINT afterwards.

Some inputs are also outputs of another node (platform/pose, setpoint, actuator/state,
actuator/command), so the fuzzer publishes pre-serialised bytes and the checker skips exactly the
byte strings it sent itself.
"""

from __future__ import annotations

import math
import random
import time
from collections import Counter
from pathlib import Path

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.procs import NODES, ProcessGroup, config_dir

ARM = "fuzz"
TOTAL = 10_500  # messages sent (>= 10,000)
RATE = 700.0  # messages per second: the nodes see (almost) every one
VALID_SHARE = 0.3
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320)
FRAMES_BAD = (
    "",
    "ckcm_base",
    "left/ckcm_base",
    "fuzz/ckcm_payload",
    "map",
    "x" * 300,
    "fuzz/ckcm_base ",
)


# ----------------------------------------------------------------------------------------- checker
def nonfinite_fields(msg, path: str = "") -> list[str]:
    """Paths of every non-finite float in a message.

    Recursing into nested messages and sequences.
    """
    bad = []
    for name, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        where = f"{path}.{name}" if path else name
        base = ftype.split("<")[-1].split("[")[0].rstrip(">").split(",")[0]
        if base in ("double", "float"):
            arr = np.asarray(value, dtype=float).ravel()
            if not np.all(np.isfinite(arr)):
                bad.append(where)
        elif "/" in base:
            items = value if ("sequence" in ftype or "[" in ftype) else [value]
            for i, item in enumerate(items):
                bad += nonfinite_fields(item, f"{where}[{i}]" if item is not value else where)
    return bad


def test_checker_finds_a_nonfinite_float_anywhere():
    """The output checker itself: top-level arrays, nested messages, sequences of messages."""
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import Marker, MarkerArray

    assert nonfinite_fields(JointState(position=[1.0, 2.0], effort=[0.0])) == []
    assert nonfinite_fields(JointState(position=[1.0, math.nan])) == ["position"]
    markers = MarkerArray(markers=[Marker(), Marker()])
    assert nonfinite_fields(markers) == []
    markers.markers[1].pose.orientation.w = math.inf
    markers.markers[0].color.a = math.nan
    assert nonfinite_fields(markers) == ["markers[0].color.a", "markers[1].pose.orientation.w"]


# -------------------------------------------------------------------------------------- generators
class Fuzzer:
    """Random messages of every input type.

    Valid ones near the current state, malformed ones of every kind.
    """

    def __init__(self, seed: int, model: CkcmModel) -> None:
        self.rng = random.Random(seed)
        self.model = model
        self.home = model.home_pose()
        self.frame = f"{ARM}/ckcm_base"
        self.now_ns = 0
        self.names = [f"act{i}" for i in range(1, 7)]

    def f(self, good: float, spread: float = 0.01) -> float:
        r = self.rng.random()
        if r < 0.12:
            return self.rng.choice(BAD_FLOATS)
        if r < 0.2:
            return self.rng.uniform(-1e3, 1e3)
        return good + self.rng.uniform(-spread, spread)

    def stamp(self, valid: bool):
        from builtin_interfaces.msg import Time

        from ckcm_ros.ros.convert import ns_to_stamp

        if valid:
            return ns_to_stamp(self.now_ns)
        kind = self.rng.randrange(6)
        if kind == 0:
            return ns_to_stamp(
                max(0, self.now_ns - int(self.rng.uniform(0.2, 1e4) * 1e9))
            )  # the past
        if kind == 1:
            return ns_to_stamp(self.now_ns + int(self.rng.uniform(0.2, 1e6) * 1e9))  # the future
        if kind == 2:
            return Time(sec=-self.rng.randrange(1, 2**31), nanosec=0)  # negative
        if kind == 3:
            return Time(
                sec=self.rng.randrange(0, 2**31), nanosec=self.rng.randrange(10**9, 2**32)
            )  # nanosec overflow
        if kind == 4:
            return Time(sec=0, nanosec=0)
        return ns_to_stamp(
            self.now_ns + self.rng.randrange(-2_000_000, 2_000_000)
        )  # jitter around now

    def header(self, valid: bool):
        from std_msgs.msg import Header

        frame = self.frame if valid or self.rng.random() < 0.5 else self.rng.choice(FRAMES_BAD)
        return Header(stamp=self.stamp(valid or self.rng.random() < 0.3), frame_id=frame)

    def quat(self, valid: bool, eta) -> tuple:
        from ckcm_ros.model.geometry import quaternion_from_euler

        q = quaternion_from_euler(np.asarray(eta, dtype=float))
        if valid:
            return tuple(
                q * (1 + self.rng.uniform(-5e-4, 5e-4))
            )  # within the renormalising tolerance
        kind = self.rng.randrange(5)
        if kind == 0:
            return (0.0, 0.0, 0.0, 0.0)
        if kind == 1:
            return tuple(q * self.rng.choice((0.5, 1.01, 2.0, 1e6, -3.0)))
        if kind == 2:
            v = list(q)
            v[self.rng.randrange(4)] = self.rng.choice(BAD_FLOATS)
            return tuple(v)
        if kind == 3:
            return tuple(self.rng.uniform(-1, 1) for _ in range(4))
        return tuple(q)

    def pose(self, valid: bool, spread: float = 0.02):
        from geometry_msgs.msg import Point, Pose, Quaternion

        if valid:
            phi = self.home + np.array(
                [self.rng.uniform(-spread, spread) for _ in range(3)]
                + [self.rng.uniform(-0.05, 0.05) for _ in range(3)]
            )
            pos = phi[:3]
        else:
            phi = self.home + np.array(
                [self.rng.uniform(-0.5, 0.5) for _ in range(3)]
                + [self.rng.uniform(-2, 2) for _ in range(3)]
            )
            pos = [self.f(v, 0.3) for v in phi[:3]]
        q = self.quat(valid or self.rng.random() < 0.5, phi[3:])
        return Pose(
            position=Point(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
            orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        )

    def pose_stamped(self, valid: bool):
        from geometry_msgs.msg import PoseStamped

        return PoseStamped(header=self.header(valid), pose=self.pose(valid))

    def pose_array(self, valid: bool):
        from geometry_msgs.msg import PoseArray

        if valid:
            n = self.rng.randrange(1, 6)
        else:
            n = self.rng.choice((0, 0, 1, 3, 1001, 5000))
        if n > 10:  # oversized: one pose repeated (generating thousands would only cost test time)
            poses = [self.pose(self.rng.random() < 0.7)] * n
        else:
            poses = [self.pose(valid or self.rng.random() < 0.7) for _ in range(n)]
        return PoseArray(header=self.header(valid), poses=poses)

    def setpoint(self, valid: bool):
        from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3
        from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

        def vec(scale: float, good: bool) -> Vector3:
            return Vector3(
                x=self.f(0.0, scale) if not good else self.rng.uniform(-scale, scale),
                y=self.f(0.0, scale) if not good else self.rng.uniform(-scale, scale),
                z=self.f(0.0, scale) if not good else self.rng.uniform(-scale, scale),
            )

        pose = self.pose(valid or self.rng.random() < 0.5, spread=0.005)
        good = valid or self.rng.random() < 0.5
        tr = Transform(
            translation=Vector3(x=pose.position.x, y=pose.position.y, z=pose.position.z),
            rotation=Quaternion(
                x=pose.orientation.x,
                y=pose.orientation.y,
                z=pose.orientation.z,
                w=pose.orientation.w,
            ),
        )
        counts = (1, 1, 1) if valid else tuple(self.rng.choice((0, 1, 1, 2)) for _ in range(3))
        point = MultiDOFJointTrajectoryPoint(
            transforms=[tr] * counts[0],
            velocities=[Twist(linear=vec(0.01, good), angular=vec(0.02, good))] * counts[1],
            accelerations=[Twist(linear=vec(0.1, good), angular=vec(0.2, good))] * counts[2],
        )
        joints = (
            [f"{ARM}/ckcm_payload"]
            if valid or self.rng.random() < 0.5
            else self.rng.choice(([], ["ckcm_payload"], ["a", "b"], [f"{ARM}/ckcm_payload"] * 2))
        )
        npoints = 1 if valid or self.rng.random() < 0.5 else self.rng.choice((0, 2, 50))
        return MultiDOFJointTrajectory(
            header=self.header(valid), joint_names=joints, points=[point] * npoints
        )

    def joint_state(self, valid: bool, lengths: np.ndarray):
        from sensor_msgs.msg import JointState

        names = list(self.names)
        if valid:
            self.rng.shuffle(names)  # any order is allowed
            order = [self.names.index(n) for n in names]
            pos = [float(lengths[i] + self.rng.uniform(-1e-4, 1e-4)) for i in order]
            vel = [self.rng.uniform(-1e-3, 1e-3) for _ in order]
            eff = [self.rng.uniform(0.0, 300.0) for _ in order]
            return JointState(
                header=self.header(True), name=names, position=pos, velocity=vel, effort=eff
            )
        kind = self.rng.randrange(6)
        if kind == 0:
            names = names[: self.rng.randrange(0, 6)]
        elif kind == 1:
            names = names + ["act7"]
        elif kind == 2:
            names = ["act1"] * 6
        elif kind == 3:
            names = [self.rng.choice(("joint1", "", "ACT1", "act01")) for _ in range(6)]

        def field(good: list) -> list:
            r = self.rng.random()
            if r < 0.15:
                return []
            if r < 0.25:
                return [0.0] * self.rng.choice((1, 5, 7, 10_000))
            return [self.f(v, 0.01) for v in good]

        return JointState(
            header=self.header(False),
            name=names,
            position=field(list(lengths)),
            velocity=field([0.0] * 6),
            effort=field([200.0] * 6),
        )


# ---------------------------------------------------------------------------------------- the test
INPUTS = {  # relative topic -> (type, generator name)
    "master/pose": ("geometry_msgs.msg.PoseStamped", "pose_stamped"),
    "goal_pose": ("geometry_msgs.msg.PoseStamped", "pose_stamped"),
    "goal_path": ("geometry_msgs.msg.PoseArray", "pose_array"),
    "platform/pose": ("geometry_msgs.msg.PoseStamped", "pose_stamped"),
    "setpoint": ("trajectory_msgs.msg.MultiDOFJointTrajectory", "setpoint"),
    "actuator/state": ("sensor_msgs.msg.JointState", "joint_state"),
    "actuator/command": ("sensor_msgs.msg.JointState", "joint_state"),
}
OUTPUTS = {
    "setpoint": "trajectory_msgs.msg.MultiDOFJointTrajectory",
    "actuator/command": "sensor_msgs.msg.JointState",
    "actuator/force_terms": "std_msgs.msg.Float64MultiArray",
    "actuator/state": "sensor_msgs.msg.JointState",
    "platform/pose": "geometry_msgs.msg.PoseStamped",
    "platform/markers": "visualization_msgs.msg.MarkerArray",
    "clock": "rosgraph_msgs.msg.Clock",
}
#: outputs that must keep coming after the fuzz (the control loop is running)
LOOP = ("setpoint", "actuator/command", "actuator/state", "platform/pose", "clock")
#: node -> (parameter, invalid value): out of range, non-finite, wrong type, read-only,
#: inconsistent machine
INVALID_PARAMETERS = {
    "kinematics_node": [
        ("mode", "banana"),
        ("teleop_timeout", -1.0),
        ("teleop_timeout", math.nan),
        ("rate", math.inf),
        ("speed_fraction", 2.0),
        ("mode", 3),
        ("ckcm.m", -5.0),
        ("ckcm.l_min", 5.0),
        ("frame_prefix", "right/"),
    ],
    "inverse_dynamics_node": [
        ("kp_linear", -1.0),
        ("kd_angular", math.nan),
        ("feedback", "yes"),
        ("ckcm.g", [0.0, 0.0]),
        ("ckcm.I", [1.0, math.inf, 1.0]),
    ],
    "actuator_sim_node": [
        ("substeps", 0),
        ("dt", 0.01),
        ("lockstep", False),
        ("noise_position", -0.1),
        ("speed_margin", math.nan),
    ],
}


def _type(dotted: str):
    import importlib

    module, name = dotted.rsplit(".", 1)
    return getattr(importlib.import_module(module), name)


def test_fuzz_every_input_of_every_node(ros_env, ros_domain, tmp_path: Path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.serialization import deserialize_message, serialize_message

    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import stamp_to_ns
    from ckcm_ros.tools.client import Probe, StatusLog, set_parameters

    model = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))
    group = ProcessGroup(ros_env, tmp_path / "logs")
    group.start_arm(ARM)
    probe = Probe(ros_domain, "fuzz_probe")
    node = probe.node
    sent: set[bytes] = set()
    received = Counter()
    bad: list[str] = []
    clock = {"ns": 0}
    counters: dict[str, dict[str, int]] = {}

    def on_output(topic: str, cls, raw: bytes) -> None:
        if raw in sent:
            return
        received[topic] += 1
        msg = deserialize_message(raw, cls)
        if topic == "clock":
            clock["ns"] = stamp_to_ns(msg.clock)
        if len(bad) < 20:
            bad.extend(f"/{ARM}/{topic}: {p}" for p in nonfinite_fields(msg))

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name.startswith(f"/{ARM}/"):
                received[f"diagnostics {s.name}"] += 1
                counters[s.name] = {
                    kv.key: int(kv.value)
                    for kv in s.values
                    if kv.key.startswith(("rejected/", "errors/")) and kv.value.isdigit()
                }

    try:
        for topic, dotted in OUTPUTS.items():
            cls = _type(dotted)
            profile = qos.MARKERS if topic == "platform/markers" else qos.CONTROL
            node.create_subscription(
                cls,
                f"/{ARM}/{topic}",
                lambda raw, t=topic, c=cls: on_output(t, c, raw),
                profile,
                raw=True,
            )
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, qos.DIAGNOSTICS)
        for n in NODES:  # status events carry no floats, but check them too
            node.create_subscription(
                DiagnosticStatus,
                f"/{ARM}/{n}/status",
                lambda m: bad.extend(nonfinite_fields(m)),
                qos.STATUS,
            )
        status = StatusLog(node, [f"/{ARM}/kinematics_node"])
        assert probe.spin_until(
            lambda: status.find(f"/{ARM}/kinematics_node", Event.INITIALISED), 60.0
        ), [c.log_tail() for c in group.children]

        pubs = {
            t: node.create_publisher(
                _type(d),
                f"/{ARM}/{t}",
                qos.INPUT if t in ("master/pose", "goal_pose", "goal_path") else qos.CONTROL,
            )
            for t, (d, _) in INPUTS.items()
        }
        assert probe.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 20.0
        )

        # invalid parameter values: refused with a reason, nothing changes
        for target, params in INVALID_PARAMETERS.items():
            for name, value in params:
                ((ok, reason),) = set_parameters(node, f"/{ARM}/{target}", {name: value})
                assert not ok and reason, f"/{ARM}/{target}: {name} := {value!r} accepted"

        fuzz = Fuzzer(seed=1234, model=model)
        lengths = model.inverse_kinematics(model.home_pose())
        modes = [Mode.TELEOP, Mode.AUTONOMOUS, Mode.HOLD]
        sent_per_topic = Counter()
        t_start = time.monotonic()
        for i in range(TOTAL):
            topic = list(INPUTS)[i % len(INPUTS)] if i < 7 * 50 else fuzz.rng.choice(list(INPUTS))
            fuzz.now_ns = clock["ns"]
            valid = fuzz.rng.random() < VALID_SHARE
            gen = getattr(fuzz, INPUTS[topic][1])
            msg = gen(valid, lengths) if INPUTS[topic][1] == "joint_state" else gen(valid)
            raw = serialize_message(msg)
            sent.add(raw)
            pubs[topic].publish(raw)
            sent_per_topic[topic] += 1
            if i % 1500 == 750:
                ((ok, reason),) = set_parameters(
                    node, f"/{ARM}/kinematics_node", {"mode": modes[(i // 1500) % 3]}
                )
                assert ok, reason
            ahead = (i + 1) / RATE - (time.monotonic() - t_start)
            if ahead > 0 or i % 25 == 0:
                probe.spin_for(max(ahead, 0.0))
            if i % 25 == 0:
                dead = group.dead()
                assert not dead, (
                    f"{[c.name for c in dead]} died after {i} fuzz messages:\n"
                    + "\n".join(c.log_tail(40) for c in dead)
                )
        fuzz_seconds = time.monotonic() - t_start
        assert sum(sent_per_topic.values()) >= 10_000

        # after the fuzz: back to a valid state, the loop must keep running and every node keep
        # reporting
        set_parameters(node, f"/{ARM}/kinematics_node", {"mode": Mode.HOLD})
        probe.spin_for(1.0)
        before = Counter(received)
        watched = [*LOOP, *(f"diagnostics /{ARM}/{n}" for n in NODES)]
        probe.spin_until(lambda: all(received[t] > before[t] for t in watched), 30.0)
        stalled = [t for t in watched if received[t] <= before[t]]
        assert not stalled, (
            f"no longer published after the fuzz: {stalled} (counts {dict(received)})"
        )
        assert not group.dead(), [c.name for c in group.dead()]
        assert not bad, f"non-finite floats published: {bad}"

        # every input's rejections were counted, nothing raised unexpectedly
        owner = {
            "master/pose": "kinematics_node",
            "goal_pose": "kinematics_node",
            "goal_path": "kinematics_node",
            "platform/pose": "kinematics_node",
            "setpoint": "inverse_dynamics_node",
            "actuator/state": "inverse_dynamics_node",
            "actuator/command": "actuator_sim_node",
        }
        for topic, n in owner.items():
            c = counters.get(f"/{ARM}/{n}", {})
            assert c.get(f"rejected/{topic}", 0) > 0, (
                f"/{ARM}/{n} counted no rejected {topic}: {c}"
            )
        errors = {
            n: {k: v for k, v in c.items() if k.startswith("errors/") and v}
            for n, c in counters.items()
        }
        assert not any(errors.values()), f"unexpected exceptions while handling input: {errors}"
        print(
            f"fuzz: {sum(sent_per_topic.values())} messages in {fuzz_seconds:.1f} s "
            f"{dict(sent_per_topic)}; "
            f"received {dict(received)}; counters {counters}"
        )
    finally:
        probe.close()
        codes = group.stop()
    failed = "\n".join(c.log_tail(40) for c in group.children if codes[c.name] != 0)
    assert all(v == 0 for v in codes.values()), f"exit codes after SIGINT: {codes}\n{failed}"
