"""Typed, range-checked `--set key=value` settings of an experiment scenario."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from teleop_channel.delay_models import DELAY_PARAMETERS
from teleop_core.errors import ConfigError

Value = float | int | bool | str

_TRUE = {"on", "true", "yes", "1"}
_FALSE = {"off", "false", "no", "0"}


@dataclass(frozen=True)
class Setting:
    """One settable key: its default fixes the type; numbers have a closed range."""

    name: str
    default: Value
    description: str
    minimum: float = -math.inf
    maximum: float = math.inf
    choices: tuple[str, ...] = ()

    def parse(self, text: str) -> Value:
        """Parse and validate a command-line value; ConfigError names the key."""
        where = f"{self.name}={text}"
        if isinstance(self.default, bool):
            low = text.strip().lower()
            if low in _TRUE:
                return True
            if low in _FALSE:
                return False
            raise ConfigError(f"{where}: expected on or off")
        if isinstance(self.default, str):
            if self.choices and text not in self.choices:
                raise ConfigError(f"{where}: expected one of {', '.join(self.choices)}")
            return text
        try:
            number: float = int(text) if isinstance(self.default, int) else float(text)
        except ValueError:
            kind = "an integer" if isinstance(self.default, int) else "a number"
            raise ConfigError(f"{where}: expected {kind}") from None
        if not math.isfinite(number):
            raise ConfigError(f"{where}: must be finite")
        if not self.minimum <= number <= self.maximum:
            raise ConfigError(f"{where}: out of range [{self.minimum:g}, {self.maximum:g}]")
        return number


def network_settings() -> list[Setting]:
    """The channel's delay-model keys, per direction (`forward.` / `backward.`) and for both."""
    out: list[Setting] = []
    for key, spec in DELAY_PARAMETERS.items():
        default: Value = spec.default
        for prefix, what in (("", "both directions"), ("forward.", "master→slave"),
                             ("backward.", "slave→master")):
            out.append(
                Setting(
                    prefix + key,
                    default,
                    f"{spec.description} [{what}]",
                    minimum=spec.minimum,
                    maximum=spec.maximum,
                    choices=spec.choices,
                )
            )
    return out


class SettingTable:
    """The keys a scenario accepts, and their resolution from `key=value` strings."""

    def __init__(self, settings: Iterable[Setting]) -> None:
        self.settings = {s.name: s for s in settings}

    def resolve(
        self, assignments: Sequence[str], overrides: Mapping[str, Value]
    ) -> dict[str, Value]:
        """Defaults, then scenario overrides, then `key=value` assignments (in order).

        A shared network key (e.g. `delay`) that was set applies to both directions unless the
        direction's own key (`forward.delay`) was set too.
        """
        values: dict[str, Value] = {k: s.default for k, s in self.settings.items()}
        values.update(overrides)
        explicit = set(overrides)
        for item in assignments:
            key, sep, text = item.partition("=")
            key = key.strip()
            if not sep or not key:
                raise ConfigError(f"--set {item!r}: expected key=value")
            setting = self.settings.get(key)
            if setting is None:
                close = difflib.get_close_matches(key, self.settings, n=3)
                hint = f" (did you mean {', '.join(close)}?)" if close else ""
                raise ConfigError(
                    f"unknown key {key!r}{hint}; `teleop experiment --list` shows them"
                )
            values[key] = setting.parse(text.strip())
            explicit.add(key)
        for key in DELAY_PARAMETERS:
            if key in explicit:
                for direction in ("forward", "backward"):
                    if f"{direction}.{key}" not in explicit:
                        values[f"{direction}.{key}"] = values[key]
        return values


def network_spec(values: Mapping[str, Value], direction: str) -> dict[str, object]:
    """Delay-model spec of one direction (`forward` or `backward`) from resolved values."""
    return {key: values[f"{direction}.{key}"] for key in DELAY_PARAMETERS}
