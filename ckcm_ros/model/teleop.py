"""Teleoperation: the master stream as a moving target, followed with jerk-limited motion.

Numpy, and two compiled functions (numba, compiled at import): the master's line fit
(`_line_fit`) and the follower's limits (`box_limits`).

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
pose (which is inside) to the target, to the last pose that passes ``CkcmModel.in_workspace``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import types as nt

from .ckcm import CkcmModel
from .compiling import eager
from .motion import Limits, Motion, MotionState, Planner, Rest, pose_error

Array = np.ndarray
#: the share of the box that `box_limits` gives every coordinate, moving or not
SHAPE_FLOOR = 0.05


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
        # the window's samples are rows lo..hi-1 of these buffers (stamps [ns], poses)
        self._t = np.empty(64, dtype=np.int64)
        self._p = np.empty((64, 6))
        self._lo = self._hi = 0
        self._velocity: Array | None = None

    def __len__(self) -> int:
        return self._hi - self._lo

    def clear(self) -> None:
        """Forget every sample."""
        self._lo = self._hi = 0
        self._velocity = None

    def add(self, t_ns: int, phi: Array) -> None:
        """A sample stamped ``t_ns`` (not older than the latest).

        Angles are unwrapped against the latest sample, so a master crossing alpha = pi is a
        continuous motion.
        """
        phi = np.asarray(phi, dtype=float)
        t_ns = int(t_ns)
        if len(self):
            latest = self._p[self._hi - 1]
            phi = latest + pose_error(phi, latest)
            if t_ns == self._t[self._hi - 1]:  # the same instant again: the newer value counts
                self._hi -= 1
        if self._hi == len(self._t):  # the buffers' end: the window to their start, or more room
            n = len(self)
            cap = len(self._t) * (2 if n > len(self._t) // 2 else 1)
            t, p = np.empty(cap, dtype=np.int64), np.empty((cap, 6))
            t[:n], p[:n] = self._t[self._lo : self._hi], self._p[self._lo : self._hi]
            self._t, self._p, self._lo, self._hi = t, p, 0, n
        self._t[self._hi], self._p[self._hi] = t_ns, phi
        self._hi += 1
        while self._t[self._lo] < t_ns - self.window_ns:
            self._lo += 1
        self._velocity = None

    def samples(self) -> list[tuple[int, Array]]:
        """The samples of the window, oldest first."""
        return [(int(self._t[k]), self._p[k].copy()) for k in range(self._lo, self._hi)]

    @property
    def latest(self) -> tuple[int, Array]:
        """The newest sample (stamp [ns], pose)."""
        return int(self._t[self._hi - 1]), self._p[self._hi - 1].copy()

    def velocity(self) -> Array:
        """The master's velocity over the window (zero with fewer than three samples or a step)."""
        if self._velocity is None:
            self._velocity = np.zeros(6)
            if len(self) >= 3:
                window = slice(self._lo, self._hi)
                v, on_line = _line_fit(self._t[window], self._p[window], self.weights, self.jump)
                if on_line:
                    self._velocity = v
        return self._velocity

    def target(self, t_ns: int) -> tuple[Array, Array]:
        """(pose, velocity) of the master at ``t_ns``."""
        t_last, p = self.latest
        v = self.velocity()
        age = min(max(0, t_ns - t_last), self.window_ns) * 1e-9
        return p + v * age, v


@eager(
    nt.Tuple((nt.float64[::1], nt.boolean))(
        nt.int64[::1], nt.float64[:, ::1], nt.float64[::1], nt.float64
    ),
    error_model="numpy",
)
def _line_fit(t_ns, p, weights, jump):
    """Slopes v (6,) of the least-squares lines through the samples p (n, 6) at t_ns (n,) [ns].

    And True if every sample lies within ``jump`` of its line (the distance per coordinate times
    ``weights``); False if not, if the stamps are all equal, or if anything is not finite.
    Compiled: the same fit in numpy cost 38 us a step (`timeit`), a tenth of the teleop step's
    samples in a profile (docs/loop_bench.md).
    """
    n = t_ns.shape[0]
    v = np.zeros(6)
    t = np.empty(n)
    mean = 0.0
    for i in range(n):
        t[i] = (t_ns[i] - t_ns[n - 1]) * 1e-9
        mean += t[i]
    mean /= n
    var = 0.0
    for i in range(n):
        t[i] -= mean
        var += t[i] * t[i]
    if not var > 0.0:
        return v, False
    on_line = True
    for k in range(6):
        pm = 0.0
        for i in range(n):
            pm += p[i, k]
        pm /= n
        slope = 0.0
        for i in range(n):
            slope += t[i] * (p[i, k] - pm)
        v[k] = slope / var
        for i in range(n):
            on_line &= abs((p[i, k] - pm - t[i] * v[k]) * weights[k]) <= jump
    return v, on_line


@eager(
    nt.float64[:, ::1](
        nt.float64[:, ::1], nt.float64[::1], nt.float64[::1], nt.float64[:, ::1], nt.float64
    ),
    error_model="numpy",
)
def box_limits(J, limits, weights, directions, floor):
    """Per-coordinate bounds b = c shape with max_i sum_j abs(J_ij) b_j = limit, one per limit.

    The row sums of eq (26), ldot = J phidot: any rate vector inside the box keeps every
    actuator rate within the limit at the pose of J. One box per limit (e.g. the speed,
    acceleration and jerk of `Limits`), rows of the result; all NaN if J holds a NaN.

    The shape goes along the rows of ``directions``, each scaled to a largest weighted part of 1:
    ``weights`` converts the coordinates to one scale (1 for metres, a radius for radians), and
    ``floor`` keeps a share of the budget for every coordinate, so that none has a zero limit. A
    row that is zero (within 1e-12) or not finite adds nothing.

    Compiled, as one function (each compiled function adds about 0.4 s to a cold start): in numpy
    the shape and the box cost 25 us a step (`timeit`).
    """
    shape = np.full(6, floor)
    for r in range(directions.shape[0]):
        peak, finite = 0.0, True
        for k in range(6):
            w = abs(directions[r, k]) * weights[k]
            finite &= math.isfinite(w)
            peak = max(peak, w)
        if finite and peak > 1e-12:
            for k in range(6):
                shape[k] += abs(directions[r, k]) * weights[k] / peak
    for k in range(6):
        shape[k] /= weights[k]
    peak = 0.0
    for i in range(6):
        row = 0.0
        for j in range(6):
            row += abs(J[i, j]) * shape[j]
        if row > peak or row != row:  # a larger row, or NaN (which then stays)
            peak = row
    out = np.empty((limits.shape[0], 6))
    for k in range(limits.shape[0]):
        for j in range(6):
            out[k, j] = limits[k] * (shape[j] / peak)
    return out


class TeleopFollower:
    """Jerk-limited following of a moving target, and braking, within actuator limits through J.

    Every call plans from the current setpoint state (so a mode change or a new target never
    jumps): the per-coordinate limits are :func:`box_limits` at the current pose, shaped
    along the error to the target, the target velocity and the current velocity.
    """

    def __init__(self, model: CkcmModel, limits: Limits) -> None:
        self.model, self.limits = model, limits
        self.weights = pose_weights(model)
        self._limits = np.array(limits, dtype=np.float64)
        self.planner = Planner()

    def box(self, state: MotionState, *directions: Array) -> tuple[Array, Array, Array]:
        """Per-coordinate (speed, acceleration, jerk) limits at the state's pose."""
        J = self.model.jacobian(state.phi)
        rows = np.array(directions, dtype=np.float64)
        return tuple(box_limits(J, self._limits, self.weights, rows, SHAPE_FLOOR))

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
    if bool(model.in_workspace(target)):
        return target, False
    current = np.asarray(current, dtype=float)
    s = np.linspace(0.0, 1.0, samples + 1)[1:]
    ok = model.in_workspace(current + s[:, None] * (target - current))
    bad = int(np.argmin(ok))  # first failing sample (the last one fails for sure)
    lo, hi = (s[bad - 1] if bad > 0 else 0.0), s[bad]
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        if bool(model.in_workspace(current + mid * (target - current))):
            lo = mid
        else:
            hi = mid
    return current + lo * (target - current), True
