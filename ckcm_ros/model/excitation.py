"""An exciting trajectory for payload identification, inside the actuator limits.

Each coordinate k of phi moves about the home pose as

    phi_k(t) = home_k + A_k (1 - cos(n_k w0 t))^2,    w0 = 2 pi / period,

with distinct harmonics n_k, so that the six motions are independent over one period; every term
starts and ends at rest with zero acceleration (t = 0 and t = period). Translations excite M and
M c through the linear accelerations, rotations about three axes excite M c against gravity and
I_O through the angular accelerations and the gyroscopic products (`payload.regressor`).
The amplitudes are scaled down until the peak actuator speed and acceleration (eq 26) are within
``speed_share`` of v_max and a_max, and every sample must pass the workspace check.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .ckcm import CkcmModel

Array = np.ndarray

#: harmonics of the six coordinates (x, y, z, alpha, beta, gamma)
HARMONICS = (2, 3, 5, 4, 6, 7)
#: largest amplitudes before scaling: 3 cm and 0.12 rad
AMPLITUDES = (0.03, 0.03, 0.03, 0.12, 0.12, 0.12)
_SAMPLES = 2001


class Excitation:
    """phi(t), phidot(t), phiddot(t) of the module docstring, periodic with ``period`` [s]."""

    def __init__(
        self, home: Sequence[float] | Array, amplitudes: Sequence[float] | Array, period: float
    ) -> None:
        self.home = np.asarray(home, dtype=float)
        self.amplitudes = np.asarray(amplitudes, dtype=float)
        self.period = float(period)
        self.duration = self.period  # one period (model.motion's Motion)
        self._w = 2.0 * np.pi / self.period * np.asarray(HARMONICS, dtype=float)

    def sample(self, t) -> tuple[Array, Array, Array]:
        """(phi, phidot, phiddot) at times t (...,), each (..., 6)."""
        x = self._w * np.asarray(t, dtype=float)[..., None]
        c, s = np.cos(x), np.sin(x)
        u = 1.0 - c
        A, w = self.amplitudes, self._w
        return (self.home + A * u * u, 2.0 * A * w * u * s, 2.0 * A * w * w * (s * s + u * c))


def excitation(
    model: CkcmModel,
    period: float = 5.0,
    speed_share: float = 0.9,
    amplitudes: Sequence[float] = AMPLITUDES,
) -> Excitation:
    """The excitation about the model's home pose, scaled into ``speed_share`` of v_max and a_max.

    Raises ValueError if a sample leaves the workspace.
    """
    p = model.params
    exc = Excitation(model.home_pose(), amplitudes, period)
    t = np.linspace(0.0, period, _SAMPLES)
    for _ in range(8):  # the peaks are nearly linear in the amplitude: a few rounds converge
        phi, phid, phidd = exc.sample(t)
        ld, ldd = model.actuator_rates(phi, phid, phidd)
        ratio = max(np.max(np.abs(ld)) / p.v_max, np.max(np.abs(ldd)) / p.a_max) / speed_share
        if ratio <= 1.0:
            break
        exc = Excitation(exc.home, exc.amplitudes / min(ratio, 4.0), period)
    phi = exc.sample(t)[0]
    outside = np.flatnonzero(~np.asarray(model.check_workspace(phi).ok))
    if outside.size:
        k = int(outside[0])
        raise ValueError(
            f"excitation: the trajectory leaves the workspace at t = {t[k]:.3f} s: "
            + "; ".join(model.workspace_reasons(phi[k]))
        )
    return exc
