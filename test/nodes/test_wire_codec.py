"""The serialized fast path of the nodes equals contract's conversion + rclpy serialization."""

from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import WrenchStamped
from hypothesis import given
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from teleop_core.contract import from_joint_state, to_joint_state
from teleop_core.node_runtime import (
    decode_joint_state,
    decode_or_nan,
    decode_wrench,
    encode_joint_state,
    encode_wrench,
)
from teleop_core.samples import JointSample

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
values = st.one_of(finite, st.just(math.nan))
stamps = st.floats(min_value=0.0, max_value=2.0e9, allow_nan=False)
"""builtin_interfaces/Time holds int32 seconds."""
joints = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_/é", max_size=12)


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _same_msg(a: JointState, b: JointState) -> bool:
    return (a.header == b.header and list(a.name) == list(b.name) and all(
        len(getattr(a, f)) == len(getattr(b, f))
        and all(_same(x, y) for x, y in zip(getattr(a, f), getattr(b, f), strict=True))
        for f in ("position", "velocity", "effort")))


@given(stamps, values, values, values, st.one_of(stamps, st.just(math.nan)), joints)
def test_encode_equals_contract_then_rclpy(
    stamp: float, q: float, v: float, f: float, echo: float, joint: str
) -> None:
    sample = JointSample(stamp, q, v, f, echo)
    decoded = deserialize_message(encode_joint_state(sample, joint), JointState)
    assert _same_msg(decoded, to_joint_state(sample, joint))


@given(stamps, values, values, values, st.one_of(stamps, st.just(math.nan)), joints)
def test_decode_equals_rclpy_then_contract(
    stamp: float, q: float, v: float, f: float, echo: float, joint: str
) -> None:
    msg = to_joint_state(JointSample(stamp, q, v, f, echo), joint)
    got, want = decode_joint_state(serialize_message(msg)), from_joint_state(msg)
    assert all(_same(a, b) for a, b in zip(got, want, strict=True))


def test_decode_foreign_layouts() -> None:
    empty = JointState()
    assert all(math.isnan(x) for x in decode_joint_state(serialize_message(empty))[1:])
    many = JointState(name=["a", "b", "c"], position=[1.0, 2.0, 3.0], velocity=[4.0],
                      effort=[])
    sample = decode_joint_state(serialize_message(many))
    assert (sample.position, sample.velocity) == (1.0, 4.0)
    assert math.isnan(sample.effort)
    assert math.isnan(sample.echo_stamp)


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x01\x00\x00\x00" + bytes(40),
                                  b"\x00\x01\x00\x00" + b"\xff" * 20])
def test_malformed_bytes(data: bytes) -> None:
    with pytest.raises(ValueError, match=r"JointState|CDR"):
        decode_joint_state(data)
    assert not decode_or_nan(data).is_finite()


def test_wrench_round_trip() -> None:
    msg = deserialize_message(encode_wrench(12.25, -3.5, "slave"), WrenchStamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 250_000_000)
    assert msg.header.frame_id == "slave"
    assert (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.torque.z) == (-3.5, 0.0, 0.0)
    ref = WrenchStamped()
    ref.header.frame_id = "master"
    ref.header.stamp.sec, ref.header.stamp.nanosec = 7, 5
    ref.wrench.force.x = 2.0
    assert decode_wrench(serialize_message(ref)) == (7.000000005, 2.0)
