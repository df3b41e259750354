"""teleop_hardware_node composed with its controller: the in-process path (`LocalDevice`).

The drive client delivers samples on python-can's notifier thread; the controller must only
ever run on the executor thread, get every sample in order, and only while the node is active.
Emulated drive in-process on a `virtual` bus, own rclpy context and DDS domain
(`ros_domain_module`).
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from teleop_core.samples import JointSample
from teleop_core.wire import decode_joint_state
from teleop_hardware.node import HardwareDeviceNode
from teleop_hardware.profile import TARGET_TORQUE, DriveState
from teleop_runtime.composition import DeviceController, LocalDevice
from teleop_runtime.outlet import outlets_of

pytestmark = pytest.mark.ros

SUCCESS = TransitionCallbackReturn.SUCCESS


class Controller:
    """A site controller stand-in: records where and with what it was called."""

    def __init__(self, force: float = 1.0) -> None:
        self.force = force
        self.samples: list[JointSample] = []
        self.threads: set[int] = set()
        self.in_process = False

    def control(self, sample: JointSample) -> float | None:
        self.threads.add(threading.get_ident())
        self.samples.append(sample)
        return self.force

    def take_device_in_process(self) -> None:
        self.in_process = True


@pytest.fixture(scope="module")
def context(ros_domain_module: int) -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_module)
    try:
        yield ctx
    finally:
        rclpy.shutdown(context=ctx)


@pytest.fixture
def site(context: Context) -> Iterator[tuple[HardwareDeviceNode, EventsExecutor]]:
    overrides = {"emulate": True, "can.interface": "virtual",
                 "can.channel": f"compose-{uuid.uuid4().hex}", "watchdog_periods": 200}
    node = HardwareDeviceNode(
        context=context, namespace="slave",
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        node.stop_hardware()
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()


def spin_until(executor: EventsExecutor, condition: Callable[[], bool],
               timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not condition():
        executor.spin_once(timeout_sec=0.005)
    return condition()


def torque(node: HardwareDeviceNode) -> int:
    drive = node.emulated_drive
    assert drive is not None
    return drive.object_value(TARGET_TORQUE)


def command_subscriptions(node: HardwareDeviceNode) -> list[str]:
    return [s.topic_name for s in node.subscriptions if s.topic_name.endswith("device/command")]


def test_the_controller_runs_on_the_executor_thread_for_every_sample(
    site: tuple[HardwareDeviceNode, EventsExecutor],
) -> None:
    node, executor = site
    controller = Controller(force=0.5)
    assert isinstance(node, LocalDevice)
    assert isinstance(controller, DeviceController)
    assert node.trigger_configure() == SUCCESS
    assert command_subscriptions(node) == ["/slave/device/command"]
    assert node.trigger_activate() == SUCCESS  # as with autostart: active before composing
    node.attach_controller(controller)
    published = node.published  # on the topic path until now
    client = node.client
    assert client is not None
    completed = client.stats.samples
    assert controller.in_process
    assert command_subscriptions(node) == []  # device/command no longer taken from DDS
    assert spin_until(executor, lambda: torque(node) == 139)  # 0.5 N = 139 ‰ of 3.6 N
    assert spin_until(executor, lambda: len(controller.samples) > 200)
    assert controller.threads == {threading.get_ident()}  # never the CAN notifier thread
    stamps = [s.stamp for s in controller.samples]
    assert stamps == sorted(set(stamps))
    counters = node.counters()
    assert counters["in_process"] is True
    assert counters["served"] == len(controller.samples) == counters["published"] - published
    # every sample the client completed reached the controller (a few may be on their way)
    assert int(counters["samples"]) - completed - len(controller.samples) <= 3
    assert counters["handoff_dropped"] == 0
    assert spin_until(executor, lambda: controller.samples[-1].effort
                      == pytest.approx(0.139 * 3.6))


def test_only_while_active(site: tuple[HardwareDeviceNode, EventsExecutor]) -> None:
    node, executor = site
    controller = Controller(force=0.5)
    node.attach_controller(controller)  # before configure: no command subscription at all
    assert node.trigger_configure() == SUCCESS
    assert command_subscriptions(node) == []
    executor.spin_once(timeout_sec=0.05)
    assert controller.samples == []  # inactive: no cyclic exchange, nothing served
    assert node.trigger_activate() == SUCCESS
    assert spin_until(executor, lambda: torque(node) == 139)
    assert node.trigger_deactivate() == SUCCESS
    spin_until(executor, lambda: False, 0.05)  # what was queued before drains (or is dropped)
    n = len(controller.samples)
    spin_until(executor, lambda: False, 0.1)
    assert len(controller.samples) == n
    drive = node.emulated_drive
    assert drive is not None
    assert drive.state is DriveState.SWITCH_ON_DISABLED
    assert node.trigger_activate() == SUCCESS  # and again
    assert spin_until(executor, lambda: len(controller.samples) > n + 20)
    assert spin_until(executor, lambda: torque(node) == 139)


def test_a_non_finite_force_is_dropped_and_counted(
    site: tuple[HardwareDeviceNode, EventsExecutor],
) -> None:
    node, executor = site
    controller = Controller(force=0.3)  # below Coulomb friction: the slider stays put
    node.attach_controller(controller)
    assert node.trigger_configure() == SUCCESS
    assert node.trigger_activate() == SUCCESS
    assert spin_until(executor, lambda: torque(node) == 83)
    controller.force = math.nan
    assert spin_until(executor, lambda: node.dropped_nonfinite > 10)
    assert torque(node) == 83  # the last finite command stays until the watchdog
    client = node.client
    assert client is not None
    assert client.trip_reason is None



def test_a_recording_process_taps_every_served_sample(
    site: tuple[HardwareDeviceNode, EventsExecutor],
) -> None:
    """Composed, device/state goes to DDS only while someone subscribes; the process's recorder
    (`teleop_runtime.recording`) taps its outlet and gets every sample the controller got."""
    node, executor = site
    controller = Controller(force=0.3)
    node.attach_controller(controller)
    assert node.trigger_configure() == SUCCESS
    (state,) = [o for o in outlets_of(node) if o.topic == "/slave/device/state"]
    tapped: list[bytes] = []
    state.tap = tapped.append
    assert node.trigger_activate() == SUCCESS
    assert spin_until(executor, lambda: len(controller.samples) > 100)
    assert node.trigger_deactivate() == SUCCESS
    spin_until(executor, lambda: False, 0.05)
    assert len(tapped) == len(controller.samples) == node.served
    assert [decode_joint_state(data).stamp for data in tapped] \
        == [s.stamp for s in controller.samples]
