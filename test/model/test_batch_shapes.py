"""Batch shapes.

Every function takes (), (N,) and (N, K) leading dims, and a single pose equals its batch row.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, geometry

from .model_states import random_poses, random_rates

LEADING = [(), (5,), (2, 3)]


@pytest.fixture
def states(params, rng):
    """phi, phid, phidd, tau of shape (2, 3, 6), all valid."""
    model = CkcmModel(params)
    phi = random_poses(model, rng, 6).reshape(2, 3, 6)
    phid = random_rates(rng, 6, 0.2, 0.6).reshape(2, 3, 6)
    phidd = random_rates(rng, 6, 1.0, 3.0).reshape(2, 3, 6)
    tau = rng.normal(size=(2, 3, 6)) * 100.0
    return phi, phid, phidd, tau


def _cut(x, lead):
    """An array with leading dims ``lead`` taken from a (2, 3, ...) array."""
    flat = x.reshape((6,) + x.shape[2:])
    if lead == ():
        return flat[0]
    return flat[: int(np.prod(lead))].reshape(lead + x.shape[2:])


def _first(x, lead):
    return x if lead == () else x.reshape((-1,) + x.shape[len(lead) :])[0]


def _model_functions(model):
    """Name -> (callable, arguments, trailing output shape).

    The arguments are those used from (phi, phid, phidd, tau, lengths).
    """
    split = lambda f: lambda *a: f(*a).total  # noqa: E731
    return {
        "inverse_kinematics": (model.inverse_kinematics, "p", (6,)),
        "jacobian": (model.jacobian, "p", (6, 6)),
        "link_angles": (model.link_angles, "p", (6,)),
        "link_angle_jacobian": (model.link_angle_jacobian, "p", (6, 6)),
        "forward_kinematics": (model.forward_kinematics, "l", (6,)),
        "mass_matrix": (model.mass_matrix, "p", (6, 6)),
        "velocity_term": (model.velocity_term, "pv", (6,)),
        "gravity_term": (model.gravity_term, "p", (6,)),
        "cartesian_forces": (split(model.cartesian_forces), "pva", (6,)),
        "actuator_forces": (split(model.actuator_forces), "pva", (6,)),
        "forward_dynamics": (model.forward_dynamics, "pvt", (6,)),
        "kinetic_energy": (model.kinetic_energy, "pv", ()),
        "potential_energy": (model.potential_energy, "p", ()),
        "actuator_velocities": (model.actuator_velocities, "pv", (6,)),
        "actuator_accelerations": (model.actuator_accelerations, "pva", (6,)),
    }


@pytest.mark.parametrize("lead", LEADING, ids=str)
def test_model_functions_batch(model, states, lead):
    phi, phid, phidd, tau = states
    lengths = model.inverse_kinematics(phi)
    source = {"p": phi, "v": phid, "a": phidd, "t": tau, "l": lengths}
    for name, (fn, argkeys, tail) in _model_functions(model).items():
        args = [_cut(source[k], lead) for k in argkeys]
        out = np.asarray(fn(*args))
        assert out.shape == lead + tail, name
        assert out.dtype == np.float64, name
        single = np.asarray(fn(*[_first(a, lead) for a in args]))
        np.testing.assert_allclose(_first(out, lead), single, rtol=1e-12, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("lead", LEADING, ids=str)
def test_fk_full_output_and_workspace_batch(model, states, lead):
    phi = _cut(states[0], lead)
    res = model.forward_kinematics(model.inverse_kinematics(phi), full_output=True)
    assert res.pose.shape == lead + (6,)
    for field in (res.converged, res.iterations, res.residual):
        assert np.shape(field) == lead
    rep = model.check_workspace(phi)
    for field in (rep.ok, rep.stroke, rep.joint_angle, rep.singular, rep.cond):
        assert np.shape(field) == lead
    # a guess of one pose broadcasts over a batch of lengths
    res2 = model.forward_kinematics(
        model.inverse_kinematics(phi), guess=model.home_pose(), full_output=True
    )
    assert res2.pose.shape == lead + (6,) and np.all(res2.converged)
    np.testing.assert_allclose(res2.pose, phi, atol=1e-10)


def test_force_split_fields_have_one_shape(model, states):
    phi, phid, phidd, _ = states
    for split in (
        model.cartesian_forces(phi, phid, phidd),
        model.actuator_forces(phi, phid, phidd),
        model.actuator_forces(phi, phid, phidd, simplified=True),
    ):
        for name in ("inertial", "velocity", "gravity", "total"):
            assert getattr(split, name).shape == (2, 3, 6), name


@pytest.mark.parametrize("lead", LEADING, ids=str)
def test_geometry_helpers_batch(rng, lead):
    eta = rng.uniform(-1.0, 1.0, lead + (3,))
    etad, etadd = rng.normal(size=lead + (3,)), rng.normal(size=lead + (3,))
    cases = {
        "rotation_zyx": (geometry.rotation_zyx, (eta,), (3, 3)),
        "quaternion_from_euler": (geometry.quaternion_from_euler, (eta,), (4,)),
        "omega_from_euler_rates": (geometry.omega_from_euler_rates, (eta, etad), (3,)),
        "euler_rates_from_omega": (geometry.euler_rates_from_omega, (eta, etad), (3,)),
        "angular_accel_from_euler": (geometry.angular_accel_from_euler, (eta, etad, etadd), (3,)),
        "euler_accel_from_angular": (geometry.euler_accel_from_angular, (eta, etad, etadd), (3,)),
    }
    for name, (fn, args, tail) in cases.items():
        out = fn(*args)
        assert out.shape == lead + tail, name
        np.testing.assert_allclose(
            _first(out, lead),
            fn(*[_first(a, lead) for a in args]),
            rtol=1e-13,
            atol=1e-15,
            err_msg=name,
        )
    q = geometry.quaternion_from_euler(eta)
    assert geometry.euler_from_quaternion(q).shape == lead + (3,)
