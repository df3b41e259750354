"""What ``ros2 bag info`` shows about a bag: storage, files, size, time span, topics."""

from __future__ import annotations

from contextlib import ExitStack
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from teleop_core.bag.storage import BrokenStorageError, RosbagsPart, open_parts, storage_files
from teleop_core.errors import BagError
from teleop_core.wire import ns_fields, ns_to_stamp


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
        return ns_to_stamp(self.end_ns - self.start_ns)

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
    sec, nsec = ns_fields(ns)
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
        parts = open_parts(path, stack)
        for part in parts:
            if isinstance(part, RosbagsPart):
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
            except BrokenStorageError as exc:
                raise BagError(
                    f"bag {path} is truncated or corrupt: {exc.where} ({exc.reason}); "
                    f"{scanned} messages were read before"
                ) from None
            for topic, msgtype in part.topics().items():
                counts.setdefault(topic, (msgtype, 0))
    files = storage_files(path)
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
