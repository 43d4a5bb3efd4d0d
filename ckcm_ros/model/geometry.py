"""Platform geometry and orientation kinematics (paper section 3.1-3.2).

| function | paper |
|---|---|
| `attachment_angles` | eqs (1)-(2): Lambda_i, lambda_i |
| `attachment_points` | eqs (3)-(4): A_i in {A}, B_i in {B} |
| `Orientation` | eq (19) R, eq (34) V and the velocity-product part of eq (35), shared factors |
| `rotation_zyx` | eq (19) |
| `omega_from_euler_rates` ... `euler_accel_from_angular` | eqs (32)-(35) and their inverses |
| `quaternion_from_euler`, `euler_from_quaternion` | wire format (x, y, z, w) <-> eq (19) angles |
| `wrap_angle` | an angle (or a difference of angles) into (-pi, pi] |
| `canonical_euler` | the one triple of eq (19) angles of an R with abs(beta) <= pi/2 |
| `euler_conditioning` | cond(V) of eq (34): the angles' distance from beta = +-90 deg |

Everything is batched over leading dimensions: ``eta`` is (..., 3) = (alpha, beta, gamma).
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def attachment_angles(theta_A: float, theta_B: float) -> tuple[Array, Array]:
    """Eqs (1)-(2): angles lambda_i (payload) and Lambda_i (base) of the six joints, radians.

    Joints 1, 3, 5 sit at 0, 120, 240 degrees; joints 2, 4, 6 follow them by theta_A (theta_B).

    >>> lam, Lam = attachment_angles(np.radians(30), np.radians(94))
    >>> np.degrees(lam).round(6).tolist()
    [0.0, 30.0, 120.0, 150.0, 240.0, 270.0]
    """
    base = np.repeat(np.radians([0.0, 120.0, 240.0]), 2)
    offset = np.tile([0.0, 1.0], 3)
    return base + offset * theta_A, base + offset * theta_B


def attachment_points(
    r_A: float, r_B: float, theta_A: float, theta_B: float
) -> tuple[Array, Array]:
    """Eqs (3)-(4): joint positions a_i in {A} and b_i in {B}, each (6, 3), z = 0 (eq 15)."""
    lam, Lam = attachment_angles(theta_A, theta_B)
    a = np.stack([r_A * np.cos(lam), r_A * np.sin(lam), np.zeros(6)], axis=-1)
    b = np.stack([r_B * np.cos(Lam), r_B * np.sin(Lam), np.zeros(6)], axis=-1)
    return a, b


# Elementary rotations and their derivatives, gathered from one table [c, s, -c, -s, 0, 1] per
# angle: Rz(alpha), Ry(beta), Rx(gamma), dRz/dalpha, dRy/dbeta (row by row, as flat indices
# angle * 6 + entry).
_C, _S, _NC, _NS, _O, _I = range(6)
_FACTOR_INDEX = np.array(
    [
        [_C, _NS, _O, _S, _C, _O, _O, _O, _I],  # Rz(alpha)
        [6 + _C, _O, 6 + _S, _O, _I, _O, 6 + _NS, _O, 6 + _C],  # Ry(beta)
        [_I, _O, _O, _O, 12 + _C, 12 + _NS, _O, 12 + _S, 12 + _C],  # Rx(gamma)
        [_NS, _NC, _O, _C, _NS, _O, _O, _O, _O],  # dRz/dalpha
        [6 + _NS, _O, 6 + _C, _O, _O, _O, 6 + _NC, _O, 6 + _NS],  # dRy/dbeta
    ]
)


class Orientation:
    """Eq (19) and eqs (32)-(35) at a batch of Euler angles eta (..., 3).

    R, V and the velocity-product part share one set of factors.
    """

    def __init__(self, eta: Array) -> None:
        eta = np.asarray(eta, dtype=float)
        c, s = np.cos(eta), np.sin(eta)
        table = np.empty(eta.shape + (6,))
        table[..., _C], table[..., _S], table[..., _NC], table[..., _NS] = c, s, -c, -s
        table[..., _O], table[..., _I] = 0.0, 1.0
        flat = table.reshape(eta.shape[:-1] + (18,))
        factors = flat[..., _FACTOR_INDEX].reshape(eta.shape[:-1] + (5, 3, 3))
        Rz, Ry, Rx, dRz, dRy = (factors[..., k, :, :] for k in range(5))
        RzRy = Rz @ Ry
        #: eq (19): R = Rz(alpha) Ry(beta) Rx(gamma)
        self.R = RzRy @ Rx
        # eq (34): the columns of V are z_B, Rz y_B and Rz Ry x_B (the three rotation axes in {B})
        V = np.empty(eta.shape[:-1] + (3, 3))
        V[..., :, 0] = (0.0, 0.0, 1.0)
        V[..., :, 1] = Rz[..., :, 1]
        V[..., :, 2] = RzRy[..., :, 0]
        #: eq (34): base-frame angular velocity omega = V etadot
        self.V = V
        # derivatives of the non-constant columns of V (the Q_k of eq 36)
        self._dv1_dalpha = dRz[..., :, 1]
        self._dv2_dalpha = (dRz @ Ry[..., :, 0:1])[..., 0]
        self._dv2_dbeta = (Rz @ dRy[..., :, 0:1])[..., 0]

    def omega(self, etad: Array) -> Array:
        """Eq (32): omega = V etadot."""
        return _matvec(self.V, etad)

    def omega_dot_bias(self, etad: Array) -> Array:
        """The velocity-product part of eq (35): Vdot etadot.

        So omegadot = V etaddot + Vdot etadot.
        """
        etad = np.asarray(etad, dtype=float)
        ad, bd, gd = etad[..., 0:1], etad[..., 1:2], etad[..., 2:3]
        return ad * (bd * self._dv1_dalpha + gd * self._dv2_dalpha) + (bd * gd) * self._dv2_dbeta


def wrap_angle(angle: Array) -> Array:
    """The angle (or difference of angles) into (-pi, pi], elementwise.

    pi - ((pi - angle) mod 2 pi); an angle already inside is returned exactly, and one that the
    modulo rounds to 2 pi (just above pi) becomes pi.

    >>> wrap_angle(np.array([-3.19, np.pi, -np.pi, 7.0])).round(4).tolist()
    [3.0932, 3.1416, 3.1416, 0.7168]
    """
    angle = np.asarray(angle, dtype=float)
    if angle.ndim == 1 and angle.size <= 6 and all(-np.pi < a <= np.pi for a in angle.tolist()):
        return angle.copy()  # the control step's case, a pose's angles inside: 2.5 us, not 13
    inside = (angle > -np.pi) & (angle <= np.pi)
    m = np.mod(np.pi - angle, 2.0 * np.pi)  # rounds up to 2 pi just above pi: then pi
    return np.where(inside, angle, np.where(m < 2.0 * np.pi, np.pi - m, np.pi))


def canonical_euler(eta: Array) -> Array:
    """Angles (..., 3) of eq (19) for the same R in the canonical half of the beta circle.

    Beta in [-pi/2, pi/2] and alpha, gamma in (-pi, pi]: (alpha + pi, pi - beta, gamma + pi) is the
    same rotation, so only this half of the beta circle is needed (angles already canonical are
    returned exactly).

    >>> canonical_euler(np.array([np.pi, np.pi, np.pi])).round(12).tolist()
    [0.0, 0.0, 0.0]
    """
    eta = np.array(eta, dtype=float)
    beta = wrap_angle(eta[..., 1])
    flip = np.abs(beta) > 0.5 * np.pi
    eta[..., 0] = np.where(flip, eta[..., 0] + np.pi, eta[..., 0])
    eta[..., 1] = np.where(flip, np.pi - beta, beta)
    eta[..., 2] = np.where(flip, eta[..., 2] + np.pi, eta[..., 2])
    return wrap_angle(eta)


def euler_conditioning(beta: Array) -> Array:
    """cond(V) of eq (34), the 2-norm condition number of the map omega = V etadot (..,).

    (1 + abs(sin beta)) / abs(cos beta), 1 at beta = 0 and infinite at beta = +-90 deg.

    V^T V = [[1, 0, -s], [0, 1, 0], [-s, 0, 1]] (s = sin beta) has the eigenvalues 1 - abs(s), 1
    and 1 + abs(s), so cond(V) = sqrt((1 + abs(s)) / (1 - abs(s))) = (1 + abs(s)) / abs(cos beta).
    It measures the Euler-angle parametrisation alone (the Jacobian in Euler rates is
    J = J_omega diag(I, V)), not the mechanism.
    """
    beta = np.asarray(beta, dtype=float)
    with np.errstate(divide="ignore"):
        return (1.0 + np.abs(np.sin(beta))) / np.abs(np.cos(beta))


def rotation_zyx(eta: Array) -> Array:
    """Eq (19): R = Rz(alpha) Ry(beta) Rx(gamma), the orientation of {A} in {B}; (..., 3, 3)."""
    return Orientation(eta).R


def _matvec(A: Array, v: Array) -> Array:
    return (A @ np.asarray(v, dtype=float)[..., None])[..., 0]


def omega_from_euler_rates(eta: Array, etad: Array) -> Array:
    """Eq (32): base-frame angular velocity from the Euler-angle rates."""
    return Orientation(eta).omega(etad)


def euler_rates_from_omega(eta: Array, omega: Array) -> Array:
    """Inverse of eq (32) (singular at cos(beta) = 0)."""
    eta, omega = np.asarray(eta, dtype=float), np.asarray(omega, dtype=float)
    ca, sa, cb, sb = (
        np.cos(eta[..., 0]),
        np.sin(eta[..., 0]),
        np.cos(eta[..., 1]),
        np.sin(eta[..., 1]),
    )
    wx, wy, wz = omega[..., 0], omega[..., 1], omega[..., 2]
    gammad = (ca * wx + sa * wy) / cb
    return np.stack([wz + sb * gammad, -sa * wx + ca * wy, gammad], axis=-1)


def angular_accel_from_euler(eta: Array, etad: Array, etadd: Array) -> Array:
    """Eq (35): d(omega)/dt = V etaddot + Vdot etadot."""
    o = Orientation(eta)
    return o.omega(etadd) + o.omega_dot_bias(etad)


def euler_accel_from_angular(eta: Array, etad: Array, omegad: Array) -> Array:
    """Inverse of eq (35): etaddot = V^-1 (omegadot - Vdot etadot)."""
    return euler_rates_from_omega(
        eta, np.asarray(omegad, dtype=float) - Orientation(eta).omega_dot_bias(etad)
    )


def quaternion_from_euler(eta: Array) -> Array:
    """Unit quaternion (x, y, z, w) of R = Rz(alpha) Ry(beta) Rx(gamma) (eq 19)."""
    half = 0.5 * np.asarray(eta, dtype=float)
    c, s = np.cos(half), np.sin(half)
    ca, cb, cg, sa, sb, sg = c[..., 0], c[..., 1], c[..., 2], s[..., 0], s[..., 1], s[..., 2]
    return np.stack(
        [
            ca * cb * sg - sa * sb * cg,
            ca * sb * cg + sa * cb * sg,
            sa * cb * cg - ca * sb * sg,
            ca * cb * cg + sa * sb * sg,
        ],
        axis=-1,
    )


def euler_from_quaternion(q: Array) -> Array:
    """Z-Y-X Euler angles (alpha, beta, gamma) of a quaternion (x, y, z, w), normalised first."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r11 = 1.0 - 2.0 * (y * y + z * z)
    r21 = 2.0 * (x * y + w * z)
    r31 = 2.0 * (x * z - w * y)
    r32 = 2.0 * (y * z + w * x)
    r33 = 1.0 - 2.0 * (x * x + y * y)
    return np.stack(
        [np.arctan2(r21, r11), np.arcsin(np.clip(-r31, -1.0, 1.0)), np.arctan2(r32, r33)], axis=-1
    )
