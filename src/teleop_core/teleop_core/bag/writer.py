"""Write rosbag2 bags (metadata.yaml + one .mcap file) without a ROS runtime.

The result is what ``ros2 bag record -s mcap`` writes on Jazzy (rosbag2 metadata version 9,
CDR payloads, ``ros2msg`` schemas, offered QoS per topic), so ``ros2 bag info`` and
``ros2 bag play`` accept it. Payloads are the wire codec's CDR bytes (`teleop_core.wire`, the
bytes the nodes publish): the typed helpers encode one message at a time (position m, velocity
m/s, effort N, stamps s), `write_interleaved` writes numpy chunks of the codec's array path.
The ROS 2 Jazzy typestore of rosbags provides the schemas and type hashes of the topics.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Literal, Self

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import (
    Connection,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from teleop_core.bag.bulk import append_messages, append_rows, flush
from teleop_core.errors import BagError, ConfigError
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import (
    ENVIRONMENT_FRAME,
    JOINT_STATE,
    WRENCH_STAMPED,
    Payloads,
    encode_environment,
    encode_joint_state,
    encode_wrench,
)
from teleop_core.wire import stamp_to_ns as _stamp_to_ns

__all__ = [
    "CONTROL_QOS_PROFILE",
    "ENVIRONMENT_FRAME",
    "ENVIRONMENT_QOS_PROFILE",
    "EVENT_QOS_PROFILE",
    "JOINT_STATE",
    "QOS_PROFILES",
    "TYPESTORE",
    "WRENCH_STAMPED",
    "BagWriter",
    "stamp_to_ns",
]

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""The message types bags are written with (ROS 2 Jazzy common interfaces)."""

_INFINITE = QosTime(9223372036, 854775807)
"""RMW_DURATION_INFINITE as ``ros2 bag record`` stores it."""


def _profile(reliability: QosReliability, durability: QosDurability, depth: int) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        reliability,
        durability,
        _INFINITE,
        _INFINITE,
        QosLiveliness.AUTOMATIC,
        _INFINITE,
        False,
    )


CONTROL_QOS_PROFILE = _profile(QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 10)
"""Offered QoS of the control streams (`contract.CONTROL_QOS`)."""
ENVIRONMENT_QOS_PROFILE = _profile(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)
"""Offered QoS of the environment estimate (`contract.ENVIRONMENT_QOS`)."""
EVENT_QOS_PROFILE = _profile(QosReliability.RELIABLE, QosDurability.VOLATILE, 10)
"""Offered QoS of statistics and simulator ground truth (`contract.EVENT_QOS`)."""

QOS_PROFILES: dict[str, Qos] = {
    "control": CONTROL_QOS_PROFILE,
    "environment": ENVIRONMENT_QOS_PROFILE,
    "event": EVENT_QOS_PROFILE,
}
"""Offered QoS profiles by name, for `BagWriter.add_topic(..., qos=name)`."""


def stamp_to_ns(stamp: float) -> int:
    """`teleop_core.wire.stamp_to_ns` of a stamp that can be a bag time (BagError if it is
    negative or not finite)."""
    if not math.isfinite(stamp) or stamp < 0.0:
        raise BagError(f"stamp {stamp!r} s cannot be a bag time: it must be finite and >= 0")
    return _stamp_to_ns(stamp)


class BagWriter:
    """Context manager writing one rosbag2 MCAP bag directory.

    ``with BagWriter(path) as bag: bag.write_joint_sample("/slave/state", s, "slave")``.
    The typed helpers add their topic on first use (JointState with the control QoS, the
    environment with its latched QoS, wrenches with the event QoS); `write_raw` needs an
    explicit `add_topic`. The log time of a message is its stamp in ns unless
    `log_time_ns` is given. Leaving the block, also through an exception, finishes the
    file (index + metadata.yaml), so what was written stays readable.
    """

    def __init__(self, path: Path | str, *, overwrite: bool = False) -> None:
        self.path = Path(path)
        self._overwrite = overwrite
        self._writer: Writer | None = None
        self._topics: dict[str, tuple[Connection, str]] = {}

    def open(self) -> None:
        """Create the bag directory; an existing path is a BagError unless `overwrite`."""
        if self._writer is not None:
            raise BagError(f"bag {self.path} is already open")
        if self.path.exists():
            if not self._overwrite:
                raise BagError(f"bag {self.path} exists; pass overwrite=True to replace it")
            _remove_bag(self.path)
        writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"cannot create bag {self.path}: {exc}") from None
        self._writer = writer
        self._topics = {}

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml; the bag is complete afterwards."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            flush(writer)
            writer.close()
        except (WriterError, OSError) as exc:
            writer.abort()
            raise BagError(f"cannot finish bag {self.path}: {exc}") from None

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> Literal[False]:
        self.close()
        return False

    def add_topic(self, topic: str, msgtype: str, qos: Qos | str | None = None) -> None:
        """Declare `topic` of `msgtype` (e.g. ``sensor_msgs/msg/JointState``).

        `qos` is the offered QoS stored for ``ros2 bag play``: a rosbags `Qos`, a name of
        `QOS_PROFILES`, or None for the control profile (best effort, keep last 10, volatile).
        """
        writer = self._open_writer()
        if topic in self._topics:
            raise BagError(f"topic {topic!r} was already added to bag {self.path}")
        if msgtype not in TYPESTORE.types:
            raise BagError(
                f"message type {msgtype!r} of topic {topic!r} is not a ROS 2 Jazzy type "
                "(expected the form package/msg/Name)"
            )
        if qos is None:
            profile = CONTROL_QOS_PROFILE
        elif isinstance(qos, str):
            if qos not in QOS_PROFILES:
                raise ConfigError(f"unknown QoS profile {qos!r}; known: {sorted(QOS_PROFILES)}")
            profile = QOS_PROFILES[qos]
        else:
            profile = qos
        try:
            conn = writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[profile]
            )
        except WriterError as exc:
            raise BagError(f"cannot add topic {topic!r} to bag {self.path}: {exc}") from None
        self._topics[topic] = (conn, msgtype)

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write an already CDR-serialized message of an added topic at log time `timestamp_ns`."""
        writer = self._open_writer()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic!r} was not added to bag {self.path}; call add_topic")
        if timestamp_ns < 0:
            raise BagError(f"log time {timestamp_ns} ns of topic {topic!r} is negative")
        try:
            writer.write(entry[0], timestamp_ns, data)
        except OSError as exc:
            raise BagError(f"cannot write to bag {self.path}: {exc}") from None

    def write_many(self, messages: Sequence[tuple[str, int, bytes]]) -> None:
        """Write (added topic, log time ns, CDR bytes) messages in order: the bag `write_raw`
        calls in that order would write, at a fraction of their cost (a recorder's batch)."""
        writer = self._open_writer()
        if not messages:
            return
        topics, times, payloads = zip(*messages, strict=True)
        unknown = set(topics) - self._topics.keys()
        if unknown:
            raise BagError(f"topic {sorted(unknown)[0]!r} was not added to bag {self.path}; "
                           "call add_topic")
        log_time_ns = np.fromiter(times, dtype=np.int64, count=len(times))
        if log_time_ns.min() < 0:
            raise BagError(f"a log time of bag {self.path} is negative ({log_time_ns.min()} ns)")
        conns = [self._topics[topic][0] for topic in topics]
        try:
            append_messages(writer, conns, log_time_ns, payloads)
        except OSError as exc:
            raise BagError(f"cannot write to bag {self.path}: {exc}") from None

    def write_joint_sample(
        self, topic: str, sample: JointSample, joint: str, *, log_time_ns: int | None = None
    ) -> None:
        """Write `sample` as a one-joint JointState (`teleop_core.wire.encode_joint_state`).

        A finite `echo_stamp` becomes a second entry named ``echo_stamp`` whose position is
        the echoed stamp (s); NaN values are written as they are.
        """
        ns = stamp_to_ns(sample.stamp)
        self._write_typed(topic, JOINT_STATE, "control", encode_joint_state(sample, joint),
                          ns if log_time_ns is None else log_time_ns)

    def write_environment(
        self, topic: str, estimate: EnvironmentEstimate, *, log_time_ns: int | None = None
    ) -> None:
        """Write `estimate` as the named-vector JointState of `EnvironmentEstimate.names()`."""
        ns = stamp_to_ns(estimate.stamp)
        self._write_typed(topic, JOINT_STATE, "environment", encode_environment(estimate),
                          ns if log_time_ns is None else log_time_ns)

    def write_wrench(
        self, topic: str, stamp: float, force_x: float, *, log_time_ns: int | None = None
    ) -> None:
        """Write a geometry_msgs/WrenchStamped whose only non-zero entry is force.x (N)."""
        ns = stamp_to_ns(stamp)
        self._write_typed(topic, WRENCH_STAMPED, "event", encode_wrench(stamp, force_x, ""),
                          ns if log_time_ns is None else log_time_ns)

    def write_interleaved(
        self, log_time_ns: npt.ArrayLike, columns: Sequence[tuple[str, Payloads]]
    ) -> None:
        """Write rows of messages: for each row k, message k of every column in column order,
        all at log time `log_time_ns[k]`. Columns are (added topic, its serialized messages),
        e.g. `teleop_core.wire.encode_joint_arrays`. The bag holds exactly what as many
        `write_raw` calls in that order would write, at a fraction of their cost.
        """
        writer = self._open_writer()
        times = np.asarray(log_time_ns, dtype=np.int64).reshape(-1)
        conns = []
        for topic, payloads in columns:
            entry = self._topics.get(topic)
            if entry is None:
                raise BagError(
                    f"topic {topic!r} was not added to bag {self.path}; call add_topic"
                )
            if payloads.count != len(times):
                raise BagError(
                    f"topic {topic!r}: {payloads.count} messages for {len(times)} log times"
                )
            conns.append(entry[0])
        if len(times) and times.min() < 0:
            raise BagError(f"a log time of bag {self.path} is negative ({times.min()} ns)")
        try:
            append_rows(writer, conns, times, [p for _, p in columns])
        except OSError as exc:
            raise BagError(f"cannot write to bag {self.path}: {exc}") from None

    def _write_typed(
        self, topic: str, msgtype: str, qos: str, data: bytes, log_time_ns: int
    ) -> None:
        """Write `data` on `topic`, adding the topic as `msgtype` with `qos` on first use."""
        entry = self._topics.get(topic)
        if entry is None:
            self.add_topic(topic, msgtype, qos)
        elif entry[1] != msgtype:
            raise BagError(f"topic {topic!r} of bag {self.path} has type {entry[1]}, not {msgtype}")
        self.write_raw(topic, log_time_ns, data)

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag {self.path} is not open (use BagWriter as a context manager)")
        return self._writer


def _remove_bag(path: Path) -> None:
    """Delete an existing bag directory; refuse anything that does not look like a bag."""
    if path.is_dir():
        entries = list(path.iterdir())
        looks_like_bag = any(
            e.name == "metadata.yaml" or e.suffix in {".mcap", ".db3"} for e in entries
        )
        if entries and not looks_like_bag:
            raise BagError(f"refusing to overwrite {path}: it is a directory but not a bag")
        shutil.rmtree(path)
    else:
        raise BagError(f"refusing to overwrite {path}: it is a file, a bag is a directory")
