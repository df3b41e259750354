"""The composed recorder: a process records what its own nodes publish, as they publish it.

rosbag2 ships its recorder as a composable node so that recording costs no extra process and
no transport; this is that idea without the transport at all. `ProcessRecorder.attach` taps
every `Outlet` of the session's nodes: each published message goes into the process's bag
with the ROS time of its publication as log time (receive time = publish time), and nothing
is lost to a subscriber that cannot keep up. The graph harness gives each process a bag of
its own and merges them into one at the end (`teleop_core.bag.merge.merge_bags`).

A tap only appends the message to a batch (< 1 µs); the session's paced work writes the batch
(`BagWriter.write_many`, a few µs a message against ~20 µs for one `write_raw`) right after
the periods that were due, once it holds `BATCH_MESSAGES` messages or is `BATCH_AGE_S` old, so
the writing never falls inside a control period and a stop loses nothing (`close` writes the
rest).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from teleop_core.bag import BagWriter
from teleop_core.wire import ns_fields

from teleop_runtime.outlet import Outlet, Tap, watch_outlets
from teleop_runtime.session import Session

BATCH_MESSAGES = 128
"""Messages a batch holds before the next paced wake writes it."""
BATCH_AGE_S = 0.25
"""Longest a message waits in the batch (s) when few are published."""


def _qos_time(duration: Duration) -> QosTime:
    sec, nsec = ns_fields(int(duration.nanoseconds))
    return QosTime(sec, nsec)


def bag_qos(profile: QoSProfile) -> Qos:
    """An offered rclpy QoS (as discovery reports it) -> the rosbags `Qos` stored in a bag."""
    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


class ProcessRecorder:
    """Writes every message the session's nodes publish into the bag at `path`."""

    def __init__(self, path: Path, clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.path = path
        self._bag = BagWriter(path)
        self._bag.open()
        self._clock_ns = clock_ns
        self._topics: set[str] = set()
        self.counts: dict[str, int] = {}
        self._batch: list[tuple[str, int, bytes]] = []
        self._next_write = time.monotonic() + BATCH_AGE_S

    def attach(self, session: Session) -> None:
        """Tap every outlet of every node of `session` (call after the nodes are built) and
        write the batches from the session's paced work."""
        for node in session.nodes:
            watch_outlets(node, self._attach)
        session.add_wake(self.wake)

    def wake(self) -> float:
        """Write the batch if it is full or old; the time (s) until it is old."""
        now = time.monotonic()
        if len(self._batch) >= BATCH_MESSAGES or now >= self._next_write:
            self.write_batch()
            self._next_write = now + BATCH_AGE_S
        return self._next_write - now

    def write_batch(self) -> None:
        """Write the messages tapped so far."""
        try:
            self._bag.write_many(self._batch)
        finally:
            self._batch.clear()

    def _attach(self, outlet: Outlet) -> None:
        outlet.tap = self._tap(outlet)

    def _tap(self, outlet: Outlet) -> Tap:
        topic = outlet.topic
        if topic not in self._topics:
            self._topics.add(topic)
            self._bag.add_topic(topic, outlet.msgtype, bag_qos(outlet.qos))
            self.counts[topic] = 0
        clock_ns = self._clock_ns
        counts = self.counts
        append = self._batch.append

        def tap(data: bytes) -> None:
            append((topic, clock_ns(), data))
            counts[topic] += 1

        return tap

    def close(self) -> None:
        """Write the last batch and finish the bag (index and metadata.yaml)."""
        self.write_batch()
        self._bag.close()
