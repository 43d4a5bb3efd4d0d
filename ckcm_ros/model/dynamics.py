"""Lagrangian dynamics in Cartesian coordinates (paper section 3.3), in closed form.

F = d/dt dL/dphidot - dL/dphi = D(phi) phiddot + h(phi, phidot) + G(phi)         (eqs 37, 45)

The paper's printed D, H and G (eqs 46-54) are damaged (NOTES.md); here every term is derived from the
energies themselves. Each part of the kinetic energy is a quadratic form of a velocity w = A(phi) phidot:

* payload translation, 1/2 M abs(xdot)^2                                  (eq 39, third sum)
* payload rotation, 1/2 omega^T diag(I) omega with omega = W(eta) etadot   (eq 39, last sum; eqs 32-34)
    ``platform_inertia="paper"``: W = V, the base-frame omega of eq (32) with a diagonal inertia;
    ``platform_inertia="body"``:  W = R^T V, omega in the payload frame (exact for any principal inertias).
* links, lumped as a mass m at l_ci = d0 + d1 l_i from B_i (eqs 40-42):
    ``link_model="paper"``: 1/2 m (l_ci^2 thetadot_i^2 + d1^2 ldot_i^2)    (eq 39 with the fix of NOTES.md)
    ``link_model="point_mass"``: 1/2 m abs(pdot_ci)^2 with p_ci = b_i + l_ci u_i, which adds the azimuth
    rate the paper drops: abs(udot)^2 = thetadot^2 + cos^2(theta) psidot^2.

For a true Jacobian A = dp/dphi with constant weight the velocity product is A^T W (Adot phidot), with
Adot phidot the acceleration of p at phiddot = 0; the link elevation term has the weight m l_ci^2(phi),
which adds 2 m l_ci d1 ldot thetadot T_i - m l_ci d1 thetadot^2 J_i (the d1 terms of eq 48); the rotation
term is not a Jacobian (omega is no derivative of a position) and takes the general form
h = Wdot^T I omega - [dW_j etadot]_j I omega + W^T I (Wdot etadot).

Potential (eq 43 for any gravity vector g in {B}): P = -M g.d - m sum_i g.p_ci, so
G = -M (g, 0) - m sum_i (dp_ci/dphi)^T g, which is eq (53) corrected when g = (0, 0, -g0).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .geometry import euler_rate_matrix_partials, rotation_partials
from .kinematics import LegState

Array = np.ndarray

LINK_MODELS = ("paper", "point_mass")
PLATFORM_INERTIAS = ("paper", "body")


class ForceSplit(NamedTuple):
    """Generalised (or actuator) forces split into the paper's terms (eq 45), each (..., 6)."""

    inertial: Array   # D phiddot
    velocity: Array   # h(phi, phidot): centrifugal and Coriolis
    gravity: Array    # G(phi)
    total: Array


@dataclass(frozen=True)
class MassProperties:
    """The inertial constants of eqs (39)-(43)."""

    m: float
    M: float
    d0: float
    d1: float
    inertia: Array   # (3,) principal inertias I1..I3
    g: Array         # (3,) gravity in {B}


def _mv(A: Array, v: Array) -> Array:
    return np.matmul(A, v[..., None])[..., 0]


def _mtv(A: Array, v: Array) -> Array:
    """A^T v for stacks of matrices."""
    return np.matmul(v[..., None, :], A)[..., 0, :]


def rotation_velocity_matrix(legs: LegState, platform_inertia: str) -> tuple[Array, Array]:
    """W(eta) with omega = W etadot, and its partials dW/deta_k ((..., 3, 3, 3), k first)."""
    V = legs.V
    dV = euler_rate_matrix_partials(legs.eta)
    if platform_inertia == "paper":
        return V, dV
    Rt = np.swapaxes(legs.R, -1, -2)
    dRt = np.swapaxes(rotation_partials(legs.eta), -1, -2)
    return np.matmul(Rt, V), np.matmul(dRt, V[..., None, :, :]) + np.matmul(Rt[..., None, :, :], dV)


def com_jacobians(legs: LegState, mp: MassProperties) -> Array:
    """dp_ci/dphi = d0 du_i/dphi + d1 dq_i/dphi, (..., 6, 3, 6): link centres of mass (eq 40)."""
    return mp.d0 * legs.dudphi + mp.d1 * legs.U


def mass_matrix(legs: LegState, mp: MassProperties, link_model: str, platform_inertia: str) -> Array:
    """D(phi) of eq (45) (eqs 46-47 corrected), (..., 6, 6), symmetric positive definite."""
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        T, J = legs.T, legs.J
        Tw = T * (mp.m * lc * lc)[..., None]
        D = np.matmul(np.swapaxes(Tw, -1, -2), T) + (mp.m * mp.d1 ** 2) * np.matmul(np.swapaxes(J, -1, -2), J)
    else:
        A = com_jacobians(legs, mp).reshape(legs.l.shape[:-1] + (18, 6))
        D = mp.m * np.matmul(np.swapaxes(A, -1, -2), A)
    W, _ = rotation_velocity_matrix(legs, platform_inertia)
    D[..., 0:3, 0:3] += mp.M * np.eye(3)
    D[..., 3:6, 3:6] += np.matmul(np.swapaxes(W, -1, -2) * mp.inertia, W)
    return D


@dataclass(frozen=True)
class LegRates:
    """Leg rates at (phi, phidot) and the accelerations they produce when phiddot = 0."""

    ldot: Array     # (..., 6)
    udot: Array     # (..., 6, 3)
    qdd0: Array     # (..., 6, 3) velocity-product part of qddot
    ldd0: Array     # (..., 6)
    udd0: Array     # (..., 6, 3)


def leg_rates(legs: LegState, phid: Array) -> LegRates:
    """Differentiate q_i = R a_i + d - b_i twice: qddot = xddot + omegadot x Ra + omega x (omega x Ra)."""
    etad = phid[..., 3:6]
    omega = _mv(legs.V, etad)
    Vdot = np.einsum("...kij,...k->...ij", euler_rate_matrix_partials(legs.eta), etad)
    omegad0 = _mv(Vdot, etad)
    w = omega[..., None, :]
    qdot = phid[..., None, 0:3] + np.cross(w, legs.Ra)
    qdd0 = np.cross(omegad0[..., None, :], legs.Ra) + np.cross(w, np.cross(w, legs.Ra))
    ldot = np.sum(legs.u * qdot, axis=-1)
    l = legs.l[..., None]
    udot = (qdot - legs.u * ldot[..., None]) / l
    ldd0 = np.sum(legs.u * qdd0, axis=-1) + legs.l * np.sum(udot * udot, axis=-1)
    udd0 = (qdd0 - 2.0 * udot * ldot[..., None] - legs.u * ldd0[..., None]) / l
    return LegRates(ldot=ldot, udot=udot, qdd0=qdd0, ldd0=ldd0, udd0=udd0)


def velocity_term(legs: LegState, phid: Array, mp: MassProperties, link_model: str,
                  platform_inertia: str) -> Array:
    """h(phi, phidot) of eq (45): centrifugal and Coriolis forces (replaces the damaged eqs 48-52)."""
    phid = np.asarray(phid, dtype=float)
    rates = leg_rates(legs, phid)
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        cos_t = np.hypot(legs.u[..., 0], legs.u[..., 1])
        thetad = rates.udot[..., 2] / cos_t
        thetadd0 = (rates.udd0[..., 2] + legs.u[..., 2] * thetad ** 2) / cos_t
        wT = mp.m * (lc * lc * thetadd0 + 2.0 * lc * mp.d1 * rates.ldot * thetad)
        wJ = mp.m * (mp.d1 ** 2 * rates.ldd0 - lc * mp.d1 * thetad ** 2)
        h = _mtv(legs.T, wT) + _mtv(legs.J, wJ)
    else:
        pdd0 = mp.d0 * rates.udd0 + mp.d1 * rates.qdd0
        A = com_jacobians(legs, mp)
        h = mp.m * np.sum(np.matmul(pdd0[..., :, None, :], A)[..., 0, :], axis=-2)
    etad = phid[..., 3:6]
    W, dW = rotation_velocity_matrix(legs, platform_inertia)
    Iw = mp.inertia * _mv(W, etad)
    Wdot = np.einsum("...kij,...k->...ij", dW, etad)
    dW_etad = np.matmul(dW, etad[..., None, :, None])[..., 0]        # (..., j, 3): dW_j etadot
    h_rot = _mtv(Wdot, Iw) - np.sum(dW_etad * Iw[..., None, :], axis=-1) + _mtv(W, mp.inertia * _mv(Wdot, etad))
    return np.concatenate([h[..., 0:3], h[..., 3:6] + h_rot], axis=-1)


def gravity_term(legs: LegState, mp: MassProperties) -> Array:
    """G(phi) of eq (45) (eqs 53-54 corrected), for the gravity vector g in {B}."""
    A = com_jacobians(legs, mp)
    G = -mp.m * np.sum(np.matmul(mp.g, A), axis=-2)
    G[..., 0:3] -= mp.M * mp.g
    return G


def kinetic_energy(legs: LegState, phid: Array, mp: MassProperties, link_model: str,
                   platform_inertia: str) -> Array:
    """K of eq (39) (corrected) for the chosen link model and inertia convention, (...,)."""
    phid = np.asarray(phid, dtype=float)
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        thetad = _mv(legs.T, phid)
        ldot = _mv(legs.J, phid)
        links = 0.5 * mp.m * np.sum(lc * lc * thetad ** 2 + mp.d1 ** 2 * ldot ** 2, axis=-1)
    else:
        pdot = np.matmul(com_jacobians(legs, mp), phid[..., None, :, None])[..., 0]
        links = 0.5 * mp.m * np.sum(pdot * pdot, axis=(-1, -2))
    W, _ = rotation_velocity_matrix(legs, platform_inertia)
    omega = _mv(W, phid[..., 3:6])
    return links + 0.5 * mp.M * np.sum(phid[..., 0:3] ** 2, axis=-1) + 0.5 * np.sum(mp.inertia * omega ** 2, axis=-1)


def potential_energy(legs: LegState, b: Array, phi: Array, mp: MassProperties) -> Array:
    """P of eq (43) for any gravity vector: -M g.d - m sum_i g.p_ci, (...,)."""
    lc = mp.d0 + mp.d1 * legs.l
    p_c = b + lc[..., None] * legs.u
    return -mp.M * np.sum(mp.g * np.asarray(phi)[..., 0:3], axis=-1) - mp.m * np.sum(p_c @ mp.g, axis=-1)
