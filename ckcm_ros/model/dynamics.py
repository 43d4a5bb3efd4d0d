"""Lagrangian dynamics in Cartesian coordinates (paper section 3.3), in closed form.

F = d/dt dL/dphidot - dL/dphi = D(phi) phiddot + h(phi, phidot) + G(phi)         (eqs 37, 45)

The paper's printed D, H and G (eqs 46-54) are damaged (docs/paper_errata.md); here every term is
derived from the energies themselves. Each part of the kinetic energy is a quadratic form of a
velocity w = A(phi) phidot:

* payload translation, 1/2 M abs(xdot)^2                              (eq 39, third sum)
* payload rotation, 1/2 omega^T diag(I) omega, omega = W(eta) etadot  (eq 39, last sum; eqs 32-34)
    ``platform_inertia="paper"``: W = V, the base-frame omega of eq (32) with a diagonal inertia;
    ``platform_inertia="body"``:  W = R^T V, omega in the payload frame (exact for any
      principal inertias).
* links, lumped as a mass m at l_ci = d0 + d1 l_i from B_i (eqs 40-42):
    ``link_model="paper"``: 1/2 m (l_ci^2 thetadot_i^2 + d1^2 ldot_i^2)
      (eq 39 fixed, docs/paper_errata.md)
    ``link_model="point_mass"``: 1/2 m abs(pdot_ci)^2 with p_ci = b_i + l_ci u_i, which adds the
      azimuth rate the paper drops: abs(udot)^2 = thetadot^2 + cos^2(theta) psidot^2.

For a true Jacobian A = dp/dphi with constant weight the velocity product is A^T W (Adot phidot),
with Adot phidot the acceleration of p at phiddot = 0; the link elevation term has the weight
m l_ci^2(phi), which adds 2 m l_ci d1 ldot thetadot T_i - m l_ci d1 thetadot^2 J_i (the d1 terms of
eq 48); the rotation term is not a Jacobian (omega is no derivative of a position): see
`RotationTerms`.

Potential (eq 43 for any gravity vector g in {B}): P = -M g.d - m sum_i g.p_ci, so
G = -M (g, 0) - m sum_i (dp_ci/dphi)^T g, which is eq (53) corrected when g = (0, 0, -g0).

This is the reference implementation (pure numpy, batched); the model calls kernels.py for D, h, G,
the force splits and the forward dynamics, and the tests compare the kernels against these
functions. The energies here still serve `CkcmModel.kinetic_energy` and `potential_energy`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .kinematics import _EYE3, LegState, cross, rowdot, skew

Array = np.ndarray

LINK_MODELS = ("paper", "point_mass")
PLATFORM_INERTIAS = ("paper", "body")

#: The verticality margin of each link model: the smallest cos(theta_i) (eq 29; the sine of the
#: angle between link i and the vertical) at which the workspace check accepts a pose. The
#: ``"paper"`` model describes a link by its elevation theta_i alone, which has no derivative where
#: the link is vertical: T of eq (31) divides by l_i cos(theta_i), and the velocity term gains the
#: centripetal force of the azimuth rate that the model drops, about
#: m l_ci^2 w_i^2 / (l_i cos(theta_i)) for a link swinging at w_i [rad/s] (3e5 N at 1 um from a
#: vertical link at the actuator speed limit, NaN on it). A margin
#: of 2 deg (cos(theta) >= sin 2 deg) keeps its disagreement with the exact ``"point_mass"`` forces
#: near a vertical link (60 N at most, measured with the eq (58) machine at its speed and
#: acceleration limits) within the one it has anywhere else in the workspace (up to 80 N, 4 % of
#: f_max): test/model/test_edges.py. The paper's own ellipse comes within 4.8 deg of the vertical.
#: The ``"point_mass"`` model is exact there and needs no margin.
LEG_TILT_MIN = {"paper": float(np.sin(np.radians(2.0))), "point_mass": 0.0}


class ForceSplit(NamedTuple):
    """Generalised (or actuator) forces split into the paper's terms (eq 45), each (..., 6).

    In a batch, a pose whose forces cannot be computed (J singular for actuator forces) has NaN in
    every term; `ok` marks the poses that have their values.
    """

    inertial: Array  # D phiddot
    velocity: Array  # h(phi, phidot): centrifugal and Coriolis
    gravity: Array  # G(phi)
    total: Array

    @property
    def ok(self) -> Array:
        """(...,) bool: True where every term of the pose is finite."""
        return np.isfinite(self.total).all(axis=-1)


@dataclass(frozen=True)
class MassProperties:
    """The inertial constants of eqs (39)-(43)."""

    m: float
    M: float
    d0: float
    d1: float
    inertia: Array  # (3,) principal inertias I1..I3
    g: Array  # (3,) gravity in {B}


def _mv(A: Array, v: Array) -> Array:
    return (A @ v[..., None])[..., 0]


def _mtv(A: Array, v: Array) -> Array:
    """A^T v for stacks of matrices."""
    return (v[..., None, :] @ A)[..., 0, :]


def com_jacobians(legs: LegState, mp: MassProperties) -> Array:
    """dp_ci/dphi = d0 du_i/dphi + d1 dq_i/dphi, (..., 6, 3, 6): link centres of mass (eq 40)."""
    return mp.d0 * legs.dudphi + mp.d1 * legs.U


class RotationTerms:
    """The payload rotation energy 1/2 w^T diag(I) w with w = W etadot (eq 39, last sum).

    ``"paper"``: W = V, w the base-frame omega of eq (32). ``"body"``: W = R^T V, w in the payload
    frame. The velocity product is h = W^T (I wdot0 + s w x I w) with wdot0 the part of wdot at
    etaddot = 0: s = +1 for the body frame (Euler's equations) and s = -1 for the base-frame form
    of the paper (its structure constants have the opposite sign).
    """

    def __init__(self, legs: LegState, platform_inertia: str) -> None:
        o = legs.orientation
        self.body = platform_inertia == "body"
        self._Rt: Array | None = None
        self.W = o.V
        if self.body:
            self._Rt = o.R.swapaxes(-1, -2)
            self.W = self._Rt @ o.V

    def mass_block(self, inertia: Array) -> Array:
        """W^T diag(I) W, the rotational block of D (eq 47 corrected)."""
        return (self.W.swapaxes(-1, -2) * inertia) @ self.W

    def velocity_term(self, omega: Array, omegad0: Array, inertia: Array) -> Array:
        """Centrifugal and gyroscopic generalised forces on (alpha, beta, gamma).

        From the base-frame omega = V etadot and its velocity-product rate omegad0 = Vdot etadot.
        """
        if self._Rt is not None:  # the body frame
            omega, omegad0 = _mv(self._Rt, omega), _mv(self._Rt, omegad0)
        gyro = _mv(skew(omega), inertia * omega)
        return _mtv(self.W, inertia * omegad0 + gyro if self.body else inertia * omegad0 - gyro)

    def energy(self, etad: Array, inertia: Array) -> Array:
        """The rotation energy 1/2 w^T diag(I) w, w = W etadot, for Euler rates etad (..., 3)."""
        w = _mv(self.W, etad)
        return 0.5 * rowdot(w, inertia * w)


def mass_matrix(
    legs: LegState, mp: MassProperties, link_model: str, platform_inertia: str
) -> Array:
    """D(phi) of eq (45) (eqs 46-47 corrected), (..., 6, 6), symmetric positive definite."""
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        T, J = legs.T, legs.J
        D = (T.swapaxes(-1, -2) * (mp.m * lc * lc)[..., None, :]) @ T + (mp.m * mp.d1**2) * (
            J.swapaxes(-1, -2) @ J
        )
    else:
        D = _point_mass_links(legs, mp)
    D[..., 0:3, 0:3] += mp.M * _EYE3
    D[..., 3:6, 3:6] += RotationTerms(legs, platform_inertia).mass_block(mp.inertia)
    return D


def _point_mass_links(legs: LegState, mp: MassProperties) -> Array:
    """M sum_i A_i^T A_i for A_i = dp_ci/dphi = P_i dq_i/dphi, P_i = c_i I - e_i u_i u_i^T.

    Here c = d0/l + d1 and e = d0/l. With dq_i/dphi = [I, B_i], B_i = -[R a_i]x V and
    u_i^T dq_i/dphi = J_i,

        A_i^T A_i = c_i^2 [[I, B_i], [B_i^T, V^T (abs(R a_i)^2 I - R a_i R a_i^T) V]]
                    + (e_i^2 - 2 c_i e_i) J_i^T J_i,

    so the sum over the links is taken on 3-vectors and 3x3 matrices before the 6x6 products.
    """
    e = mp.d0 / legs.l
    c = e + mp.d1
    k = mp.m * c * c
    V, Ra, J = legs.orientation.V, legs.Ra, legs.J
    D = (J.swapaxes(-1, -2) * (mp.m * (e * e - 2.0 * c * e))[..., None, :]) @ J
    k_sum = np.add.reduce(k, axis=-1)[..., None, None]
    B = -(skew((k[..., None, :] @ Ra)[..., 0, :]) @ V)
    inner = (k * rowdot(Ra, Ra)).sum(axis=-1)[..., None, None] * _EYE3 - (
        Ra.swapaxes(-1, -2) * k[..., None, :]
    ) @ Ra
    D[..., 0:3, 0:3] += k_sum * _EYE3
    D[..., 0:3, 3:6] += B
    D[..., 3:6, 0:3] += B.swapaxes(-1, -2)
    D[..., 3:6, 3:6] += V.swapaxes(-1, -2) @ inner @ V
    return D


class LegRates:
    """Leg rates at (phi, phidot) and the accelerations they produce when phiddot = 0.

    qddot_i = xddot + omegadot x R a_i + omega x (omega x R a_i); l = abs(q); u = q / l:
    lddot = u.qddot + l abs(udot)^2 and uddot = (qddot - 2 udot ldot - u lddot) / l.
    """

    def __init__(self, legs: LegState, phid: Array) -> None:
        o = legs.orientation
        etad = phid[..., 3:6]
        #: base-frame angular velocity (eq 32) and the velocity-product part of its rate (eq 35)
        self.omega = omega = o.omega(etad)
        self.omegad0 = omegad0 = o.omega_dot_bias(etad)
        skew_w_t = skew(omega).swapaxes(-1, -2)
        w_x_Ra = legs.Ra @ skew_w_t  # omega x R a_i
        qdot = phid[..., None, 0:3] + w_x_Ra
        #: velocity-product part of qddot (..., 6, 3)
        self.qdd0 = legs.Ra @ skew(omegad0).swapaxes(-1, -2) + w_x_Ra @ skew_w_t
        #: ldot (..., 6) (eq 26)
        self.ldot = rowdot(legs.u, qdot)
        l = legs.l[..., None]
        #: udot (..., 6, 3)
        self.udot = (qdot - legs.u * self.ldot[..., None]) / l
        #: velocity-product parts of lddot and uddot
        self.ldd0 = rowdot(legs.u, self.qdd0) + legs.l * rowdot(self.udot, self.udot)
        self.udd0 = (
            self.qdd0 - 2.0 * self.udot * self.ldot[..., None] - legs.u * self.ldd0[..., None]
        ) / l


def leg_rates(legs: LegState, phid: Array) -> LegRates:
    """Leg rates at (phi, phidot), see `LegRates`."""
    return LegRates(legs, np.asarray(phid, dtype=float))


def velocity_term(
    legs: LegState, phid: Array, mp: MassProperties, link_model: str, platform_inertia: str
) -> Array:
    """h(phi, phidot) of eq (45): centrifugal and Coriolis forces.

    This replaces the damaged eqs 48-52.
    """
    phid = np.asarray(phid, dtype=float)
    rates = leg_rates(legs, phid)
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        thetad = rates.udot[..., 2] / legs.cos_theta
        thetadd0 = (rates.udd0[..., 2] + legs.u[..., 2] * thetad**2) / legs.cos_theta
        wT = mp.m * lc * (lc * thetadd0 + 2.0 * mp.d1 * rates.ldot * thetad)
        wJ = mp.m * mp.d1 * (mp.d1 * rates.ldd0 - lc * thetad**2)
        h = _mtv(legs.T, wT) + _mtv(legs.J, wJ)
    else:
        # m sum_i A_i^T pddot0_i = m sum_i (dq_i/dphi)^T P_i pddot0_i, summed over the links first
        pdd0 = mp.d0 * rates.udd0 + mp.d1 * rates.qdd0
        e = mp.d0 / legs.l
        w = (e + mp.d1)[..., None] * pdd0 - (e * rowdot(legs.u, pdd0))[..., None] * legs.u
        h = np.empty(legs.l.shape[:-1] + (6,))
        h[..., 0:3] = mp.m * np.add.reduce(w, axis=-2)
        h[..., 3:6] = (
            mp.m
            * (np.add.reduce(cross(legs.Ra, w), axis=-2)[..., None, :] @ legs.orientation.V)[
                ..., 0, :
            ]
        )
    h[..., 3:6] += RotationTerms(legs, platform_inertia).velocity_term(
        rates.omega, rates.omegad0, mp.inertia
    )
    return h


def gravity_term(legs: LegState, mp: MassProperties) -> Array:
    """G(phi) of eq (45) (eqs 53-54 corrected), for the gravity vector g in {B}.

    G = -M (g, 0) - m sum_i g^T dp_ci/dphi with
    dp_ci/dphi = (d0 / l_i + d1) dq_i/dphi - d0 u_i J_i / l_i; the sum over the links is taken
    before the projection g^T dq_i/dphi = [g, (R a_i x g)^T V].
    """
    c = mp.m * (mp.d0 / legs.l + mp.d1)  # (..., 6)
    moment = ((c[..., None, :] @ legs.Ra) @ skew(mp.g)) @ legs.orientation.V  # (..., 1, 3)
    G = _mtv(legs.J, (mp.m * mp.d0) * (legs.u @ mp.g) / legs.l)
    G[..., 0:3] -= (np.add.reduce(c, axis=-1)[..., None] + mp.M) * mp.g
    G[..., 3:6] -= moment[..., 0, :]
    return G


def kinetic_energy(
    legs: LegState, phid: Array, mp: MassProperties, link_model: str, platform_inertia: str
) -> Array:
    """K of eq (39) (corrected) for the chosen link model and inertia convention, (...,)."""
    phid = np.asarray(phid, dtype=float)
    if link_model == "paper":
        lc = mp.d0 + mp.d1 * legs.l
        thetad = _mv(legs.T, phid)
        ldot = _mv(legs.J, phid)
        links = 0.5 * mp.m * np.add.reduce(lc * lc * thetad**2 + mp.d1**2 * ldot**2, axis=-1)
    else:
        pdot = com_jacobians(legs, mp) @ phid[..., None, :, None]
        links = 0.5 * mp.m * np.add.reduce(pdot * pdot, axis=(-1, -2, -3))
    rotation = RotationTerms(legs, platform_inertia).energy(phid[..., 3:6], mp.inertia)
    return links + 0.5 * mp.M * rowdot(phid[..., 0:3], phid[..., 0:3]) + rotation


def potential_energy(legs: LegState, b: Array, mp: MassProperties) -> Array:
    """P of eq (43) for any gravity vector: -M g.d - m sum_i g.p_ci, (...,)."""
    lc = mp.d0 + mp.d1 * legs.l
    p_c = b + lc[..., None] * legs.u
    return -mp.M * (legs.phi[..., 0:3] @ mp.g) - mp.m * np.add.reduce(p_c @ mp.g, axis=-1)
