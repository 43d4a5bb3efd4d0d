"""The model at compiled speed: numba single-pose kernels, as gufuncs serving any batch shape.

The physics is the one of `kinematics` and `dynamics` (the numpy reference implementation, which
the tests compare these kernels against); `CkcmModel` calls the gufuncs below.

| gufunc | paper |
|---|---|
| `legs` | eqs (9)-(11) lengths l, eqs (26)-(27) J = dl/dphi |
| `rates` | eq (26) ldot = J phidot, lddot = J phiddot + Jdot phidot |
| `mass_matrix`, `velocity_term`, `gravity_term` | D, h, G of eq (45) (eqs 46-54 corrected) |
| `forces` | eq (45) split into terms, or tau = J^-T F (eq 56 corrected); eq (57) if simplified |
| `forward_dynamics` | phiddot = D^-1 (J^T tau - h - G) |
| `forward_kinematics` | Newton-Raphson on l(phi) = l* (the paper's ref [3]) |

Every gufunc takes one pose (6,) or any leading batch shape (broadcast as numpy does), the machine
constants ``c`` of `constants` and, for the dynamics, the integer options ``opt`` of `options`.
A singular matrix never raises: the pose gets non-finite values and ``ok = False``.

The signatures are explicit, so importing this module compiles every kernel, or loads it from
numba's cache (``cache=True``: next to this file, or in ``NUMBA_CACHE_DIR`` / the user-wide cache
directory when the package directory is read-only). `warm_up` runs each gufunc once; call it before
the first control step.
"""
from __future__ import annotations

import math
import os

import numpy as np
from numba import guvectorize, njit

# layout of the constants vector c
_A, _B, _M_LINK, _M_PAY, _D0, _D1, _INERTIA, _G = 0, 18, 36, 37, 38, 39, 40, 43
N_CONSTANTS = 46
# layout of the options vector opt
_LINK, _BODY, _SIMPLIFIED, _ACTUATOR = range(4)
LINK_MODELS = ("paper", "point_mass")
PLATFORM_INERTIAS = ("paper", "body")


def constants(a, b, m: float, M: float, d0: float, d1: float, inertia, g) -> np.ndarray:
    """The constants vector c: joints a, b (6, 3) (eqs 3-4), m, M, d0, d1 (eqs 40-42), I (eq 24)
    and g."""
    return np.concatenate([np.ravel(a), np.ravel(b), [m, M, d0, d1], np.ravel(inertia),
                           np.ravel(g)]).astype(np.float64)


def options(link_model: str, platform_inertia: str, simplified: bool = False,
            actuator: bool = False) -> np.ndarray:
    """The options vector opt: link model and inertia convention (see `dynamics`), eq (57) if
    ``simplified`` (velocity products dropped), actuator forces tau if ``actuator`` (else F)."""
    return np.array([LINK_MODELS.index(link_model), PLATFORM_INERTIAS.index(platform_inertia),
                     simplified, actuator], dtype=np.int64)


# --------------------------------------------------------------------------- single-pose kernels
# numpy's error model: a zero division gives inf / NaN (marked per pose), never an exception.
# The helpers are compiled into each gufunc, whose cache entry holds them; caching the helpers on
# their own as well made gufuncs loaded from the cache crash (numba 0.68).
_njit = njit(error_model="numpy")
# Gufuncs loaded from numba's cache still crashed in some processes (segfault in gravity_term under
# pytest, numba 0.68), so caching is off unless CKCM_NUMBA_CACHE=1: every import compiles (~15 s).
_CACHE = os.environ.get("CKCM_NUMBA_CACHE") == "1"


@_njit
def _orientation(eta, R, V, dV):
    """Eq (19) R = Rz Ry Rx, eq (34) V, and the rows dV = (dv1/dalpha, dv2/dalpha, dv2/dbeta) of
    the non-constant columns of V (the Q_k of eq 36)."""
    ca, sa = math.cos(eta[0]), math.sin(eta[0])
    cb, sb = math.cos(eta[1]), math.sin(eta[1])
    cg, sg = math.cos(eta[2]), math.sin(eta[2])
    R[0, 0], R[0, 1], R[0, 2] = ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg
    R[1, 0], R[1, 1], R[1, 2] = sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg
    R[2, 0], R[2, 1], R[2, 2] = -sb, cb * sg, cb * cg
    V[0, 0], V[0, 1], V[0, 2] = 0.0, -sa, ca * cb
    V[1, 0], V[1, 1], V[1, 2] = 0.0, ca, sa * cb
    V[2, 0], V[2, 1], V[2, 2] = 1.0, 0.0, -sb
    dV[0, 0], dV[0, 1], dV[0, 2] = -ca, -sa, 0.0
    dV[1, 0], dV[1, 1], dV[1, 2] = -sa * cb, ca * cb, 0.0
    dV[2, 0], dV[2, 1], dV[2, 2] = -ca * sb, -sa * sb, -cb


@_njit
def _cross_V(x0, x1, x2, y0, y1, y2, V, out, row, col):
    """out[row, col:col + 3] = (x cross y)^T V."""
    s0, s1, s2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
    for k in range(3):
        out[row, col + k] = s0 * V[0, k] + s1 * V[1, k] + s2 * V[2, k]


@_njit
def _legs(c, phi, R, V, dV, Ra, l, u, J):
    """Eqs (9)-(11) and (26)-(27): R a_i, l_i, u_i = q_i / l_i, J_i = [u_i, (R a_i x u_i)^T V]."""
    _orientation(phi[3:6], R, V, dV)
    for i in range(6):
        ssq = 0.0
        for j in range(3):
            Ra[i, j] = (R[j, 0] * c[_A + 3 * i] + R[j, 1] * c[_A + 3 * i + 1]
                        + R[j, 2] * c[_A + 3 * i + 2])
            u[i, j] = Ra[i, j] + phi[j] - c[_B + 3 * i + j]
            ssq += u[i, j] * u[i, j]
        l[i] = math.sqrt(ssq)
        for j in range(3):
            u[i, j] /= l[i]
            J[i, j] = u[i, j]
        _cross_V(Ra[i, 0], Ra[i, 1], Ra[i, 2], u[i, 0], u[i, 1], u[i, 2], V, J, i, 3)


@_njit
def _link_jacobian(V, Ra, l, u, J, T):
    """Eqs (30)-(31): T_i = (dq_iz/dphi - u_iz J_i) / q_ip, dq_iz/dphi = [e_z, (R a_i x e_z)^T V].
    """
    for i in range(6):
        den = l[i] * math.hypot(u[i, 0], u[i, 1])
        _cross_V(Ra[i, 0], Ra[i, 1], Ra[i, 2], 0.0, 0.0, 1.0, V, T, i, 3)
        for k in range(6):
            dqz = T[i, k] if k >= 3 else (1.0 if k == 2 else 0.0)
            T[i, k] = (dqz - u[i, 2] * J[i, k]) / den


@_njit
def _rotation_map(body, R, V, W):
    """W of the payload rotation energy 1/2 w^T diag(I) w, w = W etadot: V, or R^T V if body."""
    for j in range(3):
        for k in range(3):
            W[j, k] = (R[0, j] * V[0, k] + R[1, j] * V[1, k] + R[2, j] * V[2, k]) if body \
                else V[j, k]


@_njit
def _add_gram(w, X, D):
    """D += sum_i w_i X_i^T X_i for the rows X_i of X (6, 6); D symmetric."""
    for r in range(6):
        for s in range(r, 6):
            acc = 0.0
            for i in range(6):
                acc += w[i] * X[i, r] * X[i, s]
            D[r, s] += acc
            if s != r:
                D[s, r] += acc


@_njit
def _mass_matrix(c, link, V, Ra, l, u, J, T, W, D, tmp):
    """D(phi) of eq (45), as `dynamics.mass_matrix` (T is filled here for the paper link model)."""
    m, d0, d1 = c[_M_LINK], c[_D0], c[_D1]
    w = tmp[0]
    D[:, :] = 0.0
    if link == 0:
        _link_jacobian(V, Ra, l, u, J, T)
        for i in range(6):
            lc = d0 + d1 * l[i]
            w[i] = m * lc * lc
        _add_gram(w, T, D)
        w[:] = m * d1 * d1
        _add_gram(w, J, D)
    else:
        # m sum_i A_i^T A_i, A_i = (c_i I - e_i u_i u_i^T) dq_i/dphi (dynamics._point_mass_links)
        ksum, kr, inner = 0.0, tmp[1, 0:3], tmp[2:5, 0:3]
        kr[:] = 0.0
        inner[:, :] = 0.0
        for i in range(6):
            e = d0 / l[i]
            ci = e + d1
            w[i] = m * (e * e - 2.0 * ci * e)
            k = m * ci * ci
            ksum += k
            ra2 = Ra[i, 0] ** 2 + Ra[i, 1] ** 2 + Ra[i, 2] ** 2
            for j in range(3):
                kr[j] += k * Ra[i, j]
                inner[j, j] += k * ra2
                for s in range(3):
                    inner[j, s] -= k * Ra[i, j] * Ra[i, s]
        _add_gram(w, J, D)
        for j in range(3):
            D[j, j] += ksum
        for k in range(3):
            # B = -[sum k_i R a_i]x V, column k = -(kr x V_k)
            v0, v1, v2 = V[0, k], V[1, k], V[2, k]
            b0, b1, b2 = (-(kr[1] * v2 - kr[2] * v1), -(kr[2] * v0 - kr[0] * v2),
                          -(kr[0] * v1 - kr[1] * v0))
            D[0, 3 + k] += b0
            D[1, 3 + k] += b1
            D[2, 3 + k] += b2
            D[3 + k, 0] += b0
            D[3 + k, 1] += b1
            D[3 + k, 2] += b2
        for r in range(3):
            for s in range(3):
                acc = 0.0
                for j in range(3):
                    for t in range(3):
                        acc += V[j, r] * inner[j, t] * V[t, s]
                D[3 + r, 3 + s] += acc
    for j in range(3):
        D[j, j] += c[_M_PAY]
    for r in range(3):
        for s in range(3):
            D[3 + r, 3 + s] += (c[_INERTIA] * W[0, r] * W[0, s]
                                + c[_INERTIA + 1] * W[1, r] * W[1, s]
                                + c[_INERTIA + 2] * W[2, r] * W[2, s])


@_njit
def _cross(x, y, out):
    out[0] = x[1] * y[2] - x[2] * y[1]
    out[1] = x[2] * y[0] - x[0] * y[2]
    out[2] = x[0] * y[1] - x[1] * y[0]


@_njit
def _angular_rates(V, dV, phid, omega, od0):
    """Eq (32) omega = V etadot and the velocity-product part of eq (35), od0 = Vdot etadot."""
    ad, bd, gd = phid[3], phid[4], phid[5]
    for j in range(3):
        omega[j] = V[j, 0] * ad + V[j, 1] * bd + V[j, 2] * gd
        od0[j] = ad * (bd * dV[0, j] + gd * dV[1, j]) + bd * gd * dV[2, j]


@_njit
def _leg_rates(phid, omega, od0, ra, ui, li, qd, qdd0, udot, udd0):
    """Rates of one leg at phiddot = 0 (`dynamics.LegRates`); returns (ldot, lddot0).

    qdot = xdot + omega x R a, qddot0 = omegadot0 x R a + omega x (omega x R a), ldot = u.qdot,
    udot = (qdot - u ldot) / l, lddot0 = u.qddot0 + l |udot|^2, uddot0 = (qddot0 - 2 udot ldot
    - u lddot0) / l.
    """
    _cross(omega, ra, qd)
    _cross(omega, qd, qdd0)
    _cross(od0, ra, udd0)
    ldot, ldd0 = 0.0, 0.0
    for j in range(3):
        qd[j] += phid[j]
        qdd0[j] += udd0[j]
        ldot += ui[j] * qd[j]
        ldd0 += ui[j] * qdd0[j]
    ud2 = 0.0
    for j in range(3):
        udot[j] = (qd[j] - ui[j] * ldot) / li
        ud2 += udot[j] * udot[j]
    ldd0 += li * ud2
    for j in range(3):
        udd0[j] = (qdd0[j] - 2.0 * udot[j] * ldot - ui[j] * ldd0) / li
    return ldot, ldd0


@_njit
def _velocity_term(c, link, body, phid, R, V, dV, Ra, l, u, J, T, W, h, tmp):
    """h(phi, phidot) of eq (45), as `dynamics.velocity_term`; T must be filled if link == 0."""
    m, d0, d1 = c[_M_LINK], c[_D0], c[_D1]
    omega, od0, qd, qdd0 = tmp[0, 0:3], tmp[1, 0:3], tmp[2, 0:3], tmp[3, 0:3]
    udot, udd0, wv, mom = tmp[4, 0:3], tmp[5, 0:3], tmp[6, 0:3], tmp[7, 0:3]
    _angular_rates(V, dV, phid, omega, od0)
    mom[:] = 0.0
    h[:] = 0.0
    for i in range(6):
        ra, ui = Ra[i], u[i]
        ldot, ldd0 = _leg_rates(phid, omega, od0, ra, ui, l[i], qd, qdd0, udot, udd0)
        if link == 0:
            lc = d0 + d1 * l[i]
            cos_t = math.hypot(ui[0], ui[1])
            thetad = udot[2] / cos_t
            thetadd0 = (udd0[2] + ui[2] * thetad * thetad) / cos_t
            wT = m * lc * (lc * thetadd0 + 2.0 * d1 * ldot * thetad)
            wJ = m * d1 * (d1 * ldd0 - lc * thetad * thetad)
            for k in range(6):
                h[k] += wT * T[i, k] + wJ * J[i, k]
        else:
            # m A_i^T pddot0_i = m (dq_i/dphi)^T P_i pddot0_i
            e = d0 / l[i]
            up = 0.0
            for j in range(3):
                wv[j] = d0 * udd0[j] + d1 * qdd0[j]
                up += ui[j] * wv[j]
            for j in range(3):
                wv[j] = m * ((e + d1) * wv[j] - e * up * ui[j])
                h[j] += wv[j]
            _cross(ra, wv, qd)
            for j in range(3):
                mom[j] += qd[j]
    if link != 0:
        for k in range(3):
            h[3 + k] += mom[0] * V[0, k] + mom[1] * V[1, k] + mom[2] * V[2, k]
    # payload rotation (`dynamics.RotationTerms`): W^T (I wdot0 + s w x I w)
    if body:
        for j in range(3):
            qd[j] = R[0, j] * omega[0] + R[1, j] * omega[1] + R[2, j] * omega[2]
            udot[j] = R[0, j] * od0[0] + R[1, j] * od0[1] + R[2, j] * od0[2]
        omega[:], od0[:] = qd, udot
    for j in range(3):
        wv[j] = c[_INERTIA + j] * omega[j]
    _cross(omega, wv, qdd0)
    sign = 1.0 if body else -1.0
    for j in range(3):
        wv[j] = c[_INERTIA + j] * od0[j] + sign * qdd0[j]
    for k in range(3):
        h[3 + k] += W[0, k] * wv[0] + W[1, k] * wv[1] + W[2, k] * wv[2]


@_njit
def _gravity_term(c, V, Ra, l, u, J, G):
    """G(phi) of eq (45) (eqs 53-54 corrected), as `dynamics.gravity_term`."""
    m, d0, d1, g = c[_M_LINK], c[_D0], c[_D1], c[_G:_G + 3]
    G[:] = 0.0
    csum, r0, r1, r2 = 0.0, 0.0, 0.0, 0.0
    for i in range(6):
        ci = m * (d0 / l[i] + d1)
        csum += ci
        r0 += ci * Ra[i, 0]
        r1 += ci * Ra[i, 1]
        r2 += ci * Ra[i, 2]
        wg = m * d0 * (u[i, 0] * g[0] + u[i, 1] * g[1] + u[i, 2] * g[2]) / l[i]
        for k in range(6):
            G[k] += wg * J[i, k]
    for j in range(3):
        G[j] -= (csum + c[_M_PAY]) * g[j]
    s0, s1, s2 = r1 * g[2] - r2 * g[1], r2 * g[0] - r0 * g[2], r0 * g[1] - r1 * g[0]
    for k in range(3):
        G[3 + k] -= s0 * V[0, k] + s1 * V[1, k] + s2 * V[2, k]


@_njit
def _lu(A, piv):
    """In-place LU factorisation with partial pivoting of a 6x6 A; False on an exact zero pivot
    (where LAPACK's getrf reports a singular matrix)."""
    n = A.shape[0]
    for k in range(n):
        p, big = k, abs(A[k, k])
        for r in range(k + 1, n):
            if abs(A[r, k]) > big:
                p, big = r, abs(A[r, k])
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for s in range(n):
                A[k, s], A[p, s] = A[p, s], A[k, s]
        for r in range(k + 1, n):
            f = A[r, k] / A[k, k]
            A[r, k] = f
            for s in range(k + 1, n):
                A[r, s] -= f * A[k, s]
    return True


@_njit
def _lu_solve(A, piv, x):
    """x <- A^-1 x for the factors of `_lu`."""
    n = A.shape[0]
    for k in range(n):
        if piv[k] != k:
            x[k], x[piv[k]] = x[piv[k]], x[k]
    for r in range(n):
        for s in range(r):
            x[r] -= A[r, s] * x[s]
    for r in range(n - 1, -1, -1):
        for s in range(r + 1, n):
            x[r] -= A[r, s] * x[s]
        x[r] /= A[r, r]


@_njit
def _scratch():
    """Work arrays of one pose, views of one allocation: R, V, dV, W (3, 3); R a, u (6, 3); l (6,);
    J, T, D (6, 6); tmp (8, 6) for the short vectors of the kernels."""
    buf = np.empty(4 * 9 + 2 * 18 + 6 + 3 * 36 + 48)
    R, V, dV, W = (buf[0:9].reshape((3, 3)), buf[9:18].reshape((3, 3)), buf[18:27].reshape((3, 3)),
                   buf[27:36].reshape((3, 3)))
    Ra, l, u = buf[36:54].reshape((6, 3)), buf[54:60], buf[60:78].reshape((6, 3))
    J, T = buf[78:114].reshape((6, 6)), buf[114:150].reshape((6, 6))
    D = buf[150:186].reshape((6, 6))
    return R, V, dV, W, Ra, l, u, J, T, D, buf[186:234].reshape((8, 6))


# --------------------------------------------------------------------------- gufuncs
_F1, _F2, _I1 = "float64[:]", "float64[:, :]", "int64[:]"


def _gufunc(types: str, layout: str):
    return guvectorize(f"void({types})", layout, nopython=True, cache=_CACHE)


@_gufunc(f"{_F1}, {_F1}, {_F1}, {_F2}", "(n),(k)->(n),(n,n)")
def legs(phi, c, l, J):
    """Eqs (9)-(11) and (26)-(27): leg lengths l (..., 6) [m] and J = dl/dphi (..., 6, 6)."""
    R, V, dV, _, Ra, _, u, _, _, _, _ = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)


@_gufunc(f"{_F1}, {_F1}, {_F1}, {_F1}, {_F1}, {_F1}", "(n),(n),(n),(k)->(n),(n)")
def rates(phi, phid, phidd, c, ldot, lddot):
    """Eq (26) ldot = J phidot and lddot = J phiddot + Jdot phidot (`dynamics.LegRates`)."""
    R, V, dV, _, Ra, l, u, J, _, _, tmp = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    omega, od0, qd, qdd0, udot, udd0 = (tmp[0, 0:3], tmp[1, 0:3], tmp[2, 0:3], tmp[3, 0:3],
                                        tmp[4, 0:3], tmp[5, 0:3])
    _angular_rates(V, dV, phid, omega, od0)
    for i in range(6):
        ldot[i], lddot[i] = _leg_rates(phid, omega, od0, Ra[i], u[i], l[i], qd, qdd0, udot, udd0)
        for k in range(6):
            lddot[i] += J[i, k] * phidd[k]


@_gufunc(f"{_F1}, {_F1}, {_I1}, {_F2}", "(n),(k),(m)->(n,n)")
def mass_matrix(phi, c, opt, D):
    """D(phi) of eq (45) (eqs 46-47 corrected), (..., 6, 6)."""
    R, V, dV, W, Ra, l, u, J, T, _, tmp = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    _rotation_map(opt[_BODY], R, V, W)
    _mass_matrix(c, opt[_LINK], V, Ra, l, u, J, T, W, D, tmp)


@_gufunc(f"{_F1}, {_F1}, {_F1}, {_I1}, {_F1}", "(n),(n),(k),(m)->(n)")
def velocity_term(phi, phid, c, opt, h):
    """h(phi, phidot) of eq (45): centrifugal and Coriolis forces (replaces eqs 48-52)."""
    R, V, dV, W, Ra, l, u, J, T, _, tmp = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    _rotation_map(opt[_BODY], R, V, W)
    if opt[_LINK] == 0:
        _link_jacobian(V, Ra, l, u, J, T)
    _velocity_term(c, opt[_LINK], opt[_BODY], phid, R, V, dV, Ra, l, u, J, T, W, h, tmp)


@_gufunc(f"{_F1}, {_F1}, {_F1}", "(n),(k)->(n)")
def gravity_term(phi, c, G):
    """G(phi) of eq (45) (eqs 53-54 corrected)."""
    R, V, dV, _, Ra, l, u, J, _, _, _ = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    _gravity_term(c, V, Ra, l, u, J, G)


@_gufunc(f"{_F1}, {_F1}, {_F1}, {_F1}, {_I1}, {_F1}, {_F1}, {_F1}, {_F1}, boolean[:]",
         "(n),(n),(n),(k),(m)->(n),(n),(n),(n),()")
def forces(phi, phid, phidd, c, opt, inertial, velocity, gravity, total, ok):
    """Eq (45) split into D phiddot, h (zero if opt says simplified: eq 57), G and their sum;
    with opt's actuator flag each term is tau = J^-T F (eq 56 corrected, solved by LU).

    ok is False where J is singular (the terms are then NaN).
    """
    R, V, dV, W, Ra, l, u, J, T, D, tmp = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    _rotation_map(opt[_BODY], R, V, W)
    _mass_matrix(c, opt[_LINK], V, Ra, l, u, J, T, W, D, tmp)
    if opt[_SIMPLIFIED]:
        velocity[:] = 0.0
    else:
        _velocity_term(c, opt[_LINK], opt[_BODY], phid, R, V, dV, Ra, l, u, J, T, W, velocity, tmp)
    _gravity_term(c, V, Ra, l, u, J, gravity)
    for r in range(6):
        acc = 0.0
        for s in range(6):
            acc += D[r, s] * phidd[s]
        inertial[r] = acc
        total[r] = acc + velocity[r] + gravity[r]
    ok[0] = True
    if opt[_ACTUATOR]:
        piv = np.empty(6, np.int64)
        for r in range(6):                                  # J^T, factored in place of D
            for s in range(6):
                D[r, s] = J[s, r]
        ok[0] = _lu(D, piv)
        for x in (inertial, velocity, gravity, total):
            if ok[0]:
                _lu_solve(D, piv, x)
            else:
                x[:] = np.nan


@_gufunc(f"{_F1}, {_F1}, {_F1}, {_F1}, {_I1}, {_F1}, boolean[:]", "(n),(n),(n),(k),(m)->(n),()")
def forward_dynamics(phi, phid, tau, c, opt, phidd, ok):
    """phiddot = D^-1 (J^T tau - h - G) for actuator forces tau; ok False (phiddot NaN) if D is
    singular."""
    R, V, dV, W, Ra, l, u, J, T, D, tmp = _scratch()
    _legs(c, phi, R, V, dV, Ra, l, u, J)
    _rotation_map(opt[_BODY], R, V, W)
    piv = np.empty(6, np.int64)
    _mass_matrix(c, opt[_LINK], V, Ra, l, u, J, T, W, D, tmp)
    _velocity_term(c, opt[_LINK], opt[_BODY], phid, R, V, dV, Ra, l, u, J, T, W, phidd, tmp)
    _gravity_term(c, V, Ra, l, u, J, tmp[0])
    for k in range(6):
        acc = -phidd[k] - tmp[0, k]
        for i in range(6):
            acc += J[i, k] * tau[i]
        phidd[k] = acc
    ok[0] = _lu(D, piv)
    if ok[0]:
        _lu_solve(D, piv, phidd)
    else:
        phidd[:] = np.nan


@_gufunc(f"{_F1}, {_F1}, {_F1}, float64, int64, {_F1}, boolean[:], int64[:], {_F1}",
         "(n),(n),(k),(),()->(n),(),(),()")
def forward_kinematics(lengths, guess, c, tol, max_iter, pose, converged, iterations, residual):
    """Newton-Raphson on l(phi) = l*: phi <- phi - J^-1 (l(phi) - l*), as
    `kinematics.forward_kinematics`: never NaN; a pose that does not converge (non-finite input,
    singular J, non-finite step, max_iter steps) returns its best iterate, at worst the guess."""
    R, V, dV, _, Ra, l, u, J, _, _, tmp = _scratch()
    best, err, piv = tmp[0], tmp[1], np.empty(6, np.int64)
    failed = False
    for k in range(6):
        failed |= not (math.isfinite(lengths[k]) and math.isfinite(guess[k]))
        pose[k] = guess[k] if math.isfinite(guess[k]) else 0.0
        best[k] = pose[k]
    best_res, res, steps, conv = np.inf, np.inf, 0, False
    while not failed:
        _legs(c, pose, R, V, dV, Ra, l, u, J)
        res = 0.0
        for k in range(6):
            err[k] = l[k] - lengths[k]
            e = abs(err[k])
            if e > res or e != e:                         # NaN propagates, as in np.max
                res = e
        if res < best_res:
            best_res = res
            best[:] = pose
        if res <= tol:
            conv = True
            break
        if steps >= max_iter or not _lu(J, piv):
            break
        _lu_solve(J, piv, err)
        for k in range(6):
            failed |= not math.isfinite(err[k])
        if not failed:
            for k in range(6):
                pose[k] -= err[k]
            steps += 1
    if not conv:
        pose[:] = best
        res = best_res
    converged[0], iterations[0], residual[0] = conv, steps, res


def warm_up() -> None:
    """Run every gufunc once on the paper's geometry (importing has compiled or loaded them)."""
    from .geometry import attachment_points
    a, b = attachment_points(0.1, 0.2, 0.5, 1.6)
    c = constants(a, b, 1.0, 10.0, 0.1, 0.5, (1.0, 1.0, 2.0), (0.0, 0.0, -9.81))
    phi = np.array([0.0, 0.0, -0.5, 0.0, 0.0, 0.0])
    opt = options("paper", "paper", actuator=True)
    l, _ = legs(phi, c)
    rates(phi, phi, phi, c)
    mass_matrix(phi, c, opt)
    velocity_term(phi, phi, c, opt)
    gravity_term(phi, c)
    forces(phi, phi, phi, c, opt)
    forward_dynamics(phi, phi, phi, c, opt)
    forward_kinematics(l, phi, c, 1e-12, 30)
