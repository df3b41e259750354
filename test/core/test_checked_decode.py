"""`decode_checked`: the input layout check, and its fast path for repeated layouts."""

from __future__ import annotations

import math
import struct

import pytest
from teleop_core.samples import JointSample
from teleop_core.wire import checked, encode_joint_state
from teleop_core.wire.checked import decode_checked
from teleop_core.wire.layouts import MalformedMessageError, joint_template

SAMPLES = [
    JointSample(12.345678901, 0.01, -0.2, 3.5),
    JointSample(12.346678901, -0.02, 0.1, -1.0, 12.0456),  # with an echoed stamp
]


def _slow(data: bytes, joint: str | None = None) -> JointSample:
    """decode_checked with nothing accepted before (the full parse)."""
    checked._ACCEPTED.clear()
    return decode_checked(data, joint)


@pytest.mark.parametrize("sample", SAMPLES)
def test_repeated_layout_decodes_as_the_full_parse(sample: JointSample) -> None:
    data = encode_joint_state(sample, "slave")
    first = _slow(data)
    again = decode_checked(data)  # now through the accepted template
    assert again == first or (math.isnan(first.echo_stamp) and again[:4] == first[:4])
    assert again.stamp == pytest.approx(sample.stamp, abs=1e-9)
    assert again[1:4] == sample[1:4]


def test_template_match_needs_every_constant_byte() -> None:
    template = joint_template("slave", False)
    data = encode_joint_state(SAMPLES[0], "slave")
    assert template.match(data) is not None
    assert template.match(data + b"\x00") is None
    velocity = next(o for name, _, o in template.fields if name == "velocity")
    recounted = bytearray(data)
    recounted[velocity - 8] = 2  # the `velocity` count (then 4 bytes of padding)
    assert template.match(bytes(recounted)) is None


def test_accepted_layout_still_checks_the_joint_and_the_stamp() -> None:
    data = encode_joint_state(SAMPLES[0], "slave")
    _slow(data, "slave")
    with pytest.raises(MalformedMessageError, match="joint 'slave', expected 'slafe'"):
        decode_checked(data, "slafe")
    # The same length and layout with another joint name is parsed (and checked) in full.
    other = encode_joint_state(SAMPLES[0], "slafe")
    assert len(other) == len(data)
    with pytest.raises(MalformedMessageError, match="joint 'slafe'"):
        decode_checked(other, "slave")
    offset = next(o for name, _, o in joint_template("slave", False).fields if name == "nanosec")
    bad = bytearray(data)
    struct.pack_into("<I", bad, offset, 1_000_000_000)
    with pytest.raises(MalformedMessageError, match="nanosec"):
        decode_checked(bytes(bad), "slave")


def test_foreign_padding_takes_the_full_parse() -> None:
    """rclpy leaves padding uninitialised: such bytes do not match, and are still accepted."""
    data = bytearray(encode_joint_state(SAMPLES[0], "slave"))
    _slow(bytes(data))
    template = joint_template("slave", False)
    velocity = next(o for name, _, o in template.fields if name == "velocity")
    data[velocity - 1] = 0xAB  # the padding between the count and the float64 array
    assert template.match(bytes(data)) is None
    assert decode_checked(bytes(data))[1:4] == SAMPLES[0][1:4]
