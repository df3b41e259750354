"""Direct CDR coding of `sensor_msgs/JointState` (and the `WrenchStamped` ground truth).

The generic path (rosbags message objects) costs ~12 µs per JointState; estimation over long
bags needs less. Encoding: `joint_state_cdr` and `wrench_stamped_cdr` pack the bytes that
`BagWriter.write_joint_sample` / `write_wrench` would serialize (byte-identical, tested), from a
per-joint template. Decoding: `iter_joint_arrays` streams a JointState topic as numpy chunks
with the semantics of `iter_joint_samples` (first joint's position, velocity, effort; NaN for
an empty array; `echo_stamp` entry; stamp = header.stamp in s). Messages that share the byte
layout of the first message of a chunk (same length, frame id, names and array lengths, little
endian) are decoded together with one structured numpy view; any other JointState (other
names, lengths, big endian) goes through a per-message CDR parser. Trailing bytes after the
last field are ignored, as rclcpp and the generic reader do.

Stamps are ns/1e9 in float64: identical to the generic reader's exact division while the stamp
is below 2⁵³ ns (104 days, e.g. simulated time), within one ulp for epoch stamps.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from teleop_core.bag.reader import iter_raw
from teleop_core.bag.writer import JOINT_STATE
from teleop_core.errors import BagError
from teleop_core.samples import ECHO_NAME

FloatArray = npt.NDArray[np.float64]

_LE_HEADER = b"\x00\x01\x00\x00"
_BE_HEADER = b"\x00\x00\x00\x00"
_NS = 1_000_000_000
_DEFAULT_CHUNK = 4096


class _Builder:
    """Little-endian CDR bytes with alignment relative to the payload (after the 4-byte header)."""

    def __init__(self, offset: int) -> None:
        self.offset = offset
        self.parts: list[bytes] = []

    def align(self, size: int) -> None:
        pad = -self.offset % size
        self.add(b"\x00" * pad)

    def add(self, data: bytes) -> None:
        self.parts.append(data)
        self.offset += len(data)

    def uint32(self, value: int) -> None:
        self.align(4)
        self.add(struct.pack("<I", value))

    def string(self, text: str) -> None:
        raw = text.encode() + b"\x00"
        self.uint32(len(raw))
        self.add(raw)

    def take(self) -> bytes:
        data = b"".join(self.parts)
        self.parts = []
        return data


@lru_cache(maxsize=64)
def _joint_template(joint: str) -> tuple[struct.Struct, bytes, bytes, bytes]:
    """Packer and constant parts of a one-joint JointState (frame id = joint name)."""
    b = _Builder(8)  # after sec, nanosec
    b.string(joint)  # header.frame_id
    b.uint32(1)  # name
    b.string(joint)
    b.uint32(1)  # position
    b.align(8)
    first = b.take()
    b.offset += 8
    b.uint32(1)  # velocity
    b.align(8)
    second = b.take()
    b.offset += 8
    b.uint32(1)  # effort
    b.align(8)
    third = b.take()
    packer = struct.Struct(f"<4siI{len(first)}sd{len(second)}sd{len(third)}sd")
    return packer, first, second, third


def joint_state_cdr(
    stamp_ns: int, joint: str, position: float, velocity: float, effort: float
) -> bytes:
    """CDR of the one-joint JointState that `BagWriter.write_joint_sample` writes (no echo)."""
    packer, first, second, third = _joint_template(joint)
    sec, nanosec = divmod(stamp_ns, _NS)
    return packer.pack(_LE_HEADER, sec, nanosec, first, position, second, velocity, third,
                       effort)


@lru_cache(maxsize=16)
def _wrench_template(frame_id: str) -> tuple[struct.Struct, bytes]:
    b = _Builder(8)
    b.string(frame_id)
    b.align(8)
    middle = b.take()
    return struct.Struct(f"<4siI{len(middle)}s6d"), middle


def wrench_stamped_cdr(stamp_ns: int, frame_id: str, force_x: float) -> bytes:
    """CDR of the WrenchStamped that `BagWriter.write_wrench` writes (only force.x non-zero)."""
    packer, middle = _wrench_template(frame_id)
    sec, nanosec = divmod(stamp_ns, _NS)
    return packer.pack(_LE_HEADER, sec, nanosec, middle, force_x, 0.0, 0.0, 0.0, 0.0, 0.0)


class JointArrays(NamedTuple):
    """A chunk of JointState samples as float64 arrays of equal length (s, m, m/s, N, s)."""

    stamp: FloatArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    echo_stamp: FloatArray


class _Layout(NamedTuple):
    """Where a parsed message keeps its values: byte offsets in the message (−1 = absent)."""

    stamp_ns: int
    names: list[str]
    values: tuple[float, float, float, float]
    """First position, velocity, effort (NaN when empty) and the echo stamp (NaN if none)."""
    offsets: tuple[int, int, int, int]
    """Offsets of those four doubles in the message bytes; −1 when there is none."""
    end: int


def _parse(data: bytes) -> _Layout:
    """General JointState CDR parser (either byte order); raises struct.error / ValueError."""
    kind = data[:2] if len(data) >= 12 else b""
    if kind == _LE_HEADER[:2]:
        order = "<"
    elif kind == _BE_HEADER[:2]:
        order = ">"
    else:
        raise ValueError(f"no CDR encapsulation header (starts with {data[:4].hex()})")
    u32 = struct.Struct(order + "I")
    f64 = struct.Struct(order + "d")
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    pos = 12

    def uint32() -> int:
        nonlocal pos
        pos += -(pos - 4) % 4
        (value,) = u32.unpack_from(data, pos)
        pos += 4
        return int(value)

    def string() -> str:
        nonlocal pos
        size = uint32()
        if size == 0 or pos + size > len(data):
            raise ValueError("string runs past the end of the message")
        raw = data[pos:pos + size - 1]
        pos += size
        return raw.decode()

    def doubles() -> tuple[int, int]:
        """(offset of the first double or −1, count)."""
        nonlocal pos
        count = uint32()
        if count == 0:
            return -1, 0
        pos += -(pos - 4) % 8
        first = pos
        pos += 8 * count
        if pos > len(data):
            raise ValueError("float64 array runs past the end of the message")
        return first, count

    string()  # frame_id
    names = [string() for _ in range(uint32())]
    arrays = [doubles() for _ in range(3)]
    echo_offset = -1
    if ECHO_NAME in names:
        i = names.index(ECHO_NAME)
        p_offset, p_count = arrays[0]
        if p_count > i:
            echo_offset = p_offset + 8 * i
    offsets = (arrays[0][0], arrays[1][0], arrays[2][0], echo_offset)
    values = tuple(
        f64.unpack_from(data, off)[0] if off >= 0 else math.nan for off in offsets
    )
    return _Layout(sec * _NS + nanosec, names, values, offsets, pos)  # type: ignore[arg-type]


class _Template:
    """A little-endian layout shared by many messages: constant bytes and value offsets."""

    def __init__(self, data: bytes, layout: _Layout) -> None:
        self.length = len(data)
        variable = np.zeros(self.length, dtype=bool)
        variable[4:12] = True  # the stamp
        fields: dict[str, tuple[np.dtype[np.generic], int]] = {
            "sec": (np.dtype("<i4"), 4), "nanosec": (np.dtype("<u4"), 8),
        }
        for name, off in zip(("position", "velocity", "effort", "echo"), layout.offsets,
                             strict=True):
            if off >= 0:
                variable[off:off + 8] = True
                fields[name] = (np.dtype("<f8"), off)
        # bytes after the last field are padding of no meaning: not compared
        variable[layout.end:] = True
        self.constant = np.flatnonzero(~variable)
        self.expected = np.frombuffer(data, dtype=np.uint8)[self.constant]
        self.dtype = np.dtype({
            "names": list(fields), "formats": [f[0] for f in fields.values()],
            "offsets": [f[1] for f in fields.values()], "itemsize": self.length,
        })

    def matches(self, rows: npt.NDArray[np.uint8]) -> npt.NDArray[np.bool_]:
        """Which rows (messages as uint8 rows of `length`) have this layout."""
        ok: npt.NDArray[np.bool_] = (rows[:, self.constant] == self.expected).all(axis=1)
        return ok

    def decode(self, buffer: bytes, count: int) -> tuple[FloatArray, ...]:
        view = np.frombuffer(buffer, dtype=self.dtype, count=count)
        names = self.dtype.names or ()
        ns = view["sec"].astype(np.int64) * _NS + view["nanosec"].astype(np.int64)
        nan = np.full(count, math.nan)
        return (
            ns / 1e9,
            *(view[n].astype(np.float64) if n in names else nan
              for n in ("position", "velocity", "effort", "echo")),
        )


def _decode_one(data: bytes, index: int, path: Path, topic: str) -> _Layout:
    try:
        return _parse(data)
    except (struct.error, ValueError, UnicodeDecodeError) as exc:
        raise BagError(
            f"bag {path} is corrupt: message {index + 1} of topic {topic!r} does not decode as "
            f"{JOINT_STATE}: {exc}; {index} messages were read before"
        ) from None


def _decode_chunk(raw: list[bytes], first_index: int, path: Path, topic: str) -> JointArrays:
    n = len(raw)
    out = np.full((5, n), math.nan)
    done = np.zeros(n, dtype=bool)
    head = raw[0]
    layout = _decode_one(head, first_index, path, topic)
    if head[:2] == _LE_HEADER[:2]:
        template = _Template(head, layout)
        lengths = np.fromiter(map(len, raw), dtype=np.int64, count=n)
        same = lengths == template.length
        rows = np.flatnonzero(same)
        buffer = b"".join(raw) if same.all() else b"".join(raw[i] for i in rows)
        u8 = np.frombuffer(buffer, dtype=np.uint8).reshape(len(rows), template.length)
        ok = template.matches(u8)
        if ok.all():
            out[:, rows] = template.decode(buffer, len(rows))
        else:
            good = rows[ok]
            out[:, good] = template.decode(b"".join(raw[i] for i in good), len(good))
            rows = good
        done[rows] = True
    for i in np.flatnonzero(~done).tolist():
        one = _decode_one(raw[i], first_index + i, path, topic)
        out[0, i] = one.stamp_ns / _NS
        out[1:, i] = one.values
    return JointArrays(*out)


def iter_joint_arrays(
    path: Path | str, topic: str, *, chunk: int = _DEFAULT_CHUNK
) -> Iterator[JointArrays]:
    """JointState samples of `topic` in chunks of up to `chunk` messages, in bag order.

    Same values as `iter_joint_samples` (see the module docstring for stamps); raises
    BagError when the topic is absent, of another type, not CDR, or a message is corrupt.
    """
    path = Path(path)
    if chunk < 1:
        raise BagError(f"chunk must be ≥ 1 message, got {chunk}")
    raw: list[bytes] = []
    index = 0
    for _, msgtype, _, data in iter_raw(path, topic):
        if msgtype != JOINT_STATE:
            raise BagError(
                f"topic {topic!r} of bag {path} has type {msgtype}, expected {JOINT_STATE}"
            )
        raw.append(bytes(data))
        if len(raw) == chunk:
            yield _decode_chunk(raw, index, path, topic)
            index += len(raw)
            raw = []
    if raw:
        yield _decode_chunk(raw, index, path, topic)
