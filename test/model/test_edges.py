"""The model at its edges (issue 9).

Vertical legs and the link models, FK on other assembly modes, the singularity measure, batches
with a singular pose, angle wrapping; against physics (the exact link model, the reference IK, the
definition of the measure), not the code's own numbers.
"""

from pathlib import Path

import numpy as np
import pytest
import yaml

from ckcm_ros.model import CkcmModel, CkcmParams, canonical_euler, kernels, wrap_angle
from ckcm_ros.model.dynamics import LEG_TILT_MIN
from ckcm_ros.model.geometry import rotation_zyx

from .reference import leg_vectors, lengths_eq11, twist_conditioning

CONFIG = Path(__file__).resolve().parents[2] / "config"


def _vertical_pose(params: CkcmParams) -> np.ndarray:
    """The issue's pose: home translated by (r_B - r_A, 0): leg 1 over its base joint."""
    return np.array([params.r_B - params.r_A, 0.0, params.z_home, 0.0, 0.0, 0.0])


def _rates_at_limits(model, phi, rng):
    """Random rates and accelerations scaled so that the fastest leg is at v_max and a_max."""
    p, n = model.params, len(phi)
    phid = rng.normal(size=(n, 6)) * np.r_[1, 1, 1, 1.4, 1.4, 1.4]
    phidd = rng.normal(size=(n, 6)) * np.r_[1, 1, 1, 1.4, 1.4, 1.4]
    phid *= (p.v_max / np.max(np.abs(model.actuator_velocities(phi, phid)), axis=-1))[:, None]
    lddot = model.actuator_rates(phi, np.zeros_like(phi), phidd)[1]
    phidd *= (p.a_max / np.max(np.abs(lddot), axis=-1))[:, None]
    return phid, phidd


def _near_vertical(model, tilt, n, rng):
    """N poses (random height and orientation) with one random link at cos(theta) = tilt."""
    home = model.home_pose()
    z = home[2] + rng.uniform(-0.2, 0.2, n)
    phi = np.c_[np.zeros((n, 2)), z, rng.uniform(-0.3, 0.3, (n, 3))]
    leg = rng.integers(0, 6, n)
    Ra = np.einsum("njk,nk->nj", rotation_zyx(phi[:, 3:]), model.a[leg])
    dirn = rng.normal(size=(n, 2))
    dirn /= np.linalg.norm(dirn, axis=1)[:, None]
    height = np.abs(Ra[:, 2] + phi[:, 2])
    offset = (height * tilt / np.sqrt(1 - tilt**2))[:, None] * dirn
    phi[:, 0:2] = model.b[leg, :2] - Ra[:, :2] + offset
    return phi


# --------------------------------------------------------------------------- vertical legs
def test_defaults_are_the_exact_model():
    """The library's, the controller's and the plant's defaults: point_mass links, body inertia."""
    model = CkcmModel()
    assert (model.link_model, model.platform_inertia) == ("point_mass", "body")
    for node in ("inverse_dynamics_node", "actuator_sim_node"):
        values = yaml.safe_load((CONFIG / f"{node}.yaml").read_text())["/**"]["ros__parameters"]
        assert (values["link_model"], values["platform_inertia"]) == ("point_mass", "body"), node


def test_vertical_leg_pose_of_the_issue(params):
    """At a vertical link the paper model's forces blow up, the exact model's do not.

    At the pose and 1 um from it the paper model's forces blow up (its elevation rate has no
    derivative at a vertical link) while the exact model's stay finite and moderate; the paper
    model's workspace refuses the pose (verticality margin), the exact model's accepts it.
    """
    paper, exact = CkcmModel(params, "paper", "paper"), CkcmModel(params, "point_mass", "body")
    phi = _vertical_pose(params)
    q1 = leg_vectors(phi, paper.a, paper.b)[0]
    assert np.hypot(q1[0], q1[1]) < 1e-15 * abs(q1[2])  # leg 1 is vertical (reference geometry)
    rep_paper, rep_exact = paper.check_workspace(phi), exact.check_workspace(phi)
    assert not rep_paper.ok and rep_paper.leg_vertical and not rep_paper.stroke
    assert rep_exact.ok and not rep_exact.leg_vertical
    assert any("vertical" in r for r in paper.workspace_reasons(phi))
    near = phi + np.array([1e-6, 0, 0, 0, 0, 0])
    assert not paper.check_workspace(near).ok
    phid, phidd = np.array([0.05, 0.1, 0.0, 0.0, 0.0, 0.1]), np.zeros(6)
    f_exact = np.max(np.abs(exact.actuator_forces(near, phid, phidd).total))
    f_paper = np.max(np.abs(paper.actuator_forces(near, phid, phidd).total))
    assert f_exact < 1000.0 and f_paper > 10 * params.f_max


def test_accepted_poses_keep_the_paper_model_near_the_exact_one(params, rng):
    """Near a vertical link, outside the margin, the paper model is within 5 % of f_max.

    Near a vertical link, on the accepted side of the margin, the paper model's actuator forces
    at the actuator limits disagree with the exact ones by no more than 5 % of f_max (the
    disagreement it has elsewhere in the workspace, where it drops the azimuth rate); inside the
    margin far more.
    """
    paper, exact = CkcmModel(params, "paper", "body"), CkcmModel(params, "point_mass", "body")

    def worst(phi):
        phid, phidd = _rates_at_limits(paper, phi, rng)
        return np.max(
            np.abs(
                paper.actuator_forces(phi, phid, phidd).total
                - exact.actuator_forces(phi, phid, phidd).total
            ),
            axis=-1,
        )

    outside = _near_vertical(paper, LEG_TILT_MIN["paper"] * 1.001, 600, rng)
    outside = outside[paper.check_workspace(outside).ok]
    assert len(outside) > 200
    assert np.max(worst(outside)) <= 0.05 * params.f_max
    inside = _near_vertical(paper, 1e-5, 600, rng)
    inside = inside[exact.check_workspace(inside).ok]
    assert not np.any(paper.check_workspace(inside).ok)
    assert np.max(worst(inside)) > 0.5 * params.f_max
    # elsewhere (links at least 9 deg from vertical) the two models disagree about as much
    phi = paper.home_pose() + rng.uniform(-1, 1, (3000, 6)) * np.r_[0.2, 0.2, 0.2, 0.4, 0.4, 0.4]
    rep = paper.check_workspace(phi)
    far = phi[rep.ok & (rep.leg_tilt.min(axis=-1) > 0.15)]
    assert np.percentile(worst(far), 99) > 0.01 * params.f_max


# --------------------------------------------------------------------------- forward kinematics
def test_fk_from_the_mirror_guess_does_not_report_success(params):
    """FK from the mirror image of home through the base plane: not converged.

    From the mirror image of home through the base plane, Newton solves the lengths exactly on
    the mirror pose, which is outside the workspace: converged False, in_workspace False.
    """
    model = CkcmModel(params)
    home = model.home_pose()
    lengths = model.inverse_kinematics(home)
    mirror = home * np.array([1, 1, -1, 1, 1, 1])
    res = model.forward_kinematics(lengths, guess=mirror, full_output=True)
    assert np.max(np.abs(lengths_eq11(res.pose, model.a, model.b) - lengths)) <= 1e-12
    assert res.pose[2] > 0 and not model.check_workspace(res.pose).ok
    assert not res.converged and not res.in_workspace
    ms = model.measured_state(lengths, np.zeros(6), mirror)
    assert not ms.converged and not ms.in_workspace and ms.residual <= 1e-12
    good = model.measured_state(lengths, np.zeros(6), home + 0.01)
    assert good.converged and good.in_workspace


def test_fk_never_converges_outside_the_workspace(params, rng):
    """Far guesses: every result flagged converged passes check_workspace, and the flag says so."""
    model = CkcmModel(params)
    home = model.home_pose()
    lengths = model.inverse_kinematics(home + np.array([0.05, -0.03, 0.02, 0.1, -0.05, 0.2]))
    guess = home + rng.uniform(-1, 1, (3000, 6)) * np.r_[0.6, 0.6, 0.6, np.pi, 1.5, np.pi]
    res = model.forward_kinematics(np.broadcast_to(lengths, guess.shape), guess, full_output=True)
    ok = model.check_workspace(res.pose).ok
    solved = res.residual <= 1e-12
    np.testing.assert_array_equal(res.in_workspace, ok)
    np.testing.assert_array_equal(res.converged, solved & ok)
    assert np.any(solved & ~ok) and np.any(res.converged)  # both assembly modes are reached


def test_fk_from_the_other_branch_guess_gives_the_pose_once(params):
    """A guess near alpha = beta = gamma = pi gives home itself, in canonical angles.

    The guess is the same R as home written with beta beyond 90 deg (where Newton used to stop,
    reporting a second pose inside the workspace): the answer is home itself, in canonical angles.
    """
    model = CkcmModel(params)
    home = model.home_pose()
    guess = home + np.array([0.02, -0.01, 0.03, np.pi + 0.05, np.pi - 0.04, np.pi + 0.03])
    res = model.forward_kinematics(model.inverse_kinematics(home), guess=guess, full_output=True)
    assert res.converged
    np.testing.assert_allclose(res.pose, home, atol=1e-9)


def test_fk_angles_are_wrapped(params, rng):
    """Guesses 2 pi away in alpha and gamma, and in the other half of the beta circle.

    The pose has alpha, gamma in (-pi, pi], beta in [-pi/2, pi/2] and the rotation of the true
    pose.
    """
    model = CkcmModel(params)
    phi = model.home_pose() + rng.uniform(-1, 1, (20, 6)) * np.r_[0.1, 0.1, 0.1, 0.3, 0.3, 0.3]
    phi[:, 3] += 2.9  # near +-pi: wrapping decides
    phi[:, 3:] = wrap_angle(phi[:, 3:])
    phi = phi[model.check_workspace(phi).ok]
    lengths = model.inverse_kinematics(phi)
    turns = np.where(rng.random(len(phi)) < 0.5, 2 * np.pi, -2 * np.pi)[:, None]
    shift = turns * np.array([0, 0, 0, 1, 0, 1])
    for guess in (
        phi + shift,
        phi
        + np.array([0, 0, 0, np.pi, 0, np.pi]) * [1, 1, 1, 1, 0, 1]
        + np.c_[np.zeros((len(phi), 4)), np.pi - 2 * phi[:, 4], np.zeros(len(phi))],
    ):
        res = model.forward_kinematics(lengths, guess=guess, full_output=True)
        assert np.all(res.converged)
        assert np.all((res.pose[:, [3, 5]] > -np.pi) & (res.pose[:, [3, 5]] <= np.pi))
        assert np.all(np.abs(res.pose[:, 4]) <= np.pi / 2)
        np.testing.assert_allclose(
            rotation_zyx(res.pose[:, 3:]), rotation_zyx(phi[:, 3:]), atol=1e-10
        )
        ms = model.measured_state(lengths, np.zeros_like(lengths), guess)
        np.testing.assert_array_equal(ms.pose, res.pose)


def test_wrap_and_canonical_angles():
    x = np.array([-3.19, np.pi, -np.pi, 7.0, 0.3])
    w = wrap_angle(x)
    assert np.all((w > -np.pi) & (w <= np.pi)) and w[4] == 0.3
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-15)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-15)
    eta = np.array([[3.0, 2.0, -1.0], [0.1, -2.5, 0.2], [0.1, 0.2, 0.3]])
    c = canonical_euler(eta)
    np.testing.assert_allclose(rotation_zyx(c), rotation_zyx(eta), atol=1e-15)
    assert np.all(np.abs(c[:, 1]) <= np.pi / 2) and np.all(c[2] == eta[2])


def test_wrap_angle_of_one_pose_equals_the_batch_and_is_a_copy(rng):
    # a pose's three angles take a shortcut when inside; a batch (2-D) never does
    edges = [np.pi, -np.pi, np.nextafter(-np.pi, 0.0), np.nextafter(np.pi, 4.0), 0.0, 7.0]
    vectors = [rng.uniform(-10.0, 10.0, 3) for _ in range(200)]
    vectors += [rng.uniform(-3.0, 3.0, 3) for _ in range(200)]
    vectors += [np.array([a, b, 0.1]) for a in edges for b in edges]
    for v in vectors:
        w = wrap_angle(v)
        np.testing.assert_array_equal(w, wrap_angle(v[None, :])[0])
        assert w is not v and np.all((w > -np.pi) & (w <= np.pi))
        w[0] = 99.0
        assert v[0] != 99.0
    # the kernels' wrap of one angle (its Python source: the helper has no compiled wrapper)
    for a in np.concatenate([np.array(edges), *vectors]):
        assert kernels._wrap.py_func(float(a)) == wrap_angle(np.array([[a]]))[0, 0]


# --------------------------------------------------------------------- the singularity measure
def test_kappa_is_unit_free_and_cond_J_is_not(params, rng):
    """The same machine and poses in mm.

    cond(J) changes (2.84 -> 1115 at home, as the issue says), kappa does not, and kappa is the one
    of its definition (reference.twist_conditioning).
    """
    model = CkcmModel(params)
    phi = np.vstack(
        [
            model.home_pose(),
            model.home_pose() + rng.uniform(-1, 1, (30, 6)) * np.r_[0.1, 0.1, 0.1, 0.3, 0.3, 0.3],
        ]
    )
    mm = np.array([1e3, 1e3, 1e3, 1, 1, 1])
    c_mm = kernels.constants(
        model.a * 1e3,
        model.b * 1e3,
        params.m,
        params.M,
        params.d0 * 1e3,
        params.d1,
        params.I,
        params.g,
    )
    bounds = np.array([0.0, np.inf, np.pi, 1e300, 0.0])
    k_m = model.check_workspace(phi).cond
    k_mm = kernels.apply(
        kernels.workspace, (phi * mm,), c_mm, model.home_pose() * mm, bounds, -1.0
    )[6]
    np.testing.assert_allclose(k_mm, k_m, rtol=1e-9)
    np.testing.assert_allclose(k_m, twist_conditioning(phi, model.a, model.b), rtol=1e-6)
    J_m = model.jacobian(phi[0])
    J_mm = kernels.apply(kernels.legs, (phi[0] * mm, np.zeros(6), np.zeros(6)), c_mm)[1]
    assert np.linalg.cond(J_m) == pytest.approx(2.84, abs=0.01)
    assert np.linalg.cond(J_mm) == pytest.approx(1115, rel=0.01)


def test_kappa_ignores_the_euler_angle_singularity(params):
    """Beta = 90 deg is a singularity of the angles, not of the mechanism.

    The same rotation written two ways has one kappa; at beta = 90 deg cond(J) is infinite and
    kappa is not, and the workspace says which it is.
    """
    model = CkcmModel(params)
    phi = model.home_pose() + np.array([0.02, -0.03, 0.05, 0.3, 0.2, -0.1])
    other = phi.copy()
    other[3:] = [phi[3] + np.pi, np.pi - phi[4], phi[5] + np.pi]
    np.testing.assert_allclose(
        model.inverse_kinematics(other), model.inverse_kinematics(phi), atol=1e-14
    )
    rep = model.check_workspace(np.stack([phi, other]))
    assert rep.cond[0] == pytest.approx(rep.cond[1], rel=1e-10)
    assert rep.ok[0] and rep.ok[1]
    steep = model.home_pose()
    steep[4] = np.pi / 2
    rep = model.check_workspace(steep)
    assert np.linalg.cond(model.jacobian(steep)) > 1e12
    assert rep.cond < 50 and not rep.singular and rep.euler_singular
    reasons = rep.reasons()
    assert any("Euler" in r for r in reasons) and not any("kappa" in r for r in reasons)


def test_kappa_finds_the_mechanism_singularity(params):
    """The yaw sweep through the hexapod's singularity (test_workspace).

    Kappa passes 1e5 and the definition agrees there.
    """
    model = CkcmModel(params)
    phi = np.tile(model.home_pose(), (4001, 1))
    phi[:, 3] = np.linspace(2.10, 2.16, len(phi))
    kappa = model.check_workspace(phi).cond
    assert kappa.max() > 1e5 and np.any(model.check_workspace(phi).singular)
    keep = kappa < 1e4
    np.testing.assert_allclose(
        kappa[keep], twist_conditioning(phi[keep], model.a, model.b), rtol=1e-5
    )


# --------------------------------------------------------------------------- batches
def test_batch_with_one_singular_pose(params, rng):
    """One singular pose in a batch.

    It is NaN and marked, the others get their single-pose values; only a single singular pose
    raises.
    """
    model = CkcmModel(params)
    phi = model.home_pose() + rng.uniform(-1, 1, (4, 6)) * 0.05
    phi[2] = 0.0  # payload in the base plane: J singular
    phid, phidd = rng.normal(size=(4, 6)) * 0.1, rng.normal(size=(4, 6))
    split = model.actuator_forces(phi, phid, phidd)
    np.testing.assert_array_equal(split.ok, [True, True, False, True])
    assert all(np.all(np.isnan(term[2])) for term in split)
    for k in (0, 1, 3):
        one = model.actuator_forces(phi[k], phid[k], phidd[k])
        np.testing.assert_allclose(split.total[k], one.total, rtol=1e-13)
    with pytest.raises(np.linalg.LinAlgError):
        model.actuator_forces(phi[2], phid[2], phidd[2])
    ms = model.measured_state(model.inverse_kinematics(phi), np.zeros((4, 6)), phi)
    assert np.all(np.isfinite(ms.pose)) and not ms.in_workspace[2]
    assert np.all(ms.in_workspace[[0, 1, 3]])
    assert np.isinf(ms.cond[2]) or ms.cond[2] > params.cond_max
