"""`open_network` on udp_multicast: the bus stays on this host (loopback) and still connects."""

import random
import socket
import threading

from teleop_hardware.bus import DEFAULT_UDP_GROUP, LOOPBACK_IPV4, BusConfig, open_network


def test_udp_multicast_bus_stays_on_loopback_and_connects() -> None:
    bus = BusConfig("udp_multicast", DEFAULT_UDP_GROUP, port=random.randint(46000, 46999))
    sender, receiver = open_network(bus), open_network(bus)
    try:
        for network in (sender, receiver):
            sock: socket.socket = network.bus._multicast._socket  # type: ignore[union-attr]
            interface = sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)
            assert socket.inet_ntoa(interface) == LOOPBACK_IPV4
        got = threading.Event()
        frames: list[bytes] = []

        def on_frame(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            frames.append(bytes(data))
            got.set()

        receiver.subscribe(0x201, on_frame)
        sender.send_message(0x201, b"\x01\x02\x03\x04")
        assert got.wait(2.0)
        assert frames[0] == b"\x01\x02\x03\x04"
    finally:
        sender.disconnect()
        receiver.disconnect()
