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

from rclpy.node import Node
from sensor_msgs.msg import JointState
from teleop_core.contract import CONTROL_QOS, ENVIRONMENT_QOS, from_environment_msg
from teleop_core.control.bilateral import BilateralGains, MotionGains
from teleop_core.device import LM2070
from teleop_core.estimation.contact_models import CONTACT_MODELS
from teleop_core.node_runtime import (
    Diagnostics,
    EvaluationPublisher,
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
from teleop_master.controller import (
    ControlMode,
    ForceFeedback,
    MasterConfig,
    MasterController,
    RenderPoint,
)
from teleop_master.rendering import EstimatedEnvironment, RenderingConfig

NODE_NAME = "teleop_master_node"
SLAVE_PREDICTION = "/master/slave_prediction"
"""The slave state and force the master's law used this period (for evaluation)."""
LAW_FIXED = "switching the law while running is not bumpless"

RENDER_FIXED = "the renderer is built at start-up"

_B = BilateralGains()
_R = RenderingConfig()
_M = MotionGains()

PARAMETERS: list[Param] = [
    *site_parameters(),
    Param("mode", "bilateral", "law: bilateral (4.17/4.18, 4.35/4.36) or motion (4.27)",
          choices=tuple(ControlMode), read_only=True, reason=LAW_FIXED),
    Param("predictor", True, "observer-predictor (4.19-4.26) on the delayed slave",
          read_only=True, reason=LAW_FIXED),
    Param("force_feedback", "delayed", "slave force reflected to the operator",
          choices=tuple(ForceFeedback), read_only=True, reason=LAW_FIXED),
    Param("render_point", "predicted", "where the local environment model is evaluated",
          choices=tuple(RenderPoint), read_only=True, reason=LAW_FIXED),
    Param("predictor_cutoff", 20.0, "network-disturbance filter g_nw (rad/s), 4.21", 0.1, 1e4,
          read_only=True, reason="the filter is discretised at start-up"),
    Param("slave_nominal.mass", LM2070.mass_kg,
          "slave nominal mass A_n (kg) scaling the slave command", 1e-3, 100.0,
          read_only=True, reason="must equal the slave's nominal mass"),
    Param("bilateral.position_weight", _B.position_weight, "C (1/s), 4.10", 0.0, 1e4),
    Param("bilateral.position_rate", _B.position_rate, "K_q (1/s), 4.11", 0.0, 1e4),
    Param("bilateral.force_damping", _B.force_damping, "K_y (1/s), 4.14", 0.0, 1e4),
    Param("bilateral.force_gain", _B.force_gain, "K_f/K_e (1/kg), 4.16", 0.0, 1e4),
    Param("motion.position_gain", _M.position_gain, "K_pos/A_n (1/s²) of 4.27", 0.0, 1e7),
    Param("motion.velocity_gain", _M.velocity_gain, "K_vel/A_n (1/s) of 4.27", 0.0, 1e5),
    Param("passivity", False, "time-domain passivity observer/controller at the operator port",
          read_only=True, reason=LAW_FIXED),
    Param("passivity.max_damping", 200.0, "largest damping the passivity controller adds "
          "(N s/m)", 0.0, 1e5, read_only=True, reason=LAW_FIXED),
    Param("rendering.model", "spring_damper", "contact model of the estimates (force_feedback "
          "local; must match the estimator's)", choices=tuple(CONTACT_MODELS), read_only=True,
          reason=RENDER_FIXED),
    Param("rendering.smoothing", _R.smoothing_s, "time constant of the rendered-θ update (s)",
          0.0, 10.0, read_only=True, reason=RENDER_FIXED),
    Param("rendering.tank_initial", _R.tank_initial_j, "initial energy of the rendering tank "
          "(J)", 0.0, 100.0, read_only=True, reason=RENDER_FIXED),
    Param("rendering.tank_max", _R.tank_max_j, "capacity of the rendering tank (J)", 0.0,
          100.0, read_only=True, reason=RENDER_FIXED),
]


def _bilateral(values: Mapping[str, Value]) -> BilateralGains:
    return BilateralGains(**{
        name: float(values[f"bilateral.{name}"])  # type: ignore[arg-type]
        for name in ("position_weight", "position_rate", "force_damping", "force_gain")
    })


def _motion(values: Mapping[str, Value]) -> MotionGains:
    return MotionGains(**{
        name: float(values[f"motion.{name}"])  # type: ignore[arg-type]
        for name in ("position_gain", "velocity_gain", "convergence_position",
                     "convergence_velocity")
    })


class MasterNode(Node):
    """ROS adapter of `MasterController`."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        self._now = ros_clock(self)
        self.timing = LoopTiming(1.0 / p.get_float("rate_hz"))
        dt, nominal, observers = site_config(p)
        config = MasterConfig(
            dt=dt,
            nominal=nominal,
            slave_nominal=replace(nominal, mass_kg=p.get_float("slave_nominal.mass")),
            observers=observers,
            mode=ControlMode(p.get_str("mode")),
            predictor=p.get_bool("predictor"),
            force_feedback=ForceFeedback(p.get_str("force_feedback")),
            render_point=RenderPoint(p.get_str("render_point")),
            bilateral=_bilateral(p.values),
            motion=_motion(p.values),
            predictor_cutoff_rad_s=p.get_float("predictor_cutoff"),
            stale_timeout_s=p.get_float("stale_timeout"),
            passivity=p.get_bool("passivity"),
            passivity_max_damping_n_s_per_m=p.get_float("passivity.max_damping"),
        )
        self.renderer = (
            EstimatedEnvironment(RenderingConfig(
                model=p.get_str("rendering.model"),
                smoothing_s=p.get_float("rendering.smoothing"),
                tank_initial_j=p.get_float("rendering.tank_initial"),
                tank_max_j=p.get_float("rendering.tank_max"),
            ))
            if config.force_feedback is ForceFeedback.LOCAL else None
        )
        self.controller = MasterController(config, self.renderer)
        self.joint = p.get_str("joint") or "master"
        self.guard = StreamGuard()
        self.malformed_environment = 0
        self.steps = 0
        self._command_pub = self.create_publisher(
            JointState, topics.MASTER_DEVICE_COMMAND, CONTROL_QOS)
        self._state_pub = EvaluationPublisher(
            self.create_publisher(JointState, topics.MASTER_STATE, CONTROL_QOS))
        self._slave_command_pub = self.create_publisher(
            JointState, topics.SLAVE_COMMAND, CONTROL_QOS)
        self._prediction_pub = EvaluationPublisher(
            self.create_publisher(JointState, SLAVE_PREDICTION, CONTROL_QOS))
        self.create_subscription(
            JointState, topics.MASTER_DEVICE_STATE, self._on_device, CONTROL_QOS, raw=True)
        self.create_subscription(
            JointState, topics.REMOTE_SLAVE_STATE, self._on_slave_state, CONTROL_QOS,
            raw=True)
        self.create_subscription(
            JointState, topics.REMOTE_ENVIRONMENT, self._on_environment, ENVIRONMENT_QOS)
        self.safe_log = TransitionLog(self, "master")
        self.output_guard = OutputGuard(self, "master")
        Diagnostics(self, self.get_fully_qualified_name(), self.counters)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        c = self.controller
        c.config = replace(c.config, bilateral=_bilateral(self.params.values),
                           motion=_motion(self.params.values))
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
            "device_dropped_nonfinite": self.guard.dropped_nonfinite,
            "device_dropped_out_of_order": self.guard.dropped_out_of_order,
            "remote_dropped_nonfinite": c.link.dropped_nonfinite,
            "remote_dropped_out_of_order": c.link.dropped_out_of_order,
            "environment_dropped": c.dropped_environment,
            "environment_malformed": self.malformed_environment,
            "environment_rejected": self.renderer.rejected if self.renderer else 0,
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
        stamp = sample.stamp
        joint = self.joint
        command = out.slave_command
        if not self.output_guard.ok(out.force_command_n, *(command[1:4] if command else ())):
            self._command_pub.publish(encode_joint_state(
                JointSample(stamp, math.nan, math.nan, 0.0), joint))
            return
        self._command_pub.publish(encode_joint_state(
            JointSample(stamp, math.nan, math.nan, out.force_command_n), joint))
        if command is not None:
            self._slave_command_pub.publish(encode_joint_state(command, joint))
        if self._state_pub.wanted:
            self._state_pub.publish(encode_joint_state(out.state, joint))
        if self._prediction_pub.wanted:
            self._prediction_pub.publish(encode_joint_state(
                JointSample(stamp, out.slave_position, out.slave_velocity, out.slave_force),
                "slave"))
        if out.safe != self.safe_log.safe:
            self.safe_log.update(out.safe, ": slave link stale, zero force, no slave command")

    def _on_slave_state(self, data: bytes) -> None:
        sample, now = decode_or_nan(data), self._now()
        if self.controller.on_slave_state(sample, now):
            self.timing.remote(now, sample.stamp)

    def _on_environment(self, msg: JointState) -> None:
        try:
            estimate = from_environment_msg(msg)
        except ValueError:
            self.malformed_environment += 1
            return
        self.controller.on_environment(estimate, self._now())


def _build() -> tuple[Node, Wake | None]:
    return MasterNode(), None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_master_node`."""
    return run(NODE_NAME, _build, argv)


if __name__ == "__main__":
    sys.exit(main())
