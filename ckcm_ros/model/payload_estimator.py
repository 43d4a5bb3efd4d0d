"""Online identification of the grasped payload: a Kalman filter on its 10 inertial parameters.

The measurement is linear in the parameters pi of `payload` (F_payload = Y pi): whatever part of the
applied actuator forces the known model (platform and links, eq 45 through eq 56) does not explain,

    y = tau - tau_model(phi, phidot, phiddot) = H pi + v,     H = J^-T Y,

with v the force noise of each actuator. `PayloadEstimator` filters pi from y with a Kalman filter
and a random-walk model of pi. A Kalman filter rather than recursive least squares with forgetting:

* its noise levels are physical (the load-cell noise in N, the drift of pi per second), so nothing
  is tuned by a forgetting factor;
* directions that the motion does not excite keep their covariance (forgetting inflates it without
  bound, "wind-up"), and the covariance is the uncertainty that the node reports;
* a payload change (grasp, release) shows as innovations far beyond their covariance, and resetting
  the covariance then lets the estimate follow at once.

Each update is guarded:

* excitation: an update is made only while the step carries information (the largest eigenvalue of
  H^T H / sigma^2 in scaled parameters at least ``min_information``); the conditioning of the
  information gathered over a sliding window is reported (`excitation`);
* bounded steps: one update moves the scaled parameters by at most ``max_step``; a step cut short
  leaves the covariance as it was (the filter does not claim information it did not take in);
* projection: the estimate that the filter gives out (`estimate`) is the filter state projected onto
  the physically consistent set (`payload.project_physical`). The state itself stays unprojected:
  projecting it would move it where its covariance says it cannot be, a bias the filter, sure of
  itself by then, would remove only slowly;
* change detection: once ``settle`` seconds of updates have passed since the last reset, a mean
  normalised innovation over ``change_window`` beyond ``change_threshold`` times its expectation
  is a payload change: the covariance goes back to the prior (`reset` keeps the estimate;
  ``reset(pi)`` sets it).

Parameters are scaled by a length L for the covariance, the steps and the conditioning:
(M, M c / L, I_O / L^2), all in kg.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .payload import N_PARAMETERS, project_physical

Array = np.ndarray


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise levels and guards of `PayloadEstimator` (SI units)."""

    force_noise: float = 1.0          # N, standard deviation of each actuator force residual
    length_scale: float = 0.7         # m, L of the parameter scaling (the payload joint radius)
    prior_std: float = 20.0           # kg, initial standard deviation of every scaled parameter
    drift: float = 0.01               # kg / sqrt(s), random walk of every scaled parameter
    min_information: float = 1.0      # smallest step information (scaled, per sigma^2) that updates
    max_step: float = 2.0             # kg, largest change of a scaled parameter in one update
    window: float = 1.0               # s, time constant of the excitation window
    change_window: float = 0.05       # s, time constant of the mean normalised innovation
    change_threshold: float = 10.0    # times the expected normalised innovation (the 6 measurements)
    settle: float = 1.0               # s of updates after a reset before a change can be detected

    def __post_init__(self) -> None:
        for name in ("force_noise", "length_scale", "prior_std", "window", "change_window",
                     "change_threshold", "max_step"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"estimator: {name} must be finite and > 0, got {value!r}")
        for name in ("drift", "min_information", "settle"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"estimator: {name} must be finite and >= 0, got {value!r}")

    def scale(self) -> Array:
        """s with scaled parameters = pi / s: (1, L, L, L, L^2 x 6)."""
        L = self.length_scale
        return np.array([1.0, L, L, L] + [L * L] * 6)


class Update(NamedTuple):
    """What one `PayloadEstimator.update` did."""

    updated: bool       # the estimate moved
    reason: str         # "", "not_finite", "not_informative"
    changed: bool       # a payload change was detected (the covariance went back to the prior)
    nis: float          # normalised innovation squared of this step (6 on average when consistent)


class PayloadEstimator:
    """The Kalman filter of the module docstring. Not thread-safe; one per controller."""

    def __init__(self, config: EstimatorConfig | None = None, estimate=None) -> None:
        self.config = config or EstimatorConfig()
        self._s = self.config.scale()
        self.reset(np.zeros(N_PARAMETERS) if estimate is None else estimate)

    def reset(self, estimate=None) -> None:
        """Covariance back to the prior; the estimate to ``estimate`` (pi) if given, else kept."""
        if estimate is not None:
            pi = np.asarray(estimate, dtype=float).reshape(N_PARAMETERS)
            if not np.all(np.isfinite(pi)):
                raise ValueError("estimator: the initial estimate must be finite")
            self._theta = pi / self._s
            self._estimate = project_physical(pi)
        self._P = np.eye(N_PARAMETERS) * self.config.prior_std ** 2
        self._info = np.zeros((N_PARAMETERS, N_PARAMETERS))
        self._nis_mean = 6.0
        self._since_reset = 0.0
        self.updates = 0
        self.changes = 0

    @property
    def estimate(self) -> Array:
        """pi (10,), physically consistent."""
        return self._estimate

    @property
    def unconstrained(self) -> Array:
        """The filter state pi before the projection (10,); `estimate` is its projection."""
        return self._theta * self._s

    @property
    def std(self) -> Array:
        """One standard deviation of each entry of pi (10,), in its own unit."""
        return np.sqrt(np.diag(self._P)) * self._s

    @property
    def covariance(self) -> Array:
        """The covariance of pi (10, 10)."""
        return self._P * np.outer(self._s, self._s)

    def excitation(self) -> float:
        """Condition number of the information gathered over the window (scaled parameters);
        inf until every parameter has been excited."""
        w = np.linalg.eigvalsh(self._info)
        return float(w[-1] / w[0]) if w[0] > 0.0 else float("inf")

    def excited(self, min_information: float | None = None) -> Array:
        """Per parameter (10,): has the window information along it reached ``min_information``
        (default: the config's)?"""
        floor = self.config.min_information if min_information is None else min_information
        return np.diag(self._info) >= floor

    def update(self, H, y, dt: float) -> Update:
        """One filter step with regressor H (6, 10) (actuator space: J^-T Y) and residual y (6,) [N],
        ``dt`` [s] after the previous step."""
        cfg = self.config
        H = np.asarray(H, dtype=float) * self._s
        y = np.asarray(y, dtype=float)
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(y)) and np.isfinite(dt) and dt >= 0.0):
            return Update(False, "not_finite", False, float("nan"))
        r = cfg.force_noise ** 2
        decay = np.exp(-dt / cfg.window)
        step_info = H.T @ H / r
        self._info = decay * self._info + step_info
        self._P = self._P + np.eye(N_PARAMETERS) * (cfg.drift ** 2 * dt)
        innovation = y - H @ self._theta
        S = H @ self._P @ H.T + r * np.eye(len(y))
        nis = float(innovation @ np.linalg.solve(S, innovation))
        a = 1.0 - np.exp(-dt / cfg.change_window)
        self._nis_mean += a * (nis - self._nis_mean)
        changed = (self._since_reset >= cfg.settle
                   and self._nis_mean > cfg.change_threshold * len(y))
        if changed:
            self.changes += 1
            self._P = np.eye(N_PARAMETERS) * cfg.prior_std ** 2
            self._nis_mean = float(len(y))
            self._since_reset = 0.0
            S = H @ self._P @ H.T + r * np.eye(len(y))
        if np.linalg.eigvalsh(step_info)[-1] < cfg.min_information:
            return Update(False, "not_informative", changed, nis)
        K = np.linalg.solve(S, H @ self._P).T
        step = K @ innovation
        biggest = float(np.max(np.abs(step)))
        if biggest > cfg.max_step:
            step *= cfg.max_step / biggest
        else:
            A = np.eye(N_PARAMETERS) - K @ H       # Joseph form: stays symmetric positive definite
            self._P = A @ self._P @ A.T + r * (K @ K.T)
        self._theta = self._theta + step
        self._estimate = project_physical(self._theta * self._s)
        self._since_reset += dt
        self.updates += 1
        return Update(True, "", changed, nis)
