"""The one definition of each message layout the project exchanges, as CDR bytes.

Writing: a layout is a `Template`, the little-endian CDR bytes of one message whose variable
fields are zero, with the offset of each variable field (the stamp's sec/nanosec and the
float64 values). The scalar path packs one message from it (`Template.pack`), the array path
fills many rows of it at once (`teleop_core.wire.arrays`); both write the same bytes.

- `joint_template(joint, echo)`: one-joint `sensor_msgs/JointState` of a `JointSample`:
  ``header.frame_id = joint``, ``name = [joint]``, one value per array; with `echo` the entry
  ``echo_stamp`` follows, its position is the echoed stamp, its velocity and effort 0.0.
- `environment_template(names)`: `sensor_msgs/JointState` as a stamped named vector
  (``frame_id = "environment"``, `names` in ``name``, values in ``position``, ``velocity``
  and ``effort`` empty), the `/slave/environment` layout of `EnvironmentEstimate`.
- `wrench_template(frame)`: `geometry_msgs/WrenchStamped` whose only non-zero entry is force.x.

Reading: `parse_joint_state` and `parse_wrench` read any message of those types, in either
byte order, and say where its values are; bytes after the last field are ignored (as rclcpp
and rclpy do). Alignment is relative to the end of the 4-byte encapsulation header, and
padding is written as zeros (rclpy leaves it uninitialised, so only decoded values compare).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

from teleop_core.samples import ECHO_NAME

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
ENVIRONMENT_FRAME = "environment"
"""`header.frame_id` of the environment estimate vector."""

LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation: plain CDR, little endian (what we write)."""
BE_HEADER = b"\x00\x00\x00\x00"
"""Encapsulation: plain CDR, big endian (read only)."""
STAMP_OFFSET = 4
"""`header.stamp` (int32 sec, uint32 nanosec) follows the encapsulation header."""
WRENCH_DOUBLES = 6
"""force x, y, z, torque x, y, z."""


class MalformedMessageError(ValueError):
    """Bytes that are not a message of the expected type; `index` is the message's position
    in a chunk (array path) or None."""

    def __init__(self, reason: str, index: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.index = index


@dataclass(frozen=True)
class Template:
    """The bytes of one message with every variable field zero, and where those fields are.

    `fields`: (name, struct code, offset) in offset order; ``sec`` (i), ``nanosec`` (I), then
    float64 values (d). `pack(*values)` takes the values in that order.
    """

    data: bytes
    fields: tuple[tuple[str, str, int], ...]
    _struct: struct.Struct = field(init=False, repr=False, compare=False)
    _args: list[bytes | float | None] = field(init=False, repr=False, compare=False)
    _constants: tuple[bytes, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fmt = ["<"]
        args: list[bytes | float | None] = []
        pos = 0
        for _, code, offset in self.fields:
            fmt.append(f"{offset - pos}s{code}")
            args += [self.data[pos:offset], None]
            pos = offset + struct.calcsize("<" + code)
        fmt.append(f"{len(self.data) - pos}s")
        args.append(self.data[pos:])
        object.__setattr__(self, "_struct", struct.Struct("".join(fmt)))
        object.__setattr__(self, "_args", args)
        object.__setattr__(self, "_constants", tuple(args[0::2]))

    @property
    def length(self) -> int:
        """Bytes of one message."""
        return len(self.data)

    def pack(self, *values: float) -> bytes:
        """One message: the template with `values` (sec, nanosec, then floats) in place."""
        args = self._args.copy()
        args[1::2] = values
        return self._struct.pack(*args)

    def match(self, data: bytes) -> tuple[float, ...] | None:
        """The values (sec, nanosec, then floats) of `data` if it is this template's message
        byte for byte outside its variable fields (padding included), else None: a match
        has exactly this layout, so nothing else needs checking."""
        if len(data) != len(self.data):
            return None
        parts = self._struct.unpack(data)
        return parts[1::2] if parts[0::2] == self._constants else None


class _Builder:
    """Appends little-endian CDR fields (zero padding) and records variable fields."""

    def __init__(self) -> None:
        self.buf = bytearray(LE_HEADER)
        self.fields: list[tuple[str, str, int]] = []

    def align(self, n: int) -> None:
        self.buf += b"\x00" * (-(len(self.buf) - 4) % n)

    def variable(self, name: str, code: str, size: int) -> None:
        self.fields.append((name, code, len(self.buf)))
        self.buf += b"\x00" * size

    def stamp(self) -> None:
        self.variable("sec", "i", 4)
        self.variable("nanosec", "I", 4)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", value)

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self.buf += data + b"\x00"

    def doubles(self, names: tuple[str | None, ...]) -> None:
        """A float64 sequence; a None name is a constant 0.0."""
        self.u32(len(names))
        if names:
            self.align(8)
        for name in names:
            if name is None:
                self.buf += bytes(8)
            else:
                self.variable(name, "d", 8)

    def template(self) -> Template:
        return Template(bytes(self.buf), tuple(self.fields))


@lru_cache(maxsize=256)
def joint_template(joint: str, echo: bool) -> Template:
    """One-joint JointState of a JointSample; fields sec, nanosec, position, [echo_stamp,]
    velocity, effort."""
    b = _Builder()
    b.stamp()
    b.string(joint)
    names = (joint, ECHO_NAME) if echo else (joint,)
    b.u32(len(names))
    for name in names:
        b.string(name)
    b.doubles(("position", "echo_stamp") if echo else ("position",))
    b.doubles(("velocity", None) if echo else ("velocity",))
    b.doubles(("effort", None) if echo else ("effort",))
    return b.template()


@lru_cache(maxsize=64)
def environment_template(names: tuple[str, ...]) -> Template:
    """Named-vector JointState; fields sec, nanosec, then one value per name (v0, v1, …)."""
    b = _Builder()
    b.stamp()
    b.string(ENVIRONMENT_FRAME)
    b.u32(len(names))
    for name in names:
        b.string(name)
    b.doubles(tuple(f"v{i}" for i in range(len(names))))
    b.doubles(())
    b.doubles(())
    return b.template()


@lru_cache(maxsize=64)
def wrench_template(frame: str) -> Template:
    """WrenchStamped with only force.x; fields sec, nanosec, force_x."""
    b = _Builder()
    b.stamp()
    b.string(frame)
    b.align(8)
    b.variable("force_x", "d", 8)
    b.buf += bytes(8 * (WRENCH_DOUBLES - 1))
    return b.template()


class JointStateView(NamedTuple):
    """Where the values of one serialized JointState are (offsets into its bytes)."""

    order: str
    """struct byte order: "<" or ">"."""
    sec: int
    nanosec: int
    names: list[str]
    arrays: tuple[tuple[int, int], tuple[int, int], tuple[int, int]]
    """(offset of the first float64, count) of position, velocity, effort (offset −1: empty)."""
    end: int
    """Offset after the last field."""


def _order(data: bytes) -> str:
    kind = data[:2] if len(data) >= 12 else b""
    if kind == LE_HEADER[:2]:
        return "<"
    if kind == BE_HEADER[:2]:
        return ">"
    raise MalformedMessageError(f"no CDR encapsulation header (starts with {data[:4].hex()})")


_U32 = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_STAMP = {"<": struct.Struct("<iI"), ">": struct.Struct(">iI")}


def _read_string(data: bytes, pos: int, u32: struct.Struct) -> tuple[str, int]:
    pos += -pos & 3  # align 4 (from the payload start at 4, which is itself aligned to 4)
    (size,) = u32.unpack_from(data, pos)
    pos += 4
    if size == 0 or pos + size > len(data):
        raise MalformedMessageError("string runs past the end of the message")
    return data[pos:pos + size - 1].decode(), pos + size


def parse_joint_state(data: bytes) -> JointStateView:
    """Read the layout of serialized `sensor_msgs/JointState` bytes (MalformedMessageError)."""
    try:
        order = _order(data)
        u32 = _U32[order]
        sec, nanosec = _STAMP[order].unpack_from(data, STAMP_OFFSET)
        _, pos = _read_string(data, 12, u32)  # header.frame_id
        pos += -pos & 3
        (count,) = u32.unpack_from(data, pos)
        pos += 4
        names = []
        for _ in range(count):
            name, pos = _read_string(data, pos, u32)
            names.append(name)
        arrays = []
        for _ in range(3):
            pos += -pos & 3
            (n,) = u32.unpack_from(data, pos)
            pos += 4
            if n:
                pos += -(pos - 4) & 7  # align 8 from the payload start
                arrays.append((pos, n))
                pos += 8 * n
            else:
                arrays.append((-1, 0))
        if pos > len(data):
            raise MalformedMessageError("float64 array runs past the end of the message")
    except (struct.error, UnicodeDecodeError) as exc:
        raise MalformedMessageError(f"malformed JointState: {exc}") from None
    except MalformedMessageError as exc:
        raise MalformedMessageError(f"malformed JointState: {exc.reason}") from None
    return JointStateView(order, sec, nanosec, names, (arrays[0], arrays[1], arrays[2]), pos)


def echo_offset(view: JointStateView) -> int:
    """Offset of the echoed stamp (the position of the ``echo_stamp`` entry), −1 if none."""
    if ECHO_NAME not in view.names:
        return -1
    i = view.names.index(ECHO_NAME)
    offset, count = view.arrays[0]
    return offset + 8 * i if count > i else -1


def parse_wrench(data: bytes) -> tuple[str, int, int, int]:
    """(byte order, sec, nanosec, offset of force.x) of serialized WrenchStamped bytes."""
    try:
        order = _order(data)
        sec, nanosec = _STAMP[order].unpack_from(data, STAMP_OFFSET)
        _, pos = _read_string(data, 12, _U32[order])
        pos += -(pos - 4) & 7
        if pos + 8 * WRENCH_DOUBLES > len(data):
            raise MalformedMessageError("wrench runs past the end of the message")
    except (struct.error, UnicodeDecodeError) as exc:
        raise MalformedMessageError(f"malformed WrenchStamped: {exc}") from None
    except MalformedMessageError as exc:
        raise MalformedMessageError(f"malformed WrenchStamped: {exc.reason}") from None
    return order, sec, nanosec, pos
