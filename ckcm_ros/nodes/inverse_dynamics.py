"""inverse_dynamics_node: computed-torque control of the six actuators.

Subscribes ``setpoint`` and ``actuator/state``; publishes ``actuator/command`` (sensor_msgs/JointState
act1..act6: position = commanded length, velocity = commanded rate, effort = force) and
``actuator/force_terms`` (4 x 6: inertial, velocity products, gravity, total of the feedforward, eq 45 or
57, at the setpoint; while the state is stale: of the hold command).

For every measured state stamped t_k the node waits for the setpoint stamped t_k (lockstep: exactly one
command per step), then

    phi, phidot   <- forward kinematics of the measured lengths (warm-started), J^-1 ldot       (eqs 26-27)
    a             =  phidd_d + Kd (phid_d - phid) + Kp (phi_d - phi)                     (computed torque)
    tau           =  J^-T [ D a + h + G ]          at the state predicted for mid-step    (eqs 45, 56; 57)

The command is held (zero-order hold) over the control period; evaluating the dynamics at the predicted
mid-step state makes the mean plant acceleration over the step equal ``a`` to second order, which is
what keeps the nominal closed loop at sub-micrometre tracking error.

Faults: no ``actuator/state`` for ``state_timeout`` (wall clock) -> feedback stops, the node publishes the
safe hold command (gravity compensation at the last measured pose) and reports ``stale``; when states
return it reports ``resumed`` and ramps the feedback back in over ``resume_ramp``. A missing setpoint
stream (``setpoint_timeout``, sim time) -> hold the last setpoint pose at rest, reported.
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel, ForceSplit
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import (InputError, MessageRing, all_finite, force_terms_to_msg, joint_state_from_msg,
                                  joint_state_to_msg, require_in_workspace, setpoint_from_msg, wrap_angle)
from ckcm_ros.ros.diagnostics import ERROR, OK, WARN
from ckcm_ros.ros.node import CkcmNode, guarded, run
from ckcm_ros.ros.parameters import Param

PARAMS: tuple[Param, ...] = (
    Param("kp_linear", float, 3600.0, "position gain Kp on x, y, z", "1/s^2", 0.0, 1e7),
    Param("kd_linear", float, 120.0, "velocity gain Kd on x, y, z", "1/s", 0.0, 1e5),
    Param("kp_angular", float, 3600.0, "position gain Kp on alpha, beta, gamma", "1/s^2", 0.0, 1e7),
    Param("kd_angular", float, 120.0, "velocity gain Kd on alpha, beta, gamma", "1/s", 0.0, 1e5),
    Param("feedback", bool, True, "use the measured state (false: pure feedforward at the setpoint)"),
    Param("simplified", bool, False, "use the paper's simplified eq 57 (velocity products dropped)"),
    Param("midpoint", bool, True, "evaluate the dynamics at the predicted mid-step state (zero-order hold)"),
    Param("link_model", str, "point_mass", "controller's link model", choices=("paper", "point_mass")),
    Param("platform_inertia", str, "body", "controller's platform inertia convention", choices=("paper", "body")),
    Param("state_timeout", float, 1.0, "actuator/state older than this (wall clock) is a fault", "s", 0.005, 60.0),
    Param("setpoint_timeout", float, 0.1, "setpoint older than this (node clock) is held at rest", "s", 0.001, 60.0),
    Param("resume_ramp", float, 0.1, "time to ramp the feedback back in after a fault", "s", 0.0, 10.0),
    Param("fk_tolerance", float, 1e-9, "largest accepted forward-kinematics residual", "m", 1e-14, 1e-3),
)

_KEEP_SETPOINTS = 16
#: setpoint or measured actuator rates beyond this multiple of ckcm.v_max / ckcm.a_max are input errors
_IMPLAUSIBLE = 10.0
#: no mid-step prediction over control periods longer than this (a stalled or jumping stream)
_MAX_PREDICTION_NS = 100_000_000


class InverseDynamicsNode(CkcmNode):
    """Setpoint + measured state -> actuator forces, one command per measured state."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("inverse_dynamics_node", PARAMS, **kwargs)
        self._build_model()
        self.setpoints: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.sp_period: Optional[int] = None
        self.sp_stale = False
        self.no_wait = False                        # a setpoint went missing: stop waiting until one arrives
        self.measured: Optional[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = None  # t, lengths, phi, phid
        self.dt_ns = 0
        self.pending: Optional[int] = None
        self.last_cmd: Optional[tuple[int, JointState]] = None
        self.last_state_wall: Optional[int] = None
        self.stale = False
        self.ramp_from: Optional[int] = None
        self.clipped = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        self.cmd_pub = self.control_publisher(JointState, "actuator/command", qos.CONTROL)
        self.terms_pub = self.create_publisher(Float64MultiArray, "actuator/force_terms", qos.CONTROL)
        zero = np.zeros(6)
        self.cmd_msgs = MessageRing(lambda: joint_state_to_msg(0, zero, zero, zero))
        self.terms_msgs = MessageRing(lambda: force_terms_to_msg(ForceSplit(zero, zero, zero, zero)))
        self.control_subscription(MultiDOFJointTrajectory, "setpoint", self.on_setpoint, qos.CONTROL)
        self.control_subscription(JointState, "actuator/state", self.on_state, qos.CONTROL)
        self.create_timer(0.02, self.watchdog, clock=self.steady)

    def _build_model(self) -> None:
        self.model = CkcmModel(self.machine, self.cfg["link_model"], self.cfg["platform_inertia"])
        c = self.cfg
        self.kp = np.array([c["kp_linear"]] * 3 + [c["kp_angular"]] * 3)
        self.kd = np.array([c["kd_linear"]] * 3 + [c["kd_angular"]] * 3)

    def apply_parameters(self, changes: Mapping[str, Any], machine_changed: bool) -> None:
        self._build_model()

    def summary(self) -> dict:
        return {"state": "stale" if self.stale else "feedback" if self.cfg["feedback"] else "feedforward",
                "setpoint_stale": self.sp_stale, "clipped": self.clipped,
                "last_command_stamp_ns": -1 if self.last_cmd is None else self.last_cmd[0]}

    # -- inputs -------------------------------------------------------------------------------------
    @guarded("setpoint")
    def on_setpoint(self, msg: MultiDOFJointTrajectory) -> None:
        t, phi, phid, phidd = setpoint_from_msg(msg, self.base_frame, self.payload_frame)
        require_in_workspace(self.model, phi, "setpoint")
        self._require_plausible("setpoint actuator rates", *self.model.actuator_rates(phi, phid, phidd))
        if self.setpoints:
            latest = max(self.setpoints)
            if t < latest:
                self.report.event("time_jump", "setpoint stream went back in time: forgetting older setpoints",
                                  WARN, input="setpoint")
                self.setpoints.clear()
            elif t > latest:
                self.sp_period = t - latest
        self.setpoints[t] = (phi, phid, phidd)
        while len(self.setpoints) > _KEEP_SETPOINTS:
            del self.setpoints[min(self.setpoints)]
        self.no_wait = False
        if self.sp_stale:
            self.sp_stale = False
            self.report.event("resumed", "setpoint stream back", OK, input="setpoint")
        self.try_compute()

    @guarded("actuator/state")
    def on_state(self, msg: JointState) -> None:
        t, d = joint_state_from_msg(msg, ("position", "velocity"))
        if self.measured is not None and t == self.measured[0]:
            self.last_state_wall = self.steady.now().nanoseconds
            if self.last_cmd is not None and self.last_cmd[0] == t:   # a repeated state: repeat the answer
                self.cmd_pub.publish(self.last_cmd[1])
            return
        guess = self.measured[2] if self.measured is not None else (
            self.setpoints[max(self.setpoints)][0] if self.setpoints else self.model.home_pose())
        self._require_plausible("measured actuator rates", d["velocity"])
        ms = self.model.measured_state(d["position"], d["velocity"], guess)    # FK, J^-1 ldot, cond(J)
        if not bool(ms.converged) and not float(ms.residual) <= self.cfg["fk_tolerance"]:
            raise InputError(f"actuator lengths have no forward-kinematics solution (residual {float(ms.residual):.3g} m)")
        if not float(ms.cond) <= self.machine.cond_max:   # the measured pose is what it is: only refuse to invert J
            raise InputError(f"measured pose is near-singular: Jacobian condition number {float(ms.cond):.3g} > "
                             f"{self.machine.cond_max:g}")
        phi, phid = ms.pose, ms.phid
        if not all_finite(phi, phid):
            raise InputError("measured state maps to a non-finite pose or rate")
        if self.measured is not None and t < self.measured[0]:
            self.report.event("time_jump", "actuator/state went back in time: restarting", WARN,
                              input="actuator/state")
            self.setpoints.clear()
            self.dt_ns = 0
        elif self.measured is not None:
            self.dt_ns = t - self.measured[0]
        if self.pending is not None and self.pending != t:
            self.report.count("missed_cycles")        # the previous state never got its setpoint
            self.no_wait = True
        self.measured = (t, d["position"], phi, phid)
        self.last_state_wall = self.steady.now().nanoseconds
        if self.stale:
            self.stale = False
            self.ramp_from = t
            self.report.event("resumed", "actuator/state back: feedback ramps in", OK, input="actuator/state")
        self.pending = t
        self.try_compute()

    def _require_plausible(self, what: str, ldot: np.ndarray, lddot: Optional[np.ndarray] = None) -> None:
        """Reject actuator rates no ball-screw actuator can have (_IMPLAUSIBLE times the machine's limits)."""
        p = self.machine
        if np.max(np.abs(ldot)) > _IMPLAUSIBLE * p.v_max or (
                lddot is not None and np.max(np.abs(lddot)) > _IMPLAUSIBLE * p.a_max):
            raise InputError(f"{what} beyond {_IMPLAUSIBLE:g} x the actuator limits "
                             f"(v_max {p.v_max:g} m/s, a_max {p.a_max:g} m/s^2)")

    # -- the control law ----------------------------------------------------------------------------
    def _setpoint_for(self, t: int) -> Optional[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The setpoint for t: exact, extrapolated from the latest one, held (stale), or None = wait."""
        if t in self.setpoints:
            return self.setpoints[t]
        if not self.setpoints:
            return None
        older = [s for s in self.setpoints if s <= t]
        latest = max(older) if older else max(self.setpoints)
        age = t - latest
        phi, phid, phidd = self.setpoints[latest]
        if age > int(self.cfg["setpoint_timeout"] * 1e9):
            if not self.sp_stale:
                self.sp_stale = True
                self.report.event("stale", "setpoint stream stale: holding the last setpoint pose", WARN,
                                  input="setpoint")
            return phi, np.zeros(6), np.zeros(6)
        due = self.sp_period is not None and age >= self.sp_period - self.sp_period // 100
        if due and not self.no_wait and age > 0:
            return None                               # the setpoint for t is still on its way
        h = age * 1e-9                                # constant-acceleration extrapolation
        return phi + phid * h + 0.5 * phidd * h * h, phid + phidd * h, phidd

    def try_compute(self) -> None:
        if self.pending is None or self.measured is None:
            return
        sp = self._setpoint_for(self.pending)
        if sp is None:
            return
        self.pending = None
        self.command(self.measured, sp)

    def command(self, measured, sp) -> None:
        t, _, phi, phid = measured
        phi_d, phid_d, phidd_d = sp
        a = phidd_d.copy()
        gain = self._feedback_gain(t)
        if gain > 0.0:
            e = phi_d - phi
            e[3:] = wrap_angle(e[3:])
            a += gain * (self.kd * (phid_d - phid) + self.kp * e)
        # The command is held for one control period (the setpoint period; the state period until that is
        # known), so the mid-step state lies half a period ahead; a gap in the state stream changes nothing.
        period = self.sp_period if self.sp_period else self.dt_ns
        if self.cfg["midpoint"] and 0 < period <= _MAX_PREDICTION_NS:
            h = 0.5 * period * 1e-9
            phi_c, phid_c = phi + phid * h + 0.5 * a * h * h, phid + a * h
        else:
            phi_c, phid_c = phi, phid
        if not self.cfg["feedback"]:
            phi_c, phid_c = phi_d, phid_d
        # one batched model call: [0] the command (computed torque), [1] the feedforward at the setpoint
        both = self.model.actuator_forces(np.stack([phi_c, phi_d]), np.stack([phid_c, phid_d]),
                                          np.stack([a, phidd_d]), simplified=self.cfg["simplified"])
        if not both.ok[0]:                          # the predicted mid-step state is singular: use the measured
            both = self.model.actuator_forces(np.stack([phi, phi_d]), np.stack([phid, phid_d]),
                                              np.stack([a, phidd_d]), simplified=self.cfg["simplified"])
        self.publish(t, self.model.inverse_kinematics(phi_d), self.model.actuator_velocities(phi_d, phid_d),
                     both.total[0], ForceSplit(*(term[1] for term in both)))

    def _feedback_gain(self, t: int) -> float:
        if not self.cfg["feedback"]:
            return 0.0
        if self.ramp_from is None or self.cfg["resume_ramp"] <= 0.0:
            return 1.0
        k = (t - self.ramp_from) * 1e-9 / self.cfg["resume_ramp"]
        if k >= 1.0:
            self.ramp_from = None
            return 1.0
        return max(0.0, k)

    def publish(self, t: int, length: np.ndarray, rate: np.ndarray, tau: np.ndarray, terms: ForceSplit) -> None:
        """Publish the command (tau clipped to f_max) and the feedforward force terms."""
        if not all_finite(length, rate, tau, *terms):
            self.report.event("error", "non-finite command suppressed", ERROR)
            return
        f_max = self.machine.f_max
        clipped = bool(np.any(np.abs(tau) > f_max))
        if clipped:
            self.report.count("clipped_commands")
            tau = np.clip(tau, -f_max, f_max)
        if clipped != self.clipped:
            self.clipped = clipped
            self.report.event("clamped" if clipped else "unclamped",
                              f"actuator force clipped to f_max = {f_max:g} N" if clipped else "forces within f_max",
                              WARN if clipped else OK)
        msg = joint_state_to_msg(t, length, rate, tau, out=self.cmd_msgs.next())
        self.cmd_pub.publish(msg)
        self.terms_pub.publish(force_terms_to_msg(terms, out=self.terms_msgs.next()))
        self.last_cmd = (t, msg)

    # -- fault handling -----------------------------------------------------------------------------
    def watchdog(self) -> None:
        if self.last_state_wall is None or self.measured is None or self.last_cmd is None:
            return                                    # not running yet (the simulation waits for us)
        age = (self.steady.now().nanoseconds - self.last_state_wall) * 1e-9
        if age <= self.cfg["state_timeout"]:
            return
        t, lengths, phi, _ = self.measured
        if not self.stale:
            self.stale = True
            self.pending = None
            self.report.event("stale", f"actuator/state stale ({age:.3f} s): feedback stopped, holding gravity "
                              "compensation at the last measured pose", ERROR, input="actuator/state")
        hold = self.model.actuator_forces(phi, np.zeros(6), np.zeros(6), simplified=self.cfg["simplified"])
        self.publish(t, lengths, np.zeros(6), hold.total, hold)


def main(args: Optional[list[str]] = None) -> None:
    raise SystemExit(run(InverseDynamicsNode, args))


if __name__ == "__main__":
    main()
