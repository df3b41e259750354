"""`teleop_channel_node`: the emulated network between the sites, a type-agnostic relay.

Each route takes one topic's serialized messages (raw subscription, no deserialization) into
its direction's `DelayLine` and publishes the bytes on the destination topic when they are
due. One line per direction (`forward`: master → slave, `backward`: slave → master), with the
delay model of `build_delay_model` from the parameters `forward.<key>` / `backward.<key>`
(every key of `DELAY_PARAMETERS`), changeable while running: a new model applies to messages
sent afterwards, messages in flight keep their delivery time.

A route is ``"SOURCE DESTINATION [TYPE [QOS]]"``: without TYPE the message type and the QoS
(reliability, durability) are taken from the source's publishers once they appear in the graph;
QOS names a `teleop_core.contract` profile (control, environment, event). The main loop sleeps
in `spin_once` until the next due delivery (`DelayLine.next_due`) or the next message, and the
delivered delay is measured at the moment of publication, so the statistics carry the real
delay error. `/channel/statistics` (DiagnosticArray, 1 Hz) reports per direction what the path
did: sent, delivered, lost, duplicated, reordered, delay and delay-error percentiles (s);
the service `~/reset_statistics` (std_srvs/Trigger) starts them afresh.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from teleop_core.contract import CONTROL_QOS, ENVIRONMENT_QOS, EVENT_QOS
from teleop_core.errors import ConfigError
from teleop_core.node_runtime import (
    Param,
    Parameters,
    Value,
    Wake,
    ros_clock,
    run,
    status,
)

from teleop_channel.delay_line import DelayLine
from teleop_channel.delay_models import DELAY_PARAMETERS, DelayModel, build_delay_model
from teleop_core import topics

NODE_NAME = "teleop_channel_node"
DIRECTIONS = ("forward", "backward")
QOS_PROFILES: dict[str, QoSProfile] = {
    "control": CONTROL_QOS,
    "environment": ENVIRONMENT_QOS,
    "event": EVENT_QOS,
}
"""Route QoS by name (teleop_core.contract)."""
DEFAULT_ROUTES = {
    "forward": [f"{topics.SLAVE_COMMAND} {topics.REMOTE_SLAVE_COMMAND}"],
    "backward": [
        f"{topics.SLAVE_STATE} {topics.REMOTE_SLAVE_STATE}",
        f"{topics.SLAVE_ENVIRONMENT} {topics.REMOTE_ENVIRONMENT}",
    ],
}
DISCOVERY_PERIOD_S = 0.1
"""How often unresolved routes look for their source's type in the graph (s)."""
IDLE_TIMEOUT_S = 0.1
"""Longest sleep of the main loop when nothing is in flight (s)."""


@dataclass(frozen=True)
class RouteSpec:
    """One parsed route: source and destination topics, optional type and QoS name."""

    source: str
    destination: str
    msg_type: str = ""
    qos: str = ""

    @classmethod
    def parse(cls, text: str) -> RouteSpec:
        """``"SOURCE DESTINATION [TYPE [QOS]]"``; ConfigError on a malformed route."""
        fields = text.split()
        if not 2 <= len(fields) <= 4:
            raise ConfigError(
                f"route {text!r}: expected 'SOURCE DESTINATION [TYPE [QOS]]'")
        spec = cls(*fields)
        for topic in (spec.source, spec.destination):
            if not topic.startswith("/"):
                raise ConfigError(f"route {text!r}: topic {topic!r} must be absolute")
        if spec.source == spec.destination:
            raise ConfigError(f"route {text!r}: source and destination are the same topic")
        if spec.msg_type and spec.msg_type.count("/") != 2:
            raise ConfigError(f"route {text!r}: type {spec.msg_type!r} must be pkg/msg/Name")
        if spec.qos and spec.qos not in QOS_PROFILES:
            raise ConfigError(
                f"route {text!r}: QoS {spec.qos!r} is not one of {', '.join(QOS_PROFILES)}")
        return spec


def _param_table() -> list[Param]:
    table: list[Param] = [
        Param("seed", 1, "seed of the delay models' random streams", 0, 2**31 - 1,
              read_only=True, reason="the streams are drawn at start-up"),
        Param("statistics_period", 1.0, "period of /channel/statistics (s)", 0.01, 3600.0,
              read_only=True, reason="the timer is created at start-up"),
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


def _spec(values: Mapping[str, Value], direction: str) -> dict[str, object]:
    return {key: values[f"{direction}.{key}"] for key in DELAY_PARAMETERS}


def _validate(values: Mapping[str, Value]) -> str | None:
    try:
        for direction in DIRECTIONS:
            build_delay_model(_spec(values, direction))
            routes = values[f"{direction}.routes"]
            for route in routes if isinstance(routes, list) else [str(routes)]:
                RouteSpec.parse(route)
    except ConfigError as exc:
        return str(exc)
    return None


def _message_class(msg_type: str) -> type:
    package, _, name = msg_type.split("/")
    try:
        return getattr(importlib.import_module(f"{package}.msg"), name)  # type: ignore[no-any-return]
    except (ImportError, AttributeError):
        raise ConfigError(f"message type {msg_type!r} is not installed") from None


class Route:
    """A relayed topic: its spec, and once the type is known its raw subscription and publisher."""

    def __init__(self, spec: RouteSpec, direction: str) -> None:
        self.spec = spec
        self.direction = direction
        self.publisher: Publisher | None = None


class ChannelNode(Node):
    """The relay: raw subscriptions → DelayLine per direction → raw publishers."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.params = p = Parameters(self, PARAMETERS, validate=_validate, apply=self._apply)
        self._now = ros_clock(self)
        rngs = [np.random.default_rng(s) for s in
                np.random.SeedSequence(p.get_int("seed")).spawn(4)]
        self.lines: dict[str, DelayLine[tuple[Route, bytes]]] = {}
        self.routes: list[Route] = []
        for i, direction in enumerate(DIRECTIONS):
            self.lines[direction] = DelayLine(
                self._model(direction), rngs[2 + i],
                preserve_order=p.get_bool(f"{direction}.preserve_order"),
                measure_pop_time=True,
            )
            self.routes += [Route(RouteSpec.parse(text), direction)
                            for text in p.get_strings(f"{direction}.routes")]
        self._pending = list(self.routes)
        self._next_discovery = 0.0
        self._stats_pub = self.create_publisher(
            DiagnosticArray, topics.CHANNEL_STATISTICS, EVENT_QOS)
        self.create_timer(p.get_float("statistics_period"), self.publish_statistics)
        self.create_service(Trigger, "~/reset_statistics", self._reset_statistics)
        self._resolve()

    def _model(self, direction: str) -> DelayModel:
        return build_delay_model(_spec(self.params.values, direction))

    def _apply(self, changed: Mapping[str, Value]) -> None:
        for direction in DIRECTIONS:
            if any(name.startswith(direction + ".") for name in changed):
                self.lines[direction].set_model(self._model(direction))
                self.get_logger().info(
                    f"{direction} delay model changed: {_spec(self.params.values, direction)}")

    def _resolve(self) -> None:
        """Create the subscription and publisher of every route whose type is now known."""
        if not self._pending:
            return
        known = dict(self.get_topic_names_and_types())
        still: list[Route] = []
        for route in self._pending:
            spec = route.spec
            msg_type, qos = spec.msg_type, QOS_PROFILES.get(spec.qos, CONTROL_QOS)
            if not msg_type:
                types = known.get(spec.source, [])
                infos = self.get_publishers_info_by_topic(spec.source)
                if not types or not infos:
                    still.append(route)
                    continue
                msg_type = types[0]
                qos = _matching_qos(infos[0].qos_profile)
            self._connect(route, _message_class(msg_type), qos)
            self.get_logger().info(
                f"{route.direction}: {spec.source} → {spec.destination} ({msg_type})")
        self._pending = still

    def _connect(self, route: Route, msg_class: type, qos: QoSProfile) -> None:
        line = self.lines[route.direction]
        route.publisher = self.create_publisher(msg_class, route.spec.destination, qos)

        def relay(data: bytes) -> None:
            line.push((route, data), self._now())

        self.create_subscription(msg_class, route.spec.source, relay, qos, raw=True)

    def _reset_statistics(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        del request
        for line in self.lines.values():
            line.statistics.reset()
        response.success = True
        response.message = "statistics of both directions reset"
        return response

    def publish_statistics(self) -> None:
        """One DiagnosticArray with a status per direction."""
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        for direction, line in self.lines.items():
            values: dict[str, float | int | str | bool] = dict(line.statistics.as_dict())
            values["pending"] = line.pending
            unresolved = sum(1 for r in self._pending if r.direction == direction)
            values["unresolved_routes"] = unresolved
            msg.status.append(status(f"channel/{direction}", values, 1 if unresolved else 0,
                                     "waiting for source topics" if unresolved else ""))
        self._stats_pub.publish(msg)

    def wake(self) -> float:
        """Deliver what is due; the time (s) until the next delivery, at most IDLE_TIMEOUT_S."""
        now = self._now()
        timeout = IDLE_TIMEOUT_S
        for line in self.lines.values():
            for route, data in line.pop_due(now):
                assert route.publisher is not None
                route.publisher.publish(data)
            due = line.next_due()
            if due is not None:
                timeout = min(timeout, due - now)
        if self._pending:
            wall = time.monotonic()
            if wall >= self._next_discovery:
                self._next_discovery = wall + DISCOVERY_PERIOD_S
                self._resolve()
            timeout = min(timeout, DISCOVERY_PERIOD_S)
        return timeout


def _matching_qos(offered: QoSProfile) -> QoSProfile:
    """The contract profile with the publisher's reliability and durability."""
    for profile in QOS_PROFILES.values():
        if (profile.reliability == offered.reliability
                and profile.durability == offered.durability):
            return profile
    return QoSProfile(
        depth=10,
        reliability=offered.reliability
        if offered.reliability != ReliabilityPolicy.UNKNOWN else ReliabilityPolicy.BEST_EFFORT,
        durability=offered.durability
        if offered.durability != DurabilityPolicy.UNKNOWN else DurabilityPolicy.VOLATILE,
    )


def _build() -> tuple[Node, Wake | None]:
    node = ChannelNode()
    return node, node.wake


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_channel_node`."""
    return run(NODE_NAME, _build, argv)


if __name__ == "__main__":
    sys.exit(main())
