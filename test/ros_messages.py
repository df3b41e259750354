"""Reference message builders for the tests: the message objects the wire codec's bytes must
equal once rclpy serializes them (`teleop_core.wire` is checked against these and rclpy).

Tests only: the nodes, bags and harness use `teleop_core.wire`.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from teleop_core.samples import ECHO_NAME, EnvironmentEstimate, JointSample
from teleop_core.wire import ENVIRONMENT_FRAME


def to_time(seconds: float) -> Time:
    """Seconds (float) to builtin_interfaces/Time."""
    ns = round(seconds * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(stamp: Time) -> float:
    """builtin_interfaces/Time to seconds (float), rounded once from the integer nanoseconds."""
    return (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) / 1e9


def to_joint_state(sample: JointSample, joint: str) -> JointState:
    """JointSample -> one-joint JointState; a finite `echo_stamp` becomes a second entry."""
    msg = JointState()
    msg.header.stamp = to_time(sample.stamp)
    msg.header.frame_id = joint
    if math.isfinite(sample.echo_stamp):
        msg.name = [joint, ECHO_NAME]
        msg.position = [sample.position, sample.echo_stamp]
        msg.velocity = [sample.velocity, 0.0]
        msg.effort = [sample.effort, 0.0]
    else:
        msg.name = [joint]
        msg.position = [sample.position]
        msg.velocity = [sample.velocity]
        msg.effort = [sample.effort]
    return msg


def from_joint_state(msg: JointState) -> JointSample:
    """JointState -> JointSample (first joint); missing fields become NaN (fail `is_finite`)."""

    def first(values: object) -> float:
        arr = np.asarray(values, dtype=float)
        return float(arr[0]) if arr.size else math.nan

    echo = math.nan
    names = list(msg.name)
    if ECHO_NAME in names:
        i = names.index(ECHO_NAME)
        if len(msg.position) > i:
            echo = float(msg.position[i])
    return JointSample(
        stamp=from_time(msg.header.stamp),
        position=first(msg.position),
        velocity=first(msg.velocity),
        effort=first(msg.effort),
        echo_stamp=echo,
    )


def to_environment_msg(estimate: EnvironmentEstimate) -> JointState:
    """EnvironmentEstimate -> JointState as a stamped named vector (layout in `samples`)."""
    msg = JointState()
    msg.header.stamp = to_time(estimate.stamp)
    msg.header.frame_id = ENVIRONMENT_FRAME
    msg.name = estimate.names()
    msg.position = estimate.values()
    return msg


def from_environment_msg(msg: JointState) -> EnvironmentEstimate:
    """JointState -> EnvironmentEstimate; raises ValueError on a malformed vector."""
    return EnvironmentEstimate.from_named(
        from_time(msg.header.stamp), list(msg.name), [float(v) for v in msg.position]
    )
