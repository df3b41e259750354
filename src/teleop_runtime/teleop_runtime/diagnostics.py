"""What every teleop node reports: `/diagnostics`, safe-state transitions, evaluation streams.

- `Diagnostics` publishes a node's counters (DiagnosticArray) every second, and at once when
  `publish_now` is called (a safe-state change is an event, not only part of the summary).
- `TransitionLog` logs a safe-state change once, when it happens, and publishes it at once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile

from teleop_runtime.outlet import Outlet, outlets_of

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_PERIOD_S = 1.0
DIAGNOSTICS_QOS = QoSProfile(depth=10)


class TransitionLog:
    """Logs a safe-state change once, when it happens, not every period, and reports it on
    /diagnostics at once (`on_change`, e.g. `Diagnostics.publish`): an event, not only a
    line of the next 1 Hz summary. `reason` is the cause of the current safe state."""

    def __init__(self, node: Node, what: str,
                 on_change: Callable[[], None] | None = None) -> None:
        self._node = node
        self._what = what
        self._on_change = on_change
        self.safe: bool | None = None
        self.reason = ""
        self.transitions = 0

    def update(self, safe: bool, detail: str = "") -> None:
        """Record this period's state (`detail`: why it is safe); log and report a change."""
        if safe == self.safe:
            return
        logger = self._node.get_logger()
        if safe:
            logger.warning(f"{self._what}: safe state{': ' + detail if detail else ''}")
        elif self.safe is not None:
            logger.info(f"{self._what}: leaving the safe state")
        else:
            logger.info(f"{self._what}: engaged")
        if self.safe is not None:
            self.transitions += 1
        self.safe = safe
        self.reason = detail if safe else ""
        if self._on_change is not None:
            self._on_change()


class Diagnostics:
    """Publishes `/diagnostics` (DiagnosticArray) every second from a counters callback,
    with the number of messages each of the node's outlets published (`published TOPIC`)."""

    def __init__(
        self,
        node: Node,
        name: str,
        values: Callable[[], Mapping[str, float | int | str | bool]],
        level: Callable[[], int] | None = None,
    ) -> None:
        self._node = node
        self._name = name
        self._values = values
        self._level = level
        self._pub = Outlet(node, DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish)

    def publish(self) -> None:
        """Send one DiagnosticArray with the current values."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        values = dict(self._values())
        for outlet in outlets_of(self._node):
            if outlet is not self._pub:
                values[f"published {outlet.topic}"] = outlet.count
        msg.status = [status(self._name, values,
                             self._level() if self._level is not None else 0)]
        self._pub.publish_message(msg)


def status(
    name: str, values: Mapping[str, float | int | str | bool], level: int = 0, message: str = ""
) -> DiagnosticStatus:
    """One DiagnosticStatus with key/value pairs (numbers as repr-exact text)."""
    s = DiagnosticStatus()
    s.level = bytes([level])
    s.name = name
    s.message = message or ("ok" if level == 0 else "warning")
    s.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    return s


def _text(value: float | int | str | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)
