"""The payload estimator on the product's model.

Forces of a known part along the excitation, the filter from no payload, consistency throughout,
the guards, and a release.

The measurement is synthesised from the physics the filter does not see: tau = J^-T (F_model + Y
pi), with the part's own Y checked against Euler-Lagrange in test_payload.py.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model import payload as pl
from ckcm_ros.model.excitation import excitation
from ckcm_ros.model.payload_estimator import (
    CONSISTENCY_FLOOR,
    EstimatorConfig,
    PayloadEstimator,
)

DT = 1e-3
#: the issue's test part: 10 kg at c = (0.05, 0.02, -0.03) m with a non-diagonal inertia
PART = pl.RigidPayload(10.0, (0.05, 0.02, -0.03), (0.09, 0.012, -0.008, 0.07, 0.01, 0.05))


@pytest.fixture(scope="module")
def model():
    return CkcmModel(CkcmParams(), link_model="point_mass", platform_inertia="body")


@pytest.fixture(scope="module")
def motion(model):
    """5 s of the excitation: phi, phid, phidd (N, 6), Y (N, 6, 10), J (N, 6, 6), H = J^-T Y."""
    exc = excitation(model, period=5.0)
    t = np.arange(0.0, 5.0, DT)
    phi, phid, phidd = exc.sample(t)
    Y = pl.regressor(phi, phid, phidd, np.asarray(model.params.g))
    J = model.jacobian(phi)
    H = np.linalg.solve(np.swapaxes(J, -1, -2), Y)
    return phi, phid, phidd, Y, J, H


def _run(est, H, pi, rng=None, noise=0.0, check=None):
    for k in range(len(H)):
        y = H[k] @ pi
        if noise:
            y = y + rng.normal(scale=noise, size=6)
        est.update(H[k], y, DT)
        if check is not None:
            check(est)
    return est


def _errors(est, truth: pl.RigidPayload):
    got = pl.RigidPayload.from_parameters(est.estimate)
    mass = abs(got.mass - truth.mass) / truth.mass
    com = float(np.linalg.norm(np.subtract(got.com, truth.com)))
    I_true = pl.inertia_matrix(truth.inertia)
    inertia = float(
        np.linalg.norm(pl.inertia_matrix(got.inertia) - I_true) / np.linalg.norm(I_true)
    )
    return mass, com, inertia


def test_excitation_stays_inside_the_limits(model):
    exc = excitation(model, period=5.0)
    t = np.linspace(0.0, 5.0, 5001)
    phi, phid, phidd = exc.sample(t)
    ld, ldd = model.actuator_rates(phi, phid, phidd)
    assert np.max(np.abs(ld)) <= model.params.v_max and np.max(np.abs(ldd)) <= model.params.a_max
    assert np.all(model.check_workspace(phi).ok)
    np.testing.assert_allclose(phid[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(phidd[[0, -1]], 0.0, atol=1e-10)
    # the rates are the derivatives of the positions (central differences)
    dphi = (exc.sample(t + 1e-6)[0] - exc.sample(t - 1e-6)[0]) / 2e-6
    np.testing.assert_allclose(dphi, phid, atol=1e-7)


def test_identifies_the_part_within_one_period(motion):
    """From no payload, with the forces in actuator space (the node's form: Y and J)."""
    _, _, _, Y, J, H = motion
    est = PayloadEstimator()
    consistent = []
    for k in range(len(H)):
        est.update(Y[k], H[k] @ PART.parameters(), DT, J=J[k])
        consistent.append(bool(pl.is_physical(est.estimate, tol=1e-9)))
    assert all(consistent)
    mass, com, inertia = _errors(est, PART)
    assert mass <= 0.01 and com <= 0.002 and inertia <= 0.10, (mass, com, inertia)
    assert np.isfinite(est.excitation()) and np.all(est.excited())


def test_with_force_noise(motion, rng):
    *_, H = motion
    est = _run(PayloadEstimator(EstimatorConfig(force_noise=1.0)), H, PART.parameters(), rng, 1.0)
    mass, _, _ = _errors(est, PART)
    assert mass <= 0.03
    # the reported uncertainty covers the error
    assert abs(est.estimate[0] - PART.mass) <= 4.0 * est.std[0]


def test_detects_a_release(motion):
    *_, H = motion
    est = _run(PayloadEstimator(), H, PART.parameters())
    assert est.changes == 0
    _run(est, H, pl.RigidPayload().parameters())
    assert est.changes >= 1
    assert abs(est.estimate[0]) <= 0.01 * PART.mass


def _strictly_rigid(pi) -> bool:
    """A rigid body with mass: M > 0, I_c positive definite, strict triangle inequalities."""
    body = pl.RigidPayload.from_parameters(pi)
    moments = np.linalg.eigvalsh(pl.inertia_matrix(body.inertia))  # ascending
    return body.mass > 0.0 and moments[0] > 0.0 and moments[0] + moments[1] > moments[2]


def test_guards(motion):
    *_, H = motion
    est = PayloadEstimator()
    assert _strictly_rigid(est.estimate)  # from no payload: the floor's tiny body
    assert est.estimate[0] <= 1e-6
    before = est.estimate.copy()
    assert est.update(H[100], np.full(6, np.nan), DT).reason == "not_finite"
    assert est.update(np.zeros((6, 10)), np.zeros(6), DT).reason == "not_informative"
    np.testing.assert_array_equal(est.estimate, before)
    # one huge residual moves each scaled parameter by at most max_step
    cfg = est.config
    est.update(H[2000], np.full(6, 1e9), DT)
    assert np.max(np.abs((est.unconstrained - before) / cfg.scale())) <= cfg.max_step * (1 + 1e-9)
    assert pl.is_physical(est.estimate, tol=1e-9) and _strictly_rigid(est.estimate)
    np.testing.assert_allclose(
        est.estimate, pl.project_physical(est.unconstrained, CONSISTENCY_FLOOR)
    )
    est.reset(PART.parameters())
    np.testing.assert_allclose(est.estimate, PART.parameters(), rtol=1e-12)
    with pytest.raises(ValueError, match="force_noise"):
        EstimatorConfig(force_noise=0.0)
