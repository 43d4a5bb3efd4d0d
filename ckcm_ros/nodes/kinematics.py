"""kinematics_node: traded control (hold / teleop / autonomous) producing the payload setpoint.

Subscribes ``master/pose``, ``goal_pose``, ``goal_path``, ``platform/pose``; publishes ``setpoint``
(trajectory_msgs/MultiDOFJointTrajectory, one point) and ``~/status``; service ``~/run_ellipse``
(std_srvs/Trigger) queues the paper's ellipse (eq 55) as the autonomous goal.

Timing: with ``use_sim_time`` the setpoint for time t_k is computed when the simulation's measured
pose stamped t_k arrives (so exactly one setpoint per simulation step, whatever the transport
does); without sim time a wall timer runs at ``rate``. The setpoint carries the acceleration to
hold over the coming control period (its mean), so that a zero-order-hold force reproduces the
velocity one step later.

The setpoint moves along one trajectory at a time (model.motion), and every mode plans its next one
from the current setpoint state (pose, velocity, acceleration), so a mode switch never jumps in
pose, velocity or acceleration, and the jerk stays within the actuator jerk limit:

* teleop follows the master stream as a moving target (model.teleop: the pose and velocity
  estimated from the stream, re-planned every step, time-optimal and jerk-limited);
* hold and a stale master stream brake to rest (jerk-limited, time-optimal);
* autonomous first brakes to rest, then runs a goal or a path as time-optimal jerk-limited straight
  rest-to-rest moves (model.motion.JerkLimitedMove); the paper's ellipse keeps its own time law
  (model.trajectory.EllipseTrajectory), after a jerk-limited move to its start.

The limits are ``speed_fraction``, ``accel_fraction`` and ``jerk_fraction`` of the machine's
actuator limits ``ckcm.v_max``, ``a_max``, ``j_max``, mapped onto the pose coordinates through J
(eq 26) at the current pose. A goal equal to the current one within ``goal_tolerance`` is
acknowledged and does not re-plan.

Faults: a clock jump in either direction (a platform/pose stamp before the last setpoint, or more
than _MAX_STEP_NS after it) ends every plan, brakes to rest from the measured pose and reports
``time_jump``; a plan never resumes after one. A node that missed more than _MAX_STEP_NS of poses
(starved of CPU) cannot tell that from a forward jump and brakes the same way; the event gives
the wall time since its last tick. A goal_path longer than ``max_path_length`` is refused from its
serialized header before it is deserialized. A platform/pose stamped outside ``stamp_window`` of
the node clock is rejected. In sim time a ``rate`` below the simulation's step rate is refused at
run time; at start-up it is reported and the node ticks at every step.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.excitation import excitation
from ckcm_ros.model.motion import (
    Chain,
    JerkLimitedMove,
    Limits,
    Motion,
    MotionState,
    Planner,
    Rest,
    pose_error,
)
from ckcm_ros.model.teleop import MasterEstimate, TeleopFollower, clamp_to_workspace, pose_weights
from ckcm_ros.model.trajectory import EllipseTrajectory
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import (
    InputError,
    PoseStampedWire,
    SetpointWire,
    all_finite,
    cdr_pose_array_length,
    pose_array_from_msg,
    pose_stamped_from_msg,
    require_in_workspace,
)
from ckcm_ros.ros.diagnostics import ERROR, OK, WARN
from ckcm_ros.ros.node import CkcmNode, clock_ns, guarded, run
from ckcm_ros.ros.parameters import Param
from ckcm_ros.ros.vocabulary import Event, Mode

#: a platform/pose stamp more than this after the last setpoint is a forward clock jump
_MAX_STEP_NS = 100_000_000

PARAMS: tuple[Param, ...] = (
    Param(
        "mode", str, Mode.HOLD, "traded-control mode, changeable at run time", choices=tuple(Mode)
    ),
    Param(
        "rate",
        float,
        1000.0,
        "setpoint rate (sim time: at most one setpoint per measured pose)",
        "Hz",
        1.0,
        10000.0,
    ),
    Param(
        "teleop_timeout",
        float,
        0.1,
        "master stream older than this is stale: smooth stop",
        "s",
        0.001,
        10.0,
    ),
    Param(
        "master_max_future",
        float,
        0.05,
        "reject master poses stamped further ahead of the clock",
        "s",
        0.0,
        10.0,
    ),
    Param(
        "speed_fraction",
        float,
        0.9,
        "fraction of ckcm.v_max used for planning and teleop",
        "1",
        0.01,
        1.0,
    ),
    Param(
        "accel_fraction",
        float,
        0.9,
        "fraction of ckcm.a_max used for planning and teleop (the "
        "rest covers the velocity products Jdot phidot)",
        "1",
        0.01,
        1.0,
    ),
    Param(
        "jerk_fraction",
        float,
        0.9,
        "fraction of ckcm.j_max used for planning and teleop",
        "1",
        0.01,
        1.0,
    ),
    Param(
        "master_window",
        float,
        0.02,
        "teleop: the master velocity is the slope of the samples of this window",
        "s",
        0.001,
        1.0,
    ),
    Param(
        "master_jump",
        float,
        5e-4,
        "teleop: a window whose samples stray this far from a line "
        "is a step of the master (target velocity zero: no overshoot); angles scaled by "
        "ckcm.r_A",
        "m",
        1e-6,
        1.0,
    ),
    Param(
        "goal_tolerance",
        float,
        1e-6,
        "a goal within this of the current goal (every "
        "coordinate, m and rad) is acknowledged and not re-planned",
        "m, rad",
        0.0,
        0.01,
    ),
    Param("max_path_length", int, 1000, "largest accepted goal_path", "poses", 1, 100000),
    Param(
        "path_check_samples",
        int,
        16,
        "workspace checks per straight segment of a goal",
        "1",
        1,
        1000,
    ),
    Param(
        "tick_on_master",
        bool,
        False,
        "teleop: compute the setpoint when a master pose arrives (at most at "
        "`rate`) instead of on the measured pose; for latency studies, not repeatable in lockstep",
    ),
    Param(
        "ellipse_v_max",
        float,
        0.17,
        "peak actuator speed of the ellipse of ~/run_ellipse",
        "m/s",
        0.001,
        10.0,
    ),
    Param(
        "excitation_period",
        float,
        5.0,
        "period of the payload-identification excitation of ~/run_excitation (model.excitation)",
        "s",
        1.0,
        600.0,
    ),
)


@dataclass
class Plan:
    """An autonomous goal: the trajectory segments to run once the setpoint is at rest."""

    kind: str  # "pose", "path", "ellipse" or "excitation"
    goal: np.ndarray  # final pose, or the path (N, 6)
    motion: Chain | None = None  # the trajectory, planned when the plan starts
    t0: int | None = None  # start time [ns]
    done: bool = False
    repeats: int = 0  # received again (acknowledged, not re-planned)


class KinematicsNode(CkcmNode):
    """Traded-control state machine.

    The setpoint is the only state; every mode continues from it.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("kinematics_node", PARAMS, **kwargs)
        self.mode = self.cfg["mode"]
        self._build_model()
        self._build_master_estimate()
        self.state: MotionState | None = None  # the setpoint, None until platform/pose arrives
        self.motion: Motion = Rest(np.zeros(6))  # the trajectory the setpoint is on ...
        self.t_motion = 0  # ... since this time [ns]
        self.braking = False  # self.motion is a stop
        self.t_last: int | None = None  # stamp of the last published setpoint [ns]
        self.last_msg: bytes | None = None  # the last setpoint, CDR
        self.input_age = 0  # age of the master sample of this tick [ns]
        self.master_stale = True
        self.clamped = False
        self.plan: Plan | None = None
        self.pose_period: int | None = None  # sim time: the simulation's step [ns]
        self.last_pose: int | None = None
        self.tick_wall = 0  # time.monotonic_ns() of the last tick on platform/pose

        self.pub = self.control_publisher(MultiDOFJointTrajectory, "setpoint", qos.CONTROL_OUT)
        # the per-step messages as CDR bytes (ckcm_ros.ros.cdr)
        self.setpoint_wire = SetpointWire(self.base_frame, self.payload_frame)
        self.pose_wire = PoseStampedWire(self.base_frame)  # platform/pose and master/pose in
        self.control_subscription(PoseStamped, "platform/pose", self.on_platform_pose, qos.CONTROL)
        self.control_subscription(PoseStamped, "master/pose", self.on_master, qos.MASTER)
        self.input_subscription(PoseStamped, "goal_pose", self.on_goal_pose, qos.INPUT)
        self.input_subscription(PoseArray, "goal_path", self.on_goal_path, qos.INPUT, raw=True)
        self.create_service(Trigger, "~/run_ellipse", self.on_run_ellipse)
        self.create_service(Trigger, "~/run_excitation", self.on_run_excitation)
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.timer = None
        if not self.sim_time:
            self.timer = self.create_timer(
                1.0 / self.cfg["rate"],
                self.on_timer,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.report.event(Event.MODE, f"started in mode {self.mode}", OK, mode=self.mode)

    # -- configuration ----------------------------------------------------------------------------
    def _build_model(self) -> None:
        self.model = CkcmModel(self.machine)
        p, c = self.machine, self.cfg
        self.limits = Limits(
            c["speed_fraction"] * p.v_max,
            c["accel_fraction"] * p.a_max,
            c["jerk_fraction"] * p.j_max,
        )
        self.follower = TeleopFollower(self.model, self.limits)
        self.planner = Planner()
        self.period_ns = int(round(1e9 / c["rate"]))

    def _build_master_estimate(self) -> None:
        """The master estimate, keeping the samples of the one it replaces."""
        old = getattr(self, "master", None)
        self.master = MasterEstimate(
            pose_weights(self.model), self.cfg["master_window"], self.cfg["master_jump"]
        )
        for t, phi in old.samples() if old is not None else ():
            self.master.add(t, phi)

    def check_parameters(
        self, new_cfg: Mapping[str, Any], changes: Mapping[str, Any]
    ) -> str | None:
        """In sim time every simulation step needs a setpoint: no ``rate`` below the step rate."""
        if "rate" in changes and self.sim_time and self.pose_period:
            step_rate = 1e9 / self.pose_period
            if new_cfg["rate"] < step_rate * 0.99:
                return (
                    f"rate {new_cfg['rate']:g} Hz is below the simulation's step rate "
                    f"{step_rate:g} Hz (1/dt): in lockstep every step needs its setpoint"
                )
        return None

    def apply_parameters(self, changes: Mapping[str, Any], machine_changed: bool) -> None:
        """Rebuild what the change touches: model, master estimate, timer rate, mode."""
        self._build_model()
        if machine_changed or "master_window" in changes or "master_jump" in changes:
            self._build_master_estimate()
        if "rate" in changes and self.timer is not None:
            self.timer.cancel()
            self.timer = self.create_timer(
                1.0 / self.cfg["rate"],
                self.on_timer,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        if "mode" in changes and changes["mode"] != self.mode:
            old, self.mode = self.mode, changes["mode"]
            if self.mode == Mode.AUTONOMOUS and self.plan is not None and not self.plan.done:
                self.plan.motion, self.plan.t0 = None, None  # (re)start from the setpoint
            self.report.event(
                Event.MODE, f"mode {old} -> {self.mode}", OK, mode=self.mode, previous=old
            )

    def on_fault(self) -> None:
        """A callback failed: the running plan ends, the next ticks brake to rest."""
        if self.plan is not None:
            self.plan.done = True

    def summary(self) -> dict:
        """Mode, master staleness, workspace clamping and the plan (kind, done)."""
        return {
            "mode": self.mode,
            "master_stale": self.master_stale,
            "clamped": self.clamped,
            "plan": "none"
            if self.plan is None
            else (self.plan.kind + (" done" if self.plan.done else "")),
        }

    # -- inputs -----------------------------------------------------------------------------------
    @guarded("platform/pose")
    def on_platform_pose(self, msg: PoseStamped) -> None:
        """The measured pose: initialises the setpoint; with sim time it also drives the ticks."""
        t, phi = self.pose_wire.decode(msg)
        self.check_stamp(t, "platform/pose")
        self._measure_step(t)
        if self.state is None:
            require_in_workspace(self.model, phi, "measured pose")
            self.state = MotionState.at_rest(phi)
            self._set_motion(Rest(phi), t)
            self.report.event(
                Event.INITIALISED, "setpoint initialised from platform/pose", OK, mode=self.mode
            )
        if self.sim_time and not self._master_ticks():
            if self.t_last is not None and (t < self.t_last or t - self.t_last > _MAX_STEP_NS):
                self._time_jump(t, phi)
            period = min(self.period_ns, self.pose_period or self.period_ns)
            if self.t_last is None or t - self.t_last >= period - period // 100:
                self.tick(t)
                self.tick_wall = time.monotonic_ns()
            elif t == self.t_last and self.last_msg is not None:
                # the simulation repeats a step: repeat its setpoint
                self.pub.publish(self.last_msg)

    def _measure_step(self, t: int) -> None:
        """Measure the simulation step from successive poses; a ``rate`` below it is reported."""
        if self.last_pose is not None and t > self.last_pose and self.pose_period is None:
            self.pose_period = t - self.last_pose
            if self.sim_time and self.period_ns > self.pose_period * 1.01:
                self.report.event(
                    Event.RATE,
                    f"rate {self.cfg['rate']:g} Hz is below the "
                    f"simulation's step rate {1e9 / self.pose_period:g} Hz: a "
                    "setpoint at every step instead",
                    ERROR,
                    mode=self.mode,
                )
        self.last_pose = t

    def _time_jump(self, t: int, phi: np.ndarray) -> None:
        """The clock jumped: end every plan, brake to rest from the measured pose, never replay.

        The setpoint continues from the measured pose; it keeps the setpoint's velocity only where
        the platform still is at the setpoint (a clock that jumped under a running platform), else
        starts at rest (a simulation that restarted).
        """
        back = t < self.t_last
        direction, jump = ("back", self.t_last - t) if back else ("forward", t - self.t_last)
        wall = (time.monotonic_ns() - self.tick_wall) * 1e-9
        tracking = self.state is not None and float(np.max(np.abs(self.state.phi - phi))) < 1e-3
        self.state = (
            MotionState(phi, self.state.phid.copy(), np.zeros(6))
            if tracking
            else MotionState.at_rest(phi)
        )
        ended = self.plan is not None and not self.plan.done
        if self.plan is not None:
            self.plan.done = True
        self.master.clear()
        self.t_last, self.last_pose, self.pose_period = None, t, None
        self.braking = False
        self._brake(t)  # a jerk-limited stop from the new state, planned once
        self.report.event(
            Event.TIME_JUMP,
            f"clock jumped {direction} by {jump * 1e-9:.6f} s on platform/pose ({wall:.3f} s of "
            "wall time since the last tick): "
            + ("plan ended, " if ended else "")
            + "braking to rest from the measured pose",
            WARN,
            input="platform/pose",
            mode=self.mode,
        )

    @guarded("timer")
    def on_timer(self) -> None:
        """Wall-timer tick (without sim time), unless the master stream drives the ticks."""
        if self.state is not None and not self._master_ticks():
            self.tick(clock_ns(self.get_clock()))

    def _master_ticks(self) -> bool:
        """True while a fresh master stream drives the ticks (``tick_on_master`` in teleop)."""
        return self.cfg["tick_on_master"] and self.mode == Mode.TELEOP and not self.master_stale

    @guarded("master/pose")
    def on_master(self, msg: PoseStamped) -> None:
        """Add a master pose to the teleop estimate (rejected if back in time, future or stale).

        With ``tick_on_master`` in teleop, a master pose also ticks.
        """
        t, phi = self.pose_wire.decode(msg)
        now = self._now()
        if t == 0:  # unstamped (e.g. `ros2 topic pub`): taken on arrival
            t = now
        if len(self.master) and t < self.master.latest[0]:
            back = (self.master.latest[0] - t) * 1e-9
            raise InputError(
                f"master stream went back in time ({back:.6f} s before the last accepted pose)"
            )
        if t > now + int(self.cfg["master_max_future"] * 1e9):
            raise InputError(f"master pose stamped {(t - now) * 1e-9:.6f} s in the future")
        if t < now - int(self.cfg["teleop_timeout"] * 1e9):
            raise InputError(f"master pose is stale ({(now - t) * 1e-9:.6f} s old)")
        self.master.add(t, phi)
        if self.cfg["tick_on_master"] and self.mode == Mode.TELEOP and self.state is not None:
            tick = max(now, self.t_last or 0)
            if (
                self.t_last is None
                or tick - self.t_last >= self.period_ns - self.period_ns // 100
                or self.master_stale
            ):
                self.tick(tick)

    @guarded("goal_pose")
    def on_goal_pose(self, msg: PoseStamped) -> None:
        """A goal pose for autonomous mode (checked against the workspace)."""
        _, goal = pose_stamped_from_msg(msg, self.base_frame)
        self._check_goal(goal[None])
        self._set_plan(Plan("pose", goal))

    @guarded("goal_path")
    def on_goal_path(self, raw: bytes) -> None:
        """A goal path for autonomous mode (length limited before deserializing, then checked)."""
        n, limit = cdr_pose_array_length(raw), self.cfg["max_path_length"]
        if n > limit:  # refused before it is deserialized
            raise InputError(f"goal_path has {n} poses, more than max_path_length = {limit}")
        path = pose_array_from_msg(deserialize_message(raw, PoseArray), self.base_frame, limit)
        self._check_goal(path)
        self._set_plan(Plan("path", path))

    @guarded("~/run_ellipse")
    def on_run_ellipse(self, request, response):
        """Queue the paper's ellipse (eq 55) as the autonomous goal."""
        ellipse = EllipseTrajectory(self.model, self.cfg["ellipse_v_max"])
        queued = self._set_plan(Plan("ellipse", ellipse.end))
        response.success = True
        response.message = (
            "ellipse queued" if queued else "the ellipse is the current goal already"
        ) + f": {ellipse.duration:.3f} s at peak actuator speed {self.cfg['ellipse_v_max']} m/s"
        return response

    @guarded("~/run_excitation")
    def on_run_excitation(self, request, response):
        """Queue the payload-identification excitation (model.excitation) as autonomous goal."""
        exc = excitation(self.model, self.cfg["excitation_period"])
        queued = self._set_plan(Plan("excitation", exc.sample(exc.period)[0]))
        response.success = True
        response.message = (
            "excitation queued" if queued else "the excitation is the current goal already"
        ) + f": {exc.period:g} s about the home pose"
        return response

    def _check_goal(self, poses: np.ndarray) -> None:
        """Reject a goal that leaves the workspace.

        Checked are its poses and samples of the straight segments between them.
        """
        n = self.cfg["path_check_samples"]
        s = np.linspace(0.0, 1.0, n + 1)[1:, None]
        pts = [poses[:1]] + [
            poses[i] + s * pose_error(poses[i + 1], poses[i]) for i in range(len(poses) - 1)
        ]
        pts = np.concatenate(pts)
        ok = self.model.in_workspace(pts)
        if not bool(np.all(ok)):
            first = int(np.argmin(ok))
            require_in_workspace(
                self.model, pts[first], "goal" if len(poses) == 1 else f"path near sample {first}"
            )

    def _same_goal(self, plan: Plan) -> bool:
        """Whether ``plan`` is the current goal again and that goal still holds.

        The same goal within ``goal_tolerance``; it holds if it runs, is waiting, or (a pose or a
        path) was reached and the setpoint is still there. A finished ellipse runs again when asked
        (a closed path ends where it starts).
        """
        cur = self.plan
        if cur is None or cur.kind != plan.kind or cur.goal.shape != plan.goal.shape:
            return False
        if cur.done and cur.kind in ("ellipse", "excitation"):
            return False
        tol = self.cfg["goal_tolerance"]
        if np.max(np.abs(pose_error(plan.goal, cur.goal))) > tol:
            return False
        end = cur.goal if cur.goal.ndim == 1 else cur.goal[-1]
        return not cur.done or (
            self.state is not None and np.max(np.abs(pose_error(end, self.state.phi))) <= tol
        )

    def _set_plan(self, plan: Plan) -> bool:
        """Accept a goal (True), or acknowledge the current one received again (False)."""
        if self._same_goal(plan):
            self.plan.repeats += 1
            self.report.count("goals_unchanged")
            if self.plan.repeats == 1:  # once per goal: a goal streamed at 10 Hz floods nothing
                self.report.event(
                    Event.GOAL_UNCHANGED,
                    f"{plan.kind} goal received again: it is the "
                    "current goal (not re-planned; further repeats are counted in "
                    "/diagnostics)",
                    OK,
                    mode=self.mode,
                    goal=plan.kind,
                )
            return False
        self.plan = plan
        self.report.event(
            Event.GOAL,
            f"{plan.kind} goal accepted"
            + (
                ""
                if self.mode == Mode.AUTONOMOUS
                else f" (runs when mode is autonomous, now {self.mode})"
            ),
            OK,
            mode=self.mode,
            goal=plan.kind,
        )
        return True

    # -- the cycle --------------------------------------------------------------------------------
    def _now(self) -> int:
        return (
            clock_ns(self.get_clock())
            if self.t_last is None
            else max(self.t_last, clock_ns(self.get_clock()))
        )

    def tick(self, t: int) -> None:
        """Advance the setpoint to time t along its trajectory, choose the next one, publish.

        The setpoint is published with the mean acceleration of the coming period.
        """
        if self.t_last is not None and t > self.t_last:
            self.state = MotionState(*self.motion.sample((t - self.t_motion) * 1e-9))
        self.t_last = t
        self.input_age = 0
        if self.mode == Mode.TELEOP:
            target = self._teleop_target(t)
            if target is None:
                self._brake(t)
            else:
                self._set_motion(self.follower.follow(self.state, *target), t)
        elif self.mode == Mode.AUTONOMOUS:
            self._autonomous(t)
        else:
            self._brake(t)
        s = self.state
        tau = (t - self.t_motion) * 1e-9
        dt = self.period_ns * 1e-9
        phidd = (self.motion.sample(tau + dt)[1] - s.phid) / dt  # held over the coming period
        if not all_finite(s.phi, s.phid, phidd):
            self.report.event(Event.ERROR, "non-finite setpoint suppressed; holding", ERROR)
            self.state = MotionState.at_rest(np.nan_to_num(s.phi))
            self._set_motion(Rest(self.state.phi), t)
            return
        self.last_msg = self.setpoint_wire.encode(t, s.phi, s.phid, phidd, self.input_age)
        self.pub.publish(self.last_msg)

    def _set_motion(self, motion: Motion, t: int, braking: bool = False) -> None:
        self.motion, self.t_motion, self.braking = motion, t, braking

    def _brake(self, t: int) -> None:
        """Stop: a jerk-limited stop from the current state, planned once and then followed."""
        if not self.braking:
            self._set_motion(self.follower.stop(self.state), t, braking=True)

    def _teleop_target(self, t: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The master's (pose, velocity) now, clamped to the workspace; None if it is stale."""
        timeout = int(self.cfg["teleop_timeout"] * 1e9)
        fresh = len(self.master) and t - self.master.latest[0] <= timeout
        if not fresh:
            if not self.master_stale:
                self.report.event(
                    Event.STALE,
                    "master stream stale: stopping smoothly",
                    WARN,
                    mode=self.mode,
                    input="master/pose",
                )
                self.master_stale = True
            return None
        if self.master_stale:
            self.master_stale = False
            self.report.event(
                Event.RESUMED, "following master/pose", OK, mode=self.mode, input="master/pose"
            )
        self.input_age = max(0, t - self.master.latest[0])
        target, velocity = self.master.target(t)
        target, clamped = clamp_to_workspace(self.model, self.state.phi, target)
        if clamped:
            velocity = np.zeros(6)  # stop at the boundary
        if clamped != self.clamped:
            self.clamped = clamped
            self.report.event(
                Event.CLAMPED if clamped else Event.UNCLAMPED,
                "master pose outside the workspace: clamped to its boundary"
                if clamped
                else "master pose back inside the workspace",
                WARN if clamped else OK,
                mode=self.mode,
                input="master/pose",
            )
        return target, velocity

    def _autonomous(self, t: int) -> None:
        plan = self.plan
        if plan is None or plan.done:
            self._brake(t)
            return
        if plan.motion is None:  # start from rest at the current setpoint
            if not self.state.is_at_rest(1e-9):
                self._brake(t)
                return
            try:
                plan.motion = Chain(self._plan_segments(plan, self.state.phi))
            except (InputError, ValueError) as err:
                plan.done = True
                self.report.rejected(
                    "goal_path" if plan.kind == "path" else "goal_pose",
                    f"cannot start the {plan.kind} goal from the current pose: {err}",
                )
                self._brake(t)
                return
            plan.t0 = t
            self._set_motion(plan.motion, t)
        if (t - plan.t0) * 1e-9 >= plan.motion.duration:
            plan.done = True
            self.report.event(
                Event.REACHED, f"{plan.kind} goal reached", OK, mode=self.mode, goal=plan.kind
            )
            self._set_motion(Rest(self.state.phi), t)

    def _plan_segments(self, plan: Plan, start: np.ndarray) -> list:
        """The plan's trajectory from ``start``: jerk-limited straight moves.

        For the ellipse or the excitation: a move to its start, then that trajectory with its own
        time law.
        """
        first = plan.goal if plan.kind == "pose" else plan.goal[0]
        timed = None  # a trajectory with its own time law
        if plan.kind == "ellipse":
            timed = EllipseTrajectory(self.model, self.cfg["ellipse_v_max"])
        elif plan.kind == "excitation":
            timed = excitation(self.model, self.cfg["excitation_period"])
        if timed is not None:
            first = timed.sample(np.array(0.0))[0]
        self._check_goal(np.stack([start, first]))  # the approach from where we are
        if timed is not None:
            return [self._move(start, first), timed]
        moves = []
        for goal in np.atleast_2d(plan.goal):  # each from where the last one ended
            moves.append(self._move(moves[-1].end if moves else start, goal))
        return moves

    def _move(self, start: np.ndarray, goal: np.ndarray) -> JerkLimitedMove:
        return JerkLimitedMove(self.model, start, goal, self.limits, self.planner)


def main(args: list[str] | None = None) -> None:
    """Run the node (console script ``ckcm_kinematics``); exits with its status."""
    raise SystemExit(run(KinematicsNode, args))


if __name__ == "__main__":
    main()
