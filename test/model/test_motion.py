"""Jerk-limited motion generation (model.motion, model.teleop).

Limits through J, straight time-optimal moves, moving-target following without overshoot, braking,
the master estimate.

Actuator speeds, accelerations and jerks are checked from the actuator lengths of inverse
kinematics (eqs 9-11) differentiated numerically, not through the Jacobian the limits were derived
with.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model.motion import JerkLimitedMove, Limits, MotionState, pose_error
from ckcm_ros.model.teleop import (
    MasterEstimate,
    TeleopFollower,
    box_limits,
    pose_weights,
)

MODEL = CkcmModel()
P = MODEL.params
LIMITS = Limits(0.9 * P.v_max, 0.9 * P.a_max, 0.9 * P.j_max)
HOME = MODEL.home_pose()
DT = 1e-3


def length_rates(phi: np.ndarray, dt: float):
    """Actuator speed, acceleration and jerk by finite differences.

    Of the IK lengths of poses every dt.
    """
    lengths = MODEL.inverse_kinematics(phi)
    v = np.diff(lengths, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return np.abs(v).max(), np.abs(a).max(), np.abs(j).max()


def test_pose_error_wraps_angles():
    a = np.array([0, 0, 0, np.pi - 0.01, 0.0, -np.pi + 0.02])
    b = np.array([0, 0, 0, -np.pi + 0.01, 0.0, np.pi - 0.02])
    assert np.allclose(pose_error(a, b), [0, 0, 0, -0.02, 0, 0.04])
    assert np.allclose(pose_error(b, a), [0, 0, 0, 0.02, 0, -0.04])


W = pose_weights(MODEL)
FLOOR = 0.05


def test_box_limits_bound_every_actuator_and_are_tight():
    rng = np.random.default_rng(3)
    for _ in range(20):
        phi = HOME + rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.1, 0.1, 0.1])
        J = MODEL.jacobian(phi)
        directions = rng.normal(size=(3, 6))
        (box,) = box_limits(J, np.array([0.15]), W, directions, FLOOR)
        corners = rng.choice([-1.0, 1.0], (500, 6)) * box
        inside = rng.uniform(-1, 1, (500, 6)) * box
        assert np.abs(corners @ J.T).max() <= 0.15 * (1 + 1e-12)
        assert np.abs(inside @ J.T).max() <= 0.15 * (1 + 1e-12)
        worst = np.sign(J[np.argmax(np.abs(J) @ box)]) * box  # the corner that attains it
        assert np.abs(J @ worst).max() == pytest.approx(0.15)
        speed, accel = box_limits(J, np.array([0.15, 1.5]), W, directions, FLOOR)
        assert np.allclose(accel, 10.0 * speed)  # one shape, scaled per limit
    for row in range(6):  # a NaN in any row of J gives no box at all
        bad = J.copy()
        bad[row, 5 - row] = np.nan
        assert np.isnan(box_limits(bad, np.array([0.15, 1.0]), W, directions, FLOOR)).all()


def _shape(directions):
    """The box's shape in weighted coordinates, summing to 1 (the box is c shape for some c)."""
    (box,) = box_limits(MODEL.jacobian(HOME), np.array([1.0]), W, np.array(directions), FLOOR)
    return box * W / np.sum(box * W)


def test_box_shape_gives_the_moving_coordinates_the_budget_and_every_one_its_floor():
    assert np.allclose(_shape(np.zeros((2, 6))), 1 / 6)  # at rest: every coordinate alike
    d = np.array([0.02, -0.01, 0.0, 0.0, 0.3, 0.0])
    dw = np.abs(d) * W
    expected = FLOOR + dw / dw.max()  # the largest weighted one gets 1, every one the floor
    assert np.allclose(_shape([d]), expected / expected.sum())
    for scale in (1e-6, -3.0):  # only the direction counts, not its length or sign
        assert np.allclose(_shape([scale * d]), _shape([d]))
    for bad in (np.nan, np.inf):  # a non-finite direction adds nothing
        assert np.array_equal(_shape([d, np.full(6, bad)]), _shape([d]))
    both = expected + np.eye(6)[2]
    assert np.allclose(_shape([d, np.eye(6)[2]]), both / both.sum())


@pytest.mark.parametrize(
    "delta",
    [
        [0.04, -0.03, 0.02, 0.05, -0.04, 0.1],
        [0.0, 0.0, 0.08, 0.0, 0.0, 0.0],
        [0.002, 0.0, 0.0, 0.0, 0.0, 0.0],  # short: jerk-limited only
    ],
)
def test_straight_move_within_limits_time_optimal_and_straight(delta):
    goal = HOME + np.array(delta)
    move = JerkLimitedMove(MODEL, HOME, goal, LIMITS)
    t = np.arange(0.0, move.duration + DT / 2, DT / 4)
    phi, phid, phidd = (np.array(x) for x in zip(*(move.sample(ti) for ti in t), strict=True))
    assert np.allclose(phi[0], HOME) and np.allclose(phi[-1], goal, atol=1e-12)
    assert np.allclose(phid[[0, -1]], 0.0, atol=1e-12) and np.allclose(
        phidd[[0, -1]], 0.0, atol=1e-9
    )
    s = (phi - HOME) @ np.array(delta) / np.dot(delta, delta)  # on the straight segment
    assert np.allclose(phi, HOME + s[:, None] * np.array(delta), atol=1e-12)
    assert np.all(np.diff(s) >= -1e-12)  # never back
    v, a, j = length_rates(phi, DT / 4)
    assert v <= LIMITS.v * (1 + 1e-3) and a <= LIMITS.a * (1 + 5e-3) and j <= LIMITS.j * (1 + 2e-2)
    assert max(v / LIMITS.v, a / LIMITS.a, j / LIMITS.j) > 0.97  # one limit is attained


def test_move_across_pi_takes_the_short_way():
    start = HOME.copy()
    start[3] = np.pi - 0.01
    goal = HOME.copy()
    goal[3] = -np.pi + 0.01
    move = JerkLimitedMove(MODEL, start, goal, LIMITS)
    assert np.allclose(move.delta, [0, 0, 0, 0.02, 0, 0])
    assert move.duration < 1.0


def follow(follower, state, target_fn, steps, velocity_fn=None):
    """Lockstep following: re-plan every step towards target_fn(t) moving at velocity_fn(t)."""
    out = [state]
    for k in range(steps):
        t = k * DT
        v = np.zeros(6) if velocity_fn is None else velocity_fn(t)
        motion = follower.follow(state, target_fn(t), v)
        state = MotionState(*motion.sample(DT))
        out.append(state)
    return out


def test_step_target_no_overshoot_limits_respected():
    follower = TeleopFollower(MODEL, LIMITS)
    goal = HOME + np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])
    states = follow(follower, MotionState.at_rest(HOME), lambda t: goal, 1500)
    x = np.array([s.phi[0] for s in states]) - HOME[0]
    assert x.max() <= 0.03 + 1e-9  # never beyond the target
    assert np.allclose(states[-1].phi, goal, atol=1e-9) and states[-1].is_at_rest(1e-9)
    v, a, j = length_rates(np.array([s.phi for s in states]), DT)
    assert v <= LIMITS.v * 1.01 and a <= LIMITS.a * 1.01 and j <= LIMITS.j * 1.05


def test_moving_target_is_caught_without_passing_it():
    """A target moving at constant velocity from 2 cm ahead.

    The follower closes the gap and then moves with it (velocity equal, error zero), and never gets
    ahead of it.
    """
    follower = TeleopFollower(MODEL, LIMITS)
    vel = np.array([0.02, -0.01, 0.0, 0.0, 0.0, 0.02])
    start = HOME - np.array([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
    states = follow(
        follower, MotionState.at_rest(start), lambda t: HOME + vel * t, 1500, lambda t: vel
    )
    ahead = [(s.phi[0] - (HOME[0] + vel[0] * k * DT)) for k, s in enumerate(states)]
    assert max(ahead) <= 1e-9
    assert abs(ahead[-1]) < 1e-9 and np.allclose(states[-1].phid, vel, atol=1e-9)


def test_stop_from_full_speed_is_continuous_and_bounded():
    follower = TeleopFollower(MODEL, LIMITS)
    state = MotionState.at_rest(HOME)
    goal = HOME + np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    states = follow(follower, state, lambda t: goal, 300)  # accelerate ...
    moving = states[-1]
    assert np.abs(MODEL.actuator_velocities(moving.phi, moving.phid)).max() > 0.5 * LIMITS.v
    stop = follower.stop(moving)  # ... then stop
    assert np.allclose(
        np.concatenate(stop.sample(0.0)), np.concatenate([moving.phi, moving.phid, moving.phidd])
    )  # continuous in p, v, a
    t = np.arange(0.0, stop.duration + 0.01, DT)
    phi = np.array([stop.sample(ti)[0] for ti in t])
    end = MotionState(*stop.sample(stop.duration))
    assert end.is_at_rest(1e-12)
    v, a, j = length_rates(np.concatenate([[s.phi for s in states[-4:]], phi[1:]]), DT)
    assert a <= LIMITS.a * 1.01 and j <= LIMITS.j * 1.05


def test_master_estimate_velocity_through_jitter_drops_and_pi():
    rng = np.random.default_rng(5)
    est = MasterEstimate(pose_weights(MODEL), window=0.02)
    vel = np.array([0.03, 0.0, -0.01, 0.5, 0.0, 0.0])
    p0 = HOME.copy()
    p0[3] = np.pi - 0.05  # crosses alpha = pi
    t = 0
    for k in range(200):
        t = k * 1_000_000 + int(rng.uniform(0, 1e6))
        if rng.uniform() < 0.01:
            continue
        p = p0 + vel * t * 1e-9
        p[3:] -= 2 * np.pi * np.round(p[3:] / (2 * np.pi))  # as a message would carry it
        est.add(t, p)
    target, v = est.target(t + 500_000)
    assert np.allclose(v, vel, atol=1e-9)
    assert np.allclose(pose_error(target, p0 + vel * (t + 500_000) * 1e-9), 0.0, atol=1e-12)


@pytest.mark.parametrize("window, period_ns", [(0.02, 1_000_000), (0.5, 1_000_000), (0.02, 7e6)])
def test_master_estimate_velocity_is_the_least_squares_slope_of_the_window(window, period_ns):
    """Against numpy's polyfit over the samples of the window, as stamps come and go.

    A 0.5 s window holds 500 samples: the estimate's buffers grow; the others move along them.
    """
    rng = np.random.default_rng(11)
    weights = pose_weights(MODEL)
    est = MasterEstimate(weights, window=window, jump=1.0)
    kept: list[tuple[int, np.ndarray]] = []
    t = 10**9
    for k in range(1500):
        t += int(period_ns * rng.uniform(0.5, 1.5))
        p = (
            HOME
            + 0.01 * rng.normal(size=6) * 1e-3
            + np.r_[0.02, -0.01, 0.0, 0.1, 0.0, 0.2] * t * 1e-9
        )
        est.add(t, p)
        kept = [(s, q) for s, q in kept if s >= t - int(round(window * 1e9))] + [(t, p)]
        if len(kept) >= 3 and (k % 97 == 0 or k > 1490):
            ts = np.array([s for s, _ in kept], dtype=float) * 1e-9
            ps = np.array([q for _, q in kept])
            slope = np.polyfit(ts - ts[-1], ps, 1)[0]
            np.testing.assert_allclose(est.velocity(), slope, rtol=1e-6, atol=1e-9)
            assert [s for s, _ in est.samples()] == [s for s, _ in kept]
            np.testing.assert_allclose(est.latest[1], p, rtol=0, atol=1e-15)


def test_master_estimate_jump_is_the_largest_weighted_distance_from_the_line():
    weights = pose_weights(MODEL)
    for k in range(6):
        for scale, moving in ((0.99, True), (1.01, False)):
            est = MasterEstimate(weights, window=0.02, jump=5e-4)
            for i in range(21):
                p = HOME + np.r_[0.01, 0, 0, 0, 0, 0] * i * 1e-3
                if i == 10:  # one sample off its line by d: the fitted line moves by d / 21 there
                    p = p.copy()
                    p[k] += scale * 5e-4 / weights[k] / (1.0 - 1.0 / 21.0)
                est.add(10**9 + i * 1_000_000, p)
            assert (np.abs(est.velocity()[0]) > 0) == moving, (k, scale)


def test_master_estimate_step_gives_zero_velocity():
    est = MasterEstimate(pose_weights(MODEL), window=0.02)
    for k in range(40):
        est.add(k * 4_000_000, HOME + (np.array([0.03, 0, 0, 0, 0, 0]) if k >= 20 else 0.0))
        assert np.allclose(est.velocity(), 0.0)


def test_infeasible_input_is_a_value_error_and_the_follower_brakes_instead():
    follower = TeleopFollower(MODEL, LIMITS)
    state = MotionState(HOME, np.array([0.05, 0, 0, 0, 0, 0]), np.zeros(6))
    v, a, j = follower.box(state, state.phid)
    with pytest.raises(ValueError):  # a target velocity beyond the limit: Ruckig refuses it
        follower.planner.move(state, HOME, 2 * v, v, a, j)
    motion = follower.follow(state, HOME + np.nan, np.zeros(6))  # no plan: a stop, not a crash
    end = MotionState(*motion.sample(motion.duration))
    assert end.is_at_rest(1e-12) and np.all(np.isfinite(end.phi))


def test_a_move_of_rounding_size_is_no_move():
    move = JerkLimitedMove(MODEL, HOME, HOME + 1e-17, LIMITS)
    assert move.duration == 0.0 and np.allclose(move.sample(0.5)[0], HOME)
