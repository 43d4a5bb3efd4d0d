"""Trajectories: the paper's ellipse (eq 55) and point-to-point pose moves.

Both stay inside the actuator limits.

A trajectory is a geometric path phi(s), s in [0, 1], traversed with the rest-to-rest quintic time
law s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T (zero velocity and acceleration at both
ends). On a fixed path the actuator speeds scale as 1/T and the actuator accelerations as 1/T^2
(lddot = J phiddot + Jdot phidot, both quadratic in 1/T), so the duration that makes the peak
actuator speed equal v_max (or the peak acceleration equal a_max) follows from one evaluation at
T = 1.

The paper (section 4) leaves the time law along the ellipse open; docs/paper_errata.md explains why
its Tables 1 and 2 cannot both come from one path scaled in time. Here the duration is whatever
makes the peak of max_i abs(ldot_i) equal the requested Vmax.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .ckcm import CkcmModel

Array = np.ndarray
PathFn = Callable[[Array], tuple[Array, Array, Array]]

#: samples of s used to find the peak actuator speed and acceleration of a path
_PEAK_SAMPLES = 4001


def quintic(tau: Array) -> tuple[Array, Array, Array]:
    """Rest-to-rest time law s(tau) and its first two derivatives with respect to tau."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return (
        tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2),
        30.0 * tau**2 * (1.0 - tau) ** 2,
        60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau),
    )


class TimedPath:
    """A path phi(s) traversed in ``duration`` seconds with the quintic time law."""

    def __init__(self, path: PathFn, duration: float) -> None:
        self._path = path
        self.duration = float(duration)

    def sample(self, t: Array) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at times t (clamped to [0, duration]), each (..., 6)."""
        t = np.asarray(t, dtype=float)
        if self.duration <= 0.0:
            phi, _, _ = self._path(np.ones_like(t))
            return phi, np.zeros_like(phi), np.zeros_like(phi)
        s, ds, dds = quintic(t / self.duration)
        phi, dphi, ddphi = self._path(s)
        sd = (ds / self.duration)[..., None]
        sdd = (dds / self.duration**2)[..., None]
        return phi, dphi * sd, ddphi * sd**2 + dphi * sdd

    @property
    def end(self) -> Array:
        """The final pose."""
        return self._path(np.ones(()))[0]


def peak_actuator_rates(
    model: CkcmModel, path: PathFn, samples: int = _PEAK_SAMPLES
) -> tuple[float, float]:
    """Peak abs(ldot) and abs(lddot) over all actuators along ``path`` traversed in T = 1 s."""
    probe = TimedPath(path, 1.0)
    phi, phid, phidd = probe.sample(np.linspace(0.0, 1.0, samples))
    ldot, lddot = model.actuator_rates(phi, phid, phidd)
    return float(np.max(np.abs(ldot))), float(np.max(np.abs(lddot)))


def limited_duration(
    model: CkcmModel, path: PathFn, v_max: float | None, a_max: float | None
) -> float:
    """The shortest duration whose peak actuator speed <= v_max and acceleration <= a_max."""
    v1, a1 = peak_actuator_rates(model, path)
    candidates = [0.0]
    if v_max is not None:
        candidates.append(v1 / v_max)
    if a_max is not None:
        candidates.append(np.sqrt(a1 / a_max))
    return float(max(candidates))


def ellipse_path(center: Array, semi_x: float = 0.05, semi_y: float = 0.025) -> PathFn:
    """Eq (55): (x / 5 cm)^2 + (y / 2.5 cm)^2 = 1 around ``center``, once around.

    The path starts at (+semi_x, 0).
    """
    center = np.asarray(center, dtype=float)

    def path(s: Array):
        w = 2.0 * np.pi * np.asarray(s, dtype=float)
        c, sn, z = np.cos(w), np.sin(w), np.zeros_like(w)
        offset = np.stack([semi_x * c, semi_y * sn, z, z, z, z], axis=-1)
        d1 = 2.0 * np.pi * np.stack([-semi_x * sn, semi_y * c, z, z, z, z], axis=-1)
        d2 = -((2.0 * np.pi) ** 2) * offset
        return center + offset, d1, d2

    return path


class EllipseTrajectory(TimedPath):
    """The paper's test path (eq 55) at the home pose, timed so the peak actuator speed is v_max.

    ``v_max`` is the paper's Vmax (0.007 m/s for Table 1, 0.17 m/s for Table 2).
    """

    def __init__(
        self,
        model: CkcmModel,
        v_max: float,
        center: Array | None = None,
        semi_x: float = 0.05,
        semi_y: float = 0.025,
    ) -> None:
        if not v_max > 0.0:
            raise ValueError(f"v_max must be positive, got {v_max!r}")
        center = model.home_pose() if center is None else np.asarray(center, dtype=float)
        path = ellipse_path(center, semi_x, semi_y)
        super().__init__(path, limited_duration(model, path, v_max, None))
        self.v_max = float(v_max)


def line_path(start: Array, goal: Array) -> PathFn:
    """The straight segment from start to goal in pose coordinates."""
    start = np.asarray(start, dtype=float)
    delta = np.asarray(goal, dtype=float) - start

    def path(s: Array):
        s = np.asarray(s, dtype=float)[..., None]
        return (
            start + s * delta,
            np.broadcast_to(delta, s.shape[:-1] + (6,)),
            np.zeros(s.shape[:-1] + (6,)),
        )

    return path


class PoseMove(TimedPath):
    """Rest-to-rest straight move from ``start`` to ``goal`` within the actuator limits.

    The limits are those of the actuator speed and acceleration.

    Limits default to the model's ``v_max`` and ``a_max``; ``min_duration`` keeps tiny moves
    smooth.
    """

    def __init__(
        self,
        model: CkcmModel,
        start: Array,
        goal: Array,
        v_max: float | None = None,
        a_max: float | None = None,
        min_duration: float = 0.0,
    ) -> None:
        p = model.params
        path = line_path(start, goal)
        T = limited_duration(
            model, path, p.v_max if v_max is None else v_max, p.a_max if a_max is None else a_max
        )
        super().__init__(
            path, max(T, min_duration) if np.any(np.asarray(start) != np.asarray(goal)) else 0.0
        )


class PathTrajectory:
    """Rest-to-rest `PoseMove` segments from ``start`` through every pose of ``poses``."""

    def __init__(
        self,
        model: CkcmModel,
        poses: Sequence[Array] | Array,
        start: Array,
        v_max: float | None = None,
        a_max: float | None = None,
        min_duration: float = 0.0,
    ) -> None:
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        if poses.shape[0] == 0 or poses.shape[-1] != 6:
            raise ValueError(f"a path needs at least one 6-vector pose, got shape {poses.shape}")
        starts = np.vstack([np.asarray(start, dtype=float)[None], poses[:-1]])
        self.segments = [
            PoseMove(model, s, g, v_max, a_max, min_duration)
            for s, g in zip(starts, poses, strict=True)
        ]
        self.starts = np.cumsum([0.0] + [seg.duration for seg in self.segments])
        self.duration = float(self.starts[-1])
        self.end = poses[-1]

    def sample(self, t: Array) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at times t, each (..., 6)."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        index = np.clip(
            np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1
        )
        out: list[Array] = [np.empty(t.shape + (6,)) for _ in range(3)]
        for k, seg in enumerate(self.segments):
            mask = index == k
            if np.any(mask):
                for o, v in zip(out, seg.sample(t[mask] - self.starts[k]), strict=True):
                    o[mask] = v
        return out[0], out[1], out[2]
