"""`model.controller`: the control law of inverse_dynamics_node, tested against physics.

* the gain bound against the spectral radius of the sampled loop (integrated exactly, not the
closed
  form of the docstring);
* computed torque closing the loop on the RK4 plant (`Plant`): the error decays;
* the braking setpoint: no velocity jump at its start, the fastest actuator decelerates at a_max
  (finite differences of the leg lengths), at rest at the end;
* the setpoint buffer: exact constant-acceleration extrapolation, waiting while a setpoint is due;
* an assembly-mode change of the forward kinematics is refused by `pose_jump`;
* a measured pose the machine cannot take (a universal joint beyond its limit, a length beyond
  its stroke by more than a sensor's error, the mirror assembly mode) is refused by
  `outside_workspace`, judged on the reference geometry.
"""

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel
from ckcm_ros.model import controller as law
from ckcm_ros.model.plant import Plant, PlantState

from .reference import joint_angles, lengths_eq11


def _sampled_loop_radius(kp: float, kd: float, h: float) -> float:
    """Spectral radius of one period of e'' = u, u = -kp e - kd e' held over h.

    The period map is built column by column by integrating the double integrator exactly from unit
    initial states.
    """
    cols = []
    for e, v in ((1.0, 0.0), (0.0, 1.0)):
        u = -kp * e - kd * v
        cols.append((e + v * h + 0.5 * u * h * h, v + u * h))
    return float(max(abs(np.linalg.eigvals(np.array(cols).T))))


@pytest.mark.parametrize("h", [1e-3, 2e-4, 1e-2])
def test_gain_bound_is_the_stability_limit(h):
    kd_lim = 2.0 / h
    for kd in (0.1 * kd_lim, 0.5 * kd_lim, 0.9 * kd_lim):
        kp_lim = 2.0 * kd / h
        assert law.stable_gains(0.99 * kp_lim, kd, h) is None
        assert _sampled_loop_radius(0.99 * kp_lim, kd, h) < 1.0
        assert law.stable_gains(1.01 * kp_lim, kd, h) is not None
        assert _sampled_loop_radius(1.01 * kp_lim, kd, h) > 1.0
    assert law.stable_gains(1.0, 1.01 * kd_lim, h) is not None
    assert _sampled_loop_radius(1.0, 1.01 * kd_lim, h) > 1.0
    assert law.stable_gains(3600.0, 120.0, 1e-3, law.STABILITY_MARGIN) is None  # the defaults
    assert "kp" in law.stable_gains(1e7, 120.0, 1e-3, law.STABILITY_MARGIN)  # issue 9's 1e7


@pytest.fixture
def model():
    return CkcmModel()


def _measure(model, t, state):
    return law.Measured(t, model.inverse_kinematics(state.phi), state.phi, state.phid)


def test_computed_torque_closes_the_loop_on_the_plant(model):
    """Computed torque brings the error from 1 mm and 10 mrad below 1 um.

    From 1 mm and 10 mrad off a resting setpoint, 0.3 s of computed torque on the RK4 plant brings
    the error below 1 um; without feedback it does not move towards the setpoint.
    """
    dt, gains = 1e-3, law.Gains.of(3600.0, 120.0, 3600.0, 120.0)
    target = law.Setpoint.at_rest(model.home_pose())
    plant = Plant(model, v_limit=np.inf)
    for feedback in (True, False):
        state = PlantState(model.home_pose() + np.array([1e-3, 0, 0, 0, 0.01, 0]), np.zeros(6))
        for k in range(300):
            cmd = law.computed_torque(
                model,
                _measure(model, k, state),
                target,
                gains,
                period_ns=1_000_000,
                feedback=feedback,
            )
            state, _ = plant.step(state, cmd.tau, dt)
        err = float(np.max(np.abs(state.phi - target.phi)))
        assert (err < 1e-6) if feedback else (err > 1e-4)


def test_zero_error_command_is_the_feedforward(model):
    phi = model.home_pose() + np.array([0.01, 0.0, 0.02, 0.0, 0.05, 0.0])
    sp = law.Setpoint(phi, np.array([0.01, 0, 0, 0, 0, 0.02]), np.array([0.1, 0, 0, 0, 0, 0]))
    cmd = law.computed_torque(
        model,
        law.Measured(0, model.inverse_kinematics(phi), phi, sp.phid),
        sp,
        law.Gains.of(3600.0, 120.0, 3600.0, 120.0),
        midpoint=False,
    )
    assert np.allclose(cmd.tau, cmd.terms.total, rtol=1e-12, atol=1e-9)
    assert np.allclose(cmd.length, model.inverse_kinematics(phi))


@pytest.mark.parametrize("speed", [0.3, 0.05])
def test_brake_is_jerk_limited_and_time_optimal(model, speed):
    """The stop measured on the IK lengths (finite differences at 0.1 ms).

    Neither the rate nor the acceleration steps (it starts at the start's, Jdot phid); the
    fastest actuator's jerk stays within j_max and its deceleration within a_max, reaching it on a
    stop long enough (L > a_max^2 / j_max: then T = L / a_max + a_max / j_max) and peaking at
    sqrt(L j_max) on a short one (T = 2 sqrt(L / j_max)), L the fastest actuator's speed at the
    start.
    """
    p = model.params
    start = law.Setpoint(
        model.home_pose(), speed * np.array([1.0, -0.5, 0.3, 0.0, 1.0, 0.0]), np.zeros(6)
    )
    brake = law.Brake.of(model, start, p.a_max, p.j_max)
    top = np.abs(model.actuator_velocities(start.phi, start.phid)).max()
    h = 1e-4
    s = np.arange(0.0, brake.duration + 5 * h, h)
    lengths = np.array([model.inverse_kinematics(brake.sample(x).phi) for x in s])
    rate = np.diff(lengths, axis=0) / h
    acc = np.diff(rate, axis=0) / h
    jerk = np.diff(acc, axis=0) / h
    ldot0 = model.actuator_velocities(start.phi, start.phid)
    assert np.abs(rate[0] - ldot0).max() < 1e-3 * top  # no rate step
    lddot0 = model.actuator_rates(start.phi, start.phid, start.phidd)[1]  # Jdot phid
    assert np.abs(acc[0] - lddot0).max() < 2 * h * p.j_max  # no acceleration (force) step
    assert np.abs(jerk).max() <= 1.03 * p.j_max, np.abs(jerk).max() / p.j_max
    assert np.abs(rate[-1]).max() < 1e-9  # at rest
    if top > p.a_max**2 / p.j_max:
        assert np.abs(acc).max() == pytest.approx(p.a_max, rel=0.03)
        assert brake.duration == pytest.approx(top / p.a_max + p.a_max / p.j_max, rel=1e-12)
    else:
        peak = np.sqrt(top * p.j_max)
        assert peak < p.a_max and np.abs(acc).max() == pytest.approx(peak, rel=0.03)
        assert brake.duration == pytest.approx(2 * np.sqrt(top / p.j_max), rel=1e-12)
    end = brake.sample(brake.duration + 1.0)
    assert not np.any(end.phid) and not np.any(end.phidd)
    assert np.abs(model.inverse_kinematics(end.phi) - lengths[-1]).max() < 1e-12


def test_buffer_extrapolates_waits_and_brakes(model):
    buf = law.SetpointBuffer(model, model.params.a_max)
    sp = law.Setpoint(model.home_pose(), np.full(6, 0.01), np.full(6, 0.2))
    ms = 1_000_000
    assert buf.add(0, sp) and buf.add(ms, sp.extrapolate(1e-3)) and buf.period_ns == ms
    assert buf.lookup(ms, 100 * ms).setpoint is not None
    assert buf.lookup(2 * ms, 100 * ms).setpoint is None  # due: wait for it
    got = buf.lookup(2 * ms, 100 * ms, wait=False).setpoint
    want = sp.extrapolate(2e-3)
    assert np.allclose(got.phi, want.phi, atol=1e-15) and np.allclose(got.phid, want.phid)
    stale = buf.lookup(ms + 101 * ms, 100 * ms, wait=False)
    assert stale.stale and np.all(np.abs(stale.setpoint.phid) < np.abs(sp.extrapolate(0.101).phid))
    later = buf.lookup(ms + 10_000 * ms, 100 * ms, wait=False)
    assert later.stale and not np.any(later.setpoint.phid)  # braked to rest
    assert not buf.add(0, sp) and len(buf.setpoints) == 1  # back in time: restarted


def test_pose_jump_refuses_another_assembly_mode(model):
    """FK from a far guess lands on another branch (the mirror above the base).

    The step from the previous pose to it is refused, a real plant step is not.
    """
    phi0 = model.home_pose()
    lengths = model.inverse_kinematics(phi0)
    mirror = phi0.copy()
    mirror[2] = -phi0[2]  # the same lengths above the base platform
    assert np.allclose(model.inverse_kinematics(mirror), lengths, atol=1e-9)
    ms = model.measured_state(lengths, np.zeros(6), mirror)
    # FK itself refuses the mirror (outside the workspace); the step test refuses it as well
    assert not bool(ms.converged) and not bool(ms.in_workspace)
    assert abs(float(ms.pose[2]) - mirror[2]) < 1e-9
    zero = np.zeros(6)
    assert "pose stepped" in law.pose_jump(phi0, zero, ms.pose, zero, 1e-3, 1e-3, 20.0)
    plant = Plant(model, v_limit=np.inf)
    hold = model.actuator_forces(phi0, zero, zero).total
    state, _ = plant.step(PlantState(phi0, np.array([0.1, 0, 0, 0, 0, 0.1])), hold * 1.5, 1e-3)
    assert (
        law.pose_jump(
            phi0, np.array([0.1, 0, 0, 0, 0, 0.1]), state.phi, state.phid, 1e-3, 1e-3, 20.0
        )
        is None
    )


def _accelerating(model, a: float, v_top: float):
    """Setpoint at time x [s] of a move along base x from home: a [m/s^2] up to v_top [m/s]."""
    t_top = v_top / a

    def at(x: float) -> law.Setpoint:
        ta = min(x, t_top)
        phi = model.home_pose().copy()
        phi[0] += 0.5 * a * ta * ta + v_top * max(0.0, x - t_top)
        acc = a if x < t_top else 0.0
        return law.Setpoint(
            phi, np.array([a * ta, 0, 0, 0, 0, 0.0]), np.array([acc, 0, 0, 0, 0, 0.0])
        )

    return at


def test_extrapolation_ends_the_acceleration_at_the_jerk_limit(model):
    """A silent stream: the last setpoint's acceleration for its period, then down at j_max.

    Measured on the actuator lengths (inverse kinematics of the answers, finite differences):
    the jerk stays within j_max, so no answer steps the acceleration (and with it the commanded
    force) by more than j_max x 1 ms; the acceleration ends, and the fastest leg's speed gains at
    most lddot p + lddot^2 / (2 j_max) on the last setpoint's. Ending it at once (as before)
    stepped the acceleration from 1.8 m/s^2 to 0 in one period; carried on, the 0.3 s gap would
    add 0.54 m/s.
    """
    p = model.params
    at = _accelerating(model, 1.8, 0.15)
    buf = law.SetpointBuffer(model, p.a_max)
    ms = 1_000_000
    for k in range(10):
        assert buf.add(k * ms, at(k * 1e-3))
    found = [buf.lookup(t, 1000 * ms, wait=False).setpoint for t in range(9 * ms, 309 * ms, ms)]
    lengths = np.array([model.inverse_kinematics(sp.phi) for sp in found])
    rates = np.diff(lengths, axis=0) / 1e-3
    acc = np.diff(rates, axis=0) / 1e-3
    jerk = np.diff(acc, axis=0) / 1e-3
    assert np.abs(jerk).max() <= 1.05 * p.j_max, np.abs(jerk).max() / p.j_max
    last = at(9e-3)
    ldot, lddot = model.actuator_rates(last.phi, last.phid, last.phidd)
    assert np.abs(lddot).max() > 1.0  # a move at 1.8 m/s^2 along base x
    assert np.abs(acc[0] - lddot).max() < 0.05  # it starts at the setpoint's acceleration
    coasting = model.actuator_rates(found[-1].phi, found[-1].phid, np.zeros(6))[1]  # Jdot phid
    assert np.abs(acc[-50:] - coasting).max() < 1e-3  # and ends it: constant pose rates
    # the fastest leg's acceleration sets the ramp (tau = 65 ms): just after it, at 89 ms
    top = np.abs(lddot).max()
    bound = np.abs(ldot).max() + top * 1e-3 + top**2 / (2 * p.j_max)
    assert np.abs(rates[80]).max() <= 1.02 * bound, (np.abs(rates[80]).max(), bound)


def test_a_stream_that_resumes_after_a_gap_keeps_its_period(model):
    """A 1 kHz stream that stalls for 50 ms, sends one more (accelerating) setpoint and stops.

    The gap is not the stream's period: the extrapolation from that last setpoint accelerates for
    1 ms and then ends its acceleration at j_max, and the actuator rates of what follows
    (extrapolation, then the brake) stay within the last setpoint's plus lddot x 1 ms +
    lddot^2 / (2 j_max), measured on the lengths themselves. With the gap as the period they
    would gain another 59 ms of lddot (0.08 m/s).
    """
    buf = law.SetpointBuffer(model, model.params.a_max)
    ms = 1_000_000
    a = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    start = law.Setpoint(model.home_pose(), np.zeros(6), a)
    for k in range(10):
        assert buf.add(k * ms, start.extrapolate(k * 1e-3))
    last = start.extrapolate(0.059)
    assert buf.add(59 * ms, last)
    assert buf.period_ns == ms
    found = [buf.lookup(t, 100 * ms, wait=False).setpoint for t in range(59 * ms, 459 * ms, ms)]
    lengths = np.array([model.inverse_kinematics(sp.phi) for sp in found])
    rates = np.abs(np.diff(lengths, axis=0)) / 1e-3
    ldot, lddot = model.actuator_rates(last.phi, last.phid, last.phidd)
    top = np.abs(lddot).max()
    bound = np.abs(ldot).max() + top * 1e-3 + top**2 / (2 * model.params.j_max)
    assert rates.max() <= bound * 1.01, (rates.max(), bound)
    assert rates[-1].max() < 1e-9  # braked to rest


def test_a_stream_that_resumes_after_a_stall_is_blended_in_without_a_jump(model):
    """The stream stalls for 60 ms while the buffer answers each 1 ms step, then catches up.

    The move accelerates at 1.8 m/s^2 (0.9 a_max) to 0.15 m/s; the answers through the stall end
    the acceleration at j_max and fall 0.75 mm behind. Switching back to the stream at once would
    command that as one step; blended, the commanded lengths step by at most 1.05 x v_max per
    step, their acceleration stays within 1.5 x a_max and, around the switch, steps by at most
    0.1 x a_max from one answer to the next (the commanded force does not step: 0.43 m/s^2 with
    a blend that kept pose and rate only), and the answers are back on the stream to 1 um within
    2.5 s.
    """
    p = model.params
    at = _accelerating(model, 1.8, 0.15)
    buf = law.SetpointBuffer(model, p.a_max)
    ms = 1_000_000
    answers = []
    for k in range(3000):
        if not 40 <= k < 100:  # stalled: nothing arrives
            for j in range(100 if k == 100 else k, k + 1):  # at k = 100 the stalled ones catch up
                buf.add(j * ms, at(j * 1e-3))
        answers.append(buf.lookup(k * ms, 100 * ms, wait=False).setpoint)
    lengths = np.array([model.inverse_kinematics(sp.phi) for sp in answers])
    rates = np.diff(lengths, axis=0) / 1e-3
    acc = np.diff(rates, axis=0) / 1e-3
    assert np.abs(rates).max() <= 1.05 * p.v_max, np.abs(rates).max() / p.v_max
    assert np.abs(acc).max() <= 1.5 * p.a_max, np.abs(acc).max() / p.a_max
    switch = np.abs(np.diff(acc[95:110], axis=0)).max()
    assert switch <= 0.1 * p.a_max, switch
    behind = at(0.099).phi[0] - answers[99].phi[0]
    assert behind > 5e-4  # the stall is one the blend has to bridge
    end = [np.abs(answers[k].phi - at(k * 1e-3).phi).max() for k in range(2500, 3000)]
    assert max(end) < 1e-6
    assert buf.blend is None  # over


def test_the_stream_itself_is_never_blended(model):
    """A stream that arrives on time is answered exactly, whatever its acceleration changes."""
    at = _accelerating(model, 1.8, 0.15)
    buf = law.SetpointBuffer(model, model.params.a_max)
    ms = 1_000_000
    for k in range(300):
        buf.add(k * ms, at(k * 1e-3))
        got = buf.lookup(k * ms, 100 * ms)
        assert got.setpoint is buf.setpoints[k * ms]
    assert buf.blend is None


def test_a_time_before_every_setpoint_is_not_extrapolated_far_back(model):
    """A measured state older than the whole setpoint stream (the stream is ahead of it).

    Within the timeout it gets the earliest setpoint's motion taken back to it (constant
    acceleration); further back it waits, or without waiting gets the earliest setpoint itself:
    extrapolating the stream back over the gap (here 50 years, a fuzzed stamp) would leave the
    workspace and overflow.
    """
    buf = law.SetpointBuffer(model, model.params.a_max)
    ms = 1_000_000
    first = law.Setpoint(model.home_pose(), np.full(6, 0.1), np.full(6, 0.5))
    assert buf.add(10 * ms, first) and buf.add(11 * ms, first.extrapolate(1e-3))
    back = buf.lookup(8 * ms, 100 * ms).setpoint  # 2 ms before the first
    h = -2e-3
    np.testing.assert_allclose(back.phi, first.phi + first.phid * h + 0.5 * first.phidd * h * h)
    np.testing.assert_allclose(back.phid, first.phid + first.phidd * h)
    far = -50 * 365 * 86_400 * 10**9
    assert buf.lookup(far, 100 * ms).setpoint is None
    got = buf.lookup(far, 100 * ms, wait=False).setpoint
    assert np.array_equal(got.phi, first.phi) and np.array_equal(got.phid, first.phid)
    assert model.check_workspace(got.phi).ok


def _bisect(f, lo: float, hi: float) -> float:
    """The root of f in [lo, hi] (f(lo) < 0 < f(hi)) to 1e-12."""
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_outside_workspace_refuses_poses_the_machine_cannot_take(model):
    """Measured lengths that forward kinematics solves exactly, of poses beyond the limits.

    The limits come from the reference geometry: the yaw at which a universal joint reaches
    joint_angle_max, the x offset at which a leg reaches l_max.
    """
    p, home, zero = model.params, model.home_pose(), np.zeros(6)
    side = np.sign(p.z_home)

    def measured(phi):
        lengths = lengths_eq11(phi, model.a, model.b)
        ms = model.measured_state(lengths, zero, phi)
        assert ms.residual <= 1e-12  # valid lengths of this very pose
        return lengths, law.outside_workspace(model, ms)

    assert measured(home)[1] is None

    def yawed(gamma):
        return home + np.r_[0, 0, 0, 0, 0, gamma]

    edge = _bisect(
        lambda g: joint_angles(yawed(g), model.a, model.b, side).max() - p.joint_angle_max, 0, 1
    )
    assert measured(yawed(edge - 1e-3))[1] is None
    lengths, reason = measured(yawed(edge + 1e-3))
    assert np.all((lengths > p.l_min) & (lengths < p.l_max))  # only the joint is beyond its limit
    assert "universal-joint angle" in reason

    def shifted(x):
        return home + np.r_[x, 0, 0, 0, 0, 0]

    end = _bisect(lambda x: lengths_eq11(shifted(x), model.a, model.b).max() - p.l_max, 0, 1)
    slack = law.STROKE_SLACK
    for beyond, refused in ((0.5 * slack, False), (2 * slack, True)):
        x = _bisect(
            lambda x, b=beyond: lengths_eq11(shifted(x), model.a, model.b).max() - p.l_max - b,
            end,
            1,
        )
        assert not model.check_workspace(shifted(x)).ok  # beyond the stroke, strictly
        _, reason = measured(shifted(x))
        assert (reason is not None and "stroke" in reason) == refused, (beyond, reason)

    mirror = home * np.r_[1, 1, -1, 1, 1, 1]  # the same lengths above the base
    _, reason = measured(mirror)
    assert reason is not None and "universal-joint angle" in reason
