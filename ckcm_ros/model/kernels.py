"""The model at compiled speed: numba kernels over batches of poses, behind one broadcasting call.

The physics is the one of `kinematics` and `dynamics` (the numpy reference implementation, which
the tests compare these kernels against); `CkcmModel` calls the kernels below through `apply`.

| kernel | paper |
|---|---|
| `legs` | eqs (9)-(11) lengths l, eqs (26)-(27) J = dl/dphi, eq (26) ldot = J phidot, lddot = |
| | J phiddot + Jdot phidot |
| `forces` | eq (45) split into D phiddot, h and G (eqs 46-54 corrected), or tau = J^-T F (eq 56 |
| | corrected); eq (57) if simplified. D itself is the inertial term at phiddot = e_k, column k |
| `forward_dynamics` | phiddot = D^-1 (J^T tau - h - G) |
| `workspace` | eqs (9)-(11) l, joint angles, kappa, cond(V) of eq (34), link tilts (eq 29) |
| `in_workspace` | the verdict of `workspace` alone |
| `measured_state` | FK: Newton-Raphson on l(phi) = l* (the paper's ref [3]), then the |
| | `workspace` verdict, kappa and eq (26) solved (phidot = J^-1 ldot) |
| `plant_step` | RK4 of (phi, phidot)' = (phidot, phiddot), actuator end-stops and speed limit |

Every kernel takes C-contiguous batches: vectors (N, 6), the machine constants ``c`` of `constants`
as (1, 56) (one machine) or (N, 56) (one per pose) and, for the dynamics, the integer options
``opt`` of `options`. It loops over the N poses with work arrays allocated once per call and
returns new arrays (N, 6), (N, 6, 6) or (N,). `apply` is the only entry point for any other shape:
it broadcasts the leading dimensions of its arguments as numpy does, flattens them to N (a single
pose (6,) is N = 1) and gives the outputs that leading shape back. A singular matrix never raises:
that pose gets non-finite values and ``ok = False``; the rest of the batch is computed.

Compilation is eager (`compiling.eager`): the signatures are explicit, so importing this module
compiles every kernel (about 15-20 s of CPU) or loads it from numba's cache (``cache=True`` on
every function; 0.5 s). With a cold cache a partner process compiles some of them in parallel
(`compiling`). The cache lives in ``__pycache__`` next to this file, in ``NUMBA_CACHE_DIR`` if set,
or in the user-wide cache directory (``~/.cache/numba``...) when the package directory is
read-only; an entry is keyed by this file's modification time, so editing any function here
recompiles all of them. The first call after import does not compile, so no warm-up call is needed.

Each kernel is serial (no ``parallel=True``, whose thread pool a single pose would wake) and holds
the GIL. `apply` splits a batch of at least `SPLIT_MIN` poses into one contiguous share per core
the process may use (``os.sched_getaffinity``, so ``taskset`` limits it) and runs the shares in a
pool of threads, with a twin of the kernel that releases the GIL; the twin compiles (about 1-5 s,
then from the cache) at the first split batch. A smaller batch, and so every control step, runs the
kernel itself in the calling thread. The kernels hold no state, so concurrent calls are safe.
"""

from __future__ import annotations

import math
import os
import types
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numba import njit
from numba import types as nt

from .compiling import eager

#: batches of at least this many poses are split across the cores (`_run`)
SPLIT_MIN = 2048
#: the threads of a split batch: the cores this process may run on (``taskset`` limits them);
#: 1 runs every batch in the calling thread
THREADS = len(os.sched_getaffinity(0))
_POOL: ThreadPoolExecutor | None = None
_FLOAT64 = np.dtype(np.float64)

# layout of the constants vector c
_A, _B, _M_LINK, _M_PAY, _D0, _D1, _INERTIA, _G, _PAYLOAD = 0, 18, 36, 37, 38, 39, 40, 43, 46
N_CONSTANTS = 56
#: where the grasped payload's parameters sit in the constants vector
PAYLOAD_SLICE = slice(_PAYLOAD, _PAYLOAD + 10)
# layout of the options vector opt
_LINK, _BODY, _SIMPLIFIED, _ACTUATOR = range(4)
LINK_MODELS = ("paper", "point_mass")
PLATFORM_INERTIAS = ("paper", "body")


def constants(
    a, b, m: float, M: float, d0: float, d1: float, inertia, g, payload=None
) -> np.ndarray:
    """The constants vector c of a machine and of its grasped payload.

    Joints a, b (6, 3) (eqs 3-4), m, M, d0, d1 (eqs 40-42), I (eq 24), g and the 10 inertial
    parameters pi of a grasped payload (`payload`; zeros: nothing grasped).
    """
    pi = np.zeros(10) if payload is None else np.ravel(payload)
    if pi.shape != (10,):
        raise ValueError(f"payload: expected 10 inertial parameters, got {pi.shape}")
    return np.concatenate(
        [np.ravel(a), np.ravel(b), [m, M, d0, d1], np.ravel(inertia), np.ravel(g), pi]
    ).astype(np.float64)


def options(
    link_model: str, platform_inertia: str, simplified: bool = False, actuator: bool = False
) -> np.ndarray:
    """The options vector opt: link model and inertia convention (see `dynamics`), and two flags.

    Eq (57) if ``simplified`` (velocity products dropped), actuator forces tau if ``actuator``
    (else F).
    """
    return np.array(
        [
            LINK_MODELS.index(link_model),
            PLATFORM_INERTIAS.index(platform_inertia),
            simplified,
            actuator,
        ],
        dtype=np.int64,
    )


def apply(kernel, vectors, c: np.ndarray, *rest):
    """``kernel(*vectors, c, *rest)`` for vectors (..., 6) and constants c (..., 56).

    Their leading shapes broadcast together; every output gets that leading shape (none for one
    pose).

    >>> a, b = np.zeros((6, 3)), np.eye(6)[:, :3]
    >>> c = constants(a, b, 1.0, 1.0, 0.0, 1.0, (1.0, 1.0, 1.0), (0.0, 0.0, -9.81))
    >>> z = np.zeros(6)
    >>> l, J, ldot, lddot = apply(legs, (np.zeros((2, 3, 6)), z, z), c)
    >>> l.shape, J.shape
    ((2, 3, 6), (2, 3, 6, 6))
    """
    if _one_pose(vectors, c):  # the control step's case, without the general checks
        out = kernel(*[v[None] for v in vectors], c[None], *rest)  # views (1, 6), (1, 56)
        return tuple([o[0] for o in out]) if type(out) is tuple else out[0]
    vs = [np.asarray(v, dtype=np.float64) for v in vectors]
    c = np.asarray(c, dtype=np.float64)
    shapes = {v.shape for v in vs}
    lead = vs[0].shape[:-1]
    if len(shapes) > 1 or c.ndim > 1 or vs[0].shape[-1:] != (6,) or c.shape != (N_CONSTANTS,):
        if any(v.shape[-1:] != (6,) for v in vs) or c.shape[-1:] != (N_CONSTANTS,):
            raise ValueError(
                f"expected vectors (..., 6) and constants (..., {N_CONSTANTS}), "
                f"got {[v.shape for v in vs]} and {c.shape}"
            )
        lead = np.broadcast_shapes(c.shape[:-1], *(v.shape[:-1] for v in vs))
        vs = [np.broadcast_to(v, lead + (6,)) for v in vs]
        c = np.broadcast_to(c, lead + (N_CONSTANTS,)) if c.ndim > 1 else c
    args = [v.reshape(-1, 6) for v in vs]
    args.append(c.reshape(-1, N_CONSTANTS))
    for k, x in enumerate(args):  # the kernels take writeable C-contiguous arrays
        flags = x.flags
        if not (flags.c_contiguous and flags.writeable):
            args[k] = x.copy()
    out = _run(kernel, args, rest)
    if type(out) is not tuple:
        return out.reshape(lead + out.shape[1:]) if lead else out[0]
    if lead:
        return tuple([o.reshape(lead + o.shape[1:]) for o in out])
    return tuple([o[0] for o in out])


def _run(kernel, args: list, rest: tuple):
    """``kernel(*args, *rest)``, a batch of at least `SPLIT_MIN` poses split across the cores.

    Each thread of the pool computes one contiguous share of the poses with the kernel's twin that
    releases the GIL (`_releasing`); the outputs are joined in order and equal those of one call. A
    batch of fewer poses (every control step) runs the kernel itself in the calling thread, which
    keeps the GIL: a GIL-releasing kernel in a control step lets any other Python thread of the
    process in mid-step (measured: p99 of three single-pose calls 150 -> 340-410 us beside a thread
    with 200 us of work per millisecond).
    """
    n = args[0].shape[0]
    if n < SPLIT_MIN or THREADS < 2:
        return kernel(*args, *rest)
    bounds = np.linspace(0, n, THREADS + 1).astype(int)
    shares = [
        [a if a.shape[0] != n else a[lo:hi] for a in args]
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
    ]
    twin = _releasing(kernel)
    parts = list(_pool().map(lambda share: twin(*share, *rest), shares))
    if type(parts[0]) is not tuple:
        return np.concatenate(parts)
    return tuple(np.concatenate(outs) for outs in zip(*parts, strict=True))


def _pool() -> ThreadPoolExecutor:
    """The worker threads of `_run`, started by the first batch that needs them."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(THREADS, thread_name_prefix="ckcm_kernels")
    return _POOL


def _forget_pool() -> None:
    """In a forked child: the parent's pool threads do not exist there, so start a new pool."""
    global _POOL
    _POOL = None


os.register_at_fork(after_in_child=_forget_pool)


def _one_pose(vectors, c) -> bool:
    """True if every vector is one writeable float64 (6,) array and c one constants vector.

    The dtype is compared by equality: the kernels' own outputs, which the nodes pass back in
    (a pose from the plant, lengths from the legs), carry a float64 dtype object of numba's, not
    numpy's singleton, and an identity test sent them down the general path.
    """
    for v in (*vectors, c):
        if type(v) is not np.ndarray or v.dtype != _FLOAT64 or not v.flags.writeable:
            return False
    if c.shape != (N_CONSTANTS,):
        return False
    for v in vectors:
        if v.shape != (6,):
            return False
    return True


# --------------------------------------------------------------------------- single-pose helpers
# numpy's error model: a zero division gives inf / NaN (marked per pose), never an exception.
# LLVM inlines the small helpers into their callers by itself; numba's own inlining (inline=
# "always") was measured to add 4 s to the cold compile and nothing to the speed. The helpers are
# called only from compiled code, so they get no Python wrappers (1 s less to compile).
_HELPER: dict[str, Any] = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
#: the decorator of a helper of the compiled code (`payload` and `wire` use it too)
helper = njit(error_model="numpy", cache=True, **_HELPER)


@helper
def _zero(X):
    """X <- 0 for a matrix X."""
    for r in range(X.shape[0]):
        for s in range(X.shape[1]):
            X[r, s] = 0.0


@helper
def _copy(src, dst):
    """Dst <- src, vectors of one length (compiles in a tenth of the time of ``dst[:] = src``)."""
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@helper
def _orientation(eta, R, V, dV):
    """Eq (19) R = Rz Ry Rx, eq (34) V, and the rows dV of the non-constant columns of V.

    dV = (dv1/dalpha, dv2/dalpha, dv2/dbeta), the Q_k of eq (36).
    """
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


@helper
def _cross_V(x0, x1, x2, y0, y1, y2, V, out, row, col):
    """out[row, col:col + 3] = (x cross y)^T V."""
    s0, s1, s2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
    for k in range(3):
        out[row, col + k] = s0 * V[0, k] + s1 * V[1, k] + s2 * V[2, k]


@helper
def _legs(c, phi, R, V, dV, Ra, l, u, J):
    """Eqs (9)-(11) and (26)-(27): R a_i, l_i, u_i = q_i / l_i, J_i = [u_i, (R a_i x u_i)^T V]."""
    _orientation(phi[3:6], R, V, dV)
    for i in range(6):
        ssq = 0.0
        for j in range(3):
            Ra[i, j] = (
                R[j, 0] * c[_A + 3 * i] + R[j, 1] * c[_A + 3 * i + 1] + R[j, 2] * c[_A + 3 * i + 2]
            )
            u[i, j] = Ra[i, j] + phi[j] - c[_B + 3 * i + j]
            ssq += u[i, j] * u[i, j]
        l[i] = math.sqrt(ssq)
        inv = 1.0 / l[i]
        for j in range(3):
            u[i, j] *= inv
            J[i, j] = u[i, j]
        _cross_V(Ra[i, 0], Ra[i, 1], Ra[i, 2], u[i, 0], u[i, 1], u[i, 2], V, J, i, 3)


@helper
def _link_jacobian(V, Ra, l, u, J, T):
    """Eqs (30)-(31): T_i = (dq_iz/dphi - u_iz J_i) / q_ip.

    With dq_iz/dphi = [e_z, (R a_i x e_z)^T V].
    """
    for i in range(6):
        inv = 1.0 / (l[i] * math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1]))
        _cross_V(Ra[i, 0], Ra[i, 1], Ra[i, 2], 0.0, 0.0, 1.0, V, T, i, 3)
        for k in range(6):
            dqz = T[i, k] if k >= 3 else (1.0 if k == 2 else 0.0)
            T[i, k] = (dqz - u[i, 2] * J[i, k]) * inv


@helper
def _rotation_map(body, R, V, W):
    """W of the payload rotation energy 1/2 w^T diag(I) w, w = W etadot: V, or R^T V if body."""
    for j in range(3):
        for k in range(3):
            W[j, k] = (
                (R[0, j] * V[0, k] + R[1, j] * V[1, k] + R[2, j] * V[2, k]) if body else V[j, k]
            )


@helper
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


@helper
def _mass_matrix(c, link, R, V, dV, Ra, l, u, J, T, W, D, tmp):
    """D(phi) of eq (45), as `dynamics.mass_matrix`, with the grasped payload's share.

    T is filled here for the paper link model.
    """
    m, d0, d1 = c[_M_LINK], c[_D0], c[_D1]
    w = tmp[0]
    _zero(D)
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
        # inner is T[0:3, 0:3] (T is the paper links' only), a C-contiguous matrix as all others
        ksum, kr, inner = 0.0, tmp[1, 0:3], T
        kr[:] = 0.0
        _zero(inner)
        for i in range(6):
            e = d0 / l[i]
            ci = e + d1
            w[i] = m * (e * e - 2.0 * ci * e)
            k = m * ci * ci
            ksum += k
            ra2 = Ra[i, 0] * Ra[i, 0] + Ra[i, 1] * Ra[i, 1] + Ra[i, 2] * Ra[i, 2]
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
            b0, b1, b2 = (
                -(kr[1] * v2 - kr[2] * v1),
                -(kr[2] * v0 - kr[0] * v2),
                -(kr[0] * v1 - kr[1] * v0),
            )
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
            D[3 + r, 3 + s] += (
                c[_INERTIA] * W[0, r] * W[0, s]
                + c[_INERTIA + 1] * W[1, r] * W[1, s]
                + c[_INERTIA + 2] * W[2, r] * W[2, s]
            )
    if _has_payload(c):
        _payload_mass(c, R, V, dV, D, tmp[5], tmp[6], tmp[7])


@helper
def _cross(x0, x1, x2, y0, y1, y2):
    """X cross y from their components (no array views in the loops over the legs)."""
    return x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0


@helper
def _angular_rates(V, dV, phid, omega, od0):
    """Eq (32) omega = V etadot and the velocity-product part of eq (35), od0 = Vdot etadot."""
    ad, bd, gd = phid[3], phid[4], phid[5]
    for j in range(3):
        omega[j] = V[j, 0] * ad + V[j, 1] * bd + V[j, 2] * gd
        od0[j] = ad * (bd * dV[0, j] + gd * dV[1, j]) + bd * gd * dV[2, j]


@helper
def _leg_rates(phid, omega, od0, Ra, u, l, i, qd, qdd0, udot, udd0):
    """Rates of leg i at phiddot = 0 (`dynamics.LegRates`); returns (ldot, lddot0).

    qdot = xdot + omega x R a, qddot0 = omegadot0 x R a + omega x (omega x R a), ldot = u.qdot,
    udot = (qdot - u ldot) / l, lddot0 = u.qddot0 + l |udot|^2, uddot0 = (qddot0 - 2 udot ldot
    - u lddot0) / l.
    """
    li, w0, w1, w2 = l[i], omega[0], omega[1], omega[2]
    qd[0], qd[1], qd[2] = _cross(w0, w1, w2, Ra[i, 0], Ra[i, 1], Ra[i, 2])
    qdd0[0], qdd0[1], qdd0[2] = _cross(w0, w1, w2, qd[0], qd[1], qd[2])
    udd0[0], udd0[1], udd0[2] = _cross(od0[0], od0[1], od0[2], Ra[i, 0], Ra[i, 1], Ra[i, 2])
    ldot, ldd0 = 0.0, 0.0
    for j in range(3):
        qd[j] += phid[j]
        qdd0[j] += udd0[j]
        ldot += u[i, j] * qd[j]
        ldd0 += u[i, j] * qdd0[j]
    ud2, inv = 0.0, 1.0 / li
    for j in range(3):
        udot[j] = (qd[j] - u[i, j] * ldot) * inv
        ud2 += udot[j] * udot[j]
    ldd0 += li * ud2
    for j in range(3):
        udd0[j] = (qdd0[j] - 2.0 * udot[j] * ldot - u[i, j] * ldd0) * inv
    return ldot, ldd0


@helper
def _velocity_term(c, link, body, phid, R, V, dV, Ra, l, u, J, T, W, h, tmp):
    """h(phi, phidot) of eq (45), as `dynamics.velocity_term`; T must be filled if link == 0."""
    m, d0, d1 = c[_M_LINK], c[_D0], c[_D1]
    omega, od0, qd, qdd0 = tmp[0, 0:3], tmp[1, 0:3], tmp[2, 0:3], tmp[3, 0:3]
    udot, udd0, wv, mom = tmp[4, 0:3], tmp[5, 0:3], tmp[6, 0:3], tmp[7, 0:3]
    _angular_rates(V, dV, phid, omega, od0)
    mom[:] = 0.0
    h[:] = 0.0
    for i in range(6):
        ldot, ldd0 = _leg_rates(phid, omega, od0, Ra, u, l, i, qd, qdd0, udot, udd0)
        if link == 0:
            lc = d0 + d1 * l[i]
            inv = 1.0 / math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1])  # 1 / cos(theta_i)
            thetad = udot[2] * inv
            thetadd0 = (udd0[2] + u[i, 2] * thetad * thetad) * inv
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
                up += u[i, j] * wv[j]
            for j in range(3):
                wv[j] = m * ((e + d1) * wv[j] - e * up * u[i, j])
                h[j] += wv[j]
            m0, m1, m2 = _cross(Ra[i, 0], Ra[i, 1], Ra[i, 2], wv[0], wv[1], wv[2])
            mom[0] += m0
            mom[1] += m1
            mom[2] += m2
    if link != 0:
        for k in range(3):
            h[3 + k] += mom[0] * V[0, k] + mom[1] * V[1, k] + mom[2] * V[2, k]
    # payload rotation (`dynamics.RotationTerms`): W^T (I wdot0 + s w x I w)
    if body:
        for j in range(3):
            qd[j] = R[0, j] * omega[0] + R[1, j] * omega[1] + R[2, j] * omega[2]
            udot[j] = R[0, j] * od0[0] + R[1, j] * od0[1] + R[2, j] * od0[2]
        _copy(qd, omega)
        _copy(udot, od0)
    for j in range(3):
        wv[j] = c[_INERTIA + j] * omega[j]
    qdd0[0], qdd0[1], qdd0[2] = _cross(omega[0], omega[1], omega[2], wv[0], wv[1], wv[2])
    sign = 1.0 if body else -1.0
    for j in range(3):
        wv[j] = c[_INERTIA + j] * od0[j] + sign * qdd0[j]
    for k in range(3):
        h[3 + k] += W[0, k] * wv[0] + W[1, k] * wv[1] + W[2, k] * wv[2]
    if _has_payload(c):
        zero = tmp[6]
        zero[:] = 0.0
        _payload_add(c, R, V, dV, 0.0, 0.0, 0.0, phid, zero, h, tmp[7])


@helper
def _gravity_term(c, R, V, dV, Ra, l, u, J, G, tmp):
    """G(phi) of eq (45) (eqs 53-54 corrected), with the grasped payload's weight.

    Computed as `dynamics.gravity_term`.
    """
    m, d0, d1, g = c[_M_LINK], c[_D0], c[_D1], c[_G : _G + 3]
    G[:] = 0.0
    csum, r0, r1, r2 = 0.0, 0.0, 0.0, 0.0
    for i in range(6):
        e = d0 / l[i]
        ci = m * (e + d1)
        csum += ci
        r0 += ci * Ra[i, 0]
        r1 += ci * Ra[i, 1]
        r2 += ci * Ra[i, 2]
        wg = m * e * (u[i, 0] * g[0] + u[i, 1] * g[1] + u[i, 2] * g[2])
        for k in range(6):
            G[k] += wg * J[i, k]
    for j in range(3):
        G[j] -= (csum + c[_M_PAY]) * g[j]
    s0, s1, s2 = r1 * g[2] - r2 * g[1], r2 * g[0] - r0 * g[2], r0 * g[1] - r1 * g[0]
    for k in range(3):
        G[3 + k] -= s0 * V[0, k] + s1 * V[1, k] + s2 * V[2, k]
    if _has_payload(c):
        zero = tmp[6]
        zero[:] = 0.0
        _payload_add(c, R, V, dV, -g[0], -g[1], -g[2], zero, zero, G, tmp[7])


# --------------------------------------------------------------------------- the grasped payload
@helper
def _payload_force(R, V, dV, pi, a0, a1, a2, phid, phidd, F):
    """F <- the generalised force (R f, V^T R n) of a rigid body pi (`payload`) fixed to {A}.

    For the acceleration less gravity (a0, a1, a2) of the origin of {A} in {B}, and the Euler rates
    and accelerations of phid[3:6], phidd[3:6] (eqs 32-35): f = M a + wdot x Mc + w x (w x Mc), n =
    I_O wdot + w x I_O w + Mc x a, all in {A}.
    """
    ad, bd, gd = phid[3], phid[4], phid[5]
    w0 = w1 = w2 = 0.0
    x0 = x1 = x2 = 0.0
    for i in range(3):
        wi = V[i, 0] * ad + V[i, 1] * bd + V[i, 2] * gd
        xi = (
            V[i, 0] * phidd[3]
            + V[i, 1] * phidd[4]
            + V[i, 2] * phidd[5]
            + ad * (bd * dV[0, i] + gd * dV[1, i])
            + bd * gd * dV[2, i]
        )
        # into {A}: column i of R is the image of axis i, so (R^T v)_j = sum_i R[i, j] v_i
        w0 += R[i, 0] * wi
        w1 += R[i, 1] * wi
        w2 += R[i, 2] * wi
        x0 += R[i, 0] * xi
        x1 += R[i, 1] * xi
        x2 += R[i, 2] * xi
    b0 = R[0, 0] * a0 + R[1, 0] * a1 + R[2, 0] * a2
    b1 = R[0, 1] * a0 + R[1, 1] * a1 + R[2, 1] * a2
    b2 = R[0, 2] * a0 + R[1, 2] * a1 + R[2, 2] * a2
    M, h0, h1, h2 = pi[0], pi[1], pi[2], pi[3]
    # f = M a + wdot x h + w x (w x h)
    c0, c1, c2 = _cross(w0, w1, w2, h0, h1, h2)
    e0, e1, e2 = _cross(w0, w1, w2, c0, c1, c2)
    d0, d1, d2 = _cross(x0, x1, x2, h0, h1, h2)
    f0, f1, f2 = M * b0 + d0 + e0, M * b1 + d1 + e1, M * b2 + d2 + e2
    # n = I_O wdot + w x (I_O w) + h x a
    oxx, oxy, oxz, oyy, oyz, ozz = pi[4], pi[5], pi[6], pi[7], pi[8], pi[9]
    i0 = oxx * w0 + oxy * w1 + oxz * w2
    i1 = oxy * w0 + oyy * w1 + oyz * w2
    i2 = oxz * w0 + oyz * w1 + ozz * w2
    g0, g1, g2 = _cross(w0, w1, w2, i0, i1, i2)
    k0, k1, k2 = _cross(h0, h1, h2, b0, b1, b2)
    n0 = oxx * x0 + oxy * x1 + oxz * x2 + g0 + k0
    n1 = oxy * x0 + oyy * x1 + oyz * x2 + g1 + k1
    n2 = oxz * x0 + oyz * x1 + ozz * x2 + g2 + k2
    for i in range(3):
        F[i] = R[i, 0] * f0 + R[i, 1] * f1 + R[i, 2] * f2
    m0 = R[0, 0] * n0 + R[0, 1] * n1 + R[0, 2] * n2  # R n, then V^T (R n)
    m1 = R[1, 0] * n0 + R[1, 1] * n1 + R[1, 2] * n2
    m2 = R[2, 0] * n0 + R[2, 1] * n1 + R[2, 2] * n2
    for k in range(3):
        F[3 + k] = V[0, k] * m0 + V[1, k] * m1 + V[2, k] * m2


@helper
def _has_payload(c):
    """True if the constants carry a grasped payload (any of its 10 parameters non-zero)."""
    for k in range(_PAYLOAD, _PAYLOAD + 10):
        if c[k] != 0.0:
            return True
    return False


@helper
def _payload_add(c, R, V, dV, a0, a1, a2, phid, phidd, out, F):
    """Out += the grasped payload's generalised force (`_payload_force`); F is work space."""
    _payload_force(R, V, dV, c[_PAYLOAD : _PAYLOAD + 10], a0, a1, a2, phid, phidd, F)
    for k in range(6):
        out[k] += F[k]


@helper
def _payload_mass(c, R, V, dV, D, zero, e, F):
    """D += the grasped payload's mass matrix.

    Column k is its force at phiddot = e_k, at rest and without gravity (the force is linear in
    phiddot).
    """
    zero[:] = 0.0
    for k in range(6):
        e[:] = 0.0
        e[k] = 1.0
        _payload_force(R, V, dV, c[_PAYLOAD : _PAYLOAD + 10], e[0], e[1], e[2], zero, e, F)
        for r in range(6):
            D[r, k] += F[r]


@helper
def _lu(A, piv):
    """In-place LU factorisation with partial pivoting of a 6x6 A; False on an exact zero pivot.

    That is where LAPACK's getrf reports a singular matrix.
    """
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
        inv = 1.0 / A[k, k]
        for r in range(k + 1, n):
            f = A[r, k] * inv
            A[r, k] = f
            for s in range(k + 1, n):
                A[r, s] -= f * A[k, s]
    return True


@helper
def _lu_solve(A, piv, x):
    """X <- A^-1 x for the factors of `_lu`."""
    n = A.shape[0]
    for k in range(n):
        if piv[k] != k:
            x[k], x[piv[k]] = x[piv[k]], x[k]
    for r in range(n):
        a = x[r]
        for s in range(r):
            a -= A[r, s] * x[s]
        x[r] = a
    for r in range(n - 1, -1, -1):
        a = x[r]
        for s in range(r + 1, n):
            a -= A[r, s] * x[s]
        x[r] = a * (1.0 / A[r, r])  # as `_lu_solve3`


@helper
def _lu_solve3(A, piv, x, y, z):
    """x, y, z <- A^-1 x, A^-1 y, A^-1 z as `_lu_solve` (the same operations).

    Three independent substitutions in one loop overlap in the pipeline (a substitution alone is
    latency-bound).
    """
    n = A.shape[0]
    for k in range(n):
        q = piv[k]
        if q != k:
            x[k], x[q] = x[q], x[k]
            y[k], y[q] = y[q], y[k]
            z[k], z[q] = z[q], z[k]
    for r in range(n):
        a, b, e = x[r], y[r], z[r]
        for s in range(r):
            f = A[r, s]
            a -= f * x[s]
            b -= f * y[s]
            e -= f * z[s]
        x[r], y[r], z[r] = a, b, e
    for r in range(n - 1, -1, -1):
        a, b, e = x[r], y[r], z[r]
        for s in range(r + 1, n):
            f = A[r, s]
            a -= f * x[s]
            b -= f * y[s]
            e -= f * z[s]
        f = 1.0 / A[r, r]
        x[r], y[r], z[r] = a * f, b * f, e * f


@helper
def _scratch():
    """Work arrays of one pose, views of one allocation (made once per batch kernel call).

    Reused by every pose: R, V, dV, W (3, 3); R a, u (6, 3); l (6,); J, T, D (6, 6); tmp (8, 6) for
    the short vectors of the helpers.
    """
    buf = np.empty(4 * 9 + 2 * 18 + 6 + 3 * 36 + 48)
    R, V, dV, W = (
        buf[0:9].reshape((3, 3)),
        buf[9:18].reshape((3, 3)),
        buf[18:27].reshape((3, 3)),
        buf[27:36].reshape((3, 3)),
    )
    Ra, l, u = buf[36:54].reshape((6, 3)), buf[54:60], buf[60:78].reshape((6, 3))
    J, T = buf[78:114].reshape((6, 6)), buf[114:150].reshape((6, 6))
    D = buf[150:186].reshape((6, 6))
    return R, V, dV, W, Ra, l, u, J, T, D, buf[186:234].reshape((8, 6))


@helper
def _forward_dynamics(cp, opt, phi, phid, tau, R, V, dV, W, Ra, l, u, J, T, D, tmp, piv, G, a):
    """A <- phiddot = D^-1 (J^T tau - h - G) of one pose; False (a NaN) where D is singular."""
    _legs(cp, phi, R, V, dV, Ra, l, u, J)
    _rotation_map(opt[_BODY], R, V, W)
    _mass_matrix(cp, opt[_LINK], R, V, dV, Ra, l, u, J, T, W, D, tmp)
    _velocity_term(cp, opt[_LINK], opt[_BODY], phid, R, V, dV, Ra, l, u, J, T, W, a, tmp)
    _gravity_term(cp, R, V, dV, Ra, l, u, J, G, tmp)
    for k in range(6):
        acc = -a[k] - G[k]
        for i in range(6):
            acc += J[i, k] * tau[i]
        a[k] = acc
    if not _lu(D, piv):
        a[:] = np.nan
        return False
    _lu_solve(D, piv, a)
    return True


@helper
def _newton(cp, target, guess, pose, best, err, R, V, dV, Ra, l, u, J, piv, tol, max_iter):
    """Newton-Raphson on l(phi) = target from guess into pose (guess may be pose).

    The forward kinematics of one pose (`measured_state`); returns (converged, steps, residual).
    J is overwritten.
    """
    failed = False
    for k in range(6):
        failed |= not (math.isfinite(target[k]) and math.isfinite(guess[k]))
        pose[k] = guess[k] if math.isfinite(guess[k]) else 0.0
        best[k] = pose[k]
    best_res, res, steps, conv = np.inf, np.inf, 0, False
    while not failed:
        _legs(cp, pose, R, V, dV, Ra, l, u, J)
        res = 0.0
        for k in range(6):
            err[k] = l[k] - target[k]
            e = abs(err[k])
            if e > res or e != e:  # NaN propagates, as in np.max
                res = e
        if res < best_res:
            best_res = res
            _copy(pose, best)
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
        _copy(best, pose)
        res = best_res
    return conv, steps, res


#: relative orthogonality at which Jacobi stops (at 1e-15 rounding kept some pairs from ever
#: passing, so every sweep ran), and the most sweeps (5-7 are needed in the workspace)
_JACOBI_TOL, _JACOBI_SWEEPS = 1e-14, 30


@helper
def _cond(J, A):
    """cond(J) = sigma_max / sigma_min (the 2-norm condition number of np.linalg.cond).

    By one-sided (Hestenes) Jacobi on a copy A of J: plane rotations make the columns of A
    orthogonal, which is cyclic Jacobi on J^T J without forming it (forming it would square cond
    and lose the small singular values: relative error eps cond^2); the singular values are then
    the column norms. Stops when every pair is orthogonal to _JACOBI_TOL relative; inf for a
    non-finite or singular J.
    """
    for r in range(6):
        for s in range(6):
            A[r, s] = J[r, s]
            if not math.isfinite(J[r, s]):
                return np.inf
    for _ in range(_JACOBI_SWEEPS):
        rotated = False
        for i in range(5):
            for j in range(i + 1, 6):
                alpha, beta, gamma = 0.0, 0.0, 0.0
                for k in range(6):
                    x, y = A[k, i], A[k, j]
                    alpha += x * x
                    beta += y * y
                    gamma += x * y
                if abs(gamma) > _JACOBI_TOL * math.sqrt(alpha * beta):
                    rotated = True
                    zeta = (beta - alpha) / (2.0 * gamma)
                    t = 1.0 / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                    cs = 1.0 / math.sqrt(1.0 + t * t)
                    sn = cs * t if zeta >= 0.0 else -cs * t
                    for k in range(6):
                        x, y = A[k, i], A[k, j]
                        A[k, i], A[k, j] = cs * x - sn * y, sn * x + cs * y
        if not rotated:
            break
    big, small = 0.0, np.inf
    for k in range(6):
        ssq = 0.0
        for r in range(6):
            ssq += A[r, k] * A[r, k]
        big, small = max(big, ssq), min(small, ssq)
    return math.sqrt(big / small) if small > 0.0 else np.inf


@helper
def _twist_factor(c, L):
    """L <- the Cholesky factor of the twist metric G_A of the payload joints in c.

    G_A is `kinematics.twist_metric`: the mean of P_i^T P_i, P_i = [I, -[a_i]x]. False if G_A is
    not positive definite. A constant of the machine: computed once per batch for one machine.
    """
    _zero(L)
    for i in range(6):
        a0, a1, a2 = c[_A + 3 * i], c[_A + 3 * i + 1], c[_A + 3 * i + 2]
        # the lower triangle of [[I, -[a]x], [[a]x, abs(a)^2 I - a a^T]] / 6
        L[4, 0] += a2 / 6.0
        L[5, 0] -= a1 / 6.0
        L[3, 1] -= a2 / 6.0
        L[5, 1] += a0 / 6.0
        L[3, 2] += a1 / 6.0
        L[4, 2] -= a0 / 6.0
        L[3, 3] += (a1 * a1 + a2 * a2) / 6.0
        L[4, 4] += (a0 * a0 + a2 * a2) / 6.0
        L[5, 5] += (a0 * a0 + a1 * a1) / 6.0
        L[4, 3] -= a1 * a0 / 6.0
        L[5, 3] -= a2 * a0 / 6.0
        L[5, 4] -= a2 * a1 / 6.0
    for j in range(3):
        L[j, j] = 1.0
    for j in range(6):  # Cholesky G_A = L L^T, in place
        d = L[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for r in range(j + 1, 6):
            acc = L[r, j]
            for k in range(j):
                acc -= L[r, k] * L[j, k]
            L[r, j] = acc / L[j, j]
    return True


@helper
def _kappa(c, R, u, L, K, A):
    """kappa, the singularity measure of `kinematics.conditioning`: cond(K L^-T).

    For the rows K_i = [R^T u_i, a_i x R^T u_i] and the factor L of `_twist_factor`; K and A are
    work arrays.
    """
    for i in range(6):
        a0, a1, a2 = c[_A + 3 * i], c[_A + 3 * i + 1], c[_A + 3 * i + 2]
        w0 = R[0, 0] * u[i, 0] + R[1, 0] * u[i, 1] + R[2, 0] * u[i, 2]
        w1 = R[0, 1] * u[i, 0] + R[1, 1] * u[i, 1] + R[2, 1] * u[i, 2]
        w2 = R[0, 2] * u[i, 0] + R[1, 2] * u[i, 1] + R[2, 2] * u[i, 2]
        K[i, 0], K[i, 1], K[i, 2] = w0, w1, w2
        K[i, 3], K[i, 4], K[i, 5] = _cross(a0, a1, a2, w0, w1, w2)
        for r in range(6):  # row i of K L^-T: L x = K_i
            acc = K[i, r]
            for k in range(r):
                acc -= L[r, k] * K[i, k]
            K[i, r] = acc / L[r, r]
    return _cond(K, A)


@helper
def _judge(cp, phi, bounds, side, slack, R, u, l, L, factored, K, A, angles, tilt):
    """The workspace check of one pose whose legs (R, u, l) are filled.

    bounds = (l_min, l_max, joint_angle_max, cond_max, leg_tilt_min), the stroke widened by
    ``slack``, L the twist factor (``factored``: `_twist_factor` succeeded); fills the joint angles
    (6, 2) and the tilts cos(theta_i) (6,); returns (stroke, joint_angle, singular, leg_vertical,
    euler_singular, kappa, euler_cond).
    """
    l_min, l_max, angle_max, cond_max = bounds[0] - slack, bounds[1] + slack, bounds[2], bounds[3]
    out_stroke, out_joint, vertical = False, False, False
    for i in range(6):
        out_stroke |= l[i] < l_min or l[i] > l_max
        top = u[i, 0] * R[0, 2] + u[i, 1] * R[1, 2] + u[i, 2] * R[2, 2]
        angles[i, 0] = math.acos(min(max(side * u[i, 2], -1.0), 1.0))
        angles[i, 1] = math.acos(min(max(side * top, -1.0), 1.0))
        out_joint |= angles[i, 0] > angle_max or angles[i, 1] > angle_max
        tilt[i] = math.sqrt(u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1])
        vertical |= tilt[i] < bounds[4]
    kappa = _kappa(cp, R, u, L, K, A) if factored else np.inf
    euler_cond = (1.0 + abs(math.sin(phi[4]))) / abs(math.cos(phi[4]))
    return (
        out_stroke,
        out_joint,
        not kappa <= cond_max,
        vertical,
        not euler_cond <= cond_max,
        kappa,
        euler_cond,
    )


@helper
def _wrap(angle):
    """`geometry.wrap_angle` of one angle: into (-pi, pi], kept exactly if inside."""
    if -math.pi < angle <= math.pi:
        return angle
    m = (math.pi - angle) % (2.0 * math.pi)
    return math.pi - m if m < 2.0 * math.pi else math.pi


@helper
def _canonical_angles(pose):
    """The angles of a pose as `geometry.canonical_euler`.

    beta in [-pi/2, pi/2], alpha and gamma in (-pi, pi].
    """
    beta = _wrap(pose[4])
    if abs(beta) > 0.5 * math.pi:  # the same R as (alpha + pi, pi - beta, gamma + pi)
        pose[3], beta, pose[5] = pose[3] + math.pi, math.pi - beta, pose[5] + math.pi
    pose[3], pose[4], pose[5] = _wrap(pose[3]), _wrap(beta), _wrap(pose[5])


# --------------------------------------------------------------------------- batch kernels
_F1, _F2, _F3 = nt.float64[::1], nt.float64[:, ::1], nt.float64[:, :, ::1]
_I1, _B1 = nt.int64[::1], nt.boolean[::1]


def _kernel(signature):
    """An eagerly compiled, cached batch kernel (see the module docstring); it holds the GIL."""
    return eager(signature, **_KERNEL)


#: the options of every kernel and of its twin
_KERNEL: dict[str, Any] = {"error_model": "numpy", "cache": True}
#: each kernel's twin that releases the GIL, once made
_RELEASING: dict = {}


def _releasing(kernel):
    """The twin of a kernel that releases the GIL, for the shares of a split batch (`_run`).

    The same function under another name (so another cache entry), with ``nogil``. Compiled, or
    loaded from the cache, at the first split batch of that kernel, never at import: a node's start
    does not pay for it, and no control step reaches it.
    """
    twin = _RELEASING.get(kernel)
    if twin is None:
        f = kernel.py_func
        g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_releasing")
        g.__qualname__, g.__doc__ = g.__name__, f.__doc__
        signatures = kernel.nopython_signatures
        twin = _RELEASING[kernel] = njit(signatures, nogil=True, **_KERNEL)(g)
    return twin


@helper
def _row(c, p):
    """The constants of pose p: c is (1, 56) for one machine or (N, 56) for one per pose."""
    return c[p if c.shape[0] > 1 else 0]


@_kernel(nt.Tuple((_F2, _F3, _F2, _F2))(_F2, _F2, _F2, _F2))
def legs(phi, phid, phidd, c):
    """Leg lengths, Jacobian and rates: each (N, 6) but J (N, 6, 6).

    Eqs (9)-(11) lengths l [m], eqs (26)-(27) J = dl/dphi, eq (26) ldot = J phidot and lddot =
    J phiddot + Jdot phidot (`dynamics.LegRates`).
    """
    n = phi.shape[0]
    l, J = np.empty((n, 6)), np.empty((n, 6, 6))
    ldot, lddot = np.empty((n, 6)), np.empty((n, 6))
    R, V, dV, _, Ra, _, u, _, _, _, tmp = _scratch()
    omega, od0, qd, qdd0, udot, udd0 = (
        tmp[0, 0:3],
        tmp[1, 0:3],
        tmp[2, 0:3],
        tmp[3, 0:3],
        tmp[4, 0:3],
        tmp[5, 0:3],
    )
    for p in range(n):
        lp, Jp = l[p], J[p]
        _legs(_row(c, p), phi[p], R, V, dV, Ra, lp, u, Jp)
        _angular_rates(V, dV, phid[p], omega, od0)
        for i in range(6):
            ldot[p, i], lddot[p, i] = _leg_rates(
                phid[p], omega, od0, Ra, u, lp, i, qd, qdd0, udot, udd0
            )
            for k in range(6):
                lddot[p, i] += Jp[i, k] * phidd[p, k]
    return l, J, ldot, lddot


@_kernel(nt.Tuple((_F2, _F2, _F2, _F2, _B1))(_F2, _F2, _F2, _F2, _I1))
def forces(phi, phid, phidd, c, opt):
    """Eq (45) split into D phiddot, h, G and their sum, (N, 6) each.

    h is zero if opt says simplified (eq 57); with opt's actuator flag each term is tau = J^-T F
    (eq 56 corrected, solved by LU).

    ok (N,) is False where J is singular (the terms of that pose are then NaN).
    """
    n = phi.shape[0]
    inertial, velocity, gravity, total = (
        np.empty((n, 6)),
        np.empty((n, 6)),
        np.empty((n, 6)),
        np.empty((n, 6)),
    )
    ok = np.empty(n, np.bool_)
    R, V, dV, W, Ra, l, u, J, T, D, tmp = _scratch()
    piv = np.empty(6, np.int64)
    for p in range(n):
        cp, Fi, Fv, Fg, Ft = _row(c, p), inertial[p], velocity[p], gravity[p], total[p]
        _legs(cp, phi[p], R, V, dV, Ra, l, u, J)
        _rotation_map(opt[_BODY], R, V, W)
        _mass_matrix(cp, opt[_LINK], R, V, dV, Ra, l, u, J, T, W, D, tmp)
        if opt[_SIMPLIFIED]:
            Fv[:] = 0.0
        else:
            _velocity_term(
                cp, opt[_LINK], opt[_BODY], phid[p], R, V, dV, Ra, l, u, J, T, W, Fv, tmp
            )
        _gravity_term(cp, R, V, dV, Ra, l, u, J, Fg, tmp)
        for r in range(6):
            acc = 0.0
            for s in range(6):
                acc += D[r, s] * phidd[p, s]
            Fi[r] = acc
            Ft[r] = acc + Fv[r] + Fg[r]
        ok[p] = True
        if opt[_ACTUATOR]:
            for r in range(6):  # J^T, factored in place of D
                for s in range(6):
                    D[r, s] = J[s, r]
            ok[p] = _lu(D, piv)
            if ok[p]:  # tau is linear in F: sum the terms
                _lu_solve3(D, piv, Fi, Fv, Fg)
                for r in range(6):
                    Ft[r] = Fi[r] + Fv[r] + Fg[r]
            else:
                Fi[:], Fv[:], Fg[:], Ft[:] = np.nan, np.nan, np.nan, np.nan
    return inertial, velocity, gravity, total, ok


@_kernel(nt.Tuple((_F2, _B1))(_F2, _F2, _F2, _F2, _I1))
def forward_dynamics(phi, phid, tau, c, opt):
    """Phiddot = D^-1 (J^T tau - h - G) (N, 6) for actuator forces tau.

    ok (N,) is False (phiddot NaN) where D is singular.
    """
    n = phi.shape[0]
    phidd, ok = np.empty((n, 6)), np.empty(n, np.bool_)
    R, V, dV, W, Ra, l, u, J, T, D, tmp = _scratch()
    piv, G = np.empty(6, np.int64), np.empty(6)
    for p in range(n):
        ok[p] = _forward_dynamics(
            _row(c, p),
            opt,
            phi[p],
            phid[p],
            tau[p],
            R,
            V,
            dV,
            W,
            Ra,
            l,
            u,
            J,
            T,
            D,
            tmp,
            piv,
            G,
            phidd[p],
        )
    return phidd, ok


@_kernel(
    nt.Tuple((_B1, _B1, _B1, _B1, _F2, _F3, _F1, _B1, _B1, _F2, _F1))(
        _F2, _F2, _F1, _F1, nt.float64
    )
)
def workspace(phi, c, home, bounds, side):
    """The workspace check of `kinematics.check_workspace`.

    bounds = (l_min, l_max, joint_angle_max, cond_max, leg_tilt_min): per pose finite, stroke,
    joint_angle, singular (N,) (True = violated, False where not finite), lengths (N, 6) (eq 11),
    the universal-joint angles (N, 6, 2) arccos(side u_z) at the base and arccos(side u.(R e_z)) at
    the payload, kappa (N,) (`_kappa`; inf where not finite), leg_vertical and euler_singular (N,),
    the link tilts cos(theta_i) (N, 6) and cond(V) (N,) (inf where not finite). A non-finite pose
    gets the lengths, angles and tilts of ``home``.
    """
    n = phi.shape[0]
    finite, stroke, joint, singular = (
        np.empty(n, np.bool_),
        np.empty(n, np.bool_),
        np.empty(n, np.bool_),
        np.empty(n, np.bool_),
    )
    vertical, euler = np.empty(n, np.bool_), np.empty(n, np.bool_)
    lengths, angles, cond = np.empty((n, 6)), np.empty((n, 6, 2)), np.empty(n)
    tilts, euler_cond = np.empty((n, 6)), np.empty(n)
    R, V, dV, _, Ra, _, u, J, T, D, _ = _scratch()
    factor = np.empty((6, 6))
    factored = _twist_factor(c[0], factor)
    for p in range(n):
        ok = True
        for k in range(6):
            ok &= math.isfinite(phi[p, k])
        cp, pose = _row(c, p), phi[p] if ok else home
        if c.shape[0] > 1 and p > 0:
            factored = _twist_factor(cp, factor)
        _legs(cp, pose, R, V, dV, Ra, lengths[p], u, J)
        flags = _judge(
            cp,
            pose,
            bounds,
            side,
            0.0,
            R,
            u,
            lengths[p],
            factor,
            factored,
            T,
            D,
            angles[p],
            tilts[p],
        )
        finite[p], stroke[p], joint[p], singular[p] = (
            ok,
            ok and flags[0],
            ok and flags[1],
            ok and flags[2],
        )
        vertical[p], euler[p] = ok and flags[3], ok and flags[4]
        cond[p] = flags[5] if ok else np.inf
        euler_cond[p] = flags[6] if ok else np.inf
    return (
        finite,
        stroke,
        joint,
        singular,
        lengths,
        angles,
        cond,
        vertical,
        euler,
        tilts,
        euler_cond,
    )


@_kernel(_B1(_F2, _F2, _F1, nt.float64))
def in_workspace(phi, c, bounds, side):
    """The verdict of `workspace` alone: True where the pose is finite and violates no limit.

    The same legs (`_legs`) and judgement (`_judge`) without its figures: one array out instead
    of eleven, for the checks that need only the verdict (a teleop target, a setpoint).
    """
    n = phi.shape[0]
    inside = np.empty(n, np.bool_)
    R, V, dV, _, Ra, _, u, J, T, D, _ = _scratch()
    lengths, angles, tilts, factor = np.empty(6), np.empty((6, 2)), np.empty(6), np.empty((6, 6))
    factored = _twist_factor(c[0], factor)
    for p in range(n):
        finite = True
        for k in range(6):
            finite &= math.isfinite(phi[p, k])
        cp = _row(c, p)
        if c.shape[0] > 1 and p > 0:
            factored = _twist_factor(cp, factor)
        inside[p] = finite
        if finite:
            _legs(cp, phi[p], R, V, dV, Ra, lengths, u, J)
            flags = _judge(
                cp, phi[p], bounds, side, 0.0, R, u, lengths, factor, factored, T, D, angles, tilts
            )
            inside[p] = not (flags[0] or flags[1] or flags[2] or flags[3] or flags[4])
    return inside


@_kernel(
    nt.Tuple((_F2, _F2, _B1, _F1, _F1, _B1, _I1))(
        _F2, _F2, _F2, _F2, _F1, nt.float64, nt.float64, nt.int64
    )
)
def measured_state(lengths, rates, guess, c, bounds, side, tol, max_iter):
    """The pose and rates from measured leg lengths and rates: forward kinematics.

    Newton-Raphson on l(phi) = l*, phi <- phi - J^-1 (l(phi) - l*), from guess, as
    `kinematics.forward_kinematics`: never NaN; a pose that does not converge (non-finite input,
    singular J, non-finite step, max_iter steps) returns its best iterate, at worst the guess; the
    angles are canonical (`geometry.canonical_euler`). Then the check of `workspace` at its pose
    (bounds and side as there, the stroke judged within tol), and eq (26) solved, phidot = J^-1
    ldot (LU).

    Returns pose (N, 6), phidot (N, 6) (NaN where J is singular), converged (N,) (the solve
    converged *and* the pose is inside the workspace), residual max |l(pose) - l*| (N,), kappa
    (N,), in_workspace (N,) and the Newton iterations (N,); phidot is the one of the returned
    pose, converged or not.
    """
    n = lengths.shape[0]
    poses, phid, converged = np.empty((n, 6)), np.empty((n, 6)), np.empty(n, np.bool_)
    residual, cond, inside = np.empty(n), np.empty(n), np.empty(n, np.bool_)
    iterations = np.empty(n, np.int64)
    R, V, dV, _, Ra, l, u, J, T, D, tmp = _scratch()
    best, err, piv = tmp[0], tmp[1], np.empty(6, np.int64)
    angles, tilt, factor = np.empty((6, 2)), tmp[2], np.empty((6, 6))
    factored = _twist_factor(c[0], factor)
    for p in range(n):
        cp, pose, x = _row(c, p), poses[p], phid[p]
        if c.shape[0] > 1 and p > 0:
            factored = _twist_factor(cp, factor)
        conv, iterations[p], residual[p] = _newton(
            cp, lengths[p], guess[p], pose, best, err, R, V, dV, Ra, l, u, J, piv, tol, max_iter
        )
        _canonical_angles(pose)
        _legs(cp, pose, R, V, dV, Ra, l, u, J)
        flags = _judge(cp, pose, bounds, side, tol, R, u, l, factor, factored, T, D, angles, tilt)
        cond[p] = flags[5]
        inside[p] = not (flags[0] or flags[1] or flags[2] or flags[3] or flags[4])
        converged[p] = conv and inside[p]
        _copy(rates[p], x)
        if _lu(J, piv):
            _lu_solve(J, piv, x)
        else:
            x[:] = np.nan
    return poses, phid, converged, residual, cond, inside, iterations


@_kernel(
    nt.Tuple((_F2, _F2, nt.boolean[:, ::1], nt.boolean[:, ::1]))(
        _F2, _F2, _F2, _F2, _I1, _F1, nt.float64, nt.int64, nt.float64, nt.int64
    )
)
def plant_step(phi, phid, tau, c, opt, bounds, dt, substeps, tol, max_iter):
    """``substeps`` classical RK4 steps h = dt / substeps of (phi, phidot)' = (phidot, phiddot).

    phiddot of `forward_dynamics`, tau held; each step is followed by the actuator limits, bounds =
    (l_min, l_max, v_lim): a leg beyond a stroke end is put back on it (the pose from the
    Newton-Raphson of `measured_state` on the clipped lengths, from the pose) and stopped if it
    moves outwards (inelastic); a leg faster than v_lim is slowed to it; then phidot = J^-1 ldot
    (eq 26; NaN where J is singular).

    Returns phi, phidot (N, 6) and per substep endstop (some leg beyond a stroke end) and
    speed_limit (some leg faster than v_lim), (N, substeps) each.
    """
    n = phi.shape[0]
    phi_out, phid_out = np.empty((n, 6)), np.empty((n, 6))
    endstop, fast = np.empty((n, substeps), np.bool_), np.empty((n, substeps), np.bool_)
    R, V, dV, W, Ra, l, u, J, T, D, tmp = _scratch()
    piv, kv, ka, work = np.empty(6, np.int64), np.empty((4, 6)), np.empty((4, 6)), np.empty((6, 6))
    xs, G, target, rate, best, err = work[0], work[1], work[2], work[3], work[4], work[5]
    l_min, l_max, v_lim = bounds[0], bounds[1], bounds[2]
    h = dt / substeps
    for p in range(n):
        cp, x, v, f = _row(c, p), phi_out[p], phid_out[p], tau[p]
        _copy(phi[p], x)
        _copy(phid[p], v)
        for s in range(substeps):
            _copy(x, xs)
            _copy(v, kv[0])
            for stage in range(4):  # k_s = (kv[s], ka[s]), one call site
                _forward_dynamics(
                    cp,
                    opt,
                    xs,
                    kv[stage],
                    f,
                    R,
                    V,
                    dV,
                    W,
                    Ra,
                    l,
                    u,
                    J,
                    T,
                    D,
                    tmp,
                    piv,
                    G,
                    ka[stage],
                )
                if stage < 3:
                    w = 0.5 * h if stage < 2 else h
                    for k in range(6):
                        kv[stage + 1, k] = v[k] + w * ka[stage, k]
                        xs[k] = x[k] + w * kv[stage, k]
            for k in range(6):
                x[k] += h / 6.0 * (kv[0, k] + 2 * kv[1, k] + 2 * kv[2, k] + kv[3, k])
                v[k] += h / 6.0 * (ka[0, k] + 2 * ka[1, k] + 2 * ka[2, k] + ka[3, k])
            _legs(cp, x, R, V, dV, Ra, l, u, J)  # the actuator limits: l, ldot = J phidot
            at_end, too_fast = False, False
            for i in range(6):
                r = 0.0
                for k in range(6):
                    r += J[i, k] * v[k]
                low, high = l[i] < l_min, l[i] > l_max
                stop = (low and r < 0) or (high and r > 0)
                at_end |= low or high
                too_fast |= abs(r) > v_lim
                target[i] = min(max(l[i], l_min), l_max)
                rate[i] = 0.0 if stop else min(max(r, -v_lim), v_lim)
            endstop[p, s], fast[p, s] = at_end, too_fast
            if at_end:
                _newton(cp, target, x, x, best, err, R, V, dV, Ra, l, u, J, piv, tol, max_iter)
            if at_end or too_fast:
                _legs(cp, x, R, V, dV, Ra, l, u, J)
                _copy(rate, v)
                if _lu(J, piv):
                    _lu_solve(J, piv, v)
                else:
                    v[:] = np.nan
    return phi_out, phid_out, endstop, fast
