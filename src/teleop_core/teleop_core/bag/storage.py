"""Bag storage: open rosbag2/MCAP/sqlite3 parts and stream their raw records, without ROS.

Accepted inputs: a rosbag2 directory (metadata.yaml; mcap or sqlite3 storage, compressed or
not), a directory of .mcap files without metadata.yaml (a recording that was killed), a
single .mcap file written by any tool that follows the MCAP ``ros2`` profile (``ros2msg`` or
``ros2idl`` schemas, CDR payloads), or a single .db3 file.

Files with an index are read through rosbags in log-time order. An MCAP file that rosbags
cannot open (truncated, no footer, another profile) is read record by record with the mcap
package, in file order (truncated-file recovery): the messages before a break are delivered,
then a BagError says where the file broke and how many messages were read. Every failure is
a `BagError`. Decoding: `teleop_core.bag.decode`; summaries: `teleop_core.bag.info`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Collection, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import apsw
import yaml
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat
from rosbags.rosbag2 import Reader, ReaderError

from teleop_core.errors import BagError

MCAP_MAGIC = b"\x89MCAP0\r\n"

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
class Conn:
    """One topic of one storage file: name, type, serialization and stored type definition."""

    topic: str
    msgtype: str
    encoding: str
    schema_format: str
    schema: str


class BrokenStorageError(Exception):
    """A storage file cannot be read past `where`."""

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(where, reason)
        self.where = where
        self.reason = reason


_Validate = Callable[[Conn], None]
Record = tuple[Conn, int, bytes]


class Part(Protocol):
    """One readable storage unit of a bag (a rosbags reader or one sequential MCAP file)."""

    @property
    def indexed(self) -> bool:
        """True when `topics` is complete before any message is read."""

    def topics(self) -> dict[str, str]:
        """Topic -> type seen so far (all of them when `indexed`)."""

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[Record]:
        """Messages of `wanted` topics (all when None); `validate` sees each topic first."""


class RosbagsPart:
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

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[Record]:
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
            raise BrokenStorageError(where, str(exc) or type(exc).__name__) from None


def _conn_of(conn: Connection) -> Conn:
    fmt = {MessageDefinitionFormat.MSG: "ros2msg", MessageDefinitionFormat.IDL: "ros2idl"}
    encoding = (
        conn.ext.serialization_format if isinstance(conn.ext, ConnectionExtRosbag2) else "cdr"
    )
    return Conn(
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

    def messages(self, wanted: frozenset[str] | None, validate: _Validate) -> Iterator[Record]:
        size = self.path.stat().st_size
        schemas: dict[int, Schema] = {}
        channels: dict[int, Conn | None] = {}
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
                raise BrokenStorageError(
                    f"{self.path.name} breaks after byte {good} of {size}",
                    reason or type(exc).__name__,
                ) from None

    def _channel(
        self,
        channel: Channel,
        schemas: dict[int, Schema],
        wanted: frozenset[str] | None,
        validate: _Validate,
    ) -> Conn | None:
        schema = schemas.get(channel.schema_id)
        if channel.schema_id and schema is None:
            raise McapError(f"channel {channel.topic!r} refers to undeclared schema")
        conn = Conn(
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


def open_parts(path: Path, stack: ExitStack) -> list[Part]:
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


def _open_rosbags(path: Path, stack: ExitStack) -> Part:
    reader = Reader(path)
    try:
        reader.open()
    except _ROSBAGS_FAILURES as exc:
        raise BagError(f"cannot read bag {path}: {exc}") from None
    stack.callback(reader.close)
    return RosbagsPart(reader, path)


def _open_mcap(path: Path, stack: ExitStack) -> Part:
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
    return RosbagsPart(reader, path)


def _open_directory(path: Path, stack: ExitStack) -> list[Part]:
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
    return [RosbagsPart(reader, path)]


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


def records(
    path: Path, topics: str | Collection[str] | None, expected: str | None
) -> Iterator[Record]:
    """Raw records of `topics` (all when None) whose type must be `expected` (any when None)."""
    wanted = None if topics is None else frozenset([topics] if isinstance(topics, str) else topics)

    def validate(conn: Conn) -> None:
        if expected is not None and conn.msgtype != expected:
            raise BagError(
                f"topic {conn.topic!r} of bag {path} has type {conn.msgtype}, expected {expected}"
            )
        if conn.encoding != "cdr":
            raise BagError(
                f"topic {conn.topic!r} of bag {path} is serialized as {conn.encoding!r}, not cdr"
            )

    def check_present(parts: list[Part]) -> None:
        present = {t: ty for p in parts for t, ty in p.topics().items()}
        if wanted is not None and (absent := sorted(wanted - present.keys())):
            raise BagError(
                f"topic {', '.join(absent)} not in bag {path}; topics present: "
                + _describe(present)
            )

    with ExitStack() as stack:
        parts = open_parts(path, stack)
        indexed = all(p.indexed for p in parts)
        if indexed:
            check_present(parts)
        count = 0
        try:
            for part in parts:
                for record in part.messages(wanted, validate):
                    yield record
                    count += 1
        except BrokenStorageError as exc:
            raise BagError(
                f"bag {path} is truncated or corrupt: {exc.where} ({exc.reason}); "
                f"{count} messages of the requested topics were read before"
            ) from None
        if not indexed:
            check_present(parts)


def storage_files(path: Path) -> tuple[str, ...]:
    """Names of the storage files of the bag at `path` (metadata.yaml's list if any)."""
    if not path.is_dir():
        return (path.name,)
    if (path / "metadata.yaml").is_file():
        return tuple(p.name for p in _listed_files(path))
    return tuple(p.name for p in _files(path, ".mcap") or _files(path, ".db3"))


def iter_raw(
    path: Path | str, topics: str | Collection[str] | None = None
) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, log time ns, CDR bytes) of `topics` (all when None), e.g. for a player."""
    for conn, log_time, data in records(Path(path), topics, None):
        yield conn.topic, conn.msgtype, log_time, data
