"""`teleop_estimator_node`: online environment estimation at the slave site (thesis ch. 5).

Every `/slave/state` sample (q m, q̇ m/s, f̂ N = RFOB force) goes to
`EnvironmentEstimator.update`, in order; after it, once per `publish_period` seconds of sample
time (decimated on the stamps, not by a timer), the current estimate is published on
`/slave/environment` (the named-vector layout of `teleop_core.samples.EnvironmentEstimate`),
stamped with the sample it follows. Samples that are non-finite or out of order are dropped
and counted.

The samples come in batches, never one executor event each: composed with the slave
controller (`teleop_runtime.composition`) it hands them over in-process (`consume`); on its
own, the node drains a polled input (`teleop_runtime.inputs`, a history of `SAMPLE_DEPTH`)
every `INPUT_PERIOD_S` (its process then takes 5.5–6.3 % of a core at 1 kHz against
11.7–14 % with an executor callback per sample: `--layout per-node`, 2 runs each), and
/diagnostics reports how many publishers that input has matched
(`state_publishers`: whoever starts a stream for it, a bag player, can wait for it).
"""

from __future__ import annotations

import sys
from collections import deque
from collections.abc import Mapping, Sequence

from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState
from teleop_core.device import LM2070
from teleop_core.guards import Plausibility, Rejection, SampleGuard
from teleop_core.parameters import Value
from teleop_core.samples import JointSample
from teleop_core.wire import MalformedMessageError, encode_environment
from teleop_core.wire.checked import decode_checked
from teleop_runtime.contract import ENVIRONMENT_QOS, SAMPLE_QOS, ros_clock
from teleop_runtime.diagnostics import Diagnostics
from teleop_runtime.inputs import PolledInput, destroy_inputs
from teleop_runtime.outlet import Outlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import IDLE_TIMEOUT_S, Component, Session, run

from teleop_core import topics
from teleop_estimator.config import PARAMETERS, environment_estimator

NODE_NAME = "teleop_estimator_node"
STAMP_TOLERANCE_S = 1e-9
"""A sample stamped this much before a publication time still triggers it (float rounding)."""
INPUT_PERIOD_S = 0.01
"""How often the node on its own drains its input (s): 10 samples a batch at 1 kHz, far below
the input's history of `SAMPLE_DEPTH`."""
class EstimatorNode(Node):
    """ROS adapter of `EnvironmentEstimator`."""

    def __init__(
        self, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None,
    ) -> None:
        super().__init__(name, context=context, namespace=namespace)
        self.params = p = Parameters(self, PARAMETERS, apply=self._apply)
        self.estimator = environment_estimator(p)
        self.period = p.get_float("publish_period")
        self.guard = SampleGuard(Plausibility.for_state(LM2070))
        self._now = ros_clock(self)
        self.published = 0
        self._next = -float("inf")
        self._pub = Outlet(self, JointState, topics.SLAVE_ENVIRONMENT, ENVIRONMENT_QOS)
        self._state_input: PolledInput | None = PolledInput(
            self, JointState, topics.SLAVE_STATE, SAMPLE_QOS, self._now)
        self._batch: deque[JointSample] = deque()
        self.received = 0
        self.largest_batch = 0
        Diagnostics(self, self.get_fully_qualified_name(), self.counters)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        if "publish_period" in changed:
            self.period = self.params.get_float("publish_period")

    def counters(self) -> dict[str, float | int | str | bool]:
        """What /diagnostics reports."""
        e = self.estimator
        return {
            "received": self.received, "largest_batch": self.largest_batch,
            "samples": e.samples, "contact_samples": e.contact_samples,
            "rejected": e.rejected, "in_contact": e.in_contact, "published": self.published,
            "in_process": self._state_input is None,
            "state_publishers": (self._state_input.publisher_count()
                                 if self._state_input is not None else 0),
            **self.guard.counters(),
            "faulted": self.guard.faulted,
        }

    def take_state_in_process(self) -> None:
        """The slave controller hands its state over in this process (`consume`)."""
        if self._state_input is not None:
            destroy_inputs(self)
            self._state_input = None

    def consume(self, sample: JointSample) -> None:
        """Queue one state sample; `wake` works through the queue between control periods."""
        self._batch.append(sample)

    def wake(self) -> float:
        """Estimate on every sample queued or received since the last wake, in order; the
        time (s) until the next wake."""
        state_input = self._state_input
        if state_input is not None:
            taken = state_input.take()
            self.largest_batch = max(self.largest_batch, len(taken))
            for data, _ in taken:
                self._on_state(data)
            return INPUT_PERIOD_S
        batch = self._batch
        if batch:
            self.largest_batch = max(self.largest_batch, len(batch))
            while batch:
                self._update(batch.popleft())
        return IDLE_TIMEOUT_S

    def destroy_node(self) -> None:
        """Destroy the node and its polled input."""
        destroy_inputs(self)
        super().destroy_node()

    def _on_state(self, data: bytes) -> None:
        try:
            sample = decode_checked(data)
        except MalformedMessageError:
            self.received += 1
            self.guard.reject(Rejection.LAYOUT)
            return
        self._update(sample)

    def _update(self, sample: JointSample) -> None:
        self.received += 1
        if not self.guard.accept(sample, self._now()):
            return
        self.estimator.update(sample)
        stamp = sample.stamp
        if stamp + STAMP_TOLERANCE_S >= self._next:
            following = self._next + self.period
            self._next = following if following > stamp else stamp + self.period
            self._pub.publish(encode_environment(self.estimator.estimate(stamp)))
            self.published += 1


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context."""
    node = EstimatorNode(session.context, name, namespace)
    return node, node.wake


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_estimator_node`."""
    return run(NODE_NAME, lambda session: [component(session)], argv)


if __name__ == "__main__":
    sys.exit(main())
