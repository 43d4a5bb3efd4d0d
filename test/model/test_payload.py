"""The grasped payload against physics.

Y pi from a numerical Euler-Lagrange evaluation of its energies, the centred special case against
the model's own platform terms, and the consistency projection.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model import payload as pl

from .model_states import GRAVITIES, random_poses, random_rates
from .payload_reference import ReferencePayload

#: an off-centre part with a non-diagonal inertia about its centre of mass (a 10 kg block, tilted)
PART = pl.RigidPayload(10.0, (0.05, 0.02, -0.03), (0.09, 0.012, -0.008, 0.07, 0.01, 0.05))


def _states(params, rng, n=4):
    model = CkcmModel(params)
    return (
        random_poses(model, rng, n),
        random_rates(rng, n, 0.2, 0.6),
        random_rates(rng, n, 1.0, 3.0),
    )


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_regressor_against_euler_lagrange(params, rng, gname):
    """Y pi == d/dt dL/dphidot - dL/dphi of the body's own kinetic and potential energy."""
    g = np.asarray(GRAVITIES[gname], dtype=float)
    ref = ReferencePayload(
        PART.mass, PART.com, tuple(map(tuple, pl.inertia_matrix(PART.inertia))), tuple(g)
    )
    phi, phid, phidd = _states(params, rng)
    got = pl.generalized_force(phi, phid, phidd, g, PART.parameters())
    for k in range(len(phi)):
        want = ref.generalized_force(phi[k], phid[k], phidd[k])
        np.testing.assert_allclose(got[k], want, rtol=1e-8, atol=1e-8 * np.max(np.abs(want)))


def test_centred_payload_is_the_models_platform(params, rng):
    """C = 0 and a diagonal inertia: Y pi is exactly the platform's share of D phiddot + h + G.

    The model is linear in (M, I), so the difference of two models that differ only in the
    platform's mass and inertia is the force of the difference, whatever the link model.
    """
    phi, phid, phidd = _states(params, rng)
    g = np.asarray(params.g, dtype=float)
    for link_model in ("paper", "point_mass"):
        heavy = CkcmModel(
            params.replace(M=params.M + 7.0, I=tuple(np.add(params.I, (0.3, 0.5, 0.9)))),
            link_model=link_model,
            platform_inertia="body",
        )
        light = CkcmModel(params, link_model=link_model, platform_inertia="body")
        diff = (
            heavy.cartesian_forces(phi, phid, phidd).total
            - light.cartesian_forces(phi, phid, phidd).total
        )
        extra = pl.RigidPayload(7.0, (0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.5, 0.0, 0.9))
        got = pl.generalized_force(phi, phid, phidd, g, extra.parameters())
        np.testing.assert_allclose(got, diff, rtol=1e-10, atol=1e-9 * np.max(np.abs(diff)))


def test_batches_and_single_poses_agree(params, rng):
    phi, phid, phidd = _states(params, rng, 5)
    g = np.asarray(params.g, dtype=float)
    Y = pl.regressor(phi, phid, phidd, g)
    assert Y.shape == (5, 6, 10)
    for k in range(5):
        np.testing.assert_array_equal(pl.regressor(phi[k], phid[k], phidd[k], g), Y[k])
    assert pl.regressor(phi[None, :2], phid[:2, None], phidd[0], g).shape == (2, 2, 6, 10)


def test_no_payload_no_force(params, rng):
    phi, phid, phidd = _states(params, rng)
    F = pl.generalized_force(phi, phid, phidd, params.g, pl.RigidPayload().parameters())
    assert np.all(F == 0.0)


def test_parameters_round_trip_and_parallel_axis():
    pi = PART.parameters()
    back = pl.RigidPayload.from_parameters(pi)
    np.testing.assert_allclose(back.com, PART.com, rtol=1e-14)
    np.testing.assert_allclose(back.inertia, PART.inertia, rtol=1e-12, atol=1e-15)
    # a point mass at c: I_O = M (|c|^2 E - c c^T), e.g. ixx = M (cy^2 + cz^2)
    point = pl.RigidPayload(2.0, (0.1, 0.2, 0.3)).parameters()
    assert point[4] == pytest.approx(2.0 * (0.2**2 + 0.3**2))
    assert point[5] == pytest.approx(-2.0 * 0.1 * 0.2)


def test_consistency_is_the_triangle_inequality():
    assert PART.is_physical()
    assert pl.RigidPayload().is_physical()  # nothing grasped
    assert not pl.RigidPayload(
        1.0, inertia=(0.1, 0, 0, 0.1, 0, 0.25)
    ).is_physical()  # izz > ixx + iyy
    assert not pl.RigidPayload(1.0, inertia=(0.1, 0, 0, -0.1, 0, 0.05)).is_physical()
    assert not pl.RigidPayload(-1.0).is_physical()
    # a thin rod along z (ixx = iyy, izz = 0) is the edge of the set, and consistent
    assert pl.RigidPayload(1.0, inertia=(0.1, 0, 0, 0.1, 0, 0.0)).is_physical()


def test_projection(rng):
    pi = PART.parameters()
    np.testing.assert_allclose(pl.project_physical(pi), pi, rtol=1e-12, atol=1e-15)
    for _ in range(50):
        bad = pi + rng.normal(size=10) * np.array([5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
        proj = pl.project_physical(bad)
        assert pl.is_physical(proj, tol=1e-12)
        np.testing.assert_allclose(pl.project_physical(proj), proj, atol=1e-12)
        # nearest: no consistent point of a random sample is closer to the bad one, in the metric
        # of P
        dist = np.linalg.norm(pl.pseudo_inertia(bad) - pl.pseudo_inertia(proj))
        for _ in range(5):
            other = pl.project_physical(bad + rng.normal(size=10) * 0.05)
            assert (
                np.linalg.norm(pl.pseudo_inertia(bad) - pl.pseudo_inertia(other)) >= dist - 1e-12
            )


def test_invalid_payloads_are_refused():
    with pytest.raises(ValueError, match="3 values"):
        pl.RigidPayload(1.0, (0.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        pl.RigidPayload(float("nan"))
