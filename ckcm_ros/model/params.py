"""Machine parameters of the CKCM end-effector, named with the paper's symbols.

`CkcmParams.paper()` gives the parameter set of eq (58) of Nguyen & Pooran (1989) plus documented
defaults for what the paper leaves out (see docs/paper_errata.md, "What the paper does not say"):

* ``l_s`` -- length of the stationary part of a link (eq 41: d0 = l_s / 2),
* ``I``   -- principal inertias of the payload platform (eq 24),
* ``z_home`` -- the home height of the payload: section 4 tracks the ellipse "on a horizontal plane
  below the base platform", so the payload hangs below the base (negative z in the base frame {B}),
* the actuator limits of a ball-screw / stepper actuator: stroke, speed, acceleration, force, and
  the universal-joint angle limit, plus a condition-number bound that marks near-singular poses (it
  bounds the mechanism's dimensionless measure kappa of `kinematics.conditioning` and the Euler
  angles' cond(V) of `geometry.euler_conditioning`).

All values are SI (metres, kilograms, seconds, radians). Invalid values raise `ValueError` naming
the field. The same values load from ``config/ckcm_params.yaml`` (a ROS 2 params file, keys
``ckcm.<field>``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

#: The key under ``ros__parameters`` that holds the machine parameters in a ROS params file.
PARAM_NAMESPACE = "ckcm"


def _f(default, description: str, unit: str, lo: float, hi: float, *, strict_lo: bool = False):
    """A dataclass field carrying its description, unit and valid range.

    The ROS bridge uses them.
    """
    meta = {"description": description, "unit": unit, "lo": lo, "hi": hi, "strict_lo": strict_lo}
    if isinstance(default, tuple):
        return field(default=default, metadata=meta)
    return field(default=float(default), metadata=meta)


@dataclass(frozen=True)
class CkcmParams:
    """Parameters of one CKCM end-effector (paper eqs 1-4, 40-43, 58)."""

    m: float = _f(20.0, "total mass of one link (eq 42)", "kg", 0.0, 1e4, strict_lo=True)
    m1: float = _f(4.4, "mass of the moving part of one link (eq 42)", "kg", 0.0, 1e4)
    M: float = _f(30.0, "mass of the payload platform", "kg", 0.0, 1e4, strict_lo=True)
    r_A: float = _f(
        0.7, "radius of the payload platform joint circle (eq 3)", "m", 0.0, 100.0, strict_lo=True
    )
    r_B: float = _f(
        0.8, "radius of the base platform joint circle (eq 4)", "m", 0.0, 100.0, strict_lo=True
    )
    theta_A: float = _f(
        math.radians(30.0),
        "angle between joints A1 and A2 (eq 2)",
        "rad",
        0.0,
        math.radians(120.0),
        strict_lo=True,
    )
    theta_B: float = _f(
        math.radians(94.0),
        "angle between joints B1 and B2 (eq 2)",
        "rad",
        0.0,
        math.radians(120.0),
        strict_lo=True,
    )
    l_s: float = _f(
        0.5, "length of the stationary part of a link (eq 41, not in the paper)", "m", 0.0, 100.0
    )
    I: tuple = _f(
        (4.21875, 4.21875, 8.4375),
        "principal inertias I1, I2, I3 of the payload platform (eq 24, not in the "
        "paper: a thin uniform 30 kg disc of radius 0.75 m, M r^2/4 and M r^2/2, 5 cm "
        "beyond the r_A = 0.7 m joint circle)",
        "kg m^2",
        0.0,
        1e4,
        strict_lo=True,
    )
    g: tuple = _f(
        (0.0, 0.0, -9.81), "gravity vector in the base frame {B}", "m/s^2", -100.0, 100.0
    )
    z_home: float = _f(
        -0.6,
        "home height of the payload centroid in {B} (negative: below the base)",
        "m",
        -100.0,
        100.0,
    )
    l_min: float = _f(
        0.35, "shortest actuator length (stroke end)", "m", 0.0, 100.0, strict_lo=True
    )
    l_max: float = _f(
        1.35, "longest actuator length (stroke end)", "m", 0.0, 100.0, strict_lo=True
    )
    v_max: float = _f(
        0.17,
        "actuator speed limit (the paper's fastest case, 17 cm/s)",
        "m/s",
        0.0,
        100.0,
        strict_lo=True,
    )
    a_max: float = _f(2.0, "actuator acceleration limit", "m/s^2", 0.0, 1e4, strict_lo=True)
    j_max: float = _f(
        20.0,
        "actuator jerk limit (motion generation: the rate of change of the actuator acceleration)",
        "m/s^3",
        0.0,
        1e6,
        strict_lo=True,
    )
    f_max: float = _f(2000.0, "actuator force limit", "N", 0.0, 1e7, strict_lo=True)
    joint_angle_max: float = _f(
        math.radians(70.0),
        "universal-joint angle limit, between a link and the normal of the platform it joins",
        "rad",
        0.0,
        math.pi / 2,
        strict_lo=True,
    )
    cond_max: float = _f(
        200.0,
        "largest condition number accepted: kappa of the mechanism "
        "(unit-free) and cond(V) of the Euler angles (near-singular beyond)",
        "1",
        1.0,
        1e12,
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name in ("I", "g"):
                try:
                    vec = tuple(float(v) for v in value)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"CkcmParams.{f.name} must be 3 numbers, got {value!r}"
                    ) from None
                if len(vec) != 3:
                    raise ValueError(f"CkcmParams.{f.name} must have 3 components, got {len(vec)}")
                object.__setattr__(self, f.name, vec)
                values: tuple[float, ...] = vec
            else:
                try:
                    scalar = float(value)
                except (TypeError, ValueError):
                    raise ValueError(
                        f"CkcmParams.{f.name} must be a number, got {value!r}"
                    ) from None
                object.__setattr__(self, f.name, scalar)
                values = (scalar,)
            lo, hi, strict = f.metadata["lo"], f.metadata["hi"], f.metadata["strict_lo"]
            for v in values:
                if not math.isfinite(v):
                    raise ValueError(f"CkcmParams.{f.name} must be finite, got {value!r}")
                if v < lo or (strict and v == lo) or v > hi:
                    bound = f"> {lo}" if strict else f">= {lo}"
                    raise ValueError(
                        f"CkcmParams.{f.name} = {value!r} is out of range ({bound} and <= {hi})"
                    )
        if self.m1 > self.m:
            raise ValueError(f"CkcmParams.m1 = {self.m1} exceeds the link mass m = {self.m}")
        if self.l_min >= self.l_max:
            raise ValueError(f"CkcmParams.l_min = {self.l_min} must be below l_max = {self.l_max}")

    # -- construction -----------------------------------------------------------------------------
    @classmethod
    def paper(cls, **overrides: Any) -> CkcmParams:
        """Eq (58) with the documented defaults for the rest; keyword overrides replace fields."""
        return cls(**overrides)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> CkcmParams:
        """Build from a mapping of field names; unknown keys raise `ValueError` naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"unknown CkcmParams field(s): {', '.join(unknown)}")
        return cls(**dict(values))

    @classmethod
    def from_yaml(cls, path: str | Path) -> CkcmParams:
        """Load from a ROS 2 params file: ``<node or /**>: ros__parameters: ckcm: {field: value}``.

        The first node section holding a ``ckcm`` table is used; a plain ``{field: value}`` file
        works too.
        """
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
        if not isinstance(doc, Mapping):
            raise ValueError(f"{path}: expected a mapping at the top level")
        for section in doc.values():
            if isinstance(section, Mapping):
                table = (section.get("ros__parameters") or {}).get(PARAM_NAMESPACE)
                if isinstance(table, Mapping):
                    return cls.from_dict(table)
        return cls.from_dict(doc)

    def to_dict(self) -> dict[str, Any]:
        """Field name -> value (vectors as lists).

        This is the layout of the ``ckcm`` table in the params file.
        """
        return {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(self).items()
        }

    def replace(self, **changes: Any) -> CkcmParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_info(cls) -> dict[str, tuple[str, str, float, float]]:
        """Field name -> (description, unit, lower bound, upper bound).

        For parameter declarations and docs.
        """
        return {
            f.name: (
                f.metadata["description"],
                f.metadata["unit"],
                f.metadata["lo"],
                f.metadata["hi"],
            )
            for f in dataclasses.fields(cls)
        }

    # -- derived quantities (eqs 40-42) -----------------------------------------------------------
    @property
    def d0(self) -> float:
        """Eq (41): d0 = l_s / 2."""
        return 0.5 * self.l_s

    @property
    def d1(self) -> float:
        """Eq (42): d1 = m1 / (2 m)."""
        return self.m1 / (2.0 * self.m)
