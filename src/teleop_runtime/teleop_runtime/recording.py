"""The composed recorder: a process records what its own nodes publish, as they publish it.

rosbag2 ships its recorder as a composable node so that recording costs no extra process and
no transport; this is that idea without the transport at all. `ProcessRecorder.attach` taps
every `Outlet` of the session's nodes: each published message goes into the process's bag
with the ROS time of its publication as log time (receive time = publish time), and nothing
is lost to a subscriber that cannot keep up. The graph harness gives each process a bag of
its own and merges them into one at the end (`teleop_core.bag.merge.merge_bags`).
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

    def attach(self, session: Session) -> None:
        """Tap every outlet of every node of `session` (call after the nodes are built)."""
        for node in session.nodes:
            watch_outlets(node, self._attach)

    def _attach(self, outlet: Outlet) -> None:
        outlet.tap = self._tap(outlet)

    def _tap(self, outlet: Outlet) -> Tap:
        topic = outlet.topic
        if topic not in self._topics:
            self._topics.add(topic)
            self._bag.add_topic(topic, outlet.msgtype, bag_qos(outlet.qos))
            self.counts[topic] = 0
        write = self._bag.write_raw
        clock_ns = self._clock_ns
        counts = self.counts

        def tap(data: bytes) -> None:
            write(topic, clock_ns(), data)
            counts[topic] += 1

        return tap

    def close(self) -> None:
        """Finish the bag (index and metadata.yaml)."""
        self._bag.close()
