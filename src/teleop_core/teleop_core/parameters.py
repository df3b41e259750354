"""Node parameters as plain data: the table a node declares and its configuration reads.

A role's parameter table (`Param` rows) is the one source of its configuration: the node
declares it on ROS (`teleop_runtime.parameters.Parameters`, descriptors with ranges, rejected
at declaration and at run time) and the offline scenarios build the same configuration from a
plain mapping of the same names (`values_of`). Nothing here imports rclpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from teleop_core.errors import ConfigError

Value = float | int | bool | str | list[str]
"""Types of the parameters the teleop nodes declare."""


@dataclass(frozen=True)
class Param:
    """One parameter of a node: its default fixes the ROS type; numbers have a closed range.

    ROS-free: `teleop_runtime.parameters` declares it on a node with a full
    `ParameterDescriptor`; the role's configuration builder reads the same names offline.
    `read_only` parameters can only be given at start-up; `reason` says why (it goes into the
    descriptor's additional constraints, so `ros2 param describe` shows it).
    """

    name: str
    default: Value
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    reason: str = ""

    def check(self, value: object) -> str | None:
        """Why `value` is not acceptable (beyond the ROS type and range checks), or None."""
        if self.choices and value not in self.choices:
            return f"{self.name} = {value!r} is not one of {', '.join(self.choices)}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} = {value!r} must be finite"
        return None

    def range_text(self) -> str:
        """Range for documentation tables."""
        if self.choices:
            return " \\| ".join(f"`{c}`" if c else "`''`" for c in self.choices)
        if self.minimum is None and self.maximum is None:
            return ""

        def number(x: float) -> str:
            return str(int(x)) if isinstance(self.default, int) else f"{x:g}"

        lo = "(−∞" if self.minimum is None else f"[{number(self.minimum)}"
        hi = ("∞)" if self.maximum is None or math.isinf(self.maximum)
              else f"{number(self.maximum)}]")
        return f"{lo}, {hi}"

    def default_text(self) -> str:
        """Default for documentation tables, as YAML writes it."""
        value = self.default
        if isinstance(value, bool):
            return "`true`" if value else "`false`"
        if isinstance(value, str):
            return f"`{value}`" if value else "`''`"
        if isinstance(value, list):
            return "<br>".join(f"`{v}`" for v in value)
        return repr(value)


Validator = Callable[[Mapping[str, Value]], str | None]
"""Cross-parameter check on the full set of values: the reason they are wrong, or None."""
Applier = Callable[[Mapping[str, Value]], None]
"""Applies changed values (name → new value) after they were accepted at run time."""



def check_values(table: Sequence[Param], values: Mapping[str, Value]) -> None:
    """ConfigError naming the first value of `values` the table rejects (type, range, choice)."""
    specs = {p.name: p for p in table}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            raise ConfigError(f"unknown parameter {name}; known: {', '.join(specs)}")
        kind = type(spec.default)
        if type(value) is not kind and not (kind is float and type(value) is int):
            raise ConfigError(f"parameter {name} must be of type {kind.__name__}")
        problem = spec.check(value)
        if problem is not None:
            raise ConfigError(problem)
        if isinstance(value, int | float) and not isinstance(value, bool):
            lo = -math.inf if spec.minimum is None else spec.minimum
            hi = math.inf if spec.maximum is None else spec.maximum
            if not lo <= value <= hi:
                raise ConfigError(f"parameter {name} = {value!r} is outside "
                                  f"{spec.range_text()}")


def values_of(table: Sequence[Param], overrides: Mapping[str, Value] | None = None,
              validate: Validator | None = None) -> dict[str, Value]:
    """The table's defaults with `overrides` applied and checked as a node would check them."""
    values: dict[str, Value] = {p.name: p.default for p in table}
    if overrides:
        check_values(table, overrides)
        for name, value in overrides.items():
            default = values[name]
            values[name] = float(value) if isinstance(default, float) and not isinstance(
                value, bool) and isinstance(value, int) else value
    if validate is not None:
        problem = validate(values)
        if problem is not None:
            raise ConfigError(problem)
    return values


class Values:
    """Typed reads of a parameter mapping (ConfigError on a wrong type)."""

    __slots__ = ("values",)

    def __init__(self, values: Mapping[str, Value]) -> None:
        self.values = values

    def __getitem__(self, name: str) -> Value:
        return self.values[name]

    def get_float(self, name: str) -> float:
        """A float parameter's value."""
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"parameter {name} = {value!r} is not a number")
        return float(value)

    def get_int(self, name: str) -> int:
        """An integer parameter's value."""
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"parameter {name} = {value!r} is not an integer")
        return value

    def get_bool(self, name: str) -> bool:
        """A boolean parameter's value."""
        value = self.values[name]
        if not isinstance(value, bool):
            raise ConfigError(f"parameter {name} = {value!r} is not a boolean")
        return value

    def get_str(self, name: str) -> str:
        """A string parameter's value."""
        value = self.values[name]
        if not isinstance(value, str):
            raise ConfigError(f"parameter {name} = {value!r} is not a string")
        return value

    def get_strings(self, name: str) -> list[str]:
        """A string-array parameter's value."""
        value = self.values[name]
        if not isinstance(value, list):
            raise ConfigError(f"parameter {name} = {value!r} is not a string array")
        return [str(v) for v in value]


def parameter_table_markdown(table: Sequence[Param]) -> str:
    """A Markdown table of a node's parameters (docs/nodes.md)."""
    lines = ["| parameter | default | range | runtime | meaning |", "|---|---|---|---|---|"]
    for p in table:
        runtime = f"no ({p.reason})" if p.read_only and p.reason else (
            "no" if p.read_only else "yes")
        lines.append(f"| `{p.name}` | {p.default_text()} | {p.range_text()} | {runtime} | "
                     f"{p.description} |")
    return "\n".join(lines)
