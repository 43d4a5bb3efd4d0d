"""The simulated plant: the forward dynamics integrated under held actuator forces.

With the actuator limits, one compiled call per control period (`kernels.plant_step`).

| piece | paper |
|---|---|
| `Plant.step` | phiddot = D^-1 (J^T tau - h - G) (eq 45) by classical RK4, tau held |
| end-stops, speed limit | on the leg lengths (eq 11) and rates (eq 26), phidot = J^-1 ldot |

After every RK4 substep the actuator limits act: a leg beyond a stroke end is put back on it (the
pose by Newton-Raphson on the clipped lengths, from the integrated pose) and stopped if it moves
outwards (inelastic end-stop); a leg faster than ``v_limit`` is slowed to it. Saturating tau at
f_max is the caller's business.

>>> from ckcm_ros.model import CkcmModel
>>> model = CkcmModel()
>>> plant = Plant(model, v_limit=model.params.v_max)
>>> state, flags = plant.step(PlantState(model.home_pose(), np.zeros(6)), np.zeros(6), 1e-3, 2)
>>> state.phi.shape, flags.endstop.shape
((6,), (2,))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .ckcm import CkcmModel

Array = np.ndarray


@dataclass(frozen=True)
class PlantState:
    """Pose phi and Euler-angle rates phidot (..., 6) [m, rad, m/s, rad/s]."""

    phi: Array
    phid: Array


@dataclass(frozen=True)
class PlantLimits:
    """Which actuator limit acted, per substep of a `Plant.step` (..., substeps) bool."""

    endstop: Array  # some leg was beyond a stroke end (and was put back on it)
    speed_limit: Array  # some leg was faster than v_limit (and was slowed to it)


class Plant:
    """The end-effector ``model`` under actuator forces, with stroke end-stops and a speed limit.

    The stroke end-stops ``stroke`` (default the model's (l_min, l_max)) and the leg speed limit
    ``v_limit`` [m/s] (settable); (0, inf) and inf switch the limits off. ``fk_tol``,
    ``fk_max_iter`` are those of the end-stop's FK.
    """

    def __init__(
        self,
        model: CkcmModel,
        v_limit: float,
        stroke: tuple[float, float] | None = None,
        fk_tol: float = 1e-12,
        fk_max_iter: int = 30,
    ) -> None:
        p = model.params
        self.model = model
        lo, hi = stroke if stroke is not None else (p.l_min, p.l_max)
        self._bounds = np.array([lo, hi, v_limit], dtype=float)
        self._fk = float(fk_tol), int(fk_max_iter)

    @property
    def v_limit(self) -> float:
        """The leg speed limit [m/s]."""
        return float(self._bounds[2])

    @v_limit.setter
    def v_limit(self, value: float) -> None:
        self._bounds[2] = value

    def step(
        self, state: PlantState, tau: Array, dt: float, substeps: int = 1
    ) -> tuple[PlantState, PlantLimits]:
        """``substeps`` RK4 steps of dt / substeps under actuator forces tau (..., 6) [N].

        tau is held over dt; each step is followed by the actuator limits; one kernel call. Never
        raises: a singular D or J makes the state non-finite.
        """
        m = self.model
        phi, phid, endstop, fast = kernels.apply(
            kernels.plant_step,
            (state.phi, state.phid, tau),
            m._c,
            m._opt,
            self._bounds,
            float(dt),
            int(substeps),
            *self._fk,
        )
        return PlantState(phi, phid), PlantLimits(endstop, fast)
