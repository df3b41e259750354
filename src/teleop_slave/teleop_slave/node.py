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
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace

from rclpy.context import Context
from rclpy.node import Node
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from teleop_core.guards import Rejection
from teleop_core.loop import LoopTiming, OutputGuard
from teleop_core.parameters import Value
from teleop_core.samples import JointSample
from teleop_core.wire import MalformedMessageError, encode_joint_state
from teleop_core.wire.checked import decode_checked
from teleop_runtime.contract import CONTROL_QOS, ros_clock
from teleop_runtime.diagnostics import Diagnostics, TransitionLog
from teleop_runtime.inputs import PolledInput, destroy_inputs
from teleop_runtime.outlet import EvaluationOutlet, Outlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import Component, Session, run

from teleop_core import topics
from teleop_slave.config import PARAMETERS, slave_config
from teleop_slave.controller import SlaveController

NODE_NAME = "teleop_slave_node"

class SlaveNode(Node):
    """ROS adapter of `SlaveController`."""

    def __init__(
        self, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None,
    ) -> None:
        super().__init__(name, context=context, namespace=namespace)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        self._now = ros_clock(self)
        self.timing = LoopTiming(1.0 / p.get_float("rate_hz"))
        self.controller = SlaveController(slave_config(p))
        self.joint = p.get_str("joint") or "slave"
        self.steps = 0
        self.remote_received = 0
        self.stale_to_safe_s = math.nan
        """Last safe transition: local time from the last accepted remote sample (s)."""
        self._command_pub = EvaluationOutlet(self, JointState, topics.SLAVE_DEVICE_COMMAND,
                                             CONTROL_QOS)
        self._state_pub = Outlet(self, JointState, topics.SLAVE_STATE, CONTROL_QOS)
        self._device_sub: Subscription | None = self.create_subscription(
            JointState, topics.SLAVE_DEVICE_STATE, self._on_device, CONTROL_QOS, raw=True)
        self._state_listeners: list[Callable[[JointSample], None]] = []
        self._command_input = PolledInput(self, JointState, topics.REMOTE_SLAVE_COMMAND,
                                          CONTROL_QOS, self._now)
        self.diagnostics = Diagnostics(self, self.get_fully_qualified_name(), self.counters)
        self.safe_log = TransitionLog(self, "slave", self.diagnostics.publish)
        self.output_guard = OutputGuard("slave", self.get_logger().error)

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
            "safe_reason": self.safe_log.reason,
            "stale_to_safe_s": self.stale_to_safe_s,
            **c.device_guard.counters("device_"),
            "device_faulted": c.device_guard.faulted,
            **c.link.counters("remote_"),
            "remote_received": self.remote_received,
            "remote_faulted": c.link.faulted,
            **self.timing.summary(),
        }

    def take_device_in_process(self) -> None:
        """The device now calls `control` in this process: stop taking device/state."""
        if self._device_sub is not None:
            self.destroy_subscription(self._device_sub)
            self._device_sub = None

    def add_state_listener(self, listener: Callable[[JointSample], None]) -> None:
        """Hand every published /slave/state sample to `listener` too (in-process)."""
        self._state_listeners.append(listener)

    def _on_device(self, data: bytes) -> None:
        try:
            sample = decode_checked(data, self.joint)
        except MalformedMessageError:
            self.controller.device_guard.reject(Rejection.LAYOUT)
            return
        self.control(sample)

    def control(self, sample: JointSample) -> float | None:
        """One control period on a device sample; publishes the device command and
        /slave/state, returns the force command (N), None when the sample was dropped."""
        for data, arrival in self._command_input.take():
            self._on_command(data, arrival)
        now = self._now()
        out = self.controller.step(sample, now)
        if out is None:  # dropped by the device guard (counted there)
            return None
        self.timing.device(now, sample.stamp)
        self.steps += 1
        joint = self.joint
        u = out.force_command_n if self.output_guard.ok(out.force_command_n) else 0.0
        if self._device_sub is not None or self._command_pub.wanted:
            # In-process the command goes to the device directly: published for observers.
            self._command_pub.publish(encode_joint_state(
                JointSample(sample.stamp, math.nan, math.nan, u), joint))
        self._state_pub.publish(encode_joint_state(out.state, joint))
        for listener in self._state_listeners:
            listener(out.state)
        if out.safe != self.safe_log.safe:
            if out.safe:
                # From the last sample the link accepted to this safe command (the device
                # applies it from its next period).
                self.stale_to_safe_s = now - self.controller.link.last_arrival
            self.safe_log.update(out.safe, "command link stale: holding position")
        return u

    def _on_command(self, data: bytes, arrival: float) -> None:
        self.remote_received += 1
        try:
            sample = decode_checked(data)
        except MalformedMessageError:
            self.controller.link.reject(Rejection.LAYOUT)
            return
        if self.controller.on_command(sample, arrival):
            self.timing.remote(arrival, sample.stamp)

    def destroy_node(self) -> None:
        """Destroy the node and its polled inputs."""
        destroy_inputs(self)
        super().destroy_node()


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context."""
    return SlaveNode(session.context, name, namespace), None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_slave_node`."""
    return run(NODE_NAME, lambda session: [component(session)], argv)


if __name__ == "__main__":
    sys.exit(main())
