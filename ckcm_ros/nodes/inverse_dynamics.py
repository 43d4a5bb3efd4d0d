"""inverse_dynamics_node: computed-torque control of the six actuators.

Subscribes ``setpoint`` and ``actuator/state``; publishes ``actuator/command``
(sensor_msgs/JointState act1..act6: position = commanded length, velocity = commanded rate,
effort = force) and ``actuator/force_terms`` (4 x 6: inertial, velocity products, gravity, total
of the feedforward, eq 45 or 57, at the setpoint; while the state is stale: of the hold command).

For every measured state stamped t_k the node waits for the setpoint stamped t_k (lockstep: exactly
one command per step) while the states wait for its answers. Once a state comes before the previous
one got its setpoint, the states do not wait (free-running): from then on each state is answered at
once, with its setpoint if it is in, else with the latest one extrapolated to t_k
(`controller.SetpointBuffer`), so that a late setpoint costs no step. Then

    phi, phidot <- forward kinematics of the measured lengths (warm-started), J^-1 ldot (eqs 26-27)
    a           =  phidd_d + Kd (phid_d - phid) + Kp (phi_d - phi)             (computed torque)
    tau         =  J^-T [ D a + h + G ]  at the state predicted for mid-step   (eqs 45, 56; 57)

The command is held (zero-order hold) over the control period; evaluating the dynamics at the
predicted mid-step state makes the mean plant acceleration over the step equal ``a`` to second
order, which is what keeps the nominal closed loop at sub-micrometre tracking error.

The control law itself is model code (:mod:`ckcm_ros.model.controller`); this node adapts
messages, time and faults to it.

Faults: no ``actuator/state`` for ``state_timeout`` (wall clock) -> feedback stops, the node
publishes the safe hold command (gravity compensation at the last measured pose) and reports
``stale``; when states return it reports ``resumed`` and ramps the feedback back in over
``resume_ramp``. A silent setpoint stream (older than ``setpoint_timeout`` in node time; in
lockstep also a state that waits ``state_timeout`` on the wall clock for its setpoint) -> the
setpoint brakes to rest from where the stream left it, jerk-limited within ckcm.a_max and
ckcm.j_max (`controller.Brake`),
reported as ``stale`` of ``setpoint``. A measured state no actuator can produce (a length step
beyond _IMPLAUSIBLE x v_max over the step, a pose step that the measured rates do not explain: an
assembly-mode change of the forward kinematics; a pose outside the workspace,
`controller.outside_workspace`) or stamped outside ``stamp_window`` of the node clock is rejected
and counted (``implausible/actuator/state``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import InertiaStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import CkcmModel
from ckcm_ros.model import controller as law
from ckcm_ros.model.controller import Command, Gains, Measured, Setpoint, SetpointBuffer
from ckcm_ros.model.payload import RigidPayload
from ckcm_ros.model.payload_estimator import (
    EstimatorConfig,
    OnlineIdentification,
    PayloadEstimator,
)
from ckcm_ros.ros import payload as payload_params
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import (
    ForceTermsWire,
    ImplausibleInputError,
    InputError,
    JointStateWire,
    SetpointWire,
    all_finite,
    require_in_workspace,
)
from ckcm_ros.ros.diagnostics import ERROR, OK, WARN
from ckcm_ros.ros.node import CkcmNode, clock_ns, guarded, run
from ckcm_ros.ros.parameters import Param
from ckcm_ros.ros.vocabulary import Event, PayloadAdapt

PARAMS: tuple[Param, ...] = (
    Param(
        "kp_linear",
        float,
        3600.0,
        "position gain Kp on x, y, z (bounded by stability at control_period, see docs/nodes.md)",
        "1/s^2",
        0.0,
        1e7,
    ),
    Param("kd_linear", float, 120.0, "velocity gain Kd on x, y, z", "1/s", 0.0, 1e5),
    Param(
        "kp_angular", float, 3600.0, "position gain Kp on alpha, beta, gamma", "1/s^2", 0.0, 1e7
    ),
    Param("kd_angular", float, 120.0, "velocity gain Kd on alpha, beta, gamma", "1/s", 0.0, 1e5),
    Param(
        "control_period",
        float,
        0.001,
        "the control period the gains must be stable at (the simulation's dt)",
        "s",
        1e-5,
        0.1,
        read_only=True,
    ),
    Param(
        "feedback", bool, True, "use the measured state (false: pure feedforward at the setpoint)"
    ),
    Param(
        "simplified", bool, False, "use the paper's simplified eq 57 (velocity products dropped)"
    ),
    Param(
        "midpoint",
        bool,
        True,
        "evaluate the dynamics at the predicted mid-step state (zero-order hold)",
    ),
    Param(
        "link_model", str, "point_mass", "controller's link model", choices=("paper", "point_mass")
    ),
    Param(
        "platform_inertia",
        str,
        "body",
        "controller's platform inertia convention",
        choices=("paper", "body"),
    ),
    Param(
        "state_timeout",
        float,
        1.0,
        "actuator/state older than this (wall clock) is a fault; so is a "
        "state that waits this long for its setpoint (lockstep)",
        "s",
        0.005,
        60.0,
    ),
    Param(
        "setpoint_timeout",
        float,
        0.1,
        "setpoint older than this (node clock) brakes to rest",
        "s",
        0.001,
        60.0,
    ),
    Param(
        "resume_ramp",
        float,
        0.1,
        "time to ramp the feedback back in after a fault",
        "s",
        0.0,
        10.0,
    ),
    Param(
        "fk_tolerance",
        float,
        1e-9,
        "largest accepted forward-kinematics residual",
        "m",
        1e-14,
        1e-3,
    ),
    # the payload: configured (payload.*), estimated online (docs/payload.md)
    *payload_params.PARAMS,
    Param(
        "payload_adapt",
        str,
        PayloadAdapt.HOLD,
        "hold: use the configured payload; estimate: estimate "
        "and publish it, do not use it; use: estimate it and use the estimate",
        choices=tuple(PayloadAdapt),
    ),
    Param(
        "payload_handover",
        float,
        0.5,
        "time constant of the hand-over to the estimate (use), and of following it",
        "s",
        0.01,
        60.0,
    ),
    Param(
        "payload_force_noise",
        float,
        1.0,
        "force noise of each actuator's measurement (the estimator's measurement noise)",
        "N",
        1e-6,
        1e4,
    ),
    Param(
        "payload_rate",
        float,
        10.0,
        "payload/inertia rate (wall clock)",
        "Hz",
        0.1,
        100.0,
        read_only=True,
    ),
)

_KEEP_SETPOINTS = 16
#: setpoint or measured actuator rates beyond this multiple of ckcm.v_max / ckcm.a_max are input
#: errors
_IMPLAUSIBLE = 10.0
#: a measured length or pose step may exceed what the rates explain by this much (sensor noise)
#: [m, rad]
_STEP_TOLERANCE = 1e-3
_GAINS = (("kp_linear", "kd_linear"), ("kp_angular", "kd_angular"))


class InverseDynamicsNode(CkcmNode):
    """Setpoint + measured state -> actuator forces, one command per measured state."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("inverse_dynamics_node", PARAMS, **kwargs)
        reason = self.check_parameters(self.cfg, self.cfg)
        if reason is not None:
            self.config_error(reason)
        self._build_model()
        m = self.machine
        self.setpoints = SetpointBuffer(self.model, m.a_max, _KEEP_SETPOINTS, m.v_max, m.j_max)
        self.sp_stale = False
        self.no_wait = False  # a setpoint went missing: stop waiting until one arrives
        #: the states went on without an answer (free-running): answer each at once, for good
        self.free_running = False
        self.measured: Measured | None = None
        self.dt_ns = 0
        self.pending: int | None = None
        self.pending_wall = 0  # when the pending state arrived (wall clock) [ns]
        self.last_cmd: tuple[int, bytes] | None = None  # stamp, CDR bytes
        self.last_state_wall: int | None = None
        self.stale = False
        self.ramp_from: int | None = None
        self.clipped = False
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        self.cmd_pub = self.control_publisher(JointState, "actuator/command", qos.CONTROL_OUT)
        self.terms_pub = self.create_publisher(
            Float64MultiArray, "actuator/force_terms", qos.CONTROL_OUT
        )
        # the per-step messages as CDR bytes (ckcm_ros.ros.cdr)
        self.joints_wire = JointStateWire()  # actuator/state in, actuator/command out
        self.terms_wire = ForceTermsWire()
        self.setpoint_wire = SetpointWire(self.base_frame, self.payload_frame)
        self.control_subscription(
            MultiDOFJointTrajectory, "setpoint", self.on_setpoint, qos.CONTROL
        )
        self.control_subscription(JointState, "actuator/state", self.on_state, qos.CONTROL)
        self.create_timer(0.02, self.watchdog, clock=self.steady)
        self.payload_pub = self.create_publisher(InertiaStamped, "payload/inertia", qos.CONTROL)
        self.payload_msg = InertiaStamped()
        self.create_timer(1.0 / self.cfg["payload_rate"], self.publish_payload, clock=self.steady)
        self.create_service(Trigger, "~/reset_payload", self.on_reset_payload)

    def _build_model(self) -> None:
        c = self.cfg
        self.configured = payload_params.from_config(c)
        self.model = CkcmModel(
            self.machine, c["link_model"], c["platform_inertia"], self.configured
        )
        self.gains = Gains.of(c["kp_linear"], c["kd_linear"], c["kp_angular"], c["kd_angular"])
        old = getattr(self, "ident", None)
        config = EstimatorConfig(
            force_noise=c["payload_force_noise"], length_scale=self.machine.r_A
        )
        start = old.estimator.estimate if old is not None else self.configured.parameters()
        self.ident = OnlineIdentification(
            self.model.with_payload(None), PayloadEstimator(config, start), c["payload_handover"]
        )
        self.ident.reset_used(self.configured.parameters())

    def check_parameters(
        self, new_cfg: Mapping[str, Any], changes: Mapping[str, Any]
    ) -> str | None:
        """Validate gains and payload; returns the reason for refusing the change, or None.

        Gains keep the sampled loop stable at control_period (`controller.stable_gains`); a
        configured payload is a rigid body.
        """
        if set(changes) & set(payload_params.NAMES):
            reason = payload_params.check(new_cfg)
            if reason is not None:
                return reason
        for kp, kd in _GAINS:
            if kp in changes or kd in changes:
                reason = law.stable_gains(
                    new_cfg[kp], new_cfg[kd], new_cfg["control_period"], law.STABILITY_MARGIN
                )
                if reason is not None:
                    return f"{kp}, {kd}: {reason}"
        return None

    def apply_parameters(self, changes: Mapping[str, Any], machine_changed: bool) -> None:
        """Rebuild model, gains and payload identification from the new parameters."""
        self._build_model()
        buf = self.setpoints
        m = self.machine
        buf.model, buf.a_max, buf.v_max, buf.j_max = self.model, m.a_max, m.v_max, m.j_max

    def summary(self) -> dict:
        """Loop state (stale, feedback, feedforward), setpoint staleness, clipping, payload."""
        return {
            "state": "stale"
            if self.stale
            else "feedback"
            if self.cfg["feedback"]
            else "feedforward",
            "setpoint_stale": self.sp_stale,
            "clipped": self.clipped,
            "last_command_stamp_ns": -1 if self.last_cmd is None else self.last_cmd[0],
            **self._payload_summary(),
        }

    def _payload_summary(self) -> dict:
        """The payload in use and the estimate with its one-sigma uncertainty (/diagnostics)."""
        est = self.ident.estimator
        body, std = RigidPayload.from_parameters(est.estimate), est.std
        return {
            "payload_adapt": self.cfg["payload_adapt"],
            "payload_used_mass": f"{self.model.payload.mass:.6g}",
            "payload_mass": f"{body.mass:.6g}",
            "payload_mass_std": f"{std[0]:.3g}",
            "payload_com": " ".join(f"{v:.6g}" for v in body.com),
            "payload_first_moment_std": " ".join(f"{v:.3g}" for v in std[1:4]),
            "payload_inertia_std": " ".join(f"{v:.3g}" for v in std[4:]),
            "payload_excitation_cond": f"{est.excitation():.3g}",
            "payload_updates": est.updates,
            "payload_changes": est.changes,
        }

    @guarded("payload/inertia")
    def publish_payload(self) -> None:
        """payload/inertia: the estimate (estimate, use) or the configured payload (hold)."""
        adapt = self.cfg["payload_adapt"] != PayloadAdapt.HOLD
        body = (
            RigidPayload.from_parameters(self.ident.estimator.estimate)
            if adapt
            else self.configured
        )
        t = self.measured.t_ns if self.measured is not None else 0
        self.payload_pub.publish(
            payload_params.to_msg(t, self.payload_frame, body, self.payload_msg)
        )

    @guarded("~/reset_payload")
    def on_reset_payload(self, request, response):
        """The estimate back to the configured payload, its covariance to the prior."""
        self.ident.estimator.reset(self.configured.parameters())
        self.ident.restart()
        self.report.event(
            Event.PAYLOAD_RESET, "payload estimate reset to the configured payload", OK
        )
        response.success, response.message = True, "payload estimate reset"
        return response

    def _identify(self, t: int, phi: np.ndarray, phid: np.ndarray, tau: np.ndarray) -> None:
        """One step of the online identification, and the payload the controller uses now."""
        adapt = self.cfg["payload_adapt"]
        if adapt == PayloadAdapt.HOLD:
            return
        update = self.ident.step(t, phi, phid, tau)
        if update is not None and update.changed:
            self.report.event(
                Event.PAYLOAD_CHANGE,
                "payload change detected: the estimate follows the new payload",
                WARN,
            )
        if adapt == PayloadAdapt.USE:
            self.model.carry(self.ident.used(self.dt_ns * 1e-9))

    # -- inputs -----------------------------------------------------------------------------------
    @guarded("setpoint")
    def on_setpoint(self, msg: MultiDOFJointTrajectory) -> None:
        """Check a setpoint (stamp, workspace, actuator rates), buffer it and try to compute."""
        t, phi, phid, phidd = self.setpoint_wire.decode(msg)
        self.check_stamp(t, "setpoint")
        require_in_workspace(self.model, phi, "setpoint")
        self._require_plausible(
            "setpoint actuator rates", *self.model.actuator_rates(phi, phid, phidd)
        )
        if not self.setpoints.add(t, Setpoint(phi, phid, phidd)):
            self.report.event(
                Event.TIME_JUMP,
                "setpoint stream went back in time: forgetting older setpoints",
                WARN,
                input="setpoint",
            )
        self.no_wait = False
        if self.sp_stale:
            self.sp_stale = False
            self.report.event(Event.RESUMED, "setpoint stream back", OK, input="setpoint")
        self.try_compute()

    @guarded("actuator/state")
    def on_state(self, msg: JointState) -> None:
        """Check a measured state, map it to pose space (forward kinematics) and try to compute.

        A repeated state gets the same answer again; a state back in time restarts the loop.
        """
        t, d = self.joints_wire.decode(msg)
        last = self.measured
        if last is not None and t == last.t_ns:
            self.last_state_wall = clock_ns(self.steady)
            if self.last_cmd is not None and self.last_cmd[0] == t:
                self.cmd_pub.publish(self.last_cmd[1])  # a repeated state: repeat the answer
            return
        self.check_stamp(t, "actuator/state")
        lengths, rates = d["position"], d["velocity"]
        self._require_plausible("measured actuator rates", rates)
        forward = last is not None and t > last.t_ns
        if forward:
            self._require_step(lengths, last.lengths, (t - last.t_ns) * 1e-9)
        latest = self.setpoints.latest()
        guess = (
            last.phi
            if last is not None
            else (latest.phi if latest is not None else self.model.home_pose())
        )
        ms = self.model.measured_state(lengths, rates, guess)  # FK, J^-1 ldot, kappa
        if not bool(ms.converged) and not float(ms.residual) <= self.cfg["fk_tolerance"]:
            raise InputError(
                "actuator lengths have no forward-kinematics solution (residual "
                f"{float(ms.residual):.3g} m)"
            )
        # the measured pose is what it is: only refuse to invert J
        if not float(ms.cond) <= self.machine.cond_max:
            raise InputError(
                "measured pose is near-singular: singularity measure kappa "
                f"{float(ms.cond):.3g} > "
                f"{self.machine.cond_max:g}"
            )
        if (outside := law.outside_workspace(self.model, ms)) is not None:
            raise ImplausibleInputError(outside)
        phi, phid = ms.pose, ms.phid
        if not all_finite(phi, phid):
            raise InputError("measured state maps to a non-finite pose or rate")
        if forward:
            reason = law.pose_jump(
                last.phi,
                last.phid,
                phi,
                phid,
                (t - last.t_ns) * 1e-9,
                _STEP_TOLERANCE,
                _IMPLAUSIBLE * self.machine.a_max,
            )
            if reason is not None:
                raise ImplausibleInputError(
                    f"assembly-mode change of the forward kinematics: {reason}"
                )
        if last is not None and t < last.t_ns:
            self.report.event(
                Event.TIME_JUMP,
                "actuator/state went back in time: restarting",
                WARN,
                input="actuator/state",
            )
            self.setpoints.clear()
            self.dt_ns = 0
            self.free_running = False  # a restart: lockstep waits again
        elif last is not None:
            self.dt_ns = t - last.t_ns
        if self.pending is not None and self.pending != t:
            self.report.count("missed_cycles")  # the previous state never got its setpoint
            self.no_wait = self.free_running = True
        self.measured = Measured(t, lengths, phi, phid)
        self._identify(t, phi, phid, d["effort"])
        now = clock_ns(self.steady)
        self.last_state_wall = now
        if self.stale:
            self.stale = False
            self.ramp_from = t
            self.report.event(
                Event.RESUMED, "actuator/state back: feedback ramps in", OK, input="actuator/state"
            )
        self.pending, self.pending_wall = t, now
        self.try_compute()

    def _require_plausible(
        self, what: str, ldot: np.ndarray, lddot: np.ndarray | None = None
    ) -> None:
        """Reject actuator rates no ball-screw actuator has (_IMPLAUSIBLE times the limits)."""
        p = self.machine
        if np.abs(ldot).max() > _IMPLAUSIBLE * p.v_max or (
            lddot is not None and np.abs(lddot).max() > _IMPLAUSIBLE * p.a_max
        ):
            raise ImplausibleInputError(
                f"{what} beyond {_IMPLAUSIBLE:g} x the actuator limits "
                f"(v_max {p.v_max:g} m/s, a_max {p.a_max:g} m/s^2)"
            )

    def _require_step(self, lengths: np.ndarray, previous: np.ndarray, dt: float) -> None:
        """Reject a length step that no actuator at _IMPLAUSIBLE x v_max makes in dt."""
        step = float(np.abs(lengths - previous).max())
        allowed = _IMPLAUSIBLE * self.machine.v_max * dt + _STEP_TOLERANCE
        if step > allowed:
            raise ImplausibleInputError(
                f"actuator length step {step:.6g} m in {dt:.6g} s (at most {allowed:.3g} m)"
            )

    # -- the control law --------------------------------------------------------------------------
    def _setpoint_for(self, t: int) -> Setpoint | None:
        """The setpoint for t (see `SetpointBuffer.lookup`); a stale stream is reported once."""
        before = self.setpoints.blend
        found = self.setpoints.lookup(
            t,
            int(self.cfg["setpoint_timeout"] * 1e9),
            wait=not (self.no_wait or self.free_running),
        )
        if self.setpoints.blend is not before and self.setpoints.blend is not None:
            self.report.count("setpoint_blends")  # the stream disagreed with the last answer
        if found.stale and not self.sp_stale:
            self._setpoint_stale(
                f"setpoint stream stale (none for {self.cfg['setpoint_timeout']:g} s)"
            )
        return found.setpoint

    def _setpoint_stale(self, why: str) -> None:
        self.sp_stale = True
        self.report.event(
            Event.STALE, f"{why}: braking to rest from the last setpoint", ERROR, input="setpoint"
        )

    def try_compute(self) -> None:
        """Compute and publish the command once the pending state has its setpoint."""
        if self.pending is None or self.measured is None:
            return
        sp = self._setpoint_for(self.pending)
        if sp is None:
            return
        self.pending = None
        # The command is held for one control period (the setpoint period; the state period until
        # that is known), so the mid-step state lies half a period ahead; a gap in the state stream
        # changes nothing.
        c = self.cfg
        cmd = law.computed_torque(
            self.model,
            self.measured,
            sp,
            self.gains,
            self._feedback_gain(self.measured.t_ns),
            self.setpoints.period_ns or self.dt_ns,
            c["midpoint"],
            c["feedback"],
            c["simplified"],
        )
        self.publish(self.measured.t_ns, cmd)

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

    def publish(self, t: int, cmd: Command) -> None:
        """Publish the command (tau clipped to f_max) and its force terms."""
        tau, terms = cmd.tau, cmd.terms
        if not all_finite(cmd.length, cmd.rate, tau, *terms):
            self.report.event(Event.ERROR, "non-finite command suppressed", ERROR)
            return
        f_max = self.machine.f_max
        clipped = bool((np.abs(tau) > f_max).any())
        if clipped:
            self.report.count("clipped_commands")
            tau = np.clip(tau, -f_max, f_max)
        if clipped != self.clipped:
            self.clipped = clipped
            self.report.event(
                Event.CLAMPED if clipped else Event.UNCLAMPED,
                f"actuator force clipped to f_max = {f_max:g} N"
                if clipped
                else "forces within f_max",
                WARN if clipped else OK,
            )
        data = self.joints_wire.encode(t, cmd.length, cmd.rate, tau)
        self.cmd_pub.publish(data)
        self.terms_pub.publish(self.terms_wire.encode(terms))
        self.last_cmd = (t, data)

    # -- fault handling ---------------------------------------------------------------------------
    @guarded("watchdog")
    def watchdog(self) -> None:
        """Wall-clock check of the inputs: a stale setpoint stream or actuator/state is reported.

        A state waiting too long for its setpoint is answered without one (braking to rest); a
        stale actuator/state stops the feedback and holds gravity compensation.
        """
        if self.last_state_wall is None or self.measured is None or self.last_cmd is None:
            return  # not running yet (the simulation waits for us)
        now = clock_ns(self.steady)
        if self.pending is not None:
            # a state waits for its setpoint: the loop waits on the setpoint stream, not on states
            if (now - self.pending_wall) * 1e-9 > self.cfg["state_timeout"]:
                if not self.sp_stale:
                    self._setpoint_stale(
                        f"no setpoint for t = {self.pending * 1e-9:.6f} s within "
                        f"{self.cfg['state_timeout']:g} s (wall clock)"
                    )
                self.no_wait = True
                self.try_compute()
                self.last_state_wall = now  # the next state can only follow this answer
            return
        age = (now - self.last_state_wall) * 1e-9
        if age <= self.cfg["state_timeout"]:
            return
        if not self.stale:
            self.stale = True
            self.report.event(
                Event.STALE,
                f"actuator/state stale ({age:.3f} s): feedback stopped, holding gravity "
                "compensation at the last measured pose",
                ERROR,
                input="actuator/state",
            )
        self.hold()

    def hold(self) -> None:
        """Publish the safe hold command (gravity compensation at the last measured pose)."""
        if self.measured is not None:
            self.publish(
                self.measured.t_ns, law.hold(self.model, self.measured, self.cfg["simplified"])
            )

    def on_fault(self) -> None:
        """A callback failed: hold at the last measured pose until the next good state."""
        self.pending = None
        self.hold()


def main(args: list[str] | None = None) -> None:
    """Run the node (console script ``ckcm_inverse_dynamics``); exits with its status."""
    raise SystemExit(run(InverseDynamicsNode, args))


if __name__ == "__main__":
    main()
