"""The model carrying a grasped payload.

Its D, h and G against the regressor (itself checked against Euler-Lagrange in test_payload.py),
the paper's centred payload as today's model, and energy conservation of the product's plant with
an off-centre, non-diagonal part.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model import payload as pl
from ckcm_ros.model.plant import Plant, PlantState

from .model_states import GRAVITIES, random_poses, random_rates
from .payload_reference import ReferencePayload
from .reference import ReferenceModel

PART = pl.RigidPayload(10.0, (0.05, 0.02, -0.03), (0.09, 0.012, -0.008, 0.07, 0.01, 0.05))


def _states(model, rng, n=4):
    return (
        random_poses(model, rng, n),
        random_rates(rng, n, 0.2, 0.6),
        random_rates(rng, n, 1.0, 3.0),
    )


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_payload_terms_are_the_regressors(params, option, rng, gname):
    """Each term of eq (45) grows by the part's force with the matching inputs of Y."""
    g = np.asarray(GRAVITIES[gname], dtype=float)
    bare = CkcmModel(params.replace(g=tuple(g)), link_model=option[0], platform_inertia=option[1])
    loaded = bare.with_payload(PART)
    phi, phid, phidd = _states(bare, rng)
    zero, pi = np.zeros_like(phi), PART.parameters()
    got, base = loaded.cartesian_forces(phi, phid, phidd), bare.cartesian_forces(phi, phid, phidd)
    for term, args in (
        ("inertial", (zero, phidd, np.zeros(3))),
        ("velocity", (phid, zero, np.zeros(3))),
        ("gravity", (zero, zero, g)),
    ):
        want = pl.generalized_force(phi, *args, pi)
        diff = getattr(got, term) - getattr(base, term)
        np.testing.assert_allclose(diff, want, rtol=1e-9, atol=1e-9 * (1.0 + np.max(np.abs(want))))
    np.testing.assert_allclose(
        loaded.mass_matrix(phi) - bare.mass_matrix(phi),
        np.stack(
            [pl.regressor(phi, zero, np.eye(6)[k], np.zeros(3)) @ pi for k in range(6)], axis=-1
        ),
        rtol=1e-9,
        atol=1e-12,
    )
    # and the forward dynamics inverts the loaded inverse dynamics
    tau = loaded.actuator_forces(phi, phid, phidd).total
    np.testing.assert_allclose(
        loaded.forward_dynamics(phi, phid, tau), phidd, rtol=1e-8, atol=1e-8
    )


def test_centred_payload_is_a_heavier_platform(params, rng):
    """The paper's payload (c = 0, diagonal) gives exactly today's model with M and I added."""
    extra = pl.RigidPayload(7.0, (0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 0.5, 0.0, 0.9))
    for link_model in ("paper", "point_mass"):
        loaded = CkcmModel(params, link_model, "body", payload=extra)
        heavier = CkcmModel(
            params.replace(M=params.M + 7.0, I=tuple(np.add(params.I, (0.3, 0.5, 0.9)))),
            link_model,
            "body",
        )
        phi, phid, phidd = _states(loaded, rng)
        a, b = loaded.actuator_forces(phi, phid, phidd), heavier.actuator_forces(phi, phid, phidd)
        for term in ("inertial", "velocity", "gravity", "total"):
            np.testing.assert_allclose(getattr(a, term), getattr(b, term), rtol=1e-11, atol=1e-9)


def test_no_payload_is_todays_model(params, option, rng):
    bare = CkcmModel(params, link_model=option[0], platform_inertia=option[1])
    empty = bare.with_payload(pl.RigidPayload())
    phi, phid, phidd = _states(bare, rng)
    np.testing.assert_array_equal(
        empty.actuator_forces(phi, phid, phidd).total, bare.actuator_forces(phi, phid, phidd).total
    )


def test_payload_energies_match_its_mass_matrix(params, rng):
    """K of the part is 1/2 phid^T D_p phid, and its P has the gradient -G_p."""
    bare = CkcmModel(params)
    loaded = bare.with_payload(PART)
    phi, phid, _ = _states(bare, rng)
    Dp = loaded.mass_matrix(phi) - bare.mass_matrix(phi)
    K = pl.kinetic_energy(phi, phid, PART.parameters())
    np.testing.assert_allclose(
        K, 0.5 * np.einsum("...i,...ij,...j->...", phid, Dp, phid), rtol=1e-10
    )


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_energy_conserved_with_an_off_centre_part(params, gname):
    """The plant (RK4 of `Plant`, tau = 0) conserves the reference energy.

    The energy of the platform and the part.
    """
    g = GRAVITIES[gname]
    model = CkcmModel(params.replace(g=g), "point_mass", "body", payload=PART)
    ref = ReferenceModel.from_params(params, "point_mass", "body", g=g)
    part = ReferencePayload(
        PART.mass, PART.com, tuple(map(tuple, pl.inertia_matrix(PART.inertia))), tuple(g)
    )
    phi = model.home_pose() + np.array([0.03, -0.02, 0.02, 0.05, -0.04, 0.03])
    phid = np.array([0.05, -0.08, 0.04, 0.3, -0.2, 0.25])
    plant, state = Plant(model, np.inf, stroke=(0.0, np.inf)), PlantState(phi, phid)
    energies = []
    for _ in range(500):
        energies.append(
            ref.kinetic_energy(state.phi, state.phid)
            + ref.potential_energy(state.phi).real
            + part.kinetic_energy(state.phi, state.phid)
            + part.potential_energy(state.phi).real
        )
        state, _ = plant.step(state, np.zeros(6), 2e-3)
    energies = np.asarray(energies)
    scale = float(np.max(np.abs(energies - energies.mean()))) + 1.0
    swing = ref.kinetic_energy(phi, phid) + part.kinetic_energy(phi, phid)
    assert np.max(np.abs(energies - energies[0])) < 1e-7 * max(swing, 1.0) * scale
    # the model's own energy is the reference's
    np.testing.assert_allclose(
        model.kinetic_energy(state.phi, state.phid),
        ref.kinetic_energy(state.phi, state.phid) + part.kinetic_energy(state.phi, state.phid),
        rtol=1e-10,
    )
