"""Teleoperation: the master stream as a moving target, followed with jerk-limited motion.

Pure numpy.

The master arm's pose stream is a target, not a setpoint: it may jump, stall, jitter or leave the
workspace. :class:`MasterEstimate` keeps the samples of the last ``window`` seconds and estimates
the master's pose now and its velocity (a least-squares line through the samples, so jitter of the
arrival times and dropped samples do not matter as long as the stamps are the sampling times). A
window whose samples do not lie on a line within ``jump`` (a step of the master, a glitch) gives
velocity zero: the target is then a pose to stop at, which the time-optimal profile reaches without
overshoot.

:class:`TeleopFollower` re-plans every step, from the current setpoint state to that target state
(pose and velocity, zero acceleration), a time-optimal jerk-limited trajectory (:mod:`.motion`)
within per-coordinate limits that keep every actuator within its limits through J at the current
pose. With no target it brakes to rest at the same limits: a stale master stream or a mode change
ends in a smooth stop.

:func:`clamp_to_workspace` moves an out-of-workspace target back onto the segment from the current
pose (which is inside) to the target, to the last pose that passes ``CkcmModel.check_workspace``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .ckcm import CkcmModel
from .motion import (
    Limits,
    Motion,
    MotionState,
    Planner,
    Rest,
    box_limits,
    motion_shape,
    pose_error,
)

Array = np.ndarray


def pose_weights(model: CkcmModel) -> Array:
    """Scale of the pose coordinates in metres.

    1 for x, y, z; the payload joint radius r_A for the angles (a rotation by 1 mrad moves the
    payload joints by about r_A mm).
    """
    r = model.params.r_A
    return np.array([1.0, 1.0, 1.0, r, r, r])


class MasterEstimate:
    """The master's pose and velocity from the samples of the last ``window`` seconds.

    The velocity is the slope of the least-squares line through the samples (per coordinate); if a
    sample lies further than ``jump`` [m, angles scaled by ``weights``] from that line, the window
    holds a step rather than a motion and the velocity is zero. The pose now is the latest sample
    moved on at that velocity for its age (at most one window: a stalled stream is not extrapolated
    further).
    """

    def __init__(self, weights: Array, window: float = 0.02, jump: float = 5e-4) -> None:
        if not (window > 0.0 and jump > 0.0):
            raise ValueError("MasterEstimate needs a positive window and jump")
        self.weights = np.asarray(weights, dtype=float)
        self.window_ns = int(round(window * 1e9))
        self.jump = float(jump)
        self._t: deque[int] = deque()
        self._p: deque[Array] = deque()
        self._velocity: Array | None = None

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        """Forget every sample."""
        self._t.clear()
        self._p.clear()
        self._velocity = None

    def add(self, t_ns: int, phi: Array) -> None:
        """A sample stamped ``t_ns`` (not older than the latest).

        Angles are unwrapped against the latest sample, so a master crossing alpha = pi is a
        continuous motion.
        """
        phi = np.asarray(phi, dtype=float)
        if self._p:
            phi = self._p[-1] + pose_error(phi, self._p[-1])
            if t_ns == self._t[-1]:  # the same instant again: the newer value counts
                self._t.pop()
                self._p.pop()
        self._t.append(int(t_ns))
        self._p.append(phi)
        while self._t[0] < t_ns - self.window_ns:
            self._t.popleft()
            self._p.popleft()
        self._velocity = None

    def samples(self) -> list[tuple[int, Array]]:
        """The samples of the window, oldest first."""
        return list(zip(self._t, self._p, strict=True))

    @property
    def latest(self) -> tuple[int, Array]:
        """The newest sample (stamp [ns], pose)."""
        return self._t[-1], self._p[-1]

    def velocity(self) -> Array:
        """The master's velocity over the window (zero with fewer than three samples or a step)."""
        if self._velocity is None:
            self._velocity = np.zeros(6)
            if len(self._t) >= 3:
                t = (np.array(self._t) - self._t[-1]) * 1e-9
                p = np.array(self._p)
                tc = t - t.mean()
                var = float(tc @ tc)
                if var > 0.0:
                    pm = p.mean(axis=0)
                    v = tc @ (p - pm) / var
                    residual = (p - pm - tc[:, None] * v) * self.weights
                    if float(np.max(np.abs(residual))) <= self.jump:
                        self._velocity = v
        return self._velocity

    def target(self, t_ns: int) -> tuple[Array, Array]:
        """(pose, velocity) of the master at ``t_ns``."""
        t_last, p = self.latest
        v = self.velocity()
        age = min(max(0, t_ns - t_last), self.window_ns) * 1e-9
        return p + v * age, v


class TeleopFollower:
    """Jerk-limited following of a moving target, and braking, within actuator limits through J.

    Every call plans from the current setpoint state (so a mode change or a new target never
    jumps): the per-coordinate limits are :func:`~.motion.box_limits` at the current pose, shaped
    along the error to the target, the target velocity and the current velocity
    (:func:`~.motion.motion_shape`).
    """

    def __init__(self, model: CkcmModel, limits: Limits) -> None:
        self.model, self.limits = model, limits
        self.weights = pose_weights(model)
        self.planner = Planner()

    def box(self, state: MotionState, *directions: Array) -> tuple[Array, Array, Array]:
        """Per-coordinate (speed, acceleration, jerk) limits at the state's pose."""
        J = self.model.jacobian(state.phi)
        shape = motion_shape(self.weights, *directions)
        return tuple(box_limits(J, self.limits, shape))

    def follow(self, state: MotionState, target: Array, target_velocity: Array) -> Motion:
        """The time-optimal trajectory to ``target`` arriving at ``target_velocity``.

        The velocity is clipped into the limits; braking if Ruckig finds none.
        """
        goal = state.phi + pose_error(target, state.phi)
        v, a, j = self.box(state, goal - state.phi, target_velocity, state.phid)
        tv = np.clip(target_velocity, -0.95 * v, 0.95 * v)
        try:
            return self.planner.move(state, goal, tv, v, a, j)
        except ValueError:
            return self.stop(state)

    def stop(self, state: MotionState) -> Motion:
        """Time-optimal jerk-limited braking to rest (rest if already there)."""
        if state.is_at_rest():
            return Rest(state.phi)
        _, a, j = self.box(state, state.phid, state.phidd)
        return self.planner.stop(state, a, j)


def clamp_to_workspace(
    model: CkcmModel, current: Array, target: Array, samples: int = 32, refine: int = 12
) -> tuple[Array, bool]:
    """Return (target or the last workspace pose on the segment current -> target, clamped?).

    ``current`` must be inside the workspace. The segment is sampled (one batched workspace check)
    and the first crossing refined by bisection.
    """
    target = np.asarray(target, dtype=float)
    if bool(model.check_workspace(target).ok):
        return target, False
    current = np.asarray(current, dtype=float)
    s = np.linspace(0.0, 1.0, samples + 1)[1:]
    ok = model.check_workspace(current + s[:, None] * (target - current)).ok
    bad = int(np.argmin(ok))  # first failing sample (the last one fails for sure)
    lo, hi = (s[bad - 1] if bad > 0 else 0.0), s[bad]
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if bool(model.check_workspace(current + mid * (target - current)).ok):
            lo = mid
        else:
            hi = mid
    return current + lo * (target - current), True
