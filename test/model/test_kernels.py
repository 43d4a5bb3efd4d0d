"""The compiled kernels (kernels.py) against the numpy reference implementation.

The reference is kinematics.py and dynamics.py; for random states, every model option, a single
pose and batch shapes.
"""

import os
import select
import signal

import numpy as np
import pytest
from numba import njit

from ckcm_ros.model import CkcmModel, kernels
from ckcm_ros.model import dynamics as dyn
from ckcm_ros.model.kinematics import LegState, check_workspace, forward_kinematics
from ckcm_ros.model.plant import Plant, PlantState

from .model_states import GRAVITIES, random_poses, random_rates

LEADING = [(), (5,), (2, 3)]
RTOL = 1e-10


def _close(got, want, name):
    """Relative agreement: |got - want| <= RTOL (|want| + scale of the quantity)."""
    scale = np.max(np.abs(want)) if np.size(want) else 1.0
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * scale, err_msg=name)


@pytest.fixture(params=sorted(GRAVITIES))
def setup(request, params, option, rng):
    """(model, constants, options, phi, phid, phidd, tau) for 6 random valid states (6, 6)."""
    model = CkcmModel(params.replace(g=GRAVITIES[request.param]), *option)
    phi = random_poses(model, rng, 6, pos=0.12, ang=0.3)
    phid = random_rates(rng, 6, 0.3, 1.0)
    phidd = random_rates(rng, 6, 1.0, 3.0)
    tau = rng.normal(size=(6, 6)) * 100.0
    return model, model._c, kernels.options(*option), phi, phid, phidd, tau


def _cut(x, lead):
    return x[: int(np.prod(lead))].reshape(lead + (6,)) if lead else x[0]


def _reference(model, phi, phid, phidd, tau):
    """The numpy reference of every kernel output, by name."""
    legs, mp = LegState(model.a, model.b, phi), model._mp
    lm, pi = model.link_model, model.platform_inertia
    D = dyn.mass_matrix(legs, mp, lm, pi)
    h = dyn.velocity_term(legs, phid, mp, lm, pi)
    G = dyn.gravity_term(legs, mp)
    rates = dyn.leg_rates(legs, phid)
    F = np.stack([dyn._mv(D, phidd), h, G, dyn._mv(D, phidd) + h + G])
    Fs = np.stack([F[0], 0.0 * h, G, F[0] + G])
    Jt = legs.J.swapaxes(-1, -2)[None]
    act = lambda F: np.linalg.solve(Jt, F[..., None])[..., 0]  # noqa: E731
    return {
        "l": legs.l,
        "J": legs.J,
        "ldot": rates.ldot,
        "lddot": dyn._mv(legs.J, phidd) + rates.ldd0,
        "D": D,
        "h": h,
        "G": G,
        "F": F,
        "F57": Fs,
        "tau": act(F),
        "tau57": act(Fs),
        "phidd": np.linalg.solve(D, (dyn._mtv(legs.J, tau) - h - G)[..., None])[..., 0],
    }


def _kernels(model, c, opt, phi, phid, phidd, tau):
    """The same outputs from the kernels, through `kernels.apply`.

    D, h and G through the model, which takes them from the terms of `kernels.forces`.
    """
    run = kernels.apply
    l, J, ldot, lddot = run(kernels.legs, (phi, phid, phidd), c)
    out = {
        "l": l,
        "J": J,
        "ldot": ldot,
        "lddot": lddot,
        "D": model.mass_matrix(phi),
        "h": model.velocity_term(phi, phid),
        "G": model.gravity_term(phi),
    }
    for key, simplified, actuator in (("F", 0, 0), ("F57", 1, 0), ("tau", 0, 1), ("tau57", 1, 1)):
        o = opt.copy()
        o[2:] = simplified, actuator
        *terms, ok = run(kernels.forces, (phi, phid, phidd), c, o)
        assert np.all(ok)
        out[key] = np.stack(terms)
    phidd_fd, ok = run(kernels.forward_dynamics, (phi, phid, tau), c, opt)
    assert np.all(ok)
    out["phidd"] = phidd_fd
    return out


@pytest.mark.parametrize("lead", LEADING, ids=str)
def test_kernels_match_numpy_reference(setup, lead):
    model, c, opt, *states = setup
    states = [_cut(x, lead) for x in states]
    want = _reference(model, *states)
    got = _kernels(model, c, opt, *states)
    for name, w in want.items():
        assert got[name].shape == w.shape, name
        _close(got[name], w, name)


def _fk_workspace(model, tol):
    """The reference workspace check of an FK result (the stroke judged within tol)."""
    p, bounds = model.params, model._ws_bounds

    def ok(pose):
        finite = np.all(np.isfinite(pose), axis=-1)
        return check_workspace(
            LegState(model.a, model.b, pose),
            finite,
            p.l_min - tol,
            p.l_max + tol,
            p.joint_angle_max,
            p.cond_max,
            model._side,
            bounds[4],
        ).ok

    return ok


def _fk_kernel(model, lengths, guess, tol, max_iter):
    """(pose, converged, iterations, residual, in_workspace) of `kernels.measured_state`."""
    pose, _, conv, res, _, inside, it = kernels.apply(
        kernels.measured_state,
        (lengths, np.zeros_like(lengths), guess),
        model._c,
        model._ws_bounds,
        model._side,
        tol,
        max_iter,
    )
    return pose, conv, it, res, inside


def test_forward_kinematics_matches_reference(setup, rng):
    model, c, _, phi, *_ = setup
    lengths = LegState(model.a, model.b, phi).l
    guess = phi + rng.uniform(-1, 1, phi.shape) * np.array([0.01] * 3 + [0.02] * 3)
    want = forward_kinematics(
        model.a, model.b, lengths, guess, workspace=_fk_workspace(model, 1e-12)
    )
    pose, conv, it, res, inside = _fk_kernel(model, lengths, guess, 1e-12, 30)
    assert np.all(conv) and np.all(conv == want.converged) and np.all(inside)
    np.testing.assert_allclose(pose, want.pose, atol=1e-11)
    assert np.all(np.abs(it - want.iterations) <= 1) and np.all(res <= 1e-12)


def test_forward_kinematics_failures_match_reference(setup):
    """Unreachable, NaN and singular cases: same flags, the best iterate, no NaN, no exception."""
    model, c, *_ = setup
    home = model.home_pose()
    lengths = np.tile(LegState(model.a, model.b, home).l, (4, 1))
    lengths[0] *= 10.0  # unreachable
    lengths[1, 2] = np.nan  # not finite
    guesses = np.tile(home, (4, 1))
    guesses[2, 3] = np.inf  # not finite guess
    want = forward_kinematics(
        model.a, model.b, lengths, guesses, max_iter=8, workspace=_fk_workspace(model, 1e-12)
    )
    with np.errstate(all="ignore"):
        pose, conv, it, res, inside = _fk_kernel(model, lengths, guesses, 1e-12, 8)
    np.testing.assert_array_equal(conv, want.converged)
    np.testing.assert_array_equal(inside, want.in_workspace)
    np.testing.assert_array_equal(it, want.iterations)
    np.testing.assert_allclose(pose, want.pose, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res, want.residual, rtol=1e-9)
    assert np.all(np.isfinite(pose)) and not np.any(conv[:3]) and conv[3]


def test_singular_pose_is_marked_not_raised(params, option):
    """One singular pose in a batch.

    NaN and ok = False there, values for the others, from the kernel and from the model
    (`ForceSplit.ok`); a single singular pose raises LinAlgError.
    """
    model = CkcmModel(params, *option)
    c, opt = model._c, kernels.options(*option, actuator=True)
    phi = np.tile(model.home_pose(), (3, 1))
    phi[1] = 0.0  # payload in the base plane: u_z = 0, J has a zero column
    zero = np.zeros_like(phi)
    *terms, ok = kernels.apply(kernels.forces, (phi, zero, zero), c, opt)
    np.testing.assert_array_equal(ok, [True, False, True])
    assert np.all(np.isfinite(terms[3][[0, 2]])) and np.all(np.isnan(terms[3][1]))
    split = model.actuator_forces(phi, zero, zero)
    np.testing.assert_array_equal(split.ok, [True, False, True])
    for term, k in zip(split, range(4), strict=False):
        np.testing.assert_array_equal(term[[0, 2]], terms[k][[0, 2]])
        assert np.all(np.isnan(term[1]))
    one = model.actuator_forces(phi[0], zero[0], zero[0])
    np.testing.assert_array_equal(split.total[0], one.total)
    with pytest.raises(np.linalg.LinAlgError):
        model.actuator_forces(phi[1], zero[1], zero[1])
    massless = c.copy()
    massless[36:43] = 0.0  # m = M = 0, I = 0: D = 0
    phidd, ok = kernels.apply(
        kernels.forward_dynamics, (phi[[0, 0]], zero[:2], zero[:2]), np.stack([c, massless]), opt
    )
    np.testing.assert_array_equal(ok, [True, False])
    assert np.all(np.isfinite(phidd[0])) and np.all(np.isnan(phidd[1]))


def test_apply_broadcasts_and_checks_shapes(model, rng):
    """`kernels.apply`.

    read-only and broadcast inputs, constants per pose, the same numbers as one pose at a time; a
    wrong trailing size raises instead of reading out of bounds.
    """
    phi = random_poses(model, rng, 5, pos=0.1, ang=0.2)
    phi.flags.writeable = False
    phid, c = rng.normal(size=6), np.stack([model._c] * 5)
    c[1, 43:46] = 0.0  # no gravity for pose 1
    opt, zero = kernels.options(model.link_model, model.platform_inertia), np.zeros(6)
    _, h, G, _, _ = kernels.apply(kernels.forces, (phi, phid, zero), c, opt)
    for k in range(5):
        _, hk, Gk, _, _ = kernels.apply(kernels.forces, (phi[k], phid, zero), c[k], opt)
        np.testing.assert_array_equal(h[k], hk)
        np.testing.assert_array_equal(G[k], Gk)
    assert np.all(G[1] == 0.0) and np.all(G[[0, 2]] != 0.0)
    with pytest.raises(ValueError):
        kernels.apply(kernels.legs, (phi[:, :5], zero, zero), model._c)
    with pytest.raises(ValueError):
        kernels.apply(kernels.legs, (phi, zero, zero), model._c[:45])


def test_single_poses_from_the_kernels_take_the_single_pose_path(model, rng, monkeypatch):
    """A control step passes the kernels' own outputs back in: they skip the general path.

    The general path (`kernels._run`) is made to fail, so any single-pose call that reaches it
    raises. The outputs carry numba's float64 dtype object, not numpy's singleton.
    """
    phi = random_poses(model, rng, 1, pos=0.1, ang=0.2)[0]
    step, _ = Plant(model, v_limit=0.5).step(PlantState(phi, np.zeros(6)), np.full(6, 10.0), 1e-3)
    lengths, rates = model.actuator_state(step.phi, step.phid)

    def general(*args):
        raise AssertionError("a single pose took the general path")

    monkeypatch.setattr(kernels, "_run", general)
    model.actuator_state(step.phi, step.phid)
    model.measured_state(lengths, rates, step.phi)
    model.check_workspace(step.phi)
    model.actuator_forces(step.phi, step.phid, np.zeros(6))
    with pytest.raises(AssertionError, match="general path"):  # a batch still goes there
        model.actuator_state(np.stack([step.phi] * 2), np.stack([step.phid] * 2))


def _every_call(model, phi, phid, tau):
    """The outputs of every model call that goes through `kernels.apply`, for a batch."""
    return [
        kernels.apply(kernels.legs, (phi, phid, tau), model._c),
        model.actuator_forces(phi, phid, tau),
        model.forward_dynamics(phi, phid, tau),
        model.check_workspace(phi),
        model.measured_state(model.inverse_kinematics(phi) + 1e-6, phid, phi),
        Plant(model, v_limit=0.5).step(PlantState(phi, phid), tau, 1e-3, 2),
    ]


def _flat(x):
    """The arrays of a (nested) result: tuples, named tuples and dataclasses."""
    if isinstance(x, np.ndarray):
        return [x]
    if hasattr(x, "__dataclass_fields__"):
        x = [getattr(x, f) for f in x.__dataclass_fields__]
    return [a for item in x for a in _flat(item)]


def test_a_batch_split_across_threads_equals_one_call(model, rng, monkeypatch):
    """`kernels.apply` splits a big batch into shares per thread: the same numbers, in order.

    Three threads, so the shares are uneven and a thread count this machine may not have; the
    constants per pose are split with the vectors. A batch below `SPLIT_MIN` never starts the pool.
    """
    n = kernels.SPLIT_MIN + 5
    phi = random_poses(model, rng, n, pos=0.1, ang=0.2)
    phid, tau = random_rates(rng, n, 0.3, 1.0), rng.normal(size=(n, 6)) * 100.0
    monkeypatch.setattr(kernels, "THREADS", 1)
    serial = _flat(_every_call(model, phi, phid, tau))
    monkeypatch.setattr(kernels, "THREADS", 3)
    split = _flat(_every_call(model, phi, phid, tau))
    assert len(split) == len(serial) > 20
    for got, want in zip(split, serial, strict=True):
        np.testing.assert_array_equal(got, want)
    c = np.stack([model._c] * n)
    c[1::2, 43:46] = 0.0  # no gravity for every other pose
    opt, zero = kernels.options(model.link_model, model.platform_inertia), np.zeros((n, 6))
    G = kernels.apply(kernels.forces, (phi, zero, zero), c, opt)[2]
    np.testing.assert_array_equal(G, kernels.forces(phi, zero, zero, c, opt)[2])
    assert np.all(G[1::2] == 0.0) and np.all(np.any(G[::2] != 0.0, axis=1))

    def no_pool():
        raise AssertionError("a batch below SPLIT_MIN started the thread pool")

    monkeypatch.setattr(kernels, "_pool", no_pool)
    _every_call(model, phi[: n - 6], phid[: n - 6], tau[: n - 6])


def test_a_forked_child_splits_batches_too(params, rng, monkeypatch):
    """A child forked after the pool started gets a pool of its own: the parent's threads are gone.

    With the parent's pool object, the child's first split batch would wait forever.
    """
    model, n = CkcmModel(params), kernels.SPLIT_MIN + 1
    monkeypatch.setattr(kernels, "THREADS", 2)  # split on a one-core machine too
    phi = random_poses(model, rng, n, pos=0.1, ang=0.2)
    want = model.actuator_forces(phi, np.zeros((n, 6)), np.zeros((n, 6))).total
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: compute, report, leave without running the parent's cleanup
        ok = np.array_equal(
            model.actuator_forces(phi, np.zeros((n, 6)), np.zeros((n, 6))).total, want
        )
        os.write(write, b"1" if ok else b"0")
        os._exit(0)
    os.close(write)
    ready: list = []
    try:
        ready, _, _ = select.select([read], [], [], 60.0)
        assert ready, "the forked child's split batch did not finish within 60 s"
        assert os.read(read, 1) == b"1"
    finally:
        if not ready:
            os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.close(read)


@njit
def _lu_solve(A, b):
    """(factored, A^-1 b) by the kernels' LU helpers, which only compiled code can call."""
    piv = np.empty(6, np.int64)
    ok = kernels._lu(A, piv)
    if ok:
        kernels._lu_solve(A, piv, b)
    return ok, b


def test_lu_solve_matches_numpy(rng):
    """The 6x6 LU with partial pivoting: random, badly scaled and permuted systems."""
    for scale in (1.0, 1e-8, 1e8):
        A = rng.normal(size=(20, 6, 6)) * scale
        A[:, [0, 3]] = A[:, [3, 0]] * np.array([1e-6, 1.0])[:, None]
        x = rng.normal(size=(20, 6))
        for Ak, xk in zip(A, x, strict=True):
            ok, y = _lu_solve(Ak.copy(), Ak @ xk)
            assert ok
            np.testing.assert_allclose(y, np.linalg.solve(Ak, Ak @ xk), rtol=1e-8, atol=1e-12)
    assert not _lu_solve(np.zeros((6, 6)), np.ones(6))[0]
