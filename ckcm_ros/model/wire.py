"""The wire form of a pose and its rates at compiled speed: quaternions, base-frame angular rates.

On the wire (REP 103) a pose is a position and a unit quaternion (x, y, z, w), and its rates are
the linear and angular velocity and acceleration in {B}; the model works in phi = (x, y, z, alpha,
beta, gamma) with Euler-angle rates. These numba kernels convert one pose (the nodes convert one
message at a time); the batched numpy functions of `geometry` are the reference they are tested
against.

| kernel | paper |
|---|---|
| `pose_from_wire`, `pose_to_wire` | eq (19): Z-Y-X angles <-> quaternion |
| `state_from_wire`, `state_to_wire` | eqs (32), (35): omega = V etadot, |
| | omegadot = V etaddot + Vdot etadot |

A wire vector is (x, y, z, qx, qy, qz, qw) for a pose, followed by (v, omega, a, omegadot) for a
state (19 values). `pose_from_wire` and `state_from_wire` return a status besides the values (see
`STATUS`): they never raise, so a bad message costs no exception handling in the kernel. They
compile at import, for any float64 vector (a message's read-only or strided view too), so the first
message a node converts does not compile.
"""

from __future__ import annotations

import math

import numpy as np
from numba import types as nt

from .compiling import eager
from .kernels import _copy, helper

#: status codes of the ``*_from_wire`` kernels and what they mean
STATUS = (
    "ok",
    "a value is not finite",
    "the quaternion is not of unit length",
    "the orientation is too close to beta = +-90 deg for Euler-angle rates",
)
OK, NOT_FINITE, NOT_UNIT, EULER_SINGULAR = range(4)
#: |cos(beta)| below this has no representable Euler-angle rates
_COS_BETA_MIN = 1e-9
# every kernel compiles at import, for any float64 vector: contiguous or not, writeable or not
_IN, _OUT = nt.Array(nt.float64, 1, "A", readonly=True), nt.float64[::1]


# The state kernels call these helpers, not the entries: a call from compiled code compiles an
# entry for the call site's types, and the cache would then miss its declared signature (a cold
# start would compile it twice, see `compiling`).
@helper
def _pose_from_wire(w, unit_tolerance):
    """`pose_from_wire` for compiled callers."""
    phi = np.zeros(6)
    for k in range(7):
        if not math.isfinite(w[k]):
            return phi, NOT_FINITE
    n = math.sqrt(w[3] * w[3] + w[4] * w[4] + w[5] * w[5] + w[6] * w[6])
    if abs(n - 1.0) > unit_tolerance:
        return phi, NOT_UNIT
    x, y, z, s = w[3] / n, w[4] / n, w[5] / n, w[6] / n
    phi[0], phi[1], phi[2] = w[0], w[1], w[2]
    phi[3] = math.atan2(2.0 * (x * y + s * z), 1.0 - 2.0 * (y * y + z * z))
    phi[4] = math.asin(min(1.0, max(-1.0, -2.0 * (x * z - s * y))))
    phi[5] = math.atan2(2.0 * (y * z + s * x), 1.0 - 2.0 * (x * x + y * y))
    return phi, OK


@helper
def _pose_to_wire(phi):
    """`pose_to_wire` for compiled callers."""
    out = np.empty(7)
    out[0], out[1], out[2] = phi[0], phi[1], phi[2]
    ca, sa = math.cos(0.5 * phi[3]), math.sin(0.5 * phi[3])
    cb, sb = math.cos(0.5 * phi[4]), math.sin(0.5 * phi[4])
    cg, sg = math.cos(0.5 * phi[5]), math.sin(0.5 * phi[5])
    out[3] = ca * cb * sg - sa * sb * cg
    out[4] = ca * sb * cg + sa * cb * sg
    out[5] = sa * cb * cg - ca * sb * sg
    out[6] = ca * cb * cg + sa * sb * sg
    return out


@eager(nt.Tuple((_OUT, nt.int64))(_IN, nt.float64))
def pose_from_wire(w, unit_tolerance):
    """Position and quaternion w[0:7] -> (phi (6,), status).

    Within ``unit_tolerance`` of unit length the quaternion is normalised first (eq 19 inverted:
    alpha = atan2(r21, r11), beta = -asin(r31), gamma = atan2(r32, r33)).
    """
    return _pose_from_wire(w, unit_tolerance)


@eager(_OUT(_IN))
def pose_to_wire(phi):
    """Phi (6,) -> position and the unit quaternion (x, y, z, w) of R = Rz Ry Rx (eq 19), (7,)."""
    return _pose_to_wire(phi)


@helper
def _omega_bias(eta, etad):
    """Vdot etadot, the velocity-product part of eq (35), for Euler angles eta and rates etad."""
    ca, sa = math.cos(eta[0]), math.sin(eta[0])
    cb, sb = math.cos(eta[1]), math.sin(eta[1])
    ad, bd, gd = etad[0], etad[1], etad[2]
    return (
        -ad * bd * ca + gd * (-ad * sa * cb - bd * ca * sb),
        -ad * bd * sa + gd * (ad * ca * cb - bd * sa * sb),
        -gd * bd * cb,
    )


@eager(nt.Tuple((_OUT, _OUT, _OUT, nt.int64))(_IN, nt.float64))
def state_from_wire(w, unit_tolerance):
    """Wire state w (19,) -> (phi, phid, phidd, status).

    Euler rates from omega (eq 32 inverted) and Euler accelerations from omegadot (eq 35 inverted),
    each (6,).
    """
    phid, phidd = np.zeros(6), np.zeros(6)
    phi, status = _pose_from_wire(w, unit_tolerance)
    if status != OK:
        return phi, phid, phidd, status
    for k in range(7, 19):
        if not math.isfinite(w[k]):
            return phi, phid, phidd, NOT_FINITE
    ca, sa = math.cos(phi[3]), math.sin(phi[3])
    cb, sb = math.cos(phi[4]), math.sin(phi[4])
    if abs(cb) < _COS_BETA_MIN:
        return phi, phid, phidd, EULER_SINGULAR
    for k in range(3):
        phid[k], phidd[k] = w[7 + k], w[13 + k]
    # eq (32) inverted: omega = alphad z + betad Rz y + gammad Rz Ry x
    wx, wy, wz = w[10], w[11], w[12]
    phid[5] = (ca * wx + sa * wy) / cb
    phid[3] = wz + sb * phid[5]
    phid[4] = -sa * wx + ca * wy
    # eq (35) inverted: V etaddot = omegadot - Vdot etadot
    b0, b1, b2 = _omega_bias(phi[3:6], phid[3:6])
    ax, ay, az = w[16] - b0, w[17] - b1, w[18] - b2
    phidd[5] = (ca * ax + sa * ay) / cb
    phidd[3] = az + sb * phidd[5]
    phidd[4] = -sa * ax + ca * ay
    for k in range(6):
        if not (math.isfinite(phid[k]) and math.isfinite(phidd[k])):
            return phi, phid, phidd, EULER_SINGULAR
    return phi, phid, phidd, OK


@helper
def _rates_to_wire(ca, sa, cb, sb, rates, b0, b1, b2, out, base):
    """Out[base:base + 6] <- (linear, V etarates + (b0, b1, b2)) of eq (32) or (35)."""
    out[base], out[base + 1], out[base + 2] = rates[0], rates[1], rates[2]
    ad, bd, gd = rates[3], rates[4], rates[5]
    out[base + 3] = -bd * sa + gd * ca * cb + b0
    out[base + 4] = bd * ca + gd * sa * cb + b1
    out[base + 5] = ad - gd * sb + b2


@eager(_OUT(_IN, _IN, _IN))
def state_to_wire(phi, phid, phidd):
    """(phi, phid, phidd) -> wire state (19,).

    omega = V etadot (eq 32), omegadot = V etaddot + Vdot etadot (eq 35).
    """
    out = np.empty(19)
    _copy(_pose_to_wire(phi), out[0:7])
    ca, sa = math.cos(phi[3]), math.sin(phi[3])
    cb, sb = math.cos(phi[4]), math.sin(phi[4])
    b0, b1, b2 = _omega_bias(phi[3:6], phid[3:6])
    _rates_to_wire(ca, sa, cb, sb, phid, 0.0, 0.0, 0.0, out, 7)
    _rates_to_wire(ca, sa, cb, sb, phidd, b0, b1, b2, out, 13)
    return out
