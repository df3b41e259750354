"""The array path: numpy chunks of messages, for bags (the same bytes as the scalar path).

Encoding fills rows of a layout's `Template` (`teleop_core.wire.layouts`) with one numpy
assignment per field: `encode_joint_arrays` and `encode_wrench_arrays` give `Payloads`, the
messages back to back with their boundaries, byte for byte what `encode_joint_state` /
`encode_wrench` give one at a time. `BagWriter.write_interleaved` writes them.

Decoding (`decode_joint_arrays`) has the semantics of `decode_joint_state`: messages that
share the byte layout of the first message of the chunk (same length, frame id, names, array
lengths, padding; little endian) are read together through one structured numpy view at the
offsets `parse_joint_state` found in that first message; any other message (other names or
lengths, big endian) goes through `decode_joint_state` itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from itertools import pairwise
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from teleop_core.wire.layouts import (
    LE_HEADER,
    MalformedMessageError,
    Template,
    echo_offset,
    joint_template,
    parse_joint_state,
    wrench_template,
)
from teleop_core.wire.scalar import decode_joint_state
from teleop_core.wire.stamps import NS_PER_S, ns_to_stamps, stamps_to_ns

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
ByteArray = npt.NDArray[np.uint8]

_INT32 = (-(2**31), 2**31 - 1)


class JointArrays(NamedTuple):
    """JointSamples as float64 arrays of equal length (s, m, m/s, N, s); NaN echo: none."""

    stamp: FloatArray
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray
    echo_stamp: FloatArray


@dataclass(frozen=True)
class Payloads:
    """Serialized messages back to back: message i is ``data[offsets[i]:offsets[i + 1]]``."""

    data: ByteArray
    offsets: IntArray
    """n + 1 non-decreasing boundaries from 0 to len(data)."""

    def __post_init__(self) -> None:
        if len(self.offsets) < 1 or self.offsets[0] != 0 or self.offsets[-1] != len(self.data):
            raise ValueError("Payloads offsets must run from 0 to the length of the data")

    @property
    def count(self) -> int:
        """Number of messages."""
        return len(self.offsets) - 1

    @property
    def lengths(self) -> IntArray:
        """Bytes of each message."""
        lengths: IntArray = np.diff(self.offsets)
        return lengths

    def message(self, i: int) -> bytes:
        """The bytes of message `i`."""
        return self.data[self.offsets[i]:self.offsets[i + 1]].tobytes()

    def part(self, start: int, stop: int | None = None) -> Payloads:
        """Messages `start` to `stop` (exclusive; None: to the end)."""
        bounds = self.offsets[start:None if stop is None else stop + 1]
        return Payloads(self.data[bounds[0]:bounds[-1]], bounds - bounds[0])

    def tolist(self) -> list[bytes]:
        """Every message as bytes."""
        raw = self.data.tobytes()
        bounds = self.offsets.tolist()
        return [raw[a:b] for a, b in pairwise(bounds)]

    @classmethod
    def of_rows(cls, rows: ByteArray) -> Payloads:
        """Messages of equal length, one per row of a (n, length) uint8 array."""
        n, length = rows.shape
        return cls(rows.reshape(-1), np.arange(n + 1, dtype=np.int64) * length)


@lru_cache(maxsize=256)
def _dtype(template: Template) -> np.dtype[np.void]:
    """A structured dtype over one message of `template` (its variable fields at their offsets)."""
    codes = {"i": "<i4", "I": "<u4", "d": "<f8"}
    return np.dtype({
        "names": [name for name, _, _ in template.fields],
        "formats": [codes[code] for _, code, _ in template.fields],
        "offsets": [offset for _, _, offset in template.fields],
        "itemsize": template.length,
    })


def _fill(template: Template, columns: dict[str, npt.NDArray[np.generic]], n: int) -> ByteArray:
    """(n, length) rows of `template` with `columns` (field -> n values) in place."""
    rows = np.empty((n, template.length), dtype=np.uint8)
    rows[:] = np.frombuffer(template.data, dtype=np.uint8)
    view = rows.view(_dtype(template))[:, 0]
    for name, values in columns.items():
        view[name] = values
    return rows


def _stamp_columns(stamp: npt.ArrayLike) -> dict[str, npt.NDArray[np.generic]]:
    """sec and nanosec of float stamps (s), as `stamp_fields` rounds them; ValueError when a
    stamp is not finite or outside int32 seconds."""
    ns = stamps_to_ns(stamp)
    sec, nanosec = np.divmod(ns, NS_PER_S)
    if len(sec) and (sec.min() < _INT32[0] or sec.max() > _INT32[1]):
        raise ValueError("a stamp is outside builtin_interfaces/Time (int32 seconds)")
    return {"sec": sec, "nanosec": nanosec}


def _join(groups: list[tuple[npt.NDArray[np.bool_], ByteArray]], n: int) -> Payloads:
    """One Payloads in row order from row groups (mask over the n rows, rows of the group)."""
    lengths = np.zeros(n, dtype=np.int64)
    for mask, rows in groups:
        lengths[mask] = rows.shape[1]
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    data = np.empty(int(offsets[-1]), dtype=np.uint8)
    for mask, rows in groups:
        starts = offsets[:-1][mask]
        data[starts[:, None] + np.arange(rows.shape[1])] = rows
    return Payloads(data, offsets)


def encode_joint_arrays(samples: JointArrays, joint: str) -> Payloads:
    """`encode_joint_state` of every row: rows with a finite echo_stamp get the echo entry."""
    stamp, position, velocity, effort, echo = (np.asarray(c, dtype=np.float64) for c in samples)
    n = len(stamp)
    fields = _stamp_columns(stamp)
    fields.update(position=position, velocity=velocity, effort=effort)
    has_echo = np.isfinite(echo)
    if not has_echo.any():
        return Payloads.of_rows(_fill(joint_template(joint, False), fields, n))
    fields["echo_stamp"] = echo
    if has_echo.all():
        return Payloads.of_rows(_fill(joint_template(joint, True), fields, n))
    groups = []
    for mask, echo_entry in ((~has_echo, False), (has_echo, True)):
        template = joint_template(joint, echo_entry)
        names = {name for name, _, _ in template.fields}
        part = {k: v[mask] for k, v in fields.items() if k in names}
        groups.append((mask, _fill(template, part, int(mask.sum()))))
    return _join(groups, n)


def encode_wrench_arrays(stamp: npt.ArrayLike, force_x: npt.ArrayLike, frame: str = "") -> Payloads:
    """`encode_wrench` of every element (WrenchStamped, only force.x set)."""
    fields = _stamp_columns(stamp)
    fields["force_x"] = np.asarray(force_x, dtype=np.float64)
    return Payloads.of_rows(_fill(wrench_template(frame), fields, len(fields["sec"])))


class _Layout:
    """The layout of a chunk's first (little-endian) message: constant bytes, value offsets."""

    def __init__(self, data: bytes) -> None:
        view = parse_joint_state(data)
        self.length = len(data)
        variable = np.zeros(self.length, dtype=bool)
        variable[4:12] = True  # the stamp
        variable[view.end:] = True  # bytes after the last field mean nothing: not compared
        fields: dict[str, tuple[str, int]] = {"sec": ("<i4", 4), "nanosec": ("<u4", 8)}
        offsets = (view.arrays[0][0], view.arrays[1][0], view.arrays[2][0], echo_offset(view))
        for name, off in zip(("position", "velocity", "effort", "echo"), offsets, strict=True):
            if off >= 0:
                variable[off:off + 8] = True
                fields[name] = ("<f8", off)
        self.constant = np.flatnonzero(~variable)
        self.expected = np.frombuffer(data, dtype=np.uint8)[self.constant]
        self.dtype = np.dtype({
            "names": list(fields), "formats": [f for f, _ in fields.values()],
            "offsets": [o for _, o in fields.values()], "itemsize": self.length,
        })

    def matches(self, rows: ByteArray) -> npt.NDArray[np.bool_]:
        """Which rows (messages as uint8 rows of `length`) have this layout."""
        ok: npt.NDArray[np.bool_] = (rows[:, self.constant] == self.expected).all(axis=1)
        return ok

    def decode(self, buffer: bytes, count: int) -> tuple[FloatArray, ...]:
        view = np.frombuffer(buffer, dtype=self.dtype, count=count)
        names = self.dtype.names or ()
        ns = view["sec"].astype(np.int64) * NS_PER_S + view["nanosec"].astype(np.int64)
        nan = np.full(count, math.nan)
        return (
            ns_to_stamps(ns),
            *(view[n].astype(np.float64) if n in names else nan
              for n in ("position", "velocity", "effort", "echo")),
        )


def _first_layout(head: bytes) -> _Layout | None:
    if head[:2] != LE_HEADER[:2]:
        return None
    try:
        return _Layout(head)
    except MalformedMessageError:
        return None


def decode_joint_arrays(messages: Sequence[bytes]) -> JointArrays:
    """`decode_joint_state` of every message, as arrays.

    Raises MalformedMessageError whose `index` is the first message that is not a JointState.
    """
    n = len(messages)
    out = np.full((5, n), math.nan)
    done = np.zeros(n, dtype=bool)
    layout = _first_layout(messages[0]) if n else None
    if layout is not None:
        lengths = np.fromiter(map(len, messages), dtype=np.int64, count=n)
        same = lengths == layout.length
        rows = np.flatnonzero(same)
        buffer = b"".join(messages) if same.all() else b"".join(
            messages[i] for i in rows.tolist())
        u8 = np.frombuffer(buffer, dtype=np.uint8).reshape(len(rows), layout.length)
        ok = layout.matches(u8)
        if ok.all():
            out[:, rows] = layout.decode(buffer, len(rows))
        else:
            rows = rows[ok]
            out[:, rows] = layout.decode(b"".join(messages[i] for i in rows.tolist()), len(rows))
        done[rows] = True
    for i in np.flatnonzero(~done).tolist():
        try:
            out[:, i] = decode_joint_state(messages[i])
        except MalformedMessageError as exc:
            raise MalformedMessageError(exc.reason, i) from None
    return JointArrays(*out)
