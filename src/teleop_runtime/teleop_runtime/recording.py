"""The composed recorder: a process records what its own nodes publish, as they publish it.

rosbag2 ships its recorder as a composable node so that recording costs no extra process and
no transport; this is that idea without the transport at all. `ProcessRecorder.attach` taps
every `Outlet` of the session's nodes: each published message goes into the process's bag
with the ROS time of its publication as log time (receive time = publish time), and nothing
is lost to a subscriber that cannot keep up. The graph harness gives each process a bag of
its own and merges them into one at the end (`teleop_core.bag.merge.merge_bags`).

A tap only appends the message to a batch (< 1 µs); the session's paced work hands the batch,
once it holds `BATCH_MESSAGES` messages or is `BATCH_AGE_S` old, to a writer thread of the
process (`BagWriter.write_many`, a few µs a message against ~20 µs for one `write_raw`), which
runs at normal priority and niceness `WRITER_NICE`, below the process's loop. Written in the
loop itself, a batch held it for 1.2 ms on average and a chunk's close for 10 ms (measured in
the slave site, 45 batches a second): the channel composed there delivered up to 5 ms late
(p99). So the loop never writes, and the interpreter's switch interval is `SWITCH_INTERVAL_S`
while the thread runs, so that the loop takes the GIL back from it within that. A stop loses
nothing: `close` hands over the rest, waits for the thread and finishes the bag; an error of
the thread's is raised there.
"""

from __future__ import annotations

import os
import queue
import sys
import threading
import time
from collections.abc import Callable
from functools import partial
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
WRITER_NICE = 10
"""Niceness of the writer thread (normal scheduling even in a SCHED_FIFO process)."""
SWITCH_INTERVAL_S = 2e-4
"""The interpreter's switch interval while the writer runs (default 5 ms): how long the
process's loop may wait for the GIL when it wakes during a write."""

Write = Callable[[], None]
"""A bag operation for the writer thread: a topic to add, a batch to write, in order."""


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
        self._queue: queue.SimpleQueue[Write | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._writer = threading.Thread(target=self._write_batches, name="bag writer",
                                        daemon=True)
        self._writer.start()

    def attach(self, session: Session) -> None:
        """Tap every outlet of every node of `session` (call after the nodes are built) and
        hand the batches over from the session's paced work."""
        for node in session.nodes:
            watch_outlets(node, self._attach)
        session.add_wake(self.wake)

    def wake(self) -> float:
        """Hand the batch to the writer if it is full or old; the time (s) until it is old."""
        now = time.monotonic()
        if len(self._batch) >= BATCH_MESSAGES or now >= self._next_write:
            self._hand_over()
            self._next_write = now + BATCH_AGE_S
        return self._next_write - now

    def _hand_over(self) -> None:
        """The messages tapped so far to the writer. The taps keep appending to one list, also
        from other threads (a hardware node publishes from the CAN notifier thread): the
        copy and the deletion are one operation each under the GIL, and what is appended
        between them stays for the next batch."""
        batch = self._batch
        if n := len(batch):
            self._queue.put(partial(self._bag.write_many, batch[:n]))
            del batch[:n]

    def _write_batches(self) -> None:
        """The writer thread: below the loop, does the bag's operations in order until the
        stop mark (after an error, none: `close` raises it)."""
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))  # this thread only
            os.setpriority(os.PRIO_PROCESS, 0, WRITER_NICE)
        except OSError:
            pass  # not permitted: the thread runs as the process does
        while (write := self._queue.get()) is not None:
            if self._error is None:
                try:
                    write()
                except Exception as exc:
                    self._error = exc

    def _attach(self, outlet: Outlet) -> None:
        outlet.tap = self._tap(outlet)

    def _tap(self, outlet: Outlet) -> Tap:
        topic = outlet.topic
        if topic not in self._topics:
            self._topics.add(topic)
            self._queue.put(partial(self._bag.add_topic, topic, outlet.msgtype,
                                    bag_qos(outlet.qos)))
            self.counts[topic] = 0
        clock_ns = self._clock_ns
        counts = self.counts
        append = self._batch.append

        def tap(data: bytes) -> None:
            append((topic, clock_ns(), data))
            counts[topic] += 1

        return tap

    def close(self) -> None:
        """Write the rest, finish the bag (index and metadata.yaml); the writer's error, if
        it had one, is raised here."""
        self._hand_over()
        self._queue.put(None)
        self._writer.join()
        sys.setswitchinterval(self._switch_interval)
        self._bag.close()
        if self._error is not None:
            raise self._error
