"""Independent energies of a rigid body fixed to the payload frame {A} (for test_payload.py).

Written from the physics, not from ckcm_ros.model.payload: the centre of mass p = x + R c moves
with the velocity taken numerically (complex step), the angular velocity in {A} comes from R^T
Rdot, and

    K = 1/2 M |pdot|^2 + 1/2 w^T I_c w,     P = -M g.p.

The generalised force is then the numerical Euler-Lagrange evaluation of reference.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .reference import EulerLagrange, directional_rate, rotation, vee


@dataclass(frozen=True)
class ReferencePayload(EulerLagrange):
    """A body: mass ``mass``, centre ``com`` in {A}, inertia ``inertia_c`` (3, 3) about it."""

    mass: float
    com: tuple
    inertia_c: tuple
    g: tuple

    def centre(self, phi):
        """P = x + R c, complex-safe and batched."""
        return phi[..., :3] + rotation(phi[..., 3:]) @ np.asarray(self.com)

    def kinetic_energy(self, phi, phid):
        phi, phid = np.asarray(phi, dtype=float), np.asarray(phid, dtype=float)
        pdot = directional_rate(self.centre, phi, phid)
        R = rotation(phi[..., 3:])
        Rdot = directional_rate(lambda p: rotation(p[..., 3:]), phi, phid)
        w = vee(np.swapaxes(R, -1, -2) @ Rdot)  # in {A}: w^ = R^T Rdot
        Iw = np.einsum("ij,...j->...i", np.asarray(self.inertia_c), w)
        return 0.5 * self.mass * np.sum(pdot * pdot, axis=-1) + 0.5 * np.sum(w * Iw, axis=-1)

    def potential_energy(self, phi):
        return -self.mass * (self.centre(np.asarray(phi)) @ np.asarray(self.g))

    def reference_step(self, phi) -> float:
        return 1e-3
