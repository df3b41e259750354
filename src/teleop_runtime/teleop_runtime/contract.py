"""The ROS side of the topic contract: the QoS of every topic and the node's clock.

Topic names are `teleop_core.topics`; message layouts and their CDR codec are
`teleop_core.wire` (ROS-free). QoS choices (DESIGN §2):

- control streams (device state/command, controller state, slave command and their delayed
  copies): BEST_EFFORT, KEEP_LAST 10, VOLATILE. A late control sample is worthless, so
  nothing is retransmitted; order and freshness are checked from the stamps by the receiver.
  A reader that needs every sample of such a stream (the estimator in a process of its own,
  the harness's probe) subscribes with `SAMPLE_QOS`: the same, with a history of 1 000, so
  that a stall of its thread loses nothing that reached its process.
- environment estimate: RELIABLE, KEEP_LAST 1, TRANSIENT_LOCAL, so that a master that joins
  late still gets the latest model.
- statistics and ground truth: RELIABLE, KEEP_LAST 10.
- `/clock`: RELIABLE, KEEP_LAST 1 (matches both reliable and best-effort subscribers).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from teleop_core.wire import fields_to_stamp, ns_to_stamp, stamp_fields

CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
ENVIRONMENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
SAMPLE_DEPTH = 1000
"""History of a reader that needs every sample (1 s of a 1 kHz stream)."""


def deep(profile: QoSProfile) -> QoSProfile:
    """`profile` with a history of `SAMPLE_DEPTH`, for a reader that needs every sample."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SAMPLE_DEPTH,
                      reliability=profile.reliability, durability=profile.durability)


SAMPLE_QOS = deep(CONTROL_QOS)
"""A control stream read by a consumer that needs every sample (see the module doc)."""
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def now_s(node: Node) -> float:
    """The node's ROS time (system time, or /clock with use_sim_time), seconds."""
    return ns_to_stamp(node.get_clock().now().nanoseconds)


def ros_clock(node: Node) -> Callable[[], float]:
    """A cheap reader of the node's ROS time (s), for per-message use.

    Without `use_sim_time` ROS time is the system clock, so `time.time` (0.1 µs) replaces
    `Clock.now` (about 4 µs); with it, the node's clock follows /clock. Fixed at start-up.
    """
    if not node.get_parameter("use_sim_time").value:
        return time.time
    clock = node.get_clock()
    return lambda: ns_to_stamp(clock.now().nanoseconds)


def to_time(seconds: float) -> Time:
    """Seconds (float) to builtin_interfaces/Time (`teleop_core.wire.stamp_fields`)."""
    sec, nanosec = stamp_fields(seconds)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp: Time) -> float:
    """builtin_interfaces/Time to seconds (float), rounded once from the integer nanoseconds."""
    return fields_to_stamp(int(stamp.sec), int(stamp.nanosec))
