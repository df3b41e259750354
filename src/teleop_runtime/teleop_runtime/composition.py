"""Composed site processes: several nodes on one session, wired in-process where they meet.

A node stays the unit of the graph (name, namespace, parameters, diagnostics, console
script); a process is a deployment choice (DESIGN §2). When a device node and its site's
controller share a process, the controller's period reads the device state and writes the
command through the in-process interface below, as ros2_control's controller manager calls
its hardware components: the device calls `DeviceController.control` with each new state and
applies the force it returns in the same period. The device state and command are still
published (observers, the recorder); only the DDS hop between the two is gone. Likewise the
slave controller hands its state to an estimator in the same process (`StateConsumer`),
which works through it in batches between control periods (`teleop_estimator`), so the
estimator never delays the slave's loop and never loses a sample.

`compose` finds these pairs by namespace (one site = one namespace: /master, /slave).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

from rclpy.node import Node
from teleop_core.samples import JointSample


@runtime_checkable
class DeviceController(Protocol):
    """A site controller a device in the same process calls directly."""

    def control(self, sample: JointSample) -> float | None:
        """One control period on a device state: the force command (N), None if dropped."""
        ...

    def take_device_in_process(self) -> None:
        """Stop taking the device state from DDS (the device calls `control` now)."""
        ...


@runtime_checkable
class LocalDevice(Protocol):
    """A device node that can serve a controller in its process."""

    def attach_controller(self, controller: DeviceController) -> None:
        """Call `controller.control` each period and apply its command directly."""
        ...


@runtime_checkable
class StateSource(Protocol):
    """A controller whose published state can also be handed over in-process."""

    def add_state_listener(self, listener: Callable[[JointSample], None]) -> None:
        """Call `listener` with every state it publishes."""
        ...


@runtime_checkable
class StateConsumer(Protocol):
    """A node that consumes a site controller's state (the estimator)."""

    def consume(self, sample: JointSample) -> None:
        """Take one state sample (in-process)."""
        ...

    def take_state_in_process(self) -> None:
        """Stop taking the state from DDS."""
        ...


def compose(nodes: Sequence[Node]) -> list[str]:
    """Wire the in-process interfaces between the nodes of one process, site by site;
    returns what was wired (for the log)."""
    wired: list[str] = []
    by_site: dict[str, list[Node]] = {}
    for node in nodes:
        by_site.setdefault(node.get_namespace(), []).append(node)
    for site_nodes in by_site.values():
        devices = [n for n in site_nodes if isinstance(n, LocalDevice)]
        controllers = [n for n in site_nodes if isinstance(n, DeviceController)]
        if len(devices) == 1 and len(controllers) == 1:
            devices[0].attach_controller(controllers[0])
            wired.append(f"{_name(devices[0])} -> {_name(controllers[0])}")
        sources = [n for n in site_nodes if isinstance(n, StateSource)]
        consumers = [n for n in site_nodes if isinstance(n, StateConsumer)]
        if len(sources) == 1:
            for consumer in consumers:
                consumer.take_state_in_process()
                sources[0].add_state_listener(consumer.consume)
                wired.append(f"{_name(sources[0])} -> {_name(consumer)}")
    return wired


def _name(node: object) -> str:
    assert isinstance(node, Node)
    return node.get_fully_qualified_name()
