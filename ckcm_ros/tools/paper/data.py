"""The published numbers of Nguyen & Pooran (1989), section 4, and what they alone tell.

Tables 1 and 2 are copied from the paper's text; the paper does not say which actuator
they show (presumably actuator 1). Nothing here depends on our model: these are the figures the
report puts beside ours, and a small analysis of their internal consistency (`published_shares`,
`fit_uniform_rate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray


@dataclass(frozen=True)
class PublishedTable:
    """A force table of the paper: rows t [s], inertial, velocity products, gravity, total [N]."""

    name: str
    speed: float  # the stated peak actuator speed Vmax [m/s]
    duration: float  # the stated time to track the path [s]
    step: float  # the time step between rows [s]
    rows: tuple

    @property
    def array(self) -> Array:
        """(rows, 5) float array: t, inertial, velocity, gravity, total."""
        return np.array(self.rows, dtype=float)


TABLE_1 = PublishedTable(
    "Table 1",
    0.007,
    3.0,
    0.5,
    (
        (0.0, 0.000, 0.000, 2.096e1, 2.096e1),
        (0.5, -2.827e-1, -1.869e-3, 1.972e1, 1.944e1),
        (1.0, -2.403e-1, -1.743e-3, 1.657e1, 1.632e1),
        (1.5, -1.744e-1, -1.286e-3, 1.183e1, 1.165e1),
        (2.0, -9.140e-2, -6.475e-4, 5.973, 5.881),
        (2.5, 4.270e-4, -5.454e-5, -4.287e-1, -4.283e-1),
        (3.0, 9.220e-2, 2.735e-4, -6.778, -6.685),
    ),
)

TABLE_2 = PublishedTable(
    "Table 2",
    0.17,
    0.5,
    0.1,
    (
        (0.0, 0.000, 0.000, 2.096e1, 2.096e1),
        (0.1, -3.696e1, -2.616e-1, 5.973, -3.125e1),
        (0.2, 9.671e1, -9.213e-2, -1.701e1, 7.961e1),
        (0.3, 9.687e1, -7.359e-1, -1.689e1, 7.924e1),
        (0.4, -3.661e1, 7.624e-2, 6.827, -2.970e1),
        (0.5, -1.198e2, -6.558e-1, 2.096e1, -9.950e1),
    ),
)

TABLES = (TABLE_1, TABLE_2)

#: section 4.1: "the force contribution from the Coriolis and centrifugal terms remains about 1 %"
#: and the inertial contribution "jumps from 1 % in Table 1 to about 100 % in Table 2"
CLAIMED_VELOCITY_SHARE = 0.01
CLAIMED_INERTIAL_SHARES = (0.01, 1.0)


@dataclass(frozen=True)
class PublishedShares:
    """Shares of one published table: max over rows of abs(term) / max over rows of abs(total)."""

    inertial: float
    velocity: float
    sum_residual: float  # max abs(inertial + velocity + gravity - total) over the rows [N]


def published_shares(table: PublishedTable) -> PublishedShares:
    """The paper's own shares, from its table the way the report computes ours (peak ratio)."""
    a = table.array
    peak_total = np.max(np.abs(a[:, 4]))
    return PublishedShares(
        inertial=float(np.max(np.abs(a[:, 1])) / peak_total),
        velocity=float(np.max(np.abs(a[:, 2])) / peak_total),
        sum_residual=float(np.max(np.abs(a[:, 1] + a[:, 2] + a[:, 3] - a[:, 4]))),
    )


@dataclass(frozen=True)
class UniformRateFit:
    """gravity(t) ~ G0 cos(w t): the gravity column read as a constant-rate revolution."""

    omega: float  # fitted angular rate [rad/s]
    period: float  # 2 pi / omega: implied time for one revolution [s]
    rms_residual: float  # [N]
    amplitude: float  # G0 = gravity at t = 0 [N]


def fit_uniform_rate(table: PublishedTable, grid: int = 200_001) -> UniformRateFit:
    """Least-squares angular rate w of gravity(t) = G0 cos(w t), below the Nyquist rate pi / step.

    Deterministic (a fixed grid), no model involved: it only asks whether the published gravity
    column looks like a component that varies with x = 5 cm cos(w t) on an ellipse run at constant
    rate.
    """
    a = table.array
    t, gravity = a[:, 0], a[:, 3]
    g0 = gravity[0]
    omegas = np.linspace(1e-3, np.pi / table.step, grid)
    residual = np.sum((gravity[None, :] - g0 * np.cos(omegas[:, None] * t[None, :])) ** 2, axis=1)
    k = int(np.argmin(residual))
    w = float(omegas[k])
    return UniformRateFit(
        omega=w,
        period=2.0 * np.pi / w,
        rms_residual=float(np.sqrt(residual[k] / t.size)),
        amplitude=float(g0),
    )
