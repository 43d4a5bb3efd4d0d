"""actuator_sim_node: the simulated end-effector and its six ball-screw / stepper actuators.

It owns the clock. Subscribes ``actuator/command``; publishes ``/clock``, ``actuator/state``
(length = IK, rate = J phidot, effort = applied force), ``platform/pose``, ``platform/markers``.

Physics: the state is (phi, phidot) in pose space; every control period ``dt`` the commanded forces
are held (zero-order hold), saturated at f_max, and ``model.forward_dynamics``
(phiddot = D^-1 (J^T tau - h - G)) is integrated with ``substeps`` classical RK4 steps. After each
substep the actuator limits act: a leg at a stroke end-stop stops (inelastic), a leg faster than
v_max (1 + speed_margin) is slowed to it. The plant model may differ from the controller's
(``link_model``, ``platform_inertia``, ``plant_mass_scale``) to study model mismatch; seeded sensor
noise and a command latency (whole steps) are optional.

Time: lockstep (default) publishes clock t_k, state(t_k), pose(t_k), then waits for the command
stamped t_k and integrates to t_{k+1}; if it does not arrive within ``lockstep_timeout`` (wall
clock) that is reported and the last command is used. Time starts once the first command has
arrived (until then step 0 is re-published), so a run does not depend on start-up order.
``lockstep: false`` steps on a wall timer at ``realtime_factor`` x real time with whatever command
is latest.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.plant import Plant, PlantState
from ckcm_ros.ros import payload as payload_params
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import (
    ClockWire,
    ImplausibleInputError,
    JointStateWire,
    PoseStampedWire,
    all_finite,
)
from ckcm_ros.ros.diagnostics import ERROR, OK, WARN
from ckcm_ros.ros.markers import MarkerWire
from ckcm_ros.ros.node import CkcmNode, Ticker, clock_ns, guarded, run
from ckcm_ros.ros.parameters import Param
from ckcm_ros.ros.vocabulary import Event

_WATCHDOG_PERIOD = 0.005  # [s] lockstep wait check
#: a commanded force beyond this multiple of ckcm.f_max is no command but a fault (not saturated)
_IMPLAUSIBLE = 10.0


def _pose_or_empty(value) -> str | None:
    return (
        None
        if len(value) in (0, 6)
        else "initial_pose needs 6 values (x, y, z, alpha, beta, gamma) or none"
    )


PARAMS: tuple[Param, ...] = (
    Param("dt", float, 0.001, "control period = clock step", "s", 1e-5, 0.1, read_only=True),
    Param("substeps", int, 1, "RK4 steps per control period", "1", 1, 1000),
    Param(
        "lockstep",
        bool,
        True,
        "advance only when the command for the current step has arrived",
        read_only=True,
    ),
    Param(
        "lockstep_timeout",
        float,
        2.0,
        "longest wait for a command (wall clock), then step with the last one",
        "s",
        0.001,
        60.0,
    ),
    Param(
        "realtime_factor",
        float,
        1.0,
        "free-running speed relative to the wall clock",
        "1",
        0.001,
        100.0,
        read_only=True,
    ),
    Param(
        "link_model",
        str,
        "point_mass",
        "plant link model",
        choices=("paper", "point_mass"),
        read_only=True,
    ),
    Param(
        "platform_inertia",
        str,
        "body",
        "plant platform inertia convention",
        choices=("paper", "body"),
        read_only=True,
    ),
    Param(
        "plant_mass_scale",
        float,
        1.0,
        "scales the plant's m, m1, M, I (model mismatch)",
        "1",
        0.01,
        100.0,
        read_only=True,
    ),
    Param(
        "plant_payload_scale",
        float,
        1.0,
        "scales the plant's payload M and I on top of plant_mass_scale (payload mismatch)",
        "1",
        0.01,
        100.0,
        read_only=True,
    ),
    Param(
        "speed_margin",
        float,
        0.05,
        "plant speed limit is ckcm.v_max (1 + speed_margin)",
        "1",
        0.0,
        10.0,
    ),
    Param("noise_position", float, 0.0, "std of the length sensor noise", "m", 0.0, 1.0),
    Param("noise_velocity", float, 0.0, "std of the rate sensor noise", "m/s", 0.0, 10.0),
    Param("noise_force", float, 0.0, "std of the force sensor noise", "N", 0.0, 1e5),
    Param(
        "noise_seed",
        int,
        0,
        "seed of the sensor noise generator",
        "1",
        0,
        2**31 - 1,
        read_only=True,
    ),
    Param(
        "command_latency",
        float,
        0.0,
        "a command acts this much later (rounded to whole steps)",
        "s",
        0.0,
        1.0,
        read_only=True,
    ),
    Param(
        "initial_pose",
        list,
        [],
        "start pose (x, y, z, alpha, beta, gamma); empty = home pose",
        "m, rad",
        read_only=True,
        check=_pose_or_empty,
    ),
    Param("marker_rate", float, 30.0, "platform/markers rate (sim time)", "Hz", 0.1, 1000.0),
    *payload_params.PARAMS,  # the part the platform carries; a parameter set grasps or releases
)


class ActuatorSimNode(CkcmNode):
    """Integrates the platform dynamics under the commanded actuator forces; owns the clock."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("actuator_sim_node", PARAMS, **kwargs)
        c = self.cfg
        p = self.machine
        s = c["plant_mass_scale"]
        sp = s * c["plant_payload_scale"]
        plant = p.replace(m=p.m * s, m1=p.m1 * s, M=p.M * sp, I=tuple(v * sp for v in p.I))
        problem = payload_params.check(c)
        if problem:
            self.config_error(problem)
        self.model = CkcmModel(
            plant, c["link_model"], c["platform_inertia"], payload_params.from_config(c)
        )
        self.plant = Plant(self.model, self._v_limit())
        self.dt_ns = int(round(c["dt"] * 1e9))
        self.rng = np.random.default_rng(c["noise_seed"])
        self.noise_t: int | None = None  # the step of the last draw
        self.noise = np.zeros((3, 6))
        phi0 = (
            np.array(c["initial_pose"], dtype=float)
            if c["initial_pose"]
            else self.model.home_pose()
        )
        ws = self.model.check_workspace(phi0)
        if not bool(ws.ok):
            self.config_error(
                "initial_pose outside the workspace: "
                + "; ".join(self.model.workspace_reasons(phi0))
            )
        self.phi, self.phid = phi0, np.zeros(6)
        self.t_ns = 0
        self.tau = np.zeros(6)  # force applied over the current step
        self.latest_cmd: np.ndarray | None = None
        self.delay: deque = deque()
        self.delay_steps = int(round(c["command_latency"] / c["dt"]))
        self.awaiting: int | None = None
        self.wait_since = 0
        self.started = False
        self.timed_out = False
        self.limits = {Event.ENDSTOP: False, Event.SPEED_LIMIT: False, Event.SATURATED: False}
        self.next_marker = 0
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.last_watchdog = clock_ns(self.steady)

        self.clock_pub = self.create_publisher(ClockMsg, "/clock", qos.CONTROL_OUT)
        # the per-step messages as CDR bytes (ckcm_ros.ros.cdr)
        self.clock_wire = ClockWire()
        self.joints_wire = JointStateWire()  # actuator/state out, actuator/command in
        self.pose_wire = PoseStampedWire(self.base_frame)
        self.marker_wire = MarkerWire(self.model, self.base_frame)
        self.state_pub = self.control_publisher(JointState, "actuator/state", qos.CONTROL_OUT)
        self.pose_pub = self.control_publisher(PoseStamped, "platform/pose", qos.CONTROL_OUT)
        self.marker_pub = self.create_publisher(MarkerArray, "platform/markers", qos.MARKERS)
        self.control_subscription(JointState, "actuator/command", self.on_command, qos.CONTROL)
        if c["lockstep"]:
            self.create_timer(_WATCHDOG_PERIOD, self.lockstep_watchdog, clock=self.steady)
        else:
            # stepped by the spin loop between executor turns, not by an rcl timer
            # (ckcm_ros.ros.node.Ticker)
            self.tickers.append(Ticker(c["dt"] / c["realtime_factor"], self.free_run))
        self.publish_step()

    def check_parameters(self, new_cfg, changes) -> str | None:
        """A grasped payload must be a rigid body."""
        return payload_params.check(new_cfg) if set(changes) & set(payload_params.NAMES) else None

    def apply_parameters(self, changes, machine_changed: bool) -> None:
        """A payload change grasps or releases a part: the plant carries it from the next step."""
        if set(changes) & set(payload_params.NAMES):
            body = payload_params.from_config(self.cfg)
            self.model = self.model.with_payload(body)
            self.plant = Plant(self.model, self._v_limit())
            self.report.event(
                Event.PAYLOAD,
                f"plant payload {body.mass:g} kg at {body.com} m"
                if body.mass > 0
                else "plant payload released",
                OK,
                mass=body.mass,
                com=list(body.com),
                inertia=list(body.inertia),
            )

    def summary(self) -> dict:
        """Simulated time, whether it started, skipped ticks and the active actuator limits."""
        return {
            "sim_time": f"{self.t_ns * 1e-9:.6f}",
            "started": self.started,
            "skipped_ticks": sum(t.skipped for t in self.tickers),
            **{k: v for k, v in self.limits.items()},
        }

    # -- commands ---------------------------------------------------------------------------------
    @guarded("actuator/command")
    def on_command(self, msg: JointState) -> None:
        """Take the commanded forces; in lockstep, the one stamped with the awaited time steps."""
        t, d = self.joints_wire.decode(msg)
        f_max = self.model.params.f_max
        worst = float(np.abs(d["effort"]).max())
        if worst > _IMPLAUSIBLE * f_max:
            raise ImplausibleInputError(
                f"commanded force {worst:.6g} N is beyond {_IMPLAUSIBLE:g} x "
                f"f_max = {_IMPLAUSIBLE * f_max:g} N: no controller commands that"
            )
        self.check_stamp(t, "actuator/command")
        self.latest_cmd = d["effort"]
        if not self.cfg["lockstep"]:
            self.started = True
            return
        if self.awaiting is None or t != self.awaiting:
            self.report.count(
                "late_commands"
                if self.awaiting is not None and t < self.awaiting
                else "unexpected_commands"
            )
            return
        self.started = True
        if self.timed_out:
            self.timed_out = False
            self.report.event(
                Event.RESUMED, "commands arrive in lockstep again", OK, input="actuator/command"
            )
        self.step(d["effort"])

    @guarded("lockstep_watchdog")
    def lockstep_watchdog(self) -> None:
        """Wall-clock check of lockstep: step 0 is re-published until a command has arrived.

        Without the awaited command for ``lockstep_timeout``, that is reported and the simulation
        steps with the last command.
        """
        now = clock_ns(self.steady)
        if now - self.last_watchdog > 10 * _WATCHDOG_PERIOD * 1e9:
            # this process itself was stalled (paused, swapped): not the controller
            self.wait_since = now
        self.last_watchdog = now
        if self.awaiting is None:
            return
        waited = (now - self.wait_since) * 1e-9
        if not self.started:
            if waited > 0.2:  # nobody listening yet: say step 0 again
                self.publish_step()
            return
        if waited > self.cfg["lockstep_timeout"]:
            self.report.count("lockstep_timeouts")
            if not self.timed_out:
                self.timed_out = True
                self.report.event(
                    Event.LOCKSTEP_TIMEOUT,
                    f"no command for t = {self.t_ns * 1e-9:.6f} s within "
                    f"{self.cfg['lockstep_timeout']} s: stepping with the last command",
                    WARN,
                    input="actuator/command",
                )
            self.step(self.latest_cmd)

    @guarded("free_run")
    def free_run(self) -> None:
        """One step of free-running time (``lockstep: false``) with the latest command.

        Until the first command has arrived, step 0 is re-published instead.
        """
        if self.started:
            self.step(self.latest_cmd)
        elif clock_ns(self.steady) - self.wait_since > 200_000_000:
            self.publish_step()  # nobody answering yet: say step 0 again

    def on_fault(self) -> None:
        """A step failed: the simulated platform stops where it is and waits for the command."""
        self.phid = np.zeros(6)
        if self.cfg["lockstep"]:
            self.awaiting = self.t_ns
            self.wait_since = clock_ns(self.steady)

    # -- physics ----------------------------------------------------------------------------------
    def step(self, command: np.ndarray) -> None:
        """Hold ``command`` (after the latency line and saturation) for one period.

        Then publish t_{k+1}.
        """
        self.awaiting = None
        self.delay.append(np.array(command, dtype=float))
        while len(self.delay) <= self.delay_steps:  # first command: fill the latency line with it
            self.delay.appendleft(self.delay[0])
        tau = self.delay.popleft()
        f_max = self.model.params.f_max
        self._flag(
            Event.SATURATED,
            bool((np.abs(tau) > f_max).any()),
            f"actuator force saturated at {f_max:g} N",
        )
        self.tau = np.clip(tau, -f_max, f_max)
        c = self.cfg
        self.plant.v_limit = v_lim = self._v_limit()  # speed_margin may change at run time
        state, limits = self.plant.step(
            PlantState(self.phi, self.phid), self.tau, c["dt"], c["substeps"]
        )
        if all_finite(state.phi, state.phid):
            self.phi, self.phid = state.phi, state.phid
        else:
            # a singular D or J on the way: the simulated platform stops where it was,
            # time goes on
            self.report.count("nonfinite_steps")
            self.report.event(
                Event.ERROR,
                "integration reached a singular pose: the simulated platform is "
                "stopped at its last finite state",
                ERROR,
            )
            self.phid = np.zeros(6)
        for endstop, fast in zip(
            limits.endstop.tolist(), limits.speed_limit.tolist(), strict=True
        ):
            self._flag(Event.ENDSTOP, endstop, "an actuator is at a stroke end-stop")
            self._flag(Event.SPEED_LIMIT, fast, f"an actuator is at its speed limit {v_lim:g} m/s")
        self.t_ns += self.dt_ns
        self.publish_step()

    def _v_limit(self) -> float:
        """The plant's leg speed limit: ckcm.v_max (1 + speed_margin)."""
        return self.model.params.v_max * (1.0 + self.cfg["speed_margin"])

    def _flag(self, key: Event, on: bool, text: str) -> None:
        if on:
            self.report.count(f"{key}_substeps")
        if on != self.limits[key]:
            self.limits[key] = on
            self.report.event(
                key if on else Event(f"{key}_cleared"),
                text if on else f"{key} cleared",
                WARN if on else OK,
            )

    # -- outputs ----------------------------------------------------------------------------------
    def publish_step(self) -> None:
        """Markers (at marker_rate), then clock, state and pose of the current time, in that order.

        The markers go first: after the state they delayed its command (the p99 of state ->
        command) when their message object took about as long to build as the rest of the step's
        publishing (now CDR bytes, `MarkerWire`).
        """
        t = self.t_ns
        length, rate = self.model.actuator_state(self.phi, self.phid)
        c = self.cfg
        effort = self.tau
        std = (c["noise_position"], c["noise_velocity"], c["noise_force"])
        if any(std):  # without noise (the default) no draw: the generator is left as it is
            if self.noise_t != t:  # one draw per step, however often it is published
                self.noise_t = t
                self.noise = self.rng.normal(0.0, 1.0, (3, 6)) * np.array(std)[:, None]
            length, rate, effort = (
                length + self.noise[0],
                rate + self.noise[1],
                effort + self.noise[2],
            )
        if not all_finite(length, rate, self.phi):
            self.report.event(Event.ERROR, "simulation state is not finite: not published", WARN)
            return
        if t >= self.next_marker:
            self.marker_pub.publish(self.marker_wire.encode(self.model, self.phi, t))
            self.next_marker = t + int(1e9 / c["marker_rate"])
        self.clock_pub.publish(self.clock_wire.encode(t))
        if self.handover is not None:
            self.handover.set_time(t)
        self.state_pub.publish(self.joints_wire.encode(t, length, rate, effort))
        self.pose_pub.publish(self.pose_wire.encode(t, self.phi))
        self.wait_since = clock_ns(self.steady)
        if c["lockstep"]:
            self.awaiting = t


def main(args: list[str] | None = None) -> None:
    """Run the node (console script ``ckcm_actuator_sim``); exits with its status."""
    raise SystemExit(run(ActuatorSimNode, args))


if __name__ == "__main__":
    main()
