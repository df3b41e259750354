"""`teleop_estimator_node`: online environment estimation at the slave site (thesis ch. 5).

Every `/slave/state` sample (q m, q̇ m/s, f̂ N = RFOB force) goes to
`EnvironmentEstimator.update`; in the same callback, once per `publish_period` seconds of
sample time (decimated on the stamps, not by a timer), the current estimate is published on
`/slave/environment` (the named-vector layout of `teleop_core.samples.EnvironmentEstimate`),
stamped with the sample it follows. Samples that are non-finite or out of order are dropped
and counted.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence

from rclpy.node import Node
from sensor_msgs.msg import JointState
from teleop_core.contract import CONTROL_QOS, ENVIRONMENT_QOS, to_environment_msg
from teleop_core.estimation.contact_models import CONTACT_MODELS
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N
from teleop_core.estimation.estimator import make_environment_estimator
from teleop_core.estimation.rls import ESTIMATORS
from teleop_core.node_runtime import (
    Diagnostics,
    Param,
    Parameters,
    StreamGuard,
    Value,
    Wake,
    decode_or_nan,
    run,
)

from teleop_core import topics

NODE_NAME = "teleop_estimator_node"
STAMP_TOLERANCE_S = 1e-9
"""A sample stamped this much before a publication time still triggers it (float rounding)."""
RESTART = "changing the estimator restarts the estimation: restart the node"

PARAMETERS: list[Param] = [
    Param("model", "spring_damper", "contact model (5.7-5.9 and variants)",
          choices=tuple(CONTACT_MODELS), read_only=True, reason=RESTART),
    Param("estimator", "rls", "least-squares estimator (5.11-5.18)", choices=tuple(ESTIMATORS),
          read_only=True, reason=RESTART),
    Param("forgetting", 0.999, "forgetting factor λ (rls, averaged_rls)", 0.5, 1.0,
          read_only=True, reason=RESTART),
    Param("directional_forgetting", True, "forget only along the regressor (rls, averaged_rls; "
          "no wind-up in static contact)", read_only=True, reason=RESTART),
    Param("window", 0, "window r in samples (averaged_rls, sliding_window_rls; 0 = default)",
          0, 1_000_000, read_only=True, reason=RESTART),
    Param("contact_threshold", DEFAULT_THRESHOLD_N, "contact when the RFOB force exceeds this (N)",
          1e-3, 100.0, read_only=True, reason=RESTART),
    Param("contact_latch", "refined", "contact position q_e: the threshold crossing (thesis) "
          "or refined by the model fit", choices=("crossing", "refined"), read_only=True,
          reason=RESTART),
    Param("standstill_speed", 0.0, "rows slower than this are not fed: at rest the RFOB force "
          "carries the stiction (m/s; 0 = all)", 0.0, 1.0, read_only=True, reason=RESTART),
    Param("force_lag", 500.0, "RFOB bandwidth g_r for filter matching (rad/s; 0 = off)", 0.0,
          1e5, read_only=True, reason=RESTART),
    Param("publish_period", 0.01, "period of /slave/environment in sample time (s)", 1e-4,
          10.0),
]


class EstimatorNode(Node):
    """ROS adapter of `EnvironmentEstimator`."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        window = p.get_int("window")
        force_lag = p.get_float("force_lag")
        estimator_name = p.get_str("estimator")
        self.estimator = make_environment_estimator(
            p.get_str("model"),
            estimator_name,
            forgetting=p.get_float("forgetting") if estimator_name != "sliding_window_rls"
            else None,
            window=window or None,
            directional_forgetting=p.get_bool("directional_forgetting"),
            contact_threshold_n=p.get_float("contact_threshold"),
            force_lag_rad_s=force_lag if force_lag > 0.0 else None,
            contact_latch=p.get_str("contact_latch"),
            standstill_speed_m_s=p.get_float("standstill_speed"),
        )
        self.period = p.get_float("publish_period")
        self.guard = StreamGuard()
        self.published = 0
        self._next = -float("inf")
        self._pub = self.create_publisher(JointState, topics.SLAVE_ENVIRONMENT, ENVIRONMENT_QOS)
        self.create_subscription(JointState, topics.SLAVE_STATE, self._on_state, CONTROL_QOS,
                                 raw=True)
        Diagnostics(self, self.get_fully_qualified_name(), self.counters)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        if "publish_period" in changed:
            self.period = self.params.get_float("publish_period")

    def counters(self) -> dict[str, float | int | str | bool]:
        """What /diagnostics reports."""
        e = self.estimator
        return {
            "samples": e.samples, "contact_samples": e.contact_samples,
            "rejected": e.rejected, "in_contact": e.in_contact, "published": self.published,
            "dropped_nonfinite": self.guard.dropped_nonfinite,
            "dropped_out_of_order": self.guard.dropped_out_of_order,
        }

    def _on_state(self, data: bytes) -> None:
        sample = decode_or_nan(data)
        if not self.guard.accept(sample):
            return
        self.estimator.update(sample)
        stamp = sample.stamp
        if stamp + STAMP_TOLERANCE_S >= self._next:
            following = self._next + self.period
            self._next = following if following > stamp else stamp + self.period
            self._pub.publish(to_environment_msg(self.estimator.estimate(stamp)))
            self.published += 1


def _build() -> tuple[Node, Wake | None]:
    return EstimatorNode(), None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_estimator_node`."""
    return run(NODE_NAME, _build, argv)


if __name__ == "__main__":
    sys.exit(main())
