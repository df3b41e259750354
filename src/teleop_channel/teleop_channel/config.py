"""The channel node's parameters and the delay models they build (ROS-free).

`PARAMETERS` is what `teleop_channel_node` declares: per direction its routes and the delay
model (`teleop_channel.delay_models.DELAY_PARAMETERS`, the keys the offline scenarios take
too); `delay_spec` is one direction's delay-model spec of a mapping of those names.
"""

from __future__ import annotations

from collections.abc import Mapping

from teleop_core.errors import ConfigError
from teleop_core.parameters import Param, Value

from teleop_channel.delay_models import DELAY_PARAMETERS, build_delay_model
from teleop_channel.routes import DEFAULT_ROUTES, DIRECTIONS, RouteSpec

DELIVERY_TOLERANCE_S = 2e-4
"""Default `delivery_tolerance` (s). The relay wakes when the earliest delivery is due and then
delivers, in both directions, what falls due within the tolerance: the two directions of a
1 kHz exchange, each on its site's period grid, share a wake-up when their grids lie within
±0.2 ms, at a delay error of at most −0.2 ms (docs/network.md)."""

INPUT_PERIOD_S = 1e-3
"""Default `input_period` (s): the relay's wake-up when nothing is due. Arrivals are taken at
every wake with their reception time, so only a delay shorter than this is affected."""


def _param_table() -> list[Param]:
    table: list[Param] = [
        Param("seed", 1, "seed of the delay models' random streams", 0, 2**31 - 1,
              read_only=True, reason="the streams are drawn at start-up"),
        Param("statistics_period", 1.0, "period of /channel/statistics (s)", 0.01, 3600.0,
              read_only=True, reason="the timer is created at start-up"),
        Param("delivery_tolerance", DELIVERY_TOLERANCE_S, "a message is delivered up to this "
              "much before its due time when that saves a wake-up of the relay "
              "(s; 0 = exactly when due)", 0.0, 0.01),
        Param("input_period", INPUT_PERIOD_S, "longest a received message waits before the "
              "relay takes it when no delivery is due (s); a delay shorter than this can be "
              "delivered up to this much late", 1e-4, 0.1),
    ]
    for direction in DIRECTIONS:
        what = "master → slave" if direction == "forward" else "slave → master"
        table.append(Param(
            f"{direction}.routes", DEFAULT_ROUTES[direction],
            f"{what} routes 'SOURCE DESTINATION [TYPE [QOS]]'", read_only=True,
            reason="subscriptions are created at start-up"))
        table.append(Param(
            f"{direction}.preserve_order", False, f"{what}: FIFO path (no reordering)",
            read_only=True, reason="the delay line is built at start-up"))
        for key, spec in DELAY_PARAMETERS.items():
            default = spec.default
            numeric = not isinstance(default, str)
            table.append(Param(
                f"{direction}.{key}", float(default) if numeric else default,
                f"{what}: {spec.description}",
                spec.minimum if numeric else None,
                spec.maximum if numeric else None,
                choices=spec.choices))
    return table


PARAMETERS = _param_table()


def delay_spec(values: Mapping[str, Value], direction: str) -> dict[str, object]:
    """The delay-model spec of `direction` (forward, backward)."""
    return {key: values[f"{direction}.{key}"] for key in DELAY_PARAMETERS}


def validate(values: Mapping[str, Value]) -> str | None:
    """Why the delay models or routes of `values` are wrong, or None."""
    try:
        for direction in DIRECTIONS:
            build_delay_model(delay_spec(values, direction))
            routes = values[f"{direction}.routes"]
            for route in routes if isinstance(routes, list) else [str(routes)]:
                RouteSpec.parse(route)
    except ConfigError as exc:
        return str(exc)
    return None
