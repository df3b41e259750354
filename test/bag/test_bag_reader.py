"""Bag readers: our bags, other tools' MCAP files, sqlite3 bags, damage and streaming."""

from __future__ import annotations

import itertools
import math
import shutil
import time
import tracemalloc
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from teleop_core.bag import (
    BagWriter,
    bag_info,
    iter_environment,
    iter_joint_samples,
    iter_messages,
    iter_raw,
    iter_wrench,
)
from teleop_core.bag.writer import TYPESTORE
from teleop_core.errors import BagError
from teleop_core.samples import EnvironmentEstimate, JointSample

JOINT = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
PULSE = "teleop_test/msg/Pulse"
PULSE_DEF = "float64 level\nstring label\n"


def _sample(i: int) -> JointSample:
    return JointSample(stamp=i / 1000, position=1e-6 * i, velocity=0.5, effort=-0.25 * i)


def _joint_state_cdr(sample: JointSample, *, empty: bool = False) -> bytes:
    ns = round(sample.stamp * 1e9)
    t = TYPESTORE.types
    arr = np.empty(0) if empty else None
    msg = t[JOINT](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
            frame_id="j",
        ),
        name=[] if empty else ["j"],
        position=arr if arr is not None else np.array([sample.position]),
        velocity=arr if arr is not None else np.array([sample.velocity]),
        effort=arr if arr is not None else np.array([sample.effort]),
    )
    return bytes(TYPESTORE.serialize_cdr(msg, JOINT))


def _write_foreign_mcap(path: Path, profile: str, n: int) -> None:
    """A plain .mcap as other tools write it: ros2msg schemas, CDR, zstd chunks, no metadata."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(PULSE_DEF, PULSE))
    with path.open("wb") as fh:
        w = McapWriter(fh)
        w.start(profile=profile, library="some-other-tool")
        ids = {}
        for topic, msgtype in (("/joints", JOINT), ("/pulse", PULSE), ("/force", WRENCH)):
            msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
            schema = w.register_schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            ids[topic] = w.register_channel(
                topic, "cdr", schema, metadata={"offered_qos_profiles": ""}
            )
        pulse = store.types[PULSE]
        for i in range(n):
            t = 1_000_000 * i
            w.add_message(ids["/joints"], log_time=t, data=_joint_state_cdr(_sample(i)),
                          publish_time=t)
            if i % 10 == 0:
                data = bytes(store.serialize_cdr(pulse(level=0.5 * i, label=f"p{i}"), PULSE))
                w.add_message(ids["/pulse"], log_time=t, data=data, publish_time=t)
        w.finish()  # type: ignore[no-untyped-call]


@pytest.fixture
def ours(tmp_path: Path) -> Path:
    bag = tmp_path / "ours"
    with BagWriter(bag) as w:
        for i in range(2000):
            w.write_joint_sample("/slave/state", _sample(i), "slave")
        w.write_environment(
            "/slave/environment",
            EnvironmentEstimate(0.5, "kv", {"stiffness": 900.0, "damping": 3.0}, 0.01, True),
        )
        w.write_wrench("/slave/sim/environment_force", 0.75, 2.0)
    return bag


@pytest.mark.parametrize("profile", ["ros2", ""], ids=["indexed", "sequential"])
def test_plain_mcap_of_another_tool_is_read(tmp_path: Path, profile: str) -> None:
    """Profile ros2 goes through rosbags' index; another profile through the mcap stream."""
    path = tmp_path / "other.mcap"
    _write_foreign_mcap(path, profile, 300)
    assert list(iter_joint_samples(path, "/joints")) == [_sample(i) for i in range(300)]
    pulses = [(t, m) for _, t, m in iter_messages(path, "/pulse")]
    assert [t for t, _ in pulses] == [1_000_000 * i for i in range(0, 300, 10)]
    assert [(m.level, m.label) for _, m in pulses[:2]] == [(0.0, "p0"), (5.0, "p10")]  # type: ignore[attr-defined]
    info = bag_info(path)
    assert {t.name: (t.msgtype, t.count) for t in info.topics} == {
        "/joints": (JOINT, 300), "/pulse": (PULSE, 30), "/force": (WRENCH, 0),
    }
    assert (info.storage, info.start_ns, info.end_ns) == ("mcap", 0, 299_000_000)
    assert info.duration_s == pytest.approx(0.299)


BEAT = "teleop_test/msg/Beat"
BEAT_IDL = """
module teleop_test {
  module msg {
    struct Beat {
      double level;
      string label;
    };
  };
};
"""


def test_types_defined_only_by_the_bag_idl_schema(tmp_path: Path) -> None:
    """A type outside the Jazzy store whose ros2idl schema is stored in the file is decoded."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_idl(BEAT_IDL))
    path = tmp_path / "idl.mcap"
    with path.open("wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2", library="some-other-tool")
        schema = w.register_schema(
            name=BEAT, encoding="ros2idl", data=f"{'=' * 80}\nIDL: {BEAT}\n{BEAT_IDL}".encode()
        )
        channel = w.register_channel("/beat", "cdr", schema)
        data = bytes(store.serialize_cdr(store.types[BEAT](level=1.5, label="x"), BEAT))
        w.add_message(channel, log_time=5, data=data, publish_time=5)
        w.finish()  # type: ignore[no-untyped-call]
    ((topic, t, msg),) = iter_messages(path)
    assert (topic, t, msg.level, msg.label) == ("/beat", 5, 1.5, "x")  # type: ignore[attr-defined]


def test_metadata_counts_match_what_was_written_and_read(ours: Path) -> None:
    meta = yaml.safe_load((ours / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counted = {t["topic_metadata"]["name"]: t["message_count"]
               for t in meta["topics_with_message_count"]}
    info = bag_info(ours)
    assert counted == {t.name: t.count for t in info.topics} == {
        "/slave/state": 2000, "/slave/environment": 1, "/slave/sim/environment_force": 1,
    }
    assert meta["message_count"] == info.message_count == 2002
    read: dict[str, int] = {}
    for topic, _, _, _ in iter_raw(ours):
        read[topic] = read.get(topic, 0) + 1
    assert read == counted
    assert (info.start_ns, info.end_ns) == (0, 1_999_000_000)
    assert info.files == ("ours.mcap",)
    assert info.storage == "mcap"
    text = info.format()
    assert "Storage id:        mcap" in text
    assert "Messages:          2002" in text
    assert "Duration:          1.999000000 s" in text
    assert "Topic: /slave/state" in text
    assert "| Count: 2000" in text
    assert "Type: geometry_msgs/msg/WrenchStamped" in text


def test_log_time_order_over_topics(ours: Path) -> None:
    times = [t for _, _, t, _ in iter_raw(ours)]
    assert times == sorted(times)
    (estimate,) = iter_environment(ours, "/slave/environment")
    assert estimate.parameters["stiffness"] == 900.0
    assert list(iter_wrench(ours, "/slave/sim/environment_force")) == [(0.75, 2.0)]


def test_directory_without_metadata_and_sqlite3_bags(tmp_path: Path, ours: Path) -> None:
    killed = tmp_path / "killed"
    shutil.copytree(ours, killed)
    (killed / "metadata.yaml").unlink()
    assert list(iter_joint_samples(killed, "/slave/state"))[-1] == _sample(1999)
    sqlite = tmp_path / "sqlite"
    with Writer(sqlite, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/s", JOINT, typestore=TYPESTORE)
        for i in range(50):
            w.write(conn, round(_sample(i).stamp * 1e9), _joint_state_cdr(_sample(i)))
    assert list(iter_joint_samples(sqlite, "/s")) == [_sample(i) for i in range(50)]
    (db3,) = sqlite.glob("*.db3")
    assert list(iter_joint_samples(db3, "/s"))[-1] == _sample(49)
    assert bag_info(sqlite).storage == "sqlite3"
    assert bag_info(sqlite).topics[0].count == 50


def test_nan_is_data_and_empty_arrays_give_nan(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/s", JOINT)
        w.write_joint_sample("/s", JointSample(1.0, math.nan, 0.0, math.nan), "j")
        w.write_raw("/s", 2_000_000_000, _joint_state_cdr(_sample(2000), empty=True))
    nan_sample, empty = iter_joint_samples(tmp_path / "b", "/s")
    assert math.isnan(nan_sample.position)
    assert nan_sample.velocity == 0.0
    assert empty.stamp == 2.0
    assert all(map(math.isnan, (empty.position, empty.velocity, empty.effort, empty.echo_stamp)))


@pytest.mark.parametrize("profile", ["ros2", ""], ids=["indexed", "sequential"])
def test_absent_topic_and_wrong_type(tmp_path: Path, profile: str) -> None:
    path = tmp_path / "other.mcap"
    _write_foreign_mcap(path, profile, 20)
    with pytest.raises(BagError, match=r"/nope not in bag .*topics present: /force \(geometry"):
        list(iter_joint_samples(path, "/nope"))
    with pytest.raises(BagError, match=r"'/force' .*has type geometry_msgs/msg/WrenchStamped, "
                       r"expected sensor_msgs/msg/JointState"):
        list(iter_joint_samples(path, "/force"))
    with pytest.raises(BagError, match=r"'/joints' .*has type sensor_msgs/msg/JointState, "
                       r"expected geometry_msgs/msg/WrenchStamped"):
        list(iter_wrench(path, "/joints"))
    with pytest.raises(BagError, match="not in bag"):
        list(iter_raw(path, ["/joints", "/absent"]))


def test_missing_path_and_things_that_are_not_bags(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        bag_info(tmp_path / "missing")
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "data.csv").write_text("t,q\n")
    with pytest.raises(BagError, match="not a bag"):
        list(iter_joint_samples(tmp_path / "plain", "/s"))
    with pytest.raises(BagError, match="not a bag"):
        bag_info(tmp_path / "plain" / "data.csv")
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(BagError, match="not a bag: not an MCAP file"):
        bag_info(fake)


def test_truncated_file_stops_with_where_and_how_many(tmp_path: Path) -> None:
    bag = tmp_path / "cut"
    n = 20_000
    with BagWriter(bag) as w:
        for i in range(n):
            w.write_joint_sample("/s", _sample(i), "j")
    mcap = bag / "cut.mcap"
    size = mcap.stat().st_size
    with mcap.open("r+b") as fh:
        fh.truncate(size // 2)
    got: list[JointSample] = []
    with pytest.raises(BagError, match=r"truncated or corrupt: cut.mcap breaks after byte \d+ "
                       rf"of {size // 2} \(unexpected end of file\)") as err:
        got.extend(iter_joint_samples(bag, "/s"))
    assert 0 < len(got) < n
    assert got == [_sample(i) for i in range(len(got))]
    assert f"; {len(got)} messages of the requested topics were read before" in str(err.value)
    with pytest.raises(BagError, match=rf"truncated or corrupt.*; {len(got)} messages were read"):
        bag_info(bag)
    single = tmp_path / "single.mcap"
    shutil.copy(mcap, single)
    with pytest.raises(BagError, match="truncated"):
        list(iter_raw(single))


def test_corrupt_payload_is_a_bag_error(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/s", JOINT)
        w.write_raw("/s", 1, _joint_state_cdr(_sample(1)))
        w.write_raw("/s", 2, b"\x00\x01\x00\x00\xff\xff")
    got: list[JointSample] = []
    with pytest.raises(BagError, match=r"message 2 .*does not decode as sensor_msgs/msg/JointSt"):
        got.extend(iter_joint_samples(tmp_path / "b", "/s"))
    assert got == [_sample(1)]


def test_bad_environment_vector_is_a_bag_error(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.write_joint_sample("/e", _sample(3), "j")
    with pytest.raises(BagError, match="is not an environment estimate"):
        list(iter_environment(tmp_path / "b", "/e"))


N_BIG = 200_000


@pytest.fixture(scope="module")
def big_bag(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    bag = tmp_path_factory.mktemp("big") / "big"
    payload = _joint_state_cdr(_sample(1))
    with BagWriter(bag) as w:
        w.add_topic("/s", JOINT)
        for i in range(N_BIG):
            w.write_raw("/s", 200_000 * i, payload)
    yield bag
    shutil.rmtree(bag)


def test_streaming_a_200k_message_bag_in_constant_memory(big_bag: Path) -> None:
    file_size = (big_bag / "big.mcap").stat().st_size
    tracemalloc.start()
    try:
        count = 0
        last = -1
        for _, _, t, _ in iter_raw(big_bag, "/s"):
            count += 1
            last = t
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert (count, last) == (N_BIG, 200_000 * (N_BIG - 1))
    print(f"\nstreaming {N_BIG} messages ({file_size / 1e6:.1f} MB): peak {peak / 1e6:.1f} MB")
    assert peak < file_size / 3


def test_read_throughput(big_bag: Path) -> None:
    """Report read rates (not asserted)."""
    t0 = time.perf_counter()
    n_raw = sum(1 for _ in iter_raw(big_bag, "/s"))
    raw_rate = n_raw / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    samples = list(itertools.islice(iter_joint_samples(big_bag, "/s"), 50_000))
    sample_rate = len(samples) / (time.perf_counter() - t0)
    print(f"\niter_raw: {raw_rate / 1e3:.0f} k msg/s; iter_joint_samples: "
          f"{sample_rate / 1e3:.0f} k msg/s")
    assert samples[-1] == _sample(1)
