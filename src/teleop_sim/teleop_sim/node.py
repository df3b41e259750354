"""`teleop_sim_node`: one simulated site (motor + operator or environment) as a device node.

Publishes `device/state` (position m, velocity m/s, effort = applied force N) every device
period and the ground truth (`/master/sim/operator_force` or `/slave/sim/environment_force`,
WrenchStamped force.x in DESIGN's sign); subscribes `device/command` (effort = force command,
N). The plant integrates at `sim_rate_hz` inside. What the device does with the commands is
`teleop_sim.device_behaviour.DeviceBehaviour` (shared with the emulated CiA 402 drive): the
command is held between periods (zero-order hold) and replaced by zero force when none came
for `command_timeout` (the device's safe state); a command is applied over the device period
it arrived in, or `setpoint_latency` periods later (1 behaves like a CiA 402 drive, which
applies a setpoint at the next SYNC); non-finite or out-of-order commands are dropped and
counted.

Time (docs/nodes.md): in real time the node paces itself on the monotonic clock and stamps
samples with the ROS time of its start plus k periods; with `publish_clock` it publishes
`/clock` and advances simulated time by one period per tick at `time_scale` × real time; with
`use_sim_time` (and no `publish_clock`) it steps on `/clock`, one period per 1/rate_hz of
clock advance, so two simulated sites stay in lockstep.
The scripted load (operator motion, environment schedule) runs on scenario time
t = stamp − `epoch`; `epoch` 0 means the node's own start. The graph harness sets a common
epoch on both sites once the graph is connected.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence

from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from teleop_core.device import LM2070
from teleop_core.guards import DEFAULT_FUTURE_TOLERANCE_S, Plausibility
from teleop_core.parameters import Value
from teleop_core.samples import JointSample
from teleop_core.wire import decode_or_nan, encode_clock, encode_joint_state, encode_wrench
from teleop_runtime.clock import SimulatedClock
from teleop_runtime.composition import DeviceController
from teleop_runtime.contract import CLOCK_QOS, CONTROL_QOS, EVENT_QOS, now_s
from teleop_runtime.diagnostics import Diagnostics, TransitionLog
from teleop_runtime.outlet import EvaluationOutlet, Outlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import Component, Session, run

from teleop_core import topics
from teleop_sim.config import PARAMETERS, simulated_site, validate
from teleop_sim.device_behaviour import DeviceBehaviour

NODE_NAME = "teleop_sim_node"
class SimNode(Node):
    """A simulated device site: the plant, its load and the device topics."""

    def __init__(
        self, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None, *, clock: SimulatedClock,
    ) -> None:
        """`clock`: the process's simulated time, which this node drives (`publish_clock`)
        or steps on (`use_sim_time`)."""
        super().__init__(name, context=context, namespace=namespace)
        self.params = p = Parameters(self, PARAMETERS, validate=validate, apply=self._apply)
        self.role = p.get_str("role")
        self.joint = p.get_str("joint") or self.role
        self.dt = 1.0 / p.get_float("rate_hz")
        master = self.role == "master"
        self.device, self.load = simulated_site(p)
        self.publish_clock = p.get_bool("publish_clock")
        self.stepped = not self.publish_clock and bool(
            self.get_parameter("use_sim_time").value
        )
        self._state_pub = EvaluationOutlet(
            self, JointState,
            topics.MASTER_DEVICE_STATE if master else topics.SLAVE_DEVICE_STATE, CONTROL_QOS,
        )
        self._truth_pub = EvaluationOutlet(
            self, WrenchStamped,
            topics.MASTER_SIM_OPERATOR_FORCE if master else topics.SLAVE_SIM_ENVIRONMENT_FORCE,
            EVENT_QOS,
        )
        self._clock_pub = (
            Outlet(self, Clock, topics.CLOCK, CLOCK_QOS) if self.publish_clock else None
        )
        self._set_clock = clock.drive() if self.publish_clock else None
        self._command_sub: Subscription | None = self.create_subscription(
            JointState, topics.MASTER_DEVICE_COMMAND if master else topics.SLAVE_DEVICE_COMMAND,
            self._on_command, CONTROL_QOS, raw=True,
        )
        self._controller: DeviceController | None = None
        if self.stepped:
            clock.listen(self._on_clock)
        self.k = 0
        self.base: float | None = None
        self.behaviour = DeviceBehaviour(
            command_timeout_s=p.get_float("command_timeout"),
            setpoint_latency=p.get_int("setpoint_latency"),
            plausibility=Plausibility.for_command(LM2070),
            future_tolerance_s=DEFAULT_FUTURE_TOLERANCE_S)
        """Command checks, hold, timeout and setpoint latency, on device time (the stamps)."""
        self.overruns = 0
        self.caught_up = 0
        """Periods run late, one by one, by a tick that woke up late (`catch_up`)."""
        self.slipped_s = 0.0
        """With publish_clock: real time (s) the schedule slipped because a tick woke up late
        (simulated time stood still meanwhile), so after `paced_s` of real time simulated
        time has run time_scale · (paced_s − slipped_s)."""
        self._catch_up = p.get_int("catch_up")
        self.samples = 0
        self._epoch = p.get_float("epoch")
        self._wall_period = self.dt / p.get_float("time_scale")
        self._next_wall = math.nan
        self._start_wall = math.nan
        self._pace = time.perf_counter if self.publish_clock else time.time
        self._safe_log = TransitionLog(self, f"{self.role} device")
        Diagnostics(self, f"{self.get_fully_qualified_name()}", self.counters)

    def _apply(self, changed: Mapping[str, Value]) -> None:
        if "command_timeout" in changed:
            self.behaviour.command_timeout_s = self.params.get_float("command_timeout")
        if "catch_up" in changed:
            self._catch_up = self.params.get_int("catch_up")
        if "time_scale" in changed:
            self._wall_period = self.dt / self.params.get_float("time_scale")
        if "epoch" in changed:
            self._epoch = self.params.get_float("epoch")
            self._update_offset()

    def _update_offset(self) -> None:
        if self.base is not None:
            self.load.offset = self.base - self._epoch if self._epoch > 0.0 else 0.0

    def counters(self) -> dict[str, float | int | str | bool]:
        """What /diagnostics reports."""
        b = self.behaviour
        return {
            "samples": self.samples, "overruns": self.overruns, "caught_up": self.caught_up,
            "slipped_s": self.slipped_s, "paced_s": self._pace() - self._start_wall,
            "commands": b.commands,
            **b.guard.counters(),
            "zero_force": bool(self._safe_log.safe), "stamp": self.stamp,
        }

    @property
    def stamp(self) -> float:
        """Stamp of the current device period (s); NaN before the first."""
        return math.nan if self.base is None else self.base + self.k * self.dt

    def attach_controller(self, controller: DeviceController) -> None:
        """Serve `controller` in this process: each device period calls its `control` with
        the new state and applies the force it returns, as a command that arrived in that
        period (device/command is no longer taken from DDS)."""
        controller.take_device_in_process()
        if self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None
        self._controller = controller

    def _on_command(self, data: bytes) -> None:
        command = decode_or_nan(data)
        self._take_command(command.stamp, command.effort)

    def _take_command(self, stamp: float, effort: float) -> None:
        """A command that arrived in the current device period: checked, then held."""
        self.behaviour.take(stamp, effort, self.stamp)

    def _start(self, base: float) -> None:
        self.base = base
        self._update_offset()

    def _tick(self, periods: int) -> None:
        """Advance `periods` device periods under the held command, publish the new state."""
        assert self.base is not None
        behaviour = self.behaviour
        force = behaviour.period(self.stamp)
        self._safe_log.update(
            behaviour.zero_force,
            f"no command for {behaviour.command_timeout_s:g} s: zero force")
        reading = self.device.advance(force, periods * self.dt)
        self.k += periods
        self.overruns += periods - 1
        self.samples += 1
        stamp = self.base + self.k * self.dt
        if self._clock_pub is not None:
            assert self._set_clock is not None
            self._set_clock(stamp)  # the process's clocks first: its controller's period
            self._clock_pub.publish(encode_clock(stamp))
        _, position, velocity, effort, echo = reading.sample
        sample = JointSample(stamp, position, velocity, effort, echo)
        if self._controller is None or self._state_pub.wanted:
            # In-process the controller gets the sample directly: published for observers.
            self._state_pub.publish(encode_joint_state(sample, self.joint))
        if self._truth_pub.wanted:
            self._truth_pub.publish(encode_wrench(stamp, reading.external_force_n, self.joint))
        controller = self._controller
        if controller is not None:
            command = controller.control(sample)
            if command is not None:
                self._take_command(stamp, command)

    def _on_clock(self, t: float) -> None:
        """Stepped mode: a new simulated time `t` (s) from /clock."""
        if self.base is None:
            self._start(t)
            return
        periods = round((t - self.stamp) / self.dt)
        if periods >= 1:
            self._tick(periods)

    def wake(self) -> float:
        """Paced modes: run the periods that are due; the time to the next one (s)."""
        if self.stepped:
            return 0.1
        # Real time paces on the ROS (system) clock the stamps are on, so that a stamp is never
        # ahead of the receivers' clocks (their guards drop future samples) however the
        # monotonic clock drifts; simulated time paces on the monotonic clock.
        pace = self._pace
        wall = pace()
        if self.base is None:
            start = 0.0 if self.publish_clock else now_s(self)
            self._start(start)
            self._start_wall = wall
            self._next_wall = (wall if self.publish_clock else start) + self._wall_period
            return self._wall_period
        if wall >= self._next_wall and self.publish_clock:
            # Simulated time is this node's to give: a late tick runs one period and the
            # schedule slips, so the clock never runs faster than `time_scale` and no period is
            # skipped (slower only as far as the machine forces it, by `slipped_s`).
            self._tick(1)
            if wall - self._next_wall > self._wall_period:
                self.slipped_s += wall - self._next_wall
                self._next_wall = wall
            self._next_wall += self._wall_period
        elif wall >= self._next_wall:
            periods = 1 + int((wall - self._next_wall) / self._wall_period)
            # Catching up needs the controller in this thread: a standalone device, like a
            # drive on its bus, runs on and its controller takes what it gets.
            if periods <= (self._catch_up if self._controller is not None else 1):
                for _ in range(periods):
                    self._tick(1)
                self.caught_up += periods - 1
            else:
                self._tick(periods)
            self._next_wall += periods * self._wall_period
        return self._next_wall - pace()


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context, with its paced work."""
    node = SimNode(session.context, name, namespace, clock=session.clock)
    return node, node.wake


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_sim_node`."""
    return run(NODE_NAME, lambda session: [component(session)], argv)


if __name__ == "__main__":
    sys.exit(main())
