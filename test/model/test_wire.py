"""The wire kernels (quaternions, base-frame angular rates) against the numpy geometry.

The geometry of eqs (19), (32), (35).
"""

import numpy as np
import pytest

from ckcm_ros.model import geometry as g
from ckcm_ros.model import wire

RNG = np.random.default_rng(3)
STATES = [tuple(RNG.uniform(-1.2, 1.2, (3, 6))) for _ in range(50)]


@pytest.mark.parametrize("phi, phid, phidd", STATES)
def test_state_to_wire_matches_geometry(phi, phid, phidd):
    w = wire.state_to_wire(phi, phid, phidd)
    assert (
        np.allclose(w[0:3], phi[0:3])
        and np.allclose(w[7:10], phid[0:3])
        and np.allclose(w[13:16], phidd[0:3])
    )
    assert np.allclose(w[3:7], g.quaternion_from_euler(phi[3:]), atol=1e-14)
    assert np.allclose(w[10:13], g.omega_from_euler_rates(phi[3:], phid[3:]), atol=1e-13)
    assert np.allclose(
        w[16:19], g.angular_accel_from_euler(phi[3:], phid[3:], phidd[3:]), atol=1e-13
    )


@pytest.mark.parametrize("phi, phid, phidd", STATES)
def test_state_round_trip(phi, phid, phidd):
    back = wire.state_from_wire(wire.state_to_wire(phi, phid, phidd), 1e-3)
    assert back[3] == wire.OK
    for got, want in zip(back[:3], (phi, phid, phidd), strict=True):
        assert np.allclose(got, want, atol=1e-11)


def test_angular_velocity_is_the_rotation_rate():
    """Omega from the kernel equals the rotation rate of R(eta(t)) by finite differences.

    R' R^T = [omega]x.
    """
    eta, etad = np.array([0.3, -0.4, 0.7]), np.array([0.5, -0.2, 0.9])
    h = 1e-6
    dR = (g.rotation_zyx(eta + h * etad) - g.rotation_zyx(eta - h * etad)) / (2 * h)
    W = dR @ g.rotation_zyx(eta).T
    omega = wire.state_to_wire(np.r_[0, 0, 0, eta], np.r_[0, 0, 0, etad], np.zeros(6))[10:13]
    assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], omega, atol=1e-8)


def test_bad_wire_values_give_a_status_not_an_exception():
    w = wire.state_to_wire(np.zeros(6), np.zeros(6), np.zeros(6))
    nan = w.copy()
    nan[12] = np.nan
    assert wire.state_from_wire(nan, 1e-3)[3] == wire.NOT_FINITE
    long = w.copy()
    long[3:7] *= 1.01
    assert wire.pose_from_wire(long, 1e-3)[1] == wire.NOT_UNIT
    assert wire.pose_from_wire(long, 0.1)[1] == wire.OK  # renormalised within tolerance
    gimbal = wire.state_to_wire(np.r_[0, 0, 0, 0.2, np.pi / 2, 0.1], np.zeros(6), np.zeros(6))
    assert wire.state_from_wire(gimbal, 1e-3)[3] == wire.EULER_SINGULAR
