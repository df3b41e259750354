"""Merge bags written side by side (one per process of a composed graph) into one bag.

Each process of the live graph records what it publishes into a bag of its own
(`teleop_runtime.recording`); `merge_bags` interleaves them by log time into the one bag the
user asked for, keeping every message, its log time, its type and the offered QoS.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path

from rosbags.interfaces import Qos, QosReliability
from rosbags.rosbag2 import Reader, ReaderError

from teleop_core.bag.storage import iter_raw
from teleop_core.bag.writer import BagWriter
from teleop_core.errors import BagError

_QOS_READ_FAILURES = (ReaderError, OSError, ValueError, KeyError, TypeError, AttributeError)


def recorded_qos(path: Path | str) -> dict[str, list[Qos]]:
    """Topic -> offered QoS profiles stored in the bag (metadata.yaml or MCAP channel
    metadata); empty when the bag stores none or cannot be opened by rosbags."""
    try:
        reader = Reader(Path(path))
        reader.open()
    except _QOS_READ_FAILURES:
        return {}
    try:
        found: dict[str, list[Qos]] = {}
        for conn in reader.connections:
            profiles = getattr(conn.ext, "offered_qos_profiles", None) or []
            found.setdefault(conn.topic, []).extend(profiles)
        return found
    finally:
        reader.close()


Unreadable = Callable[[Path, BagError], None]
"""Told about a part that cannot be read (from its start, or from where it breaks off)."""


def merge_bags(
    parts: Sequence[Path], out: Path, topics: Collection[str] | None = None,
    on_unreadable: Unreadable | None = None,
) -> dict[str, int]:
    """Write every message of `parts` (of `topics`, in whichever part each is; all when None)
    into the new bag `out`, ordered by log time; returns the message count per topic. A part
    that cannot be read is a BagError naming it; with `on_unreadable`, it is reported there
    instead and what it holds up to the damage is merged (a process killed while writing)."""
    streams: list[Iterator[tuple[int, int, str, str, bytes]]] = []
    types: dict[str, str] = {}
    offers: dict[str, list[Qos]] = {}
    for index, part in enumerate(parts):
        for topic, qos in recorded_qos(part).items():
            offers.setdefault(topic, []).extend(qos)
        streams.append(_keyed(part, index, topics, on_unreadable))
    counts: dict[str, int] = {}
    with BagWriter(out) as bag:
        for log_time, _, topic, msgtype, data in heapq.merge(*streams):
            known = types.get(topic)
            if known is None:
                types[topic] = msgtype
                bag.add_topic(topic, msgtype, _merged_qos(offers.get(topic, [])))
            elif known != msgtype:
                raise BagError(f"topic {topic} has type {known} in one part and {msgtype} in "
                               "another")
            bag.write_raw(topic, log_time, data)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def _keyed(part: Path, index: int, topics: Collection[str] | None,
           on_unreadable: Unreadable | None) -> Iterator[tuple[int, int, str, str, bytes]]:
    wanted = None if topics is None else set(topics)
    try:  # filtered here: a part holds only its own process's topics
        for topic, msgtype, log_time, data in iter_raw(part):
            if wanted is None or topic in wanted:
                yield log_time, index, topic, msgtype, data
    except BagError as exc:
        if on_unreadable is None:
            raise
        on_unreadable(part, exc)


def _merged_qos(offers: list[Qos]) -> Qos | None:
    """One offered profile for the merged topic: the reliable one if any publisher offered
    reliable (what a player must match), else the first; None (control QoS) when unknown."""
    if not offers:
        return None
    reliable = [q for q in offers if q.reliability == QosReliability.RELIABLE]
    return reliable[0] if reliable else offers[0]
