"""The three nodes as real processes in lockstep.

Tracking accuracy, traded-control modes, faults, shutdown.

Each test starts kinematics_node, inverse_dynamics_node and actuator_sim_node as separate processes
(the console scripts, as ``ros2 run`` would) on the test's own ROS domain and watches them from an
rclpy probe.
"""

import signal
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model.trajectory import EllipseTrajectory
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event, Mode

from .harness import CONFIG, Arm, Probe, events, finite_msg, stamp

MODEL = CkcmModel(CkcmParams.from_yaml(CONFIG / "ckcm_params.yaml"))
P = MODEL.params
KIN, IDN, SIM = "/kinematics_node", "/inverse_dynamics_node", "/actuator_sim_node"


@pytest.fixture
def rig(ros_domain, ros_env, request):
    """(probe, start) where start(**node_args) launches the arm.

    The arm is launched once the probe watches every topic.
    """
    probe = Probe(ros_domain)
    box = {
        name: probe.watch(f"{name}/status", DiagnosticStatus, qos.STATUS)
        for name in (KIN, IDN, SIM)
    }
    for topic, mtype in (
        ("setpoint", MultiDOFJointTrajectory),
        ("actuator/command", JointState),
        ("actuator/state", JointState),
        ("platform/pose", PoseStamped),
        ("/clock", Clock),
        ("actuator/force_terms", Float64MultiArray),
    ):
        box[topic] = probe.watch(topic, mtype)
    arms = []
    logdir = Path(
        tempfile.mkdtemp(prefix=f"ckcm-{request.node.name[:40]}-")
    )  # survives other pytest runs

    def start(**kw) -> Arm:
        arm = Arm(ros_env, logdir, **kw)
        arms.append(arm)
        loop = (
            "actuator/command",
            "actuator/state",
            "setpoint",
            "platform/pose",
        )  # the probe hears all
        probe.wait_for(lambda: all(len(box[t]) > 5 for t in loop), 60, "the loop to run")
        return arm

    probe.box = box
    yield probe, start
    try:
        for arm in arms:
            arm.assert_clean_exit()
    finally:
        probe.close()


def by_stamp(box) -> dict:
    return {stamp(m): m for _, m in list(box)}


def setpoint_arrays(box):
    out = []
    for _, m in list(box):
        t, phi, phid, phidd = cv.setpoint_from_msg(m, "ckcm_base", "ckcm_payload")
        out.append((t, phi, phid, phidd))
    return out


def sim_now(probe) -> int:
    return stamp_clock(probe.box["/clock"][-1][1])


def stamp_clock(msg) -> int:
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


def reached_and_received(probe, timeout: float, what: str) -> None:
    """Wait for ``reached``, then for the probe to hold the final setpoint and its stamp's pose.

    ``~/status`` and the control topics reach the probe on different subscriptions: on a loaded
    machine ``reached`` can arrive before the last setpoints do. The final setpoint is at rest
    (every setpoint of the move before it has a velocity).
    """
    probe.wait_for(lambda: events(probe.box[KIN], Event.REACHED), timeout, what)

    def final_received() -> bool:
        if not probe.box["setpoint"]:
            return False
        t, _, phid, _ = cv.setpoint_from_msg(
            probe.box["setpoint"][-1][1], "ckcm_base", "ckcm_payload"
        )
        return not np.any(phid) and any(stamp(m) == t for _, m in list(probe.box["platform/pose"]))

    probe.wait_for(final_received, 60, f"{what}: the final setpoint and its pose")


def set_mode(probe, mode):
    res = probe.set_parameters(KIN, {"mode": mode})
    assert res[0].successful, res[0].reason


#: the share of steps whose setpoint or command the probe may miss (see `assert_one_per_step`)
PROBE_LOSS = 0.01


def assert_one_per_step(probe):
    """Lockstep: one setpoint and one command per simulation step.

    With the same stamps as the states. The probe, one rclpy executor on six 1 kHz topics, can
    miss a few on a loaded machine (a datagram dropped while it lagged, and resent too late for
    the publisher's 1000 kept messages); a fresh-clone run lost a command and setpoint burst of
    about 20 ms that way. So up to PROBE_LOSS of the steps may lack theirs in the probe's view;
    a node that skipped steps (every other one, say) fails, and no step has two.
    """
    states = [stamp(m) for _, m in list(probe.box["actuator/state"])]
    cmds = [stamp(m) for _, m in list(probe.box["actuator/command"])]
    sps = [stamp(m) for _, m in list(probe.box["setpoint"])]
    # (step 0 is repeated until the loop has started, and its answers with it)
    sps, cmds = [t for t in sps if t > 0], [t for t in cmds if t > 0]
    assert len(sps) == len(set(sps)), "two setpoints for one step"
    assert len(cmds) == len(set(cmds)), "two commands for one step"
    # (the probe discovers each publisher on its own time: compare from when it hears all three)
    t0 = max(min(states), min(cmds), min(sps))
    steps = [t for t in states[:-2] if t >= t0]
    assert len(steps) > 100
    missing = sorted(set(steps) - (set(cmds) & set(sps)))
    assert len(missing) <= PROBE_LOSS * len(steps), (
        f"{len(missing)} of {len(steps)} steps without a setpoint or command in the probe's "
        f"view: {missing[:20]}"
    )
    # step 0 is re-published until the first command arrives; after that every step once, 1 ms
    # apart
    assert np.all(np.diff([t for t in states if t > 0]) == 1_000_000)


@pytest.mark.parametrize("composed", [False, True], ids=["separate", "composed"])
def test_ellipse_tracking_lockstep(rig, composed):
    """The paper's ellipse at Vmax = 0.17 m/s, nominal model, lockstep.

    RMS setpoint-vs-measured <= 1 um, with the nodes as separate processes and composed in one (the
    control path handed over in-process).
    """
    probe, start = rig
    ellipse = EllipseTrajectory(MODEL, 0.17)
    first = ellipse.sample(np.array(0.0))[0]
    start(
        sim=["-p", "initial_pose:=[" + ",".join(repr(float(v)) for v in first) + "]"],
        composed=composed,
    )
    set_mode(probe, Mode.AUTONOMOUS)
    reply = probe.call_trigger(f"{KIN}/run_ellipse")
    assert reply.success, reply.message
    reached_and_received(probe, 240, "the ellipse to be reached")
    poses = by_stamp(probe.box["platform/pose"])
    sp = setpoint_arrays(probe.box["setpoint"])
    err, orient, speeds, stamps = [], [], [], []
    for t, phi, phid, _ in sp:
        if t in poses:
            measured = cv.pose_from_msg(poses[t].pose)
            err.append(np.linalg.norm(phi[:3] - measured[:3]))
            orient.append(np.max(np.abs(phi[3:] - measured[3:])))
            speeds.append(np.max(np.abs(MODEL.actuator_velocities(phi, phid))))
            stamps.append(t)
    # the ellipse was really run: the moving steps the probe holds span its duration. (Not their
    # count: on a loaded machine the probe, one rclpy executor on six 1 kHz topics, falls more than
    # the publishers' 1000 kept messages behind and misses some; the nodes do not.)
    moving = np.array(stamps)[np.array(speeds) > 1e-6]
    assert len(moving) > 500
    assert (moving.max() - moving.min()) * 1e-9 > 0.9 * ellipse.duration
    rms = float(np.sqrt(np.mean(np.square(err))))
    print(
        f"ellipse lockstep: {len(err)} steps, RMS {rms * 1e6:.4f} um, "
        f"peak {max(err) * 1e6:.4f} um, "
        f"orientation peak {max(orient):.3g} rad, peak actuator speed {max(speeds):.4f} m/s"
    )
    assert rms <= 1e-6 and max(err) <= 3e-6 and max(orient) < 1e-5
    assert max(speeds) <= 0.17 * (1 + 1e-3)
    assert_one_per_step(probe)
    for name in ("setpoint", "actuator/command", "actuator/state"):
        assert all(finite_msg(m) for _, m in list(probe.box[name]))
    # (a lockstep timeout would only mean a process was starved for 2 s on a loaded machine; the
    # step then uses the previous command, which the figures above already include)
    print(f"lockstep timeouts: {len(events(probe.box[SIM], Event.LOCKSTEP_TIMEOUT))}")
    # force terms: the feedforward of eq 45 at the setpoint, which the command matches when
    # tracking is exact
    terms = [cv.force_terms_from_msg(m) for _, m in list(probe.box["actuator/force_terms"])]
    assert len(terms) > 1000
    assert np.allclose(
        [f["total"] for f in terms], [f["inertial"] + f["velocity"] + f["gravity"] for f in terms]
    )
    # The command is eq 45 evaluated for the middle of its zero-order-hold step, with the
    # acceleration the setpoint holds over that step; when tracking is exact the measured state is
    # the setpoint's, so the command must equal the model's forces (in this process) at the
    # setpoint's mid-step state.
    cmd = by_stamp(probe.box["actuator/command"])
    ks = [(t, phi, phid, phidd) for t, phi, phid, phidd in sp if t > 0 and t in cmd][::10]
    h = 0.5e-3
    phi_m = np.array([phi + phid * h + 0.5 * a * h * h for _, phi, phid, a in ks])
    phid_m = np.array([phid + a * h for _, _, phid, a in ks])
    ff = MODEL.actuator_forces(phi_m, phid_m, np.array([a for *_, a in ks])).total
    dev = np.abs(ff - np.array([cmd[t].effort for t, *_ in ks]))
    print(f"|command - eq 45 at the mid-step setpoint| max {dev.max():.3g} N over {len(ks)} steps")
    assert len(ks) > 100 and dev.max() < 0.01  # newtons, out of hundreds
    assert (
        np.max(np.abs([f["velocity"] for f in terms])) > 0.01
    )  # eq 45 keeps the velocity products


def _velocity_steps(sp, t_from, t_to):
    """Max actuator-space acceleration implied by consecutive setpoint velocities.

    Between two stamps.
    """
    sel = [
        (t, phi, phid) for t, phi, phid, _ in sp if t_from <= t <= t_to and t > 0
    ]  # step 0 repeats
    acc = [
        np.max(np.abs(MODEL.jacobian(p1) @ (v1 - v0))) / ((t1 - t0) * 1e-9)
        for (t0, _, v0), (t1, p1, v1) in zip(sel, sel[1:], strict=False)
    ]
    return max(acc) if acc else 0.0


def test_modes_transitions_and_teleop(rig):
    """The traded-control modes.

    Hold ignores goals, autonomous runs them, a switch mid-motion brakes smoothly, teleop follows
    the master and stops smoothly (reported) when its stream goes stale.
    """
    probe, start = rig
    start()
    home = MODEL.home_pose()
    goal = home + np.array([0.04, 0.0, 0.03, 0.0, 0.0, 0.1])
    probe.publish("goal_pose", cv.pose_stamped_to_msg(0, "ckcm_base", goal))
    probe.wait_for(lambda: events(probe.box[KIN], Event.GOAL), 20, "goal accepted")
    time.sleep(0.5)
    last = setpoint_arrays(probe.box["setpoint"])[-1]
    assert np.allclose(last[1], home, atol=1e-12)  # hold: no motion

    set_mode(probe, Mode.AUTONOMOUS)
    probe.wait_for(
        lambda: np.max(np.abs(setpoint_arrays(probe.box["setpoint"])[-1][2])) > 0.02,
        60,
        "the move to get going",
    )
    t_switch = setpoint_arrays(probe.box["setpoint"])[-1][0]
    set_mode(probe, Mode.HOLD)  # mid-motion
    probe.wait_for(
        lambda: np.max(np.abs(setpoint_arrays(probe.box["setpoint"])[-1][2])) < 1e-12,
        60,
        "the platform to stop in hold",
    )
    sp = setpoint_arrays(probe.box["setpoint"])
    assert _velocity_steps(sp, t_switch - 10**8, sp[-1][0]) <= P.a_max * 1.01
    stopped_at = sp[-1][1]
    assert not np.allclose(stopped_at, goal, atol=1e-3)  # it stopped on the way

    set_mode(probe, Mode.AUTONOMOUS)  # resumes from where it stopped
    reached_and_received(probe, 120, "goal reached")
    sp = setpoint_arrays(probe.box["setpoint"])
    assert np.allclose(sp[-1][1], goal, atol=1e-9)
    assert _velocity_steps(sp, sp[0][0], sp[-1][0]) <= P.a_max * 1.01
    assert (
        max(np.max(np.abs(MODEL.actuator_velocities(phi, v))) for _, phi, v, _ in sp)
        <= P.v_max * 1.001
    )
    measured = cv.pose_from_msg(by_stamp(probe.box["platform/pose"])[sp[-1][0]].pose)
    assert np.allclose(measured, goal, atol=1e-6)

    # teleop: a master arm 2 cm away, streamed with the simulation's clock
    set_mode(probe, Mode.TELEOP)
    master = goal + np.array([-0.02, 0.01, 0.0, 0.0, 0.05, 0.0])
    probe.publisher("master/pose", PoseStamped)
    probe.wait_subscribers("master/pose")
    t_end = time.monotonic() + 60
    sent = set()
    while time.monotonic() < t_end:
        t_master = sim_now(probe)
        sent.add(t_master)
        probe.publish("master/pose", cv.pose_stamped_to_msg(t_master, "ckcm_base", master))
        if np.allclose(setpoint_arrays(probe.box["setpoint"])[-1][1], master, atol=1e-6):
            break
        time.sleep(0.005)
    assert events(probe.box[KIN], Event.RESUMED), "teleop never followed the master"
    sp = setpoint_arrays(probe.box["setpoint"])
    assert np.allclose(sp[-1][1], master, atol=1e-6)
    # each teleop setpoint names the master sample it followed: stamp - time_from_start
    ages = [
        (stamp(m), m.points[0].time_from_start.sec * 10**9 + m.points[0].time_from_start.nanosec)
        for _, m in list(probe.box["setpoint"])
    ]
    ages = [(t, a) for t, a in ages if a > 0]
    assert len(ages) > 10 and all(t - a in sent for t, a in ages)

    # now move the master and drop the stream mid-motion: smooth stop, reported
    master2 = master + np.array([0.0, -0.04, 0.0, 0.0, 0.0, 0.0])
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        probe.publish("master/pose", cv.pose_stamped_to_msg(sim_now(probe), "ckcm_base", master2))
        if np.max(np.abs(setpoint_arrays(probe.box["setpoint"])[-1][2])) > 0.05:
            break
        time.sleep(0.005)
    t_drop = setpoint_arrays(probe.box["setpoint"])[-1][0]
    probe.wait_for(lambda: events(probe.box[KIN], Event.STALE), 60, "stale master reported")
    probe.wait_for(
        lambda: np.max(np.abs(setpoint_arrays(probe.box["setpoint"])[-1][2])) < 1e-12,
        60,
        "the teleop stop",
    )
    sp = setpoint_arrays(probe.box["setpoint"])
    assert _velocity_steps(sp, t_drop - 10**8, sp[-1][0]) <= P.a_max * 1.01
    assert not np.allclose(sp[-1][1], master2, atol=1e-3)  # stopped before the target
    modes = [e["mode"] for e in events(probe.box[KIN], Event.MODE)]
    assert modes[-4:] == [Mode.AUTONOMOUS, Mode.HOLD, Mode.AUTONOMOUS, Mode.TELEOP]
    assert_one_per_step(probe)


def test_stale_actuator_state_hold_and_resume(rig):
    """SIGSTOP the simulation.

    Inverse dynamics reports, holds gravity compensation at the last measured pose; SIGCONT: it
    resumes and the command does not jump.
    """
    probe, start = rig
    arm = start()
    set_mode(probe, Mode.AUTONOMOUS)
    goal = MODEL.home_pose() + np.array([0.0, 0.03, 0.0, 0.0, 0.0, 0.0])
    probe.publish("goal_pose", cv.pose_stamped_to_msg(0, "ckcm_base", goal))
    probe.wait_for(
        lambda: np.max(np.abs(setpoint_arrays(probe.box["setpoint"])[-1][2])) > 0.01, 60, "motion"
    )
    assert not events(probe.box[IDN], Event.STALE)
    arm["actuator_sim_node"].pause()
    try:
        # paused between its state and its pose, the simulation leaves a state without its
        # setpoint, which is reported first (input "setpoint"): wait for the state's own report
        stale = probe.wait_for(
            lambda: [
                e for e in events(probe.box[IDN], Event.STALE) if e["input"] == "actuator/state"
            ],
            20,
            "stale state reported",
        )
        assert stale[0]["level"] == DiagnosticStatus.ERROR
        time.sleep(0.3)
        hold = probe.box["actuator/command"][-1][1]
        # the hold carries the stamp of the state it holds: the simulation's last, or the one
        # before if the stop came between its sends of the last state to the probe and to the node
        states = [m for _, m in list(probe.box["actuator/state"])]
        last_state = by_stamp(probe.box["actuator/state"])[stamp(hold)]
        assert stamp(last_state) in [stamp(m) for m in states[-2:]]
    finally:
        arm["actuator_sim_node"].resume()
    # the hold command: measured lengths, zero rate, forces that keep the measured pose at rest
    _, d = cv.joint_state_from_msg(last_state)
    phi = MODEL.forward_kinematics(d["position"], guess=MODEL.home_pose())
    assert np.allclose(hold.position, d["position"], atol=1e-12) and np.allclose(
        hold.velocity, 0.0
    )
    assert np.max(np.abs(MODEL.forward_dynamics(phi, np.zeros(6), np.array(hold.effort)))) < 1e-9
    probe.wait_for(lambda: events(probe.box[IDN], Event.RESUMED), 30, "resume reported")
    reached_and_received(probe, 120, "goal reached after the fault")
    # the control commands: one per step. The hold commands (zero rate, gravity compensation only)
    # repeat the stamp of the last state and can even be the first command seen for it; the hold is
    # meant to differ from control by the inertial term, so the jump check compares control
    # commands only.
    cmds, seen = [], set()
    for _, m in list(probe.box["actuator/command"]):
        if stamp(m) not in seen and not np.array_equal(m.effort, hold.effort):
            seen.add(stamp(m))
            cmds.append(m)
    n_cmd = next(i for i, m in enumerate(cmds) if stamp(m) >= stamp(hold))
    efforts = np.array([m.effort for m in cmds])
    jumps = np.max(np.abs(np.diff(efforts, axis=0)), axis=1)
    around = jumps[max(0, n_cmd - 20) : n_cmd + 20]
    typical = np.median(jumps[jumps > 0]) if np.any(jumps > 0) else 0.0
    print(f"force step around the fault {around.max():.4g} N, typical {typical:.4g} N")
    assert around.max() < 5.0  # newtons: no jump on resume
    sp = setpoint_arrays(probe.box["setpoint"])
    measured = cv.pose_from_msg(by_stamp(probe.box["platform/pose"])[sp[-1][0]].pose)
    assert np.allclose(measured, goal, atol=1e-6)

    # now the simulation dies for good: reported again, the other nodes keep running and exit
    # cleanly
    sim = arm.procs.pop("actuator_sim_node")
    assert sim.stop(signal.SIGKILL) == -signal.SIGKILL
    probe.wait_for(
        lambda: len(events(probe.box[IDN], Event.STALE)) == 2, 20, "the dead simulation reported"
    )
    n = len(probe.box["actuator/command"])
    probe.wait_for(
        lambda: len(probe.box["actuator/command"]) > n + 5, 10, "the hold command repeated"
    )
    hold = probe.box["actuator/command"][-1][1]
    assert np.allclose(hold.velocity, 0.0) and finite_msg(hold)


def test_sigterm_is_a_clean_exit(rig):
    probe, start = rig
    arm = start()
    for name in ("kinematics_node", "inverse_dynamics_node", "actuator_sim_node"):
        assert arm[name].stop(signal.SIGTERM) == 0, arm[name].text()[-2000:]
        assert "Traceback" not in arm[name].text()


def _run_states(start, probe, sim_args, until_ns: int = 0, heard_ns: int = 1_500_000_000):
    """Run an arm until its states reach ``until_ns``; returns {stamp: state}.

    Until, too, the probe has heard ``heard_ns`` of them (it discovers the publisher on its own
    time, while the loop may already run).
    """
    arm = start(sim=sim_args)
    box = probe.box["actuator/state"]

    def done() -> bool:
        stamps = [stamp(m) for _, m in list(box)]
        return (
            bool(stamps)
            and stamps[-1] >= until_ns
            and stamps[-1] - min(t for t in stamps if t > 0) >= heard_ns
        )

    probe.wait_for(done, 180, "simulated time to pass")
    out = {stamp(m): (tuple(m.position), tuple(m.velocity), tuple(m.effort)) for _, m in list(box)}
    assert arm.stop() == {name: 0 for name in arm.procs}
    for b in probe.box.values():
        b.clear()
    return out


def test_lockstep_runs_repeat_bit_for_bit(rig):
    """Seeded sensor noise and a 10 % heavier plant than the controller's model.

    Two lockstep runs give identical measured states at every step (the chain does not depend on
    transport timing).
    """
    probe, start = rig
    args = [
        "-p",
        "noise_position:=1e-6",
        "-p",
        "noise_velocity:=1e-5",
        "-p",
        "noise_seed:=7",
        "-p",
        "plant_mass_scale:=1.1",
    ]
    first = _run_states(start, probe, args)
    second = _run_states(start, probe, args, until_ns=max(first))
    common = sorted(set(first) & set(second))
    assert len(common) > 300
    assert all(first[t] == second[t] for t in common)
    lengths = np.array([first[t][0] for t in common])
    assert np.ptp(lengths, axis=0).max() > 1e-7  # the mismatch and the noise did move things


@pytest.mark.timing
@pytest.mark.parametrize("composed", [False, True], ids=["separate", "composed"])
def test_free_running_mode_tracks(rig, composed):
    """lockstep:=false.

    The simulation steps on a wall timer (here at 0.2 x real time, which this machine sustains)
    with the newest command; the loop still closes and reaches the goal. Marked ``timing``: beside
    two busy loops and another test, the separate processes fell behind (5.2 mm peak).
    """
    probe, start = rig
    start(sim=["-p", "lockstep:=false", "-p", "realtime_factor:=0.2"], composed=composed)
    set_mode(probe, Mode.AUTONOMOUS)
    goal = MODEL.home_pose() + np.array([0.02, 0.0, 0.01, 0.0, 0.0, 0.0])
    probe.publish("goal_pose", cv.pose_stamped_to_msg(0, "ckcm_base", goal))
    reached_and_received(probe, 120, "goal reached")
    poses = by_stamp(probe.box["platform/pose"])
    sp = setpoint_arrays(probe.box["setpoint"])
    err = [
        np.linalg.norm(phi[:3] - cv.pose_from_msg(poses[t].pose)[:3])
        for t, phi, _, _ in sp
        if t in poses
    ]
    print(
        f"free-running: {len(err)} steps, RMS {np.sqrt(np.mean(np.square(err))) * 1e6:.2f} um, "
        f"peak {max(err) * 1e6:.2f} um"
    )
    assert max(err) < 1e-3
    assert np.allclose(cv.pose_from_msg(probe.box["platform/pose"][-1][1].pose), goal, atol=1e-4)
    for name in ("setpoint", "actuator/command", "actuator/state"):
        assert all(finite_msg(m) for _, m in list(probe.box[name]))
