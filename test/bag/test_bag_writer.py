"""BagWriter: rosbag2 layout, metadata.yaml, QoS, message layouts shared with `contract`, and
chunks of messages written as single writes write them."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import ros_messages as contract
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from teleop_core.bag import BagWriter, iter_environment, iter_joint_samples, iter_raw, iter_wrench
from teleop_core.errors import BagError, ConfigError
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import (
    JointArrays,
    Payloads,
    encode_joint_arrays,
    encode_wrench_arrays,
    stamps_to_ns,
)

JOINT = "sensor_msgs/msg/JointState"


def _estimate(stamp: float) -> EnvironmentEstimate:
    return EnvironmentEstimate(
        stamp=stamp,
        model="kelvin_voigt",
        parameters={"stiffness": 1200.0, "damping": 4.5},
        contact_position=0.0125,
        in_contact=True,
        uncertainty={"stiffness": 30.0},
    )


def _metadata(bag: Path) -> dict[str, Any]:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert isinstance(info, dict)
    return info


def _topic_meta(info: dict[str, Any], name: str) -> dict[str, Any]:
    topics = info["topics_with_message_count"]
    assert isinstance(topics, list)
    (entry,) = [t for t in topics if t["topic_metadata"]["name"] == name]
    return {"message_count": entry["message_count"], **entry["topic_metadata"]}


def test_rosbag2_directory_with_metadata_counts_and_qos(tmp_path: Path) -> None:
    bag = tmp_path / "run"
    with BagWriter(bag) as w:
        for i in range(7):
            w.write_joint_sample("/slave/state", JointSample(0.1 * i, 0.0, 0.0, 0.0), "slave")
        for i in range(3):
            w.write_environment("/slave/environment", _estimate(1.0 + i))
        w.write_wrench("/slave/sim/environment_force", 2.0, 1.5)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run.mcap"]
    info = _metadata(bag)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run.mcap"]
    assert info["message_count"] == 11
    assert info["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert info["duration"] == {"nanoseconds": 3_000_000_000}
    state = _topic_meta(info, "/slave/state")
    assert (state["message_count"], state["type"]) == (7, JOINT)
    assert state["serialization_format"] == "cdr"
    (qos,) = state["offered_qos_profiles"]
    assert (qos["reliability"], qos["durability"], qos["history"], qos["depth"]) == (
        "best_effort", "volatile", "keep_last", 10,
    )
    env = _topic_meta(info, "/slave/environment")
    (qos,) = env["offered_qos_profiles"]
    assert env["message_count"] == 3
    assert (qos["reliability"], qos["durability"]) == ("reliable", "transient_local")
    assert qos["depth"] == 1
    wrench = _topic_meta(info, "/slave/sim/environment_force")
    assert (wrench["message_count"], wrench["type"]) == (1, "geometry_msgs/msg/WrenchStamped")
    assert str(state["type_description_hash"]).startswith("RIHS01_")


def test_the_mcap_file_follows_the_ros2_profile(tmp_path: Path) -> None:
    """What other MCAP tools check: profile, schema encoding, CDR channels, QoS metadata."""
    with BagWriter(tmp_path / "b") as w:
        w.write_joint_sample("/slave/state", JointSample(1.0, 0.0, 0.0, 0.0), "slave")
    with (tmp_path / "b" / "b.mcap").open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        (schema,) = summary.schemas.values()
        (channel,) = summary.channels.values()
        assert (schema.name, schema.encoding) == (JOINT, "ros2msg")
        assert schema.data.decode().startswith("std_msgs/Header header")
        assert (channel.topic, channel.message_encoding) == ("/slave/state", "cdr")
        assert "reliability: best_effort" in channel.metadata["offered_qos_profiles"]
        ((_, _, message),) = reader.iter_messages()
        assert message.log_time == 1_000_000_000


def test_round_trip_of_samples_estimates_and_wrenches(tmp_path: Path) -> None:
    samples = [
        JointSample(0.5, 0.01, -0.2, 3.5),
        JointSample(0.5002, 0.0101, -0.19, 3.25, echo_stamp=0.2),
        JointSample(0.5004, math.nan, math.inf, -1.0),
    ]
    with BagWriter(tmp_path / "b") as w:
        for s in samples:
            w.write_joint_sample("/master/state", s, "master")
        w.write_environment("/slave/environment", _estimate(4.0))
        w.write_wrench("/master/sim/operator_force", 1.25, -2.5)
    read = list(iter_joint_samples(tmp_path / "b", "/master/state"))
    assert read[:2] == samples[:2]
    assert read[2].stamp == pytest.approx(samples[2].stamp, abs=1e-9)
    assert math.isnan(read[2].position)
    assert math.isnan(read[2].echo_stamp)
    assert (read[2].velocity, read[2].effort) == (math.inf, -1.0)
    (est,) = iter_environment(tmp_path / "b", "/slave/environment")
    assert est.parameters == {"stiffness": 1200.0, "damping": 4.5}
    assert (est.stamp, est.model, est.contact_position, est.in_contact) == (
        4.0, "kelvin_voigt", 0.0125, True,
    )
    assert est.uncertainty["stiffness"] == 30.0
    assert math.isnan(est.uncertainty["damping"])
    assert list(iter_wrench(tmp_path / "b", "/master/sim/operator_force")) == [(1.25, -2.5)]


def test_joint_state_layout_is_the_contract_one(tmp_path: Path) -> None:
    """rclpy reads our bytes as contract.to_joint_state; we read rclpy's bytes back."""
    samples = [JointSample(2.5, 0.03, 0.1, -4.0, echo_stamp=2.2), JointSample(2.6, 0.0, 0.0, 0.0)]
    estimate = _estimate(3.0)
    with BagWriter(tmp_path / "ours") as w:
        for s in samples:
            w.write_joint_sample("/s", s, "slave")
    for (_, _, _, data), s in zip(iter_raw(tmp_path / "ours"), samples, strict=True):
        assert deserialize_message(data, JointState) == contract.to_joint_state(s, "slave")
    with BagWriter(tmp_path / "rclpy") as w:
        w.add_topic("/s", JOINT)
        w.add_topic("/e", JOINT, "environment")
        for s in samples:
            ns = round(s.stamp * 1e9)
            w.write_raw("/s", ns, serialize_message(contract.to_joint_state(s, "slave")))
        w.write_raw("/e", 3_000_000_000, serialize_message(contract.to_environment_msg(estimate)))
    assert list(iter_joint_samples(tmp_path / "rclpy", "/s")) == samples
    (est,) = iter_environment(tmp_path / "rclpy", "/e")
    assert est.parameters == estimate.parameters
    assert est.in_contact


def test_log_time_defaults_to_stamp_and_can_be_given(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.write_joint_sample("/a", JointSample(1.5, 0.0, 0.0, 0.0), "j")
        w.write_joint_sample("/a", JointSample(1.6, 0.0, 0.0, 0.0), "j", log_time_ns=7)
        w.write_wrench("/w", 0.25, 1.0, log_time_ns=9)
    assert [t for _, _, t, _ in iter_raw(tmp_path / "b")] == [7, 9, 1_500_000_000]


def test_raw_bytes_are_stored_verbatim(tmp_path: Path) -> None:
    payload = serialize_message(contract.to_joint_state(JointSample(1.0, 2.0, 3.0, 4.0), "x"))
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/raw", JOINT, "control")
        w.write_raw("/raw", 42, payload)
        w.write_raw("/raw", 43, memoryview(payload))
    assert list(iter_raw(tmp_path / "b", ["/raw"])) == [
        ("/raw", JOINT, 42, payload),
        ("/raw", JOINT, 43, payload),
    ]


def test_existing_path_needs_overwrite(tmp_path: Path) -> None:
    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        w.write_wrench("/w", 1.0, 1.0)
    with pytest.raises(BagError, match="exists"), BagWriter(bag):
        pass
    with BagWriter(bag, overwrite=True) as w:
        w.write_wrench("/w", 2.0, 5.0)
    assert list(iter_wrench(bag, "/w")) == [(2.0, 5.0)]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "readme.txt").write_text("keep me")
    with pytest.raises(BagError, match="not a bag"), BagWriter(other, overwrite=True):
        pass
    assert (other / "readme.txt").read_text() == "keep me"


def test_bad_use_raises_bag_errors(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "b")
    with pytest.raises(BagError, match="not open"):
        w.write_wrench("/w", 0.0, 0.0)
    with w:
        with pytest.raises(BagError, match="not a ROS 2 Jazzy type"):
            w.add_topic("/x", "sensor_msgs/JointState")
        with pytest.raises(ConfigError, match="unknown QoS profile"):
            w.add_topic("/x", JOINT, "fastest")
        with pytest.raises(BagError, match="not added"):
            w.write_raw("/y", 0, b"\x00\x01\x00\x00")
        w.write_wrench("/w", 0.0, 0.0)
        with pytest.raises(BagError, match="already added"):
            w.add_topic("/w", JOINT)
        with pytest.raises(BagError, match=r"geometry_msgs/msg/WrenchStamped, not sensor_msgs"):
            w.write_joint_sample("/w", JointSample(0.0, 0.0, 0.0, 0.0), "j")
        with pytest.raises(BagError, match="finite"):
            w.write_joint_sample("/s", JointSample(math.nan, 0.0, 0.0, 0.0), "j")
        with pytest.raises(BagError, match="finite"):
            w.write_wrench("/w", -1.0, 0.0)


def test_an_exception_inside_the_block_still_finishes_the_bag(tmp_path: Path) -> None:
    bag = tmp_path / "b"

    def record_then_crash() -> None:
        with BagWriter(bag) as w:
            w.write_wrench("/w", 1.0, 3.0)
            raise RuntimeError("recorder crashed")

    with pytest.raises(RuntimeError, match="recorder crashed"):
        record_then_crash()
    assert _metadata(bag)["message_count"] == 1
    assert list(iter_wrench(bag, "/w")) == [(1.0, 3.0)]


def test_write_throughput(tmp_path: Path) -> None:
    """Report JointState write rate (the brief asks >= 50 k/s; reported, not asserted)."""
    n = 50_000
    samples = [JointSample(i * 2e-4, i * 1e-7, 0.05, 1.0) for i in range(n)]
    t0 = time.perf_counter()
    with BagWriter(tmp_path / "fast") as w:
        for s in samples:
            w.write_joint_sample("/slave/device/state", s, "slave")
    rate = n / (time.perf_counter() - t0)
    print(f"\nBagWriter.write_joint_sample: {rate / 1e3:.0f} k msg/s ({n} messages)")
    assert _metadata(tmp_path / "fast")["message_count"] == n


def _columns(n: int, echo_every: int) -> tuple[np.ndarray, list[tuple[str, Payloads]]]:
    """Stamps (ns) and three topics' messages: master, slave with echo on some rows, wrench."""
    rng = np.random.default_rng(7)
    t = np.arange(n) * 2e-4
    nan = np.full(n, math.nan)
    echo = np.where(np.arange(n) % echo_every == 0, t - 0.01, math.nan) if echo_every else nan
    master = JointArrays(t, rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), nan)
    slave = JointArrays(t, rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), echo)
    return stamps_to_ns(t), [
        ("/master/state", encode_joint_arrays(master, "master")),
        ("/slave/state", encode_joint_arrays(slave, "slave")),
        ("/slave/sim/environment_force", encode_wrench_arrays(t, rng.normal(size=n))),
    ]


@pytest.mark.parametrize("echo_every", [0, 1, 3, 4000], ids=["no-echo", "echo", "alternating",
                                                            "runs"])
def test_interleaved_rows_write_the_file_that_single_writes_write(
    tmp_path: Path, echo_every: int
) -> None:
    """Chunks of messages (several MCAP chunks' worth) give the per-message bag byte for byte."""
    ns, columns = _columns(30_000, echo_every)
    types = {"/slave/sim/environment_force": "geometry_msgs/msg/WrenchStamped"}
    for name in ("single", "rows"):
        with BagWriter(tmp_path / name / "bag") as w:
            w.write_joint_sample("/first", JointSample(0.0, 1.0, 2.0, 3.0), "j")
            for topic, _ in columns:
                w.add_topic(topic, types.get(topic, JOINT))
            if name == "single":
                for k, t in enumerate(ns.tolist()):
                    for topic, payloads in columns:
                        w.write_raw(topic, t, payloads.message(k))
            else:
                w.write_interleaved(ns[:1000], [(t, p.part(0, 1000)) for t, p in columns])
                w.write_interleaved(ns[1000:], [(t, p.part(1000)) for t, p in columns])
            w.write_wrench("/last", 9.0, 1.0)
    single = (tmp_path / "single" / "bag" / "bag.mcap").read_bytes()
    assert len(single) > 3 * 2**20  # several chunks
    assert (tmp_path / "rows" / "bag" / "bag.mcap").read_bytes() == single
    assert ((tmp_path / "rows" / "bag" / "metadata.yaml").read_text()
            == (tmp_path / "single" / "bag" / "metadata.yaml").read_text())
    read = list(iter_joint_samples(tmp_path / "rows" / "bag", "/slave/state"))
    assert [contract.to_joint_state(s, "slave") for s in read[:3]] == [
        deserialize_message(columns[1][1].message(k), JointState) for k in range(3)]


def test_interleaved_rows_are_checked(tmp_path: Path) -> None:
    ns, columns = _columns(10, 0)
    with BagWriter(tmp_path / "b") as w:
        with pytest.raises(BagError, match="not added"):
            w.write_interleaved(ns, columns)
        w.add_topic("/master/state", JOINT)
        with pytest.raises(BagError, match="9 messages for 10 log times"):
            w.write_interleaved(ns, [("/master/state", columns[0][1].part(1))])
        with pytest.raises(BagError, match="negative"):
            w.write_interleaved(ns - 1, [columns[0]])
        w.write_interleaved(ns[:0], [("/master/state", columns[0][1].part(0, 0))])
        w.write_interleaved(ns, [columns[0]])
    assert _metadata(tmp_path / "b")["message_count"] == 10


def test_batches_write_the_file_that_single_writes_write(tmp_path: Path) -> None:
    """Batches of mixed topics, sizes and times (a recorder's taps, several MCAP chunks'
    worth) give the per-message bag byte for byte."""
    rng = np.random.default_rng(3)
    topics = ["/a", "/b", "/c"]
    messages = []
    t = 1_000_000_000
    for k in range(40_000):
        t += int(rng.integers(0, 400_000))
        topic = topics[int(rng.integers(0, 3))]
        messages.append((topic, t, bytes(rng.integers(0, 256, int(rng.integers(8, 200)),
                                                      dtype=np.uint8)) + k.to_bytes(4, "little")))
    for name in ("single", "batches"):
        with BagWriter(tmp_path / name / "bag") as w:
            for topic in topics:
                w.add_topic(topic, JOINT)
            if name == "single":
                for message in messages:
                    w.write_raw(*message)
            else:
                w.write_many([])
                for a in range(0, len(messages), 257):
                    w.write_many(messages[a:a + 257])
    single = (tmp_path / "single" / "bag" / "bag.mcap").read_bytes()
    assert len(single) > 3 * 2**20  # several chunks
    assert (tmp_path / "batches" / "bag" / "bag.mcap").read_bytes() == single
    assert ((tmp_path / "batches" / "bag" / "metadata.yaml").read_text()
            == (tmp_path / "single" / "bag" / "metadata.yaml").read_text())


def test_batches_are_checked(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/a", JOINT)
        with pytest.raises(BagError, match="not added"):
            w.write_many([("/a", 1, b"x"), ("/b", 2, b"y")])
        with pytest.raises(BagError, match="negative"):
            w.write_many([("/a", -1, b"x")])
