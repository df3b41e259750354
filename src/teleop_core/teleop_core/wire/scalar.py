"""The scalar path: one message at a time, for the nodes (publish/take raw CDR bytes) and the
bag writer's and reader's typed helpers. Layouts: `teleop_core.wire.layouts`."""

from __future__ import annotations

import math
import struct

from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire.layouts import (
    LE_HEADER,
    MalformedMessageError,
    echo_offset,
    environment_template,
    joint_template,
    parse_joint_state,
    parse_wrench,
    wrench_template,
)
from teleop_core.wire.stamps import fields_to_stamp, stamp_fields

_isfinite = math.isfinite
_NAN = math.nan
_F64 = {"<": struct.Struct("<d"), ">": struct.Struct(">d")}


def encode_joint_state(sample: JointSample, joint: str) -> bytes:
    """CDR of the one-joint JointState of `sample` (a finite echo_stamp: second entry)."""
    stamp, position, velocity, effort, echo = sample
    sec, nanosec = stamp_fields(stamp)
    if _isfinite(echo):
        return joint_template(joint, True).pack(sec, nanosec, position, echo, velocity, effort)
    return joint_template(joint, False).pack(sec, nanosec, position, velocity, effort)


def decode_joint_state(data: bytes) -> JointSample:
    """The JointSample of serialized JointState bytes: the first joint's position, velocity,
    effort (NaN for an empty array), the ``echo_stamp`` entry's position (else NaN).

    Raises MalformedMessageError (a ValueError) for bytes that are not a JointState.
    """
    view = parse_joint_state(data)
    f64 = _F64[view.order]
    (p, _), (v, _), (e, _) = view.arrays
    echo = echo_offset(view)
    return JointSample(
        fields_to_stamp(view.sec, view.nanosec),
        f64.unpack_from(data, p)[0] if p >= 0 else _NAN,
        f64.unpack_from(data, v)[0] if v >= 0 else _NAN,
        f64.unpack_from(data, e)[0] if e >= 0 else _NAN,
        f64.unpack_from(data, echo)[0] if echo >= 0 else _NAN,
    )


_MALFORMED = JointSample(_NAN, _NAN, _NAN, _NAN)


def decode_or_nan(data: bytes) -> JointSample:
    """`decode_joint_state`, with malformed bytes as an all-NaN sample (dropped as non-finite)."""
    try:
        return decode_joint_state(data)
    except MalformedMessageError:
        return _MALFORMED


_CLOCK = struct.Struct("<4siI")


def encode_clock(stamp: float) -> bytes:
    """CDR of a rosgraph_msgs/Clock at `stamp` (s)."""
    sec, nanosec = stamp_fields(stamp)
    return _CLOCK.pack(LE_HEADER, sec, nanosec)


def encode_wrench(stamp: float, force_x: float, frame: str = "") -> bytes:
    """CDR of a geometry_msgs/WrenchStamped with only force.x set (N)."""
    sec, nanosec = stamp_fields(stamp)
    return wrench_template(frame).pack(sec, nanosec, force_x)


def decode_wrench(data: bytes) -> tuple[float, float]:
    """(stamp s, force.x N) of serialized geometry_msgs/WrenchStamped bytes
    (MalformedMessageError)."""
    order, sec, nanosec, offset = parse_wrench(data)
    return fields_to_stamp(sec, nanosec), _F64[order].unpack_from(data, offset)[0]


def encode_environment(estimate: EnvironmentEstimate) -> bytes:
    """CDR of the `/slave/environment` JointState: the named vector of `EnvironmentEstimate`
    in `name`/`position`, `velocity` and `effort` empty."""
    sec, nanosec = stamp_fields(estimate.stamp)
    return environment_template(tuple(estimate.names())).pack(sec, nanosec, *estimate.values())


def decode_environment(data: bytes) -> EnvironmentEstimate:
    """The EnvironmentEstimate of serialized `/slave/environment` bytes.

    MalformedMessageError for bytes that are not a JointState; ValueError (from
    `EnvironmentEstimate.from_named`) for a JointState that is not an environment vector.
    """
    view = parse_joint_state(data)
    offset, count = view.arrays[0]
    values = struct.unpack_from(f"{view.order}{count}d", data, offset) if count else ()
    return EnvironmentEstimate.from_named(
        fields_to_stamp(view.sec, view.nanosec), view.names, list(values)
    )
