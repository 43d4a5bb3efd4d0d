"""Energy conservation of the forward dynamics, for every model option.

The forward dynamics are integrated with the RK4 of `Plant`, in small steps.

With tau = 0 the only forces are inertial and gravitational, so the reference energy (reference.py,
independent of the model) must stay constant: K with g = 0, K + P with gravity.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.plant import Plant, PlantState

from .model_states import GRAVITIES
from .reference import ReferenceModel

DURATION = 1.0
DT = 2e-3


def _rk4(model, phi, phid, duration=DURATION, dt=DT):
    """Integrate phidd = forward_dynamics(phi, phid, 0) with the classical RK4 of `Plant`.

    The limits are off; returns the states (phi, phid concatenated) at every step.
    """
    plant, tau = Plant(model, np.inf, stroke=(0.0, np.inf)), np.zeros_like(phi)
    state = PlantState(phi, phid)
    out = [np.concatenate([phi, phid], axis=-1)]
    for _ in range(int(round(duration / dt))):
        state, flags = plant.step(state, tau, dt)
        assert not np.any(flags.endstop) and not np.any(flags.speed_limit)
        out.append(np.concatenate([state.phi, state.phid], axis=-1))
    return np.array(out)


def _initial(model):
    """Two states inside the workspace with a lively motion.

    Translation and all three Euler rates.
    """
    home = model.home_pose()
    phi = home + np.array(
        [[0.03, -0.02, 0.02, 0.05, -0.04, 0.03], [-0.04, 0.03, -0.03, -0.08, 0.06, -0.05]]
    )
    assert np.all(model.check_workspace(phi).ok)
    phid = np.array([[0.05, -0.08, 0.04, 0.3, -0.2, 0.25], [-0.06, 0.02, -0.05, -0.2, 0.3, 0.4]])
    return phi, phid


def test_kinetic_energy_conserved_without_gravity(params, option):
    model = CkcmModel(
        params.replace(g=(0.0, 0.0, 0.0)), link_model=option[0], platform_inertia=option[1]
    )
    ref = ReferenceModel.from_params(params, option[0], option[1], g=(0.0, 0.0, 0.0))
    phi, phid = _initial(model)
    traj = _rk4(model, phi, phid)
    K = ref.kinetic_energy(traj[..., :6], traj[..., 6:])
    drift = np.max(np.abs(K - K[0]), axis=0) / K[0]
    assert np.all(drift < 1e-8), drift
    # the motion is not trivial: the payload really moved and the rates changed
    assert np.all(np.abs(traj[-1, :, :6] - traj[0, :, :6]).max(axis=-1) > 0.01)
    assert np.all(np.abs(traj[-1, :, 6:] - traj[0, :, 6:]).max(axis=-1) > 1e-3)
    # the model's own energy tells the same story
    np.testing.assert_allclose(model.kinetic_energy(traj[..., :6], traj[..., 6:]), K, rtol=1e-10)


@pytest.mark.parametrize("gname", sorted(GRAVITIES))
def test_total_energy_conserved_with_gravity(params, option, gname):
    g = GRAVITIES[gname]
    model = CkcmModel(params.replace(g=g), link_model=option[0], platform_inertia=option[1])
    ref = ReferenceModel.from_params(params, option[0], option[1], g=g)
    phi, phid = _initial(model)
    # Thrown upwards: rises, stops, falls back. With tau = 0 nothing holds the payload, so after
    # about 0.3 s it falls out of the workspace; that is irrelevant to energy conservation of the
    # equations of motion. (The lumped links of eq 40 make it fall faster than g: their weight acts
    # with d1 = m1/2m, their inertia only with d1^2 -- a property of the paper's model, the same in
    # both link models.)
    phid = phid + np.array([0.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    traj = _rk4(model, phi, phid)
    K = ref.kinetic_energy(traj[..., :6], traj[..., 6:])
    P = ref.potential_energy(traj[..., :6]).real
    E = K + P
    drift = np.max(np.abs(E - E[0]), axis=0) / np.max(K, axis=0)
    assert np.all(drift < 1e-8), drift
    # energy really was exchanged between K and P (gravity did work)
    assert np.all(np.ptp(P, axis=0) > 0.5 * np.max(K, axis=0))
