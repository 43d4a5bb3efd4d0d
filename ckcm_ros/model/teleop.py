"""Teleoperation shaping: a rate/acceleration limiter in actuator space and a workspace clamp (pure numpy).

The master arm's pose stream is a target, not a setpoint: it may jump, stall or leave the workspace. The
:class:`MotionLimiter` turns it into a setpoint that moves towards the target along a straight line in
pose space with piecewise-constant acceleration, such that the actuator rates ldot = J phidot (eq 26)
stay within ``v_lim`` and the actuator accelerations J phiddot within ``a_lim`` (the velocity-product
part Jdot phidot is small at these speeds and is covered by the margin the caller leaves below the
hardware limits). With no target it brakes to rest at the same limits, which is how a stale master
stream or a mode change is brought to a smooth stop.

:func:`clamp_to_workspace` moves an out-of-workspace target back onto the segment from the current pose
(which is inside) to the target, to the last pose that passes ``CkcmModel.check_workspace``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .ckcm import CkcmModel

Array = np.ndarray


@dataclass(frozen=True)
class MotionState:
    """A setpoint: pose, Euler rates, and the acceleration held over the next step."""

    phi: Array
    phid: Array
    phidd: Array

    @classmethod
    def at_rest(cls, phi: Array) -> "MotionState":
        phi = np.array(phi, dtype=float)
        return cls(phi, np.zeros(6), np.zeros(6))

    def advance(self, dt: float) -> "MotionState":
        """Constant-acceleration motion over ``dt`` (exact for the limiter's piecewise-constant profile)."""
        return MotionState(self.phi + self.phid * dt + 0.5 * self.phidd * dt * dt,
                           self.phid + self.phidd * dt, self.phidd)


def stopping_speed(distance: float, a: float, dt: float) -> float:
    """Largest speed from which braking at ``a`` in steps of ``dt`` ends exactly at ``distance``.

    The discrete form of sqrt(2 a d): with v_k = a dt k the distance covered while stopping is
    a dt^2 k (k + 1) / 2, solved for k.
    """
    if distance <= 0.0:
        return 0.0
    return a * dt * (math.sqrt(0.25 + 2.0 * distance / (a * dt * dt)) - 0.5)


class MotionLimiter:
    """Straight-line approach to a target with actuator speed and acceleration limits.

    >>> model = CkcmModel()
    >>> lim = MotionLimiter(model, v_lim=0.1, a_lim=1.0)
    >>> s = MotionState.at_rest(model.home_pose())
    >>> target = model.home_pose() + np.array([0.01, 0, 0, 0, 0, 0])
    >>> for _ in range(2000):
    ...     s = lim.step(s, target, 1e-3).advance(1e-3)
    >>> bool(np.allclose(s.phi, target, atol=1e-9)) and bool(np.allclose(s.phid, 0.0))
    True
    """

    def __init__(self, model: CkcmModel, v_lim: float, a_lim: float, approach_rate: float = 50.0) -> None:
        if not (v_lim > 0 and a_lim > 0 and approach_rate > 0):
            raise ValueError("MotionLimiter needs positive v_lim, a_lim and approach_rate")
        self.model, self.v_lim, self.a_lim = model, float(v_lim), float(a_lim)
        self.approach_rate = float(approach_rate)

    def step(self, state: MotionState, target: Optional[Array], dt: float) -> MotionState:
        """The acceleration to hold over the next ``dt`` from ``state``; returns the state with it set.

        ``target`` None means: brake to rest.
        """
        J = self.model.jacobian(state.phi)
        v = state.phid
        if target is None:
            v_des = np.zeros(6)
        else:
            e = np.asarray(target, dtype=float) - state.phi
            n = float(np.max(np.abs(J @ e)))          # largest actuator travel to the target [m]
            if n < 1e-12:
                v_des = np.zeros(6)
                if float(np.max(np.abs(J @ v))) <= self.a_lim * dt:   # arrived: snap, no residual creep
                    return MotionState(np.array(target, dtype=float), np.zeros(6), np.zeros(6))
            else:
                # cruise at v_lim, brake at a_lim, and settle exponentially in the last
                # millimetre (rate approach_rate, at most 0.2 / dt), which cannot chatter
                speed = min(self.v_lim, stopping_speed(n, self.a_lim, dt),
                            min(self.approach_rate, 0.2 / dt) * n)
                v_des = e * (speed / n)
        a = (v_des - v) / dt
        peak = float(np.max(np.abs(J @ a)))
        if peak > self.a_lim:
            a = a * (self.a_lim / peak)
        return MotionState(state.phi, v, a)

    def at_rest(self, state: MotionState, tol: float = 1e-9) -> bool:
        """True when every actuator rate is below ``tol`` [m/s]."""
        return float(np.max(np.abs(self.model.jacobian(state.phi) @ state.phid))) <= tol


def clamp_to_workspace(model: CkcmModel, current: Array, target: Array, samples: int = 32,
                       refine: int = 12) -> tuple[Array, bool]:
    """Return (target or the last workspace pose on the segment current -> target, clamped?).

    ``current`` must be inside the workspace. The segment is sampled (one batched workspace check) and
    the first crossing refined by bisection.
    """
    target = np.asarray(target, dtype=float)
    if bool(model.check_workspace(target).ok):
        return target, False
    current = np.asarray(current, dtype=float)
    s = np.linspace(0.0, 1.0, samples + 1)[1:]
    ok = model.check_workspace(current + s[:, None] * (target - current)).ok
    bad = int(np.argmin(ok))                      # first failing sample (the last one fails for sure)
    lo, hi = (s[bad - 1] if bad > 0 else 0.0), s[bad]
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if bool(model.check_workspace(current + mid * (target - current)).ok):
            lo = mid
        else:
            hi = mid
    return current + lo * (target - current), True
