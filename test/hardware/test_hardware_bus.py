"""The buses between processes of one host: `udp_loopback` (ours) and python-can's
`udp_multicast` (moved onto loopback by `open_network`)."""

import math
import platform
import random
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import can
import pytest
from teleop_hardware.bus import DEFAULT_UDP_GROUP, BusConfig, open_network, send_frames
from teleop_hardware.errors import DriveError
from teleop_hardware.loopback_bus import FRAME, LOOPBACK_IPV4, MAX_BURST, LoopbackUdpBus


def _port() -> int:
    return random.randint(46000, 46999)


@pytest.mark.parametrize("interface", ["udp_loopback", "udp_multicast"])
def test_bus_stays_on_loopback_and_connects_two_networks(interface: str) -> None:
    bus = BusConfig(interface, DEFAULT_UDP_GROUP, port=_port())
    sender, receiver = open_network(bus), open_network(bus)
    try:
        for network in (sender, receiver):
            raw = network.bus
            sock: socket.socket = (raw._socket if isinstance(raw, LoopbackUdpBus)
                                   else raw._multicast._socket)  # type: ignore[union-attr]
            interface_address = sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)
            assert socket.inet_ntoa(interface_address) == LOOPBACK_IPV4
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


@contextmanager
def _buses(*groups: str) -> Iterator[tuple[LoopbackUdpBus, ...]]:
    """A udp_loopback bus on each of `groups`, all on one fresh port; shut down after."""
    port = _port()
    buses = tuple(LoopbackUdpBus(group, port) for group in groups)
    try:
        yield buses
    finally:
        for bus in buses:
            bus.shutdown()


@pytest.fixture
def pair() -> Iterator[tuple[LoopbackUdpBus, ...]]:
    with _buses(DEFAULT_UDP_GROUP, DEFAULT_UDP_GROUP) as buses:
        yield buses


def test_udp_loopback_frames_keep_identifier_flags_and_data(
    pair: tuple[LoopbackUdpBus, ...],
) -> None:
    a, b = pair
    sent = [can.Message(arbitration_id=0x80, data=b"", is_extended_id=False),
            can.Message(arbitration_id=0x1ABCDE, data=b"\xff" * 8, is_extended_id=True),
            can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=3, is_extended_id=False)]
    for msg in sent:
        a.send(msg)
    got = [b.recv(1.0) for _ in sent]
    assert all(m is not None for m in got)
    for s, g in zip(sent, got, strict=True):
        assert g is not None
        assert (g.arbitration_id, g.is_extended_id, g.is_remote_frame, g.dlc, bytes(g.data)) == (
            s.arbitration_id, s.is_extended_id, s.is_remote_frame, s.dlc, bytes(s.data))


def test_udp_loopback_drops_its_own_frames(pair: tuple[LoopbackUdpBus, ...]) -> None:
    a, b = pair
    a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
    assert b.recv(1.0) is not None
    assert a.recv(0.2) is None  # a socketcan bus's default: no own messages


@pytest.mark.skipif(platform.system() != "Linux", reason="socket filters are Linux's")
def test_udp_loopback_own_frames_stop_in_the_kernel(
    pair: tuple[LoopbackUdpBus, ...],
) -> None:
    a, b = pair
    assert a.filtered
    a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
    assert b._socket.recv(64)  # the other bus's socket has the datagram
    a._socket.settimeout(0.2)
    a._timeout = 0.2
    with pytest.raises(TimeoutError):  # its own socket never gets it: no wake-up
        a._socket.recv(64)


def test_udp_loopback_groups_on_one_port_stay_apart() -> None:
    with _buses("239.74.163.2", "239.74.163.3") as (a, b):
        a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        assert b.recv(0.2) is None


def test_udp_loopback_counts_and_drops_a_malformed_datagram(
    pair: tuple[LoopbackUdpBus, ...],
) -> None:
    a, b = pair
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK_IPV4))
    try:
        port = a._destination[1]
        raw.sendto(b"\x82\xa1x\x01", (DEFAULT_UDP_GROUP, port))  # e.g. a udp_multicast frame
        raw.sendto(FRAME.pack(1, 0x181, 0, 9, bytes(8), 0.0), (DEFAULT_UDP_GROUP, port))  # DLC 9
    finally:
        raw.close()
    a.send(can.Message(arbitration_id=0x181, data=b"\x07", is_extended_id=False))
    got = b.recv(1.0)
    assert got is not None
    assert bytes(got.data) == b"\x07"
    assert b.malformed == 2


def test_udp_loopback_burst_is_one_datagram_received_frame_by_frame(
    pair: tuple[LoopbackUdpBus, ...],
) -> None:
    a, b = pair
    sent = [can.Message(arbitration_id=0x200 + i, data=bytes([i] * i), is_extended_id=False)
            for i in range(MAX_BURST)]
    a.send_burst(sent)
    assert len(b._socket.recv(1024)) == MAX_BURST * FRAME.size  # one datagram
    a.send_burst(sent)
    got = [b.recv(1.0) for _ in sent]
    assert [(m.arbitration_id, bytes(m.data)) for m in got if m is not None] == [
        (m.arbitration_id, bytes(m.data)) for m in sent]
    assert b.recv(0.1) is None
    with pytest.raises(ValueError, match="1 to 8 frames"):
        a.send_burst(sent * 2)
    with pytest.raises(ValueError, match="1 to 8 frames"):
        a.send_burst([])


def test_udp_loopback_stamps_a_frame_with_its_send_time(
    pair: tuple[LoopbackUdpBus, ...],
) -> None:
    """A frame's timestamp is when it was on the bus, however late its receiver reads it."""
    a, b = pair
    before = time.time()
    a.send_burst([can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)] * 2)
    after = time.time()
    time.sleep(0.3)  # the receiver is late
    got = [b.recv(1.0), b.recv(1.0)]
    assert all(m is not None and before <= m.timestamp <= after for m in got), got


def test_udp_loopback_burst_drops_a_bad_frame_alone(pair: tuple[LoopbackUdpBus, ...]) -> None:
    a, b = pair
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK_IPV4))
    try:
        port = a._destination[1]
        good = FRAME.pack(1, 0x181, 0, 1, b"\x05" + bytes(7), 1.0)
        bad = (FRAME.pack(1, 0x281, 0, 9, bytes(8), 1.0),  # DLC 9
               FRAME.pack(1, 0x281, 0, 1, bytes(8), math.nan))  # no send time
        raw.sendto(good + bad[0] + good + bad[1], (DEFAULT_UDP_GROUP, port))
        raw.sendto(good + b"\x00", (DEFAULT_UDP_GROUP, port))  # not a whole number of frames
    finally:
        raw.close()
    got = [b.recv(1.0), b.recv(1.0)]
    assert [bytes(m.data) for m in got if m is not None] == [b"\x05", b"\x05"]
    assert [m.timestamp for m in got if m is not None] == [1.0, 1.0]  # the send time
    assert b.recv(0.2) is None
    assert b.malformed == 3


@pytest.mark.parametrize("interface", ["udp_loopback", "virtual"])
def test_send_frames_keeps_their_order_on_any_bus(interface: str) -> None:
    bus = BusConfig(interface, DEFAULT_UDP_GROUP if interface != "virtual" else "frames",
                    port=_port())
    sender, receiver = open_network(bus), open_network(bus)
    try:
        got: list[tuple[int, bytes]] = []
        done = threading.Event()

        def on_frame(can_id: int, data: bytearray, timestamp: float) -> None:
            del timestamp
            got.append((can_id, bytes(data)))
            if len(got) == 2:
                done.set()

        for can_id in (0x201, 0x80):
            receiver.subscribe(can_id, on_frame)
        send_frames(sender, ((0x201, b"\x0f\x00\x2c\x02"), (0x80, b"")))
        assert done.wait(2.0)
        assert got == [(0x201, b"\x0f\x00\x2c\x02"), (0x80, b"")]
    finally:
        sender.disconnect()
        receiver.disconnect()


def test_python_can_opens_udp_loopback_by_name() -> None:
    bus = can.Bus(interface="udp_loopback", channel=DEFAULT_UDP_GROUP, port=_port())
    try:
        assert isinstance(bus, LoopbackUdpBus)
    finally:
        bus.shutdown()


@pytest.mark.parametrize("channel", ["can0", "127.0.0.1"])
def test_udp_loopback_needs_a_multicast_group(channel: str) -> None:
    with pytest.raises(DriveError, match="udp_loopback"):
        open_network(BusConfig("udp_loopback", channel, port=_port()))
