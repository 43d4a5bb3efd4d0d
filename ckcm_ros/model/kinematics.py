"""Leg kinematics: inverse kinematics, Jacobians, forward kinematics and the workspace check.

| function | paper |
|---|---|
| `LegState` | eqs (8)-(11): q_i = R a_i + d - b_i, l_i = abs(q_i); |
| | dq_i/dphi (the U of eq 52, corrected) |
| `ik_squared_lengths` | eq (18), the expanded closed form used as a cross-check of eq (11) |
| `LegState.J` | eqs (26)-(27): J = dl/dphi, ldot = J phidot |
| `LegState.theta`, `LegState.T` | eqs (28)-(31): link elevation and its Jacobian t_ik |
| | (eq 31e corrected) |
| `forward_kinematics` | not in the paper (its ref [3]): Newton-Raphson on l(phi) = l* |
| `twist_metric`, `conditioning` | the singularity measure kappa of the mechanism (below) |
| `check_workspace` | stroke, joint angle, near-singular (kappa), Euler angles, link verticality |

The singularity measure. cond(J) of eq (26) mixes units (dl/dx is 1, dl/dalpha is in m/rad: 2.84 at
home in m, 1115 in mm) and, since J = J_omega diag(I, V) in Euler rates, it is infinite at the
parametrisation's singularity beta = +-90 deg although the mechanism is fine there. The measure
used instead, kappa, is the condition number of the map from a payload twist t = (v, omega) (in
{B}) to the leg rates, J_omega = [u_i, R a_i x u_i], with twists measured by the root mean square
speed of the six payload joints, abs(t)_G^2 = 1/6 sum_i abs(v + omega x R a_i)^2 = t^T G t:
kappa = cond(J_omega G^-1/2) = sqrt(max / min) of abs(ldot) / abs(t)_G over all twists. Both are
speeds, so kappa is dimensionless and the same in any unit of length; it does not depend on the
orientation's parametrisation (beta = 90 deg is measured apart by `geometry.euler_conditioning`);
it is 1 for a mechanism whose legs respond equally to every payload motion and infinite at a
singularity of the mechanism (some twist moves no leg). In {A} the metric is a constant of the
machine (`twist_metric`), and J_omega diag(R, R) has the rows [R^T u_i, a_i x R^T u_i].

The rotational columns use the identity dR/deta_k R^T = [V_k]x (V of eq 34), so
dq_i/deta = [V_k x R a_i]_k and dl_i/deta = (R a_i x u_i)^T V; this equals eqs (27d)-(27f) with the
misprints of docs/paper_errata.md corrected.

This is the reference implementation (pure numpy, batched); the model calls kernels.py, which the
tests compare against these functions. `LegState` still serves `CkcmModel.legs`, the link angles
and the workspace check.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .geometry import Orientation, canonical_euler, euler_conditioning, rotation_zyx

Array = np.ndarray


def rowdot(x: Array, y: Array) -> Array:
    """Dot products along the last axis of two stacks of vectors."""
    return np.add.reduce(x * y, axis=-1)


def cross(x: Array, y: Array) -> Array:
    """Cross products along the last axis (elementwise: faster than np.cross on small stacks)."""
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    y0, y1, y2 = y[..., 0], y[..., 1], y[..., 2]
    out = np.empty(np.broadcast_shapes(x.shape, y.shape))
    out[..., 0] = x1 * y2 - x2 * y1
    out[..., 1] = x2 * y0 - x0 * y2
    out[..., 2] = x0 * y1 - x1 * y0
    return out


_SKEW_INDEX = np.array([6, 5, 1, 2, 6, 3, 4, 0, 6])  # into (v0, v1, v2, -v0, -v1, -v2, 0)


def skew(v: Array) -> Array:
    """[v]x, the cross-product matrix: [v]x @ w == cross(v, w); (..., 3, 3)."""
    ext = np.concatenate([v, -v, np.zeros(v.shape[:-1] + (1,))], axis=-1)
    return ext[..., _SKEW_INDEX].reshape(v.shape[:-1] + (3, 3))


# PEP 8 lets a class that is used as a decorator take a function's name (as property and
# functools.cached_property do): @lazy reads as the attribute it makes.
class lazy:  # noqa: N801
    """A read-once attribute: computed on first access, then stored on the instance.

    No lock, unlike functools.cached_property on Python 3.11, which costs more than the small numpy
    work it guards.
    """

    def __init__(self, fn) -> None:
        self.fn, self.name, self.__doc__ = fn, fn.__name__, fn.__doc__

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        value = obj.__dict__[self.name] = self.fn(obj)
        return value


_EYE3 = np.eye(3)


class LegState:
    """Everything about the six legs at a batch of poses phi (..., 6); shared by all model terms.

    Eqs (8)-(11) and (26)-(27) for joints a (6, 3) in {A}, b (6, 3) in {B}; the rest is computed on
    first use.
    """

    def __init__(self, a: Array, b: Array, phi: Array) -> None:
        phi = np.asarray(phi, dtype=float)
        self.phi = phi
        #: eq (19) R and eq (34) V
        self.orientation = Orientation(phi[..., 3:6])
        R = self.orientation.R
        #: payload joints relative to A, in {B}: R a_i
        self.Ra = a @ R.swapaxes(-1, -2)
        #: eq (9): leg vectors q_i = R a_i + d - b_i, (..., 6, 3)
        self.q = self.Ra + (phi[..., None, 0:3] - b)
        #: eq (11): lengths (..., 6)
        self.l = np.sqrt(rowdot(self.q, self.q))
        #: unit leg directions
        self.u = self.q / self.l[..., None]
        #: eqs (26)-(27): J = dl/dphi = u^T dq/dphi, (..., 6, 6)
        self.J = self.project(self.u)

    def project(self, n: Array) -> Array:
        """n_i^T dq_i/dphi for vectors n (3,) or (..., 6, 3), (..., 6, 6).

        n_i^T dq_i/dphi = [n_i, (R a_i x n_i)^T V].

        dq_i/dphi is the identity for x, y, z and V_k x R a_i for the angles (the U of eq 52,
        corrected).
        """
        n = np.asarray(n, dtype=float)
        out = np.empty(self.l.shape + (6,))
        out[..., 0:3] = n
        out[..., 3:6] = (
            self.Ra @ skew(n) if n.ndim == 1 else cross(self.Ra, n)
        ) @ self.orientation.V
        return out

    @lazy
    def U(self) -> Array:
        """dq_i/dphi (..., 6, 3, 6)."""
        U = np.empty(self.q.shape + (6,))
        U[..., 0:3] = _EYE3
        U[..., 3:6] = -(skew(self.Ra) @ self.orientation.V[..., None, :, :])
        return U

    @lazy
    def theta(self) -> Array:
        """Eq (28): elevation of each link above the base plane, tan(theta) = q_z / q_p."""
        return np.arctan2(self.q[..., 2], np.hypot(self.q[..., 0], self.q[..., 1]))

    @lazy
    def cos_theta(self) -> Array:
        """cos(theta_i) = q_ip / l_i (eq 29)."""
        return np.hypot(self.u[..., 0], self.u[..., 1])

    @lazy
    def dudphi(self) -> Array:
        """du_i/dphi = (I - u u^T) U / l, (..., 6, 3, 6)."""
        return (self.U - self.u[..., :, None] * self.J[..., :, None, :]) / self.l[..., None, None]

    @lazy
    def T(self) -> Array:
        """Eqs (30)-(31): the link elevation Jacobian of thetadot = T phidot; (..., 6, 6).

        t_ik = (dq_iz/dphi_k - c_i3 c_ik) / q_ip.
        """
        dqz = self.project(_EYE3[2])
        return (dqz - self.u[..., 2:3] * self.J) / (self.l * self.cos_theta)[..., None]


def ik_squared_lengths(a: Array, b: Array, r_A: float, r_B: float, phi: Array) -> Array:
    """Eq (18): l_i^2 expanded with a_iz = b_iz = 0 (eqs 13-17); a cross-check of eq (11)."""
    phi = np.asarray(phi, dtype=float)
    R = rotation_zyx(phi[..., 3:6])
    x, y, z = phi[..., 0:1], phi[..., 1:2], phi[..., 2:3]
    ra = R[..., :, 0:1] * a[:, 0] + R[..., :, 1:2] * a[:, 1]  # (..., 3, 6): r_k1 a_ix + r_k2 a_iy
    return (
        x**2
        + y**2
        + z**2
        + r_A**2
        + r_B**2
        + 2.0 * ra[..., 0, :] * (x - b[:, 0])
        + 2.0 * ra[..., 1, :] * (y - b[:, 1])
        + 2.0 * ra[..., 2, :] * z
        - 2.0 * (x * b[:, 0] + y * b[:, 1])
    )


class FKResult(NamedTuple):
    """Outcome of `forward_kinematics` per pose."""

    pose: Array  # (..., 6) the solution, or the last finite iterate where not converged
    converged: Array  # (...,) bool: residual <= tol *and* the pose is inside the workspace
    iterations: Array  # (...,) Newton steps taken
    residual: Array  # (...,) max abs(l(pose) - l*) [m]
    in_workspace: Array  # (...,) bool: the returned pose passes the workspace check


def forward_kinematics(
    a: Array,
    b: Array,
    lengths: Array,
    guess: Array,
    tol: float = 1e-12,
    max_iter: int = 30,
    workspace=None,
) -> FKResult:
    """Newton-Raphson on l(phi) = l*: phi <- phi - J^-1 (l(phi) - l*).

    This is the method of the paper's ref [3].

    Never raises and never returns NaN: a pose that does not converge (unreachable lengths,
    singular J, non-finite step) returns its best iterate (the smallest residual seen, at worst the
    guess) with ``converged = False``. The angles of the pose are canonical
    (`geometry.canonical_euler`: beta in [-pi/2, pi/2], alpha and gamma in (-pi, pi]), so one pose
    has one FK answer.

    Six lengths have several solutions (assembly modes: the mirror image through the base plane,
    and others); Newton finds the one its guess leads to. ``workspace`` (pose (..., 6) -> bool
    (...,), e.g. ``check_workspace(...).ok``; None accepts every pose) judges the result:
    ``in_workspace`` says whether it passes, and ``converged`` is True only where it does.
    """
    target = np.asarray(lengths, dtype=float)
    phi = np.array(np.broadcast_to(guess, target.shape), dtype=float)
    batch = target.shape[:-1]
    converged = np.zeros(batch, dtype=bool)
    failed = ~np.all(np.isfinite(target), axis=-1) | ~np.all(np.isfinite(phi), axis=-1)
    iterations = np.zeros(batch, dtype=int)
    residual = np.full(batch, np.inf)
    phi = np.where(np.isfinite(phi), phi, 0.0)
    best_pose, best_residual = phi, np.full(batch, np.inf)
    for _ in range(max_iter + 1):
        legs = LegState(a, b, phi)
        err = legs.l - np.where(failed[..., None], legs.l, target)
        residual = np.where(failed, residual, np.max(np.abs(err), axis=-1))
        better = residual < best_residual
        best_pose = np.where(better[..., None], phi, best_pose)
        best_residual = np.where(better, residual, best_residual)
        converged = ~failed & (residual <= tol)
        active = ~failed & ~converged
        if not np.any(active) or np.all(iterations[active] >= max_iter):
            break
        with np.errstate(all="ignore"):
            try:
                step = np.linalg.solve(legs.J, err[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.stack(
                    [
                        _safe_solve(Jk, ek)
                        for Jk, ek in zip(
                            legs.J.reshape(-1, 6, 6), err.reshape(-1, 6), strict=True
                        )
                    ]
                ).reshape(err.shape)
        bad = active & ~np.all(np.isfinite(step), axis=-1)
        failed |= bad
        move = active & ~bad & (iterations < max_iter)
        phi = np.where(move[..., None], phi - step, phi)
        iterations = iterations + move
    pose = np.where(converged[..., None], phi, best_pose)
    pose[..., 3:6] = canonical_euler(pose[..., 3:6])
    inside = (
        np.ones(batch, dtype=bool)
        if workspace is None
        else np.asarray(workspace(pose), dtype=bool)
    )
    return FKResult(
        pose=pose,
        converged=converged & inside,
        iterations=iterations,
        residual=np.where(converged, residual, best_residual),
        in_workspace=inside,
    )


def _safe_solve(J: Array, e: Array) -> Array:
    """Solve one system; a singular J gives a non-finite step (the caller marks it failed)."""
    try:
        return np.linalg.solve(J, e)
    except np.linalg.LinAlgError:
        return np.full(6, np.nan)


def twist_metric(a: Array) -> Array:
    """G_A (6, 6): abs(t)_G^2 = t^T G_A t = 1/6 sum_i abs(v + omega x a_i)^2.

    The mean square speed of the payload joints a (6, 3) for a twist t = (v, omega) given in {A}:
    the mean of P_i^T P_i with P_i = [I, -[a_i]x]. Positive definite unless the joints are
    collinear.
    """
    a = np.asarray(a, dtype=float)
    P = np.concatenate([np.broadcast_to(_EYE3, (len(a), 3, 3)), -skew(a)], axis=-1)
    return np.mean(P.swapaxes(-1, -2) @ P, axis=0)


def conditioning(legs: LegState) -> Array:
    """Kappa (...,), the singularity measure of the mechanism (module docstring).

    The condition number of J_omega diag(R, R) = [R^T u_i, a_i x R^T u_i] with twists in the metric
    `twist_metric` of the joints a_i = R^T (R a_i), by np.linalg.cond; inf where not finite.
    """
    R = legs.orientation.R
    w = legs.u @ R  # rows (R^T u_i)^T
    a = legs.Ra @ R  # rows a_i^T (the same for every pose)
    K = np.concatenate([w, cross(a, w)], axis=-1)
    L = np.linalg.cholesky(twist_metric(a.reshape(-1, 6, 3)[0]))
    X = np.linalg.solve(L, K.swapaxes(-1, -2)).swapaxes(-1, -2)  # K L^-T
    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(X), axis=(-1, -2))
        cond = np.linalg.cond(np.where(finite[..., None, None], X, np.eye(6)))
        return np.where(finite, cond, np.inf)


@dataclass(frozen=True)
class WorkspaceReport:
    """Which limit each pose violates (True = violated), and the figures behind it."""

    finite: Array  # (...,) the pose has no NaN / Inf
    stroke: Array  # (...,) some actuator length outside [l_min, l_max]
    joint_angle: Array  # (...,) some universal joint beyond joint_angle_max
    singular: Array  # (...,) kappa > cond_max: near a singularity of the mechanism
    lengths: Array  # (..., 6)
    joint_angles: Array  # (..., 6, 2) angle at the base joint and at the payload joint [rad]
    cond: Array  # (...,) kappa, the singularity measure (dimensionless, see above)
    leg_vertical: Array  # (...,) a link within the link model's verticality margin (`paper`)
    euler_singular: Array  # (...,) euler_cond > cond_max: the Euler angles near beta = +-90 deg
    leg_tilt: Array  # (..., 6) cos(theta_i) of eq (29): 0 for a vertical link, 1 level
    euler_cond: Array  # (...,) cond(V) of eq (34) (`geometry.euler_conditioning`)

    @property
    def ok(self) -> Array:
        """True where the pose is inside the workspace."""
        return (
            self.finite
            & ~self.stroke
            & ~self.joint_angle
            & ~self.singular
            & ~self.leg_vertical
            & ~self.euler_singular
        )

    def reasons(self, limits: dict[str, float] | None = None) -> list[str]:
        """Human-readable violations of a single pose (empty when it is fine)."""
        if np.ndim(self.ok) != 0:
            raise ValueError("reasons() describes one pose; index the report first")
        if not self.finite:
            return ["pose is not finite"]
        limits = limits or {}
        out = []
        if self.stroke:
            out.append(
                "actuator stroke exceeded: lengths "
                + ", ".join(f"{v:.4f}" for v in self.lengths)
                + " m"
                + (
                    f" (limits {limits['l_min']:.4f}..{limits['l_max']:.4f} m)"
                    if "l_min" in limits
                    else ""
                )
            )
        if self.joint_angle:
            out.append(
                f"universal-joint angle {np.degrees(np.max(self.joint_angles)):.1f} deg "
                "exceeds the limit"
                + (
                    f" {np.degrees(limits['joint_angle_max']):.1f} deg"
                    if "joint_angle_max" in limits
                    else ""
                )
            )
        if self.singular:
            out.append(
                f"near-singular pose: condition number kappa {self.cond:.3g}"
                + (f" > {limits['cond_max']:.3g}" if "cond_max" in limits else "")
            )
        if self.leg_vertical:
            leg = int(np.argmin(self.leg_tilt))
            angle = np.degrees(np.arcsin(min(self.leg_tilt[leg], 1.0)))
            out.append(
                f"link {leg + 1} is {angle:.2f} deg from vertical, where the link model is "
                "singular"
                + (
                    f" (margin {np.degrees(np.arcsin(limits['leg_tilt_min'])):.2f} deg)"
                    if "leg_tilt_min" in limits
                    else ""
                )
            )
        if self.euler_singular:
            out.append(
                "orientation near the Euler-angle singularity beta = +-90 deg: cond(V) "
                f"{self.euler_cond:.3g}"
                + (f" > {limits['cond_max']:.3g}" if "cond_max" in limits else "")
            )
        return out

    def __getitem__(self, index) -> WorkspaceReport:
        return WorkspaceReport(*(getattr(self, f)[index] for f in self.__dataclass_fields__))


def check_workspace(
    legs: LegState,
    finite: Array,
    l_min: float,
    l_max: float,
    joint_angle_max: float,
    cond_max: float,
    side: float,
    leg_tilt_min: float = 0.0,
) -> WorkspaceReport:
    """Per pose: stroke limits, joint angles, singularity measures and the link verticality margin.

    The singularity measures are the mechanism's kappa (`conditioning`) and the Euler-angle
    parametrisation's cond(V); the verticality margin is that of the link model.

    The universal-joint angles are signed: ``side`` is +1 when the payload works above the base, -1
    below it (the sign of z_home). A link makes the angle arccos(side u_z) with the base normal on
    the payload side, and arccos(side u.(R z)) with the payload normal; a link swung through a
    platform has an angle beyond 90 deg and is rejected, although its lengths may be reachable
    (this is what refuses the mirror assembly mode). ``leg_tilt_min`` refuses a pose where some
    cos(theta_i) (eq 29) is below it (`dynamics.LEG_TILT_MIN` of the link model; 0 refuses
    nothing).
    """
    base_angle = np.arccos(np.clip(side * legs.u[..., 2], -1.0, 1.0))
    normal_A = legs.orientation.R[..., :, 2]  # z axis of {A} in {B}
    top_angle = np.arccos(np.clip(side * rowdot(legs.u, normal_A[..., None, :]), -1.0, 1.0))
    cond = np.where(finite, conditioning(legs), np.inf)
    euler_cond = np.where(finite, euler_conditioning(legs.phi[..., 4]), np.inf)
    angles = np.stack([base_angle, top_angle], axis=-1)
    tilt = legs.cos_theta
    return WorkspaceReport(
        finite=finite,
        stroke=finite & np.any((legs.l < l_min) | (legs.l > l_max), axis=-1),
        joint_angle=finite & np.any(angles > joint_angle_max, axis=(-1, -2)),
        singular=finite & ~(cond <= cond_max),
        lengths=legs.l,
        joint_angles=angles,
        cond=cond,
        leg_vertical=finite & np.any(tilt < leg_tilt_min, axis=-1),
        euler_singular=finite & ~(euler_cond <= cond_max),
        leg_tilt=tilt,
        euler_cond=euler_cond,
    )
