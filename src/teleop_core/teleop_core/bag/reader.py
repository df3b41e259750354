"""Stream messages and samples out of bags in constant memory, without a ROS runtime.

Accepted inputs: a rosbag2 directory (metadata.yaml; mcap or sqlite3 storage, compressed or
not), a directory of .mcap files without metadata.yaml (a recording that was killed), a
single .mcap file written by any tool that follows the MCAP ``ros2`` profile (``ros2msg`` or
``ros2idl`` schemas, CDR payloads), or a single .db3 file.

Files with an index are read through rosbags in log-time order. An MCAP file that rosbags
cannot open (truncated, no footer, another profile) is read record by record with the mcap
package, in file order; the messages before a break are delivered, then a BagError says where
the file broke and how many messages were read. Types come from the ROS 2 Jazzy typestore, and
types it lacks from the definitions stored in the bag. Every failure is a `BagError`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Collection, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Protocol, cast

import apsw
import numpy as np
import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from numpy.typing import NDArray
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinitionFormat,
    Msgdef,
)
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore
from rosbags.typesys.store import Typestore

from teleop_core.bag.writer import JOINT_STATE, TYPESTORE, WRENCH_STAMPED
from teleop_core.errors import BagError
from teleop_core.samples import ECHO_NAME, EnvironmentEstimate, JointSample

MCAP_MAGIC = b"\x89MCAP0\r\n"
_CDR_HEADERS = (b"\x00\x00", b"\x00\x01")
"""CDR encapsulation kinds: big and little endian plain CDR."""

_ROSBAGS_FAILURES = (
    ReaderError,
    apsw.Error,
    OSError,
    struct.error,
    UnicodeDecodeError,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    AssertionError,
)
"""What rosbags raises on a damaged file (its parsers also fail with plain Python errors)."""
_MCAP_FAILURES = (McapError, struct.error, UnicodeDecodeError, ValueError, OSError)


@dataclass(frozen=True, slots=True)
class _Conn:
    """One topic of one storage file: name, type, serialization and stored type definition."""

    topic: str
    msgtype: str
    encoding: str
    schema_format: str
    schema: str


class _BrokenError(Exception):
    """A storage file cannot be read past `where`."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(where, reason)
        self.where = where
        self.reason = reason


_Validate = Callable[[_Conn], None]
_Record = tuple[_Conn, int, bytes]


class _Part(Protocol):
    """One readable storage unit of a bag (a rosbags reader or one sequential MCAP file)."""

    @property
    def indexed(self) -> bool:
        """True when `topics` is complete before any message is read."""

    def topics(self) -> dict[str, str]:
        """Topic -> type seen so far (all of them when `indexed`)."""

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[_Record]:
        """Messages of `wanted` topics (all when None); `validate` sees each topic first."""


class _RosbagsPart:
    """An opened rosbags Reader: a rosbag2 directory, an indexed .mcap or a .db3 file."""

    indexed = True

    def __init__(self, reader: Reader, label: Path) -> None:
        self.reader = reader
        self.label = label

    def topics(self) -> dict[str, str]:
        return {c.topic: c.msgtype for c in self.reader.connections}

    def counts(self) -> tuple[dict[str, tuple[str, int]], int, int]:
        """Topic -> (type, count) and first/last log time (ns), from the index."""
        counts: dict[str, tuple[str, int]] = {}
        for conn in self.reader.connections:
            prev = counts.get(conn.topic, (conn.msgtype, 0))
            counts[conn.topic] = (prev[0], prev[1] + conn.msgcount)
        if not self.reader.message_count:
            return counts, 0, 0
        return counts, self.reader.start_time, self.reader.end_time - 1

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[_Record]:
        selected = [c for c in self.reader.connections if wanted is None or c.topic in wanted]
        if not selected:
            return
        conns = {c.id: _conn_of(c) for c in selected}
        for conn in conns.values():
            validate(conn)
        last = None
        try:
            for rconn, log_time, data in self.reader.messages(selected):
                yield conns[rconn.id], log_time, data
                last = log_time
        except _ROSBAGS_FAILURES as exc:
            where = str(self.label) if last is None else f"{self.label} after log time {last} ns"
            raise _BrokenError(where, str(exc) or type(exc).__name__) from None


def _conn_of(conn: Connection) -> _Conn:
    fmt = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl"}
    encoding = (
        conn.ext.serialization_format if isinstance(conn.ext, ConnectionExtRosbag2) else "cdr"
    )
    return _Conn(
        conn.topic, conn.msgtype, encoding, fmt.get(conn.msgdef.format, ""), conn.msgdef.data
    )


class _StreamPart:
    """One MCAP file read record by record (no index needed), in file order."""

    indexed = False

    def __init__(self, path: Path) -> None:
        self.path = path
        self._topics: dict[str, str] = {}

    def topics(self) -> dict[str, str]:
        return dict(self._topics)

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[_Record]:
        size = self.path.stat().st_size
        schemas: dict[int, Schema] = {}
        channels: dict[int, _Conn | None] = {}
        good = 0
        with self.path.open("rb") as fh:
            try:
                for record in StreamReader(fh).records:
                    if isinstance(record, Message):
                        if record.channel_id not in channels:
                            raise McapError(f"message on undeclared channel {record.channel_id}")
                        conn = channels[record.channel_id]
                        if conn is not None:
                            yield conn, record.log_time, record.data
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel) and record.id not in channels:
                        channels[record.id] = self._channel(record, schemas, wanted, validate)
                    good = fh.tell()
            except _MCAP_FAILURES as exc:
                reason = "unexpected end of file" if isinstance(exc, EndOfFile) else str(exc)
                raise _BrokenError(
                    f"{self.path.name} breaks after byte {good} of {size}",
                    reason or type(exc).__name__,
                ) from None

    def _channel(
        self,
        channel: Channel,
        schemas: dict[int, Schema],
        wanted: frozenset[str] | None,
        validate: _Validate,
    ) -> _Conn | None:
        schema = schemas.get(channel.schema_id)
        if channel.schema_id and schema is None:
            raise McapError(f"channel {channel.topic!r} refers to undeclared schema")
        conn = _Conn(
            channel.topic,
            schema.name if schema is not None else "",
            channel.message_encoding,
            schema.encoding if schema is not None else "",
            schema.data.decode() if schema is not None else "",
        )
        self._topics.setdefault(conn.topic, conn.msgtype)
        if wanted is not None and conn.topic not in wanted:
            return None
        validate(conn)
        return conn


def _open_parts(path: Path, stack: ExitStack) -> list[_Part]:
    """The storage parts of the bag at `path`, opened on `stack`."""
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return _open_directory(path, stack)
        if mcaps := _files(path, ".mcap"):
            return [_open_mcap(f, stack) for f in mcaps]
        if dbs := _files(path, ".db3"):
            return [_open_rosbags(f, stack) for f in dbs]
        raise BagError(f"{path} is not a bag: a directory without metadata.yaml, .mcap or .db3")
    if path.suffix == ".mcap":
        return [_open_mcap(path, stack)]
    if path.suffix == ".db3":
        return [_open_rosbags(path, stack)]
    raise BagError(f"{path} is not a bag: expected a rosbag2 directory, a .mcap or a .db3 file")


def _files(directory: Path, suffix: str) -> list[Path]:
    """Files of `directory` ending in `suffix`, in rosbag2 split order (name_0, name_1, ...)."""
    found = [p for p in directory.iterdir() if p.suffix == suffix and p.is_file()]
    return sorted(found, key=lambda p: (len(p.name), p.name))


def _open_rosbags(path: Path, stack: ExitStack) -> _Part:
    reader = Reader(path)
    try:
        reader.open()
    except _ROSBAGS_FAILURES as exc:
        raise BagError(f"cannot read bag {path}: {exc}") from None
    stack.callback(reader.close)
    return _RosbagsPart(reader, path)


def _open_mcap(path: Path, stack: ExitStack) -> _Part:
    try:
        with path.open("rb") as fh:
            magic = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagError(f"cannot read bag {path}: {exc}") from None
    if magic != MCAP_MAGIC:
        raise BagError(f"{path} is not a bag: not an MCAP file (bad magic bytes)")
    reader = Reader(path)
    try:
        reader.open()
    except _ROSBAGS_FAILURES:
        return _StreamPart(path)
    stack.callback(reader.close)
    return _RosbagsPart(reader, path)


def _open_directory(path: Path, stack: ExitStack) -> list[_Part]:
    """A rosbag2 directory; if its MCAP files lack an index, read them sequentially."""
    reader = Reader(path)
    try:
        reader.open()
    except _ROSBAGS_FAILURES as exc:
        files = _listed_files(path)
        if files and all(f.suffix == ".mcap" and f.is_file() for f in files):
            return [_open_mcap(f, stack) for f in files]
        raise BagError(f"cannot read bag {path}: {exc}") from None
    stack.callback(reader.close)
    return [_RosbagsPart(reader, path)]


def _listed_files(path: Path) -> list[Path]:
    """Storage files named by metadata.yaml, or the .mcap files present if it is unreadable."""
    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        names = meta["rosbag2_bagfile_information"]["relative_file_paths"]
        return [path / Path(str(n)).name for n in names]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return _files(path, ".mcap")


def _describe(topics: dict[str, str]) -> str:
    if not topics:
        return "(none)"
    return ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items()))


def _records(
    path: Path, topics: str | Collection[str] | None, expected: str | None
) -> Iterator[_Record]:
    """Raw records of `topics` (all when None) whose type must be `expected` (any when None)."""
    wanted = None if topics is None else frozenset([topics] if isinstance(topics, str) else topics)

    def validate(conn: _Conn) -> None:
        if expected is not None and conn.msgtype != expected:
            raise BagError(
                f"topic {conn.topic!r} of bag {path} has type {conn.msgtype}, expected {expected}"
            )
        if conn.encoding != "cdr":
            raise BagError(
                f"topic {conn.topic!r} of bag {path} is serialized as {conn.encoding!r}, not cdr"
            )

    def check_present(parts: list[_Part]) -> None:
        present = {t: ty for p in parts for t, ty in p.topics().items()}
        if wanted is not None and (absent := sorted(wanted - present.keys())):
            raise BagError(
                f"topic {', '.join(absent)} not in bag {path}; topics present: "
                + _describe(present)
            )

    with ExitStack() as stack:
        parts = _open_parts(path, stack)
        indexed = all(p.indexed for p in parts)
        if indexed:
            check_present(parts)
        count = 0
        try:
            for part in parts:
                for record in part.messages(wanted, validate):
                    yield record
                    count += 1
        except _BrokenError as exc:
            raise BagError(
                f"bag {path} is truncated or corrupt: {exc.where} ({exc.reason}); "
                f"{count} messages of the requested topics were read before"
            ) from None
        if not indexed:
            check_present(parts)


class _Decoder:
    """CDR -> message objects; types missing from the Jazzy store come from the bag.

    Trailing bytes after the last field are ignored, as rclcpp and rclpy do (Fast CDR
    leaves padding after empty float64 sequences, which rosbags' strict check rejects).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.store: Typestore = TYPESTORE
        self._msgdefs: dict[str, Msgdef[object]] = {}

    def __call__(self, conn: _Conn, data: bytes, index: int) -> object:
        msgdef = self._msgdefs.get(conn.msgtype)
        if msgdef is None:
            if conn.msgtype not in self.store.fielddefs:
                self._register(conn)
            msgdef = self._msgdefs[conn.msgtype] = self.store.get_msgdef(conn.msgtype)
        kind = data[:2]
        try:
            if len(data) < 4 or kind not in _CDR_HEADERS:
                raise ValueError(f"no CDR encapsulation header (starts with {data[:4].hex()})")
            func = msgdef.deserialize_cdr_le if kind[1] else msgdef.deserialize_cdr_be
            return func(memoryview(data)[4:], 0, msgdef.cls, self.store)[0]
        except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
            raise BagError(
                f"bag {self.path} is corrupt: message {index + 1} of the requested topics "
                f"({conn.topic}) does not decode as {conn.msgtype}: {exc}; "
                f"{index} messages were read before"
            ) from None

    def _register(self, conn: _Conn) -> None:
        if self.store is TYPESTORE:
            self.store = _get_typestore(Stores.ROS2_JAZZY)
        try:
            if conn.schema_format == "ros2msg":
                self.store.register(get_types_from_msg(conn.schema, conn.msgtype))
            elif conn.schema_format == "ros2idl":
                sep = "=" * 80 + "\n"
                for section in conn.schema.split(sep):
                    idl = section.split("\n", 1)[1] if section.startswith("IDL: ") else section
                    if idl.strip():
                        self.store.register(get_types_from_idl(idl))
            else:
                raise BagError(
                    f"type {conn.msgtype!r} of topic {conn.topic!r} in bag {self.path} is not "
                    "a ROS 2 Jazzy type and the bag stores no definition of it"
                )
        except TypesysError as exc:
            raise BagError(
                f"bag {self.path} stores an unusable definition of {conn.msgtype}: {exc}"
            ) from None
        if conn.msgtype not in self.store.fielddefs:
            raise BagError(f"bag {self.path} stores no definition of {conn.msgtype}")


def iter_raw(
    path: Path | str, topics: str | Collection[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, log time ns, CDR bytes) of `topics` (all when None), e.g. for a player."""
    for conn, log_time, data in _records(Path(path), topics, None):
        yield conn.topic, conn.msgtype, log_time, data


def iter_messages(
    path: Path | str, topics: str | Collection[str] | None = None
) -> Iterator[tuple[str, int, object]]:
    """(topic, log time ns, message) of `topics` (all when None); messages are rosbags objects."""
    path = Path(path)
    decode = _Decoder(path)
    for i, (conn, log_time, data) in enumerate(_records(path, topics, None)):
        yield conn.topic, log_time, decode(conn, data, i)


class _Stamp(Protocol):
    sec: int
    nanosec: int


class _Header(Protocol):
    stamp: _Stamp


class _JointStateMsg(Protocol):
    header: _Header
    name: list[str]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]


class _Vector3(Protocol):
    x: float


class _Wrench(Protocol):
    force: _Vector3


class _WrenchStampedMsg(Protocol):
    header: _Header
    wrench: _Wrench


def _seconds(stamp: _Stamp) -> float:
    """builtin_interfaces/Time -> s, the float nearest to the stamp (exact integer division)."""
    return (stamp.sec * 1_000_000_000 + stamp.nanosec) / 1_000_000_000


def _first(values: NDArray[np.float64]) -> float:
    return float(values[0]) if len(values) else math.nan


def _typed(path: Path, topic: str, msgtype: str) -> Iterator[tuple[int, int, object]]:
    """(index, log time ns, message) of one topic of type `msgtype`."""
    decode = _Decoder(path)
    for i, (conn, log_time, data) in enumerate(_records(path, topic, msgtype)):
        yield i, log_time, decode(conn, data, i)


def iter_joint_samples(path: Path | str, topic: str) -> Iterator[JointSample]:
    """JointSamples of a JointState topic: the first joint's position (m), velocity (m/s),
    effort (N), stamp = header.stamp (s), echo_stamp from an ``echo_stamp`` entry (else NaN).

    Empty arrays give NaN fields; NaN values are delivered as they are.
    """
    for _, _, raw in _typed(Path(path), topic, JOINT_STATE):
        msg = cast(_JointStateMsg, raw)
        echo = math.nan
        if ECHO_NAME in msg.name:
            i = msg.name.index(ECHO_NAME)
            if len(msg.position) > i:
                echo = float(msg.position[i])
        yield JointSample(
            stamp=_seconds(msg.header.stamp),
            position=_first(msg.position),
            velocity=_first(msg.velocity),
            effort=_first(msg.effort),
            echo_stamp=echo,
        )


def iter_environment(path: Path | str, topic: str) -> Iterator[EnvironmentEstimate]:
    """EnvironmentEstimates of a named-vector JointState topic (layout of `samples`)."""
    for _, estimate in iter_logged_environment(path, topic):
        yield estimate


def iter_logged_environment(
    path: Path | str, topic: str
) -> Iterator[tuple[float, EnvironmentEstimate]]:
    """(log time s, estimate) of a named-vector JointState topic: when the recorder got it."""
    path = Path(path)
    for i, log_time, raw in _typed(path, topic, JOINT_STATE):
        msg = cast(_JointStateMsg, raw)
        try:
            yield log_time * 1e-9, EnvironmentEstimate.from_named(
                _seconds(msg.header.stamp), list(msg.name), [float(v) for v in msg.position]
            )
        except ValueError as exc:
            raise BagError(
                f"message {i + 1} of topic {topic!r} in bag {path} is not an environment "
                f"estimate: {exc}"
            ) from None


def iter_wrench(path: Path | str, topic: str) -> Iterator[tuple[float, float]]:
    """(stamp s, force.x N) of a geometry_msgs/WrenchStamped topic."""
    for _, _, raw in _typed(Path(path), topic, WRENCH_STAMPED):
        msg = cast(_WrenchStampedMsg, raw)
        yield _seconds(msg.header.stamp), float(msg.wrench.force.x)


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: name, message type, number of messages."""

    name: str
    msgtype: str
    count: int


@dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows; times are log times in ns (first and last message)."""

    path: Path
    storage: str
    files: tuple[str, ...]
    size_bytes: int
    start_ns: int
    end_ns: int
    topics: tuple[TopicSummary, ...]

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message (s)."""
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def message_count(self) -> int:
        """Messages over all topics."""
        return sum(t.count for t in self.topics)

    def format(self) -> str:
        """A text table in the manner of ``ros2 bag info`` (for ``teleop bag info BAG``)."""
        rows = [
            ("Files:", ", ".join(self.files)),
            ("Bag size:", _size(self.size_bytes)),
            ("Storage id:", self.storage),
            ("Duration:", f"{self.duration_s:.9f} s"),
            ("Start:", _time(self.start_ns) if self.message_count else "-"),
            ("End:", _time(self.end_ns) if self.message_count else "-"),
            ("Messages:", str(self.message_count)),
        ]
        lines = [f"{k:<19}{v}" for k, v in rows]
        width_t = max((len(t.name) for t in self.topics), default=0)
        width_y = max((len(t.msgtype) for t in self.topics), default=0)
        for i, t in enumerate(self.topics):
            head = "Topic information:" if i == 0 else ""
            lines.append(
                f"{head:<19}Topic: {t.name:<{width_t}} | Type: {t.msgtype:<{width_y}} | "
                f"Count: {t.count}"
            )
        if not self.topics:
            lines.append(f"{'Topic information:':<19}(no topics)")
        return "\n".join(lines)


def _size(n: int) -> str:
    value = float(n)
    for unit in ("B", "KiB", "MiB"):
        if value < 1024.0:
            return f"{value:.1f} {unit}" if unit != "B" else f"{n} B"
        value /= 1024.0
    return f"{value:.1f} GiB"


def _time(ns: int) -> str:
    sec, nsec = divmod(ns, 1_000_000_000)
    date = datetime.fromtimestamp(sec, tz=UTC).strftime("%Y-%m-%d %H:%M:%S")
    return f"{date}.{nsec:09d} UTC ({sec}.{nsec:09d} s)"


def bag_info(path: Path | str) -> BagInfo:
    """Storage, files, size, time span and per-topic type and count of the bag at `path`.

    Indexed storage answers from its index; an MCAP file without one is scanned (a break in
    it is a BagError, as for the iterators).
    """
    path = Path(path)
    counts: dict[str, tuple[str, int]] = {}
    first: int | None = None
    last: int | None = None
    with ExitStack() as stack:
        parts = _open_parts(path, stack)
        for part in parts:
            if isinstance(part, _RosbagsPart):
                part_counts, start, end = part.counts()
                has_messages = any(c for _, c in part_counts.values())
                for topic, (msgtype, n) in part_counts.items():
                    prev = counts.get(topic, (msgtype, 0))
                    counts[topic] = (prev[0], prev[1] + n)
                if has_messages:
                    first = start if first is None else min(first, start)
                    last = end if last is None else max(last, end)
                continue
            scanned = 0
            try:
                for conn, log_time, _ in part.messages(None, lambda _: None):
                    prev = counts.get(conn.topic, (conn.msgtype, 0))
                    counts[conn.topic] = (prev[0], prev[1] + 1)
                    first = log_time if first is None else min(first, log_time)
                    last = log_time if last is None else max(last, log_time)
                    scanned += 1
            except _BrokenError as exc:
                raise BagError(
                    f"bag {path} is truncated or corrupt: {exc.where} ({exc.reason}); "
                    f"{scanned} messages were read before"
                ) from None
            for topic, msgtype in part.topics().items():
                counts.setdefault(topic, (msgtype, 0))
    files = _storage_files(path)
    return BagInfo(
        path=path,
        storage="sqlite3" if any(".db3" in Path(f).suffixes for f in files) else "mcap",
        files=files,
        size_bytes=sum(p.stat().st_size for p in _all_files(path)),
        start_ns=first or 0,
        end_ns=last or 0,
        topics=tuple(TopicSummary(t, ty, n) for t, (ty, n) in sorted(counts.items())),
    )


def _all_files(path: Path) -> list[Path]:
    return [p for p in path.iterdir() if p.is_file()] if path.is_dir() else [path]


def _storage_files(path: Path) -> tuple[str, ...]:
    if not path.is_dir():
        return (path.name,)
    if (path / "metadata.yaml").is_file():
        return tuple(p.name for p in _listed_files(path))
    return tuple(p.name for p in _files(path, ".mcap") or _files(path, ".db3"))
