"""The fault boundary of the nodes (issue 9), on real rclpy nodes of the test process.

Each node is built in its own rclpy context and its callbacks are called with real messages (as the
executor would call them): a fault inside a timer is reported and the node keeps running;
implausible states, commands and stamps are refused and counted; run-time parameter abuse is
refused with a reason; a clock jump ends the plan; rejections quote bounded text; a huge goal_path
is refused from its header.
"""

import time

import numpy as np
import pytest
from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from ckcm_ros.model import CkcmModel
from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
from ckcm_ros.nodes.kinematics import KinematicsNode
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros.parameters import ConfigError

MODEL = CkcmModel()
HOME = MODEL.home_pose()
MS = 1_000_000
ZERO6 = np.zeros(6)  # the default velocity of _state and _setpoint (at rest)


@pytest.fixture
def make(context):
    nodes = []

    def build(cls, *args):
        node = cls(context=context, cli_args=["--ros-args", *args])
        nodes.append(node)
        return node

    yield build
    for node in nodes:
        node.destroy_node()


def _state(t, phi, phid=ZERO6):
    return cv.joint_state_to_msg(
        t, MODEL.inverse_kinematics(phi), MODEL.actuator_velocities(phi, phid), np.zeros(6)
    )


def _setpoint(t, phi, phid=ZERO6):
    return cv.setpoint_to_msg(t, "ckcm_base", "ckcm_payload", phi, phid, np.zeros(6))


def _last_event(node):
    return node.report.last_message


# -- the fault boundary ---------------------------------------------------------------------------
def test_fault_in_a_timer_is_reported_and_the_node_holds(make, monkeypatch):
    """A LinAlgError (a ValueError) in the watchdog timer used to end the node with status 2."""
    node = make(InverseDynamicsNode, "-p", "state_timeout:=0.005", "-p", "use_sim_time:=true")
    node.on_setpoint(_setpoint(0, HOME))
    node.on_state(_state(0, HOME))
    assert node.last_cmd is not None
    node.last_state_wall -= 10**9  # the state stream went silent a second ago

    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(node.model, "actuator_forces", singular)
    node.watchdog()  # does not raise
    assert node.report.counters["errors/watchdog"] == 1
    monkeypatch.undo()
    node.watchdog()  # the hold command goes out again
    assert node.stale and node.report.counters["errors/watchdog"] == 1


def test_service_fault_is_a_failed_response(make, monkeypatch):
    node = make(KinematicsNode)
    from std_srvs.srv import Trigger

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr("ckcm_ros.nodes.kinematics.EllipseTrajectory", broken)
    response = node.on_run_ellipse(Trigger.Request(), Trigger.Response())
    assert response.success is False and "LinAlgError" in response.message


# -- plausibility ---------------------------------------------------------------------------------
def test_implausible_states_are_refused_and_counted(make):
    node = make(InverseDynamicsNode, "-p", "use_sim_time:=true")  # clock at 0: not started
    node.on_setpoint(_setpoint(0, HOME))
    node.on_state(_state(0, HOME))
    jump = cv.joint_state_to_msg(
        MS,
        MODEL.inverse_kinematics(HOME) + np.array([0.05, 0, 0, 0, 0, 0]),
        np.zeros(6),
        np.zeros(6),
    )
    before = node.last_cmd
    node.on_state(jump)  # one actuator 5 cm off within 1 ms
    assert node.report.counters["implausible/actuator/state"] == 1
    assert node.measured.t_ns == 0 and node.last_cmd is before
    far = _state(5000 * 10**9, HOME)  # a clock running: the node's wall clock
    node2 = make(InverseDynamicsNode)
    node2.on_state(far)
    assert node2.report.counters["implausible/actuator/state"] == 1 and node2.measured is None
    near = _state(node2.get_clock().now().nanoseconds, HOME)
    node2.on_state(near)
    assert node2.measured is not None


def test_absurd_command_is_not_saturation(make):
    sim = make(ActuatorSimNode)
    lengths = MODEL.inverse_kinematics(HOME)
    cmd = cv.joint_state_to_msg(sim.t_ns, lengths, np.zeros(6), np.full(6, 1e308))
    sim.on_command(cmd)
    assert sim.report.counters["implausible/actuator/command"] == 1
    assert sim.latest_cmd is None and sim.t_ns == 0  # not taken, time did not advance


def test_pose_stamped_far_ahead_does_not_finish_a_goal(make):
    kin = make(KinematicsNode, "-p", "mode:=autonomous")
    now = kin.get_clock().now().nanoseconds
    kin.on_platform_pose(cv.pose_stamped_to_msg(now, "ckcm_base", HOME))
    kin.on_goal_pose(cv.pose_stamped_to_msg(0, "ckcm_base", HOME + [0.02, 0, 0, 0, 0, 0]))
    kin.on_platform_pose(cv.pose_stamped_to_msg(now + 10**12, "ckcm_base", HOME))
    assert kin.report.counters["implausible/platform/pose"] == 1
    assert not kin.plan.done


def test_a_late_setpoint_does_not_step_the_commanded_force(make):
    """Free-running: a state's setpoint is late, and the next state comes before it.

    The node answers that state without waiting, from the latest setpoint extrapolated two periods
    on. The move accelerates at 1.8 m/s^2 along base y. Ending the setpoint's acceleration after
    its period at once stepped the commanded force by the whole inertial term, twice (out and
    back); ended at j_max (over about 60 ms here), each step stays within 5 % of that term.
    """
    node = make(InverseDynamicsNode, "-p", "use_sim_time:=true")
    acc = np.array([0.0, 1.8, 0.0, 0.0, 0.0, 0.0])

    def motion(k):
        x = k * 1e-3
        return HOME + 0.5 * acc * x * x, acc * x

    def setpoint(k):
        phi, phid = motion(k)
        return cv.setpoint_to_msg(k * MS, "ckcm_base", "ckcm_payload", phi, phid, acc)

    def answer():
        t, d = node.joints_wire.decode(node.last_cmd[1])
        return t, d["effort"]

    answers = []
    for k in range(30):
        node.on_setpoint(setpoint(k))
        node.on_state(_state(k * MS, *motion(k)))
        answers.append(answer())
    node.on_state(_state(30 * MS, *motion(30)))  # its setpoint is late: the node waits
    assert answer()[0] == 29 * MS
    node.on_state(_state(31 * MS, *motion(31)))  # the next state comes first: answered at once
    assert node.report.counters["missed_cycles"] == 1
    answers.append(answer())
    for k in (30, 31, 32):  # the late setpoints arrive, then the next state
        node.on_setpoint(setpoint(k))
    node.on_state(_state(32 * MS, *motion(32)))
    answers.append(answer())
    assert [t for t, _ in answers] == [k * MS for k in [*range(30), 31, 32]]
    steps = np.abs(np.diff([e for _, e in answers], axis=0)).max(axis=1)
    phi, phid = motion(29)
    inertial = (
        MODEL.actuator_forces(phi, phid, acc).total - MODEL.actuator_forces(phi, phid, ZERO6).total
    )
    assert steps[-2:].max() <= 0.05 * np.abs(inertial).max(), (steps[-2:], inertial)


def test_once_the_states_go_on_without_an_answer_each_state_is_answered_at_once(make):
    """Lockstep waits for each state's setpoint; once a state comes first, the node never waits.

    Free-running, a setpoint one step late would cost its step: after the first missed cycle
    each state is answered when it arrives, from the latest setpoint extrapolated to its stamp
    (exact for this uniform motion), with the command that the exact setpoint gives. A restart
    (the states go back in time) waits again.
    """
    vel = np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0])

    def phi(k):
        return HOME + vel * k * 1e-3

    def setpoint(k):
        return cv.setpoint_to_msg(k * MS, "ckcm_base", "ckcm_payload", phi(k), vel, ZERO6)

    def answer(node):
        t, d = node.joints_wire.decode(node.last_cmd[1])
        return t, np.concatenate([d["position"], d["velocity"], d["effort"]])

    node = make(InverseDynamicsNode, "-p", "use_sim_time:=true")
    exact = make(InverseDynamicsNode, "-p", "use_sim_time:=true")  # every setpoint in time
    for k in range(8):
        exact.on_setpoint(setpoint(k))
        exact.on_state(_state(k * MS, phi(k), vel))
    for k in range(3):
        node.on_setpoint(setpoint(k))
        node.on_state(_state(k * MS, phi(k), vel))
    node.on_state(_state(3 * MS, phi(3), vel))  # its setpoint is late: the node waits
    assert answer(node)[0] == 2 * MS
    node.on_state(_state(4 * MS, phi(4), vel))  # the next state came first: answered at once
    assert answer(node)[0] == 4 * MS and node.report.counters["missed_cycles"] == 1
    for k in (5, 6, 7):  # the setpoints stay a step late: every state answered at once
        node.on_state(_state(k * MS, phi(k), vel))
        assert answer(node)[0] == k * MS
        node.on_setpoint(setpoint(k))
    assert node.report.counters["missed_cycles"] == 1
    assert np.allclose(answer(node)[1], answer(exact)[1], rtol=0, atol=1e-9)
    for k in (1, 2):  # a restart: the states go back in time
        node.on_state(_state(k * MS, phi(k), vel))
        node.on_setpoint(setpoint(k))
    node.on_state(_state(3 * MS, phi(3), vel))  # its setpoint is late: waited for again
    assert answer(node)[0] == 2 * MS


# -- parameters -----------------------------------------------------------------------------------
def test_integer_for_a_double_at_start_up_and_at_run_time(make):
    node = make(InverseDynamicsNode, "-p", "kp_linear:=100", "-p", "kd_linear:=20")
    assert node.cfg["kp_linear"] == 100.0 and node.get_parameter("kp_linear").value == 100.0
    result = node.set_parameters([Parameter("kp_linear", Parameter.Type.INTEGER, 400)])[
        0
    ]  # ros2 param set
    assert result.successful, result.reason
    assert node.get_parameter("kp_linear").value == 400.0 and node.cfg["kp_linear"] == 400.0


def test_unstable_gains_are_refused(make):
    node = make(InverseDynamicsNode)
    result = node.set_parameters([Parameter("kp_linear", value=1e7)])[0]
    assert not result.successful and "2 kd / dt" in result.reason
    assert node.gains.kp[0] == 3600.0
    assert "kp_linear" in _last_event(node)
    with pytest.raises(ConfigError, match="kd_angular"):
        make(InverseDynamicsNode, "-p", "kd_angular:=1500.0")  # not below 0.5 x 2 / dt at start-up


def test_machine_and_clock_fixed_after_start(make):
    node = make(InverseDynamicsNode)
    for name, value in (
        ("ckcm.f_max", 1e7),
        ("ckcm.v_max", 100.0),
        ("ckcm.a_max", 1e4),
        ("use_sim_time", True),
    ):
        result = node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful, name
        assert name in _last_event(node)
    assert node.machine.f_max == 2000.0 and not node.get_parameter("use_sim_time").value


def test_rate_below_the_step_rate_is_refused_in_sim_time(make):
    kin = make(KinematicsNode, "-p", "use_sim_time:=true")
    for k in range(3):
        kin.on_platform_pose(cv.pose_stamped_to_msg(k * MS, "ckcm_base", HOME))
    result = kin.set_parameters([Parameter("rate", value=500.0)])[0]
    assert not result.successful and "step rate 1000 Hz" in result.reason
    assert kin.set_parameters([Parameter("rate", value=2000.0)])[0].successful
    slow = make(KinematicsNode, "-p", "use_sim_time:=true", "-p", "rate:=100.0")
    for k in range(5):
        slow.on_platform_pose(cv.pose_stamped_to_msg(k * MS, "ckcm_base", HOME))
    assert (
        slow.report.counters["event/rate"] == 1 and slow.t_last == 4 * MS
    )  # a setpoint every step


def test_near_singular_goal_with_a_tight_condition_limit(make):
    tilted = HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    limit = 0.5 * (
        float(MODEL.check_workspace(HOME).cond) + float(MODEL.check_workspace(tilted).cond)
    )
    kin = make(KinematicsNode, "-p", f"ckcm.cond_max:={limit}")
    kin.on_goal_pose(cv.pose_stamped_to_msg(0, "ckcm_base", tilted))
    assert kin.report.counters["rejected/goal_pose"] == 1 and "singular" in _last_event(kin)


# -- clock jumps ----------------------------------------------------------------------------------
@pytest.mark.parametrize("jump_ns", [-(10**9), 10 * 10**9])
def test_clock_jump_ends_the_plan_and_never_replays(make, jump_ns):
    kin = make(KinematicsNode, "-p", "use_sim_time:=true", "-p", "mode:=autonomous")
    sent = []
    kin.pub.publish = lambda data: sent.append(kin.setpoint_wire.decode(data))
    goal = HOME + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    t0 = 2 * 10**9
    kin.on_platform_pose(cv.pose_stamped_to_msg(t0 - MS, "ckcm_base", HOME))
    kin.on_goal_pose(cv.pose_stamped_to_msg(0, "ckcm_base", goal))
    for k in range(300):  # 0.3 s of the move (the platform follows)
        kin.on_platform_pose(cv.pose_stamped_to_msg(t0 + k * MS, "ckcm_base", sent[-1][1]))
    moving = sent[-1]
    assert np.max(np.abs(moving[2])) > 0.01
    restart = t0 + 299 * MS + jump_ns
    measured = HOME if jump_ns < 0 else moving[1]  # a restarted simulation is back at home
    n = len(sent)
    for k in range(3000):  # 3 s more: never the old motion again
        kin.on_platform_pose(cv.pose_stamped_to_msg(restart + k * MS, "ckcm_base", measured))
        measured = sent[-1][1]
    assert kin.report.counters["event/time_jump"] == 1 and kin.plan.done
    after = np.array([s[1] for s in sent[n:]])
    steps = np.abs(np.diff(MODEL.inverse_kinematics(after), axis=0))
    assert np.max(steps) <= MODEL.params.v_max * 1e-3  # no commanded jump: legs below v_max dt
    assert np.max(np.abs(sent[-1][2])) == 0.0  # braked to rest
    # the 5 cm move is never replayed: after the jump the setpoint only brakes (its speed never
    # grows; a forward jump under a moving platform stops from that speed), then stays at rest
    speed = np.array([np.linalg.norm(s[2]) for s in sent[n:]])
    assert np.all(np.diff(speed) <= 1e-12)
    assert np.max(np.abs(np.diff(after[-500:], axis=0))) == 0.0


# -- unbounded inputs -----------------------------------------------------------------------------
def test_rejection_quotes_bounded_text(make):
    kin = make(KinematicsNode)
    huge = "x" * 10_000_000
    kin.on_goal_pose(PoseStamped(header=Header(frame_id=huge), pose=cv.pose_to_msg(HOME)))
    assert kin.report.counters["rejected/goal_pose"] == 1
    assert len(_last_event(kin)) < 400 and "10000000 characters" in _last_event(kin)


def test_huge_goal_path_is_refused_from_its_header(make):
    kin = make(KinematicsNode)
    path = PoseArray(header=Header(frame_id="ckcm_base"), poses=[Pose()] * 100_000)
    raw = serialize_message(path)
    start = time.perf_counter()
    kin.on_goal_path(raw)
    refuse = time.perf_counter() - start
    assert kin.report.counters["rejected/goal_path"] == 1 and "100000 poses" in _last_event(kin)
    start = time.perf_counter()
    deserialize_message(raw, PoseArray)
    assert refuse < 0.01 * (time.perf_counter() - start)  # never deserialized
    ok = serialize_message(
        PoseArray(header=Header(frame_id="ckcm_base"), poses=[cv.pose_to_msg(HOME)])
    )
    kin.on_goal_path(ok)
    assert kin.plan is not None and kin.plan.kind == "path"
