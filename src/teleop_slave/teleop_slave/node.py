"""`teleop_slave_node`: the slave site controller (`SlaveController`) on ROS topics.

Driven by `/slave/device/state`: every device sample runs one `SlaveController.step` and, in
the same callback, publishes `/slave/device/command` (effort = force command, N) and
`/slave/state` (position m, velocity m/s, effort = RFOB force f_s N, stamp = measurement time,
plus the `echo_stamp` entry while a command is applied). The delayed master command
`/slave/remote/slave_command` goes to the controller with its arrival time.

A stale command link puts the controller in its safe state: hold the current position with a
soft, force-limited PD; the node logs the change once. Device samples that are non-finite or
out of order are dropped and counted, so they never reach the actuator; a non-finite output
becomes zero force.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace

from rclpy.node import Node
from sensor_msgs.msg import JointState
from teleop_core.contract import CONTROL_QOS
from teleop_core.control.bilateral import MotionGains
from teleop_core.node_runtime import (
    Diagnostics,
    LoopTiming,
    OutputGuard,
    Param,
    Parameters,
    StreamGuard,
    TransitionLog,
    Value,
    Wake,
    decode_or_nan,
    encode_joint_state,
    ros_clock,
    run,
    site_config,
    site_parameters,
)
from teleop_core.samples import JointSample

from teleop_core import topics
from teleop_slave.controller import SlaveConfig, SlaveController

NODE_NAME = "teleop_slave_node"

_DEFAULT = SlaveConfig(dt=1e-3)

PARAMETERS: list[Param] = [
    *site_parameters(),
    Param("hold_stiffness", _DEFAULT.hold_stiffness, "safe-state position gain (1/s²)",
          0.0, 1e6),
    Param("hold_damping", _DEFAULT.hold_damping, "safe-state velocity gain (1/s)", 0.0, 1e4),
    Param("hold_force_limit", _DEFAULT.hold_force_limit_n, "safe-state force bound (N)",
          0.0, 1e3),
]


class SlaveNode(Node):
    """ROS adapter of `SlaveController`."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        self._now = ros_clock(self)
        self.timing = LoopTiming(1.0 / p.get_float("rate_hz"))
        dt, nominal, observers = site_config(p)
        convergence = replace(
            MotionGains(),
            convergence_position=p.get_float("motion.convergence_position"),
            convergence_velocity=p.get_float("motion.convergence_velocity"),
        )
        self.controller = SlaveController(SlaveConfig(
            dt=dt, nominal=nominal, observers=observers, convergence=convergence,
            stale_timeout_s=p.get_float("stale_timeout"),
            hold_stiffness=p.get_float("hold_stiffness"),
            hold_damping=p.get_float("hold_damping"),
            hold_force_limit_n=p.get_float("hold_force_limit"),
        ))
        self.joint = p.get_str("joint") or "slave"
        self.guard = StreamGuard()
        self.steps = 0
        self._command_pub = self.create_publisher(
            JointState, topics.SLAVE_DEVICE_COMMAND, CONTROL_QOS)
        self._state_pub = self.create_publisher(JointState, topics.SLAVE_STATE, CONTROL_QOS)
        self.create_subscription(
            JointState, topics.SLAVE_DEVICE_STATE, self._on_device, CONTROL_QOS, raw=True)
        self.create_subscription(
            JointState, topics.REMOTE_SLAVE_COMMAND, self._on_command, CONTROL_QOS, raw=True)
        self.safe_log = TransitionLog(self, "slave")
        self.output_guard = OutputGuard(self, "slave")
        Diagnostics(self, self.get_fully_qualified_name(), self.counters)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        c = self.controller
        p = self.params
        c.config = replace(
            c.config,
            hold_stiffness=p.get_float("hold_stiffness"),
            hold_damping=p.get_float("hold_damping"),
            hold_force_limit_n=p.get_float("hold_force_limit"),
        )
        if "stale_timeout" in changed:
            c.link.timeout_s = p.get_float("stale_timeout")
        self.get_logger().info(f"parameters changed: {dict(changed)}")

    def counters(self) -> dict[str, float | int | str | bool]:
        """What /diagnostics reports."""
        c = self.controller
        return {
            "steps": self.steps,
            "output_faults": self.output_guard.faults,
            "safe": bool(self.safe_log.safe),
            "safe_transitions": self.safe_log.transitions,
            "device_dropped_nonfinite": self.guard.dropped_nonfinite,
            "device_dropped_out_of_order": self.guard.dropped_out_of_order,
            "remote_dropped_nonfinite": c.link.dropped_nonfinite,
            "remote_dropped_out_of_order": c.link.dropped_out_of_order,
            **self.timing.summary(),
        }

    def _on_device(self, data: bytes) -> None:
        sample = decode_or_nan(data)
        if not self.guard.accept(sample):
            return
        self.timing.device(self._now(), sample.stamp)
        out = self.controller.step(sample)
        if out is None:
            return
        self.steps += 1
        joint = self.joint
        u = out.force_command_n if self.output_guard.ok(out.force_command_n) else 0.0
        self._command_pub.publish(encode_joint_state(
            JointSample(sample.stamp, math.nan, math.nan, u), joint))
        self._state_pub.publish(encode_joint_state(out.state, joint))
        if out.safe != self.safe_log.safe:
            self.safe_log.update(out.safe, ": command link stale, holding position")

    def _on_command(self, data: bytes) -> None:
        sample, now = decode_or_nan(data), self._now()
        if self.controller.on_command(sample, now):
            self.timing.remote(now, sample.stamp)


def _build() -> tuple[Node, Wake | None]:
    return SlaveNode(), None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_slave_node`."""
    return run(NODE_NAME, _build, argv)


if __name__ == "__main__":
    sys.exit(main())
