"""Trajectories.

The ellipse of eq (55) timed to Vmax.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.trajectory import EllipseTrajectory

from .reference import attachment_points, lengths_eq11

FINE = 20001


@pytest.fixture
def tmodel(params):
    return CkcmModel(params)


def _time_derivative(values, t):
    """4th-order central differences in t on a uniform grid (interior points only)."""
    dt = t[1] - t[0]
    return (values[:-4] - 8 * values[1:-3] + 8 * values[3:-1] - values[4:]) / (12 * dt)


def _actuator_rates_independent(model, phi_of_t, t):
    """ldot, lddot from finite differences in time of the reference IK (eq 11) along phi(t)."""
    a, b = attachment_points(
        *(getattr(model.params, k) for k in ("r_A", "r_B", "theta_A", "theta_B"))
    )
    l = lengths_eq11(phi_of_t, a, b)
    ld = _time_derivative(l, t)
    ldd = _time_derivative(ld, t[2:-2])
    return ld, ldd


def _check_rates_consistent(traj, duration):
    t = np.linspace(0.0, duration, 4001)
    phi, phid, phidd = traj.sample(t)
    np.testing.assert_allclose(
        _time_derivative(phi, t), phid[2:-2], rtol=0, atol=1e-6 * np.max(np.abs(phid))
    )
    np.testing.assert_allclose(
        _time_derivative(phid, t), phidd[2:-2], rtol=0, atol=1e-5 * np.max(np.abs(phidd))
    )


@pytest.mark.parametrize("v_max", [0.007, 0.17])
def test_ellipse_eq55(tmodel, v_max):
    traj = EllipseTrajectory(tmodel, v_max)
    T = traj.duration
    assert T > 0
    t = np.linspace(0.0, T, FINE)
    phi, phid, phidd = traj.sample(t)
    home = tmodel.home_pose()
    x, y = phi[:, 0] - home[0], phi[:, 1] - home[1]
    # on the ellipse, on the horizontal plane at z_home, fixed orientation
    np.testing.assert_allclose((x / 0.05) ** 2 + (y / 0.025) ** 2, 1.0, atol=1e-12)
    np.testing.assert_allclose(phi[:, 2], tmodel.params.z_home, atol=1e-15)
    np.testing.assert_allclose(phi[:, 3:], 0.0, atol=1e-15)
    # starts at (5 cm, 0) and goes once around
    np.testing.assert_allclose(phi[0], home + np.array([0.05, 0, 0, 0, 0, 0]), atol=1e-15)
    np.testing.assert_allclose(phi[-1], phi[0], atol=1e-12)
    turn = np.unwrap(np.arctan2(y / 0.025, x / 0.05))
    assert np.all(np.diff(turn) >= -1e-12) and turn[-1] - turn[0] == pytest.approx(
        2 * np.pi, abs=1e-9
    )
    # rest to rest
    for k in (0, -1):
        np.testing.assert_allclose(phid[k], 0.0, atol=1e-15)
        np.testing.assert_allclose(phidd[k], 0.0, atol=1e-15)
    # peak actuator speed == Vmax
    ldot = np.einsum("nij,nj->ni", tmodel.jacobian(phi), phid)
    assert np.max(np.abs(ldot)) == pytest.approx(v_max, rel=1e-3)
    ld_ind, _ = _actuator_rates_independent(tmodel, phi, t)
    assert np.max(np.abs(ld_ind)) == pytest.approx(v_max, rel=1e-3)
    _check_rates_consistent(traj, T)
    # clamped outside [0, T]
    before, after = traj.sample(np.array([-1.0, T + 1.0]))[0]
    np.testing.assert_allclose(before, phi[0], atol=1e-15)
    np.testing.assert_allclose(after, phi[-1], atol=1e-12)


def test_ellipse_durations_scale_as_inverse_speed(tmodel):
    """On one path ldot scales as 1/T.

    The two paper cases differ in duration by 0.17 / 0.007 (docs/paper_errata.md).
    """
    slow, fast = EllipseTrajectory(tmodel, 0.007), EllipseTrajectory(tmodel, 0.17)
    assert slow.duration / fast.duration == pytest.approx(0.17 / 0.007, rel=1e-9)


def test_ellipse_rejects_bad_speed(tmodel):
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError):
            EllipseTrajectory(tmodel, bad)
