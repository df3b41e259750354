"""Decoding an input stream with its layout checked (docs/nodes.md, "Input checks").

What a node takes from the network must have exactly the layout the project writes
(`encode_joint_state`): `name` is ``[joint]`` or ``[joint, "echo_stamp"]``, each of
`position`, `velocity`, `effort` has one value per name, and `header.stamp.nanosec` is below
one second. Anything else (1000-element arrays, empty arrays, foreign joint names, a stamp
field that does not denote a time) is a `MalformedMessageError` naming the reason; the node
counts it as a `layout` drop and never reads a value out of it.

A message byte for byte in the layout of the last one accepted at its length (the same
names, counts and zero padding: `Template.match`) is read without parsing it again: one
struct unpack instead of ~30 Python operations, for every 1 kHz input of the controllers.
"""

from __future__ import annotations

import math
import struct

from teleop_core.samples import ECHO_NAME, JointSample
from teleop_core.wire.layouts import (
    MalformedMessageError,
    Template,
    joint_template,
    parse_joint_state,
)
from teleop_core.wire.stamps import fields_to_stamp

_F64 = {"<": struct.Struct("<d"), ">": struct.Struct(">d")}
_NS_PER_S = 1_000_000_000
_NAN = math.nan
_ACCEPTED: dict[int, tuple[Template, str, bool]] = {}
"""Message length → (template, joint, echo) of the last message of our layout accepted with
that length (one entry per length: bounded by the few layouts a process sees)."""


def decode_checked(data: bytes, joint: str | None = None) -> JointSample:
    """The JointSample of one message of our layout; `joint`: the name it must carry (None:
    any one non-empty name). MalformedMessageError when the layout differs."""
    accepted = _ACCEPTED.get(len(data))
    if accepted is not None and (joint is None or accepted[1] == joint):
        values = accepted[0].match(data)
        if values is not None and values[1] < _NS_PER_S:
            if accepted[2]:
                sec, nanosec, position, echo, velocity, effort = values
            else:
                (sec, nanosec, position, velocity, effort), echo = values, _NAN
            return JointSample(fields_to_stamp(int(sec), int(nanosec)), position, velocity,
                               effort, echo)
    view = parse_joint_state(data)
    names = view.names
    n = len(names)
    if n == 0 or n > 2 or (n == 2 and names[1] != ECHO_NAME) or not names[0] \
            or names[0] == ECHO_NAME:
        raise MalformedMessageError(f"names {names[:4]!r}: expected [joint] or "
                                    f"[joint, {ECHO_NAME!r}]")
    if joint is not None and names[0] != joint:
        raise MalformedMessageError(f"joint {names[0]!r}, expected {joint!r}")
    (p, np_), (v, nv), (e, ne) = view.arrays
    if not np_ == nv == ne == n:
        raise MalformedMessageError(f"arrays of {np_}, {nv}, {ne} values for {n} names")
    if view.nanosec >= _NS_PER_S:
        raise MalformedMessageError(f"stamp nanosec {view.nanosec} is not below one second")
    f64 = _F64[view.order]
    if view.order == "<":
        _ACCEPTED[len(data)] = (joint_template(names[0], n == 2), names[0], n == 2)
    return JointSample(
        fields_to_stamp(view.sec, view.nanosec),
        f64.unpack_from(data, p)[0],
        f64.unpack_from(data, v)[0],
        f64.unpack_from(data, e)[0],
        f64.unpack_from(data, p + 8)[0] if n == 2 else math.nan,
    )
