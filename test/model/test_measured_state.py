"""`CkcmModel.measured_state` (`kernels.measured_state`).

FK round trip, phidot against finite differences of the lengths along a motion, cond as the
workspace check's, a singular J.
"""

import numpy as np

from ckcm_ros.model import CkcmModel, kernels

from .model_states import random_poses, random_rates


def test_round_trip_and_rates(params, rng):
    model = CkcmModel(params)
    phi = random_poses(model, rng, 50, pos=0.12, ang=0.3)
    phid = random_rates(rng, 50, 0.3, 1.0)
    guess = phi + rng.normal(size=phi.shape) * 0.01
    lengths, rates = model.inverse_kinematics(phi), model.actuator_velocities(phi, phid)
    ms = model.measured_state(lengths, rates, guess)
    assert np.all(ms.converged) and np.all(ms.residual <= 1e-12)
    np.testing.assert_allclose(ms.pose, phi, atol=1e-10)
    np.testing.assert_allclose(ms.phid, phid, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(ms.cond, model.check_workspace(phi).cond, rtol=1e-8)
    fk = model.forward_kinematics(lengths, guess, full_output=True)
    np.testing.assert_array_equal(ms.pose, fk.pose)
    np.testing.assert_array_equal(ms.residual, fk.residual)
    np.testing.assert_array_equal(ms.in_workspace, fk.in_workspace)
    assert np.all(ms.in_workspace)


def test_rates_match_finite_differences_of_lengths(params):
    """Along phi(t) = phi0 + t v + t^2 w: phidot from ldot ~ (l(t + e) - l(t - e)) / 2e."""
    model = CkcmModel(params)
    phi0 = model.home_pose()
    v, w = np.array([0.1, -0.05, 0.08, 0.4, -0.3, 0.5]), np.array([0.2, 0.1, -0.1, 0.3, 0.2, -0.4])
    e = 1e-6
    for t in np.linspace(0.0, 0.3, 7):
        pose = lambda s: phi0 + s * v + s * s * w  # noqa: E731
        ldot = (model.inverse_kinematics(pose(t + e)) - model.inverse_kinematics(pose(t - e))) / (
            2 * e
        )
        ms = model.measured_state(model.inverse_kinematics(pose(t)), ldot, model.home_pose())
        assert ms.converged
        np.testing.assert_allclose(ms.pose, pose(t), atol=1e-10)
        np.testing.assert_allclose(ms.phid, v + 2 * t * w, rtol=1e-6, atol=1e-7)


def test_single_pose_and_batch_shapes(params, rng):
    model = CkcmModel(params)
    phi = random_poses(model, rng, 6).reshape(2, 3, 6)
    phid = random_rates(rng, 6, 0.1, 0.3).reshape(2, 3, 6)
    lengths, rates = model.inverse_kinematics(phi), model.actuator_velocities(phi, phid)
    ms = model.measured_state(lengths, rates, model.home_pose())
    assert ms.pose.shape == ms.phid.shape == (2, 3, 6) and ms.cond.shape == (2, 3)
    one = model.measured_state(lengths[1, 2], rates[1, 2], model.home_pose())
    assert one.pose.shape == (6,) and np.ndim(one.converged) == 0
    np.testing.assert_array_equal(one.phid, ms.phid[1, 2])


def test_singular_and_unreachable_never_raise():
    """Joints all at the origins.

    J has zero rotation columns (phidot NaN, kappa inf, so the solved pose is not in the workspace
    and does not count as converged); non-finite lengths: not converged, the guess back, nothing
    raised.
    """
    c = kernels.constants(
        np.zeros((6, 3)), np.zeros((6, 3)), 1.0, 1.0, 0.0, 0.5, (1, 1, 1), (0, 0, -9.81)
    )
    pose = np.array([0.0, 0.0, 1.0, 0.1, 0.2, 0.3])
    lengths = kernels.apply(kernels.legs, (pose, np.zeros(6), np.zeros(6)), c)[0]
    bounds = np.array([0.1, 10.0, 1.5, 200.0, 0.0])
    out = kernels.apply(
        kernels.measured_state, (lengths, np.ones(6), pose), c, bounds, 1.0, 1e-12, 30
    )
    got, phid, converged, residual, cond, inside, _ = out
    assert not converged and not inside and residual == 0.0
    assert np.isinf(cond) and np.all(np.isnan(phid))
    np.testing.assert_array_equal(got, pose)
    model = CkcmModel()
    ms = model.measured_state(np.full(6, np.nan), np.zeros(6), model.home_pose())
    assert not ms.converged and ms.in_workspace
    np.testing.assert_array_equal(ms.pose, model.home_pose())
