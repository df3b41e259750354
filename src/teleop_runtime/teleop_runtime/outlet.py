"""Publishing serialized messages: every node publishes through an `Outlet`.

An outlet publishes CDR bytes (`teleop_core.wire`) on its topic and hands the same bytes to a
*tap* when the process records itself (`teleop_runtime.recording`): the composed recorder gets
every sample at its publish time, with no DDS hop and no subscription. Outlets are registered
per node, so the process that hosts the node finds them (`watch_outlets`).

`EvaluationOutlet` is for the streams that exist for evaluation only (ground truth,
prediction, the master's RFOB state): it publishes only while someone subscribes or the
process records, so they cost nothing otherwise.
"""

from __future__ import annotations

import math
import time
import weakref
from collections.abc import Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

Tap = Callable[[bytes], None]
"""Receives the bytes of every message an outlet publishes."""

_OUTLETS: weakref.WeakKeyDictionary[Node, list[Outlet]] = weakref.WeakKeyDictionary()
_WATCHERS: weakref.WeakKeyDictionary[Node, list[Callable[[Outlet], None]]] = (
    weakref.WeakKeyDictionary())


def message_type_name(msg_class: type) -> str:
    """ROS 2 type name of a message class, e.g. ``sensor_msgs/msg/JointState``."""
    return f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}"


class Outlet:
    """A publisher of serialized messages, tappable by the process's recorder."""

    __slots__ = ("__weakref__", "count", "msg_class", "publisher", "qos", "tap", "topic")

    def __init__(self, node: Node, msg_class: type, topic: str, qos: QoSProfile) -> None:
        self.publisher = node.create_publisher(msg_class, topic, qos)
        self.msg_class = msg_class
        self.topic: str = self.publisher.topic_name
        """Fully qualified (resolved) topic name."""
        self.qos = qos
        self.tap: Tap | None = None
        self.count = 0
        """Messages published."""
        _OUTLETS.setdefault(node, []).append(self)
        for watcher in _WATCHERS.get(node, ()):
            watcher(self)

    @property
    def msgtype(self) -> str:
        """ROS 2 type name of the messages."""
        return message_type_name(self.msg_class)

    def publish(self, data: bytes) -> None:
        """Publish CDR bytes (and hand them to the tap)."""
        self.publisher.publish(data)
        self.count += 1
        tap = self.tap
        if tap is not None:
            tap(data)

    def publish_message(self, msg: object) -> None:
        """Serialize a message object once and publish it like `publish`."""
        self.publish(serialize_message(msg))


class EvaluationOutlet(Outlet):
    """An outlet whose stream is wanted only while subscribed or recorded: callers test
    `wanted` before encoding, and a message that only the recorder wants is not handed to
    DDS at all (whether someone subscribes is re-checked every `recheck_s`)."""

    __slots__ = ("_next_check", "_recheck_s", "_subscribed")

    def __init__(self, node: Node, msg_class: type, topic: str, qos: QoSProfile,
                 recheck_s: float = 0.25) -> None:
        super().__init__(node, msg_class, topic, qos)
        self._recheck_s = recheck_s
        self._next_check = -math.inf
        self._subscribed = False

    def _has_subscribers(self) -> bool:
        now = time.monotonic()
        if now >= self._next_check:
            self._next_check = now + self._recheck_s
            self._subscribed = self.publisher.get_subscription_count() > 0
        return self._subscribed

    @property
    def wanted(self) -> bool:
        """True when the topic is recorded or has a subscriber."""
        return self.tap is not None or self._has_subscribers()

    def publish(self, data: bytes) -> None:
        """Publish to the subscribers (if any) and hand the bytes to the tap (if any)."""
        if self._has_subscribers():
            self.publisher.publish(data)
        self.count += 1
        tap = self.tap
        if tap is not None:
            tap(data)


def outlets_of(node: Node) -> list[Outlet]:
    """The outlets of `node`, in creation order."""
    return list(_OUTLETS.get(node, ()))


def watch_outlets(node: Node, watcher: Callable[[Outlet], None]) -> None:
    """Call `watcher` with every outlet of `node`: those it has and those it creates later
    (the channel creates a route's outlet once its source topic is discovered)."""
    for outlet in _OUTLETS.get(node, ()):
        watcher(outlet)
    _WATCHERS.setdefault(node, []).append(watcher)
