"""`teleop_master_node`: the master site controller (`MasterController`) on ROS topics.

Driven by `/master/device/state`: every device sample runs one `MasterController.step` and,
in the same callback, publishes `/master/device/command` (effort = force command, N) and
`/master/slave_command` (position q_m, velocity q̇_m, effort = A_n·q̈_s,ref, N, stamp =
master time), and, while someone subscribes, `/master/state` (effort = RFOB f_m, N) and
`/master/slave_prediction` (the slave state and force the law used: q̂_s m, q̂̇_s m/s, f̂_s N).
The delayed `/master/remote/slave_state` and `/master/remote/environment` go to the controller
with their arrival time; with `force_feedback: local` the estimates are rendered by
`EstimatedEnvironment` (4.28-4.36).

A stale slave link puts the controller in its safe state: zero force on the master and no
slave command (so the slave's watchdog holds it); the node logs the change once. Device
samples that are non-finite or out of order are dropped and counted, so they never reach the
actuator; the remote link counts its own drops; a non-finite output becomes zero force.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace

from rclpy.context import Context
from rclpy.node import Node
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from teleop_core.guards import Rejection
from teleop_core.loop import LoopTiming, OutputGuard
from teleop_core.parameters import Value
from teleop_core.samples import JointSample
from teleop_core.wire import MalformedMessageError, decode_environment, encode_joint_state
from teleop_core.wire.checked import decode_checked
from teleop_runtime.contract import CONTROL_QOS, ENVIRONMENT_QOS, ros_clock
from teleop_runtime.diagnostics import Diagnostics, TransitionLog
from teleop_runtime.inputs import PolledInput, destroy_inputs
from teleop_runtime.outlet import EvaluationOutlet, Outlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import Component, Session, run

from teleop_core import topics
from teleop_master.config import (
    PARAMETERS,
    bilateral_gains,
    master_config,
    motion_gains,
    rendering_config,
)
from teleop_master.controller import (
    MasterController,
)
from teleop_master.rendering import EstimatedEnvironment

NODE_NAME = "teleop_master_node"
SLAVE_PREDICTION = "/master/slave_prediction"
"""The slave state and force the master's law used this period (for evaluation)."""
class MasterNode(Node):
    """ROS adapter of `MasterController`."""

    def __init__(
        self, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None,
    ) -> None:
        super().__init__(name, context=context, namespace=namespace)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        self._now = ros_clock(self)
        self.timing = LoopTiming(1.0 / p.get_float("rate_hz"))
        config = master_config(p)
        rendering = rendering_config(p)
        self.renderer = EstimatedEnvironment(rendering) if rendering is not None else None
        self.controller = MasterController(config, self.renderer)
        self.joint = p.get_str("joint") or "master"
        self.malformed_environment = 0
        self.remote_received = 0
        self.stale_to_safe_s = math.nan
        """Last safe transition: local time from the last accepted remote sample (s)."""
        self.environment_received = 0
        self.predictor_starts = 0
        """Times the observer-predictor (re)started from the delayed slave state."""
        self.predictor_carried = 0
        """Safe episodes the observer-predictor was carried through (shorter than the stale
        timeout, `MasterController.step`): every episode either restarts it or is carried."""
        self.steps = 0
        self._command_pub = EvaluationOutlet(self, JointState, topics.MASTER_DEVICE_COMMAND,
                                             CONTROL_QOS)
        self._state_pub = EvaluationOutlet(self, JointState, topics.MASTER_STATE, CONTROL_QOS)
        self._slave_command_pub = Outlet(self, JointState, topics.SLAVE_COMMAND, CONTROL_QOS)
        self._prediction_pub = EvaluationOutlet(self, JointState, SLAVE_PREDICTION, CONTROL_QOS)
        self._device_sub: Subscription | None = self.create_subscription(
            JointState, topics.MASTER_DEVICE_STATE, self._on_device, CONTROL_QOS, raw=True)
        self._slave_state_input = PolledInput(self, JointState, topics.REMOTE_SLAVE_STATE,
                                              CONTROL_QOS, self._now)
        self.create_subscription(
            JointState, topics.REMOTE_ENVIRONMENT, self._on_environment, ENVIRONMENT_QOS,
            raw=True)
        self.diagnostics = Diagnostics(self, self.get_fully_qualified_name(), self.counters)
        self.safe_log = TransitionLog(self, "master", self.diagnostics.publish)
        self.output_guard = OutputGuard("master", self.get_logger().error)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        c = self.controller
        c.config = replace(c.config, bilateral=bilateral_gains(self.params.values),
                           motion=motion_gains(self.params.values))
        if "stale_timeout" in changed:
            c.link.timeout_s = self.params.get_float("stale_timeout")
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
            "predictor_starts": self.predictor_starts,
            "predictor_carried": self.predictor_carried,
            **c.device_guard.counters("device_"),
            "device_faulted": c.device_guard.faulted,
            **c.link.counters("remote_"),
            "remote_received": self.remote_received,
            "remote_faulted": c.link.faulted,
            "environment_received": self.environment_received,
            "environment_dropped": c.dropped_environment,
            "environment_malformed": self.malformed_environment,
            "environment_rejected": self.renderer.rejected if self.renderer else 0,
            **self.timing.summary(),
        }

    def take_device_in_process(self) -> None:
        """The device now calls `control` in this process: stop taking device/state."""
        if self._device_sub is not None:
            self.destroy_subscription(self._device_sub)
            self._device_sub = None

    def _on_device(self, data: bytes) -> None:
        try:
            sample = decode_checked(data, self.joint)
        except MalformedMessageError:
            self.controller.device_guard.reject(Rejection.LAYOUT)
            return
        self.control(sample)

    def control(self, sample: JointSample) -> float | None:
        """One control period on a device sample; publishes the device command and the
        slave command, returns the force command (N), None when the sample was dropped."""
        for data, arrival in self._slave_state_input.take():
            self._on_slave_state(data, arrival)
        now = self._now()
        predictor = self.controller.predictor
        started = predictor is not None and predictor.started
        out = self.controller.step(sample, now)
        if predictor is not None and predictor.started and not started:
            self.predictor_starts += 1
        if out is None:  # dropped by the device guard (counted there)
            return None
        self.timing.device(now, sample.stamp)
        self.steps += 1
        stamp = sample.stamp
        joint = self.joint
        command = out.slave_command
        # In-process (composed with its device) the command goes to the device directly and
        # is published only for observers and the recorder.
        command_wanted = self._device_sub is not None or self._command_pub.wanted
        if not self.output_guard.ok(out.force_command_n, *(command[1:4] if command else ())):
            if command_wanted:
                self._command_pub.publish(encode_joint_state(
                    JointSample(stamp, math.nan, math.nan, 0.0), joint))
            return 0.0
        u = out.force_command_n
        if command_wanted:
            self._command_pub.publish(encode_joint_state(
                JointSample(stamp, math.nan, math.nan, u), joint))
        if command is not None:
            self._slave_command_pub.publish(encode_joint_state(command, joint))
        if self._state_pub.wanted:
            self._state_pub.publish(encode_joint_state(out.state, joint))
        if self._prediction_pub.wanted:
            self._prediction_pub.publish(encode_joint_state(
                JointSample(stamp, out.slave_position, out.slave_velocity, out.slave_force),
                "slave"))
        if out.safe != self.safe_log.safe:
            if out.safe:
                # From the last sample the link accepted to this safe command (the device
                # applies it from its next period).
                self.stale_to_safe_s = now - self.controller.link.last_arrival
            elif started:  # back from a safe episode with the predictor still running
                self.predictor_carried += 1
            self.safe_log.update(out.safe, "slave link stale: zero force, no slave command")
        return u

    def _on_slave_state(self, data: bytes, arrival: float) -> None:
        self.remote_received += 1
        try:
            sample = decode_checked(data)
        except MalformedMessageError:
            self.controller.link.reject(Rejection.LAYOUT)
            return
        if self.controller.on_slave_state(sample, arrival):
            self.timing.remote(arrival, sample.stamp)

    def destroy_node(self) -> None:
        """Destroy the node and its polled inputs."""
        destroy_inputs(self)
        super().destroy_node()

    def _on_environment(self, data: bytes) -> None:
        self.environment_received += 1
        try:
            estimate = decode_environment(data)
        except ValueError:
            self.malformed_environment += 1
            return
        self.controller.on_environment(estimate, self._now())


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context."""
    return MasterNode(session.context, name, namespace), None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_master_node`."""
    return run(NODE_NAME, lambda session: [component(session)], argv)


if __name__ == "__main__":
    sys.exit(main())
