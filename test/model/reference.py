"""Independent reference physics for the model tests.

Written from the paper, not from ckcm_ros.model.

Everything here is deliberately naive: positions are built from the geometry of the paper
(eqs 1-11, 18, 19, 28, 40-42), rates are taken *numerically* with the complex-step derivative
(exact to rounding for analytic functions, so no step-size error), and the energies are written
as the physics says, not in the matrix form of the paper:

* kinetic energy of the links
    - ``"paper"``      eq (39) as corrected in docs/paper_errata.md:
      1/2 m (l_ci^2 thetadot_i^2 + d1^2 ldot_i^2)
    - ``"point_mass"`` 1/2 m |d/dt p_ci|^2 with p_ci = b_i + l_ci q_i / l_i (azimuth rate included)
* kinetic energy of the payload: 1/2 M |xdot|^2 + 1/2 omega^T diag(I) omega with omega taken from
  omega^ = Rdot R^T (base frame, ``"paper"``, eq 32) or R^T omega (payload frame, ``"body"``)
* potential energy  P = -M g.d - m sum_i g.p_ci   (for g = (0, 0, -g0) this is eq 43)

The generalised force is then obtained by a numerical Euler-Lagrange evaluation,
F = d/dt dL/dphidot - dL/dphi, using exact polarisation for the (quadratic) dependence on phidot,
high-order central differences for d/dt and d/dphi, and the complex step for dP/dphi.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: complex-step size: small enough that h^2 terms vanish in float64, large enough not to underflow
_CS = 1e-30

# 6th-order central first-derivative stencil: offsets and weights (divide by step)
_OFFSETS = np.array([-3.0, -2.0, -1.0, 1.0, 2.0, 3.0])
_WEIGHTS = np.array([-1.0, 9.0, -45.0, 45.0, -9.0, 1.0]) / 60.0


# ----------------------------------------------------------------------------- geometry
def joint_angles_deg(theta_deg: float) -> np.ndarray:
    """Angles of the six attachment points in degrees, eqs (1)-(2).

    0, t, 120, 120+t, 240, 240+t.
    """
    ang = np.zeros(6)
    for i in range(1, 7):
        if i % 2 == 1:
            ang[i - 1] = 60.0 * (i - 1)
        else:
            ang[i - 1] = ang[i - 2] + theta_deg
    return ang


def attachment_points(r_A: float, r_B: float, theta_A: float, theta_B: float):
    """Payload points a_i in {A} and base points b_i in {B}, eqs (3)-(4); theta_* in radians.

    Returns (a, b), each (6, 3).
    """
    lam = np.deg2rad(joint_angles_deg(np.rad2deg(theta_A)))
    Lam = np.deg2rad(joint_angles_deg(np.rad2deg(theta_B)))
    a = np.stack([r_A * np.cos(lam), r_A * np.sin(lam), np.zeros(6)], axis=-1)
    b = np.stack([r_B * np.cos(Lam), r_B * np.sin(Lam), np.zeros(6)], axis=-1)
    return a, b


def _elementary(angle, axis: int):
    """Rotation by ``angle`` about coordinate axis ``axis`` (0=x, 1=y, 2=z).

    Complex-safe, batched.
    """
    angle = np.asarray(angle)
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotation(eta):
    """R = Rz(alpha) Ry(beta) Rx(gamma), eq (19), as a product of elementary rotations."""
    eta = np.asarray(eta)
    return _elementary(eta[..., 0], 2) @ _elementary(eta[..., 1], 1) @ _elementary(eta[..., 2], 0)


def vee(W):
    """Axial vector of a (numerically) skew matrix: W = w^ -> w."""
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def quaternion_zyx(eta):
    """Quaternion (x, y, z, w) of Rz(a) Ry(b) Rx(g) as the Hamilton product qz * qy * qx."""
    eta = np.asarray(eta, dtype=float)
    half = 0.5 * eta

    def axis_q(angle, k):
        q = np.zeros(angle.shape + (4,))
        q[..., k] = np.sin(angle)
        q[..., 3] = np.cos(angle)
        return q

    def mul(p, q):
        pv, pw = p[..., :3], p[..., 3:]
        qv, qw = q[..., :3], q[..., 3:]
        v = pw * qv + qw * pv + np.cross(pv, qv)
        w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
        return np.concatenate([v, w], axis=-1)

    return mul(mul(axis_q(half[..., 0], 2), axis_q(half[..., 1], 1)), axis_q(half[..., 2], 0))


def rotation_from_quaternion(q):
    """Rotation matrix of a unit quaternion (x, y, z, w) (Rodrigues form)."""
    q = np.asarray(q, dtype=float)
    v, w = q[..., :3], q[..., 3]
    vx = np.zeros(q.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), vx.shape)
    return eye + 2.0 * w[..., None, None] * vx + 2.0 * vx @ vx


def leg_vectors(phi, a, b):
    """q_i = R a_i + d - b_i, eq (9); phi (..., 6) may be complex. Returns (..., 6, 3)."""
    phi = np.asarray(phi)
    R = rotation(phi[..., 3:])
    return np.einsum("...jk,ik->...ij", R, a) + phi[..., None, :3] - b


def lengths_eq11(phi, a, b):
    """l_i = |q_i|, eq (11) (complex-safe: no abs)."""
    q = leg_vectors(phi, a, b)
    return np.sqrt(np.sum(q * q, axis=-1))


def lengths_eq18(phi, a, b, r_A: float, r_B: float):
    """l_i from the expanded form, eq (18).

    Using the entries r_jk of eq (19) and a_iz = b_iz = 0.
    """
    phi = np.asarray(phi, dtype=float)
    x, y, z = phi[..., 0:1], phi[..., 1:2], phi[..., 2:3]
    R = rotation(phi[..., 3:])
    r = lambda j, k: R[..., j - 1, k - 1][..., None]  # noqa: E731  (r_jk with the paper's indices)
    ax, ay = a[:, 0], a[:, 1]
    bx, by = b[:, 0], b[:, 1]
    l2 = (
        x**2
        + y**2
        + z**2
        + r_A**2
        + r_B**2
        + 2 * (r(1, 1) * ax + r(1, 2) * ay) * (x - bx)
        + 2 * (r(2, 1) * ax + r(2, 2) * ay) * (y - by)
        + 2 * (r(3, 1) * ax + r(3, 2) * ay) * z
        - 2 * (x * bx + y * by)
    )
    return np.sqrt(l2)


def elevation_angles(phi, a, b):
    """theta_i with tan theta_i = q_iz / q_ip, eqs (28)-(29) (complex-safe)."""
    q = leg_vectors(phi, a, b)
    qp = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2)
    return np.arctan(q[..., 2] / qp)


def joint_angles(phi, a, b, payload_side: float):
    """Universal-joint angles (..., 6, 2) [rad] at the base and at the payload joint of every link.

    Measured from the platform normal on the side the link leaves from: the payload hangs on the
    side ``payload_side`` (the sign of z_home) of the base, so the base normal is payload_side *
    z_B and the payload normal facing the base is -payload_side * R z_A. Signed on purpose: a link
    swung through its platform plate gives an angle above 90 deg.
    """
    q = leg_vectors(np.asarray(phi, dtype=float), a, b)
    u = q / np.linalg.norm(q, axis=-1, keepdims=True)
    n_A = rotation(np.asarray(phi, dtype=float)[..., 3:])[..., :, 2]
    base = np.arccos(np.clip(payload_side * u[..., 2], -1.0, 1.0))
    top = np.arccos(np.clip(payload_side * np.einsum("...ik,...k->...i", u, n_A), -1.0, 1.0))
    return np.stack([base, top], axis=-1)


def twist_conditioning(phi, a, b):
    """The singularity measure from its definition (..,).

    Move the payload with a twist (v, omega) in {B} from the pose phi, take the leg rates ldot_i =
    d/dt abs(R(t) a_i + d(t) - b_i) (R(t) = exp(t [omega]x) R, d(t) = d + t v) by the complex step,
    and the mean square speed of the payload joints, 1/6 sum abs(d/dt (R(t) a_i + d(t)))^2; kappa =
    sqrt(max / min) of the ratio over all twists, the generalised eigenvalues of the two quadratic
    forms (built from the six unit twists).
    """
    phi = np.asarray(phi, dtype=float)
    R, d = rotation(phi[..., 3:]), phi[..., :3]
    h = 1e-20
    M, P = np.empty(phi.shape[:-1] + (6, 6)), np.empty(phi.shape[:-1] + (18, 6))
    for k in range(6):
        t = np.zeros(6)
        t[k] = 1.0
        v, w = t[:3], t[3:]
        W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        Rt = R + 1j * h * (W @ R)  # exp(i h [w]x) R to first order
        joints = np.einsum("...jk,ik->...ij", Rt, a) + (d + 1j * h * v)[..., None, :]
        q = joints - b
        M[..., :, k] = np.sqrt(np.sum(q * q, axis=-1)).imag / h
        P[..., :, k] = (joints.imag / h).reshape(phi.shape[:-1] + (18,))
    G = np.swapaxes(P, -1, -2) @ P / 6.0
    Linv = np.linalg.inv(np.linalg.cholesky(G))
    lam = np.linalg.eigvalsh(Linv @ np.swapaxes(M, -1, -2) @ M @ np.swapaxes(Linv, -1, -2))
    return np.sqrt(lam[..., -1] / lam[..., 0])


def directional_rate(f, phi, phid):
    """d/dt f(phi + t phid) at t = 0 by the complex step (exact to rounding for analytic f)."""
    phi = np.asarray(phi, dtype=float)
    phid = np.asarray(phid, dtype=float)
    return np.imag(f(phi + 1j * _CS * phid)) / _CS


def central_derivative(f, x0, direction, step: float):
    """6th-order central difference of f along ``direction`` at x0 (f may return any shape)."""
    acc = 0.0
    for o, w in zip(_OFFSETS, _WEIGHTS, strict=True):
        acc = acc + w * f(x0 + o * step * direction)
    return acc / step


# ----------------------------------------------------------------------------- Euler-Lagrange
class EulerLagrange:
    """The numerical Euler-Lagrange evaluation of a system given by its energies.

    Any system with ``kinetic_energy(phi, phid)`` (quadratic in phid), a complex-safe
    ``potential_energy(phi)`` and a ``reference_step(phi)``.
    """

    def mass_matrix(self, phi):
        """Hessian of K in phidot by exact polarisation (K is a quadratic form in phidot)."""
        phi = np.asarray(phi, dtype=float)
        eye = np.eye(6)
        Kii = np.stack(
            [self.kinetic_energy(phi, np.broadcast_to(eye[i], phi.shape)) for i in range(6)], -1
        )
        D = np.zeros(phi.shape[:-1] + (6, 6))
        for i in range(6):
            D[..., i, i] = 2.0 * Kii[..., i]
            for j in range(i + 1, 6):
                Kij = self.kinetic_energy(phi, np.broadcast_to(eye[i] + eye[j], phi.shape))
                D[..., i, j] = D[..., j, i] = Kij - Kii[..., i] - Kii[..., j]
        return D

    def momentum(self, phi, phid):
        """dK/dphidot = D(phi) phidot (exact for a quadratic form)."""
        return np.einsum("...ij,...j->...i", self.mass_matrix(phi), np.asarray(phid, dtype=float))

    def gravity_force(self, phi):
        """dP/dphi by the complex step (exact to rounding)."""
        phi = np.asarray(phi, dtype=float)
        eye = np.eye(6)
        return np.stack(
            [np.imag(self.potential_energy(phi + 1j * _CS * eye[j])) / _CS for j in range(6)], -1
        )

    def generalized_force(self, phi, phid, phidd, step: float | None = None):
        """F = d/dt dL/dphidot - dL/dphi, by finite differences of K and P.

        d/dt is taken along phi(t) = phi + t phid + t^2/2 phidd, phid(t) = phid + t phidd with a
        6th-order central stencil in t; dK/dphi_j with the same stencil in phi_j. Returns (..., 6).
        The truncation error scales as (step / q_ip)^6; the default step (`reference_step`) keeps
        it below 1e-10 relative, rounding stays near 1e-12.
        """
        phi = np.asarray(phi, dtype=float)
        step = self.reference_step(phi) if step is None else step
        phid = np.asarray(phid, dtype=float)
        phidd = np.asarray(phidd, dtype=float)
        speed = max(1.0, float(np.max(np.abs(phid))), float(np.sqrt(np.max(np.abs(phidd)))))
        dt = step / speed
        ddt = 0.0
        for o, w in zip(_OFFSETS, _WEIGHTS, strict=True):
            t = o * dt
            ddt = ddt + w * self.momentum(phi + t * phid + 0.5 * t * t * phidd, phid + t * phidd)
        ddt = ddt / dt
        eye = np.eye(6)
        dK = np.stack(
            [
                central_derivative(lambda p: self.kinetic_energy(p, phid), phi, eye[j], step)
                for j in range(6)
            ],
            -1,
        )
        return ddt - dK + self.gravity_force(phi)

    def velocity_force(self, phi, phid, step: float | None = None):
        """The velocity-product part: F(phi, phid, 0) - G(phi)."""
        phi = np.asarray(phi, dtype=float)
        return self.generalized_force(phi, phid, np.zeros_like(phi), step) - self.gravity_force(
            phi
        )


# ----------------------------------------------------------------------------- energies
@dataclass(frozen=True)
class ReferenceModel(EulerLagrange):
    """Independent energies of the CKCM end-effector (see module docstring)."""

    m: float
    m1: float
    M: float
    r_A: float
    r_B: float
    theta_A: float
    theta_B: float
    l_s: float
    I: tuple
    g: tuple
    link_model: str = "paper"
    platform_inertia: str = "paper"

    @classmethod
    def from_params(
        cls, p, link_model="paper", platform_inertia="paper", g=None
    ) -> ReferenceModel:
        """Take the plain numbers of a CkcmParams (only its field values are used)."""
        return cls(
            m=float(p.m),
            m1=float(p.m1),
            M=float(p.M),
            r_A=float(p.r_A),
            r_B=float(p.r_B),
            theta_A=float(p.theta_A),
            theta_B=float(p.theta_B),
            l_s=float(p.l_s),
            I=tuple(float(v) for v in p.I),
            g=tuple(float(v) for v in (p.g if g is None else g)),
            link_model=link_model,
            platform_inertia=platform_inertia,
        )

    @property
    def points(self):
        return attachment_points(self.r_A, self.r_B, self.theta_A, self.theta_B)

    @property
    def d0(self) -> float:
        return self.l_s / 2.0  # eq (41)

    @property
    def d1(self) -> float:
        return self.m1 / (2.0 * self.m)  # eq (42)

    # --- positions (complex-safe)
    def link_centres(self, phi):
        """p_ci = b_i + l_ci q_i / l_i with l_ci = d0 + d1 l_i (eq 40). (..., 6, 3)."""
        a, b = self.points
        q = leg_vectors(phi, a, b)
        l = np.sqrt(np.sum(q * q, axis=-1))
        lc = self.d0 + self.d1 * l
        return b + (lc / l)[..., None] * q

    def link_centre_distance(self, phi):
        a, b = self.points
        return self.d0 + self.d1 * lengths_eq11(phi, a, b)

    def reference_step(self, phi) -> float:
        """Finite-difference step for phi.

        1e-3, or 2 % of the smallest horizontal leg projection q_ip.

        theta_i bends on the scale of q_ip (a leg near vertical), so the step must be small against
        it.
        """
        q = leg_vectors(np.asarray(phi, dtype=float), *self.points)
        return float(min(1e-3, 0.02 * np.min(np.hypot(q[..., 0], q[..., 1]))))

    # --- energies
    def kinetic_energy(self, phi, phid):
        """K(phi, phidot) [J], batched over leading dims."""
        phi = np.asarray(phi, dtype=float)
        phid = np.asarray(phid, dtype=float)
        a, b = self.points
        xdot = phid[..., :3]
        K = 0.5 * self.M * np.sum(xdot**2, axis=-1)

        R = rotation(phi[..., 3:])
        Rdot = directional_rate(lambda p: rotation(p[..., 3:]), phi, phid)
        omega = vee(Rdot @ np.swapaxes(R, -1, -2))  # base frame: omega^ = Rdot R^T
        if self.platform_inertia == "body":
            omega = np.einsum("...ji,...j->...i", R, omega)  # R^T omega
        elif self.platform_inertia != "paper":
            raise ValueError(self.platform_inertia)
        K = K + 0.5 * np.sum(np.asarray(self.I) * omega**2, axis=-1)

        if self.link_model == "paper":
            lc = self.link_centre_distance(phi)
            thd = directional_rate(lambda p: elevation_angles(p, a, b), phi, phid)
            ld = directional_rate(lambda p: lengths_eq11(p, a, b), phi, phid)
            K = K + 0.5 * self.m * np.sum(lc**2 * thd**2 + self.d1**2 * ld**2, axis=-1)
        elif self.link_model == "point_mass":
            pcd = directional_rate(self.link_centres, phi, phid)
            K = K + 0.5 * self.m * np.sum(pcd**2, axis=(-1, -2))
        else:
            raise ValueError(self.link_model)
        return K

    def potential_energy(self, phi):
        """P = -M g.d - m sum_i g.p_ci [J] (eq 43 for g along -z); complex-safe."""
        phi = np.asarray(phi)
        g = np.asarray(self.g)
        return -self.M * (phi[..., :3] @ g) - self.m * np.sum(self.link_centres(phi) @ g, axis=-1)
