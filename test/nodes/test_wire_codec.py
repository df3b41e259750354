"""The wire codec (`teleop_core.wire`) equals the reference messages + rclpy serialization, and
its array path (numpy chunks) equals its scalar path."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from ros_messages import from_joint_state, to_joint_state
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from teleop_core.samples import JointSample
from teleop_core.wire import (
    JointArrays,
    MalformedMessageError,
    decode_joint_arrays,
    decode_joint_state,
    decode_or_nan,
    decode_wrench,
    encode_clock,
    encode_joint_arrays,
    encode_joint_state,
    encode_wrench,
    encode_wrench_arrays,
    fields_to_stamp,
    ns_to_stamp,
    ns_to_stamps,
    stamp_fields,
    stamp_to_ns,
    stamps_to_ns,
)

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


@pytest.mark.parametrize("stamp", [0.0, 3.25, 1_797_599_412.561558])
def test_clock_encode_equals_rclpy(stamp: float) -> None:
    ref = Clock()
    ref.clock.sec, ref.clock.nanosec = stamp_fields(stamp)
    assert encode_clock(stamp) == serialize_message(ref)


def test_environment_codec_equals_rclpy() -> None:
    """rclpy reads our environment bytes as the reference message; we read rclpy's bytes.

    Bytes are compared through deserialization: rclpy leaves its alignment padding
    uninitialised."""
    from ros_messages import to_environment_msg
    from teleop_core.samples import EnvironmentEstimate
    from teleop_core.wire import decode_environment, encode_environment

    estimate = EnvironmentEstimate(12.5, "spring_damper", {"stiffness": 900.0, "damping": 4.5},
                                   0.0101, True, {"stiffness": 3.0})
    message = to_environment_msg(estimate)
    reference = serialize_message(message)
    ours = deserialize_message(encode_environment(estimate), JointState)
    assert (ours.header, ours.name) == (message.header, message.name)
    assert ours.position.tobytes() == message.position.tobytes()  # NaN sigma included
    assert (len(ours.velocity), len(ours.effort)) == (0, 0)
    back = decode_environment(reference)
    assert back.parameters == estimate.parameters
    assert (back.stamp, back.contact_position, back.in_contact) == (12.5, 0.0101, True)


# --- the array path (numpy chunks for bags) equals the scalar path --------------------------

rows = st.lists(st.tuples(stamps, values, values, values, st.one_of(stamps, st.just(math.nan))),
                min_size=0, max_size=40)


def _arrays(samples: list[tuple[float, float, float, float, float]]) -> JointArrays:
    columns = np.array(samples, dtype=np.float64).reshape(-1, 5).T
    return JointArrays(*columns)


@settings(deadline=None)
@given(rows, joints)
def test_array_encode_equals_scalar_encode_byte_for_byte(
    samples: list[tuple[float, float, float, float, float]], joint: str
) -> None:
    payloads = encode_joint_arrays(_arrays(samples), joint)
    assert payloads.tolist() == [encode_joint_state(JointSample(*s), joint) for s in samples]
    assert payloads.count == len(samples)
    assert [payloads.message(i) for i in range(len(samples))] == payloads.tolist()
    tail = payloads.part(len(samples) // 2)
    assert tail.tolist() == payloads.tolist()[len(samples) // 2:]


@settings(deadline=None)
@given(st.lists(st.tuples(stamps, values), max_size=40), joints)
def test_wrench_array_encode_equals_scalar_encode(
    samples: list[tuple[float, float]], frame: str
) -> None:
    t = np.array([s for s, _ in samples], dtype=np.float64)
    f = np.array([x for _, x in samples], dtype=np.float64)
    assert encode_wrench_arrays(t, f, frame).tolist() == [
        encode_wrench(s, x, frame) for s, x in samples]


def _same_rows(got: JointArrays, want: list[JointSample]) -> bool:
    expected = np.array([tuple(s) for s in want], dtype=np.float64).reshape(-1, 5).T
    return bool(np.array_equal(np.vstack(got).reshape(5, -1), expected, equal_nan=True))


@settings(deadline=None)
@given(rows, joints, st.integers(min_value=0, max_value=4))
def test_array_decode_equals_scalar_decode(
    samples: list[tuple[float, float, float, float, float]], joint: str, foreign: int
) -> None:
    """Our bytes, other joints and layouts, rclpy's bytes (uninitialised padding) and big
    endian messages mixed in one chunk: each row is what decode_joint_state reads."""
    messages = [encode_joint_state(JointSample(*s), joint) for s in samples]
    others = [
        serialize_message(JointState(name=["a", "b"], position=[1.0, 2.0], velocity=[3.0],
                                     effort=[])),
        serialize_message(to_joint_state(JointSample(1.5, 0.25, -0.5, 2.0, 1.25), joint)),
        _big_endian(JointSample(3.0, 0.5, 0.75, -1.0, 2.5), joint),
        encode_joint_state(JointSample(2.0, 1.0, 2.0, 3.0), joint + "x"),
    ]
    for i, other in enumerate(others[:foreign]):
        messages.insert(min(2 * i, len(messages)), other)
    assert _same_rows(decode_joint_arrays(messages), [decode_joint_state(m) for m in messages])


@functools.cache
def _big_endian(sample: JointSample, joint: str) -> bytes:
    """`sample` as a big-endian CDR JointState (as other machines may record it)."""
    from teleop_core.bag.writer import TYPESTORE

    t = TYPESTORE.types
    sec, nanosec = divmod(round(sample.stamp * 1e9), 10**9)
    msg = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=joint),
        name=[joint, "echo_stamp"], position=np.array([sample.position, sample.echo_stamp]),
        velocity=np.array([sample.velocity, 0.0]), effort=np.array([sample.effort, 0.0]))
    return bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=False))


def test_big_endian_messages_decode_on_both_paths() -> None:
    sample = JointSample(3.0, 0.5, 0.75, -1.0, 2.5)
    data = _big_endian(sample, "slave")
    assert decode_joint_state(data) == sample
    assert _same_rows(decode_joint_arrays([data, data]), [sample, sample])


def test_array_decode_names_the_first_malformed_message() -> None:
    good = encode_joint_state(JointSample(1.0, 2.0, 3.0, 4.0), "slave")
    with pytest.raises(MalformedMessageError, match="JointState") as err:
        decode_joint_arrays([good, good, good[:30], b""])
    assert err.value.index == 2
    with pytest.raises(MalformedMessageError) as err:
        decode_joint_arrays([b"\x00\x01\x00\x00" + b"\xff" * 20, good])
    assert err.value.index == 0
    empty = decode_joint_arrays([])
    assert all(len(c) == 0 for c in empty)


def test_array_stamps_are_the_scalar_stamps() -> None:
    """`stamps_to_ns` / `ns_to_stamps` round and convert as `stamp_to_ns` / `ns_to_stamp`."""
    rng = np.random.default_rng(5)
    seconds = np.concatenate([rng.uniform(0.0, 2.0e9, 500), rng.uniform(0.0, 10.0, 500),
                              np.arange(500) * 2e-4, [0.0, 0.5e-9, 1.5e-9, 2.5e-9]])
    ns = stamps_to_ns(seconds)
    assert ns.tolist() == [stamp_to_ns(s) for s in seconds.tolist()]
    assert ns_to_stamps(ns).tolist() == [ns_to_stamp(n) for n in ns.tolist()]
    fields = [stamp_fields(s) for s in seconds.tolist()]
    assert [fields_to_stamp(*f) for f in fields] == ns_to_stamps(ns).tolist()
    with pytest.raises(ValueError, match="finite"):
        stamps_to_ns([0.0, math.nan])
