"""A grasped rigid-body payload: its generalised force is linear in 10 inertial parameters.

The paper carries a payload of mass M with a diagonal inertia centred on the platform (eqs 24, 39).
A part grasped by the end-effector is a general rigid body fixed to the payload frame {A}:

* mass M [kg];
* centre of mass c in {A} [m];
* inertia tensor I_c about c, in {A} [kg m^2], six entries (ixx, ixy, ixz, iyy, iyz, izz).

Its generalised force on phi = (x, y, z, alpha, beta, gamma) (eq 45 for this body alone) is linear
in the inertial parameters (Atkeson, An & Hollerbach 1986)

    pi = (M, M c_x, M c_y, M c_z, Oxx, Oxy, Oxz, Oyy, Oyz, Ozz),   I_O = I_c + M (|c|^2 E - c c^T),

with I_O the inertia about the origin of {A}: F_payload = Y(phi, phidot, phiddot, g) pi. The
derivation (docs/payload.md) is Newton-Euler about the origin of {A}, in {A}: with
a = R^T (xddot - g) the acceleration of the origin less gravity, w = R^T V etadot the angular
velocity (eqs 32, 34) and wdot = R^T (V etaddot + Vdot etadot) its rate (eq 35), the wrench the
platform exerts on the body is

    f = M a + wdot x (M c) + w x (w x (M c)),       n = I_O wdot + w x (I_O w) + (M c) x a,

and by virtual work (delta x, delta theta_A = R^T V delta eta) its generalised force is
F = (R f, V^T R n). Every term is linear in pi, which gives Y column by column (`regressor`).

The paper's platform is the special case c = 0, I_c diagonal, with ``platform_inertia="body"``:
Y pi then equals the platform's share of D phiddot + h + G (tested against `CkcmModel`).

Physical consistency (M >= 0, I_c positive semi-definite and its triangle inequalities) is
equivalent to a positive semi-definite pseudo-inertia matrix (Wensing, Kim & Slotine 2017)

    P(pi) = [[S, M c], [(M c)^T, M]],   S = tr(I_O)/2 E - I_O   (the second moments of the mass),

which is linear in pi, so `project_physical` is the nearest consistent pi in the Frobenius norm of
P. A zero payload (nothing grasped) is consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import types as nt

from .compiling import eager
from .geometry import Orientation
from .kernels import _F1, _F2, _orientation, _zero, helper

Array = np.ndarray

#: entries of pi, in order
PARAMETER_NAMES = ("mass", "mcx", "mcy", "mcz", "oxx", "oxy", "oxz", "oyy", "oyz", "ozz")
N_PARAMETERS = len(PARAMETER_NAMES)
#: the six entries of an inertia tensor, in the order of geometry_msgs/Inertia
INERTIA_ENTRIES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_SYM_NB = np.array(_SYM, dtype=np.int64)  # the same, for the compiled kernels


def inertia_matrix(entries) -> Array:
    """The symmetric 3 x 3 tensor of the six entries (ixx, ixy, ixz, iyy, iyz, izz), (..., 3, 3).

    >>> inertia_matrix([1.0, 0.1, 0.0, 2.0, 0.0, 3.0])[0].tolist()
    [1.0, 0.1, 0.0]
    """
    e = np.asarray(entries, dtype=float)
    out = np.empty(e.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(_SYM):
        out[..., i, j] = out[..., j, i] = e[..., k]
    return out


def inertia_entries(tensor) -> Array:
    """The six entries (ixx, ixy, ixz, iyy, iyz, izz) of a symmetric tensor (..., 3, 3)."""
    t = np.asarray(tensor, dtype=float)
    return np.stack([t[..., i, j] for i, j in _SYM], axis=-1)


def _parallel_axis(mass, com) -> Array:
    """M (|c|^2 E - c c^T): the inertia about the origin of a point mass M at c, (..., 3, 3)."""
    c = np.asarray(com, dtype=float)
    mass = np.asarray(mass, dtype=float)[..., None, None]
    return mass * (
        np.sum(c * c, axis=-1)[..., None, None] * np.eye(3) - c[..., :, None] * c[..., None, :]
    )


@dataclass(frozen=True)
class RigidPayload:
    """A rigid body fixed to {A}: ``mass`` [kg], ``com`` c in {A} [m] and ``inertia`` about c.

    ``inertia`` is about c in {A} [kg m^2], as (ixx, ixy, ixz, iyy, iyz, izz).
    """

    mass: float = 0.0
    com: tuple = (0.0, 0.0, 0.0)
    inertia: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "com", tuple(float(v) for v in np.ravel(self.com)))
        object.__setattr__(self, "inertia", tuple(float(v) for v in np.ravel(self.inertia)))
        if len(self.com) != 3 or len(self.inertia) != 6:
            raise ValueError(
                f"payload: com needs 3 values and inertia 6, got {len(self.com)} and "
                f"{len(self.inertia)}"
            )
        if not np.all(np.isfinite(self.parameters())):
            raise ValueError("payload: every value must be finite")

    def parameters(self) -> Array:
        """Pi (10,): (M, M c, I_O entries).

        I_O = I_c + M (|c|^2 E - c c^T) is the inertia about the origin.
        """
        c = np.asarray(self.com)
        I_O = inertia_matrix(self.inertia) + _parallel_axis(self.mass, c)
        return np.concatenate([[self.mass], self.mass * c, inertia_entries(I_O)])

    @classmethod
    def from_parameters(cls, pi) -> RigidPayload:
        """The body of a parameter vector pi (10,); c = 0 where M = 0."""
        pi = np.asarray(pi, dtype=float)
        mass = float(pi[0])
        com = pi[1:4] / mass if mass > 0.0 else np.zeros(3)
        I_c = inertia_matrix(pi[4:10]) - _parallel_axis(mass, com)
        return cls(mass, tuple(com), tuple(inertia_entries(I_c)))

    def is_physical(self, tol: float = 1e-12) -> bool:
        """M >= 0, I_c positive semi-definite and its triangle inequalities (to ``tol``)."""
        return bool(is_physical(self.parameters(), tol))


def pseudo_inertia(pi) -> Array:
    """P(pi) (..., 4, 4): [[S, M c], [(M c)^T, M]] with S = tr(I_O)/2 E - I_O (linear in pi)."""
    pi = np.asarray(pi, dtype=float)
    I_O = inertia_matrix(pi[..., 4:10])
    P = np.empty(pi.shape[:-1] + (4, 4))
    P[..., :3, :3] = 0.5 * np.trace(I_O, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - I_O
    P[..., :3, 3] = P[..., 3, :3] = pi[..., 1:4]
    P[..., 3, 3] = pi[..., 0]
    return P


def is_physical(pi, tol: float = 1e-12) -> Array:
    """Physical consistency of pi (..., 10): the smallest eigenvalue of P(pi) >= -tol."""
    pi = np.asarray(pi, dtype=float)
    flat = np.ascontiguousarray(pi.reshape(-1, N_PARAMETERS))
    return (_batch_project(flat, 0.0)[1] >= -tol).reshape(pi.shape[:-1])


def project_physical(pi, floor: float = 0.0) -> Array:
    """The nearest pi (in the Frobenius norm of P) whose pseudo-inertia has eigenvalues >= floor.

    The eigenvalues of P(pi) clipped at ``floor``; (..., 10).

    >>> bad = RigidPayload(1.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 1.0, 0.0, 3.0)).parameters()
    >>> bool(is_physical(bad)), bool(is_physical(project_physical(bad)))
    (False, True)
    """
    pi = np.asarray(pi, dtype=float)
    flat = np.ascontiguousarray(pi.reshape(-1, N_PARAMETERS))
    return _batch_project(flat, float(floor))[0].reshape(pi.shape)


@helper
def _project(pi, floor, out):
    """Out <- pi projected as `project_physical`; returns the smallest eigenvalue before clipping.

    The eigenvalues of P(pi) by cyclic Jacobi rotations, clipped at floor. out may be pi.
    """
    P = np.empty((4, 4))
    Q = np.zeros((4, 4))
    for i in range(4):
        Q[i, i] = 1.0
    tr = 0.5 * (pi[4] + pi[7] + pi[9])
    for k in range(6):
        i, j = _SYM_NB[k]
        P[i, j] = P[j, i] = -pi[4 + k]
    for i in range(3):
        P[i, i] += tr
        P[i, 3] = P[3, i] = pi[1 + i]
    P[3, 3] = pi[0]
    scale = 0.0
    for i in range(4):
        for j in range(4):
            scale += P[i, j] * P[i, j]
    for _ in range(30):
        off = 0.0
        for i in range(3):
            for j in range(i + 1, 4):
                off += P[i, j] * P[i, j]
        if off <= 1e-32 * scale or off == 0.0:
            break
        for p in range(3):
            for q in range(p + 1, 4):
                if P[p, q] == 0.0:
                    continue
                theta = 0.5 * (P[q, q] - P[p, p]) / P[p, q]
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for r in range(4):  # P <- P G, then G^T P, Q <- Q G
                    prp, prq = P[r, p], P[r, q]
                    P[r, p], P[r, q] = c * prp - sn * prq, sn * prp + c * prq
                for r in range(4):
                    ppr, pqr = P[p, r], P[q, r]
                    P[p, r], P[q, r] = c * ppr - sn * pqr, sn * ppr + c * pqr
                for r in range(4):
                    qrp, qrq = Q[r, p], Q[r, q]
                    Q[r, p], Q[r, q] = c * qrp - sn * qrq, sn * qrp + c * qrq
    smallest = P[0, 0]
    w = np.empty(4)
    for i in range(4):
        smallest = min(smallest, P[i, i])
        w[i] = max(P[i, i], floor)
    for i in range(4):  # P <- Q diag(w) Q^T
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += Q[i, k] * w[k] * Q[j, k]
            P[i, j] = acc
    tr = P[0, 0] + P[1, 1] + P[2, 2]  # I_O = tr(S) E - S
    out[0] = P[3, 3]
    for i in range(3):
        out[1 + i] = 0.5 * (P[i, 3] + P[3, i])
    for k in range(6):
        i, j = _SYM_NB[k]
        out[4 + k] = (tr if i == j else 0.0) - 0.5 * (P[i, j] + P[j, i])
    return smallest


@eager(nt.Tuple((_F2, _F1))(_F2, nt.float64), error_model="numpy")
def _batch_project(pis, floor):
    """Every row of pis (N, 10) projected by `_project`, and the smallest eigenvalues (N,)."""
    out = np.empty((pis.shape[0], pis.shape[1]))
    smallest = np.empty(pis.shape[0])
    for n in range(pis.shape[0]):
        smallest[n] = _project(pis[n], floor, out[n])
    return out, smallest


# --------------------------------------------------------------------------- the regressor
@helper
def _inertia_columns(v0, v1, v2, L):
    """L (3, 6) <- L(v) with I_O v = L(v) (oxx, oxy, oxz, oyy, oyz, ozz)."""
    _zero(L)
    L[0, 0], L[0, 1], L[0, 2] = v0, v1, v2
    L[1, 1], L[1, 3], L[1, 4] = v0, v1, v2
    L[2, 2], L[2, 4], L[2, 5] = v0, v1, v2


@eager(nt.float64[:, :, ::1](_F2, _F2, _F2, _F1), error_model="numpy")
def _regressor(phi, phid, phidd, g):
    """Y (N, 6, 10) for poses phi, rates phid, accelerations phidd (N, 6) and gravity g (3,)."""
    n = phi.shape[0]
    Y = np.zeros((n, 6, 10))
    R, V, dV = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    work = np.empty((6, 3))
    a, w, wd, ab, wb, wdb = work[0], work[1], work[2], work[3], work[4], work[5]
    Yb, Lx, Lw = np.empty((6, 10)), np.empty((3, 6)), np.empty((3, 6))
    VtR = np.empty((3, 3))
    for p in range(n):
        _orientation(phi[p, 3:6], R, V, dV)
        ad, bd, gd = phid[p, 3], phid[p, 4], phid[p, 5]
        for i in range(3):
            a[i] = phidd[p, i] - g[i]
            w[i] = V[i, 0] * ad + V[i, 1] * bd + V[i, 2] * gd
            # eq (35): V etaddot + Vdot etadot, with the Q_k rows dV of eq (36)
            wd[i] = (
                V[i, 0] * phidd[p, 3]
                + V[i, 1] * phidd[p, 4]
                + V[i, 2] * phidd[p, 5]
                + ad * (bd * dV[0, i] + gd * dV[1, i])
                + bd * gd * dV[2, i]
            )
        for i in range(3):  # into {A}
            ab[i] = R[0, i] * a[0] + R[1, i] * a[1] + R[2, i] * a[2]
            wb[i] = R[0, i] * w[0] + R[1, i] * w[1] + R[2, i] * w[2]
            wdb[i] = R[0, i] * wd[0] + R[1, i] * wd[1] + R[2, i] * wd[2]
        _zero(Yb)
        w0, w1, w2 = wb[0], wb[1], wb[2]
        # f: M a + [wdot]x (M c) + [w]x^2 (M c)
        wsq = w0 * w0 + w1 * w1 + w2 * w2
        for i in range(3):
            Yb[i, 0] = ab[i]
            for j in range(3):
                Yb[i, 1 + j] = wb[i] * wb[j] - (wsq if i == j else 0.0)
        Yb[0, 2] -= wdb[2]
        Yb[0, 3] += wdb[1]
        Yb[1, 1] += wdb[2]
        Yb[1, 3] -= wdb[0]
        Yb[2, 1] -= wdb[1]
        Yb[2, 2] += wdb[0]
        # n: (M c) x a = -[a]x (M c)
        Yb[3, 2], Yb[3, 3] = ab[2], -ab[1]
        Yb[4, 1], Yb[4, 3] = -ab[2], ab[0]
        Yb[5, 1], Yb[5, 2] = ab[1], -ab[0]
        # n: I_O wdot + w x (I_O w); column k of L(v) is what parameter 4 + k contributes to I_O v
        x0, x1, x2 = wdb[0], wdb[1], wdb[2]
        _inertia_columns(x0, x1, x2, Lx)
        _inertia_columns(w0, w1, w2, Lw)
        for k in range(6):
            c0, c1, c2 = Lw[0, k], Lw[1, k], Lw[2, k]
            Yb[3, 4 + k] = Lx[0, k] + w1 * c2 - w2 * c1
            Yb[4, 4 + k] = Lx[1, k] + w2 * c0 - w0 * c2
            Yb[5, 4 + k] = Lx[2, k] + w0 * c1 - w1 * c0
        # F = (R f, V^T R n)
        for i in range(3):
            for j in range(3):
                VtR[i, j] = V[0, i] * R[0, j] + V[1, i] * R[1, j] + V[2, i] * R[2, j]
        for k in range(10):
            for i in range(3):
                Y[p, i, k] = R[i, 0] * Yb[0, k] + R[i, 1] * Yb[1, k] + R[i, 2] * Yb[2, k]
                Y[p, 3 + i, k] = VtR[i, 0] * Yb[3, k] + VtR[i, 1] * Yb[4, k] + VtR[i, 2] * Yb[5, k]
    return Y


def regressor(phi, phid, phidd, g) -> Array:
    """Y (..., 6, 10) with F_payload = Y pi, for phi, phidot, phiddot (..., 6) and gravity g.

    g (3,) is in {B}. The leading shapes broadcast; a single pose gives (6, 10).
    """
    vs = [np.asarray(v, dtype=np.float64) for v in (phi, phid, phidd)]
    g = np.ascontiguousarray(g, dtype=np.float64)
    if all(v.shape == (6,) and v.flags.c_contiguous and v.flags.writeable for v in vs):
        return _regressor(vs[0].reshape(1, 6), vs[1].reshape(1, 6), vs[2].reshape(1, 6), g)[0]
    lead = np.broadcast_shapes(*(v.shape[:-1] for v in vs))
    args = [np.broadcast_to(v, lead + (6,)).reshape(-1, 6) for v in vs]
    args = [x if x.flags.writeable and x.flags.c_contiguous else x.copy() for x in args]
    Y = _regressor(args[0], args[1], args[2], g)
    return Y.reshape(lead + (6, 10))


def generalized_force(phi, phid, phidd, g, pi) -> Array:
    """F_payload = Y pi (..., 6) for parameters pi (10,) or (..., 10)."""
    return (regressor(phi, phid, phidd, g) @ np.asarray(pi, dtype=float)[..., None])[..., 0]


def kinetic_energy(phi, phid, pi) -> Array:
    """K of the body pi (...,) [J]: 1/2 M |xdot|^2 + xdot . R (w x M c) + 1/2 w^T I_O w.

    With w = R^T V etadot in {A} (eqs 32, 34).
    """
    phi, phid, pi = (np.asarray(v, dtype=float) for v in (phi, phid, pi))
    o = Orientation(phi[..., 3:6])
    Rt = np.swapaxes(o.R, -1, -2)
    w = (Rt @ o.omega(phid[..., 3:6])[..., None])[..., 0]
    xdot = phid[..., :3]
    I_O = inertia_matrix(pi[..., 4:10])
    v_cross = (o.R @ np.cross(w, pi[..., 1:4])[..., None])[..., 0]
    return (
        0.5 * pi[..., 0] * np.sum(xdot * xdot, axis=-1)
        + np.sum(xdot * v_cross, axis=-1)
        + 0.5 * np.sum(w * (I_O @ w[..., None])[..., 0], axis=-1)
    )


def potential_energy(phi, g, pi) -> Array:
    """P of the body pi (...,) [J]: -g . (M x + R M c) for gravity g (3,) in {B}."""
    phi, pi = np.asarray(phi, dtype=float), np.asarray(pi, dtype=float)
    R = Orientation(phi[..., 3:6]).R
    moment = pi[..., 0:1] * phi[..., :3] + (R @ pi[..., 1:4, None])[..., 0]
    return -np.sum(moment * np.asarray(g, dtype=float), axis=-1)
