"""`CkcmModel`: one end-effector's kinematics and dynamics behind one small interface.

| method | paper |
|---|---|
| `inverse_kinematics` | eqs (9)-(11) |
| `jacobian` | eqs (26)-(27) |
| `link_angles`, `link_angle_jacobian` | eqs (28)-(31) |
| `forward_kinematics` | Newton-Raphson (the paper's ref [3]), judged by the workspace check |
| `check_workspace` | stroke, joint angle, near-singular (kappa), Euler angles, link verticality |
| `measured_state` | pose (Newton-Raphson FK) and rates (eq 26 solved) of measured leg states |
| `mass_matrix`, `velocity_term`, `gravity_term` | D, h, G of eq (45) |
| `cartesian_forces` | eq (45) split into its terms |
| `actuator_forces` | eq (56) corrected: F = J^T tau, tau = J^-T F; eq (57) if simplified |
| `forward_dynamics` | phiddot = D^-1 (J^T tau - h - G) |

Poses phi = (x, y, z, alpha, beta, gamma) [m, rad], rates are Euler-angle rates; all arrays
batched (any leading shape). The hot methods call the compiled batch kernels of `kernels` through
`kernels.apply` (one code path for a pose and a batch: a pose is a batch of one); the leg
quantities of `legs`, the link angles and the energies use the numpy reference
implementation (`kinematics`, `dynamics`). The simulated plant (integrator and actuator limits) is
`plant.Plant`.

The defaults are the physically exact model: ``link_model="point_mass"`` (each link a point mass
on its axis, with the azimuth rate) and ``platform_inertia="body"`` (Euler's equations in the
payload frame). The paper's choices, ``"paper"`` and ``"paper"``, stay available (the paper
reproduction names them); the ``"paper"`` link model is singular where a link is vertical, so with
it the workspace check also keeps every link `dynamics.LEG_TILT_MIN` away from the vertical.

Singular poses in a batch: the batch methods never fail for a batch (leading shape not empty); a
pose whose values cannot be computed gets NaN, marked by `ForceSplit.ok` (or a NaN row of
phiddot). A single pose (6,) raises `numpy.linalg.LinAlgError` instead, as numpy's solve does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import dynamics as dyn
from . import kernels
from . import payload as pl
from .geometry import attachment_points
from .kinematics import FKResult, LegState, WorkspaceReport
from .params import CkcmParams
from .payload import RigidPayload

Array = np.ndarray
_ZERO6 = np.zeros(6)
_EYE6 = np.eye(6)


class MeasuredState(NamedTuple):
    """The state behind measured leg lengths and rates (`CkcmModel.measured_state`), per pose."""

    pose: Array  # (..., 6) FK solution (canonical angles), or its best iterate
    phid: Array  # (..., 6) J^-1 ldot at pose (non-finite where J is singular)
    converged: Array  # (...,) bool: the solve converged *and* the pose is in the workspace
    residual: Array  # (...,) max abs(l(pose) - l*) [m]
    cond: Array  # (...,) kappa at pose, the singularity measure (inf where singular)
    #: (...,) bool: pose passes check_workspace (the stroke within the FK tolerance); False on an
    #: assembly mode outside the workspace (e.g. the mirror pose through the base plane)
    in_workspace: Array
    iterations: Array  # (...,) Newton steps taken


class CkcmModel:
    """Kinematics and Lagrangian dynamics of the CKCM end-effector for one parameter set.

    >>> model = CkcmModel(CkcmParams.paper())
    >>> phi = model.home_pose()
    >>> bool(np.allclose(model.forward_kinematics(model.inverse_kinematics(phi)), phi))
    True
    """

    def __init__(
        self,
        params: CkcmParams | None = None,
        link_model: str = "point_mass",
        platform_inertia: str = "body",
        payload: RigidPayload | None = None,
    ) -> None:
        if link_model not in dyn.LINK_MODELS:
            raise ValueError(f"link_model must be one of {dyn.LINK_MODELS}, got {link_model!r}")
        if platform_inertia not in dyn.PLATFORM_INERTIAS:
            raise ValueError(
                f"platform_inertia must be one of {dyn.PLATFORM_INERTIAS}, "
                f"got {platform_inertia!r}"
            )
        self.params = params if params is not None else CkcmParams.paper()
        self.link_model = link_model
        self.platform_inertia = platform_inertia
        # the grasped rigid body on the platform (`payload`; none: nothing grasped)
        self._pi = (payload if payload is not None else RigidPayload()).parameters()
        p = self.params
        self.a, self.b = attachment_points(p.r_A, p.r_B, p.theta_A, p.theta_B)
        self._mp = dyn.MassProperties(
            m=p.m, M=p.M, d0=p.d0, d1=p.d1, inertia=np.asarray(p.I), g=np.asarray(p.g)
        )
        self._c = kernels.constants(self.a, self.b, p.m, p.M, p.d0, p.d1, p.I, p.g, self._pi)
        self._opt = kernels.options(link_model, platform_inertia)
        #: kernels.forces options, indexed by 2 * simplified + actuator
        self._force_opt = tuple(
            kernels.options(link_model, platform_inertia, s, a)
            for s in (False, True)
            for a in (False, True)
        )
        self._home = self.home_pose()
        #: kernels.workspace bounds and the side of the payload (see kinematics.check_workspace)
        self._ws_bounds = np.array(
            [p.l_min, p.l_max, p.joint_angle_max, p.cond_max, dyn.LEG_TILT_MIN[link_model]]
        )
        self._side = -1.0 if p.z_home < 0 else 1.0

    def __repr__(self) -> str:
        return (
            f"CkcmModel(link_model={self.link_model!r}, "
            f"platform_inertia={self.platform_inertia!r}, payload={self.payload}, "
            f"{self.params})"
        )

    def with_params(self, **changes) -> CkcmModel:
        """The same model options with some parameters changed."""
        return CkcmModel(
            self.params.replace(**changes), self.link_model, self.platform_inertia, self.payload
        )

    def with_payload(self, payload: RigidPayload | None) -> CkcmModel:
        """The same model carrying another grasped payload (None: nothing grasped)."""
        return CkcmModel(self.params, self.link_model, self.platform_inertia, payload)

    @property
    def payload(self) -> RigidPayload:
        """The grasped payload the dynamics include."""
        return RigidPayload.from_parameters(self._pi)

    def carry(self, pi: Array) -> None:
        """Carry the payload of inertial parameters pi (10,) from now on, in place.

        An adaptive controller changes its payload every step without building a model.
        """
        self._pi[:] = pi
        self._c[kernels.PAYLOAD_SLICE] = self._pi

    def with_gravity(self, g) -> CkcmModel:
        """The same model under another gravity vector in {B} (a tilted slave arm)."""
        return self.with_params(g=tuple(np.asarray(g, dtype=float)))

    def home_pose(self) -> Array:
        """The home pose: payload centroid at (0, 0, z_home), platforms parallel."""
        return np.array([0.0, 0.0, self.params.z_home, 0.0, 0.0, 0.0])

    # -- kinematics ------------------------------------------------------------------------------
    def legs(self, phi: Array) -> LegState:
        """All leg quantities at phi (shared by the methods below)."""
        return LegState(self.a, self.b, phi)

    def inverse_kinematics(self, phi: Array) -> Array:
        """Eqs (9)-(11): actuator lengths (..., 6) [m]."""
        return kernels.apply(kernels.legs, (phi, _ZERO6, _ZERO6), self._c)[0]

    def jacobian(self, phi: Array) -> Array:
        """Eqs (26)-(27): J = dl/dphi (..., 6, 6)."""
        return kernels.apply(kernels.legs, (phi, _ZERO6, _ZERO6), self._c)[1]

    def actuator_state(self, phi: Array, phid: Array) -> tuple[Array, Array]:
        """(l, ldot) from one leg evaluation: eqs (9)-(11) and eq (26) ldot = J phidot."""
        l, _, ldot, _ = kernels.apply(kernels.legs, (phi, phid, _ZERO6), self._c)
        return l, ldot

    def link_angles(self, phi: Array) -> Array:
        """Eq (28): link elevation angles theta_i (..., 6) [rad]."""
        return self.legs(phi).theta

    def link_angle_jacobian(self, phi: Array) -> Array:
        """Eqs (30)-(31): dtheta/dphi (..., 6, 6)."""
        return self.legs(phi).T

    def actuator_velocities(self, phi: Array, phid: Array) -> Array:
        """Eq (26): ldot = J phidot."""
        return kernels.apply(kernels.legs, (phi, phid, _ZERO6), self._c)[2]

    def actuator_accelerations(self, phi: Array, phid: Array, phidd: Array) -> Array:
        """Lddot = J phiddot + Jdot phidot."""
        return self.actuator_rates(phi, phid, phidd)[1]

    def actuator_rates(self, phi: Array, phid: Array, phidd: Array) -> tuple[Array, Array]:
        """(ldot, lddot) from one leg evaluation.

        ldot = J phidot (eq 26), lddot = J phiddot + Jdot phidot.
        """
        return kernels.apply(kernels.legs, (phi, phid, phidd), self._c)[2:]

    def forward_kinematics(
        self,
        lengths: Array,
        guess: Array | None = None,
        full_output: bool = False,
        tol: float = 1e-12,
        max_iter: int = 30,
    ) -> Array | FKResult:
        """Pose from actuator lengths by Newton-Raphson, from ``guess`` (default: home pose).

        Its angles are canonical (`geometry.canonical_euler`: beta in [-pi/2, pi/2], alpha and
        gamma in (-pi, pi]).

        Returns the pose (..., 6); with ``full_output`` an `FKResult` with convergence information:
        Newton finds the assembly mode its guess leads to, so the result is judged by
        `check_workspace` (the stroke within ``tol``): ``in_workspace`` says whether it passes, and
        ``converged`` is True only where the solve converged to a pose inside the workspace (never
        on the mirror pose through the base plane, for example). Never raises and never returns
        NaN (a failed solve keeps its last finite iterate).
        """
        ms = self.measured_state(
            lengths, _ZERO6, self._home if guess is None else guess, tol, max_iter
        )
        if not full_output:
            return ms.pose
        return FKResult(ms.pose, ms.converged, ms.iterations, ms.residual, ms.in_workspace)

    def check_workspace(self, phi: Array) -> WorkspaceReport:
        """Which limit each pose violates, as `kinematics.check_workspace`.

        From one `kernels.workspace` call: stroke, universal-joint angle, near a singularity of the
        mechanism (kappa > cond_max, `WorkspaceReport.cond`), near the Euler-angle singularity beta
        = +-90 deg (cond(V) > cond_max), and a link within the link model's verticality margin
        (`dynamics.LEG_TILT_MIN`: the ``"paper"`` model only).
        """
        out = kernels.apply(
            kernels.workspace, (phi,), self._c, self._home, self._ws_bounds, self._side
        )
        return WorkspaceReport(*out)

    def in_workspace(self, phi: Array) -> Array:
        """``check_workspace(phi).ok`` (...,) alone, from the smaller `kernels.in_workspace`."""
        return kernels.apply(kernels.in_workspace, (phi,), self._c, self._ws_bounds, self._side)

    def measured_state(
        self, lengths: Array, rates: Array, guess: Array, tol: float = 1e-12, max_iter: int = 30
    ) -> MeasuredState:
        """Pose and rates from measured actuator lengths and rates (..., 6), in one kernel call.

        The Newton-Raphson of `forward_kinematics` from ``guess``, then at its pose the workspace
        check (``in_workspace``, kappa as ``cond``) and phidot = J^-1 ldot. Never raises (see
        `MeasuredState`).
        """
        return MeasuredState(
            *kernels.apply(
                kernels.measured_state,
                (lengths, rates, guess),
                self._c,
                self._ws_bounds,
                self._side,
                float(tol),
                int(max_iter),
            )
        )

    def workspace_reasons(self, phi: Array) -> list[str]:
        """Why one pose is outside the workspace (empty list when it is inside)."""
        p = self.params
        limits = {
            "l_min": p.l_min,
            "l_max": p.l_max,
            "joint_angle_max": p.joint_angle_max,
            "cond_max": p.cond_max,
            "leg_tilt_min": float(self._ws_bounds[4]),
        }
        return self.check_workspace(phi).reasons(limits)

    # -- dynamics --------------------------------------------------------------------------------
    def mass_matrix(self, phi: Array) -> Array:
        """D(phi) (..., 6, 6): column k is the inertial term of eq (45) at phiddot = e_k."""
        phi = np.asarray(phi, dtype=np.float64)[..., None, :]
        columns = self.cartesian_forces(phi, _ZERO6, _EYE6, simplified=True).inertial
        return np.ascontiguousarray(np.swapaxes(columns, -1, -2))

    def velocity_term(self, phi: Array, phid: Array) -> Array:
        """h(phi, phidot) (..., 6): centrifugal and Coriolis forces (the term of eq 45)."""
        return self.cartesian_forces(phi, phid, _ZERO6).velocity

    def gravity_term(self, phi: Array) -> Array:
        """G(phi) (..., 6) (the term of eq 45)."""
        return self.cartesian_forces(phi, _ZERO6, _ZERO6, simplified=True).gravity

    def kinetic_energy(self, phi: Array, phid: Array) -> Array:
        """K (eq 39, corrected, and the grasped payload's) (...,) [J]."""
        return dyn.kinetic_energy(
            self.legs(phi), phid, self._mp, self.link_model, self.platform_inertia
        ) + pl.kinetic_energy(phi, phid, self._pi)

    def potential_energy(self, phi: Array) -> Array:
        """P (eq 43, any gravity vector, and the grasped payload's) (...,) [J]."""
        return dyn.potential_energy(self.legs(phi), self.b, self._mp) + pl.potential_energy(
            phi, self.params.g, self._pi
        )

    def cartesian_forces(
        self, phi: Array, phid: Array, phidd: Array, simplified: bool = False
    ) -> dyn.ForceSplit:
        """Eq (45) split into inertial, velocity-product and gravity terms.

        Eq (57) if ``simplified``.
        """
        terms = kernels.apply(
            kernels.forces, (phi, phid, phidd), self._c, self._force_opt[2 * simplified]
        )
        return dyn.ForceSplit(*terms[:4])

    def actuator_forces(
        self, phi: Array, phid: Array, phidd: Array, simplified: bool = False
    ) -> dyn.ForceSplit:
        """Actuator forces tau [N] per term: tau = J^-T F (eq 56 corrected), by LU per pose.

        From F = J^T tau (virtual work).

        In a batch, a pose where J is singular gets NaN in every term (`ForceSplit.ok` is False
        there) and the others their values; a single singular pose (6,) raises
        `numpy.linalg.LinAlgError`.
        """
        *tau, ok = kernels.apply(
            kernels.forces, (phi, phid, phidd), self._c, self._force_opt[2 * simplified + 1]
        )
        if ok.ndim == 0 and not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return dyn.ForceSplit(*tau)

    def forward_dynamics(self, phi: Array, phid: Array, tau: Array) -> Array:
        """Phiddot = D^-1 (J^T tau - h - G) for actuator forces tau (..., 6).

        In a batch, a pose where D is singular gets a NaN row and the others their values; a
        single singular pose (6,) raises `numpy.linalg.LinAlgError`.
        """
        phidd, ok = kernels.apply(kernels.forward_dynamics, (phi, phid, tau), self._c, self._opt)
        if ok.ndim == 0 and not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return phidd
