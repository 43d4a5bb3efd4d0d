"""Online jerk-limited motion generation in pose coordinates (Ruckig), within the actuator limits.

The setpoint is a state (phi, phidot, phiddot) that only ever moves along a jerk-limited
trajectory: position, velocity and acceleration are continuous, the jerk is bounded. Trajectories
come from Ruckig (Berscheid and Kroeger 2021, the online generator MoveIt 2 uses), one degree of
freedom per pose coordinate of phi = (x, y, z, alpha, beta, gamma), from any current state to a
target state.

Ruckig limits each coordinate separately; the machine limits the actuators (``v_max``, ``a_max``,
``j_max`` on ldot, lddot, and their rate). Through the Jacobian of eq (26), ldot = J phidot:

* :func:`~.teleop.box_limits` gives per-coordinate limits b (a box) such that every phidot with
  abs(phidot_j) <= b_j keeps every actuator within the limit at the pose where J was evaluated:
  abs(J phidot)_i <= sum_j abs(J_ij) b_j <= limit. The box is shaped along the motion (the error to
  the target and the velocities) so that the coordinates that have to move get the budget; the same
  bound holds for the accelerations (J phiddot) and the jerks (J phidddot).
* :func:`line_limits` gives the exact limits of a straight move phi = p0 + s d: ldot = (J d) s',
  so s' <= v / max abs(J d) over the poses of the segment. :class:`JerkLimitedMove` plans it with
  Ruckig's phase synchronisation (every coordinate on the same profile, so the move is straight)
  and then checks the actuator rates of the sampled move including the velocity products
  lddot = J phiddot + Jdot phidot, scaling the limits down where they were exceeded.

The velocity-product part (Jdot phidot, and the corresponding jerk terms) is not part of the box of
a moving target; the caller leaves a margin below the hardware limits for it (``accel_fraction``).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

# ruckig is a compiled extension module (no .py source, no .pyi stubs, no py.typed): mypy cannot
# find it and types its names as Any; the ignore covers this one import and only that error code.
from ruckig import (  # type: ignore[import-not-found]
    ControlInterface,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from .ckcm import CkcmModel
from .geometry import wrap_angle

Array = np.ndarray
_DOF = 6
#: the smallest per-coordinate limit handed to Ruckig (a coordinate that does not move)
_TINY = 1e-9
#: a straight move shorter than this in every coordinate [m, rad] is no move (rounding)
_NO_MOVE = 1e-12
#: samples per second (at least 50 per move) at which a planned straight move is checked
_CHECK_RATE = 1000.0


class Limits(NamedTuple):
    """Actuator limits: speed [m/s], acceleration [m/s^2], jerk [m/s^3]."""

    v: float
    a: float
    j: float


@dataclass(frozen=True)
class MotionState:
    """A setpoint: pose, Euler-angle rates and their derivatives (continuous in time)."""

    phi: Array
    phid: Array
    phidd: Array

    @classmethod
    def at_rest(cls, phi: Array) -> MotionState:
        """The state standing still at pose phi."""
        return cls(np.array(phi, dtype=float), np.zeros(6), np.zeros(6))

    def is_at_rest(self, tol: float = 0.0) -> bool:
        """True if every rate and acceleration is within ``tol`` of zero."""
        return bool(np.max(np.abs(self.phid)) <= tol and np.max(np.abs(self.phidd)) <= tol)


def pose_error(target: Array, current: Array) -> Array:
    """Target - current with the angle differences wrapped to (-pi, pi].

    FK may return alpha near -pi.
    """
    e = np.asarray(target, dtype=float) - np.asarray(current, dtype=float)
    e[..., 3:] = wrap_angle(e[..., 3:])
    return e


def line_limits(
    model: CkcmModel, start: Array, delta: Array, limits: Limits, samples: int = 33
) -> float:
    """The largest rate s' of phi = start + s delta (s in [0, 1]) within the speed limit.

    Every actuator within limits.v: limits.v / max abs(J(phi(s)) delta) over ``samples`` poses of
    the segment (eq 26).
    """
    s = np.linspace(0.0, 1.0, samples)[:, None]
    Jd = model.jacobian(start + s * delta) @ delta
    return limits.v / float(np.max(np.abs(Jd)))


class Motion(Protocol):
    """A trajectory of the setpoint: ``sample(t)`` for t >= 0 seconds since its start."""

    duration: float

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at time t [s] from the start."""
        ...


class Rest:
    """Standing still at ``phi``."""

    duration = 0.0

    def __init__(self, phi: Array) -> None:
        self.phi = np.array(phi, dtype=float)

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """(phi, 0, 0) at any time t."""
        return self.phi.copy(), np.zeros(6), np.zeros(6)


class RuckigMotion:
    """A Ruckig trajectory relative to a target moving at constant velocity from ``origin``.

    phi(t) = x(t) + origin + velocity t. After its end x is at rest, so phi moves on with the
    target.
    """

    def __init__(self, trajectory: Trajectory, origin: Array, velocity: Array) -> None:
        self.trajectory = trajectory
        self.duration = float(trajectory.duration)
        self.origin, self.velocity = origin, velocity

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at time t [s]; a negative t is taken as 0."""
        t = max(0.0, float(t))
        x, xd, xdd = self.trajectory.at_time(t)
        return (
            np.array(x) + self.origin + self.velocity * t,
            np.array(xd) + self.velocity,
            np.array(xdd),
        )


class Chain:
    """Motions run back to back (each starts where the previous one ends)."""

    def __init__(self, motions: Sequence[Motion]) -> None:
        self.motions = list(motions)
        self.starts = [0.0]
        for m in self.motions:
            self.starts.append(self.starts[-1] + float(m.duration))
        self.duration = self.starts[-1]

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at time t [s], from the motion that runs at t."""
        k = min(max(bisect.bisect_right(self.starts, t) - 1, 0), len(self.motions) - 1)
        return self.motions[k].sample(min(t, self.duration) - self.starts[k])


class Planner:
    """Ruckig for the six pose coordinates: moves to a target state, and stops.

    Errors (an infeasible input) raise ``ValueError``; :meth:`stop` never fails for finite limits.
    """

    def __init__(self) -> None:
        self._otg = Ruckig(_DOF)
        self._inp = InputParameter(_DOF)

    def _calculate(
        self, state: MotionState, origin: Array, velocity: Array, v: Array, a: Array, j: Array
    ) -> RuckigMotion:
        """Plan x = phi - origin - velocity t (the frame of the moving target) within the limits.

        abs(phidot) <= v (x' in [-v - velocity, v - velocity]), abs(phiddot) <= a, abs(jerk) <= j.
        """
        inp = self._inp
        inp.current_position = (state.phi - origin).tolist()
        inp.current_velocity = (state.phid - velocity).tolist()
        inp.current_acceleration = state.phidd.tolist()
        v = np.maximum(v, _TINY)
        inp.max_velocity = (v - velocity).tolist()
        inp.min_velocity = (-v - velocity).tolist()
        inp.max_acceleration = np.maximum(a, _TINY).tolist()
        inp.max_jerk = np.maximum(j, _TINY).tolist()
        trajectory = Trajectory(_DOF)
        try:
            result = self._otg.calculate(inp, trajectory)
        except RuckigError as err:  # invalid input
            raise ValueError(str(err)) from None
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f"no jerk-limited trajectory ({result})")
        return RuckigMotion(trajectory, origin, velocity)

    def move(
        self,
        state: MotionState,
        target: Array,
        target_velocity: Array | None,
        v: Array,
        a: Array,
        j: Array,
        straight: bool = False,
    ) -> RuckigMotion:
        """Time-optimal trajectory from ``state`` onto a moving target.

        The target is at ``target`` now and moves at ``target_velocity`` (within (-v, v); None: a
        fixed pose): the trajectory reaches the target with its velocity and zero acceleration, and
        moves on with it. ``straight``: phase-synchronised, a straight line in pose space for a
        fixed target from rest.
        """
        inp = self._inp
        inp.control_interface = ControlInterface.Position
        inp.synchronization = Synchronization.Phase if straight else Synchronization.Time
        inp.target_position = [0.0] * _DOF
        inp.target_velocity = [0.0] * _DOF
        inp.target_acceleration = [0.0] * _DOF
        tv = (
            np.zeros(_DOF) if target_velocity is None else np.asarray(target_velocity, dtype=float)
        )
        return self._calculate(state, np.asarray(target, dtype=float), tv, v, a, j)

    def stop(self, state: MotionState, a: Array, j: Array) -> RuckigMotion:
        """Time-optimal jerk-limited braking to rest from ``state``."""
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.Time
        inp.target_velocity = [0.0] * _DOF
        inp.target_acceleration = [0.0] * _DOF
        zero = np.zeros(_DOF)
        return self._calculate(state, zero, zero, np.full(_DOF, np.inf), a, j)


def actuator_jerk(lddot: Array, dt: float) -> Array:
    """Finite-difference rate of the actuator accelerations sampled every ``dt`` (..., N, 6)."""
    return np.diff(lddot, axis=-2) / dt


class JerkLimitedMove:
    """Rest-to-rest straight move start -> goal, time-optimal within the actuator limits.

    Planned with Ruckig's phase synchronisation along the segment with the exact limits of
    :func:`line_limits`; the sampled move is then checked against ``limits`` (speed, acceleration
    with the velocity products, jerk by finite differences) and re-planned with proportionally
    lower limits where a peak was exceeded (the velocity products make the profile slightly
    different from the one the straight-line limits predict).
    """

    def __init__(
        self,
        model: CkcmModel,
        start: Array,
        goal: Array,
        limits: Limits,
        planner: Planner | None = None,
    ) -> None:
        self.start = np.array(start, dtype=float)
        self.delta = pose_error(goal, self.start)
        self.end = self.start + self.delta
        planner = planner or Planner()
        if float(np.max(np.abs(self.delta))) <= _NO_MOVE:
            self._motion: Motion = Rest(self.end)
            self.duration = 0.0
            return
        unit = np.abs(self.delta)
        s_v = line_limits(model, self.start, self.delta, limits)
        scale = np.array([s_v, s_v * limits.a / limits.v, s_v * limits.j / limits.v])
        for _ in range(4):
            motion = planner.move(
                MotionState.at_rest(self.start),
                self.end,
                None,
                scale[0] * unit,
                scale[1] * unit,
                scale[2] * unit,
                straight=True,
            )
            peaks = self._peaks(model, motion)
            ratio = peaks / np.array(limits)
            if np.all(ratio <= 1.0 + 1e-9):
                break
            scale = scale / np.maximum(ratio, 1.0) * (1.0 - 1e-3)
        else:
            raise ValueError(
                "no move within the actuator limits: "
                f"peaks {peaks.tolist()} for limits {list(limits)}"
            )
        self._motion, self.duration = motion, motion.duration
        self.peaks = peaks

    @staticmethod
    def _peaks(model: CkcmModel, motion: RuckigMotion) -> Array:
        """Peak abs(ldot), abs(lddot), abs(d lddot / dt) of every actuator, (3,).

        Each is the largest over all the actuators and the samples of the move.
        """
        n = max(50, int(motion.duration * _CHECK_RATE))
        t = np.linspace(0.0, motion.duration, n + 1)
        phi, phid, phidd = (
            np.array(x) for x in zip(*(motion.sample(ti) for ti in t), strict=True)
        )
        ldot, lddot = model.actuator_rates(phi, phid, phidd)
        jerk = actuator_jerk(lddot, t[1] - t[0])
        return np.array([np.max(np.abs(ldot)), np.max(np.abs(lddot)), np.max(np.abs(jerk))])

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at time t [s], at the end of the move from ``duration`` on."""
        return self._motion.sample(min(t, self.duration))
