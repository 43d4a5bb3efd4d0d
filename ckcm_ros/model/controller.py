"""The control law of ``inverse_dynamics_node``.

Computed torque at the mid-step state, the setpoint buffer with its extrapolation, the braking
setpoint of a silent setpoint stream, and the blend back onto a stream that resumes.

| piece | paper |
|---|---|
| `computed_torque` | tau = J^-T (D a + h + G) (eqs 45, 56; eq 57 drops h) at the mid-step state |
| | a = phidd_d + Kd e' + Kp e, e = phi_d - phi (computed torque) |
| `hold` | tau = J^-T G at the measured pose (gravity compensation, eq 43) |
| `Brake` | phid = phid0 g(s), the fastest actuator (ldot = J phid, eq 26) within a_max and j_max |
| `Blend` | a resumed stream + (o + b1 s + b2 s^2) exp(-s / tau): no jump back onto it |
| `stable_gains` | Jury criterion of the sampled double integrator under zero-order hold |
| `outside_workspace` | a measured pose the machine cannot take (`check_workspace`, eqs 11, 29) |

The values of the 1 kHz path (`Setpoint`, `Measured`, `Lookup`, `Command`) are slotted dataclasses,
not frozen ones (a frozen one costs 3 x to build), and are never modified once built.

The command is held over one control period h (zero-order hold). Evaluating D, h, G at the state
predicted for mid-step makes the mean plant acceleration over the step equal ``a`` to second order.

Gain bound (`stable_gains`): per axis the linearised error e obeys e'' = -kp e - kd e' with the
acceleration held over each period h, i.e. x_{k+1} = A x_k with x = (e, e') and

    A = [[1 - kp h^2 / 2, h - kd h^2 / 2], [-kp h, 1 - kd h]],
    tr A = 2 - kd h - kp h^2 / 2,  det A = 1 - kd h + kp h^2 / 2.

Jury's conditions for z^2 - tr z + det: 1 - tr + det = kp h^2 > 0; 1 + tr + det = 4 - 2 kd h > 0,
so kd < 2 / h; abs(det) < 1, so kp < 2 kd / h (and kd h < 2 + kp h^2 / 2, implied). The nodes
accept gains with ``STABILITY_MARGIN`` below both limits.

>>> from ckcm_ros.model import CkcmModel
>>> model = CkcmModel()
>>> phi = model.home_pose()
>>> cmd = hold(model, Measured(0, model.inverse_kinematics(phi), phi, np.zeros(6)))
>>> bool(np.all(cmd.rate == 0.0))
True
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from .ckcm import CkcmModel, MeasuredState
from .dynamics import ForceSplit
from .geometry import wrap_angle

Array = np.ndarray
_ZERO6 = np.zeros(6)

#: the nodes accept gains up to this fraction of the stability limits of `stable_gains`
STABILITY_MARGIN = 0.5
#: no mid-step prediction over control periods longer than this (a stalled or jumping stream)
MAX_PREDICTION_NS = 100_000_000
#: a blend's own peak actuator speed and acceleration, as fractions of v_max and a_max (`Blend`)
BLEND_SPEED = 0.1
BLEND_ACCEL = 0.5
#: a blend ends this many of its time constants after the switch (the offset then about 1e-6 of o)
BLEND_SPAN = 20.0
#: an answer is carried forward to the next one only over this gap (longer: no command between)
MAX_CARRY_NS = 20_000_000
#: consecutive answers h apart may differ from the carried one by this x a_max h^2 in pose and
#: x a_max h in rate (pose units: m and rad) before the new one is blended in
CARRY_TOLERANCE = 4.0
#: a measured actuator length may lie this far beyond a stroke end (a length sensor's error at an
#: end-stop) [m]; the other workspace limits of a measured pose are strict
STROKE_SLACK = 1e-4


@dataclass(slots=True)
class Setpoint:
    """Desired pose phi, Euler-angle rates phid and accelerations phidd (6,) [m, rad, /s, /s^2]."""

    phi: Array
    phid: Array
    phidd: Array

    @classmethod
    def at_rest(cls, phi: Array) -> Setpoint:
        """The setpoint standing still at pose phi."""
        return cls(phi, _ZERO6, _ZERO6)

    def extrapolate(
        self, h: float, accel_time: float | None = None, ramp: float = 0.0
    ) -> Setpoint:
        """The state h [s] later: accelerating for ``accel_time`` [s], then at constant speed.

        All of h accelerates if ``accel_time`` is None. A setpoint's acceleration holds for its
        own period only: carried on for longer it would drive the rates past the actuator limits.
        It then ends over ``ramp`` [s], linearly (constant jerk), rather than at once: a step of
        the acceleration is a step of the commanded force (the inertial term D phidd, eq 45).
        """
        a = self.phidd
        ta = h if accel_time is None else min(h, accel_time)
        w = min(h - ta, ramp)  # on the ramp, where the acceleration falls from a to 0
        if w <= 0.0:  # gains per unit acceleration of the rate (dv) and of the pose (dx)
            dv, dx, now = ta, ta * (h - 0.5 * ta), 1.0 if ta >= h else 0.0
        else:
            k = w / ramp
            dv = ta + w * (1.0 - 0.5 * k)
            dx = ta * (0.5 * ta + w) + w * w * (0.5 - k / 6.0) + dv * (h - ta - w)
            now = 1.0 - k
        acc = a if now >= 1.0 else (a * now if now > 0.0 else _ZERO6)
        return Setpoint(self.phi + self.phid * h + a * dx, self.phid + a * dv, acc)


@dataclass(frozen=True)
class Brake:
    """A jerk-limited stop to rest along the rate of ``start`` (its acceleration taken as ended).

    phid(s) = phid0 g(s): g falls from 1 to 0 with the fastest actuator (L = max_i abs(ldot_i),
    ldot = J phid0, eq 26) decelerating at most at ``a_max`` and changing its deceleration at most
    at ``j_max``: the deceleration ramps in over ``ramp``, holds for ``hold`` (a stop long enough
    to reach a_max) and ramps out, so neither the commanded rate nor the force steps. The stop
    lasts ``duration`` = 2 ramp + hold and covers phid0 x duration / 2.
    """

    start: Setpoint
    ramp: float
    hold: float

    @classmethod
    def of(cls, model: CkcmModel, start: Setpoint, a_max: float, j_max: float) -> Brake:
        """The time-optimal such stop from ``start`` within ``a_max`` and ``j_max``."""
        top = float(np.max(np.abs(model.actuator_velocities(start.phi, start.phid))))
        if top <= 0.0:
            return cls(start, 0.0, 0.0)
        a, j = a_max / top, j_max / top  # in units of g: g' >= -a, abs(g'') <= j
        ramp = min(a / j, 1.0 / np.sqrt(j))
        return cls(start, float(ramp), max(0.0, 1.0 / a - ramp))

    @property
    def duration(self) -> float:
        """The stop's length [s]."""
        return 2.0 * self.ramp + self.hold

    def sample(self, s: float) -> Setpoint:
        """The braking setpoint s [s] after its start (at rest from ``duration`` on)."""
        p0, v0 = self.start.phi, self.start.phid
        tr, th, end = self.ramp, self.hold, self.duration
        if s >= end or end <= 0.0:
            return Setpoint.at_rest(p0 + v0 * (0.5 * end))
        s = max(s, 0.0)
        j = 1.0 / (tr * (tr + th))  # g's jerk on the ramps: they and the hold take 1 off g
        if s < tr:  # g, its integral G and g'
            g, big, dg = 1.0 - 0.5 * j * s * s, s - j * s**3 / 6.0, -j * s
        elif s < tr + th:
            u, g1 = s - tr, 1.0 - 0.5 * j * tr * tr
            g, dg = g1 - j * tr * u, -j * tr
            big = tr - j * tr**3 / 6.0 + g1 * u - 0.5 * j * tr * u * u
        else:
            w = end - s
            g, big, dg = 0.5 * j * w * w, 0.5 * end - j * w**3 / 6.0, -j * w
        return Setpoint(p0 + v0 * big, v0 * g, v0 * dg)


@dataclass(frozen=True)
class Blend:
    """The offset of a stream's answers from the answer carried over its switch, decaying to 0.

    When the setpoint for a time comes from another source than the answer before it (a stream
    that resumes after the buffer extrapolated or braked, one that restarted), the two disagree,
    and switching at once would command a jump. The answer is the new one plus an offset that
    starts at the difference (pose ``o``, rate ``v``, acceleration ``a``) and decays critically
    damped:

        offset(s) = (o + b1 s + b2 s^2) exp(-s / tau),
        b1 = v + o / tau,  b2 = (a + 2 b1 / tau - o / tau^2) / 2,

    so that pose, rate and acceleration stay continuous: the commanded force (eq 45) does not step
    either. ``tau`` keeps the offset's own peak actuator speed from o (``o / (tau e)`` in length,
    eq 26) within BLEND_SPEED x v_max and its acceleration from o and v (``o / tau^2 + 2 v /
    tau``, in actuator lengths and rates) within BLEND_ACCEL x a_max; the acceleration from ``a``
    starts where the carried answer's was. A stall of 60 ms in a move at 0.9 a_max leaves the
    answers 0.75 mm and 0.02 m/s behind the stream: tau is then about 0.04 s, and the answers are
    back on it to 1 um within about 0.5 s.
    """

    t0_ns: int
    o: Array
    b1: Array
    b2: Array
    tau: float

    @classmethod
    def of(
        cls,
        model: CkcmModel,
        t0_ns: int,
        carried: Setpoint,
        new: Setpoint,
        v_max: float,
        a_max: float,
    ) -> Blend:
        """The blend at t0_ns from the answer ``new`` back to ``carried`` (both for t0_ns)."""
        o = carried.phi - new.phi
        o[3:] = wrap_angle(o[3:])
        l_c, ld_c = model.actuator_state(carried.phi, carried.phid)
        l_n, ld_n = model.actuator_state(new.phi, new.phid)
        dl, dld = float(np.max(np.abs(l_c - l_n))), float(np.max(np.abs(ld_c - ld_n)))
        k = BLEND_ACCEL * a_max  # o / tau^2 + 2 v / tau <= k:
        tau = max(dl / (BLEND_SPEED * v_max * np.e), (dld + np.sqrt(dld * dld + k * dl)) / k, 1e-3)
        b1 = carried.phid - new.phid + o / tau
        b2 = 0.5 * (carried.phidd - new.phidd + 2.0 * b1 / tau - o / (tau * tau))
        return cls(t0_ns, o, b1, b2, float(tau))

    def done(self, t_ns: int) -> bool:
        """True once the offset is negligible (BLEND_SPAN time constants after the switch)."""
        return (t_ns - self.t0_ns) * 1e-9 > BLEND_SPAN * self.tau

    def apply(self, t_ns: int, sp: Setpoint) -> Setpoint:
        """The setpoint ``sp`` for t_ns with the offset added (pose, rate and acceleration)."""
        s = (t_ns - self.t0_ns) * 1e-9
        k = 1.0 / self.tau
        q = self.o + (self.b1 + self.b2 * s) * s
        dq = self.b1 + (2.0 * s) * self.b2
        e = np.exp(-s * k)
        return Setpoint(
            sp.phi + q * e,
            sp.phid + (dq - k * q) * e,
            sp.phidd + (2.0 * self.b2 - (2.0 * k) * dq + (k * k) * q) * e,
        )


@dataclass(slots=True)
class Lookup:
    """What `SetpointBuffer.lookup` found for a time.

    A setpoint (None: wait for it) and whether the stream is stale (the setpoint is then a braking
    one).
    """

    setpoint: Setpoint | None
    stale: bool = False


class SetpointBuffer:
    """The latest ``keep`` setpoints by stamp [ns], the stream's period, and a time's setpoint.

    The setpoint for a time is exact, extrapolated from the latest older one, a braking stop once
    the stream is older than the timeout (and the extrapolation has ended its acceleration), or
    None while the setpoint for that time is still due.
    The extrapolation keeps the latest setpoint's acceleration for one period, ends it at the
    actuator jerk limit j_max (over max_i abs(J phidd)_i / j_max, eq 26, to first order in the
    motion), then keeps the speed. A stream that is one period late then changes the commanded
    force by the jerk of one period, not by its whole inertial term; and the speed stays below
    that of any plan that keeps within j_max, a_max and v_max (such a plan ends its acceleration
    no faster).

    The period is the shortest gap between the buffered stamps: a stream that resumes after a gap
    (its node stalled, its messages were dropped) keeps its own period. Taken from the last gap
    alone, the period after a 50 ms stall would carry the latest setpoint's acceleration on for
    50 ms, to 0.1 m/s beyond its speed.

    Consecutive answers never jump: the last answer, carried forward at its acceleration, is what
    the next one must agree with (to CARRY_TOLERANCE x a_max x dt^2 in pose, x a_max x dt in
    rate). One that does not (the stream resumed after the buffer extrapolated through a stall,
    or braked) is blended in from the carried answer (`Blend`). From one of the stream's own
    setpoints to the next nothing is checked: the stream's continuity is its node's.
    """

    def __init__(
        self,
        model: CkcmModel,
        a_max: float,
        keep: int = 16,
        v_max: float | None = None,
        j_max: float | None = None,
    ) -> None:
        self.model, self.a_max, self.keep = model, a_max, keep
        self.v_max = model.params.v_max if v_max is None else v_max
        self.j_max = model.params.j_max if j_max is None else j_max
        self.setpoints: dict[int, Setpoint] = {}  # in stamp order (see `add`)
        self._gaps: deque[int] = deque(maxlen=keep - 1)  # between consecutive buffered stamps
        self.period_ns: int | None = None
        self._brake: tuple[int, Brake] | None = (
            None  # (stamp of the setpoint it starts from, brake)
        )
        self._ramp: tuple[int, float] | None = None  # (stamp, its acceleration's ramp-down [s])
        self._answer: tuple[int, Setpoint] | None = None  # the last answer and its time
        self._exact = False  # the last answer was the stream's own setpoint, unblended
        self.blend: Blend | None = None

    def __bool__(self) -> bool:
        return bool(self.setpoints)

    def latest(self) -> Setpoint | None:
        """The setpoint with the latest stamp, None if the buffer is empty."""
        return self.setpoints[max(self.setpoints)] if self.setpoints else None

    def clear(self) -> None:
        """Forget the setpoints, the brake, the last answer and its blend (not the period)."""
        self.setpoints.clear()
        self._gaps.clear()
        self._brake = None
        self._ramp = None
        self._answer = None
        self._exact = False
        self.blend = None

    def add(self, t: int, sp: Setpoint) -> bool:
        """Store the setpoint stamped t; False if t is older than the latest.

        In that case the buffer is cleared first: a stream that goes back in time restarted.
        """
        forward = True
        if self.setpoints:
            latest = next(reversed(self.setpoints))
            if t < latest:
                self.clear()
                forward = False
            elif t > latest:
                self._gaps.append(t - latest)  # the oldest gap leaves with the oldest setpoint
                self.period_ns = min(self._gaps)
        self.setpoints[t] = sp  # t is the latest: the keys stay in stamp order
        if len(self.setpoints) > self.keep:
            del self.setpoints[next(iter(self.setpoints))]
        return forward

    def lookup(self, t: int, timeout_ns: int, wait: bool = True) -> Lookup:
        """The setpoint for time t, blended in from the last answer if the two disagree.

        ``wait``: return None while the setpoint stamped t is due (a full period after the latest),
        rather than extrapolate. A time before every setpoint (the stream is ahead of the measured
        states) gets the earliest setpoint extrapolated back to it, if that is at most the timeout
        back; further back none (``wait``) or the earliest setpoint as it is: extrapolated back
        over a long gap, a setpoint leaves the workspace or overflows.
        """
        found = self._find(t, timeout_ns, wait)
        raw = found.setpoint
        if raw is None:
            return found
        exact = raw is self.setpoints.get(t)
        if exact and self._exact:  # the stream from one of its setpoints to the next: its own
            self._answer = (t, raw)
            return found
        sp = raw
        if self.blend is not None:
            if self.blend.done(t):
                self.blend = None
            else:
                sp = self.blend.apply(t, raw)
        carried = self._carried(t)
        if carried is not None and self._disagree(*carried, sp):
            self.blend = Blend.of(self.model, t, carried[0], raw, self.v_max, self.a_max)
            sp = self.blend.apply(t, raw)  # the carried pose and rate
        self._answer = (t, sp)
        self._exact = exact and self.blend is None
        return Lookup(sp, found.stale)

    def _carried(self, t: int) -> tuple[Setpoint, float] | None:
        """The last answer carried forward to t at its acceleration, and over how long [s].

        None if there is no answer within MAX_CARRY_NS before t.
        """
        if self._answer is None:
            return None
        t1, sp = self._answer
        if not 0 < t - t1 <= MAX_CARRY_NS:
            return None
        h = (t - t1) * 1e-9
        return sp.extrapolate(h), h

    def _disagree(self, carried: Setpoint, h: float, sp: Setpoint) -> bool:
        """True if ``sp`` is not what the carried answer explains h [s] on (see the class)."""
        d = carried.phi - sp.phi
        d[3:] = wrap_angle(d[3:])
        tol = CARRY_TOLERANCE * self.a_max * h
        return bool(
            np.max(np.abs(d)) > tol * h + 1e-12 or np.max(np.abs(carried.phid - sp.phid)) > tol
        )

    def _find(self, t: int, timeout_ns: int, wait: bool) -> Lookup:
        """The stream's own setpoint for t (`lookup` without the blend)."""
        sp = self.setpoints.get(t)
        if sp is not None:
            return Lookup(sp)
        if not self.setpoints:
            return Lookup(None)
        older = [s for s in self.setpoints if s <= t]
        if not older:
            earliest = min(self.setpoints)
            if earliest - t <= timeout_ns:
                return Lookup(self.setpoints[earliest].extrapolate((t - earliest) * 1e-9))
            return Lookup(None if wait else self.setpoints[earliest])
        latest = max(older)
        age = t - latest
        p = self.period_ns
        hold = (p or 0) * 1e-9  # a setpoint's acceleration lasts its period
        if age > timeout_ns:  # the stream stopped: brake to rest from where it was
            # once the extrapolation has ended the acceleration (the brake starts at rest in it)
            begin = max(timeout_ns * 1e-9, hold + self._ramp_of(latest))
            if age * 1e-9 <= begin:
                return Lookup(self._extrapolate(latest, age * 1e-9, hold), stale=True)
            if self._brake is None or self._brake[0] != latest:
                start = self._extrapolate(latest, begin, hold)
                self._brake = (latest, Brake.of(self.model, start, self.a_max, self.j_max))
            return Lookup(self._brake[1].sample(age * 1e-9 - begin), stale=True)
        if wait and p is not None and age > 0 and age >= p - p // 100:
            return Lookup(None)  # the setpoint for t is still on its way
        return Lookup(self._extrapolate(latest, age * 1e-9, hold))

    def _extrapolate(self, stamp: int, h: float, accel_time: float) -> Setpoint:
        """The setpoint stamped ``stamp`` h [s] on (see the class)."""
        sp = self.setpoints[stamp]
        if h <= accel_time:
            return sp.extrapolate(h)
        return sp.extrapolate(h, accel_time, self._ramp_of(stamp))

    def _ramp_of(self, stamp: int) -> float:
        """How long the setpoint stamped ``stamp`` takes to end its acceleration at j_max [s].

        max_i abs(J phidd)_i / j_max (eq 26), computed once per setpoint.
        """
        if self._ramp is None or self._ramp[0] != stamp:
            sp = self.setpoints[stamp]
            lddot = self.model.actuator_velocities(sp.phi, sp.phidd)  # J phidd
            self._ramp = (stamp, float(np.max(np.abs(lddot))) / self.j_max)
        return self._ramp[1]


@dataclass(slots=True)
class Measured:
    """A measured state: stamp [ns], actuator lengths [m], the pose and Euler rates behind them."""

    t_ns: int
    lengths: Array
    phi: Array
    phid: Array


@dataclass(frozen=True)
class Gains:
    """Diagonal computed-torque gains Kp [1/s^2] and Kd [1/s] on (x, y, z, alpha, beta, gamma)."""

    kp: Array
    kd: Array

    @classmethod
    def of(cls, kp_linear: float, kd_linear: float, kp_angular: float, kd_angular: float) -> Gains:
        """Gains per pose coordinate: the linear ones for x, y, z, the angular ones for angles."""
        return cls(
            np.array([kp_linear] * 3 + [kp_angular] * 3, dtype=float),
            np.array([kd_linear] * 3 + [kd_angular] * 3, dtype=float),
        )


@dataclass(slots=True)
class Command:
    """Actuator command: setpoint lengths [m] and rates [m/s], force tau [N] and force terms.

    The force terms are those of the feedforward at the setpoint (or of the hold command).
    """

    length: Array
    rate: Array
    tau: Array
    terms: ForceSplit


def stable_gains(kp: float, kd: float, h: float, margin: float = 1.0) -> str | None:
    """None if (kp, kd) keeps the sampled loop of period h [s] stable; else the reason.

    Stable with ``margin`` (<= 1) of the Jury limits kd < 2 / h, kp < 2 kd / h (module docstring).
    """
    kd_max = margin * 2.0 / h
    if kd >= kd_max:
        return f"kd = {kd:g} 1/s is not below {kd_max:g} 1/s ({margin:g} x 2 / dt at dt = {h:g} s)"
    kp_max = margin * 2.0 * kd / h
    if kp >= kp_max:
        return (
            f"kp = {kp:g} 1/s^2 is not below {kp_max:g} 1/s^2 ({margin:g} x 2 kd / dt at "
            f"kd = {kd:g} 1/s, dt = {h:g} s)"
        )
    return None


def pose_jump(
    phi0: Array, phid0: Array, phi1: Array, phid1: Array, dt: float, tol: float, acc: float
) -> str | None:
    """None if the pose step phi0 -> phi1 over dt [s] is what the measured rates explain.

    Else the reason. The rates explain the step by the trapezoid rule (exact at constant
    acceleration) up to ``tol`` + ``acc`` dt^2 per coordinate. A forward kinematics that changed
    assembly mode between two measurements fails this: its pose jumps while the lengths, and so
    J^-1 ldot, change little.
    """
    d = phi1 - phi0 - 0.5 * (phid0 + phid1) * dt
    allowed = tol + acc * dt * dt
    worst = float(np.abs(d).max())
    if worst > allowed:  # (the 1 kHz path ends above) an angle may have wrapped
        d[3:] = wrap_angle(d[3:])
        worst = float(np.abs(d).max())
    if worst > allowed:
        return (
            f"the pose stepped {worst:.3g} (m or rad) more than the measured rates explain "
            f"over {dt:.6g} s (at most {allowed:.3g})"
        )
    return None


def outside_workspace(model: CkcmModel, ms: MeasuredState) -> str | None:
    """None if the pose of a measured state is one the machine can take; else why not.

    The machine cannot take a pose outside the workspace (`CkcmModel.check_workspace`): its
    actuators end at their strokes, its universal joints at joint_angle_max, and a pose beyond
    either has valid-looking lengths only on another assembly mode of the forward kinematics (the
    mirror pose through the base, a leg swung through a platform) or from a faulty sensor. The
    verdict is the one the forward kinematics already made (``ms.in_workspace``); only when it
    refuses the pose is the stroke judged again, with STROKE_SLACK for the sensor at an end-stop.
    """
    if bool(ms.in_workspace):
        return None
    report = model.check_workspace(ms.pose)
    p = model.params
    beyond = bool(
        np.any(report.lengths < p.l_min - STROKE_SLACK)
        or np.any(report.lengths > p.l_max + STROKE_SLACK)
    )
    if bool(replace(report, stroke=report.stroke & beyond).ok):
        return None
    return "measured pose outside the workspace: " + "; ".join(model.workspace_reasons(ms.pose))


def computed_torque(
    model: CkcmModel,
    measured: Measured,
    sp: Setpoint,
    gains: Gains,
    scale: float = 1.0,
    period_ns: int = 0,
    midpoint: bool = True,
    feedback: bool = True,
    simplified: bool = False,
) -> Command:
    """The command for one control period.

    Feedback scaled by ``scale`` (0..1, the resume ramp), the dynamics at the state predicted for
    mid-step (``midpoint``, over ``period_ns``), at the setpoint without ``feedback``. Raises
    `numpy.linalg.LinAlgError` only if J is singular at both the predicted and the measured state.
    """
    phi, phid = measured.phi, measured.phid
    a = sp.phidd.copy()
    if feedback and scale > 0.0:
        e = sp.phi - phi
        e[3:] = wrap_angle(e[3:])
        a += scale * (gains.kd * (sp.phid - phid) + gains.kp * e)
    if midpoint and 0 < period_ns <= MAX_PREDICTION_NS:
        h = 0.5 * period_ns * 1e-9
        phi_c, phid_c = phi + phid * h + 0.5 * a * h * h, phid + a * h
    else:
        phi_c, phid_c = phi, phid
    if not feedback:
        phi_c, phid_c = sp.phi, sp.phid
    # one batched model call: [0] the command (computed torque), [1] the feedforward at the
    # setpoint
    both = model.actuator_forces(
        np.array([phi_c, sp.phi]),
        np.array([phid_c, sp.phid]),
        np.array([a, sp.phidd]),
        simplified=simplified,
    )
    if not both.ok[0]:  # the predicted mid-step state is singular: use the measured
        both = model.actuator_forces(
            np.array([phi, sp.phi]),
            np.array([phid, sp.phid]),
            np.array([a, sp.phidd]),
            simplified=simplified,
        )
        if not both.ok[0]:
            raise np.linalg.LinAlgError("J is singular at the predicted and the measured state")
    return Command(
        *model.actuator_state(sp.phi, sp.phid),
        both.total[0],
        ForceSplit(*(term[1] for term in both)),
    )


def hold(model: CkcmModel, measured: Measured, simplified: bool = False) -> Command:
    """The safe hold: gravity compensation at the measured pose, at rest."""
    terms = model.actuator_forces(measured.phi, _ZERO6, _ZERO6, simplified=simplified)
    return Command(measured.lengths, _ZERO6, terms.total, terms)
