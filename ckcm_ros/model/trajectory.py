"""Timed paths: the paper's ellipse (eq 55) within the actuator speed limit.

Point-to-point moves are jerk-limited (:mod:`ckcm_ros.model.motion`).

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

from collections.abc import Callable

import numpy as np

from .ckcm import CkcmModel

Array = np.ndarray
#: a path: s (an array, or a float for one sample) -> (phi, dphi/ds, d2phi/ds2), each (..., 6)
PathFn = Callable[[Array | float], tuple[Array, Array, Array]]

#: samples of s used to find the peak actuator speed and acceleration of a path
_PEAK_SAMPLES = 4001


def quintic(tau: Array | float) -> tuple[Array | float, Array | float, Array | float]:
    """Rest-to-rest time law s(tau) and its first two derivatives with respect to tau.

    ``tau`` is clamped to [0, 1]; a float gives floats (the control step samples one time).
    """
    tau = np.clip(tau, 0.0, 1.0) if np.ndim(tau) else min(max(float(tau), 0.0), 1.0)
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

    def sample(self, t: Array | float) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at times t (clamped to [0, duration]), each (..., 6)."""
        if self.duration <= 0.0:
            phi, _, _ = self._path(np.ones(np.shape(t)))
            return phi, np.zeros_like(phi), np.zeros_like(phi)
        s, ds, dds = quintic(np.divide(t, self.duration) if np.ndim(t) else t / self.duration)
        phi, dphi, ddphi = self._path(s)
        sd, sdd = ds / self.duration, dds / self.duration**2
        if np.ndim(sd):
            sd, sdd = np.asarray(sd)[..., None], np.asarray(sdd)[..., None]
        return phi, dphi * sd, ddphi * (sd * sd) + dphi * sdd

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
    ex = np.array([semi_x, 0.0, 0.0, 0.0, 0.0, 0.0])
    ey = np.array([0.0, semi_y, 0.0, 0.0, 0.0, 0.0])
    w0 = 2.0 * np.pi

    def path(s: Array | float):
        w = w0 * np.asarray(s, dtype=float)[..., None]
        c, sn = np.cos(w), np.sin(w)
        offset = c * ex + sn * ey
        return center + offset, w0 * (c * ey - sn * ex), (-w0 * w0) * offset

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
