"""Which CAN bus, and opening it as a canopen network (python-can underneath).

`socketcan` is a real bus (Linux, e.g. channel `can0`); `virtual` connects the buses of one
process by channel name; `udp_loopback` (ours, `teleop_hardware.loopback_bus`) and python-can's
`udp_multicast` connect processes on this host, `udp_loopback` at a third less CPU per process
on the bus (docs/hardware.md, "Session 12"). A udp_multicast bus is told apart by its UDP
*port*: Linux delivers a datagram to every socket bound to the port that joined any group, so
two groups on one port hear each other, and a sender hears itself. A udp_loopback bus is bound
to its group, and drops its own frames.

python-can joins an IPv4 group on the interface of the default route and sends there, so every
frame would also leave the host (TTL 1: onto the local network, where another host on the same
group and port hears it) and, on a virtual machine, cost an exit to the hypervisor per frame.
`open_network` moves an IPv4 udp_multicast bus onto the loopback interface: joined there only,
sent there only (`pin_to_loopback`).

`send_frames` sends frames a node puts on the bus back to back (a SYNC and its RPDO, the TPDOs
of one SYNC): one datagram on `udp_loopback` (`LoopbackUdpBus.send_burst`), one after the
other on any other bus.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import can
import canopen
from can.interfaces.udp_multicast import UdpMulticastBus
from teleop_core.errors import ConfigError

from teleop_hardware.errors import DriveError
from teleop_hardware.loopback_bus import LOOPBACK_IPV4, LoopbackUdpBus

INTERFACES = ("udp_loopback", "udp_multicast", "virtual", "socketcan")
"""python-can interfaces the hardware package is meant for (a real rig uses socketcan)."""
UDP_INTERFACES = ("udp_loopback", "udp_multicast")
"""The interfaces whose bus is a multicast group (`channel`) and a UDP `port`."""
BITRATES = (125_000, 250_000, 500_000, 1_000_000)
"""CAN bitrates (bit/s) accepted; a real bus must match the drive's."""
DEFAULT_UDP_GROUP = UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_UDP_PORT = 43113
"""python-can's default udp_multicast port."""
_log = logging.getLogger(__name__)
NOTIFIER_CYCLE_S = 0.05
"""Receive-thread poll period of our canopen networks (s): bounds how long disconnect takes."""


@dataclass(frozen=True, slots=True)
class BusConfig:
    """python-can interface, channel, bitrate (bit/s) and, for the UDP buses, UDP port."""

    interface: str = "virtual"
    channel: str = "teleop"
    bitrate: int = 1_000_000
    port: int = DEFAULT_UDP_PORT

    def __post_init__(self) -> None:
        if self.interface not in INTERFACES:
            raise ConfigError(
                f"can.interface {self.interface!r} is not one of {', '.join(INTERFACES)}"
            )
        if not self.channel:
            raise ConfigError("can.channel must not be empty")
        if self.bitrate not in BITRATES:
            raise ConfigError(
                f"can.bitrate {self.bitrate} is not one of {', '.join(map(str, BITRATES))}"
            )
        if not 1024 <= self.port <= 65535:
            raise ConfigError(f"can.port {self.port} is not in 1024..65535")

    def __str__(self) -> str:
        port = f":{self.port}" if self.interface in UDP_INTERFACES else ""
        return f"{self.interface}:{self.channel}{port}"


def open_network(bus: BusConfig) -> canopen.Network:
    """A connected canopen network on `bus`; DriveError when the bus cannot be opened."""
    options: dict[str, object] = {"bitrate": bus.bitrate}
    if bus.interface in UDP_INTERFACES:
        options["port"] = bus.port
    try:
        if bus.interface == "udp_loopback":  # also without its entry point (a stale install)
            network = canopen.Network(LoopbackUdpBus(bus.channel, bus.port))
        else:
            network = canopen.Network()
        network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        network.connect(interface=bus.interface, channel=bus.channel, **options)
    except (can.CanError, OSError, ValueError) as exc:
        raise DriveError(f"cannot open CAN bus {bus}: {exc}") from exc
    if bus.interface == "udp_multicast":
        try:
            pin_to_loopback(network.bus)
        except (OSError, AttributeError) as exc:  # still a working bus, as python-can made it
            _log.warning("CAN bus %s stays on python-can's default interface (%s): its frames "
                         "also go onto the network", bus, exc)
    return network


def pin_to_loopback(bus: can.BusABC | None) -> bool:
    """Join an IPv4 udp_multicast bus's group on the loopback interface instead of the default
    route's, and send through loopback; True if done, False for an IPv6 group (left as
    python-can opened it). Uses python-can 4's `UdpMulticastBus._multicast` (its socket)."""
    if not isinstance(bus, UdpMulticastBus):
        raise AttributeError(f"{type(bus).__name__} is not a python-can UdpMulticastBus")
    multicast = bus._multicast  # python-can has no public access to its socket
    if multicast.ip_version != 4:
        return False
    sock: socket.socket = multicast._socket
    group = socket.inet_aton(multicast.group)
    loopback = socket.inet_aton(LOOPBACK_IPV4)
    try:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group + loopback)
    except OSError as exc:  # EADDRINUSE: python-can's join already resolved to loopback
        if exc.errno != errno.EADDRINUSE:
            raise
    else:
        any_interface = struct.pack("@I", socket.INADDR_ANY)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP, group + any_interface)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
    return True


def send_frames(network: canopen.Network, frames: Sequence[tuple[int, bytes]]) -> None:
    """Send `frames` ((CAN id, data), standard ids) in order, as `Network.send_message` sends
    one: under the network's send lock, then `Network.check` (the receive thread's error)."""
    bus = network.bus
    if bus is None:
        raise RuntimeError("Not connected to CAN bus")
    msgs = [can.Message(is_extended_id=False, arbitration_id=can_id, data=data)
            for can_id, data in frames]
    with network.send_lock:
        if isinstance(bus, LoopbackUdpBus):
            bus.send_burst(msgs)
        else:
            for msg in msgs:
                bus.send(msg)
    network.check()
