"""A `teleop_core.parameters` table declared on an rclpy node.

Every parameter gets a full `ParameterDescriptor` (description, range or choices, read-only
with its reason). Bad values are rejected at declaration (`ConfigError`: the process exits
with status 2 and one line on stderr) and at run time (the set-parameters call fails with the
reason); accepted run-time changes reach the node through its `apply` callback.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from teleop_core.errors import ConfigError
from teleop_core.parameters import Applier, Param, Validator, Value, Values

UNBOUNDED = sys.float_info.max
"""Upper bound of an open range: rclpy accepts +inf at an infinite bound, the largest float
rejects it like any other out-of-range value."""


def descriptor(self: Param) -> ParameterDescriptor:
    """The ROS descriptor: description, range or choices, read-only and its reason."""
    notes = []
    if self.choices:
        notes.append("one of: " + ", ".join(c or "''" for c in self.choices))
    if self.read_only:
        notes.append("read-only: " + (self.reason or "fixed at start-up"))
    d = ParameterDescriptor(
        description=self.description,
        additional_constraints="; ".join(notes),
        read_only=self.read_only,
    )
    if (self.minimum is None and self.maximum is None) or isinstance(self.default, bool):
        return d
    lo = -UNBOUNDED if self.minimum is None else self.minimum
    hi = UNBOUNDED if self.maximum is None or math.isinf(self.maximum) else self.maximum
    if isinstance(self.default, int):
        d.integer_range = [
            IntegerRange(from_value=int(max(lo, -(2**63))), to_value=int(min(hi, 2**63 - 1)),
                         step=1)
        ]
    elif isinstance(self.default, float):
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return d


class Parameters(Values):
    """A `Param` table declared on a node, with validation at declaration and at run time."""

    def __init__(
        self,
        node: Node,
        table: Sequence[Param],
        *,
        validate: Validator | None = None,
        apply: Applier | None = None,
    ) -> None:
        """Declare every parameter of `table`; ConfigError names the first bad one."""
        self._node = node
        self._table = {p.name: p for p in table}
        self._validate = validate
        self._apply = apply
        self._declared = False
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)
        self.values: dict[str, Value] = {}
        for p in table:
            try:
                param = node.declare_parameter(p.name, p.default, descriptor(p))
            except InvalidParameterTypeException:
                kind = type(p.default).__name__
                hint = " (write floats with a decimal point)" if kind == "float" else ""
                raise ConfigError(f"parameter {p.name} must be of type {kind}{hint}") from None
            except InvalidParameterValueException as exc:
                raise ConfigError(f"parameter {p.name}: {_reason(exc)}") from None
            except ParameterException as exc:
                raise ConfigError(f"parameter {p.name}: {exc}") from None
            self.values[p.name] = _plain(param.value)
        if validate is not None:
            problem = validate(self.values)
            if problem is not None:
                raise ConfigError(problem)
        self._declared = True

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        merged = dict(self.values)
        for param in params:
            spec = self._table.get(param.name)
            if spec is None:  # use_sim_time and other parameters rclpy owns
                continue
            value = _plain(param.value)
            problem = spec.check(value)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
            merged[param.name] = value
        if self._declared and self._validate is not None:
            problem = self._validate(merged)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_post_set(self, params: list[Parameter]) -> None:
        changed = {p.name: _plain(p.value) for p in params if p.name in self._table}
        self.values.update(changed)
        if self._declared and changed and self._apply is not None:
            self._apply(changed)


def _plain(value: object) -> Value:
    """rclpy's parameter value as a plain Python value (arrays become lists)."""
    if isinstance(value, bool | int | float | str):
        return value
    if value is None:
        return ""
    return [str(v) for v in value]  # type: ignore[attr-defined]


def _reason(exc: InvalidParameterValueException) -> str:
    """The reason part of rclpy's message."""
    text = str(exc)
    marker = "Reason: "
    if marker in text:
        text = text.split(marker, 1)[1]
        text = text.rsplit(":", 1)[0]
    return text
