"""One simulated-time clock per process: every node's ROS clock from a single /clock input.

rclpy gives each node with `use_sim_time` its own `TimeSource` and its own `/clock`
subscription: a composed site of three nodes takes every `/clock` message three times, a
message event each (~100 µs on these machines, DESIGN §7), and a device that steps on
`/clock` a fourth. `SimulatedClock` replaces them, per `Session`: the nodes' clocks are
detached from their own time sources and set together, from one subscription, or directly
by a node of the process that is the clock's source (the simulator with `publish_clock`),
which then sets them before it runs the period the new time belongs to, so a controller in
its process never sees a device sample stamped ahead of its own clock.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.clock import ROSClock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from teleop_core import topics
from teleop_runtime.contract import CLOCK_QOS, from_time

ClockListener = Callable[[float], None]
"""Called with every new simulated time (s), after the nodes' clocks show it."""


class SimulatedClock:
    """The simulated time of one process's nodes (see the module doc)."""

    def __init__(self) -> None:
        self._clocks: list[ROSClock] = []
        self._listeners: list[ClockListener] = []
        self._subscription: Subscription | None = None
        self._driven = False

    def attach(self, node: Node) -> None:
        """Put `node`'s clock on this process clock when the node uses simulated time; the
        first such node hosts the one /clock subscription (unless the clock is driven)."""
        if not node.get_parameter("use_sim_time").value:
            return
        clock = node.get_clock()
        assert isinstance(clock, ROSClock)
        # rclpy keeps a node's time source private; detaching it drops its /clock
        # subscription, the clock stays on ROS time and is set from here.
        node._time_source.detach_node()
        self._clocks.append(clock)
        if self._subscription is None and not self._driven:
            self._subscription = node.create_subscription(
                Clock, topics.CLOCK, self._on_clock, CLOCK_QOS)

    def drive(self) -> Callable[[float], None]:
        """Become the clock's source (a node that publishes /clock): the returned setter
        advances every attached clock; the process takes no /clock. Call before the nodes
        are attached."""
        if self._clocks:
            raise RuntimeError("SimulatedClock.drive: call it before any node is attached")
        self._driven = True
        return self.set

    def listen(self, listener: ClockListener) -> None:
        """Call `listener` with every new time taken from /clock (a device stepping on it)."""
        self._listeners.append(listener)

    def set(self, seconds: float) -> None:
        """Every attached clock to `seconds`, then the listeners."""
        self._set(Time(nanoseconds=round(seconds * 1e9), clock_type=ClockType.ROS_TIME),
                  seconds)

    def _on_clock(self, msg: Clock) -> None:
        self._set(Time.from_msg(msg.clock, clock_type=ClockType.ROS_TIME), from_time(msg.clock))

    def _set(self, now: Time, seconds: float) -> None:
        for clock in self._clocks:
            clock.set_ros_time_override(now)
        for listener in self._listeners:
            listener(seconds)
