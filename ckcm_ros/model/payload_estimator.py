"""Online identification of the grasped payload: a Kalman filter on its 10 inertial parameters.

The measurement is linear in the parameters pi of `payload` (F_payload = Y pi): whatever part of
the applied actuator forces the known model (platform and links, eq 45 through eq 56) does not
explain,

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

* excitation: an update is made only while the step carries information (the trace of
  H^T H / sigma^2 in scaled parameters at least ``min_information``); the conditioning of the
  information gathered over a sliding window is reported (`excitation`);
* bounded steps: one update moves the scaled parameters by at most ``max_step``; a step cut short
  leaves the covariance as it was (the filter does not claim information it did not take in);
* projection: the estimate that the filter gives out (`estimate`) is the filter state projected
  onto the strictly physically consistent set (`payload.project_physical` with the eigenvalues of
  the pseudo-inertia at least CONSISTENCY_FLOOR: M > 0, I_c positive definite, strict triangle
  inequalities, whatever the measurements; the closed set would leave an estimate pushed outside
  on its boundary, a body with no mass or a zero principal moment). The state itself stays
  unprojected: projecting it would move it where its covariance says it cannot be, a bias the
  filter, sure of itself by then, would remove only slowly;
* change detection: once ``settle`` seconds of updates have passed since the last reset, a mean
  normalised innovation over ``change_window`` beyond ``change_threshold`` times its expectation
  is a payload change: the covariance goes back to the prior (`reset` keeps the estimate;
  ``reset(pi)`` sets it).

Parameters are scaled by a length L for the covariance, the steps and the conditioning:
(M, M c / L, I_O / L^2), all in kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import types as nt

from .compiling import eager
from .kernels import _F1, _F2, _copy, _lu, _lu_solve
from .payload import N_PARAMETERS, _project, project_physical, regressor

Array = np.ndarray
#: smallest eigenvalue of the pseudo-inertia of an estimate [kg, kg m^2]: far above rounding, far
#: below anything the figures resolve (an absent payload is estimated as 1e-9 kg)
CONSISTENCY_FLOOR = 1e-9


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise levels and guards of `PayloadEstimator` (SI units)."""

    force_noise: float = 1.0  # N, standard deviation of each actuator force residual
    length_scale: float = 0.7  # m, L of the parameter scaling (the payload joint radius)
    prior_std: float = 20.0  # kg, initial standard deviation of every scaled parameter
    drift: float = 0.01  # kg / sqrt(s), random walk of every scaled parameter
    min_information: float = 1.0  # smallest step information (scaled, per sigma^2) that updates
    max_step: float = 2.0  # kg, largest change of a scaled parameter in one update
    window: float = 1.0  # s, time constant of the excitation window
    change_window: float = 0.05  # s, time constant of the mean normalised innovation
    change_threshold: float = 10.0  # times the expected normalised innovation (the 6 measurements)
    settle: float = 1.0  # s of updates after a reset before a change can be detected

    def __post_init__(self) -> None:
        for name in (
            "force_noise",
            "length_scale",
            "prior_std",
            "window",
            "change_window",
            "change_threshold",
            "max_step",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"estimator: {name} must be finite and > 0, got {value!r}")
        for name in ("drift", "min_information", "settle"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"estimator: {name} must be finite and >= 0, got {value!r}")

    def scale(self) -> Array:
        """S with scaled parameters = pi / s: (1, L, L, L, L^2 x 6)."""
        L = self.length_scale
        return np.array([1.0, L, L, L] + [L * L] * 6)


class Update(NamedTuple):
    """What one `PayloadEstimator.update` did."""

    updated: bool  # the estimate moved
    reason: str  # "", "not_finite", "not_informative"
    changed: bool  # a payload change was detected (the covariance went back to the prior)
    nis: float  # normalised innovation squared of this step (6 on average when consistent)


_REASONS = ("", "not_finite", "not_informative")
# layout of the config vector of the kernel, and of its scalar state
_R, _DRIFT2, _WINDOW, _CHANGE_WINDOW, _CHANGE, _SETTLE, _MIN_INFO, _MAX_STEP, _PRIOR2 = range(9)
_NIS_MEAN, _SINCE_RESET, _NIS, _CHANGED = range(4)


class PayloadEstimator:
    """The Kalman filter of the module docstring. Not thread-safe; one per controller."""

    def __init__(self, config: EstimatorConfig | None = None, estimate=None) -> None:
        self.config = cfg = config or EstimatorConfig()
        self._s = cfg.scale()
        self._cfg = np.array(
            [
                cfg.force_noise**2,
                cfg.drift**2,
                cfg.window,
                cfg.change_window,
                cfg.change_threshold,
                cfg.settle,
                cfg.min_information,
                cfg.max_step,
                cfg.prior_std**2,
            ]
        )
        self._theta = np.zeros(N_PARAMETERS)
        self._estimate = np.zeros(N_PARAMETERS)
        self._P = np.empty((N_PARAMETERS, N_PARAMETERS))
        self._info = np.empty((N_PARAMETERS, N_PARAMETERS))
        self._scalars = np.zeros(4)
        self._eye = np.eye(6)
        self.reset(np.zeros(N_PARAMETERS) if estimate is None else estimate)

    def reset(self, estimate=None) -> None:
        """Covariance back to the prior; the estimate to ``estimate`` (pi) if given, else kept."""
        if estimate is not None:
            pi = np.asarray(estimate, dtype=float).reshape(N_PARAMETERS)
            if not np.all(np.isfinite(pi)):
                raise ValueError("estimator: the initial estimate must be finite")
            self._theta[:] = pi / self._s
            self._estimate[:] = project_physical(pi, CONSISTENCY_FLOOR)
        self._P[:] = np.eye(N_PARAMETERS) * self._cfg[_PRIOR2]
        self._info[:] = 0.0
        self._scalars[:] = (6.0, 0.0, 0.0, 0.0)
        self.updates = 0
        self.changes = 0

    @property
    def estimate(self) -> Array:
        """Pi (10,), strictly physically consistent (a copy; see CONSISTENCY_FLOOR)."""
        return self._estimate.copy()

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
        """Condition number of the information gathered over the window (scaled parameters).

        It is inf until every parameter has been excited.
        """
        w = np.linalg.eigvalsh(self._info)
        return float(w[-1] / w[0]) if w[0] > 0.0 else float("inf")

    def excited(self, min_information: float | None = None) -> Array:
        """Per parameter (10,): has the window information along it reached ``min_information``?

        ``min_information`` defaults to the config's.
        """
        floor = self.config.min_information if min_information is None else min_information
        return np.diag(self._info) >= floor

    def update(self, Y, y, dt: float, J=None) -> Update:
        """One filter step with the residual y (6,) [N] and its regressor.

        The regressor is ``J^-T Y`` for the payload's Y (6, 10) and the Jacobian J (6, 6) (y in
        actuator forces), or Y itself if J is None; ``dt`` [s] after the previous step. Costs a few
        microseconds (one compiled kernel).
        """
        code = _kalman_step(
            self._theta,
            self._P,
            self._info,
            self._scalars,
            self._estimate,
            np.ascontiguousarray(Y, dtype=np.float64),
            np.ascontiguousarray(y, dtype=np.float64),
            self._eye if J is None else np.ascontiguousarray(J, dtype=np.float64),
            float(dt),
            self._s,
            self._cfg,
        )
        changed = bool(self._scalars[_CHANGED])
        self.changes += changed
        self.updates += code == 0
        return Update(code == 0, _REASONS[code], changed, float(self._scalars[_NIS]))


@eager(
    nt.int64(_F1, _F2, _F2, _F1, _F1, _F2, _F1, _F2, nt.float64, _F1, _F1),
    error_model="numpy",
)
def _kalman_step(theta, P, info, sc, estimate, Y, y, J, dt, s, cfg):
    """The filter step of `PayloadEstimator.update`, in place; returns the index into _REASONS."""
    n, m = N_PARAMETERS, 6
    sc[_CHANGED] = 0.0
    sc[_NIS] = np.nan
    if not (np.isfinite(dt) and dt >= 0.0):
        return 1
    for i in range(m):
        if not np.isfinite(y[i]):
            return 1
    # H = J^-T Y, scaled: J^T H = Y by LU of J^T
    A = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            A[i, j] = J[j, i]
    piv = np.empty(m, dtype=np.int64)
    if not _lu(A, piv):
        return 1
    H = np.empty((m, n))
    col = np.empty(m)
    for k in range(n):
        for i in range(m):
            col[i] = Y[i, k]
        _lu_solve(A, piv, col)
        for i in range(m):
            H[i, k] = col[i] * s[k]
            if not np.isfinite(H[i, k]):
                return 1
    r = cfg[_R]
    decay = math.exp(-dt / cfg[_WINDOW])
    trace_info = 0.0
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(m):
                acc += H[k, i] * H[k, j]
            info[i, j] = decay * info[i, j] + acc / r
        trace_info += (
            H[0, i] ** 2 + H[1, i] ** 2 + H[2, i] ** 2 + H[3, i] ** 2 + H[4, i] ** 2 + H[5, i] ** 2
        ) / r
    for i in range(n):
        P[i, i] += cfg[_DRIFT2] * dt
    e = np.empty(m)
    for i in range(m):
        acc = y[i]
        for k in range(n):
            acc -= H[i, k] * theta[k]
        e[i] = acc
    HP = np.empty((m, n))
    S = np.empty((m, m))
    for attempt in range(2):
        for i in range(m):
            for j in range(n):
                acc = 0.0
                for k in range(n):
                    acc += H[i, k] * P[k, j]
                HP[i, j] = acc
        for i in range(m):
            for j in range(m):
                acc = r if i == j else 0.0
                for k in range(n):
                    acc += HP[i, k] * H[j, k]
                S[i, j] = acc
        if not _lu(S, piv):
            return 1
        if attempt == 0:
            _copy(e, col)
            _lu_solve(S, piv, col)
            nis = 0.0
            for i in range(m):
                nis += e[i] * col[i]
            sc[_NIS] = nis
            sc[_NIS_MEAN] += (1.0 - math.exp(-dt / cfg[_CHANGE_WINDOW])) * (nis - sc[_NIS_MEAN])
            if not (sc[_SINCE_RESET] >= cfg[_SETTLE] and sc[_NIS_MEAN] > cfg[_CHANGE] * m):
                break
            sc[_CHANGED] = 1.0  # a payload change: the covariance back to the prior
            sc[_NIS_MEAN] = m
            sc[_SINCE_RESET] = 0.0
            for i in range(n):
                for j in range(n):
                    P[i, j] = cfg[_PRIOR2] if i == j else 0.0
    if trace_info < cfg[_MIN_INFO]:
        return 2
    # K = P H^T S^-1 = (S^-1 H P)^T
    K = np.empty((n, m))
    for j in range(n):
        for i in range(m):
            col[i] = HP[i, j]
        _lu_solve(S, piv, col)
        for i in range(m):
            K[j, i] = col[i]
    step = np.empty(n)
    biggest = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(m):
            acc += K[j, i] * e[i]
        step[j] = acc
        biggest = max(biggest, abs(acc))
    if biggest > cfg[_MAX_STEP]:
        for j in range(n):
            step[j] *= cfg[_MAX_STEP] / biggest
    else:  # Joseph form: (I - K H) P (I - K H)^T + r K K^T
        IKH = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                acc = 1.0 if i == j else 0.0
                for k in range(m):
                    acc -= K[i, k] * H[k, j]
                IKH[i, j] = acc
        T = np.zeros((n, n))
        for i in range(n):
            for k in range(n):
                f = IKH[i, k]
                for j in range(n):
                    T[i, j] += f * P[k, j]
        for i in range(n):
            for j in range(i, n):
                acc = 0.0
                for k in range(n):
                    acc += T[i, k] * IKH[j, k]
                for k in range(m):
                    acc += r * K[i, k] * K[j, k]
                P[i, j] = P[j, i] = acc
    for j in range(n):
        theta[j] += step[j]
        estimate[j] = theta[j] * s[j]
    _project(estimate, CONSISTENCY_FLOOR, estimate)
    sc[_SINCE_RESET] += dt
    return 0


class OnlineIdentification:
    """Measured states and applied forces, step by step, into a `PayloadEstimator`.

    Between two measured states (t0, phi0, phid0) and (t1, phi1, phid1) the actuators applied one
    force tau (each control period holds one); the step gives one measurement at its midpoint,

        phi = (phi0 + phi1) / 2,  phid = (phid0 + phid1) / 2,  phiddot = (phid1 - phid0) / dt,
        y = tau - tau_model(phi, phid, phiddot),  H = J^-T Y(phi, phid, phiddot, g),

    with ``model`` the controller's model without a payload. The filter takes the mean of H and of
    y over ``window`` seconds: both are linear in phiddot, so the mean uses the rate difference
    over the whole window, which averages the rate noise a difference over one step amplifies, and
    it costs one filter step per window. `used` low-passes the estimate into the payload a
    controller may use (time constant ``handover``), so that switching to it, or a detected grasp
    or release, changes the forces smoothly.
    """

    #: steps longer than this [s] are gaps in the stream, not measurements
    MAX_STEP = 0.05

    def __init__(
        self, model, estimator: PayloadEstimator, handover: float, window: float = 0.01
    ) -> None:
        if model.payload.mass != 0.0:
            raise ValueError("identification: the model must carry no payload")
        self.model, self.estimator = model, estimator
        self.handover, self.window = float(handover), float(window)
        self._g = np.asarray(model.params.g, dtype=float)
        self._prev: tuple[int, Array, Array] | None = None
        self._H, self._y = np.zeros((6, N_PARAMETERS)), np.zeros(6)
        self._n, self._span = 0, 0.0
        self._used = estimator.estimate

    def restart(self) -> None:
        """Forget the previous state and the window (after a gap, a fault or a clock jump)."""
        self._prev = None

    def step(self, t_ns: int, phi: Array, phid: Array, tau: Array) -> Update | None:
        """One measured state (t, phi, phid) and the force applied over the step that ended at it.

        Returns the filter's `Update` when a window closes, else None (the first state, a gap or
        time going back start a new window).
        """
        prev, self._prev = self._prev, (t_ns, phi, phid)
        if prev is None or not 0 < t_ns - prev[0] <= self.MAX_STEP * 1e9:
            self._n, self._span = 0, 0.0
            return None
        dt = (t_ns - prev[0]) * 1e-9
        phi_m, phid_m = 0.5 * (phi + prev[1]), 0.5 * (phid + prev[2])
        phidd = (phid - prev[2]) / dt
        model = self.model
        y = np.asarray(tau, dtype=float) - model.actuator_forces(phi_m, phid_m, phidd).total
        H = np.linalg.solve(model.jacobian(phi_m).T, regressor(phi_m, phid_m, phidd, self._g))
        if self._n == 0:
            self._H[:], self._y[:] = H, y
        else:
            self._H += H
            self._y += y
        self._n += 1
        self._span += dt
        if self._span < self.window * (1.0 - 1e-9):
            return None
        n, span = self._n, self._span
        self._n, self._span = 0, 0.0
        return self.estimator.update(self._H / n, self._y / n, span)

    def used(self, dt: float) -> Array:
        """The payload to use now (pi, physically consistent).

        The estimate, low-passed over ``dt`` [s] since the last call.
        """
        a = 1.0 - math.exp(-max(dt, 0.0) / self.handover)
        self._used = self._used + a * (self.estimator.estimate - self._used)
        return self._used

    def reset_used(self, pi: Array) -> None:
        """Start the hand-over from pi (the payload used until now)."""
        self._used = np.array(pi, dtype=float)
