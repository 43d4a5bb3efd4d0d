"""Platform geometry and orientation kinematics (paper section 3.1-3.2).

| function | paper |
|---|---|
| `attachment_angles` | eqs (1)-(2): Lambda_i, lambda_i |
| `attachment_points` | eqs (3)-(4): A_i in {A}, B_i in {B} |
| `rotation_zyx`, `rotation_partials` | eq (19) and its derivatives by alpha, beta, gamma |
| `euler_rate_matrix`, `euler_rate_matrix_partials` | eq (34) (the non-zero block of V) and eq (36) |
| `omega_from_euler_rates` ... `euler_accel_from_angular` | eqs (32)-(35) and their inverses |
| `quaternion_from_euler`, `euler_from_quaternion` | the wire format (x, y, z, w) <-> eq (19) angles |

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


def attachment_points(r_A: float, r_B: float, theta_A: float, theta_B: float) -> tuple[Array, Array]:
    """Eqs (3)-(4): joint positions a_i in {A} and b_i in {B}, each (6, 3), z = 0 (eq 15)."""
    lam, Lam = attachment_angles(theta_A, theta_B)
    a = np.stack([r_A * np.cos(lam), r_A * np.sin(lam), np.zeros(6)], axis=-1)
    b = np.stack([r_B * np.cos(Lam), r_B * np.sin(Lam), np.zeros(6)], axis=-1)
    return a, b


def _trig(eta: Array):
    eta = np.asarray(eta, dtype=float)
    c, s = np.cos(eta), np.sin(eta)
    return c[..., 0], s[..., 0], c[..., 1], s[..., 1], c[..., 2], s[..., 2]


def _mat(rows) -> Array:
    """Assemble a (..., 3, 3) array from nine broadcastable entries given row by row."""
    entries = np.broadcast_arrays(*[np.asarray(e, dtype=float) for row in rows for e in row])
    return np.stack(entries, axis=-1).reshape(entries[0].shape + (3, 3))


def rotation_zyx(eta: Array) -> Array:
    """Eq (19): R = Rz(alpha) Ry(beta) Rx(gamma), the orientation of {A} in {B}; (..., 3, 3)."""
    ca, sa, cb, sb, cg, sg = _trig(eta)
    return _mat([[ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg],
                 [sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg],
                 [-sb, cb * sg, cb * cg]])


def rotation_partials(eta: Array) -> Array:
    """dR/d(alpha, beta, gamma) of eq (19); (..., 3, 3, 3) with the angle index first."""
    ca, sa, cb, sb, cg, sg = _trig(eta)
    z = np.zeros_like(ca)
    d_alpha = _mat([[-sa * cb, -sa * sb * sg - ca * cg, -sa * sb * cg + ca * sg],
                    [ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg],
                    [z, z, z]])
    d_beta = _mat([[-ca * sb, ca * cb * sg, ca * cb * cg],
                   [-sa * sb, sa * cb * sg, sa * cb * cg],
                   [-cb, -sb * sg, -sb * cg]])
    d_gamma = _mat([[z, ca * sb * cg + sa * sg, -ca * sb * sg + sa * cg],
                    [z, sa * sb * cg - ca * sg, -sa * sb * sg - ca * cg],
                    [z, cb * cg, -cb * sg]])
    return np.stack([d_alpha, d_beta, d_gamma], axis=-3)


def euler_rate_matrix(eta: Array) -> Array:
    """Eq (34): the 3x3 block V with base-frame angular velocity omega = V (alphadot, betadot, gammadot)."""
    ca, sa, cb, sb, _, _ = _trig(eta)
    z, one = np.zeros_like(ca), np.ones_like(ca)
    return _mat([[z, -sa, ca * cb],
                 [z, ca, sa * cb],
                 [one, z, -sb]])


def euler_rate_matrix_partials(eta: Array) -> Array:
    """dV/d(alpha, beta, gamma), the Q_k of eq (36) rearranged; (..., 3, 3, 3), angle index first."""
    ca, sa, cb, sb, _, _ = _trig(eta)
    z = np.zeros_like(ca)
    d_alpha = _mat([[z, -ca, -sa * cb], [z, -sa, ca * cb], [z, z, z]])
    d_beta = _mat([[z, z, -ca * sb], [z, z, -sa * sb], [z, z, -cb]])
    return np.stack([d_alpha, d_beta, np.zeros_like(d_alpha)], axis=-3)


def _matvec(A: Array, v: Array) -> Array:
    return np.matmul(A, np.asarray(v, dtype=float)[..., None])[..., 0]


def omega_from_euler_rates(eta: Array, etad: Array) -> Array:
    """Eq (32): base-frame angular velocity from the Euler-angle rates."""
    return _matvec(euler_rate_matrix(eta), etad)


def euler_rates_from_omega(eta: Array, omega: Array) -> Array:
    """Inverse of eq (32) (singular at cos(beta) = 0)."""
    ca, sa, cb, sb, _, _ = _trig(eta)
    omega = np.asarray(omega, dtype=float)
    wx, wy, wz = omega[..., 0], omega[..., 1], omega[..., 2]
    gammad = (ca * wx + sa * wy) / cb
    return np.stack([wz + sb * gammad, -sa * wx + ca * wy, gammad], axis=-1)


def euler_rate_matrix_dot(eta: Array, etad: Array) -> Array:
    """dV/dt = sum_k dV/deta_k etad_k (the velocity-product part of eq 35)."""
    return np.einsum("...kij,...k->...ij", euler_rate_matrix_partials(eta), np.asarray(etad, dtype=float))


def angular_accel_from_euler(eta: Array, etad: Array, etadd: Array) -> Array:
    """Eq (35): d(omega)/dt = V etadd + Vdot etad."""
    return _matvec(euler_rate_matrix(eta), etadd) + _matvec(euler_rate_matrix_dot(eta, etad), etad)


def euler_accel_from_angular(eta: Array, etad: Array, omegad: Array) -> Array:
    """Inverse of eq (35): etadd = V^-1 (omegadot - Vdot etad)."""
    rhs = np.asarray(omegad, dtype=float) - _matvec(euler_rate_matrix_dot(eta, etad), etad)
    return euler_rates_from_omega(eta, rhs)


def quaternion_from_euler(eta: Array) -> Array:
    """Unit quaternion (x, y, z, w) of R = Rz(alpha) Ry(beta) Rx(gamma) (eq 19)."""
    ca, sa, cb, sb, cg, sg = _trig(0.5 * np.asarray(eta, dtype=float))
    return np.stack([ca * cb * sg - sa * sb * cg,
                     ca * sb * cg + sa * cb * sg,
                     sa * cb * cg - ca * sb * sg,
                     ca * cb * cg + sa * sb * sg], axis=-1)


def euler_from_quaternion(q: Array) -> Array:
    """Z-Y-X Euler angles (alpha, beta, gamma) of a quaternion (x, y, z, w); it is normalised first."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r11 = 1.0 - 2.0 * (y * y + z * z)
    r21 = 2.0 * (x * y + w * z)
    r31 = 2.0 * (x * z - w * y)
    r32 = 2.0 * (y * z + w * x)
    r33 = 1.0 - 2.0 * (x * x + y * y)
    return np.stack([np.arctan2(r21, r11), np.arcsin(np.clip(-r31, -1.0, 1.0)), np.arctan2(r32, r33)], axis=-1)
