"""`teleop_channel_node`: the emulated network between the sites, a type-agnostic relay.

Each route takes one topic's serialized messages (raw subscription, no deserialization) into
its direction's `DelayLine` and publishes the bytes on the destination topic when they are
due. The routes' subscriptions are polled (`teleop_runtime.inputs`): the relay wakes only when
a delivery is due (or every `input_period` when nothing is), takes what arrived in between and
schedules it from its reception time, so an arrival costs a `take`, not a wake-up. One line
per direction (`forward`: master → slave, `backward`: slave → master), with the delay model
of `build_delay_model` from the parameters `forward.<key>` / `backward.<key>` (every key
of `DELAY_PARAMETERS`), changeable while running: a new model applies to messages sent
afterwards, messages in flight keep their delivery time.

A route is ``"SOURCE DESTINATION [TYPE [QOS]]"``: without TYPE the message type and the QoS
(reliability, durability) are taken from the source's publishers once they appear in the graph;
QOS names a `teleop_core.contract` profile (control, environment, event). The main loop sleeps
in `spin_once` until the next due delivery (`DelayLine.next_due`) or at most `input_period`, and
the delivered delay is measured at the moment of publication, so the statistics carry the real
delay error. `/channel/statistics` (DiagnosticArray, 1 Hz) reports per direction what the path
did: sent, delivered, lost, duplicated, reordered, delay and delay-error percentiles (s);
the service `~/reset_statistics` (std_srvs/Trigger) starts them afresh.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Mapping, Sequence
from operator import itemgetter

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from teleop_core.errors import ConfigError
from teleop_core.parameters import Value
from teleop_runtime.contract import CONTROL_QOS, ENVIRONMENT_QOS, EVENT_QOS, ros_clock
from teleop_runtime.diagnostics import status
from teleop_runtime.inputs import PolledInput, destroy_inputs
from teleop_runtime.outlet import Outlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import Component, Session, run

from teleop_channel.config import PARAMETERS, delay_spec, validate
from teleop_channel.delay_line import DelayLine
from teleop_channel.delay_models import DelayModel, build_delay_model
from teleop_channel.routes import DIRECTIONS, RouteSpec
from teleop_core import topics

NODE_NAME = "teleop_channel_node"
QOS_PROFILES: dict[str, QoSProfile] = {
    "control": CONTROL_QOS,
    "environment": ENVIRONMENT_QOS,
    "event": EVENT_QOS,
}
"""Route QoS by name (`teleop_channel.routes.QOS_NAMES`)."""
DISCOVERY_PERIOD_S = 0.1
"""How often unresolved routes look for their source's type in the graph (s)."""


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
        self.publisher: Outlet | None = None
        self.input: PolledInput | None = None


class ChannelNode(Node):
    """The relay: raw subscriptions → DelayLine per direction → raw publishers."""

    def __init__(
        self, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None,
    ) -> None:
        super().__init__(name, context=context, namespace=namespace)
        self.params = p = Parameters(self, PARAMETERS, validate=validate, apply=self._apply)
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
        self._stats_pub = Outlet(self, DiagnosticArray, topics.CHANNEL_STATISTICS, EVENT_QOS)
        self.create_timer(p.get_float("statistics_period"), self.publish_statistics)
        self._tolerance = p.get_float("delivery_tolerance")
        self._input_period = p.get_float("input_period")
        self._simulated = bool(self.get_parameter("use_sim_time").value)
        """On simulated time the clock stands still between two /clock messages, and each of
        them wakes the loop: deliveries need no timed wake-up (a wait computed in simulated
        seconds would spin until the next one), arrivals are taken every `input_period`."""
        self.create_service(Trigger, "~/reset_statistics", self._reset_statistics)
        self._resolve()

    def _model(self, direction: str) -> DelayModel:
        return build_delay_model(delay_spec(self.params.values, direction))

    def _apply(self, changed: Mapping[str, Value]) -> None:
        if "delivery_tolerance" in changed:
            self._tolerance = self.params.get_float("delivery_tolerance")
        if "input_period" in changed:
            self._input_period = self.params.get_float("input_period")
        for direction in DIRECTIONS:
            if any(name.startswith(direction + ".") for name in changed):
                self.lines[direction].set_model(self._model(direction))
                self.get_logger().info(
                    f"{direction} delay model changed: {delay_spec(self.params.values, direction)}")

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
        route.publisher = Outlet(self, msg_class, route.spec.destination, qos)
        route.input = PolledInput(self, msg_class, route.spec.source, qos, self._now)

    def _take_arrivals(self) -> None:
        """Schedule what the routes received since the last wake, per direction in order of
        reception (so a constant-delay line stays a FIFO)."""
        for direction, line in self.lines.items():
            arrived = [(arrival, route, data)
                       for route in self.routes
                       if route.direction == direction and route.input is not None
                       for data, arrival in route.input.take()]
            arrived.sort(key=itemgetter(0))  # stable: a route's own order is kept on ties
            for arrival, route, data in arrived:
                line.push((route, data), arrival)

    def destroy_node(self) -> None:
        """Destroy the node and its polled inputs."""
        destroy_inputs(self)
        super().destroy_node()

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
            for route in self.routes:
                if route.direction == direction and route.publisher is not None:
                    values[f"published {route.publisher.topic}"] = route.publisher.count
            unresolved = sum(1 for r in self._pending if r.direction == direction)
            values["unresolved_routes"] = unresolved
            msg.status.append(status(f"channel/{direction}", values, 1 if unresolved else 0,
                                     "waiting for source topics" if unresolved else ""))
        self._stats_pub.publish_message(msg)

    def wake(self) -> float:
        """Take the arrivals, deliver what is due; the time (s) until the next delivery, at
        most `input_period`."""
        self._take_arrivals()
        now = self._now()
        tolerance = self._tolerance
        timeout = self._input_period
        for line in self.lines.values():
            # Awake anyway (a delivery of the other direction): deliver what falls due within
            # the tolerance too, rather than wake up again for it.
            for route, data in line.pop_due(now, tolerance):
                assert route.publisher is not None
                route.publisher.publish(data)
            due = line.next_due()
            if due is not None and not self._simulated:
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


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context, with its paced work."""
    node = ChannelNode(session.context, name, namespace)
    return node, node.wake


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_channel_node`."""
    return run(NODE_NAME, lambda session: [component(session)], argv)


if __name__ == "__main__":
    sys.exit(main())
