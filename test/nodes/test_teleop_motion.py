"""Teleop and goals through the three nodes in lockstep (issue 10).

Smooth commands, limits at every step, mode switches without jumps, repeated goals.

The arm runs in this process on a real rclpy executor, composed as ``ckcm_arm`` composes it
(bench/bench_teleop.py's runner); the master stream and the goals are handed to the kinematics
node's callbacks just before the step they arrive at, so every run repeats exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.parameter import Parameter

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros import convert as cv
from ckcm_ros.ros.vocabulary import Event, Mode

from ..bench_scripts import load

ROOT = Path(__file__).resolve().parents[2]
MODEL = CkcmModel(CkcmParams.from_yaml(ROOT / "config" / "ckcm_params.yaml"))
P = MODEL.params
HOME = MODEL.home_pose()
MS = 1_000_000


bench = load("bench_teleop")


def arrays(run):
    sp = sorted((t, phi, phid, phidd) for t, phi, phid, phidd in run["setpoints"] if t > 0)
    t = np.array([s[0] for s in sp])
    assert np.all(np.diff(t) == MS), "one setpoint per 1 ms step"
    return t, *(np.array([s[i] for s in sp]) for i in (1, 2, 3))


def assert_limits(run):
    """Every step.

    Actuator speed, acceleration (velocity products included) and jerk within the machine's limits;
    these bound the change of pose, velocity and acceleration from one step to the next.
    """
    _, phi, phid, phidd = arrays(run)
    ldot, lddot = MODEL.actuator_rates(phi, phid, phidd)
    jerk = np.diff(lddot, axis=0) / 1e-3
    assert np.abs(ldot).max() <= P.v_max
    assert np.abs(lddot).max() <= P.a_max
    assert np.abs(jerk).max() <= P.j_max
    return np.abs(ldot).max(axis=1)


@pytest.mark.parametrize(
    "name, seconds, d_effort", [("smooth", 2.5, 2.0), ("step", 1.0, 10.0), ("jitter", 2.5, 2.0)]
)
def test_issue_cases(ros_domain, name, seconds, d_effort):
    """The figures of issue 10 (shortened).

    Command change per step, tracking, step without overshoot.
    """
    case = bench.make_case(name, HOME, seconds)
    run = bench.run_case(case, domain=ros_domain)
    m = bench.metrics(case, run)
    print(m)
    assert m["steps"] >= seconds * 1000 - 5
    assert m["d_effort_max_N"] <= d_effort
    if name == "step":
        assert m["reach_1mm_s"] is not None and m["reach_1mm_s"] < 0.6
        assert m["overshoot_mm"] <= 0.5 and m["final_error_mm"] < 1e-6
    else:
        assert m["tracking_after_start_max_mm"] <= 1.0
    assert_limits(run)


def test_lockstep_run_repeats_exactly(ros_domain):
    case = bench.make_case("jitter", HOME, 0.4)
    first, second = (arrays(bench.run_case(case, domain=ros_domain)) for _ in range(2))
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a, b)


def set_mode(mode):
    return lambda kin: kin.set_parameters([Parameter("mode", value=mode)])


def goal(pose):
    return lambda kin: kin.on_goal_pose(cv.pose_stamped_to_msg(0, kin.base_frame, pose))


def test_mode_switches_at_full_speed_do_not_jump(ros_domain):
    """Every mode switch continues from the setpoint state, within the limits.

    Teleop towards a master 8 cm away (full speed), hold mid-way, teleop again, then autonomous to
    a goal while moving: every switch continues from the setpoint state, within the limits.
    """
    far = HOME + np.array([0.12, 0.0, 0.0, 0.0, 0.0, 0.0])
    stamps = np.arange(0, 3000, 4) * MS
    samples = [(int(t), int(t), far) for t in stamps]
    target = HOME + np.array([-0.02, 0.02, 0.0, 0.0, 0.0, 0.05])
    switches = {Mode.HOLD: 300 * MS, Mode.TELEOP: 340 * MS, Mode.AUTONOMOUS: 520 * MS}
    actions = [(t, set_mode(m)) for m, t in switches.items()] + [(500 * MS, goal(target))]
    case = bench.Case(
        "switch", 3.0, samples, lambda t: np.broadcast_to(far, np.shape(t) + (6,)), actions=actions
    )
    run = bench.run_case(case, domain=ros_domain)
    t, phi, phid, phidd = arrays(run)
    speed = assert_limits(run)
    for t_switch in switches.values():
        k = int(np.searchsorted(t, t_switch))
        assert speed[k] > 0.5 * P.v_max, "the switch happened at speed"
        # no jump: pose, velocity and held acceleration change by what the limits allow in one step
        J = MODEL.jacobian(phi[k])
        assert np.abs(J @ (phi[k] - phi[k - 1])).max() <= P.v_max * 1e-3
        assert np.abs(J @ (phid[k] - phid[k - 1])).max() <= P.a_max * 1e-3 * 1.01
        assert np.abs(J @ (phidd[k] - phidd[k - 1])).max() <= P.j_max * 1e-3 * 1.01
    kinds = [e[0] for e in run["events"]]
    assert Event.REACHED in kinds
    assert np.allclose(phi[-1], target, atol=1e-9) and np.allclose(phid[-1], 0.0)


def test_repeated_goal_is_acknowledged_not_replanned(ros_domain):
    """`ros2 topic pub -r 10 goal_pose ...`.

    One plan, the goal is reached while the stream goes on.
    """
    target = HOME + np.array([0.03, 0.0, -0.02, 0.0, 0.0, 0.05])
    repeats = list(range(0, 2000, 100))
    case = bench.Case(
        "repeat",
        2.0,
        [],
        lambda t: np.broadcast_to(HOME, np.shape(t) + (6,)),
        actions=[(k * MS + 1, goal(target)) for k in repeats],
        mode=Mode.AUTONOMOUS,
    )
    run = bench.run_case(case, domain=ros_domain)
    events = [e[0] for e in run["events"]]
    assert events.count(Event.GOAL) == 1
    assert events.count(Event.GOAL_UNCHANGED) == 1  # once, the rest is counted
    assert run["counters"]["goals_unchanged"] == len(repeats) - 1
    assert events.count(Event.REACHED) == 1
    t, phi, phid, _ = arrays(run)
    assert np.allclose(phi[-1], target, atol=1e-9)
    reached_at = t[np.argmax(np.all(np.isclose(phi, target, atol=1e-9), axis=1))]
    assert reached_at < repeats[-1] * MS  # reached while the goal kept coming
    assert_limits(run)


def test_ellipse_trigger_while_running_is_acknowledged_and_runs_again_once_done(ros_domain):
    """~/run_ellipse while the ellipse runs.

    Acknowledged; after `reached`: it runs again (a closed path ends where it starts, so being
    there is no reason not to).
    """
    from std_srvs.srv import Trigger

    from ckcm_ros.model.motion import JerkLimitedMove, Limits
    from ckcm_ros.model.trajectory import EllipseTrajectory

    ellipse = EllipseTrajectory(MODEL, 0.17)
    limits = Limits(0.9 * P.v_max, 0.9 * P.a_max, 0.9 * P.j_max)
    approach = JerkLimitedMove(MODEL, HOME, ellipse.sample(np.array(0.0))[0], limits)
    done = int((approach.duration + ellipse.duration + 0.05) * 1e9)
    replies = []

    def trigger(kin):
        replies.append(kin.on_run_ellipse(Trigger.Request(), Trigger.Response()))

    case = bench.Case(
        "ellipse",
        done * 1e-9 + 0.1,
        [],
        lambda t: np.broadcast_to(HOME, np.shape(t) + (6,)),
        actions=[(1, trigger), (500 * MS, trigger), (done, trigger)],
        mode=Mode.AUTONOMOUS,
    )
    run = bench.run_case(case, domain=ros_domain)
    kinds = [e[0] for e in run["events"]]
    assert kinds.count(Event.GOAL) == 2 and kinds.count(Event.GOAL_UNCHANGED) == 1
    assert (
        kinds.index(Event.GOAL_UNCHANGED)
        < kinds.index(Event.REACHED)
        < len(kinds) - 1 - kinds[::-1].index(Event.GOAL)
    )
    assert all(r.success for r in replies) and "already" in replies[1].message
    # and it started again
    assert Event.REJECTED not in kinds and run["events"][-1][0] == Event.GOAL
    _, phi, phid, _ = arrays(run)
    assert np.max(np.abs(phid[-1])) > 1e-3
    assert_limits(run)
