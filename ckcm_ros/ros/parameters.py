"""Node parameters declared from one table per node.

Each node owns a tuple of :class:`Param` rows (name, type, default, range, unit, description). The
same rows are used to

* declare the ROS parameters with a ``ParameterDescriptor`` (description, ``FloatingPointRange`` /
  ``IntegerRange``, read-only flag),
* validate every later change in the node's on-set-parameters callback (range, choices, finiteness,
  array length), returning a human-readable reason for a rejection,
* render the markdown tables of ``docs/nodes.md`` and the README (:func:`markdown_table`; the
  generator over every node is ``python -m ckcm_ros.tools.param_docs --markdown``).

The machine parameters ``ckcm.<field>`` come from ``CkcmParams.field_info()`` so that one
definition of the machine serves every node (see :func:`ckcm_table`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ckcm_ros.model import CkcmParams

#: Python types a parameter may have. ``list`` means a list of floats (a ROS double array).
ParamType = type


class ConfigError(Exception):
    """A node's parameters at start-up are invalid; ``str(err)`` says which and why.

    Deliberately not a ValueError: numpy's LinAlgError is one, and a fault at run time is no
    configuration error.
    """


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table."""

    name: str
    type: ParamType
    default: Any
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None  #: required length of a double array
    read_only: bool = False  #: only settable at start-up (params file / -p)
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)

    def validate(self, value: Any) -> str | None:
        """Return None if ``value`` is acceptable, otherwise the reason it is not."""
        if self.type is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"{self.name}: expected a number, got {value!r}"
            values: Sequence[float] = [float(value)]
        elif self.type is int:
            if isinstance(value, bool) or not isinstance(value, int):
                return f"{self.name}: expected an integer, got {value!r}"
            values = [value]
        elif self.type is list:
            try:
                values = [float(v) for v in value]
            except (TypeError, ValueError):
                return f"{self.name}: expected a list of numbers, got {value!r}"
            if self.length is not None and len(values) != self.length:
                return f"{self.name}: expected {self.length} values, got {len(values)}"
        elif self.type is bool:
            if not isinstance(value, bool):
                return f"{self.name}: expected true or false, got {value!r}"
            values = []
        else:  # str
            if not isinstance(value, str):
                return f"{self.name}: expected a string, got {value!r}"
            if self.choices is not None and value not in self.choices:
                return f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
            values = []
        for v in values:
            if not math.isfinite(v):
                return f"{self.name}: {v} is not finite"
            if self.lo is not None and v < self.lo:
                return f"{self.name}: {v} is below the minimum {self.lo} {self.unit}".rstrip()
            if self.hi is not None and v > self.hi:
                return f"{self.name}: {v} is above the maximum {self.hi} {self.unit}".rstrip()
        if self.check is not None:
            return self.check(value)
        return None

    def range_text(self) -> str:
        """Human-readable allowed values for the docs."""
        if self.choices:
            return " / ".join(f"`{c}`" for c in self.choices)
        if self.lo is None and self.hi is None:
            return ""
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"[{lo}, {hi}]"


def ckcm_table(defaults: CkcmParams | None = None, prefix: str = "ckcm.") -> tuple[Param, ...]:
    """Rows for the machine parameters ``ckcm.<field>`` from ``CkcmParams.field_info()``.

    Scalar fields become doubles, vector fields (``I``, ``g``) double arrays of their length. They
    are read-only: set at start-up (the same params file for every node of an arm), never under a
    moving platform, so the nodes of an arm cannot disagree about the machine.
    Cross-field consistency (e.g. ``l_min < l_max``) is checked by constructing ``CkcmParams``,
    see :func:`ckcm_params_from`.
    """
    defaults = defaults or CkcmParams.paper()
    values = defaults.to_dict()
    rows = []
    for name, (description, unit, lo, hi) in CkcmParams.field_info().items():
        default = values[name]
        if isinstance(default, (list, tuple)):
            rows.append(
                Param(
                    prefix + name,
                    list,
                    [float(v) for v in default],
                    description,
                    unit,
                    lo,
                    hi,
                    length=len(default),
                    read_only=True,
                )
            )
        else:
            rows.append(
                Param(
                    prefix + name, float, float(default), description, unit, lo, hi, read_only=True
                )
            )
    return tuple(rows)


def ckcm_params_from(values: Mapping[str, Any], prefix: str = "ckcm.") -> CkcmParams:
    """Build ``CkcmParams`` from parameter values named ``ckcm.<field>``.

    Raises:
        ValueError: naming the field.
    """
    d = {
        k[len(prefix) :]: (list(v) if isinstance(v, (list, tuple)) else v)
        for k, v in values.items()
        if k.startswith(prefix)
    }
    return CkcmParams.from_dict(d)


def _descriptor(p: Param):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    text = p.description + (f" [{p.unit}]" if p.unit else "")
    if p.choices:
        text += " (one of: " + ", ".join(p.choices) + ")"
    d = ParameterDescriptor(description=text, read_only=p.read_only)
    if p.type is float and (p.lo is not None or p.hi is not None):
        d.floating_point_range = [
            FloatingPointRange(
                from_value=-1e300 if p.lo is None else float(p.lo),
                to_value=1e300 if p.hi is None else float(p.hi),
                step=0.0,
            )
        ]
    elif p.type is int and (p.lo is not None or p.hi is not None):
        d.integer_range = [
            IntegerRange(
                from_value=-(2**62) if p.lo is None else int(p.lo),
                to_value=2**62 if p.hi is None else int(p.hi),
                step=1,
            )
        ]
    elif p.type is list and p.length is not None:
        d.additional_constraints = f"exactly {p.length} values" + (
            f", each in {p.range_text()}" if p.range_text() else ""
        )
    return d


def declare(node, table: Iterable[Param]) -> dict[str, Any]:
    """Declare every row on ``node`` and return ``{name: value}`` after overrides.

    An override that is an integer for a double parameter (``m: 20`` in a YAML file) is accepted
    and converted, as a user would expect. An override that fails validation raises ConfigError
    with the reason, so a node never starts with an invalid configuration.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    overrides = getattr(node, "_parameter_overrides", {})
    values = {}
    for p in table:
        ov = overrides.get(p.name)
        if ov is not None and p.type is float and ov.type_ == Parameter.Type.INTEGER:
            overrides[p.name] = Parameter(p.name, Parameter.Type.DOUBLE, float(ov.value))
        if ov is not None and p.type is list and ov.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[p.name] = Parameter(
                p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in ov.value]
            )
        try:
            # an empty list cannot carry its type: declare it statically typed, unset means empty
            default = (
                Parameter.Type.DOUBLE_ARRAY if p.type is list and not p.default else p.default
            )
            value = node.declare_parameter(p.name, default, _descriptor(p)).value
            if value is None:
                value = p.default
        except (InvalidParameterValueException, InvalidParameterTypeException) as err:
            raise ConfigError(f"invalid parameter {p.name}: {err}") from None
        if p.type is list:
            value = [float(v) for v in value]
        reason = p.validate(value)
        if reason is not None:
            raise ConfigError(f"invalid parameter {reason}")
        values[p.name] = value
    return values


def validate_changes(table: Iterable[Param], changes: Mapping[str, Any]) -> str | None:
    """Validate a set of changed values against the table; None if all are acceptable."""
    rows = {p.name: p for p in table}
    for name, value in changes.items():
        p = rows.get(name)
        if p is None:
            continue
        if p.read_only:
            return f"{name} can only be set at start-up"
        if p.type is list:
            value = list(value)
        reason = p.validate(value)
        if reason is not None:
            return reason
    return None


def markdown_table(table: Iterable[Param]) -> str:
    """Render a parameter table as GitHub markdown."""
    lines = [
        "| parameter | type | default | unit | range | description |",
        "|---|---|---|---|---|---|",
    ]
    for p in table:
        tname = {float: "double", int: "int", str: "string", bool: "bool", list: "double[]"}[
            p.type
        ]
        if p.type is float:
            default = f"{p.default:g}"
        elif p.type is list:
            default = "[" + ", ".join(f"{v:g}" for v in p.default) + "]"
        elif p.type is bool:
            default = str(p.default).lower()
        else:
            default = (
                (f"`{p.default}`" if p.default else '`""`') if p.type is str else str(p.default)
            )
        desc = p.description + (" (start-up only)" if p.read_only else "")
        lines.append(
            f"| `{p.name}` | {tname} | {default} | {p.unit} | {p.range_text()} | {desc} |"
        )
    return "\n".join(lines)
