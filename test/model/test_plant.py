"""`plant.Plant` (`kernels.plant_step`) against the simulation node's former numpy integration.

The integration the simulation node did in numpy before it (RK4 of `CkcmModel.forward_dynamics`,
then the end-stops and the speed limit), over 1000 control steps that hit both limits; shapes; the
limits off.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.plant import Plant, PlantState


class _NumpyPlant:
    """`ActuatorSimNode._rk4` and `_limits` as they were (flags as lists per substep)."""

    def __init__(self, model, v_lim):
        self.model, self.v_lim = model, v_lim

    def step(self, phi, phid, tau, dt, substeps):
        h, flags = dt / substeps, []
        for _ in range(substeps):
            phi, phid = self._rk4(phi, phid, tau, h)
            phi, phid, flag = self._limits(phi, phid)
            flags.append(flag)
        return phi, phid, flags

    def _rk4(self, phi, phid, tau, h):
        fd = self.model.forward_dynamics
        k1v, k1a = phid, fd(phi, phid, tau)
        k2v = phid + 0.5 * h * k1a
        k2a = fd(phi + 0.5 * h * k1v, k2v, tau)
        k3v = phid + 0.5 * h * k2a
        k3a = fd(phi + 0.5 * h * k2v, k3v, tau)
        k4v = phid + h * k3a
        k4a = fd(phi + h * k3v, k4v, tau)
        return (
            phi + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v),
            phid + h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a),
        )

    def _limits(self, phi, phid):
        p, v_lim = self.model.params, self.v_lim
        length = self.model.inverse_kinematics(phi)
        rate = self.model.actuator_velocities(phi, phid)
        low, high = length < p.l_min, length > p.l_max
        stop = (low & (rate < 0)) | (high & (rate > 0))
        fast = np.abs(rate) > v_lim
        if np.any(low | high):
            phi = self.model.forward_kinematics(np.clip(length, p.l_min, p.l_max), guess=phi)
        if np.any(stop | fast | low | high):
            rate = np.where(stop, 0.0, np.clip(rate, -v_lim, v_lim))
            phid = np.linalg.solve(self.model.jacobian(phi), rate)
        return phi, phid, (bool(np.any(low | high)), bool(np.any(fast)))


def _START(model):
    return model.home_pose() + np.array([0.0, 0.0, 0.23, 0.0, 0.0, 0.0])  # legs 0.38 m


def _forces(model, k, dt):
    """Gravity compensation plus a push that drives the legs beyond v_max.

    From `_START`, the push also drives them to their short stroke ends.
    """
    phi = _START(model)
    hold = model.actuator_forces(phi, np.zeros(6), np.zeros(6)).total
    t = k * dt
    push = 900.0 * np.sin(2 * np.pi * 1.5 * t + np.arange(6)) + 600.0 * np.sign(np.sin(7.0 * t))
    return np.clip(hold + push, -model.params.f_max, model.params.f_max)


@pytest.mark.parametrize("substeps", [1, 3])
def test_same_trajectory_as_the_numpy_integration(params, option, substeps):
    model = CkcmModel(params, *option)
    v_lim = params.v_max * 1.05
    plant, ref = Plant(model, v_lim), _NumpyPlant(model, v_lim)
    dt, state = 1e-3, PlantState(_START(model), np.zeros(6))
    phi, phid = state.phi, state.phid
    seen = np.zeros(2, int)
    for k in range(1000):
        tau = _forces(model, k, dt)
        state, flags = plant.step(state, tau, dt, substeps)
        phi, phid, want = ref.step(phi, phid, tau, dt, substeps)
        np.testing.assert_allclose(state.phi, phi, rtol=0, atol=1e-12, err_msg=f"step {k}")
        np.testing.assert_allclose(state.phid, phid, rtol=0, atol=1e-11, err_msg=f"step {k}")
        np.testing.assert_array_equal(np.c_[flags.endstop, flags.speed_limit], want)
        seen += np.any(want, axis=0)
    assert np.all(seen > 20), seen  # both limits acted, many times


def test_shapes_and_limits_off(params, rng):
    model = CkcmModel(params)
    phi = model.home_pose() + rng.uniform(-0.02, 0.02, (2, 3, 6))
    phid = rng.normal(size=(2, 3, 6)) * 0.1
    tau = rng.normal(size=(2, 3, 6)) * 100
    plant = Plant(model, np.inf, stroke=(0.0, np.inf))
    state, flags = plant.step(PlantState(phi, phid), tau, 2e-3, 4)
    assert state.phi.shape == state.phid.shape == (2, 3, 6)
    assert flags.endstop.shape == flags.speed_limit.shape == (2, 3, 4)
    assert not np.any(flags.endstop) and not np.any(flags.speed_limit)
    one, _ = plant.step(PlantState(phi[1, 2], phid[1, 2]), tau[1, 2], 2e-3, 4)
    np.testing.assert_array_equal(one.phi, state.phi[1, 2])
    plant.v_limit = 0.01
    assert plant.v_limit == 0.01
    _, flags = plant.step(PlantState(phi, phid), tau, 2e-3, 4)
    assert np.any(flags.speed_limit)
