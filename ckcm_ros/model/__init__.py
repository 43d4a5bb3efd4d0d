"""The numeric core of ckcm_ros: the CKCM end-effector of Nguyen & Pooran (1989), batched.

Modules, in the order of the paper:

* `params`     -- `CkcmParams`, eq (58) and the documented defaults (no ROS import anywhere in this
  package)
* `geometry`   -- eqs (1)-(4), (19), (32)-(36): joints, rotation, angular velocity, quaternions
* `kinematics` -- eqs (9)-(11), (18), (26)-(31): IK, Jacobians, FK by Newton-Raphson, workspace and
  the singularity measure kappa
* `dynamics`   -- eqs (37)-(57): D, h, G from the energies (39), (43) (docs/paper_errata.md)
* `kernels`    -- the same physics compiled with numba (batch kernels, one pose = a batch of one,
  any leading shape through `kernels.apply`), which `CkcmModel` calls; `kinematics` and `dynamics`
  are the numpy reference it is tested against. Importing compiles every kernel (explicit
  signatures) or loads it from numba's cache, so the first call does not compile.
* `ckcm`       -- `CkcmModel`, the interface the nodes and tools use
* `trajectory` -- eq (55): the ellipse with its time law, and limit-respecting point-to-point moves

Built on them:

* `motion`     -- jerk-limited time-optimal motion (Ruckig), limits mapped through J (eq 26)
* `teleop`     -- the master stream as a moving target
* `controller` -- the computed-torque law of the inverse-dynamics node (eqs 45, 56)
* `plant`      -- the simulated plant: RK4, end-stops and the speed limit
* `wire`       -- quaternions and angular rates to and from eq (19)'s angles, compiled
* `names`      -- the force-term and actuator names
* `payload`    -- a grasped rigid body: its force Y pi, linear in 10 parameters (docs/payload.md)
* `payload_estimator` -- its online identification (a Kalman filter)
* `excitation` -- a motion that excites the 10 parameters within the actuator limits
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .ckcm import CkcmModel, MeasuredState
    from .dynamics import ForceSplit
    from .geometry import canonical_euler, wrap_angle
    from .kinematics import FKResult, WorkspaceReport
    from .params import CkcmParams

#: the names this package exports, each with its module: imported on first use (PEP 562), so that
#: a tool that needs only `CkcmParams` does not load numba and every compiled kernel (0.8 s)
_EXPORTS = {
    "CkcmModel": "ckcm",
    "MeasuredState": "ckcm",
    "ForceSplit": "dynamics",
    "canonical_euler": "geometry",
    "wrap_angle": "geometry",
    "FKResult": "kinematics",
    "WorkspaceReport": "kinematics",
    "CkcmParams": "params",
}

# a literal list, as flake8 and ruff need to see the imports above as exports; `test_layers` checks
# that it names the keys of _EXPORTS
__all__ = [
    "CkcmModel",
    "CkcmParams",
    "FKResult",
    "ForceSplit",
    "MeasuredState",
    "WorkspaceReport",
    "canonical_euler",
    "wrap_angle",
]


def __getattr__(name: str):
    """An exported name, imported from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value
    return value
