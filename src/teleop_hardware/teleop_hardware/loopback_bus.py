"""A CAN bus between the processes of one host: UDP datagrams on loopback multicast.

python-can's `udp_multicast` does the same with a msgpack dictionary per frame, a `select` and
a `recvmsg` per receive, and every sender hearing its own frames, which at 1 kHz and four
frames a period (RPDO1, SYNC, TPDO1, TPDO2) per bus is much of what the emulated drives and the
CANopen masters cost (docs/hardware.md, "Full graph through CAN"). This bus packs a frame into
one fixed 26-byte struct, receives with a blocking `recv` under the socket timeout, and never
sees its own frames (a real bus's socketcan default): a socket filter (classic BPF,
`SO_ATTACH_FILTER`) drops them in the kernel, so they wake no receive thread, and where that is
not available the receive drops them before building a `can.Message`. The IPv4 multicast group
is joined and sent on the loopback interface only, the socket bound to the group, so nothing
leaves the host and two groups on one port stay apart.

`send_burst` puts frames that a node sends back to back (a master's RPDO and SYNC, a drive's
TPDOs of one SYNC) into one datagram: one `sendto` and one receive wake-up per burst instead of
per frame, the frames received one by one and in order as if sent singly (`send_frames` in
`teleop_hardware.bus` uses it where the bus has it).

Wire format (little-endian): a datagram is 1 to `MAX_BURST` frames back to back, each sender
token u32 (random per bus instance, to drop its own frames), CAN identifier u32, flags u8
(`EXTENDED`, `REMOTE`, `ERROR`), DLC u8, 8 data bytes, send time f64 (the sender's
`time.time()` when the datagram went out). A datagram of any other length is counted in
`malformed` and dropped whole; a frame with a DLC over 8 or a non-finite send time likewise,
alone.

A received frame's `timestamp` is its send time: the time it was on the bus, which is what a
CAN controller stamps on a real bus (a frame takes microseconds to reach every node), not the
moment the receiving process got round to it. An emulated drive paces its plant on its SYNCs'
timestamps (`teleop_hardware.emulated_drive`), and a receive thread here wakes up a
millisecond or more late often enough on a loaded host to make that pacing wrong.

Registered with python-can as interface `udp_loopback` (setup.py entry point `can.interface`),
so python-can's own tools open it too, e.g. ``python -m can.viewer -i udp_loopback -c
239.74.163.2 --port 43121``.
"""

from __future__ import annotations

import ctypes
import logging
import math
import secrets
import socket
import struct
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import can

SO_ATTACH_FILTER = 26
"""Linux's socket option for a classic BPF filter (not in Python's socket module)."""
LOOPBACK_IPV4 = "127.0.0.1"
FRAME = struct.Struct("<IIBB8sd")
"""One frame on the wire: sender token, CAN id, flags, DLC, data (padded to 8 bytes), send
time (s)."""
MAX_BURST = 8
"""Frames one datagram may carry (`send_burst`)."""
EXTENDED, REMOTE, ERROR = 0x01, 0x02, 0x04
"""Flag bits of `FRAME`."""
_log = logging.getLogger(__name__)


class LoopbackUdpBus(can.BusABC):
    """python-can bus `udp_loopback`: `channel` an IPv4 multicast group, `port` its UDP port."""

    def __init__(self, channel: str, port: int, **kwargs: Any) -> None:
        try:
            group = socket.inet_aton(channel)
        except OSError as exc:
            raise can.CanInitializationError(
                f"udp_loopback channel {channel!r} is not an IPv4 address") from exc
        if not 224 <= group[0] <= 239:
            raise can.CanInitializationError(
                f"udp_loopback channel {channel} is not an IPv4 multicast group")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.bind((channel, port))
            loopback = socket.inet_aton(LOOPBACK_IPV4)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, group + loopback)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(
                f"cannot open udp_loopback {channel}:{port}: {exc}") from exc
        self._socket = sock
        self._destination = (channel, port)
        self._token = secrets.randbits(32)
        self.filtered = _drop_own_frames(sock, self._token)
        """Whether the kernel drops this bus's own frames (else `_recv_internal` does)."""
        self._timeout: float | None = None
        self._received: deque[can.Message] = deque()
        """Frames of the last datagram not yet returned by `_recv_internal`."""
        self.malformed = 0
        """Datagrams dropped for their length, and frames for their DLC."""
        self.channel = channel
        self.channel_info = f"udp_loopback {channel}:{port}"
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` to every other bus on the group (never blocks: a datagram)."""
        del timeout
        self._send(self._pack(msg, time.time()))

    def send_burst(self, msgs: Iterable[can.Message]) -> None:
        """Send `msgs` (1 to `MAX_BURST` frames) in one datagram; they are received in order."""
        sent = time.time()
        datagram = b"".join([self._pack(msg, sent) for msg in msgs])
        if not FRAME.size <= len(datagram) <= MAX_BURST * FRAME.size:
            raise ValueError(f"a burst is 1 to {MAX_BURST} frames, got "
                             f"{len(datagram) // FRAME.size}")
        self._send(datagram)

    def _pack(self, msg: can.Message, sent: float) -> bytes:
        flags = ((EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0)
                 | (ERROR if msg.is_error_frame else 0))
        return FRAME.pack(self._token, msg.arbitration_id, flags, msg.dlc, bytes(msg.data), sent)

    def _send(self, datagram: bytes) -> None:
        try:
            self._socket.sendto(datagram, self._destination)
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: send failed: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame of another bus, or None at `timeout` or for a datagram of its own
        (then `BusABC.recv` waits on for what is left of its timeout)."""
        received = self._received
        if received:
            return received.popleft(), False
        if timeout != self._timeout:
            self._socket.settimeout(timeout)
            self._timeout = timeout
        try:
            datagram = self._socket.recv(MAX_BURST * FRAME.size + 1)
        except TimeoutError:
            return None, False
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: receive failed: {exc}") from exc
        size = len(datagram)
        if size % FRAME.size or not FRAME.size <= size <= MAX_BURST * FRAME.size:
            self._malformed(f"{size} bytes")
            return None, False
        for token, can_id, flags, dlc, data, sent in FRAME.iter_unpack(datagram):
            if token == self._token:
                return None, False
            if dlc > 8 or not math.isfinite(sent):
                self._malformed(f"DLC {dlc}" if dlc > 8 else f"send time {sent}")
                continue
            remote = bool(flags & REMOTE)
            received.append(can.Message(
                timestamp=sent, arbitration_id=can_id, is_extended_id=bool(flags & EXTENDED),
                is_remote_frame=remote, is_error_frame=bool(flags & ERROR), dlc=dlc,
                data=b"" if remote else data[:dlc], channel=self.channel, check=False))
        return (received.popleft() if received else None), False

    def _malformed(self, what: str) -> None:
        """Count a dropped datagram or frame; log the first and every 1000th."""
        self.malformed += 1
        if self.malformed % 1000 == 1:
            _log.warning("%s: dropped a malformed datagram (%s; %d so far)",
                         self.channel_info, what, self.malformed)

    def fileno(self) -> int:
        """The socket's descriptor (for select-based readers such as asyncio notifiers)."""
        return self._socket.fileno()

    def shutdown(self) -> None:
        """Close the socket."""
        super().shutdown()
        self._socket.close()


def _drop_own_frames(sock: socket.socket, token: int) -> bool:
    """Attach a socket filter that drops datagrams starting with `token`; False where the
    kernel has none (not Linux). The filter sees the UDP header first (8 bytes) and loads
    words big-endian: ``ld [8]; jeq #token, drop, accept``."""
    word = struct.unpack(">I", struct.pack("<I", token))[0]
    program = ((0x20, 0, 0, 8), (0x15, 0, 1, word), (0x06, 0, 0, 0), (0x06, 0, 0, 0xFFFFFFFF))
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *op) for op in program))
    try:  # the kernel copies the program: `code` may go once the call returns
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER,
                        struct.pack("@HP", len(program), ctypes.addressof(code)))
    except OSError:
        return False
    return True
