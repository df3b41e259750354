"""What every teleop node process shares: parameters, the spin loop, guards, diagnostics, wire.

ROS-specific (rclpy), so only node modules import it; the algorithms stay ROS-free.

- `Param` tables are declared with a full `ParameterDescriptor` (description, range, read-only
  with its reason). Bad values are rejected at declaration (the process exits with status 2
  and one line on stderr) and at run time (the set-parameters call fails with the reason).
- `spin` drives an `EventsExecutor` with `spin_once(timeout_sec=…)` only (DESIGN §7:
  `EventsExecutor.spin()` hangs here); a node that has paced work (the simulator's device
  period, the channel's next delivery) gives the loop a `wake` callback that does the work due
  and returns how long the loop may sleep. SIGINT and SIGTERM only set a stop flag that the
  loop checks between `spin_once` calls (rclpy's own handlers are off): a signal can then never
  raise inside a callback, where the EventsExecutor turns the KeyboardInterrupt into a
  RuntimeError and the node would exit with status 1 instead of stopping cleanly.
- `StreamGuard` drops and counts non-finite or out-of-order samples, `OutputGuard` keeps a
  non-finite controller output from an actuator, `TransitionLog` logs a safe-state change
  once, `LoopTiming` measures period jitter and latencies, `Diagnostics` publishes counters on
  /diagnostics every second.
- `encode_joint_state` / `decode_joint_state` (and the wrench pair) write and read the CDR
  bytes of the 1 kHz streams directly, equal to `teleop_core.contract`'s conversion followed
  by rclpy's serialization, at a quarter of its cost.
"""

from __future__ import annotations

import faulthandler
import gc
import math
import os
import signal
import struct
import sys
import threading
import time
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from teleop_core.control.bilateral import MotionGains
from teleop_core.control.observers import FrictionModel
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError, TeleopError
from teleop_core.samples import ECHO_NAME, JointSample
from teleop_core.site import ObserverConfig

Value = float | int | bool | str | list[str]
"""Types of the parameters the teleop nodes declare."""

UNBOUNDED = sys.float_info.max
"""Upper bound of an open range: rclpy accepts +inf at an infinite bound, the largest float
rejects it like any other out-of-range value."""

EXIT_CONFIG = 2
"""Exit status of a node whose parameters were rejected."""

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_PERIOD_S = 1.0
DIAGNOSTICS_QOS = QoSProfile(depth=10)  # type: ignore[no-untyped-call]


@dataclass(frozen=True)
class Param:
    """One declared parameter: its default fixes the ROS type; numbers have a closed range.

    `read_only` parameters can only be given at start-up; `reason` says why (it goes into the
    descriptor's additional constraints, so `ros2 param describe` shows it).
    """

    name: str
    default: Value
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    reason: str = ""

    def descriptor(self) -> ParameterDescriptor:
        """The ROS descriptor: description, range or choices, read-only and its reason."""
        notes = []
        if self.choices:
            notes.append("one of: " + ", ".join(c or "''" for c in self.choices))
        if self.read_only:
            notes.append("read-only: " + (self.reason or "fixed at start-up"))
        d = ParameterDescriptor(
            description=self.description,
            additional_constraints="; ".join(notes),
            read_only=self.read_only,
        )
        if (self.minimum is None and self.maximum is None) or isinstance(self.default, bool):
            return d
        lo = -UNBOUNDED if self.minimum is None else self.minimum
        hi = UNBOUNDED if self.maximum is None or math.isinf(self.maximum) else self.maximum
        if isinstance(self.default, int):
            d.integer_range = [
                IntegerRange(from_value=int(max(lo, -(2**63))), to_value=int(min(hi, 2**63 - 1)),
                             step=1)
            ]
        elif isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        return d

    def check(self, value: object) -> str | None:
        """Why `value` is not acceptable (beyond the ROS type and range checks), or None."""
        if self.choices and value not in self.choices:
            return f"{self.name} = {value!r} is not one of {', '.join(self.choices)}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} = {value!r} must be finite"
        return None

    def range_text(self) -> str:
        """Range for documentation tables."""
        if self.choices:
            return " \\| ".join(f"`{c}`" if c else "`''`" for c in self.choices)
        if self.minimum is None and self.maximum is None:
            return ""

        def number(x: float) -> str:
            return str(int(x)) if isinstance(self.default, int) else f"{x:g}"

        lo = "(−∞" if self.minimum is None else f"[{number(self.minimum)}"
        hi = ("∞)" if self.maximum is None or math.isinf(self.maximum)
              else f"{number(self.maximum)}]")
        return f"{lo}, {hi}"

    def default_text(self) -> str:
        """Default for documentation tables, as YAML writes it."""
        value = self.default
        if isinstance(value, bool):
            return "`true`" if value else "`false`"
        if isinstance(value, str):
            return f"`{value}`" if value else "`''`"
        if isinstance(value, list):
            return "<br>".join(f"`{v}`" for v in value)
        return repr(value)


Validator = Callable[[Mapping[str, Value]], str | None]
"""Cross-parameter check on the full set of values: the reason they are wrong, or None."""
Applier = Callable[[Mapping[str, Value]], None]
"""Applies changed values (name → new value) after they were accepted at run time."""


class Parameters:
    """A `Param` table declared on a node, with validation at declaration and at run time."""

    def __init__(
        self,
        node: Node,
        table: Sequence[Param],
        *,
        validate: Validator | None = None,
        apply: Applier | None = None,
    ) -> None:
        """Declare every parameter of `table`; ConfigError names the first bad one."""
        self._node = node
        self._table = {p.name: p for p in table}
        self._validate = validate
        self._apply = apply
        self._declared = False
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)
        self.values: dict[str, Value] = {}
        for p in table:
            try:
                param = node.declare_parameter(p.name, p.default, p.descriptor())
            except InvalidParameterTypeException:
                kind = type(p.default).__name__
                hint = " (write floats with a decimal point)" if kind == "float" else ""
                raise ConfigError(f"parameter {p.name} must be of type {kind}{hint}") from None
            except InvalidParameterValueException as exc:
                raise ConfigError(f"parameter {p.name}: {_reason(exc)}") from None
            except ParameterException as exc:
                raise ConfigError(f"parameter {p.name}: {exc}") from None
            self.values[p.name] = _plain(param.value)
        if validate is not None:
            problem = validate(self.values)
            if problem is not None:
                raise ConfigError(problem)
        self._declared = True

    def __getitem__(self, name: str) -> Value:
        return self.values[name]

    def get_float(self, name: str) -> float:
        """A float parameter's value."""
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"parameter {name} = {value!r} is not a number")
        return float(value)

    def get_int(self, name: str) -> int:
        """An integer parameter's value."""
        value = self.values[name]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"parameter {name} = {value!r} is not an integer")
        return value

    def get_bool(self, name: str) -> bool:
        """A boolean parameter's value."""
        value = self.values[name]
        if not isinstance(value, bool):
            raise ConfigError(f"parameter {name} = {value!r} is not a boolean")
        return value

    def get_str(self, name: str) -> str:
        """A string parameter's value."""
        value = self.values[name]
        if not isinstance(value, str):
            raise ConfigError(f"parameter {name} = {value!r} is not a string")
        return value

    def get_strings(self, name: str) -> list[str]:
        """A string-array parameter's value."""
        value = self.values[name]
        if not isinstance(value, list):
            raise ConfigError(f"parameter {name} = {value!r} is not a string array")
        return [str(v) for v in value]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        merged = dict(self.values)
        for param in params:
            spec = self._table.get(param.name)
            if spec is None:  # use_sim_time and other parameters rclpy owns
                continue
            value = _plain(param.value)
            problem = spec.check(value)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
            merged[param.name] = value
        if self._declared and self._validate is not None:
            problem = self._validate(merged)
            if problem is not None:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def _on_post_set(self, params: list[Parameter]) -> None:
        changed = {p.name: _plain(p.value) for p in params if p.name in self._table}
        self.values.update(changed)
        if self._declared and changed and self._apply is not None:
            self._apply(changed)


def _plain(value: object) -> Value:
    """rclpy's parameter value as a plain Python value (arrays become lists)."""
    if isinstance(value, bool | int | float | str):
        return value
    if value is None:
        return ""
    return [str(v) for v in value]  # type: ignore[attr-defined]


def _reason(exc: InvalidParameterValueException) -> str:
    """The reason part of rclpy's message."""
    text = str(exc)
    marker = "Reason: "
    if marker in text:
        text = text.split(marker, 1)[1]
        text = text.rsplit(":", 1)[0]
    return text


def parameter_table_markdown(table: Sequence[Param]) -> str:
    """A Markdown table of a node's parameters (docs/nodes.md)."""
    lines = ["| parameter | default | range | runtime | meaning |", "|---|---|---|---|---|"]
    for p in table:
        runtime = f"no ({p.reason})" if p.read_only and p.reason else (
            "no" if p.read_only else "yes")
        lines.append(f"| `{p.name}` | {p.default_text()} | {p.range_text()} | {runtime} | "
                     f"{p.description} |")
    return "\n".join(lines)


def now_s(node: Node) -> float:
    """The node's ROS time (system time, or /clock with use_sim_time), seconds."""
    return float(node.get_clock().now().nanoseconds) * 1e-9


def ros_clock(node: Node) -> Callable[[], float]:
    """A cheap reader of the node's ROS time (s), for per-message use.

    Without `use_sim_time` ROS time is the system clock, so `time.time` (0.1 µs) replaces
    `Clock.now` (about 4 µs); with it, the node's clock follows /clock. Fixed at start-up.
    """
    if not node.get_parameter("use_sim_time").value:
        return time.time
    clock = node.get_clock()
    return lambda: float(clock.now().nanoseconds) * 1e-9


class TransitionLog:
    """Logs a safe-state change once, when it happens, not every period."""

    def __init__(self, node: Node, what: str) -> None:
        self._node = node
        self._what = what
        self.safe: bool | None = None
        self.transitions = 0

    def update(self, safe: bool, detail: str = "") -> None:
        """Record this period's state; log when it differs from the last one."""
        if safe == self.safe:
            return
        logger = self._node.get_logger()  # type: ignore[no-untyped-call]
        if safe:
            logger.warning(f"{self._what}: safe state{detail}")
        elif self.safe is not None:
            logger.info(f"{self._what}: link up, leaving the safe state")
        else:
            logger.info(f"{self._what}: link up")
        if self.safe is not None:
            self.transitions += 1
        self.safe = safe


class Diagnostics:
    """Publishes `/diagnostics` (DiagnosticArray) every second from a counters callback."""

    def __init__(
        self,
        node: Node,
        name: str,
        values: Callable[[], Mapping[str, float | int | str | bool]],
        level: Callable[[], int] | None = None,
    ) -> None:
        self._node = node
        self._name = name
        self._values = values
        self._level = level
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS)
        node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish)

    def publish(self) -> None:
        """Send one DiagnosticArray with the current values."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [status(self._name, self._values(),
                             self._level() if self._level is not None else 0)]
        self._pub.publish(msg)


def status(
    name: str, values: Mapping[str, float | int | str | bool], level: int = 0, message: str = ""
) -> DiagnosticStatus:
    """One DiagnosticStatus with key/value pairs (numbers as repr-exact text)."""
    s = DiagnosticStatus()
    s.level = bytes([level])
    s.name = name
    s.message = message or ("ok" if level == 0 else "warning")
    s.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    return s


def _text(value: float | int | str | bool) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


class EvaluationPublisher:
    """Publishes only while someone subscribes (checked every `recheck_s`): for the topics
    that exist for evaluation (ground truth, predictions), which cost CPU at 1 kHz."""

    __slots__ = ("_next_check", "_publisher", "_recheck_s", "_wanted")

    def __init__(self, publisher: Publisher, recheck_s: float = 0.25) -> None:
        self._publisher = publisher
        self._recheck_s = recheck_s
        self._next_check = -math.inf
        self._wanted = False

    @property
    def wanted(self) -> bool:
        """True when the topic has a subscriber (re-checked every `recheck_s`)."""
        now = time.monotonic()
        if now >= self._next_check:
            self._next_check = now + self._recheck_s
            self._wanted = self._publisher.get_subscription_count() > 0
        return self._wanted

    def publish(self, data: bytes) -> None:
        """Publish serialized `data` (callers test `wanted` first to skip encoding)."""
        self._publisher.publish(data)


Wake = Callable[[], float]
"""Does the paced work that is due and returns the longest the loop may now sleep (s)."""


def spin(
    node: Node, stop: threading.Event, wake: Wake | None = None, idle_timeout_s: float = 0.1
) -> None:
    """Process callbacks until `stop` is set (SIGINT, SIGTERM in `run`) or the context shuts
    down (rclpy.shutdown)."""
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    context = node.context
    try:
        while context.ok() and not stop.is_set():
            timeout = wake() if wake is not None else idle_timeout_s
            executor.spin_once(timeout_sec=max(0.0, timeout))
    except ExternalShutdownException:
        pass
    finally:
        # Hand the node back before the executor goes: `destroy_node` waits, holding the GIL,
        # until no one else uses the node's handle, and an executor that still has the node
        # can hold it (seen: a sim node hanging there at the end of a run).
        executor.remove_node(node)
        executor.shutdown()


NodeFactory = Callable[[], tuple[Node, Wake | None]]

TEARDOWN_LIMIT_S = 3.0
"""Longest the stop may take once SIGINT or SIGTERM came (s): finishing the current callback,
the executor's and node's destruction and the middleware teardown. Fast DDS can stall in the
latter after a peer was killed; the node's work is done by then, so the process exits anyway
(status 0), well inside the harness's SIGINT grace period."""
HANG_LIMIT_S = 4.5
"""If even that bound cannot run (a stall that holds the GIL), a C-level watchdog dumps every
thread's Python stack to stderr and exits with status 1 this long after the signal (s)."""
STACK_DUMP_SIGNAL = signal.SIGUSR1
"""Dumps every thread's Python stack to stderr, whatever the process is doing (faulthandler);
the graph harness sends it to a process that ignored SIGINT and SIGTERM before killing it."""


class _Stop:
    """The stop flag SIGINT and SIGTERM set, and the bounds they arm (once)."""

    def __init__(self, program: str) -> None:
        self.program = program
        self.event = threading.Event()

    def __call__(self, signum: int, frame: object) -> None:
        if self.event.is_set():
            return
        self.event.set()
        faulthandler.dump_traceback_later(HANG_LIMIT_S, exit=True)
        timer = threading.Timer(TEARDOWN_LIMIT_S, self._give_up)
        timer.daemon = True
        timer.start()

    def _give_up(self) -> None:
        print(f"{self.program}: stop stalled for {TEARDOWN_LIMIT_S:g} s (middleware teardown); "
              "exiting", file=sys.stderr, flush=True)
        os._exit(0)


def run(program: str, build: NodeFactory, argv: Sequence[str] | None = None) -> int:
    """Console-script body: init, build the node (exit 2 on bad parameters), spin, clean up."""
    faulthandler.enable()  # a crash in the middleware prints the Python stacks too
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    rclpy.init(args=list(argv) if argv is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = _Stop(program)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, stop)
    try:
        try:
            node, wake = build()
        except TeleopError as exc:
            print(f"{program}: error: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        gc.freeze()  # start-up objects never need collecting: keeps GC passes short
        try:
            spin(node, stop.event, wake)
        finally:
            node.destroy_node()  # type: ignore[no-untyped-call]
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try_shutdown()
    return 0


OBSERVERS_FIXED = "the observers are discretised at start-up"
NOMINAL_FIXED = "the nominal model is fixed at start-up"
CONVERGENCE_FIXED = "must equal the other site's value and the predictor's model"


def site_parameters() -> list[Param]:
    """Parameters both site controllers declare: rate, observers, nominal model, watchdog."""
    return [
        Param("rate_hz", 1000.0, "control rate = device rate (Hz); dt = 1/rate_hz", 10.0,
              10_000.0, read_only=True, reason="the controller is discretised for it"),
        Param("dob_cutoff", ObserverConfig().dob_cutoff_rad_s, "DOB bandwidth g (rad/s), 4.5",
              1.0, 1e4, read_only=True, reason=OBSERVERS_FIXED),
        Param("rfob_cutoff", ObserverConfig().rfob_cutoff_rad_s,
              "RFOB bandwidth g_r (rad/s), 4.7", 1.0, 1e4, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("friction.coulomb", LM2070.coulomb_friction_n,
              "nominal Coulomb friction the RFOB removes (N)", 0.0, 100.0, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("friction.viscous", LM2070.viscous_friction_n_s_per_m,
              "nominal viscous friction the RFOB removes (N s/m)", 0.0, 1e4, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("nominal.mass", LM2070.mass_kg, "nominal moving mass A_n (kg)", 1e-3, 100.0,
              read_only=True, reason=NOMINAL_FIXED),
        Param("nominal.force_limit", LM2070.force_limit_n, "actuator force saturation (N)",
              1e-3, 1e4, read_only=True, reason=NOMINAL_FIXED),
        Param("stale_timeout", 0.05,
              "remote link watchdog: safe state when nothing arrived for this long (s)",
              0.001, 10.0),
        Param("motion.convergence_position", MotionGains().convergence_position,
              "K_cp/A_n (1/s²) of the convergence terms 4.25/4.26", 0.0, 1e7, read_only=True,
              reason=CONVERGENCE_FIXED),
        Param("motion.convergence_velocity", MotionGains().convergence_velocity,
              "K_cd/A_n (1/s) of the convergence terms 4.25/4.26", 0.0, 1e5, read_only=True,
              reason=CONVERGENCE_FIXED),
        Param("joint", "", "joint name in the messages ('' = the site name)", read_only=True,
              reason="names the messages"),
    ]


def site_config(p: Parameters) -> tuple[float, DeviceParameters, ObserverConfig]:
    """(dt, nominal device, observer configuration) from the `site_parameters` values."""
    nominal = replace(LM2070, mass_kg=p.get_float("nominal.mass"),
                      force_limit_n=p.get_float("nominal.force_limit"))
    observers = ObserverConfig(
        dob_cutoff_rad_s=p.get_float("dob_cutoff"),
        rfob_cutoff_rad_s=p.get_float("rfob_cutoff"),
        friction=FrictionModel(p.get_float("friction.coulomb"), p.get_float("friction.viscous")),
    )
    return 1.0 / p.get_float("rate_hz"), nominal, observers


class OutputGuard:
    """A non-finite controller output never reaches the actuator: zero force instead.

    The controller's state is corrupt after such an output, so the fault latches in effect;
    it is counted and logged once.
    """

    __slots__ = ("_node", "_what", "faults")

    def __init__(self, node: Node, what: str) -> None:
        self._node = node
        self._what = what
        self.faults = 0

    def ok(self, *values: float) -> bool:
        """True when every value is finite; otherwise count (and log the first time)."""
        if all(map(math.isfinite, values)):
            return True
        if not self.faults:
            self._node.get_logger().error(  # type: ignore[no-untyped-call]
                f"{self._what}: non-finite controller output {values}: zero force")
        self.faults += 1
        return False


class TimingWindow:
    """The last `size` values of a timing quantity (s), for p50/p99/max in diagnostics."""

    __slots__ = ("_count", "_values")

    def __init__(self, size: int = 4096) -> None:
        self._values = array("d", bytes(8 * size))
        self._count = 0

    def add(self, value: float) -> None:
        """Record one value (s)."""
        values = self._values
        values[self._count % len(values)] = value
        self._count += 1

    def summary(self, name: str) -> dict[str, float]:
        """`{name}_p50_s`, `{name}_p99_s`, `{name}_max_s` over the window (NaN when empty)."""
        n = min(self._count, len(self._values))
        if not n:
            return {f"{name}_p50_s": math.nan, f"{name}_p99_s": math.nan,
                    f"{name}_max_s": math.nan}
        data = np.frombuffer(self._values, dtype=np.float64)[:n]
        p50, p99 = np.percentile(data, (50, 99))
        return {f"{name}_p50_s": float(p50), f"{name}_p99_s": float(p99),
                f"{name}_max_s": float(data.max())}


class LoopTiming:
    """Timing of a callback-driven control loop on its ROS clock (DESIGN §6 timing measures).

    `period_jitter`: |arrival interval − dt| of the device samples; `device_latency`: arrival
    − stamp of a device sample; `remote_age`: arrival − stamp of a remote sample (the network
    delay plus what the graph adds to it); `missed`: device periods whose sample never came
    (stamp gaps: the device skipped them, or the transport lost them).
    """

    __slots__ = ("_dt", "_last", "_last_stamp", "device_latency", "missed", "period_jitter",
                 "remote_age")

    def __init__(self, dt: float) -> None:
        self._dt = dt
        self._last = math.nan
        self._last_stamp = math.nan
        self.missed = 0
        self.period_jitter = TimingWindow()
        self.device_latency = TimingWindow()
        self.remote_age = TimingWindow()

    def device(self, now: float, stamp: float) -> None:
        """A device sample stamped `stamp` arrived at `now` (s)."""
        if self._last == self._last:  # not NaN
            self.period_jitter.add(abs(now - self._last - self._dt))
            gap = round((stamp - self._last_stamp) / self._dt) - 1
            if gap > 0:
                self.missed += gap
        self._last = now
        self._last_stamp = stamp
        self.device_latency.add(now - stamp)

    def remote(self, now: float, stamp: float) -> None:
        """A remote sample stamped `stamp` arrived at `now` (s)."""
        self.remote_age.add(now - stamp)

    def summary(self) -> dict[str, float | int]:
        """Missed periods and the three windows' percentiles, for /diagnostics."""
        return {"device_periods_missed": self.missed,
                **self.period_jitter.summary("period_jitter"),
                **self.device_latency.summary("device_latency"),
                **self.remote_age.summary("remote_age")}


class StreamGuard:
    """Drops and counts non-finite or out-of-order (stamp not increasing) local samples."""

    __slots__ = ("dropped_nonfinite", "dropped_out_of_order", "last_stamp")

    def __init__(self) -> None:
        self.last_stamp = -math.inf
        self.dropped_nonfinite = 0
        self.dropped_out_of_order = 0

    def accept(self, sample: JointSample) -> bool:
        """True when `sample` is finite and newer than the last accepted one."""
        if not sample.is_finite():
            self.dropped_nonfinite += 1
            return False
        if sample.stamp <= self.last_stamp:
            self.dropped_out_of_order += 1
            return False
        self.last_stamp = sample.stamp
        return True


# -- serialized fast path for the 1 kHz streams -------------------------------------------
#
# Building a sensor_msgs/JointState object and letting rclpy convert it costs ~16 µs per
# publish, taking one ~15 µs; the control streams carry hundreds of thousands of them per
# minute on two cores. These functions write and read the CDR bytes directly (publish them
# with `Publisher.publish(bytes)`, take them with `create_subscription(..., raw=True)`), and
# are equal to `teleop_core.contract`'s `to_joint_state`/`from_joint_state` followed by rclpy's
# (de)serialization (test/nodes/test_wire.py checks this).

_CDR_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation: plain CDR, little endian."""
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_F64 = struct.Struct("<d")
_WRENCH = struct.Struct("<6d")


class _Writer:
    """Appends CDR-aligned fields (offsets relative to the end of the encapsulation)."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(_CDR_HEADER)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def string(self, text: str) -> None:
        data = text.encode()
        self.align(4)
        self.buf += _U32.pack(len(data) + 1)
        self.buf += data
        self.buf += b"\x00"

    def doubles(self, values: Sequence[float]) -> None:
        self.align(4)
        self.buf += _U32.pack(len(values))
        if values:
            self.align(8)
            self.buf += struct.pack(f"<{len(values)}d", *values)


def _stamp(seconds: float) -> tuple[int, int]:
    ns = round(seconds * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def encode_joint_state(sample: JointSample, joint: str) -> bytes:
    """CDR of `contract.to_joint_state(sample, joint)` (a finite echo_stamp: second entry)."""
    w = _Writer()
    w.buf += _STAMP.pack(*_stamp(sample.stamp))
    w.string(joint)
    echo = math.isfinite(sample.echo_stamp)
    w.align(4)
    w.buf += _U32.pack(2 if echo else 1)
    w.string(joint)
    if echo:
        w.string(ECHO_NAME)
        w.doubles((sample.position, sample.echo_stamp))
        w.doubles((sample.velocity, 0.0))
        w.doubles((sample.effort, 0.0))
    else:
        w.doubles((sample.position,))
        w.doubles((sample.velocity,))
        w.doubles((sample.effort,))
    return bytes(w.buf)


def encode_wrench(stamp: float, force_x: float, frame: str) -> bytes:
    """CDR of a geometry_msgs/WrenchStamped with only force.x set (N)."""
    w = _Writer()
    w.buf += _STAMP.pack(*_stamp(stamp))
    w.string(frame)
    w.align(8)
    w.buf += _WRENCH.pack(force_x, 0.0, 0.0, 0.0, 0.0, 0.0)
    return bytes(w.buf)


class _Reader:
    """Reads CDR-aligned fields; raises ValueError (struct.error) past the end."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes) -> None:
        if data[:2] != b"\x00\x01":
            raise ValueError("not little-endian plain CDR")
        self.data = data
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def u32(self) -> int:
        self.align(4)
        (value,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return int(value)

    def string(self) -> str:
        n = self.u32()
        start = self.pos
        self.pos += n
        if self.pos > len(self.data):
            raise ValueError("string past the end")
        return self.data[start:start + max(0, n - 1)].decode()

    def doubles(self) -> tuple[float, ...]:
        n = self.u32()
        if not n:
            return ()
        self.align(8)
        values = struct.unpack_from(f"<{n}d", self.data, self.pos)
        self.pos += 8 * n
        return values


def decode_joint_state(data: bytes) -> JointSample:
    """`contract.from_joint_state` of serialized JointState bytes (NaN for missing fields).

    Raises ValueError for bytes that are not a JointState.
    """
    try:
        r = _Reader(data)
        sec, nanosec = _STAMP.unpack_from(data, 4)
        r.pos = 12
        r.string()
        names = [r.string() for _ in range(r.u32())]
        position, velocity, effort = r.doubles(), r.doubles(), r.doubles()
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"malformed JointState: {exc}") from None
    nan = math.nan
    echo = nan
    if ECHO_NAME in names:
        i = names.index(ECHO_NAME)
        if len(position) > i:
            echo = position[i]
    return JointSample(
        (sec * 1_000_000_000 + nanosec) / 1e9,
        position[0] if position else nan,
        velocity[0] if velocity else nan,
        effort[0] if effort else nan,
        echo,
    )


_MALFORMED = JointSample(math.nan, math.nan, math.nan, math.nan)


def decode_or_nan(data: bytes) -> JointSample:
    """`decode_joint_state`, with malformed bytes as an all-NaN sample (dropped as non-finite)."""
    try:
        return decode_joint_state(data)
    except ValueError:
        return _MALFORMED


def decode_wrench(data: bytes) -> tuple[float, float]:
    """(stamp s, force.x N) of serialized geometry_msgs/WrenchStamped bytes (ValueError)."""
    try:
        r = _Reader(data)
        sec, nanosec = _STAMP.unpack_from(data, 4)
        r.pos = 12
        r.string()
        r.align(8)
        (force_x,) = _F64.unpack_from(data, r.pos)
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"malformed WrenchStamped: {exc}") from None
    return (sec * 1_000_000_000 + nanosec) / 1e9, float(force_x)
