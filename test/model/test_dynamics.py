"""Dynamics against physics.

D, h, G and F from a numerical Euler-Lagrange evaluation of independent energies.

The reference (reference.py) knows nothing of the model's matrices: it writes K and P from
positions and takes every derivative numerically. Every (link_model, platform_inertia) combination
is checked, with gravity along -z_B and with a tilted gravity vector.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams

from .model_states import GRAVITIES, OPTIONS, random_poses, random_rates
from .reference import (
    ReferenceModel,
    central_derivative,
    directional_rate,
    elevation_angles,
    leg_vectors,
    rotation,
)

N_STATES = 4


def _rel_err(got, want, floor):
    """Max over the batch of |got - want| / (|want| + floor), norms over the last axis."""
    got, want = np.asarray(got), np.asarray(want)
    axes = tuple(range(-(want.ndim - 1), 0)) if want.ndim > 1 else (-1,)
    num = np.sqrt(np.sum((got - want) ** 2, axis=axes))
    den = np.sqrt(np.sum(want**2, axis=axes)) + floor
    return float(np.max(num / den))


def _states(model, rng, n=N_STATES):
    phi = random_poses(model, rng, n)
    phid = random_rates(rng, n, 0.2, 0.6)
    phidd = random_rates(rng, n, 1.0, 3.0)
    return phi, phid, phidd


def _pair(params, option, gname="down"):
    g = GRAVITIES[gname]
    model = CkcmModel(params.replace(g=g), link_model=option[0], platform_inertia=option[1])
    ref = ReferenceModel.from_params(params, option[0], option[1], g=g)
    return model, ref


# --------------------------------------------------------------------------- the reference itself
def test_reference_power_balance(params, rng):
    """Sanity of the reference.

    F . phid == d/dt (K + P) along any motion (a wrong EL could not pass).
    """
    for option in OPTIONS:
        _, ref = _pair(params, option, "tilted")
        model = CkcmModel(params, link_model=option[0])
        phi, phid, phidd = _states(model, rng, 2)
        for k in range(2):
            F = ref.generalized_force(phi[k], phid[k], phidd[k])
            dt = 1e-3

            def energy(t, ref=ref, p0=phi[k], v0=phid[k], a0=phidd[k]):
                p = p0 + t * v0 + 0.5 * t * t * a0
                return ref.kinetic_energy(p, v0 + t * a0) + ref.potential_energy(p).real

            dE = central_derivative(energy, 0.0, 1.0, dt)
            assert F @ phid[k] == pytest.approx(dE, rel=1e-8, abs=1e-9)


def test_reference_point_mass_adds_azimuth(params, rng):
    """K_point_mass - K_paper == 1/2 m sum l_ci^2 cos^2(theta_i) psidot_i^2.

    See docs/paper_errata.md; psi is the link azimuth.
    """
    model = CkcmModel(params)
    phi, phid, _ = _states(model, rng, 3)
    paper = ReferenceModel.from_params(params, "paper")
    point = ReferenceModel.from_params(params, "point_mass")
    a, b = paper.points
    psid = directional_rate(
        lambda p: (lambda q: np.arctan(q[..., 1] / q[..., 0]))(leg_vectors(p, a, b)), phi, phid
    )
    th = elevation_angles(phi, a, b)
    lc = paper.link_centre_distance(phi)
    extra = 0.5 * params.m * np.sum(lc**2 * np.cos(th) ** 2 * psid**2, axis=-1)
    np.testing.assert_allclose(
        point.kinetic_energy(phi, phid) - paper.kinetic_energy(phi, phid),
        extra,
        rtol=1e-10,
        atol=1e-14,
    )


# --------------------------------------------------------------------------- energies
def test_kinetic_energy_matches_reference(params, option, rng):
    model, ref = _pair(params, option)
    phi, phid, _ = _states(model, rng)
    np.testing.assert_allclose(
        model.kinetic_energy(phi, phid), ref.kinetic_energy(phi, phid), rtol=1e-10
    )


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_potential_energy_matches_reference(params, option, rng, gname):
    model, ref = _pair(params, option, gname)
    phi = random_poses(model, rng, N_STATES)
    # P is defined up to a constant: compare differences between states
    dP_model = model.potential_energy(phi) - model.potential_energy(phi[0])
    dP_ref = ref.potential_energy(phi).real - ref.potential_energy(phi[0]).real
    np.testing.assert_allclose(dP_model, dP_ref, rtol=1e-10, atol=1e-10)


def test_potential_energy_is_eq43_for_vertical_gravity(params, rng):
    """For g = (0, 0, -g0): P = M g0 z + m g0 sum l_ci sin theta_i (eq 43), up to a constant."""
    model = CkcmModel(params)
    ref = ReferenceModel.from_params(params)
    phi = random_poses(model, rng, 5)
    a, b = ref.points
    g0 = 9.81
    P43 = params.M * g0 * phi[:, 2] + params.m * g0 * np.sum(
        ref.link_centre_distance(phi) * np.sin(elevation_angles(phi, a, b)), axis=-1
    )
    np.testing.assert_allclose(ref.potential_energy(phi).real, P43, rtol=1e-12)
    np.testing.assert_allclose(
        model.potential_energy(phi) - model.potential_energy(phi[0]),
        P43 - P43[0],
        rtol=1e-10,
        atol=1e-10,
    )


# --------------------------------------------------------------------------- D, h, G
def test_mass_matrix_is_hessian_of_reference_energy(params, option, rng):
    model, ref = _pair(params, option)
    phi = random_poses(model, rng, N_STATES)
    D = model.mass_matrix(phi)
    assert _rel_err(D, ref.mass_matrix(phi), 0.0) < 1e-9
    np.testing.assert_allclose(D, np.swapaxes(D, -1, -2), rtol=0, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(D) > 0)


def test_mass_matrix_is_hessian_of_model_energy(params, option, rng):
    """D == d^2 K / dphid^2 of the model's own kinetic_energy.

    Polarisation is exact for a quadratic form.
    """
    model, _ = _pair(params, option)
    phi = random_poses(model, rng, N_STATES)
    eye = np.eye(6)
    H = np.empty(phi.shape[:-1] + (6, 6))
    K = lambda v: model.kinetic_energy(phi, np.broadcast_to(v, phi.shape))  # noqa: E731
    for i in range(6):
        for j in range(6):
            H[:, i, j] = 0.25 * (
                K(eye[i] + eye[j]) - K(eye[i] - eye[j]) - K(-eye[i] + eye[j]) + K(-eye[i] - eye[j])
            )
    assert _rel_err(model.mass_matrix(phi), H, 0.0) < 1e-10
    phid = random_rates(rng, N_STATES, 0.2, 0.6)
    np.testing.assert_allclose(
        model.kinetic_energy(phi, phid),
        0.5 * np.einsum("ni,nij,nj->n", phid, model.mass_matrix(phi), phid),
        rtol=1e-12,
    )


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_gravity_term_is_gradient_of_potential(params, option, rng, gname):
    model, ref = _pair(params, option, gname)
    phi = random_poses(model, rng, N_STATES)
    G_ref = ref.gravity_force(phi)
    assert _rel_err(model.gravity_term(phi), G_ref, 1e-9) < 1e-9
    # with_gravity gives the same model with another gravity vector
    other = CkcmModel(params, link_model=option[0], platform_inertia=option[1]).with_gravity(
        GRAVITIES[gname]
    )
    np.testing.assert_allclose(
        other.gravity_term(phi), model.gravity_term(phi), rtol=1e-13, atol=1e-12
    )


def test_velocity_term_matches_euler_lagrange(params, option, rng):
    model, ref = _pair(params, option)
    phi, phid, _ = _states(model, rng)
    h_ref = np.stack([ref.velocity_force(phi[k], phid[k]) for k in range(len(phi))])
    h = model.velocity_term(phi, phid)
    assert _rel_err(h, h_ref, 1e-6) < 1e-7
    # h is quadratic in phid: doubling the rates quadruples it, reversing them leaves it unchanged
    np.testing.assert_allclose(model.velocity_term(phi, 2 * phid), 4 * h, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.velocity_term(phi, -phid), h, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_cartesian_forces_match_euler_lagrange(params, option, rng, gname):
    model, ref = _pair(params, option, gname)
    phi, phid, phidd = _states(model, rng)
    F_ref = np.stack([ref.generalized_force(phi[k], phid[k], phidd[k]) for k in range(len(phi))])
    split = model.cartesian_forces(phi, phid, phidd)
    assert _rel_err(split.total, F_ref, 1e-6) < 1e-7
    np.testing.assert_allclose(
        split.total, split.inertial + split.velocity + split.gravity, rtol=1e-12, atol=1e-9
    )
    D = model.mass_matrix(phi)
    np.testing.assert_allclose(
        split.inertial, np.einsum("nij,nj->ni", D, phidd), rtol=1e-12, atol=1e-9
    )
    np.testing.assert_allclose(
        split.velocity, model.velocity_term(phi, phid), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(split.gravity, model.gravity_term(phi), rtol=1e-12, atol=1e-12)


def test_options_really_differ(params, rng):
    """The four options are four different models.

    A switch that does nothing would pass everything else.
    """
    model = CkcmModel(params)
    phi, phid, _ = _states(model, rng, 3)
    Ks = [
        CkcmModel(params, link_model=lm, platform_inertia=pi).kinetic_energy(phi, phid)
        for lm, pi in OPTIONS
    ]
    for i in range(len(Ks)):
        for j in range(i + 1, len(Ks)):
            assert np.max(np.abs(Ks[i] - Ks[j])) > 1e-6


# --------------------------------------------------------------- actuator forces, forward dynamics
def test_actuator_forces_by_virtual_work(params, option, rng):
    """F = J^T tau for every part of the split."""
    model, _ = _pair(params, option, "tilted")
    phi, phid, phidd = _states(model, rng)
    F = model.cartesian_forces(phi, phid, phidd)
    tau = model.actuator_forces(phi, phid, phidd)
    JT = np.swapaxes(model.jacobian(phi), -1, -2)
    for name in ("inertial", "velocity", "gravity", "total"):
        np.testing.assert_allclose(
            np.einsum("nij,nj->ni", JT, getattr(tau, name)),
            getattr(F, name),
            rtol=1e-9,
            atol=1e-9,
            err_msg=name,
        )
    # power: tau . ldot == F . phid
    ldot = model.actuator_velocities(phi, phid)
    np.testing.assert_allclose(
        np.sum(tau.total * ldot, -1), np.sum(F.total * phid, -1), rtol=1e-9, atol=1e-9
    )


def test_forward_dynamics_inverts_inverse_dynamics(params, option, rng):
    model, _ = _pair(params, option, "tilted")
    phi, phid, phidd = _states(model, rng)
    tau = model.actuator_forces(phi, phid, phidd).total
    np.testing.assert_allclose(model.forward_dynamics(phi, phid, tau), phidd, rtol=1e-9, atol=1e-9)


def test_static_holding_forces(params, option, rng):
    """At rest, the holding forces give zero acceleration and no inertial or velocity part.

    Without them it falls.
    """
    model, _ = _pair(params, option)
    phi = random_poses(model, rng, N_STATES)
    zero = np.zeros_like(phi)
    tau = model.actuator_forces(phi, zero, zero)
    np.testing.assert_allclose(tau.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(tau.inertial, 0.0, atol=1e-12)
    np.testing.assert_allclose(model.forward_dynamics(phi, zero, tau.total), 0.0, atol=1e-9)
    falling = model.forward_dynamics(phi, zero, np.zeros((len(phi), 6)))
    assert np.all(falling[:, 2] < -1.0)  # unsupported, the payload accelerates downwards


def test_simplified_drops_only_velocity_products(params, option, rng):
    """simplified=True is eq 57.

    Velocity == 0 and total == inertial + gravity, the rest unchanged.
    """
    model, _ = _pair(params, option, "tilted")
    phi, phid, phidd = _states(model, rng)
    full = model.actuator_forces(phi, phid, phidd)
    simp = model.actuator_forces(phi, phid, phidd, simplified=True)
    np.testing.assert_array_equal(simp.velocity, 0.0)
    np.testing.assert_allclose(simp.total, simp.inertial + simp.gravity, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(simp.inertial, full.inertial, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(simp.gravity, full.gravity, rtol=1e-12, atol=1e-12)
    assert (
        np.max(np.abs(full.velocity)) > 1e-6
    )  # the full model has a velocity term at these rates


def test_actuator_accelerations_are_rate_of_velocities(params, rng):
    model = CkcmModel(params)
    phi, phid, phidd = _states(model, rng)
    dt = 1e-3
    fd = central_derivative(
        lambda t: model.actuator_velocities(
            phi + t * phid + 0.5 * t * t * phidd, phid + t * phidd
        ),
        0.0,
        1.0,
        dt,
    )
    np.testing.assert_allclose(
        model.actuator_accelerations(phi, phid, phidd), fd, rtol=1e-8, atol=1e-10
    )
    np.testing.assert_allclose(
        model.actuator_velocities(phi, phid),
        np.einsum("nij,nj->ni", model.jacobian(phi), phid),
        rtol=1e-12,
        atol=1e-14,
    )
    ldot, lddot = model.actuator_rates(phi, phid, phidd)
    np.testing.assert_allclose(ldot, model.actuator_velocities(phi, phid), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(lddot, fd, rtol=1e-8, atol=1e-10)


def test_params_enter_the_dynamics(rng):
    """Changing m, m1, M, I, l_s changes D as the reference says.

    The model really reads its parameters.
    """
    base = CkcmParams.paper()
    for change in ({"m": 10.0}, {"m1": 1.0}, {"M": 50.0}, {"I": (1.0, 2.0, 3.0)}, {"l_s": 0.3}):
        p = base.replace(**change)
        model = CkcmModel(p)  # the defaults: the exact model
        ref = ReferenceModel.from_params(p, "point_mass", "body")
        phi = random_poses(model, rng, 2)
        assert _rel_err(model.mass_matrix(phi), ref.mass_matrix(phi), 0.0) < 1e-9, change


def test_near_vertical_leg(params, option, rng):
    """A leg 1 mm from vertical: theta_i bends on the mm scale, the model must still agree.

    Leg 3 has a_3 and b_3 both at 120 deg, so shifting the payload by (b_3 - a_3) makes it
    vertical; we stop 1 mm short. The reference step is scaled to that 1 mm. The pose is inside the
    workspace of the exact link model; the paper's refuses it (its verticality margin,
    test_edges.py), but must still agree.
    """
    model, ref = _pair(params, option, "tilted")
    a, b = ref.points
    phi = model.home_pose()
    phi[:2] += (b[2, :2] - a[2, :2]) * (1.0 - 1e-3 / np.linalg.norm(b[2, :2] - a[2, :2]))
    rep = model.check_workspace(phi)
    paper = option[0] == "paper"
    assert bool(rep.ok) != paper and bool(rep.leg_vertical) == paper
    assert np.hypot(*leg_vectors(phi, a, b)[2, :2]) == pytest.approx(1e-3)
    phid = random_rates(rng, 1, 0.2, 0.6)[0]
    phidd = random_rates(rng, 1, 1.0, 3.0)[0]
    F_ref = ref.generalized_force(phi, phid, phidd, step=1e-5)
    split = model.cartesian_forces(phi, phid, phidd)
    assert _rel_err(split.total, F_ref, 1e-6) < 1e-7
    assert _rel_err(model.mass_matrix(phi), ref.mass_matrix(phi), 0.0) < 1e-9


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_statics_by_force_and_moment_balance(params, rng, gname):
    """Newton-Euler statics, independent of the Lagrangian.

    With (nearly) massless links the leg forces tau_i u_i (tau > 0 pushes A_i away from B_i) must
    carry the payload's weight, sum tau_i u_i = -M g, with no net moment about its centroid, sum (R
    a_i) x tau_i u_i = 0.
    """
    p = params.replace(m=1e-6, m1=0.0, g=GRAVITIES[gname])
    model = CkcmModel(p)
    ref = ReferenceModel.from_params(p)
    phi = random_poses(model, rng, N_STATES)
    tau = model.actuator_forces(phi, np.zeros_like(phi), np.zeros_like(phi)).total
    a, b = ref.points
    q = leg_vectors(phi, a, b)
    u = q / np.linalg.norm(q, axis=-1, keepdims=True)
    leg_force = tau[..., None] * u  # (n, 6, 3) on the payload
    Ra = np.einsum("njk,ik->nij", rotation(phi[:, 3:]), a)
    weight = p.M * np.asarray(p.g)
    np.testing.assert_allclose(
        leg_force.sum(axis=1), -np.broadcast_to(weight, (len(phi), 3)), rtol=0, atol=1e-4
    )
    np.testing.assert_allclose(np.cross(Ra, leg_force).sum(axis=1), 0.0, atol=1e-4)


def test_isotropic_inertia_makes_conventions_agree(params, rng):
    """With I1 = I2 = I3 the "paper" and "body" rotation energies give the same D, h, G.

    With I1 = I2 = I3 the base-frame ("paper") and payload-frame ("body") rotation energies are the
    same physics (|omega| is frame independent), so D, h, G coincide; with the default anisotropic
    I they do not.
    """
    p = params.replace(I=(2.0, 2.0, 2.0))
    phi, phid, _ = _states(CkcmModel(p), rng)
    base, body = CkcmModel(p, platform_inertia="paper"), CkcmModel(p, platform_inertia="body")
    np.testing.assert_allclose(
        base.mass_matrix(phi), body.mass_matrix(phi), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        base.velocity_term(phi, phid), body.velocity_term(phi, phid), rtol=1e-10, atol=1e-10
    )
    base, body = (
        CkcmModel(params, platform_inertia="paper"),
        CkcmModel(params, platform_inertia="body"),
    )
    assert np.max(np.abs(base.mass_matrix(phi) - body.mass_matrix(phi))) > 1e-3


def test_point_mass_adds_the_azimuth_energy_in_the_model(params, rng):
    """Model level.

    K_point_mass - K_paper == 1/2 m sum_i l_ci^2 cos^2(theta_i) psidot_i^2 (docs/paper_errata.md).
    """
    phi, phid, _ = _states(CkcmModel(params), rng)
    K_paper = CkcmModel(params, link_model="paper").kinetic_energy(phi, phid)
    K_point = CkcmModel(params, link_model="point_mass").kinetic_energy(phi, phid)
    ref = ReferenceModel.from_params(params)
    a, b = ref.points
    psid = directional_rate(
        lambda p: (lambda q: np.arctan(q[..., 1] / q[..., 0]))(leg_vectors(p, a, b)), phi, phid
    )
    th = elevation_angles(phi, a, b)
    extra = (
        0.5
        * params.m
        * np.sum(ref.link_centre_distance(phi) ** 2 * np.cos(th) ** 2 * psid**2, axis=-1)
    )
    np.testing.assert_allclose(K_point - K_paper, extra, rtol=1e-9, atol=1e-12)
    assert np.all(extra > 0)
