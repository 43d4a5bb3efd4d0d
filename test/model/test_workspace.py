"""`CkcmModel.check_workspace` against the numpy reference `kinematics.check_workspace`.

The compiled `kernels.workspace` (kappa by one-sided Jacobi) against the numpy reference
(np.linalg.cond): random poses in and out of the workspace, batch shapes, near-singular, singular
and non-finite poses, both link models. The verdict alone (`CkcmModel.in_workspace`,
`kernels.in_workspace`) against the reference's ``ok`` on the same poses.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, kernels
from ckcm_ros.model.dynamics import LEG_TILT_MIN
from ckcm_ros.model.kinematics import LegState, check_workspace

FIELDS = (
    "finite",
    "stroke",
    "joint_angle",
    "singular",
    "leg_vertical",
    "euler_singular",
    "lengths",
    "joint_angles",
    "cond",
    "leg_tilt",
    "euler_cond",
)


def _reference(model, phi):
    p = model.params
    phi = np.asarray(phi, dtype=float)
    finite = np.all(np.isfinite(phi), axis=-1)
    legs = LegState(model.a, model.b, np.where(finite[..., None], phi, model.home_pose()))
    return check_workspace(
        legs,
        finite,
        p.l_min,
        p.l_max,
        p.joint_angle_max,
        p.cond_max,
        side=-1.0 if p.z_home < 0 else 1.0,
        leg_tilt_min=LEG_TILT_MIN[model.link_model],
    )


def _agree(got, want, cond_rtol=1e-8):
    for f in FIELDS[:6]:
        np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
    np.testing.assert_allclose(got.lengths, want.lengths, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(got.joint_angles, want.joint_angles, rtol=0, atol=1e-10)
    np.testing.assert_allclose(got.leg_tilt, want.leg_tilt, rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.euler_cond, want.euler_cond, rtol=1e-12)
    got_cond, want_cond = np.asarray(got.cond), np.asarray(want.cond)
    inside = want_cond < 1e6
    np.testing.assert_allclose(got_cond[inside], want_cond[inside], rtol=cond_rtol)
    assert np.all(got_cond[~inside] > 1e5)


@pytest.fixture(
    params=[(1.0, "point_mass"), (-1.0, "point_mass"), (-1.0, "paper")],
    ids=["above", "below", "below-paper"],
)
def wmodel(request, params):
    """The payload above the base and below it (side -1).

    With the exact link model and with the paper's (which adds the verticality margin).
    """
    side, link_model = request.param
    return CkcmModel(params.replace(z_home=side * abs(params.z_home)), link_model)


def test_random_poses_in_and_out_of_the_workspace(wmodel, rng):
    phi = wmodel.home_pose() + rng.uniform(-1.0, 1.0, (4000, 6)) * np.array([0.3] * 3 + [1.2] * 3)
    got, want = wmodel.check_workspace(phi), _reference(wmodel, phi)
    _agree(got, want)
    np.testing.assert_array_equal(wmodel.in_workspace(phi), want.ok)
    for f in FIELDS[1:4]:  # every flag occurs, and so do valid poses
        assert 0 < np.count_nonzero(getattr(got, f)) < len(phi), f
    assert np.any(got.leg_vertical) == (wmodel.link_model == "paper")
    assert 0 < np.count_nonzero(got.ok) < len(phi)


def test_near_singular_poses(wmodel):
    """A yaw sweep through the singularity of the hexapod: cond from 1 to ~1e6."""
    phi = np.tile(wmodel.home_pose(), (4001, 1))
    phi[:, 3] = np.linspace(2.10, 2.16, len(phi))
    got, want = wmodel.check_workspace(phi), _reference(wmodel, phi)
    assert want.cond.max() > 1e5 and np.count_nonzero(want.singular) > 100
    _agree(got, want)
    np.testing.assert_array_equal(wmodel.in_workspace(phi), want.ok)


@pytest.mark.parametrize("lead", [(), (7,), (2, 3)], ids=str)
def test_batch_shapes_and_non_finite_poses(params, rng, lead):
    model = CkcmModel(params)
    n = int(np.prod(lead))
    phi = model.home_pose() + rng.uniform(-1.0, 1.0, (max(n, 1), 6)) * 0.1
    phi[::2, rng.integers(6)] = [np.nan, np.inf, -np.inf][rng.integers(3)]
    phi = phi.reshape(lead + (6,)) if lead else phi[0]
    got, want = model.check_workspace(phi), _reference(model, phi)
    for f in FIELDS:
        assert np.shape(getattr(got, f)) == np.shape(getattr(want, f)), f
    _agree(got, want)
    assert np.all(np.isinf(np.asarray(got.cond)[~np.asarray(got.finite)]))
    inside = model.in_workspace(phi)
    assert np.shape(inside) == np.shape(want.ok)
    np.testing.assert_array_equal(inside, want.ok)


def test_the_verdict_with_constants_per_pose(params, rng):
    """`kernels.in_workspace` with one machine per pose: each pose judged by its own machine."""
    models = [CkcmModel(params), CkcmModel(params.replace(r_B=1.15 * params.r_B))]
    scale = np.array([0.2] * 3 + [0.8] * 3)
    phi = models[0].home_pose() + rng.uniform(-1.0, 1.0, (600, 6)) * scale
    which = rng.integers(2, size=len(phi))
    c = np.stack([models[k]._c for k in which])
    got = kernels.apply(kernels.in_workspace, (phi,), c, models[0]._ws_bounds, models[0]._side)
    want = np.where(which == 0, _reference(models[0], phi).ok, _reference(models[1], phi).ok)
    np.testing.assert_array_equal(got, want)
    assert np.any(_reference(models[0], phi).ok != _reference(models[1], phi).ok)


def test_reasons_unchanged(params):
    model = CkcmModel(params)
    for phi in (
        model.home_pose(),
        model.home_pose() + [0, 0, 0.5, 0, 0, 0],
        model.home_pose() + [0, 0, 0, 2.13, 0, 0],
        np.full(6, np.nan),
    ):
        assert model.check_workspace(phi).reasons() == _reference(model, phi).reasons()
        assert model.workspace_reasons(phi) == _reference(model, phi).reasons(
            {
                "l_min": model.params.l_min,
                "l_max": model.params.l_max,
                "joint_angle_max": model.params.joint_angle_max,
                "cond_max": model.params.cond_max,
                "leg_tilt_min": 0.0,
            }
        )


def test_cond_of_exactly_singular_and_non_finite_jacobians():
    """Joints all at the origins.

    Every leg along the same line, the rotation columns of J are zero and the twist metric is
    singular (kappa inf); a pose at a huge distance overflows J (kappa inf, flagged singular).
    """
    c = kernels.constants(
        np.zeros((6, 3)), np.zeros((6, 3)), 1.0, 1.0, 0.0, 0.5, (1, 1, 1), (0, 0, -9.81)
    )
    bounds = np.array([0.1, 10.0, 1.5, 200.0, 0.0])
    home = np.array([0, 0, 1.0, 0, 0, 0])
    phi = np.array([[0, 0, 1.0, 0.1, 0.2, 0.3], [0, 0, 1e308, 0, 0, 0]])
    finite, _, _, singular, _, _, cond, *_ = kernels.apply(
        kernels.workspace, (phi,), c, home, bounds, 1.0
    )
    assert np.all(finite) and np.all(singular) and np.all(np.isinf(cond))
