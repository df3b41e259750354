"""`teleop bag record|play|info` against a live graph: counts, content, QoS, timing, services.

The recorder and player run as child processes (the CLI), the test's publishers and
subscribers in this process on a private rclpy context; each test on a fresh DDS domain with
localhost discovery (the `ros_domain` fixture). Every process, node and executor started here
is stopped by the end of its test.
"""

from __future__ import annotations

import itertools
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.duration import Infinite
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_messages import to_joint_state
from rosbags.interfaces import QosDurability, QosReliability
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from teleop_bringup.bag_tools import (
    CONTROL_QOS,
    RECORD_DEPTH,
    LatenessHistogram,
    RecordProcess,
    Schedule,
    bag_qos,
    parse_remaps,
    playback_qos,
    record,
    recording_qos,
)
from teleop_core.bag import BagWriter, bag_info, iter_joint_samples, iter_messages, iter_raw
from teleop_core.bag.writer import QOS_PROFILES
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample
from teleop_runtime.contract import CLOCK_QOS, ENVIRONMENT_QOS

from teleop_bringup import cli

NS = f"/bag_test_{os.getpid()}"
"""Topic prefix, so that two runs of this file on one machine do not see each other's data."""
PLAYER = f"bag_test_player_{os.getpid()}"
PA, PB, QA = f"{NS}/p/a", f"{NS}/p/b", f"{NS}/q/a"
REC_STATE, REC_ENV, LATE, API = (f"{NS}/rec/state", f"{NS}/rec/env", f"{NS}/late/state",
                                 f"{NS}/api/state")
BAG_START_S = 100.0
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
SENSOR = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)


# --- pure parts: schedule, QoS rules, remaps ----------------------------------------------


def test_schedule_scales_by_rate_and_pause_shifts_origin() -> None:
    s = Schedule(begin_ns=1_000_000_000, rate=2.0, origin=10.0)
    assert s.due(1_000_000_000) == 10.0
    assert s.due(1_500_000_000) == pytest.approx(10.25)
    assert s.bag_time_ns(10.1) == 1_200_000_000
    assert s.bag_time_ns(9.0) == 1_000_000_000  # never before the begin
    assert s.pause(10.1)
    assert not s.pause(10.2)
    assert s.bag_time_ns(12.0) == 1_200_000_000  # frozen while paused
    assert s.resume(10.6)
    assert not s.resume(10.7)
    assert s.due(1_500_000_000) == pytest.approx(10.75)
    with pytest.raises(ConfigError, match="rate"):
        Schedule(0, 0.0, 0.0)


def test_schedule_lateness_beyond_one_period_moves_the_origin_by_the_excess() -> None:
    s = Schedule(begin_ns=0, rate=1.0, origin=0.0)
    ms = 1_000_000
    assert s.sent("/a", 0, 0.004) == pytest.approx(0.004)  # first message: no period known
    assert s.origin == 0.0
    assert s.sent("/a", 1 * ms, 0.0015) == pytest.approx(0.0005)  # within its 1 ms period
    assert (s.origin, s.reanchors) == (0.0, 0)
    assert s.sent("/a", 2 * ms, 0.0500) == pytest.approx(0.048)  # a 48 ms stall
    assert s.origin == pytest.approx(0.047)  # one period behind at most
    assert s.due(3 * ms) == pytest.approx(0.050)
    assert s.sent("/b", 3 * ms, 0.060) == pytest.approx(0.010)  # per topic: first of /b
    assert s.reanchors == 1
    s.restart(5.0)
    assert s.due(0) == 5.0
    assert s.sent("/a", 10 * ms, 6.0) == pytest.approx(0.99)  # periods forgotten by restart
    assert s.reanchors == 1


def test_lateness_histogram_quantiles() -> None:
    h = LatenessHistogram()
    assert math.isnan(h.quantile(0.5))
    for late in [0.0001] * 98 + [0.002, 5.0]:
        h.add(late)
    assert h.count == 100
    assert h.quantile(0.5) == pytest.approx(0.00011)
    assert h.quantile(0.99) == pytest.approx(0.00201)
    assert h.quantile(1.0) == pytest.approx(1.00001)  # the overflow bin


def test_qos_rules_follow_rosbag2() -> None:
    be = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    latched = ENVIRONMENT_QOS
    assert recording_qos([latched]).reliability == ReliabilityPolicy.RELIABLE
    assert recording_qos([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = recording_qos([latched, be])
    assert (mixed.reliability, mixed.durability, mixed.depth) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, RECORD_DEPTH,
    )
    stored = bag_qos(latched)
    assert (stored.reliability, stored.durability, stored.depth) == (
        QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1,
    )
    discovered = QoSProfile(history=HistoryPolicy.UNKNOWN, depth=0, deadline=Infinite)
    assert (bag_qos(discovered).deadline.sec, bag_qos(discovered).deadline.nsec) == (
        9223372036, 854775807,
    )
    replay = playback_qos([QOS_PROFILES["environment"]])
    assert (replay.reliability, replay.durability, replay.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1,
    )
    replay = playback_qos([bag_qos(QoSProfile(history=HistoryPolicy.UNKNOWN, depth=0,
                                              reliability=ReliabilityPolicy.BEST_EFFORT))])
    assert (replay.reliability, replay.depth) == (ReliabilityPolicy.BEST_EFFORT, 10)
    replay = playback_qos([QOS_PROFILES["control"], QOS_PROFILES["event"]])
    assert replay.reliability == ReliabilityPolicy.RELIABLE  # serves both kinds of readers
    assert playback_qos([]) == CONTROL_QOS


def test_parse_remaps() -> None:
    assert parse_remaps(["/a:=/b", "c:=d/e"]) == {"/a": "/b", "/c": "/d/e"}
    for bad in ("/a", "/a:=", ":=/b", "/a:=/b c"):
        with pytest.raises(ConfigError, match="remap"):
            parse_remaps([bad])


# --- ROS fixtures -------------------------------------------------------------------------


@dataclass
class Graph:
    """The test's node on a private context, and what its subscriptions received."""

    node: Node
    executor: Any
    received: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    clients: dict[str, Any] = field(default_factory=dict)

    def listen(self, topic: str, msg_type: Any, qos: QoSProfile) -> list[tuple[float, Any]]:
        got: list[tuple[float, Any]] = []
        self.node.create_subscription(msg_type, topic, lambda m: got.append((time.monotonic(), m)),
                                      qos)
        self.received[topic] = got
        return got

    def trigger(self, service: str) -> Any:
        """Call the player's std_srvs/Trigger `service` and return the response."""
        client = self.clients.get(service)
        if client is None:
            client = self.clients[service] = self.node.create_client(
                Trigger, f"/{PLAYER}/{service}"
            )
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        assert self.spin_until(future.done, 5.0)
        return future.result()

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return condition()


@pytest.fixture
def graph(ros_domain: int) -> Iterator[Graph]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = Node("bag_test", context=ctx)
    executor = EventsExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield Graph(node, executor)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def _teleop(*args: str) -> list[str]:
    return [sys.executable, "-m", "teleop_bringup.cli", *args]


@dataclass
class Player:
    process: subprocess.Popen[str]

    def finish(self, graph: Graph, timeout: float) -> str:
        """Spin the test's node until the player exits; its stdout (fails on a timeout)."""
        exited = graph.spin_until(lambda: self.process.poll() is not None, timeout)
        if not exited:
            self.process.kill()
        out, err = self.process.communicate(timeout=5)
        assert exited, f"the player did not exit within {timeout} s: {out}{err}"
        assert self.process.returncode == 0, err
        return out


def _play(graph: Graph, topic: str, *args: str) -> Player:
    """A player started paused and resumed once its `topic` publisher has been discovered
    (discovery here sometimes takes seconds; an unmatched publisher's messages are lost)."""
    player = Player(subprocess.Popen(
        _teleop("bag", "play", *args, "--start-paused", "--delay", "0", "--node-name", PLAYER),
        text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    ))
    try:
        assert graph.spin_until(lambda: graph.node.count_publishers(topic) > 0, 15.0)
        graph.spin_until(lambda: False, 0.2)  # let the player's side match our reader too
        assert graph.trigger("resume").success
    except BaseException:
        player.process.kill()
        player.process.communicate()
        raise
    return player


def _joint(i: int) -> JointSample:
    return JointSample(stamp=BAG_START_S + i / 50, position=float(i), velocity=0.5, effort=-1.0)


def _bag(path: Path, n: int = 41) -> Path:
    """/p/a: n JointStates at 50 Hz (position = index); /p/b: wrenches at 10 Hz."""
    with BagWriter(path) as w:
        for i in range(n):
            w.write_joint_sample(PA, _joint(i), "j")
            if i % 5 == 0:
                w.write_wrench(PB, BAG_START_S + i / 50, float(i))
    return path


def _positions(got: list[tuple[float, Any]]) -> list[int]:
    return [round(m.position[0]) for _, m in got]


# --- recording ----------------------------------------------------------------------------


@pytest.mark.ros
def test_record_1khz_stream_counts_content_and_qos(graph: Graph, tmp_path: Path) -> None:
    out = tmp_path / "rec"
    state = graph.node.create_publisher(JointState, REC_STATE, CONTROL_QOS)
    env = graph.node.create_publisher(JointState, REC_ENV, ENVIRONMENT_QOS)
    latched = JointState(name=["stiffness"], position=[1200.0])
    env.publish(latched)  # before the recorder exists: only transient-local delivers it
    n = 2000
    wall_start = time.time_ns()
    with RecordProcess(out, [REC_STATE, REC_ENV]) as rec:
        assert graph.spin_until(lambda: state.get_subscription_count() > 0, 15.0)
        start = time.monotonic()
        for i in range(n):
            due = start + i * 1e-3
            while (ahead := due - time.monotonic()) > 0:
                time.sleep(max(ahead - 1e-4, 0.0))
            state.publish(to_joint_state(_sample_1k(i), "j"))
        graph.spin_until(lambda: False, 0.3)
        status, output = rec.stop()
    wall_end = time.time_ns()
    assert status == 0, output
    assert REC_STATE in output
    assert REC_ENV in output
    samples = list(iter_joint_samples(out, REC_STATE))
    assert len(samples) >= 0.99 * n
    indexes = [round(s.position * 1e6) for s in samples]
    assert indexes == sorted(set(indexes))  # in order, no duplicates
    fields = [(round(s.stamp * 1e9), s.position, s.velocity, s.effort) for s in samples]
    assert fields == [(i * 10**6, i * 1e-6, 0.5, -0.25) for i in indexes]
    (msg,) = [m for _, _, m in iter_messages(out, REC_ENV)]
    assert (list(msg.name), list(msg.position)) == (["stiffness"], [1200.0])
    log_times = [t for _, _, t, _ in iter_raw(out, REC_STATE)]
    assert log_times == sorted(log_times)
    assert wall_start <= log_times[0]
    assert log_times[-1] <= wall_end
    assert f"{len(samples)}" in output
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
               for t in meta["topics_with_message_count"]}
    assert [(q["reliability"], q["durability"]) for q in offered[REC_STATE]] == [
        ("best_effort", "volatile")]
    assert [(q["reliability"], q["durability"]) for q in offered[REC_ENV]] == [
        ("reliable", "transient_local")]


def _sample_1k(i: int) -> JointSample:
    return JointSample(stamp=i * 1e-3, position=i * 1e-6, velocity=0.5, effort=-0.25)


@pytest.mark.ros
def test_record_all_stops_on_sigterm_with_a_finished_bag(graph: Graph, tmp_path: Path) -> None:
    out = tmp_path / "all"
    pub = graph.node.create_publisher(JointState, LATE, RELIABLE)
    proc = subprocess.Popen(_teleop("bag", "record", str(out), "--all"), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 15.0)
        for i in range(20):
            pub.publish(to_joint_state(_sample_1k(i), "j"))
            graph.spin_until(lambda: False, 0.005)
        graph.spin_until(lambda: False, 0.3)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    counts = {t.name: t.count for t in bag_info(out).topics}
    assert counts[LATE] == 20
    assert "/rosout" not in counts
    assert "/parameter_events" not in counts
    assert f"recording {LATE}" in stderr
    assert "20" in stdout


@pytest.mark.ros
def test_record_api_follows_late_publishers_and_weaker_qos(
    graph: Graph, tmp_path: Path, ros_domain: int
) -> None:
    out = tmp_path / "api"
    results: list[Any] = []
    worker = threading.Thread(
        target=lambda: results.append(
            record(out, [API], duration=4.0, domain_id=ros_domain, log=lambda _: None)
        )
    )
    worker.start()
    try:
        graph.spin_until(lambda: False, 0.5)  # the topic appears after the recorder started
        reliable = graph.node.create_publisher(JointState, API, RELIABLE)
        assert graph.spin_until(lambda: reliable.get_subscription_count() > 0, 3.0)
        for i in range(10):
            reliable.publish(to_joint_state(_sample_1k(i), "j"))
        graph.spin_until(lambda: False, 0.1)
        # a best-effort publisher cannot feed the reliable subscription: the recorder must
        # re-subscribe best effort, which then matches both publishers
        best_effort = graph.node.create_publisher(JointState, API, SENSOR)
        assert graph.spin_until(lambda: best_effort.get_subscription_count() > 0, 3.0)
        graph.spin_until(lambda: False, 0.1)
        for i in range(10, 20):
            best_effort.publish(to_joint_state(_sample_1k(i), "j"))
    finally:
        worker.join(timeout=10)
    assert not worker.is_alive()
    (summary,) = results
    assert summary.elapsed_s >= 4.0
    assert summary.counts == {API: 20}
    assert summary.qos[API] == "best_effort, volatile"
    assert [round(s.position * 1e6) for s in iter_joint_samples(out, API)] == list(range(20))


# --- playback -----------------------------------------------------------------------------


@pytest.mark.ros
def test_play_in_order_with_recorded_spacing_scaled_by_rate(graph: Graph, tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    got = graph.listen(PA, JointState, SENSOR)
    gaps = {}
    for rate in ("1", "2"):
        got.clear()
        output = _play(graph, PA, str(bag), "--rate", rate, "--topics", PA).finish(graph, 20.0)
        assert _positions(got) == list(range(41))
        assert f"{PA}        41" in output
        gaps[rate] = statistics.median(b[0] - a[0] for a, b in itertools.pairwise(got))
    recorded = 1 / 50  # the median is robust to the odd stall of a loaded machine
    assert 0.75 * recorded < gaps["1"] < 1.5 * recorded
    assert 1.5 < gaps["1"] / gaps["2"] < 2.6


@pytest.mark.ros
def test_play_filter_remap_clock_and_start_offset(graph: Graph, tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    moved = graph.listen(QA, JointState, SENSOR)
    original = graph.listen(PA, JointState, SENSOR)
    wrenches = graph.listen(PB, WrenchStamped, RELIABLE)
    clock = graph.listen("/clock", Clock, CLOCK_QOS)
    _play(graph, QA, str(bag), "--topics", PA, "--remap", f"{PA}:={QA}", "--clock", "50",
          "--start-offset", "0.39").finish(graph, 20.0)
    assert _positions(moved) == list(range(20, 41))  # log time >= start + 0.39 s
    assert original == []
    assert wrenches == []
    times = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in clock]
    assert len(times) >= 5
    assert times == sorted(times)
    begin = round((BAG_START_S + 0.39) * 1e9)
    end = round((BAG_START_S + 0.8) * 1e9)
    assert begin <= times[0]
    assert times[-1] <= end


@pytest.mark.ros
def test_play_pause_and_resume_services(graph: Graph, tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag", n=51)
    got = graph.listen(PA, JointState, SENSOR)
    player = _play(graph, PA, str(bag), "--topics", PA)
    try:
        assert graph.spin_until(lambda: len(got) >= 10, 15.0)
        assert graph.trigger("pause").success
        assert not graph.trigger("pause").success  # already paused
        held = len(got)
        graph.spin_until(lambda: False, 0.6)
        assert len(got) <= held + 1  # at most one message that was already on its way
        assert graph.trigger("resume").success
        assert not graph.trigger("resume").success  # not paused
    finally:
        player.finish(graph, 20.0)
    graph.spin_until(lambda: len(got) >= 51, 3.0)  # the last sample may still be in flight
    assert _positions(got) == list(range(51))


@pytest.mark.ros
def test_play_loop_until_sigint(graph: Graph, tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag", n=5)
    got = graph.listen(PA, JointState, SENSOR)
    player = _play(graph, PA, str(bag), "--loop", "--topics", PA)
    try:
        assert graph.spin_until(lambda: len(got) >= 12, 15.0)
    finally:
        player.process.send_signal(signal.SIGINT)
    output = player.finish(graph, 10.0)
    positions = _positions(got)
    assert positions == [i % 5 for i in range(len(positions))]
    assert "full passes" in output


# --- info and errors through the CLI ------------------------------------------------------


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(_teleop(*args), text=True, capture_output=True, timeout=30,
                          check=False)


def test_info_and_errors_on_a_truncated_bag(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    done = _run("bag", "info", str(bag))
    assert done.returncode == 0, done.stderr
    assert f"Topic: {PA}" in done.stdout
    assert "Count: 41" in done.stdout
    broken = tmp_path / "broken"
    shutil.copytree(bag, broken)
    (mcap,) = broken.glob("*.mcap")
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    for args in (("info", str(broken)), ("play", str(broken)),
                 ("play", str(tmp_path / "missing"))):
        done = _run("bag", *args)
        assert done.returncode == 2
        assert done.stdout == ""
        assert done.stderr.startswith("teleop bag: error: ")
        assert done.stderr.count("\n") == 1
        assert "Traceback" not in done.stderr


def test_cli_rejects_bad_arguments_before_touching_ros(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _bag(tmp_path / "bag")
    cases = [
        (["play", str(bag), "--rate", "0"], "rate"),
        (["play", str(bag), "--remap", "/p/a"], "FROM:=TO"),
        (["play", str(bag), "--topics", "/nope"], "/nope"),
        (["play", str(bag), "--start-offset", "5"], "beyond"),
        (["record", str(bag), "--topics", "/x"], "exists"),
    ]
    for args, needle in cases:
        assert cli.main(["bag", *args]) == 2
        err = capsys.readouterr().err
        assert needle in err
        assert err.count("\n") == 1
