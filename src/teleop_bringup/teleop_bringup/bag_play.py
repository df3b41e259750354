"""Play a rosbag2 MCAP bag back onto a live ROS graph (no rosbag2 needed): `play` and its timing.

`play` publishes the stored CDR bytes with the recorded QoS at the recorded log-time spacing,
scaled by a rate (`Schedule`, with `LatenessHistogram` measuring how punctual it was), and can
publish ``/clock``, loop, skip a start offset, filter and remap topics, and pause through the
``~/pause`` and ``~/resume`` services. Arguments and the bag's index are checked (`ConfigError`,
`BagError`) before anything is published; a bag damaged behind an intact index can still fail
mid-playback.
"""

from __future__ import annotations

import functools
import itertools
import math
import threading
import time
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from teleop_core.bag import BagInfo, bag_info, iter_raw
from teleop_core.bag.merge import recorded_qos
from teleop_core.errors import BagError, ConfigError
from teleop_core.topics import CLOCK
from teleop_core.wire import ns_fields, ns_to_stamp, stamp_to_ns
from teleop_runtime.contract import CLOCK_QOS
from teleop_runtime.session import Session

from teleop_bringup.bag_common import (
    _SPIN_S,
    Log,
    _check_domain,
    _ros,
    _stderr,
    _topic_name,
    message_class,
    playback_qos,
)

ACK_TIMEOUT_S = 1.0
"""How long the player waits at the end for the readers of a reliable topic to acknowledge."""
DEFAULT_CLOCK_HZ = 40.0
"""Rate of ``/clock`` for a bare ``--clock`` (the ``ros2 bag play --clock`` default)."""
BEST_EFFORT_LINGER_S = 0.2
"""Time the player waits before closing when it played best-effort topics: DDS has no ack to
wait for, and a sample written just before the node is destroyed can otherwise be dropped."""
_LATENESS_BIN_S = 1e-5
_LATENESS_BINS = 100_000


# --- playback ----------------------------------------------------------------------------


class Schedule:
    """When each message is due on a monotonic clock (s), and the bag time at a moment.

    A message at log time t (ns) is due at ``origin + (t - begin) / rate``. Pausing freezes
    the bag time; resuming moves the origin by the pause. A message is sent as soon as it is
    due or, when the player fell behind, at once; if it went out more than its topic's
    (scaled) period late, the origin moves by the excess, so the player never runs more than
    one period behind and a stall is followed by at most one period's worth of catch-up
    instead of a burst of everything that fell due during it.
    """

    def __init__(self, begin_ns: int, rate: float, origin: float) -> None:
        if not (math.isfinite(rate) and rate > 0.0):
            raise ConfigError(f"--rate {rate}: must be a positive number")
        self.begin_ns = begin_ns
        self.rate = rate
        self.origin = origin
        self.reanchors = 0
        self._paused_at: float | None = None
        self._last: dict[str, int] = {}

    @property
    def paused(self) -> bool:
        """True between `pause` and `resume`."""
        return self._paused_at is not None

    def due(self, log_ns: int) -> float:
        """Monotonic time (s) at which the message logged at `log_ns` is to be sent."""
        return self.origin + ns_to_stamp(log_ns - self.begin_ns) / self.rate

    def bag_time_ns(self, now: float) -> int:
        """The bag's log time (ns) at monotonic time `now`: frozen while paused, never
        before the begin time (that is the time shown while waiting for the origin)."""
        at = now if self._paused_at is None else self._paused_at
        return self.begin_ns + max(stamp_to_ns((at - self.origin) * self.rate), 0)

    def pause(self, now: float) -> bool:
        """Freeze at `now`; False if already paused."""
        if self._paused_at is not None:
            return False
        self._paused_at = now
        return True

    def resume(self, now: float) -> bool:
        """Continue from where `pause` froze; False if not paused."""
        if self._paused_at is None:
            return False
        self.origin += now - self._paused_at
        self._paused_at = None
        return True

    def sent(self, topic: str, log_ns: int, now: float) -> float:
        """Note that the message of `topic` logged at `log_ns` went out at `now`: its lateness (s).

        Lateness beyond the gap to the previous message of the same topic moves the origin by
        the excess (see the class docstring); the first message of a topic never does.
        """
        late = now - self.due(log_ns)
        previous = self._last.get(topic)
        if previous is not None:
            period = ns_to_stamp(log_ns - previous) / self.rate
            if late > period:
                self.origin += late - period
                self.reanchors += 1
        self._last[topic] = log_ns
        return late

    def restart(self, now: float) -> None:
        """Start a pass (of a loop): the begin time is due at `now`, or at the resume."""
        self.origin = now
        if self._paused_at is not None:
            self._paused_at = now
        self._last.clear()


class LatenessHistogram:
    """Send lateness (s) in 10 µs bins up to 1 s (the last bin holds everything later)."""

    def __init__(self) -> None:
        self._bins = np.zeros(_LATENESS_BINS + 1, dtype=np.int64)

    def add(self, late: float) -> None:
        """Count one message sent `late` s after its due time (negative counts as 0)."""
        self._bins[min(max(int(late / _LATENESS_BIN_S), 0), _LATENESS_BINS)] += 1

    @property
    def count(self) -> int:
        """Messages counted."""
        return int(self._bins.sum())

    def quantile(self, q: float) -> float:
        """Upper edge (s) of the bin holding quantile `q` in [0, 1]; NaN when empty."""
        total = self.count
        if total == 0:
            return math.nan
        index = int(np.searchsorted(np.cumsum(self._bins), q * total, side="left"))
        return (index + 1) * _LATENESS_BIN_S


@dataclass
class PlaySummary:
    """What `play` published: messages per (output) topic and how punctual they were."""

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    passes: int = 0
    elapsed_s: float = 0.0
    late_p50_s: float = math.nan
    late_p99_s: float = math.nan
    late_max_bin_s: float = math.nan
    reanchors: int = 0
    skipped: dict[str, str] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        """Messages over all topics."""
        return sum(self.counts.values())

    def format(self) -> str:
        """Counts per topic, passes, lateness p50/p99 (µs) and re-anchorings."""
        lines = [
            f"played {self.message_count} messages from {self.path} in {self.elapsed_s:.2f} s "
            f"({self.passes} full passes); lateness p50 {self.late_p50_s * 1e6:.0f} us, "
            f"p99 {self.late_p99_s * 1e6:.0f} us, max {self.late_max_bin_s * 1e6:.0f} us; "
            f"{self.reanchors} re-anchorings"
        ]
        width = max((len(t) for t in (*self.counts, *self.skipped)), default=0)
        lines += [f"  {t:<{width}}  {n:>8d}" for t, n in sorted(self.counts.items())]
        lines += [f"  {t:<{width}}  skipped: {why}" for t, why in sorted(self.skipped.items())]
        return "\n".join(lines)


@dataclass(frozen=True)
class _Output:
    publisher: Publisher
    name: str


class _Player:
    """The player node's state: schedule, outputs, /clock and the pause services."""

    def __init__(
        self, node: Node, session: Session, schedule: Schedule, clock_hz: float | None,
        end_ns: int, stop: threading.Event,
    ) -> None:
        self.node = node
        self.end_ns = end_ns
        self.session = session
        self.schedule = schedule
        self.stop = stop
        self._clock_pub = None if clock_hz is None else node.create_publisher(
            Clock, CLOCK, CLOCK_QOS
        )
        self._clock_period = math.inf if clock_hz is None else 1.0 / clock_hz
        self._next_clock = -math.inf
        node.create_service(Trigger, "~/pause", self._on_pause)
        node.create_service(Trigger, "~/resume", self._on_resume)

    def _on_pause(self, _: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.schedule.pause(time.monotonic())
        response.message = "paused" if response.success else "already paused"
        return response

    def _on_resume(self, _: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = self.schedule.resume(time.monotonic())
        response.message = "resumed" if response.success else "not paused"
        return response

    def _tick_clock(self, now: float) -> float:
        """Publish /clock if due; the next moment something periodic is due."""
        if self._clock_pub is None:
            return math.inf
        if now >= self._next_clock:
            bag_ns = min(self.schedule.bag_time_ns(now), self.end_ns)
            sec, nsec = ns_fields(bag_ns)
            self._clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
            self._next_clock = max(self._next_clock + self._clock_period, now)
        return self._next_clock

    def wait_until(self, target: Callable[[], float]) -> bool:
        """Spin (services, /clock) until monotonic `target()`; False when stopped."""
        while not self.stop.is_set():
            now = time.monotonic()
            next_clock = self._tick_clock(now)
            due = math.inf if self.schedule.paused else target()
            if now >= due:
                return True
            wait = min(due, next_clock) - now
            self.session.spin_once(max(0.0, min(wait, _SPIN_S)))
        return False


def _play_plan(
    path: Path, info: BagInfo, topics: Collection[str] | None, remap: Mapping[str, str],
    clock: bool, log: Log,
) -> tuple[dict[str, tuple[str, Any, QoSProfile]], dict[str, str]]:
    """Source topic -> (output topic, message class, QoS), and the skipped topics (why)."""
    present = {t.name: t.msgtype for t in info.topics}
    if topics is not None:
        wanted = {_topic_name(t, "topic") for t in topics}
        if absent := sorted(wanted - present.keys()):
            raise BagError(
                f"topic {', '.join(absent)} not in bag {path}; topics present: "
                + ", ".join(sorted(present))
            )
        present = {t: ty for t, ty in present.items() if t in wanted}
    if unused := sorted(remap.keys() - present.keys()):
        log(f"teleop bag play: --remap of {', '.join(unused)}: no such topic is played")
    offered = recorded_qos(path)
    plan: dict[str, tuple[str, Any, QoSProfile]] = {}
    skipped: dict[str, str] = {}
    for topic, msgtype in sorted(present.items()):
        cls = message_class(msgtype)
        out = remap.get(topic, topic)
        if cls is None:
            skipped[topic] = f"type {msgtype} is not installed here"
        elif clock and out == CLOCK:
            skipped[topic] = "--clock publishes /clock itself"
        else:
            plan[topic] = (out, cls, playback_qos(offered.get(topic, [])))
    for topic, why in skipped.items():
        log(f"teleop bag play: skipping {topic}: {why}")
    if not plan:
        raise BagError(f"bag {path} has no topic that can be played here")
    return plan, skipped


def _opened(
    path: Path, topics: Collection[str], begin_ns: int
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, CDR) from `begin_ns` on, with the bag already opened and the
    offset already skipped, so that neither delays the first message."""
    messages = (
        (topic, log_ns, data if isinstance(data, bytes) else bytes(data))
        for topic, _, log_ns, data in iter_raw(path, topics)
        if log_ns >= begin_ns
    )
    first = next(messages, None)
    return itertools.chain([first] if first is not None else [], messages)


def play(
    bag: Path | str,
    *,
    rate: float = 1.0,
    loop: bool = False,
    start_offset: float = 0.0,
    topics: Collection[str] | None = None,
    remap: Mapping[str, str] | None = None,
    clock_hz: float | None = None,
    delay: float = 0.5,
    start_paused: bool = False,
    domain_id: int | None = None,
    node_name: str = "teleop_bag_player",
    stop: threading.Event | None = None,
    log: Log = _stderr,
) -> PlaySummary:
    """Publish the messages of `bag` at their recorded log-time spacing divided by `rate`.

    `start_offset` (s of bag time) skips the beginning, `topics` limits what is played,
    `remap` renames output topics, `clock_hz` publishes ``/clock`` (rosgraph_msgs/Clock at
    the bag time, frozen while paused, never past the last log time), `delay` (s) passes
    between creating the publishers and the first message so that subscribers can match.
    Services ``~/pause`` and ``~/resume`` (std_srvs/Trigger) pause and resume;
    `start_paused` waits for the first resume. Runs until the end (forever with `loop`) or
    until `stop` is set. Timing is described by `Schedule`.
    """
    path = Path(bag)
    _check_domain(domain_id)
    if not (math.isfinite(start_offset) and start_offset >= 0.0):
        raise ConfigError(f"--start-offset {start_offset}: must be >= 0 s")
    if clock_hz is not None and not (math.isfinite(clock_hz) and clock_hz > 0.0):
        raise ConfigError(f"--clock {clock_hz}: must be a positive rate in Hz")
    if not (math.isfinite(delay) and delay >= 0.0):
        raise ConfigError(f"--delay {delay}: must be >= 0 s")
    schedule = Schedule(0, rate, 0.0)
    info = bag_info(path)
    if info.message_count == 0:
        raise BagError(f"bag {path} holds no messages")
    begin_ns = info.start_ns + stamp_to_ns(start_offset)
    if begin_ns > info.end_ns:
        raise ConfigError(
            f"--start-offset {start_offset:g} s is beyond the bag's {info.duration_s:.3f} s"
        )
    schedule.begin_ns = begin_ns
    plan, skipped = _play_plan(path, info, topics, remap or {}, clock_hz is not None, log)
    summary = PlaySummary(path, skipped=skipped)
    stop = stop if stop is not None else threading.Event()
    lateness = LatenessHistogram()
    with _ros(node_name, domain_id) as (node, session):
        outputs = {
            topic: _Output(node.create_publisher(cls, out, qos), out)
            for topic, (out, cls, qos) in plan.items()
        }
        summary.counts = {o.name: 0 for o in outputs.values()}
        player = _Player(node, session, schedule, clock_hz, info.end_ns, stop)
        pending = _opened(path, plan.keys(), begin_ns)
        started = time.monotonic()
        schedule.restart(started + delay)
        if start_paused:
            schedule.pause(started)
            log(f"teleop bag play: paused; call {node.get_fully_qualified_name()}/resume")
        running = True
        while running:
            for topic, log_ns, data in pending:
                if not player.wait_until(functools.partial(schedule.due, log_ns)):
                    running = False
                    break
                output = outputs[topic]
                now = time.monotonic()
                output.publisher.publish(data)
                lateness.add(schedule.sent(topic, log_ns, now))
                summary.counts[output.name] += 1
            else:
                summary.passes += 1
                running = loop and not stop.is_set()
                if running:
                    pending = _opened(path, plan.keys(), begin_ns)
                    schedule.restart(time.monotonic())
        best_effort = False
        for topic, output in outputs.items():  # the last reliable messages reach their readers
            if plan[topic][2].reliability == ReliabilityPolicy.RELIABLE:
                output.publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
            else:
                best_effort = True
        if best_effort:  # no acknowledgement to wait for: give the last writes time to leave
            time.sleep(BEST_EFFORT_LINGER_S)
        summary.elapsed_s = time.monotonic() - started
    summary.late_p50_s = lateness.quantile(0.5)
    summary.late_p99_s = lateness.quantile(0.99)
    summary.late_max_bin_s = lateness.quantile(1.0)
    summary.reanchors = schedule.reanchors
    return summary
