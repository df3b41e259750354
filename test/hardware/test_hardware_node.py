"""teleop_hardware_node: every lifecycle transition and the safety paths, emulated drive in-process.

Runs on its own rclpy context and DDS domain (`ros_domain_module`), localhost discovery only;
every node, executor and bus opened here is closed by the fixtures.
"""

import math
import os
import random
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_messages import from_joint_state, to_joint_state
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample
from teleop_hardware.node import EXIT_AUTOSTART_FAILED, HardwareDeviceNode
from teleop_hardware.profile import SAFE_STATES, TARGET_TORQUE, DriveFault, DriveState
from teleop_hardware.safety import Trip
from teleop_runtime.contract import CONTROL_QOS

pytestmark = pytest.mark.ros

SUCCESS = TransitionCallbackReturn.SUCCESS


@pytest.fixture(scope="module")
def context(ros_domain_module: int) -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_module)
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)


@dataclass
class Site:
    """The hardware node plus a peer that plays the controller: one command per state."""

    node: HardwareDeviceNode
    peer: Node
    executor: EventsExecutor
    states: list[JointSample] = field(default_factory=list)
    force: float | None = 0.0

    def __post_init__(self) -> None:
        self.command_pub = self.peer.create_publisher(JointState, "device/command", CONTROL_QOS)
        self.peer.create_subscription(JointState, "device/state", self._on_state, CONTROL_QOS)

    def _on_state(self, msg: JointState) -> None:
        state = from_joint_state(msg)
        self.states.append(state)
        if self.force is not None:
            command = JointSample(state.stamp, math.nan, math.nan, self.force)
            self.command_pub.publish(to_joint_state(command, "j"))

    def spin_until(self, condition: Callable[[], bool], timeout: float = 3.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return condition()

    def spin(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    @property
    def drive_state(self) -> DriveState:
        drive = self.node.emulated_drive
        assert drive is not None
        return drive.state

    def torque(self) -> int:
        drive = self.node.emulated_drive
        assert drive is not None
        return drive.object_value(TARGET_TORQUE)

    def up(self) -> None:
        assert self.node.trigger_configure() == SUCCESS
        assert self.node.trigger_activate() == SUCCESS
        assert self.drive_state is DriveState.OPERATION_ENABLED
        assert self.spin_until(lambda: len(self.states) > 20)

    def assert_safe(self) -> None:
        """Zero torque at the drive, a no-torque drive state, and device/state effort 0."""
        assert self.spin_until(lambda: self.torque() == 0)
        assert self.spin_until(lambda: self.drive_state in SAFE_STATES)
        n = len(self.states)
        assert self.spin_until(  # older states may still be queued: wait for zeros
            lambda: len(self.states) > n + 3 and all(s.effort == 0.0 for s in self.states[-3:])
        )
        assert self.node.is_safe()


@pytest.fixture
def make_site(context: Context) -> Iterator[Callable[..., Site]]:
    made: list[Site] = []

    def make(**params: object) -> Site:
        overrides = {
            "emulate": True, "can.interface": "virtual",
            "can.channel": f"node-{uuid.uuid4().hex}", "watchdog_periods": 200,
        }
        overrides.update(params)
        node = HardwareDeviceNode(
            context=context, namespace="slave",
            parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
        )
        peer = Node("controller", context=context, namespace=str(params.get("role") or "slave"))
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        executor.add_node(peer)
        site = Site(node, peer, executor)
        made.append(site)
        return site

    yield make
    for site in made:
        site.node.stop_hardware()
        site.executor.shutdown()
        site.peer.destroy_node()
        site.node.destroy_node()


def test_every_lifecycle_transition(make_site: Callable[..., Site]) -> None:
    site = make_site()
    node = site.node
    assert node.client is None
    assert node.trigger_configure() == SUCCESS
    assert site.drive_state is DriveState.SWITCH_ON_DISABLED
    site.spin(0.05)
    assert site.states == []  # inactive: no cyclic exchange
    assert node.trigger_activate() == SUCCESS
    assert site.drive_state is DriveState.OPERATION_ENABLED
    site.force = 1.0
    assert site.spin_until(lambda: site.torque() == 278)  # 1 N = 278 ‰ of 3.6 N
    assert site.spin_until(lambda: site.states[-1].effort == pytest.approx(0.278 * 3.6))
    assert site.states[-1].position > 0.0
    stamps = [s.stamp for s in site.states]
    assert stamps == sorted(set(stamps))
    assert node.trigger_deactivate() == SUCCESS
    assert site.drive_state is DriveState.SWITCH_ON_DISABLED
    assert site.torque() == 0
    site.spin(0.05)  # what was already published drains
    n = len(site.states)
    site.spin(0.05)
    assert len(site.states) == n  # no cyclic exchange once inactive
    assert node.trigger_activate() == SUCCESS
    assert site.drive_state is DriveState.OPERATION_ENABLED
    assert node.trigger_deactivate() == SUCCESS
    assert node.trigger_cleanup() == SUCCESS
    assert node.client is None
    assert node.emulated_drive is None
    assert node.trigger_configure() == SUCCESS  # and again from unconfigured
    assert node.trigger_shutdown() == SUCCESS
    assert node.client is None


def test_shutdown_while_active_ends_disabled(make_site: Callable[..., Site]) -> None:
    site = make_site()
    site.up()
    drive = site.node.emulated_drive
    assert drive is not None
    assert site.node.trigger_shutdown() == SUCCESS
    assert drive.state is DriveState.SWITCH_ON_DISABLED
    assert drive.object_value(TARGET_TORQUE) == 0
    assert site.node.client is None


def test_configure_refuses_a_drive_with_the_wrong_identity(
    make_site: Callable[..., Site],
) -> None:
    site = make_site(product_code=0x1234)
    assert site.node.trigger_configure() == TransitionCallbackReturn.FAILURE
    assert site.node.client is None
    assert site.node.emulated_drive is None


def test_drive_fault_then_reset_by_reactivation(make_site: Callable[..., Site]) -> None:
    site = make_site()
    site.up()
    site.force = 0.5
    assert site.spin_until(lambda: site.torque() == 139)
    drive = site.node.emulated_drive
    client = site.node.client
    assert drive is not None
    assert client is not None
    drive.inject_fault(DriveFault.OVERCURRENT)
    assert site.spin_until(lambda: client.trip_reason is Trip.FAULT)
    assert site.drive_state is DriveState.FAULT
    site.assert_safe()
    assert site.node.trigger_deactivate() == SUCCESS
    assert site.drive_state is DriveState.FAULT  # deactivate leaves the fault latched
    assert site.node.trigger_activate() == SUCCESS  # activate resets it
    assert site.drive_state is DriveState.OPERATION_ENABLED
    assert site.spin_until(lambda: site.torque() == 139)


def test_watchdog_trip(make_site: Callable[..., Site]) -> None:
    site = make_site(watchdog_periods=50)
    site.up()
    site.force = 0.5
    assert site.spin_until(lambda: site.torque() == 139)
    site.force = None  # the controller goes silent
    client = site.node.client
    assert client is not None
    assert site.spin_until(lambda: client.trip_reason is Trip.WATCHDOG)
    assert site.spin_until(lambda: site.drive_state is DriveState.QUICK_STOP_ACTIVE)
    site.force = 0.5  # commands again: the quick stop stays latched
    site.assert_safe()


def test_lost_heartbeat(make_site: Callable[..., Site]) -> None:
    site = make_site(heartbeat_timeout_s=0.3)
    site.up()
    site.force = 0.5
    site.spin(0.15)
    client = site.node.client
    drive = site.node.emulated_drive
    assert client is not None
    assert drive is not None
    assert client.trip_reason is None
    drive.stop_heartbeat()
    assert site.spin_until(lambda: client.trip_reason is Trip.HEARTBEAT)
    assert site.spin_until(lambda: site.drive_state is DriveState.QUICK_STOP_ACTIVE)
    site.assert_safe()


def test_estop_service(make_site: Callable[..., Site]) -> None:
    site = make_site()
    caller = site.peer.create_client(Trigger, "/slave/teleop_hardware_node/estop")
    assert site.spin_until(caller.service_is_ready)
    idle = caller.call_async(Trigger.Request())
    assert site.spin_until(idle.done)
    assert idle.result().success  # nothing enabled: already safe
    site.up()
    site.force = 1.0
    assert site.spin_until(lambda: site.torque() == 278)
    future = caller.call_async(Trigger.Request())
    assert site.spin_until(future.done)
    assert future.result().success
    client = site.node.client
    assert client is not None
    assert client.trip_reason is Trip.ESTOP
    assert site.spin_until(lambda: site.drive_state is DriveState.QUICK_STOP_ACTIVE)
    site.assert_safe()


def test_non_finite_command_is_dropped(make_site: Callable[..., Site]) -> None:
    site = make_site()
    site.up()
    site.force = 1.0
    assert site.spin_until(lambda: site.torque() == 278)
    site.force = math.nan
    client = site.node.client
    assert client is not None
    assert site.spin_until(lambda: site.node.dropped_nonfinite > 5)
    assert site.torque() == 278  # the last finite command holds until the watchdog
    site.force = None
    assert site.spin_until(lambda: client.trip_reason is Trip.WATCHDOG)
    site.assert_safe()


def test_parameter_ranges_are_enforced(make_site: Callable[..., Site]) -> None:
    site = make_site()
    results = site.node.set_parameters(
        [Parameter("rate_hz", value=1e6), Parameter("node_id", value=0),
         Parameter("rate_hz", value=500.0)]
    )
    assert [r.successful for r in results] == [False, False, True]


def test_out_of_order_commands_are_dropped(make_site: Callable[..., Site]) -> None:
    site = make_site()
    site.up()
    site.force = 1.0
    assert site.spin_until(lambda: site.torque() == 278)
    site.force = None
    late = JointSample(site.states[-1].stamp - 1.0, math.nan, math.nan, -1.0)
    for _ in range(3):
        site.command_pub.publish(to_joint_state(late, "j"))
    assert site.spin_until(lambda: site.node.dropped_out_of_order >= 1)
    assert site.torque() == 278


@pytest.mark.parametrize(
    "params",
    [
        {"position_min_m": 0.02, "position_max_m": 0.01},
        {"can.interface": "pcan"},
        {"can.bitrate": 300_000},
    ],
)
def test_bad_parameter_values_are_refused_at_start(
    make_site: Callable[..., Site], params: dict[str, object]
) -> None:
    with pytest.raises(ConfigError):
        make_site(**params)


def test_role_selects_the_absolute_topics(make_site: Callable[..., Site]) -> None:
    site = make_site(role="master")  # node in namespace /slave, controller in /master
    assert site.node.joint == "master"
    site.up()
    site.force = 1.0
    assert site.spin_until(lambda: site.torque() == 278)


def test_console_script_autostarts_and_stops_on_sigint(context: Context) -> None:
    """`teleop_hardware_node` as its own process: states arrive here; SIGINT ends it cleanly.
    It inherits the domain of `context` (`ros_domain_module`) from the environment."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop_hardware.node", "--ros-args", "-r", "__ns:=/slave",
         "-r", "__node:=hw_process", "-p", "emulate:=true", "-p", "can.interface:=virtual",
         "-p", "autostart:=true"],
        stderr=subprocess.PIPE, text=True,
    )
    listener = Node("listener", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(listener)
    states: list[JointState] = []
    listener.create_subscription(JointState, "/slave/device/state", states.append, CONTROL_QOS)
    try:
        end = time.monotonic() + 20.0
        while not states and time.monotonic() < end and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        assert states, "no device/state from the node process"
        assert list(states[-1].name) == ["slave"]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        assert proc.stderr is not None
        log = proc.stderr.read()
        assert "configured" in log
        assert "Traceback" not in log
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        listener.destroy_node()


@pytest.mark.usefixtures("ros_domain")  # not the module's: it must not meet anything of ours
@pytest.mark.parametrize("interface", ["virtual", "udp_multicast"])
def test_autostart_without_a_drive_exits_with_a_clear_error(interface: str) -> None:
    """`teleop_hardware_node` with autostart and nobody answering on its bus: after asking for
    `connect_timeout_s`, one error line naming the node id and the SDO timeout, exit status 3,
    no traceback."""
    script = os.path.join(os.path.dirname(sys.executable), "teleop_hardware_node")
    bus = (f"can.channel:=nobody-{uuid.uuid4().hex}" if interface == "virtual"
           else f"can.port:={random.randint(44000, 44999)}")  # no drive uses these ports
    proc = subprocess.Popen(
        [script, "--ros-args", "-r", "__ns:=/slave", "-r", "__node:=no_drive",
         "-p", f"can.interface:={interface}", "-p", bus, "-p", "node_id:=5",
         "-p", "connect_timeout_s:=1.5", "-p", "autostart:=true"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    start = time.monotonic()
    try:
        _, log = proc.communicate(timeout=30.0)  # 1.5 s of asking, start-up a few s
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == EXIT_AUTOSTART_FAILED, log
    assert "Traceback" not in log, log
    assert "configure failed: node 5: no identity" in log, log
    assert "No SDO response received" in log, log
    assert "(asked for 1.5 s)" in log, log
    assert time.monotonic() - start >= 1.5
    assert "teleop_hardware_node: error: autostart: configure failed" in log, log
