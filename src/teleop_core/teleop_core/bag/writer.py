"""Write rosbag2 bags (metadata.yaml + one .mcap file) without a ROS runtime.

The result is what ``ros2 bag record -s mcap`` writes on Jazzy (rosbag2 metadata version 9,
CDR payloads, ``ros2msg`` schemas, offered QoS per topic), so ``ros2 bag info`` and
``ros2 bag play`` accept it. Messages are built from the ROS 2 Jazzy typestore's classes and
serialized with rosbags; the typed helpers follow the topic layouts of `teleop_core.samples`
and `teleop_core.contract` (position m, velocity m/s, effort N, stamps s).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal, Self

import numpy as np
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

from teleop_core.errors import BagError, ConfigError
from teleop_core.samples import ECHO_NAME, EnvironmentEstimate, JointSample

if TYPE_CHECKING:
    from rosbags.typesys.store import MsgType

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
ENVIRONMENT_FRAME = "environment"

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

_JointState = TYPESTORE.types[JOINT_STATE]
_WrenchStamped = TYPESTORE.types[WRENCH_STAMPED]
_Wrench = TYPESTORE.types["geometry_msgs/msg/Wrench"]
_Vector3 = TYPESTORE.types["geometry_msgs/msg/Vector3"]
_Header = TYPESTORE.types["std_msgs/msg/Header"]
_Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
_ZERO = _Vector3(x=0.0, y=0.0, z=0.0)
_EMPTY = np.empty(0, dtype=np.float64)


def stamp_to_ns(stamp: float) -> int:
    """Stamp in seconds -> integer nanoseconds, as `contract.to_time` rounds it."""
    if not math.isfinite(stamp) or stamp < 0.0:
        raise BagError(f"stamp {stamp!r} s cannot be a bag time: it must be finite and >= 0")
    return round(stamp * 1e9)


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

    def write_joint_sample(
        self, topic: str, sample: JointSample, joint: str, *, log_time_ns: int | None = None
    ) -> None:
        """Write `sample` as a one-joint JointState (layout of `contract.to_joint_state`).

        A finite `echo_stamp` becomes a second entry named ``echo_stamp`` whose position is
        the echoed stamp (s); NaN values are written as they are.
        """
        ns = stamp_to_ns(sample.stamp)
        if math.isfinite(sample.echo_stamp):
            names = [joint, ECHO_NAME]
            position = np.array((sample.position, sample.echo_stamp))
            velocity = np.array((sample.velocity, 0.0))
            effort = np.array((sample.effort, 0.0))
        else:
            names = [joint]
            position = np.array((sample.position,))
            velocity = np.array((sample.velocity,))
            effort = np.array((sample.effort,))
        msg = _JointState(
            header=_header(ns, joint),
            name=names,
            position=position,
            velocity=velocity,
            effort=effort,
        )
        self._write_msg(
            topic, JOINT_STATE, "control", msg, stamp_ns=ns, log_time_ns=log_time_ns
        )

    def write_environment(
        self, topic: str, estimate: EnvironmentEstimate, *, log_time_ns: int | None = None
    ) -> None:
        """Write `estimate` as the named-vector JointState of `EnvironmentEstimate.names()`."""
        ns = stamp_to_ns(estimate.stamp)
        msg = _JointState(
            header=_header(ns, ENVIRONMENT_FRAME),
            name=estimate.names(),
            position=np.array(estimate.values(), dtype=np.float64),
            velocity=_EMPTY,
            effort=_EMPTY,
        )
        self._write_msg(
            topic, JOINT_STATE, "environment", msg, stamp_ns=ns, log_time_ns=log_time_ns
        )

    def write_wrench(
        self, topic: str, stamp: float, force_x: float, *, log_time_ns: int | None = None
    ) -> None:
        """Write a geometry_msgs/WrenchStamped whose only non-zero entry is force.x (N)."""
        ns = stamp_to_ns(stamp)
        msg = _WrenchStamped(
            header=_header(ns, ""),
            wrench=_Wrench(force=_Vector3(x=float(force_x), y=0.0, z=0.0), torque=_ZERO),
        )
        self._write_msg(
            topic, WRENCH_STAMPED, "event", msg, stamp_ns=ns, log_time_ns=log_time_ns
        )

    def _write_msg(
        self,
        topic: str,
        msgtype: str,
        qos: str,
        msg: object,
        *,
        stamp_ns: int,
        log_time_ns: int | None,
    ) -> None:
        entry = self._topics.get(topic)
        if entry is None:
            self.add_topic(topic, msgtype, qos)
            entry = self._topics[topic]
        elif entry[1] != msgtype:
            raise BagError(f"topic {topic!r} of bag {self.path} has type {entry[1]}, not {msgtype}")
        self.write_raw(
            topic,
            stamp_ns if log_time_ns is None else log_time_ns,
            TYPESTORE.serialize_cdr(msg, msgtype),
        )

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"bag {self.path} is not open (use BagWriter as a context manager)")
        return self._writer


def _header(ns: int, frame_id: str) -> MsgType:
    sec, nanosec = divmod(ns, 1_000_000_000)
    return _Header(stamp=_Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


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
