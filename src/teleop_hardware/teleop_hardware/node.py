"""`teleop_hardware_node`: a CiA 402 CST drive as the site's device node (rclpy LifecycleNode).

Same contract as `teleop_sim_node`: it subscribes `device/command` (JointState, effort[0] =
actuator force command, N) and publishes `device/state` (position m, velocity m/s, effort =
applied force N, stamp = the SYNC at which the drive sampled), both with `CONTROL_QOS`; with
`role` set the topics are `/master/device/…` or `/slave/device/…`, else they are relative to
the node's namespace. Commands with a non-finite effort or stamp, or older than the last one,
are dropped and counted. Transitions: configure = connect, identity, SDO configuration;
activate = OPERATION ENABLED and cyclic exchange; deactivate = quick stop, then disabled;
cleanup = disconnect; shutdown and error = safe state, disconnect. `~/estop`
(std_srvs/Trigger) latches a quick stop until deactivate + activate. The safety logic is
`teleop_hardware.safety`, run in the client's cycle thread (docs/hardware.md).

Composed with its site controller (`teleop_runtime.composition`: one process per site, e.g.
`config/can.yaml`) the node is a `LocalDevice`: `attach_controller` stops taking
device/command from DDS, and for each drive sample it calls the controller's `control` with
the sample, writing the force it returns to the drive (`DriveClient.command`; the controller
publishes device/command itself). device/state is an `EvaluationOutlet` then, as the sim
node's: published while someone subscribes, and recorded when the process records. Samples arrive on
python-can's notifier thread, the controller lives on the executor thread: the notifier
thread only appends the sample to a bounded deque (`HANDOFF_DEPTH`, the DDS path's queue
depth; an overflow drops the oldest, counted) and, when no hand-over is pending, posts one
with `executor.create_task` (thread-safe; rclpy's EventsExecutor supports no guard
conditions). The executor thread then works through the deque in order. As the topic path,
the in-process path serves samples only while the node is active.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Mapping, Sequence

from rclpy.context import Context
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from teleop_core.device import LM2070, THESIS_FORCE_LIMIT_N
from teleop_core.errors import TeleopError
from teleop_core.guards import (
    DEFAULT_FUTURE_TOLERANCE_S,
    Plausibility,
    Rejection,
    SampleGuard,
)
from teleop_core.parameters import Param, Value
from teleop_core.samples import JointSample
from teleop_core.wire import decode_or_nan, encode_joint_state
from teleop_runtime.composition import DeviceController
from teleop_runtime.contract import CONTROL_QOS, ros_clock
from teleop_runtime.diagnostics import Diagnostics
from teleop_runtime.outlet import EvaluationOutlet
from teleop_runtime.parameters import Parameters
from teleop_runtime.session import Component, Session, run

from teleop_core import topics
from teleop_hardware.bus import (
    BITRATES,
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    INTERFACES,
    BusConfig,
)
from teleop_hardware.cia402 import DriveClient, DriveConfig
from teleop_hardware.emulated_drive import EmulatedDrive, build_plant
from teleop_hardware.profile import EDS_PATH, EMULATED_IDENTITY, SAFE_STATES, Identity
from teleop_hardware.safety import SafetyLimits, Trip
from teleop_hardware.scaling import LM2070_RATED_FORCE_N, DriveScaling

NODE_NAME = "teleop_hardware_node"
AT_CONFIGURE = "read at configure"
EXIT_AUTOSTART_FAILED = 3
"""Exit status of the console script when `autostart`'s configure or activate fails (no drive
answering, wrong identity, the drive refusing its configuration or OPERATION ENABLED). Bad
parameter values exit with `teleop_runtime.session.EXIT_CONFIG` (2)."""
_SOFT_MARGIN_M = 0.005
HANDOFF_DEPTH = CONTROL_QOS.depth
"""Drive samples the in-process hand-over holds for the executor thread (as many as the DDS
path's queue); more while the executor is busy drop the oldest (`handoff_dropped`)."""

PARAMETERS: list[Param] = [
    Param("role", "", "site: master | slave (absolute /<role>/device topics); '' = topics "
          "relative to the namespace", choices=("", "master", "slave"), read_only=True,
          reason="fixes the topics"),
    Param("joint", "", "joint name in device/state ('' = role, else the namespace's name)",
          read_only=True, reason="names the messages"),
    Param("autostart", False, "configure and activate at start-up", read_only=True,
          reason="used once at start-up"),
    Param("can.interface", "udp_loopback", "python-can interface (a real bus: socketcan)",
          choices=INTERFACES),
    Param("can.channel", DEFAULT_UDP_GROUP, "bus channel: socketcan can0, udp_loopback and "
          "udp_multicast a multicast group, virtual any name"),
    Param("can.port", DEFAULT_UDP_PORT, "UDP port of a udp_loopback / udp_multicast bus: one "
          "port per bus (udp_multicast groups sharing a port hear each other)", 1024, 65535),
    Param("can.bitrate", 1_000_000, "CAN bitrate (bit/s): " + ", ".join(map(str, BITRATES)),
          BITRATES[0], BITRATES[-1]),
    Param("node_id", 1, "CANopen node id of the drive", 1, 127),
    Param("vendor_id", EMULATED_IDENTITY.vendor_id, "expected vendor-ID (0x1018:1)", 0,
          2**32 - 1),
    Param("product_code", EMULATED_IDENTITY.product_code, "expected product code (0x1018:2)",
          0, 2**32 - 1),
    Param("eds_path", "", "EDS of the drive ('' = the bundled CiA 402 CST EDS)"),
    Param("connect_timeout_s", 5.0, "configure asks a drive that does not answer again for "
          "this long (s): a drive that boots after this node (0 = one SDO timeout)", 0.0,
          600.0),
    Param("rate_hz", 1000.0, "cycle (SYNC) rate = device/state rate (Hz)", 10.0, 10_000.0),
    Param("scaling.encoder_resolution_m", LM2070.encoder_resolution_m,
          "metres per position count of 0x6064 (m)", 1e-9, 1e-2),
    Param("scaling.velocity_unit_m_s", 1e-6, "m/s per unit of velocity actual 0x606C",
          1e-9, 1.0),
    Param("scaling.rated_force_n", LM2070_RATED_FORCE_N,
          "force of 1000 per mille torque, the motor rated torque 0x6076 (N)", 1e-3, 1e4),
    Param("force_limit_n", THESIS_FORCE_LIMIT_N,
          "actuator force saturation (N), also written as max torque 0x6072", 1e-3, 1e4),
    Param("position_min_m", LM2070.position_min_m + _SOFT_MARGIN_M,
          "soft lower position limit (m): no force pushing further down", -10.0, 10.0),
    Param("position_max_m", LM2070.position_max_m - _SOFT_MARGIN_M,
          "soft upper position limit (m): no force pushing further up", -10.0, 10.0),
    Param("watchdog_periods", 50, "quick stop after this many cycles without a fresh command",
          1, 100_000),
    Param("heartbeat_timeout_s", 0.3, "quick stop when the drive's heartbeat is silent this "
          "long (s); the drive produces every third of it", 0.003, 60.0),
    Param("emulate", False, "run an emulated drive in this process on the bus (for tests and "
          "demos; use can.interface virtual)"),
    Param("emulation.material", "", "emulated slave site: environment preset ('' = free "
          "space)"),
    Param("emulation.contact_position_m", 0.01, "emulated environment surface (m)", -0.04,
          0.04),
    Param("emulation.operator", False, "emulated master site: an impedance operator"),
    Param("emulation.seed", 0, "emulated simulator noise seed", 0, 2**31 - 1),
]
"""All but role, joint and autostart are read at configure (change them while unconfigured)."""


def _validate(values: Mapping[str, Value]) -> str | None:
    lo, hi = values["position_min_m"], values["position_max_m"]
    if isinstance(lo, float) and isinstance(hi, float) and lo >= hi:
        return f"position_min_m = {lo} must be below position_max_m = {hi}"
    if values["can.bitrate"] not in BITRATES:
        return f"can.bitrate = {values['can.bitrate']} is not one of {BITRATES}"
    return None


class HardwareDeviceNode(LifecycleNode):
    """Lifecycle device node around a `DriveClient` (and, with `emulate`, an `EmulatedDrive`)."""

    def __init__(
        self, *, context: Context | None = None, name: str = NODE_NAME,
        namespace: str | None = None, parameter_overrides: list[Parameter] | None = None,
    ) -> None:
        """Declare the parameters (ConfigError names a bad one), diagnostics and the e-stop."""
        super().__init__(name, context=context, namespace=namespace,
                         parameter_overrides=parameter_overrides)
        self.params = p = Parameters(self, PARAMETERS, validate=_validate)
        role = p.get_str("role")
        self._state_topic = topics.MASTER_DEVICE_STATE if role == "master" else (
            topics.SLAVE_DEVICE_STATE if role == "slave" else "device/state")
        self._command_topic = topics.MASTER_DEVICE_COMMAND if role == "master" else (
            topics.SLAVE_DEVICE_COMMAND if role == "slave" else "device/command")
        self.joint = p.get_str("joint") or role or (
            self.get_namespace().strip("/").split("/")[-1] or "axis")
        self._client: DriveClient | None = None
        self._drive: EmulatedDrive | None = None
        self._state_pub: EvaluationOutlet | None = None
        self._active = False
        """Active (the lifecycle state): device/state is published and served only then."""
        self._command_sub: Subscription | None = None
        self._controller: DeviceController | None = None
        self._handoff: deque[JointSample] = deque(maxlen=HANDOFF_DEPTH)
        self._serve_pending = False
        self._next_drop_warning = -math.inf
        self._now = ros_clock(self)
        self.command_guard = _command_guard(p.get_float("force_limit_n"))
        """Checks of the force commands (teleop_core.guards): finite, within twice the force
        limit, not from the future, in order; renewed at each configure."""
        self.published = 0
        """device/state samples put out: on the topic, or to the in-process controller."""
        self.served = 0
        """Samples handed to the in-process controller."""
        self.handoff_dropped = 0
        """Samples lost in the hand-over (the deque overflowed, or the node went inactive)."""
        self.last_error: str | None = None
        """Why the last configure or activate failed (None once one succeeds)."""
        self._log = self.get_logger()
        self.create_service(Trigger, "~/estop", self._on_estop)
        Diagnostics(self, self.get_fully_qualified_name(), self.counters)

    # -- configuration --------------------------------------------------------------------

    def _build(self) -> tuple[BusConfig, DriveConfig, SafetyLimits]:
        """Parameters to the client's configuration (ConfigError names the bad value)."""
        p = self.params
        rate = p.get_float("rate_hz")
        force_limit = p.get_float("force_limit_n")
        bus = BusConfig(p.get_str("can.interface"), p.get_str("can.channel"),
                        p.get_int("can.bitrate"), p.get_int("can.port"))
        scaling = DriveScaling(
            encoder_resolution_m=p.get_float("scaling.encoder_resolution_m"),
            velocity_unit_m_s=p.get_float("scaling.velocity_unit_m_s"),
            rated_force_n=p.get_float("scaling.rated_force_n"),
            force_limit_n=force_limit,
        )
        config = DriveConfig(
            node_id=p.get_int("node_id"),
            identity=Identity(p.get_int("vendor_id"), p.get_int("product_code")),
            rate_hz=rate,
            heartbeat_timeout_s=p.get_float("heartbeat_timeout_s"),
            scaling=scaling,
            eds_path=p.get_str("eds_path") or EDS_PATH,
            connect_timeout_s=p.get_float("connect_timeout_s"),
        )
        limits = SafetyLimits(
            force_limit_n=force_limit,
            position_min_m=p.get_float("position_min_m"),
            position_max_m=p.get_float("position_max_m"),
            watchdog_s=p.get_int("watchdog_periods") / rate,
            heartbeat_timeout_s=config.heartbeat_timeout_s,
        )
        return bus, config, limits

    # -- inspection -----------------------------------------------------------------------

    @property
    def client(self) -> DriveClient | None:
        """The drive client while configured."""
        return self._client

    @property
    def emulated_drive(self) -> EmulatedDrive | None:
        """The in-process emulated drive while configured with `emulate`."""
        return self._drive

    def is_safe(self) -> bool:
        """True when no torque can be applied: no cycle, or a latched trip and a safe state."""
        client = self._client
        if client is None or not client.cycling:
            return True
        return client.trip_reason is not None and client.state in SAFE_STATES

    def counters(self) -> dict[str, float | int | str | bool]:
        """What /diagnostics reports."""
        client = self._client
        values: dict[str, float | int | str | bool] = {
            **self.command_guard.counters(),
            "safe": self.is_safe(),
            "published": self.published,
            "in_process": self._controller is not None,
            "served": self.served,
            "handoff_dropped": self.handoff_dropped,
        }
        if client is not None:
            stats = client.stats
            values.update(
                cycles=stats.cycles, overruns=stats.overruns, samples=stats.samples,
                unanswered=stats.unanswered,
                drive_state=str(client.state), trip=str(client.trip_reason),
                latency_s=client.latency_s,
            )
        return values

    # -- transitions ----------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Connect, check identity, configure the drive by SDO; create the topics."""
        p = self.params
        try:
            bus, config, limits = self._build()
            if p.get_bool("emulate"):
                plant = build_plant(
                    p.get_str("emulation.material") or None,
                    p.get_float("emulation.contact_position_m"),
                    p.get_bool("emulation.operator"),
                    p.get_int("emulation.seed"),
                )
                self._drive = EmulatedDrive.on_bus(
                    plant, bus, node_id=config.node_id, scaling=config.scaling
                )
            self._client = client = DriveClient(
                bus, config, limits, on_sample=self._on_sample, on_event=self._on_event,
                stamp_clock=ros_clock(self),
            )
            identity = client.connect()
            client.configure()
        except TeleopError as exc:
            self._fail(f"configure failed: {exc}")
            self._release()
            return TransitionCallbackReturn.FAILURE
        self.last_error = None
        self.command_guard = _command_guard(self.params.get_float("force_limit_n"))
        if self._state_pub is None:  # kept from an earlier configure: the recorder taps it
            self._state_pub = EvaluationOutlet(self, JointState, self._state_topic,
                                               CONTROL_QOS)
        if self._controller is None:
            self._command_sub = self.create_subscription(
                JointState, self._command_topic, self._on_command, CONTROL_QOS, raw=True
            )
        self._log.info(
            f"drive node {config.node_id} on {bus} configured (vendor "
            f"0x{identity.vendor_id:08X}, product 0x{identity.product_code:08X}, "
            f"{config.rate_hz:g} Hz CST)"
        )
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """OPERATION ENABLED (a FAULT is reset on the way) and start the cyclic exchange."""
        client = self._client
        if client is None:
            self._fail("activate failed: not configured")
            return TransitionCallbackReturn.FAILURE
        result = super().on_activate(state)
        self._active = True
        try:
            client.enable()
        except TeleopError as exc:
            self._active = False
            self._fail(f"activate failed: {exc}")
            super().on_deactivate(state)
            return TransitionCallbackReturn.FAILURE
        self.last_error = None
        self._log.info("drive enabled (OPERATION ENABLED, cyclic synchronous torque)")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Quick stop, then disabled; stop the cyclic exchange (ERROR if the drive refuses)."""
        client = self._client
        ok = True
        if client is not None:
            try:
                client.disable()
            except TeleopError as exc:
                self._log.error(f"deactivate: {exc}")
                ok = False
        self._active = False
        result = super().on_deactivate(state)
        return result if ok else TransitionCallbackReturn.ERROR

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disconnect from the bus and drop the topics."""
        self._release()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state (quick stop, disabled) and disconnect."""
        self.stop_hardware()
        return super().on_shutdown(state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Safe state and disconnect; the node returns to unconfigured."""
        self.stop_hardware()
        return super().on_error(state)

    def stop_hardware(self) -> None:
        """Quick stop, disable, disconnect, whatever the lifecycle state (idempotent)."""
        client = self._client
        if client is not None and client.cycling:
            client.quick_stop(Trip.STOPPED)
            try:
                client.disable()
            except TeleopError as exc:
                self._log.error(f"safe stop: {exc}")
        self._release()

    def destroy_node(self) -> None:
        """Leave the hardware in its safe state before the node goes away."""
        self.stop_hardware()
        super().destroy_node()

    def _fail(self, reason: str) -> None:
        self.last_error = reason
        self._log.error(reason)

    def _release(self) -> None:
        self._active = False
        client, self._client = self._client, None
        drive, self._drive = self._drive, None
        if client is not None:
            client.disconnect()
        if drive is not None:
            drive.close()
        if self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None

    # -- in-process controller ------------------------------------------------------------

    @property
    def dropped_nonfinite(self) -> int:
        """Force commands dropped as non-finite."""
        return self.command_guard.counts[Rejection.NONFINITE]

    @property
    def dropped_out_of_order(self) -> int:
        """Force commands dropped for a stamp not after the last accepted one."""
        return self.command_guard.counts[Rejection.OUT_OF_ORDER]

    def attach_controller(self, controller: DeviceController) -> None:
        """Serve `controller` in this process (`LocalDevice`, see the module docstring): each
        drive sample goes to its `control` on the executor thread, and the force it returns
        to the drive; device/command is no longer taken from DDS."""
        controller.take_device_in_process()
        if self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None
        self._controller = controller

    def _hand_over(self, sample: JointSample) -> None:
        """Notifier thread: queue `sample` for the executor thread and wake it if needed."""
        if not self._active:
            return
        queue = self._handoff
        if len(queue) == HANDOFF_DEPTH:
            self.handoff_dropped += 1  # the append below drops the oldest
        queue.append(sample)
        if self._serve_pending:
            return
        executor = self.executor
        if executor is None:  # not spinning yet: the samples wait in the (bounded) deque
            return
        self._serve_pending = True
        executor.create_task(self._serve)

    def _serve(self) -> None:
        """Executor thread: publish and control the queued samples, oldest first. Only those
        queued when it starts: the ones that arrive meanwhile have posted the next call."""
        self._serve_pending = False  # before draining: a sample queued from now on posts again
        queue = self._handoff
        controller = self._controller
        for _ in range(len(queue)):
            sample = queue.popleft()
            pub, client = self._state_pub, self._client
            if pub is None or client is None or controller is None or not self._active:
                self.handoff_dropped += 1 + len(queue)
                queue.clear()
                return
            if pub.wanted:  # observers, the recorder: the controller has it already
                pub.publish(encode_joint_state(sample, self.joint))
            self.published += 1
            self.served += 1
            force = controller.control(sample)
            if force is not None:
                self._take_command(sample.stamp, force)

    # -- data path ------------------------------------------------------------------------

    def _on_command(self, data: bytes) -> None:
        command = decode_or_nan(data)
        self._take_command(command.stamp, command.effort)

    def _take_command(self, stamp: float, effort: float) -> None:
        """A force command for the drive: dropped and counted if non-finite or out of order."""
        client = self._client
        if client is None:
            return
        if self.command_guard.accept(
                JointSample(stamp, math.nan, math.nan, effort), self._now()):
            client.command(effort)
            return
        now = time.monotonic()
        if now >= self._next_drop_warning:  # rclpy's own throttle costs a stack walk per call
            self._next_drop_warning = now + 1.0
            self._log.warning("force command dropped (non-finite, implausible, from the "
                              "future or out of order)")

    def _on_sample(self, sample: JointSample) -> None:
        """Notifier thread: publish the sample, or hand it to the in-process controller."""
        if self._controller is not None:
            self._hand_over(sample)
            return
        pub = self._state_pub
        if pub is not None and self._active and self.context.ok():
            pub.publish(encode_joint_state(sample, self.joint))
            self.published += 1

    def _on_event(self, text: str) -> None:
        self._log.warning(text)

    def _on_estop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        del request
        client = self._client
        response.success = True
        if client is None or not client.cycling:
            response.message = "drive not enabled: no torque"
            return response
        client.quick_stop(Trip.ESTOP)
        self._log.error("e-stop: quick stop latched; deactivate + activate to re-enable")
        response.message = f"quick stop latched ({client.trip_reason})"
        return response


class AutostartError(Exception):
    """`autostart` could not bring the drive up. Deliberately not a `TeleopError`: `run` maps
    those to the bad-parameter status, and this one has its own (`EXIT_AUTOSTART_FAILED`)."""


def _command_guard(force_limit_n: float) -> SampleGuard:
    """The guard of a drive's force commands (at most twice its force limit)."""
    return SampleGuard(Plausibility(force_max_n=2.0 * force_limit_n, kinematics=False),
                       DEFAULT_FUTURE_TOLERANCE_S)


def autostart(node: HardwareDeviceNode) -> None:
    """Configure, then activate; AutostartError (naming the failure) if either fails."""
    for name, trigger in (("configure", node.trigger_configure),
                          ("activate", node.trigger_activate)):
        if trigger() != TransitionCallbackReturn.SUCCESS:
            raise AutostartError(node.last_error or f"{name} failed (see the log above)")


def component(
    session: Session, name: str = NODE_NAME, namespace: str | None = None
) -> Component:
    """The node on `session`'s context, configured and activated with `autostart`."""
    node = HardwareDeviceNode(context=session.context, name=name, namespace=namespace)
    if node.params.get_bool("autostart"):
        try:
            autostart(node)
        except AutostartError:
            node.destroy_node()  # drive left safe, bus closed
            raise
    return node, None


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_hardware_node`: exit status 0, 2 on bad parameters, 3 when
    `autostart` fails (one error line, no traceback)."""
    try:
        return run(NODE_NAME, lambda session: [component(session)], argv)
    except AutostartError as exc:
        print(f"{NODE_NAME}: error: autostart: {exc}; exiting with status "
              f"{EXIT_AUTOSTART_FAILED}", file=sys.stderr, flush=True)
        return EXIT_AUTOSTART_FAILED


if __name__ == "__main__":
    sys.exit(main())
