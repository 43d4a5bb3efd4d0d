"""Kinematics and geometry against physics.

Independent IK (eqs 11 and 18), finite differences, round trips.
"""

import itertools

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, geometry, kinematics

from .model_states import random_poses, random_rates
from .reference import (
    attachment_points,
    central_derivative,
    directional_rate,
    elevation_angles,
    joint_angles,
    lengths_eq11,
    lengths_eq18,
    quaternion_zyx,
    rotation,
    rotation_from_quaternion,
    twist_conditioning,
    vee,
)


@pytest.fixture
def kmodel(params):
    return CkcmModel(params)


@pytest.fixture
def points(params):
    return attachment_points(params.r_A, params.r_B, params.theta_A, params.theta_B)


def _workspace_grid(model):
    """A grid over the whole reachable region (positions and tilts), keeping only valid poses.

    Valid = check_workspace says ok *and* no universal joint is beyond its limit by the signed
    angle of the reference (a link swung through its platform is another assembly mode, see
    test_workspace_*).
    """
    z0 = model.params.z_home
    axes = [
        np.linspace(-0.6, 0.6, 7),
        np.linspace(-0.6, 0.6, 7),
        np.linspace(z0 - 0.6, z0 + 0.55, 7),
        np.linspace(-1.2, 1.2, 5),
        np.linspace(-1.0, 1.0, 5),
        np.linspace(-1.0, 1.0, 5),
    ]
    grid = np.array(list(itertools.product(*axes)))
    grid = grid[model.check_workspace(grid).ok]
    p = model.params
    a, b = attachment_points(p.r_A, p.r_B, p.theta_A, p.theta_B)
    signed = joint_angles(grid, a, b, np.sign(p.z_home)).max(axis=(-1, -2))
    return grid[signed <= p.joint_angle_max]


# -------------------------------------------------------------------------- geometry (eqs 1-4, 19)
def test_attachment_points(params, points):
    a_m, b_m = geometry.attachment_points(params.r_A, params.r_B, params.theta_A, params.theta_B)
    a, b = points
    np.testing.assert_allclose(a_m, a, atol=1e-15)
    np.testing.assert_allclose(b_m, b, atol=1e-15)
    # the geometry the paper describes: radii, A1/B1 on the x axes, pairs theta apart, pairs 120
    # deg apart
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), params.r_A)
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), params.r_B)

    def ang(p, i, j):
        return np.arccos(p[i] @ p[j] / np.linalg.norm(p[i]) / np.linalg.norm(p[j]))

    assert ang(a, 0, 1) == pytest.approx(np.radians(30.0)) and ang(b, 0, 1) == pytest.approx(
        np.radians(94.0)
    )
    assert ang(a, 0, 2) == pytest.approx(np.radians(120.0)) and ang(b, 2, 4) == pytest.approx(
        np.radians(120.0)
    )
    assert a[0, 1] == 0.0 and b[0, 1] == 0.0 and a[0, 0] > 0 and b[0, 0] > 0


def test_rotation_is_zyx_composition(rng):
    eta = rng.uniform(-np.pi, np.pi, (20, 3))
    R = geometry.rotation_zyx(eta)
    np.testing.assert_allclose(R, rotation(eta), atol=1e-15)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    # eq (19) printed entries r_31 = -S beta, r_32 = C beta S gamma, r_33 = C beta C gamma (eq 7
    # corrected)
    np.testing.assert_allclose(
        R[:, 2],
        np.stack(
            [
                -np.sin(eta[:, 1]),
                np.cos(eta[:, 1]) * np.sin(eta[:, 2]),
                np.cos(eta[:, 1]) * np.cos(eta[:, 2]),
            ],
            -1,
        ),
        atol=1e-15,
    )


def test_quaternion_round_trips(rng):
    eta = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, 50),
            rng.uniform(-1.5, 1.5, 50),
            rng.uniform(-np.pi, np.pi, 50),
        ]
    )
    q = geometry.quaternion_from_euler(eta)
    assert q.shape == (50, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    q_ref = quaternion_zyx(eta)  # Hamilton product qz(a) qy(b) qx(g), (x, y, z, w)
    sign = np.sign(np.sum(q * q_ref, axis=-1, keepdims=True))
    np.testing.assert_allclose(q, sign * q_ref, atol=1e-14)
    np.testing.assert_allclose(rotation_from_quaternion(q), rotation(eta), atol=1e-14)
    np.testing.assert_allclose(geometry.euler_from_quaternion(q), eta, atol=1e-12)
    # -q is the same rotation
    np.testing.assert_allclose(geometry.euler_from_quaternion(-q), eta, atol=1e-12)
    # quaternion -> euler -> quaternion for random unit quaternions (up to sign)
    qr = rng.normal(size=(50, 4))
    qr /= np.linalg.norm(qr, axis=-1, keepdims=True)
    back = geometry.quaternion_from_euler(geometry.euler_from_quaternion(qr))
    np.testing.assert_allclose(np.abs(np.sum(back * qr, axis=-1)), 1.0, atol=1e-12)


def test_angular_velocity_is_Rdot_RT(rng):
    """omega_from_euler_rates (eq 32) == vee(Rdot R^T), and its inverse.

    Rdot by the complex step.
    """
    eta = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, 30),
            rng.uniform(-1.4, 1.4, 30),
            rng.uniform(-np.pi, np.pi, 30),
        ]
    )
    etad = rng.normal(size=(30, 3))
    Rdot = directional_rate(rotation, eta, etad)
    omega_ref = vee(Rdot @ np.swapaxes(rotation(eta), -1, -2))
    omega = geometry.omega_from_euler_rates(eta, etad)
    np.testing.assert_allclose(omega, omega_ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        geometry.euler_rates_from_omega(eta, omega), etad, rtol=1e-10, atol=1e-11
    )
    # eq (32) component by component
    a, b = eta[:, 0], eta[:, 1]
    ad, bd, gd = etad.T
    eq32 = np.stack(
        [
            -np.sin(a) * bd + np.cos(a) * np.cos(b) * gd,
            np.cos(a) * bd + np.sin(a) * np.cos(b) * gd,
            ad - np.sin(b) * gd,
        ],
        -1,
    )
    np.testing.assert_allclose(omega, eq32, atol=1e-14)


def test_angular_acceleration_is_rate_of_omega(rng):
    eta = np.column_stack(
        [
            rng.uniform(-np.pi, np.pi, 10),
            rng.uniform(-1.2, 1.2, 10),
            rng.uniform(-np.pi, np.pi, 10),
        ]
    )
    etad, etadd = rng.normal(size=(10, 3)), rng.normal(size=(10, 3))
    fd = central_derivative(
        lambda t: geometry.omega_from_euler_rates(
            eta + t * etad + 0.5 * t * t * etadd, etad + t * etadd
        ),
        0.0,
        1.0,
        1e-3,
    )
    omegad = geometry.angular_accel_from_euler(eta, etad, etadd)
    np.testing.assert_allclose(omegad, fd, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(
        geometry.euler_accel_from_angular(eta, etad, omegad), etadd, rtol=1e-9, atol=1e-9
    )


# --------------------------------------------------------------- inverse kinematics (eqs 9-11, 18)
def test_inverse_kinematics_eq11_and_eq18(params, kmodel, points, rng):
    phi = random_poses(kmodel, rng, 50, pos=0.2, ang=0.3)
    a, b = points
    l11 = lengths_eq11(phi, a, b)
    np.testing.assert_allclose(lengths_eq18(phi, a, b, params.r_A, params.r_B), l11, rtol=1e-12)
    np.testing.assert_allclose(kmodel.inverse_kinematics(phi), l11, rtol=1e-13)
    # the model's own eq (18), its cross-check of eq (11)
    np.testing.assert_allclose(
        np.sqrt(kinematics.ik_squared_lengths(kmodel.a, kmodel.b, params.r_A, params.r_B, phi)),
        l11,
        rtol=1e-12,
    )
    # and the attachment points really sit at the ends of the legs: |R a_i + d - b_i| is the
    # distance
    R = rotation(phi[:, 3:])
    A_world = np.einsum("njk,ik->nij", R, a) + phi[:, None, :3]
    np.testing.assert_allclose(
        kmodel.inverse_kinematics(phi), np.linalg.norm(A_world - b, axis=-1), rtol=1e-13
    )


def test_link_angles(kmodel, points, rng):
    phi = random_poses(kmodel, rng, 20)
    np.testing.assert_allclose(kmodel.link_angles(phi), elevation_angles(phi, *points), atol=1e-14)
    # the payload hangs below the base at home: every link points down
    assert np.all(kmodel.link_angles(kmodel.home_pose()) < 0) == (kmodel.params.z_home < 0)


def test_jacobian_against_finite_differences(kmodel, rng):
    phi = random_poses(kmodel, rng, 20, pos=0.15, ang=0.25)
    J = kmodel.jacobian(phi)
    eye = np.eye(6)
    fd = np.stack(
        [central_derivative(kmodel.inverse_kinematics, phi, eye[k], 1e-3) for k in range(6)], -1
    )
    np.testing.assert_allclose(J, fd, rtol=1e-9, atol=1e-11)


def test_link_angle_jacobian_against_exact_derivative(kmodel, points, rng):
    """Eq (31) as corrected.

    t_ik = d theta_i / d phi_k, against the complex-step derivative of eq (28).

    (A plain finite difference is not good enough here: a leg can be nearly vertical inside the
    workspace, q_ip of a few mm, and theta then bends on that scale.)
    """
    phi = random_poses(kmodel, rng, 20, pos=0.15, ang=0.25)
    T = kmodel.link_angle_jacobian(phi)
    eye = np.eye(6)
    exact = np.stack(
        [
            directional_rate(
                lambda p: elevation_angles(p, *points), phi, np.broadcast_to(eye[k], phi.shape)
            )
            for k in range(6)
        ],
        -1,
    )
    np.testing.assert_allclose(T, exact, rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------- forward kinematics
def test_fk_round_trip_over_workspace_grid(kmodel, points):
    grid = _workspace_grid(kmodel)
    assert len(grid) > 300  # the grid really covers the region: x, y +-0.6 m, tilts up to 1.2 rad
    assert np.ptp(grid[:, 0]) >= 1.0 and np.ptp(grid[:, 3]) >= 1.5
    res = kmodel.forward_kinematics(kmodel.inverse_kinematics(grid), full_output=True)
    assert np.all(res.converged)
    np.testing.assert_allclose(res.pose, grid, rtol=0, atol=1e-10)
    assert (
        np.max(np.abs(lengths_eq11(res.pose, *points) - kmodel.inverse_kinematics(grid))) < 1e-12
    )
    # the plain call returns the pose
    np.testing.assert_allclose(
        kmodel.forward_kinematics(kmodel.inverse_kinematics(grid[:5])), grid[:5], atol=1e-10
    )


def test_fk_from_neighbouring_pose_converges_fast(kmodel, points, rng):
    """From a guess 1 cm / 0.02 rad away Newton needs <= 5 steps to 1e-12 m.

    That is much more than one control cycle away.
    """
    phi = random_poses(kmodel, rng, 200, pos=0.2, ang=0.3)
    guess = phi + rng.uniform(-1, 1, phi.shape) * np.array([0.01] * 3 + [0.02] * 3)
    lengths = lengths_eq11(phi, *points)
    res = kmodel.forward_kinematics(lengths, guess=guess, full_output=True)
    assert np.all(res.converged)
    assert np.max(res.iterations) <= 5
    assert (
        np.max(np.abs(lengths_eq11(res.pose, *points) - lengths)) <= 1e-12
    )  # our own IK, not its residual
    np.testing.assert_allclose(
        res.residual, np.max(np.abs(lengths_eq11(res.pose, *points) - lengths), -1), atol=1e-15
    )
    np.testing.assert_allclose(res.pose, phi, atol=1e-10)


def _provably_unreachable(lengths, a, b):
    """|l_i - l_j| <= |a_i - a_j| + |b_i - b_j| (triangle inequality) is necessary for any pose.

    Also l >= 0.
    """
    bound = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.linalg.norm(
        b[:, None] - b[None], axis=-1
    )
    return np.any(lengths < 0) or np.any(np.abs(lengths[:, None] - lengths[None]) > bound + 1e-9)


@pytest.mark.parametrize(
    "case", ["ten_times", "ten_times_uneven", "negative", "one_short_one_long"]
)
def test_fk_reports_unreachable_lengths(kmodel, points, case):
    home_l = kmodel.inverse_kinematics(kmodel.home_pose())
    lengths = {
        "ten_times": 10 * home_l,
        "ten_times_uneven": 10 * home_l * np.array([1.0, 1.3, 0.7, 1.2, 0.8, 1.1]),
        "negative": -home_l,
        "one_short_one_long": home_l * np.array([0.05, 3.0, 1, 1, 1, 1]),
    }[case]
    assert _provably_unreachable(lengths, *points)
    res = kmodel.forward_kinematics(lengths, full_output=True)
    assert not bool(res.converged)
    assert np.all(np.isfinite(res.pose))
    assert res.pose.shape == (6,)
    # batched: one bad row does not spoil the good ones
    batch = np.stack([home_l, lengths, home_l])
    res_b = kmodel.forward_kinematics(batch, full_output=True)
    assert list(res_b.converged) == [True, False, True]
    assert np.all(np.isfinite(res_b.pose))
    np.testing.assert_allclose(res_b.pose[[0, 2]], np.stack([kmodel.home_pose()] * 2), atol=1e-10)


def test_fk_with_nan_lengths_does_not_raise(kmodel):
    res = kmodel.forward_kinematics(np.full(6, np.nan), full_output=True)
    assert not bool(res.converged) and np.all(np.isfinite(res.pose))


# --------------------------------------------------------------------------- workspace check
def test_workspace_flags_agree_with_physics(kmodel, points, rng):
    p = kmodel.params
    phi = kmodel.home_pose() + rng.uniform(-1, 1, (400, 6)) * np.array(
        [0.4, 0.4, 0.5, 0.8, 0.8, 0.8]
    )
    phi = np.vstack(
        [phi, phi[:40] * np.array([1, 1, -1, 1, 1, 1])]
    )  # some mirrored through the base plane
    rep = kmodel.check_workspace(phi)
    a, b = points
    l = lengths_eq11(phi, a, b)
    np.testing.assert_array_equal(rep.stroke, np.any((l < p.l_min) | (l > p.l_max), axis=-1))
    ang = joint_angles(phi, a, b, np.sign(p.z_home)).max(axis=(-1, -2))
    np.testing.assert_array_equal(rep.joint_angle, ang > p.joint_angle_max)
    kappa = twist_conditioning(phi, a, b)
    np.testing.assert_allclose(rep.cond, kappa, rtol=1e-6)
    np.testing.assert_array_equal(rep.singular, kappa > p.cond_max)
    cond_V = np.linalg.cond(geometry.Orientation(phi[:, 3:]).V)
    np.testing.assert_allclose(rep.euler_cond, cond_V, rtol=1e-9)
    np.testing.assert_array_equal(rep.euler_singular, cond_V > p.cond_max)
    assert not np.any(rep.leg_vertical)  # the exact link model has no verticality margin
    refused = rep.stroke | rep.joint_angle | rep.singular | rep.euler_singular
    np.testing.assert_array_equal(rep.ok, ~refused)
    # the sample exercises every flag both ways
    for flag in (rep.stroke, rep.joint_angle, rep.singular, rep.ok):
        assert flag.any() and not flag.all()


def test_workspace_rejects_links_through_a_platform(kmodel):
    """A link cannot swing through its platform.

    The home pose mirrored to the other side of the base (every link pointing away from the side
    its joint hangs on), or a pose whose tilt flips a link through the payload plate, violates the
    joint-angle limit although the unsigned angle to the normal looks small.
    """
    p = kmodel.params
    mirrored = kmodel.home_pose() * np.array([1, 1, -1, 1, 1, 1])
    flipped = kmodel.home_pose() + np.array(
        [0.0, -0.4, 0.35833333, 0.6, 1.0, 1.0]
    )  # (0, -0.4, -0.242, .6, 1, 1)
    a, b = attachment_points(p.r_A, p.r_B, p.theta_A, p.theta_B)
    for pose in (mirrored, flipped):
        assert joint_angles(pose, a, b, np.sign(p.z_home)).max() > np.radians(
            120
        )  # physics: through the plate
        rep = kmodel.check_workspace(pose)
        assert rep.joint_angle and not rep.ok, pose
    # and these poses are another assembly mode: det J has the other sign than at home
    det = np.linalg.det(kmodel.jacobian(np.stack([mirrored, kmodel.home_pose()])))
    assert np.sign(det[0]) != np.sign(det[1])


def test_workspace_reasons_name_the_limit(kmodel):
    home = kmodel.home_pose()
    assert kmodel.check_workspace(home).ok and kmodel.check_workspace(home).reasons() == []
    too_low = home + np.array([0, 0, -2.0, 0, 0, 0])
    rep = kmodel.check_workspace(too_low)
    assert not rep.ok and rep.stroke and any("stroke" in r for r in rep.reasons())
    flat = home.copy()
    flat[2] = 1e-4  # payload in the base plane: all legs horizontal, z not controllable
    rep = kmodel.check_workspace(flat)
    assert rep.singular and any("singular" in r for r in rep.reasons())
    nan_pose = np.full(6, np.nan)
    rep = kmodel.check_workspace(nan_pose)
    assert not rep.ok and rep.reasons()


def test_velocity_level_consistency(kmodel, rng):
    """Ldot = J phid equals the time derivative of IK along the motion (eq 26 corrected)."""
    phi = random_poses(kmodel, rng, 10)
    phid = random_rates(rng, 10, 0.1, 0.3)
    fd = central_derivative(lambda t: kmodel.inverse_kinematics(phi + t * phid), 0.0, 1.0, 1e-3)
    np.testing.assert_allclose(kmodel.actuator_velocities(phi, phid), fd, rtol=1e-9, atol=1e-12)
