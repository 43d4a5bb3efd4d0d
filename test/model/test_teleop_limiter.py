"""The teleop limiter and workspace clamp (pure numpy): limits hold, motion is continuous, stops are smooth."""
import numpy as np

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.teleop import MotionLimiter, MotionState, clamp_to_workspace, stopping_speed

DT = 1e-3


def _run(lim, state, targets):
    out = []
    for target in targets:
        state = lim.step(state, target, DT)
        out.append(state)
        state = state.advance(DT)
    return out, state


def test_stopping_speed_lands_exactly():
    a, d = 2.0, 0.0137
    v = stopping_speed(d, a, DT)
    travelled, speed = 0.0, v
    while speed > 1e-12:
        travelled += speed * DT
        speed = max(0.0, speed - a * DT)
    assert abs(travelled - d) < a * DT * DT          # within one step's worth of braking


def test_limits_respected_and_target_reached():
    model = CkcmModel()
    lim = MotionLimiter(model, v_lim=0.15, a_lim=1.8)
    start = MotionState.at_rest(model.home_pose())
    target = model.home_pose() + np.array([0.04, -0.03, 0.02, 0.05, -0.04, 0.1])
    states, final = _run(lim, start, [target] * 3000)
    ldot = np.array([model.jacobian(s.phi) @ s.phid for s in states])
    lacc = np.array([model.jacobian(s.phi) @ s.phidd for s in states])
    assert np.max(np.abs(ldot)) <= 0.15 * (1 + 1e-3)      # J is evaluated once per step: first order
    assert np.max(np.abs(lacc)) <= 1.8 * (1 + 1e-9)
    assert np.max(np.abs(ldot)) > 0.1                 # it actually cruised near the limit
    assert np.allclose(final.phi, target, atol=1e-9) and np.allclose(final.phid, 0.0, atol=1e-9)


def test_brake_from_motion_is_continuous():
    """No target (stale stream / hold): the velocity decays at bounded deceleration, never steps."""
    model = CkcmModel()
    lim = MotionLimiter(model, v_lim=0.15, a_lim=1.8)
    moving = MotionState(model.home_pose(), np.array([0.1, 0.05, 0, 0, 0, 0.1]), np.zeros(6))
    states, final = _run(lim, moving, [None] * 500)
    v = np.array([s.phid for s in states])
    dv = np.abs(np.diff(v, axis=0))
    J = model.jacobian(model.home_pose())
    assert np.max(np.abs(np.diff(v, axis=0) @ J.T)) <= 1.8 * DT * 1.05
    assert np.allclose(final.phid, 0.0, atol=1e-12)
    assert dv.max() < 0.01


def test_clamp_stays_inside_and_on_the_segment():
    model = CkcmModel()
    current = model.home_pose()
    outside = current + np.array([0.0, 0.0, 2.0, 0, 0, 0])
    assert not bool(model.check_workspace(outside).ok)
    clamped, was = clamp_to_workspace(model, current, outside)
    assert was and bool(model.check_workspace(clamped).ok)
    direction = (clamped - current) / np.linalg.norm(clamped - current)
    assert np.allclose(direction, (outside - current) / np.linalg.norm(outside - current))
    # just beyond the clamped point the workspace ends
    beyond = clamped + 1e-3 * (outside - current)
    assert not bool(model.check_workspace(beyond).ok)
    inside = current + np.array([0.01, 0, 0, 0, 0, 0])
    assert clamp_to_workspace(model, current, inside) == (inside, False) or \
        np.array_equal(clamp_to_workspace(model, current, inside)[0], inside)
