"""Record a live ROS graph into a rosbag2 MCAP bag (no rosbag2 needed): `record` and its CLI.

`record` subscribes type-agnostically (raw CDR) to the topics it discovers, with a QoS that
matches every publisher of a topic, and writes each message at its receive time on the node's
ROS clock (so `use_sim_time` works); the offered QoS of the publishers goes into the bag's
metadata as ``ros2 bag record`` stores it (rosbag2 metadata version 9). Arguments are checked
(`ConfigError`) before the bag is created, and the bag is finished on every way out.
`record_command` and `RecordProcess` run ``teleop bag record`` as a child process instead.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from teleop_core.bag import BagWriter
from teleop_core.errors import BagError, ConfigError, TeleopError
from teleop_runtime.recording import bag_qos

from teleop_bringup.bag_common import (
    _SPIN_S,
    Log,
    _check_domain,
    _policy_names,
    _ros,
    _stderr,
    _topic_name,
    message_class,
    recording_qos,
)

DISCOVERY_PERIOD_S = 0.2
"""How often the recorder looks for new topics and publishers (s)."""
GRAPH_TOPICS = frozenset({"/rosout", "/parameter_events"})
"""Infrastructure topics that recording everything leaves out (every node publishes them)."""


# --- recording ---------------------------------------------------------------------------


@dataclass
class RecordSummary:
    """What `record` wrote: messages per topic, their types and the subscription QoS."""

    path: Path
    elapsed_s: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    qos: dict[str, str] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        """Messages over all topics."""
        return sum(self.counts.values())

    def format(self) -> str:
        """One line per recorded topic (count, type, QoS) and per skipped one (why)."""
        lines = [
            f"recorded {self.message_count} messages on {len(self.counts)} topics "
            f"in {self.elapsed_s:.1f} s to {self.path}"
        ]
        width = max((len(t) for t in (*self.counts, *self.skipped)), default=0)
        lines += [
            f"  {t:<{width}}  {n:>8d}  {self.types[t]}  ({self.qos[t]})"
            for t, n in sorted(self.counts.items())
        ]
        lines += [f"  {t:<{width}}  skipped: {why}" for t, why in sorted(self.skipped.items())]
        return "\n".join(lines)


class _Recording:
    """The recorder's subscriptions: discovery, QoS adaptation and writing."""

    def __init__(
        self, node: Node, bag: BagWriter, wanted: frozenset[str] | None, log: Log
    ) -> None:
        self.node = node
        self.bag = bag
        self.wanted = wanted
        self.log = log
        self.summary = RecordSummary(bag.path)
        self._subs: dict[str, tuple[Subscription, QoSProfile, Any]] = {}
        self._clock = node.get_clock()

    def _wants(self, topic: str) -> bool:
        if self.wanted is not None:
            return topic in self.wanted
        return not topic_or_service_is_hidden(topic) and topic not in GRAPH_TOPICS

    def _skip(self, topic: str, why: str) -> None:
        if self.summary.skipped.get(topic) != why:
            self.summary.skipped[topic] = why
            self.log(f"teleop bag record: skipping {topic}: {why}")

    def discover(self) -> None:
        """Subscribe to new topics and follow QoS changes of the publishers of known ones."""
        for topic, types in self.node.get_topic_names_and_types():
            if not self._wants(topic) or topic in self.summary.skipped:
                continue
            if len(types) != 1:
                self._skip(topic, f"published with several types {sorted(types)}")
                continue
            offers = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
            if offers:
                self._follow(topic, types[0], offers)

    def _follow(self, topic: str, msgtype: str, offers: list[QoSProfile]) -> None:
        wanted = recording_qos(offers)
        current = self._subs.get(topic)
        if current is None:
            cls = message_class(msgtype)
            if cls is None:
                self._skip(topic, f"type {msgtype} is not installed here")
                return
            try:
                self.bag.add_topic(topic, msgtype, bag_qos(offers[0]))
            except BagError as exc:
                self._skip(topic, str(exc))
                return
            if any(bag_qos(o) != bag_qos(offers[0]) for o in offers[1:]):
                self.log(
                    f"teleop bag record: {topic}: publishers offer different QoS; "
                    "the bag stores the first one's"
                )
            self.summary.counts[topic] = 0
            self.summary.types[topic] = msgtype
        else:
            sub, qos, cls = current
            weaker = (
                wanted.reliability == ReliabilityPolicy.BEST_EFFORT
                and qos.reliability == ReliabilityPolicy.RELIABLE
            ) or (
                wanted.durability == DurabilityPolicy.VOLATILE
                and qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
            )
            if not weaker:
                return
            self.node.destroy_subscription(sub)
        sub = self.node.create_subscription(
            cls, topic, self._writer_for(topic), wanted, raw=True
        )
        self._subs[topic] = (sub, wanted, cls)
        self.summary.qos[topic] = _policy_names(wanted)
        verb = "recording" if current is None else "resubscribed"
        self.log(f"teleop bag record: {verb} {topic} ({msgtype}; {_policy_names(wanted)})")

    def _writer_for(self, topic: str) -> Callable[[bytes], None]:
        counts = self.summary.counts
        write = self.bag.write_raw
        now = self._clock.now

        def on_message(data: bytes) -> None:
            write(topic, now().nanoseconds, data)
            counts[topic] += 1

        return on_message


def _wanted_topics(topics: Collection[str] | None) -> frozenset[str] | None:
    if topics is None:
        return None
    if not topics:
        raise ConfigError("no topics to record: give topic names, or record all topics")
    return frozenset(_topic_name(t, "topic") for t in topics)


def record(
    out: Path | str,
    topics: Collection[str] | None = None,
    *,
    duration: float | None = None,
    stop: threading.Event | None = None,
    domain_id: int | None = None,
    use_sim_time: bool = False,
    overwrite: bool = False,
    log: Log = _stderr,
) -> RecordSummary:
    """Record `topics` (all non-hidden ones but `GRAPH_TOPICS` when None) into bag `out`.

    Runs until `duration` (s, wall clock) has passed or `stop` is set; the bag is finished
    (index and metadata.yaml) on every way out, also when an exception ends the recording.
    Topics and publishers are looked for every `DISCOVERY_PERIOD_S`, so late ones are caught;
    a topic whose type is not installed or not a Jazzy type is skipped (and reported).
    """
    wanted = _wanted_topics(topics)
    _check_domain(domain_id)
    if duration is not None and not (math.isfinite(duration) and duration > 0.0):
        raise ConfigError(f"--duration {duration}: must be a positive number of seconds")
    stop = stop if stop is not None else threading.Event()
    with BagWriter(out, overwrite=overwrite) as bag, _ros(
        "teleop_bag_recorder", domain_id, sim_time=use_sim_time
    ) as (node, session):
        recording = _Recording(node, bag, wanted, log)
        start = time.monotonic()
        end = math.inf if duration is None else start + duration
        next_discovery = start
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            if now >= next_discovery:
                recording.discover()
                next_discovery = now + DISCOVERY_PERIOD_S
            session.spin_once(max(0.0, min(_SPIN_S, next_discovery - now, end - now)))
        recording.summary.elapsed_s = time.monotonic() - start
    if wanted is not None:
        for topic in sorted(wanted - recording.summary.counts.keys()):
            recording.summary.skipped.setdefault(topic, "no publisher was seen")
    return recording.summary


def record_command(
    out: Path | str,
    topics: Collection[str] | None = None,
    *,
    duration: float | None = None,
    domain_id: int | None = None,
    use_sim_time: bool = False,
    overwrite: bool = False,
) -> list[str]:
    """The argv of ``teleop bag record`` with these settings (run with this interpreter)."""
    argv = [sys.executable, "-m", "teleop_bringup.cli", "bag", "record", str(out)]
    argv += ["--all"] if topics is None else ["--topics", *topics]
    if duration is not None:
        argv += ["--duration", repr(float(duration))]
    if domain_id is not None:
        argv += ["--domain-id", str(domain_id)]
    if use_sim_time:
        argv.append("--use-sim-time")
    if overwrite:
        argv.append("--overwrite")
    return argv


class RecordProcess:
    """``teleop bag record`` as a child process: ``with RecordProcess(out, topics) as rec:``.

    `stop` (also on leaving the block) sends SIGINT and waits; the recorder then finishes the
    bag and prints its summary. Output goes to `log_path` if given, else it is collected and
    returned by `stop`.
    """

    def __init__(
        self,
        out: Path | str,
        topics: Collection[str] | None = None,
        *,
        duration: float | None = None,
        domain_id: int | None = None,
        use_sim_time: bool = False,
        overwrite: bool = False,
        env: Mapping[str, str] | None = None,
        log_path: Path | None = None,
    ) -> None:
        self.argv = record_command(
            out, topics, duration=duration, domain_id=domain_id,
            use_sim_time=use_sim_time, overwrite=overwrite,
        )
        self.env = None if env is None else dict(env)
        self.log_path = log_path
        self.process: subprocess.Popen[str] | None = None

    def start(self) -> None:
        """Start the recorder (it subscribes within about one discovery period)."""
        if self.process is not None:
            raise TeleopError("the recorder process was already started")
        if self.log_path is None:
            self.process = subprocess.Popen(
                self.argv, env=self.env, text=True,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            )
        else:
            with self.log_path.open("w") as fh:
                self.process = subprocess.Popen(
                    self.argv, env=self.env, text=True, stdout=fh, stderr=subprocess.STDOUT
                )

    def stop(self, timeout: float = 10.0) -> tuple[int, str]:
        """SIGINT, wait up to `timeout` s (then kill): (exit status, output if collected)."""
        proc = self.process
        if proc is None:
            raise TeleopError("the recorder process was not started")
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            output, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            output, _ = proc.communicate()
            raise TeleopError(
                f"the recorder did not stop within {timeout:g} s after SIGINT; killed it"
            ) from None
        return proc.returncode, output or ""

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> Literal[False]:
        if self.process is not None and self.process.returncode is None:
            self.stop()
        return False

