"""Inputs a controller takes at its own period, with no executor event per message.

A site controller needs the remote stream (the channel's delayed copies, 1 kHz) only once per
control period, when its device sample arrives. Taken through an executor callback, every
message costs a wake-up of the process's executor thread and a callback dispatch (DESIGN §7:
~30 µs of the ~55 µs a received 1 kHz stream costs); taken at the period, it costs a `take`.
So a `PolledInput` is a raw subscription on a hidden companion node (``_<node>_inputs``, same
namespace and context) that is never added to an executor: the controller drains it at the
start of each period (`take`). The arrival time of each message is the middleware's reception
time (`received_timestamp`, the system clock), so staleness and age are measured as if the
message had been handled when it arrived; on simulated time (`/clock`), whose stamps are not
on the system clock, the caller's clock at the take is the arrival time instead.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

_COMPANIONS: weakref.WeakKeyDictionary[Node, Node] = weakref.WeakKeyDictionary()


def _companion(owner: Node) -> Node:
    """The hidden node that holds `owner`'s polled subscriptions (made on first use)."""
    node = _COMPANIONS.get(owner)
    if node is None:
        # No clock of its own: on simulated time it would take /clock for nothing.
        node = Node(f"_{owner.get_name()}_inputs", context=owner.context,
                    namespace=owner.get_namespace(), enable_rosout=False,
                    start_parameter_services=False,
                    parameter_overrides=[Parameter("use_sim_time", value=False)])
        _COMPANIONS[owner] = node
    return node


def destroy_inputs(owner: Node) -> None:
    """Destroy `owner`'s companion node and its subscriptions (call from `destroy_node`)."""
    node = _COMPANIONS.pop(owner, None)
    if node is not None:
        node.destroy_node()


class PolledInput:
    """A raw subscription of `owner`'s that `take` drains at the owner's period."""

    def __init__(self, owner: Node, msg_class: type, topic: str, qos: QoSProfile,
                 clock: Callable[[], float]) -> None:
        """`clock`: the owner's ROS time (s); used as the arrival time only on simulated
        time (otherwise the reception time is, on the same system clock)."""
        self._sub = _companion(owner).create_subscription(
            msg_class, topic, _never_called, qos, raw=True)
        self.topic: str = self._sub.topic_name
        self._clock = clock if owner.get_parameter("use_sim_time").value else None

    def publisher_count(self) -> int:
        """Publishers matched with this input."""
        return self._sub.get_publisher_count()

    def take(self) -> list[tuple[bytes, float]]:
        """Every message received since the last take, oldest first: (CDR bytes, arrival
        time s)."""
        sub = self._sub
        handle, msg_type, clock = sub.handle, sub.msg_type, self._clock
        taken: list[tuple[bytes, float]] = []
        with handle:
            while (message := handle.take_message(msg_type, True)) is not None:
                data, info = message
                taken.append((data, clock() if clock is not None
                              else info["received_timestamp"] * 1e-9))
        return taken


def _never_called(data: bytes) -> None:
    raise AssertionError("a PolledInput's subscription is never spun")
