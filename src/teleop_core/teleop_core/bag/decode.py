"""Decoded streams out of bags, in constant memory.

The project's layouts are decoded by the wire codec (`teleop_core.wire`), the same code the
nodes use: `iter_joint_samples`, `iter_environment`, `iter_logged_environment`, `iter_wrench`
one message at a time, `iter_joint_arrays` in numpy chunks. `iter_messages` gives rosbags
message objects of any type (types missing from the ROS 2 Jazzy store come from the
definitions stored in the bag). A message that does not decode is a `BagError` naming it.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from pathlib import Path

from rosbags.interfaces import Msgdef
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore
from rosbags.typesys.store import Typestore

from teleop_core.bag.storage import Conn, records
from teleop_core.bag.writer import TYPESTORE
from teleop_core.errors import BagError
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import (
    JOINT_STATE,
    WRENCH_STAMPED,
    JointArrays,
    MalformedMessageError,
    decode_environment,
    decode_joint_arrays,
    decode_joint_state,
    decode_wrench,
    ns_to_stamp,
)

_CDR_HEADERS = (b"\x00\x00", b"\x00\x01")
"""CDR encapsulation kinds: big and little endian plain CDR."""
DEFAULT_CHUNK = 4096
"""Messages per chunk of `iter_joint_arrays`."""


def _corrupt(path: Path, topic: str, msgtype: str, index: int, reason: str) -> BagError:
    return BagError(
        f"bag {path} is corrupt: message {index + 1} of the requested topics ({topic}) "
        f"does not decode as {msgtype}: {reason}; {index} messages were read before"
    )


class _Decoder:
    """CDR -> rosbags message objects; types missing from the Jazzy store come from the bag.

    Trailing bytes after the last field are ignored, as rclcpp and rclpy do (Fast CDR
    leaves padding after empty float64 sequences, which rosbags' strict check rejects).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.store: Typestore = TYPESTORE
        self._msgdefs: dict[str, Msgdef[object]] = {}

    def __call__(self, conn: Conn, data: bytes, index: int) -> object:
        msgdef = self._msgdefs.get(conn.msgtype)
        if msgdef is None:
            if conn.msgtype not in self.store.fielddefs:
                self._register(conn)
            msgdef = self._msgdefs[conn.msgtype] = self.store.get_msgdef(conn.msgtype)
        kind = data[:2]
        try:
            if len(data) < 4 or kind not in _CDR_HEADERS:
                raise ValueError(f"no CDR encapsulation header (starts with {data[:4].hex()})")
            func = msgdef.deserialize_cdr_le if kind[1] else msgdef.deserialize_cdr_be
            return func(memoryview(data)[4:], 0, msgdef.cls, self.store)[0]
        except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
            raise _corrupt(self.path, conn.topic, conn.msgtype, index, str(exc)) from None

    def _register(self, conn: Conn) -> None:
        if self.store is TYPESTORE:
            self.store = _get_typestore(Stores.ROS2_JAZZY)
        try:
            if conn.schema_format == "ros2msg":
                self.store.register(get_types_from_msg(conn.schema, conn.msgtype))
            elif conn.schema_format == "ros2idl":
                sep = "=" * 80 + "\n"
                for section in conn.schema.split(sep):
                    idl = section.split("\n", 1)[1] if section.startswith("IDL: ") else section
                    if idl.strip():
                        self.store.register(get_types_from_idl(idl))
            else:
                raise BagError(
                    f"type {conn.msgtype!r} of topic {conn.topic!r} in bag {self.path} is not "
                    "a ROS 2 Jazzy type and the bag stores no definition of it"
                )
        except TypesysError as exc:
            raise BagError(
                f"bag {self.path} stores an unusable definition of {conn.msgtype}: {exc}"
            ) from None
        if conn.msgtype not in self.store.fielddefs:
            raise BagError(f"bag {self.path} stores no definition of {conn.msgtype}")


def iter_messages(
    path: Path | str, topics: str | Collection[str] | None = None
) -> Iterator[tuple[str, int, object]]:
    """(topic, log time ns, message) of `topics` (all when None); messages are rosbags objects."""
    path = Path(path)
    decode = _Decoder(path)
    for i, (conn, log_time, data) in enumerate(records(path, topics, None)):
        yield conn.topic, log_time, decode(conn, data, i)


def iter_joint_samples(path: Path | str, topic: str) -> Iterator[JointSample]:
    """JointSamples of a JointState topic: the first joint's position (m), velocity (m/s),
    effort (N), stamp = header.stamp (s), echo_stamp from an ``echo_stamp`` entry (else NaN).

    Empty arrays give NaN fields; NaN values are delivered as they are.
    """
    path = Path(path)
    for i, (_, _, data) in enumerate(records(path, topic, JOINT_STATE)):
        try:
            yield decode_joint_state(data)
        except MalformedMessageError as exc:
            raise _corrupt(path, topic, JOINT_STATE, i, exc.reason) from None


def iter_environment(path: Path | str, topic: str) -> Iterator[EnvironmentEstimate]:
    """EnvironmentEstimates of a named-vector JointState topic (layout of `samples`)."""
    for _, estimate in iter_logged_environment(path, topic):
        yield estimate


def iter_logged_environment(
    path: Path | str, topic: str
) -> Iterator[tuple[float, EnvironmentEstimate]]:
    """(log time s, estimate) of a named-vector JointState topic: when the recorder got it."""
    path = Path(path)
    for i, (_, log_time, data) in enumerate(records(path, topic, JOINT_STATE)):
        try:
            estimate = decode_environment(data)
        except MalformedMessageError as exc:
            raise _corrupt(path, topic, JOINT_STATE, i, exc.reason) from None
        except ValueError as exc:
            raise BagError(
                f"message {i + 1} of topic {topic!r} in bag {path} is not an environment "
                f"estimate: {exc}"
            ) from None
        yield ns_to_stamp(log_time), estimate


def iter_wrench(path: Path | str, topic: str) -> Iterator[tuple[float, float]]:
    """(stamp s, force.x N) of a geometry_msgs/WrenchStamped topic."""
    path = Path(path)
    for i, (_, _, data) in enumerate(records(path, topic, WRENCH_STAMPED)):
        try:
            yield decode_wrench(data)
        except MalformedMessageError as exc:
            raise _corrupt(path, topic, WRENCH_STAMPED, i, exc.reason) from None


def iter_joint_arrays(
    path: Path | str, topic: str, *, chunk: int = DEFAULT_CHUNK
) -> Iterator[JointArrays]:
    """JointState samples of `topic` in chunks of up to `chunk` messages, in bag order: the
    values of `iter_joint_samples` as arrays (`teleop_core.wire.decode_joint_arrays`).

    Raises BagError when the topic is absent, of another type, not CDR, or a message is
    corrupt (the chunks before it are delivered).
    """
    path = Path(path)
    if chunk < 1:
        raise BagError(f"chunk must be ≥ 1 message, got {chunk}")
    raw: list[bytes] = []
    index = 0
    for _, _, data in records(path, topic, JOINT_STATE):
        raw.append(bytes(data))
        if len(raw) == chunk:
            yield _decode_chunk(raw, index, path, topic)
            index += len(raw)
            raw = []
    if raw:
        yield _decode_chunk(raw, index, path, topic)


def _decode_chunk(raw: list[bytes], first: int, path: Path, topic: str) -> JointArrays:
    try:
        return decode_joint_arrays(raw)
    except MalformedMessageError as exc:
        raise _corrupt(path, topic, JOINT_STATE, first + (exc.index or 0), exc.reason) from None
