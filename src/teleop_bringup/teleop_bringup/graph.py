"""Launch-free harness of the live node graph: its processes, one context manager.

`Graph` starts the processes of a graph config (`teleop_bringup.graph_config`: single nodes by
their console script, composed sites through `teleop_container`) with the graph's DDS
environment (`teleop_bringup.processes`), waits for the topology from a probe node, sets the
common `epoch`, watches the processes while it spins the probe, and stops everything. A
process that exits on its own is a `NodeFailedError` naming it, with its last stderr lines.

Recording (`record=`): by default every process records what its own nodes publish
(`teleop_runtime.recording`, the composed recorder: every sample, log time = publish time)
and the harness merges the parts into the one bag when it stops; `recorder="process"` runs
`teleop bag record` as a separate subscriber process instead. docs/nodes.md describes the
graph, its time modes and its measured timing.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, Self

import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.client import Client
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from teleop_core.bag.merge import merge_bags
from teleop_core.errors import BagError, ConfigError, StopRequested, TeleopError
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import decode_environment, decode_joint_state, decode_wrench, ns_to_stamp
from teleop_runtime.contract import CONTROL_QOS, ENVIRONMENT_QOS, EVENT_QOS, deep
from teleop_runtime.diagnostics import DIAGNOSTICS_TOPIC
from teleop_runtime.inputs import PolledInput, destroy_inputs
from teleop_runtime.session import RECORD_VARIABLE, Session

from teleop_bringup.bag_tools import record_command
from teleop_bringup.graph_config import (
    GraphConfig,
    Layout,
    NodeSpec,
    ProcessSpec,
    list_configs,
    load_config,
)
from teleop_bringup.processes import (
    DEFAULT_DOMAIN_ID,
    LOCALHOST_PARTICIPANT_IDS,
    PROFILE_VARIABLE,
    SIGINT_TIMEOUT_S,
    UDP_DISCOVERY_RANGE,
    ManagedProcess,
    NodeFailedError,
    clean_dead_ports,
    default_domain_id,
    executable_path,
    fastdds_profile,
    fastdds_udp_profile,
    graph_environment,
    realtime_permitted,
    stop_processes,
)
from teleop_core import topics

CONTAINER = "teleop_container"
"""The console script that hosts a composed process (`teleop_runtime.container`)."""
RESTART_PARTICIPANT_IDS = range(LOCALHOST_PARTICIPANT_IDS - 1, LOCALHOST_PARTICIPANT_IDS // 2 - 1,
                                -1)
"""Participant ids of restarted processes, one each, from the top of those discovered on
localhost down (31 … 16); the graph's own processes take the lowest free ones."""
PENDING_EPOCH = 1.0e12
"""`epoch` the start nodes are launched with: a time far ahead, so their scenario waits."""
START_DELAY_S = 0.2
"""The scenario starts this long (probe clock) after the graph was found connected."""
PROBE_NAME = "teleop_graph_probe"
RECORDER_NAME = "teleop_bag_recorder"
"""Node name of `teleop bag record` (teleop_bringup.bag_tools). The recorder runs with normal
scheduling: under SCHED_FIFO it would push the real-time share past the kernel's throttling
limit (95 %) and stall the whole chain."""
POLL_S = 0.02
"""Longest probe spin between two process checks (s)."""
MATCH_TIMEOUT_S = 10.0
"""How long `observe` waits for its subscriptions to match the graph's publishers (s)."""
RESEND_S = 1.0
"""A parameter request unanswered this long is sent again (s). Fast DDS drops a service's
response when the server has not yet matched the client's response reader (it waits 100 ms,
then gives up: ros2/rmw_fastrtps#390); setting a parameter is idempotent, so resending is
safe."""
RecorderKind = Literal["composed", "process"]
"""Who records: every process its own publications (merged at the end), or a subscriber."""


Overrides = Mapping[str, Mapping[str, Any]]
"""Parameter overrides: node name (/ns/name) → parameter → value (YAML-typed: 0.1, not 0)."""


@dataclass
class GraphResult:
    """How the processes ended: exit status per process and how they were stopped."""

    status: dict[str, int | None] = field(default_factory=dict)
    escalated: dict[str, str] = field(default_factory=dict)
    unreadable: dict[str, str] = field(default_factory=dict)
    """Recorded parts (process name) that could not be read whole, and why: what they held up
    to the damage is in the bag, the part is kept in the run directory."""


class Graph:
    """The live graph of a config: ``with Graph(load_config("default")) as g: g.run(10)``."""

    def __init__(
        self,
        config: GraphConfig,
        *,
        domain_id: int | None = None,
        overrides: Overrides | None = None,
        run_dir: Path | None = None,
        record: Path | None = None,
        record_topics: Sequence[str] | None = None,
        realtime: bool | None = None,
        stop: threading.Event | None = None,
        layout: Layout = "composed",
        recorder: RecorderKind = "composed",
        udp_only: Collection[str] = (),
    ) -> None:
        self.config = config
        self.stop_requested = stop
        """Set (e.g. by `teleop_runtime.session.stop_on_signals`) to end the current spin
        with `StopRequested`."""
        self.domain_id = default_domain_id() if domain_id is None else domain_id
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"ROS domain id {self.domain_id} must be in [0, 232]")
        config = config.with_layout(layout)
        self.config = config
        nodes = {n.node for n in config.nodes}
        unknown = set(overrides or {}) - nodes
        if unknown:
            raise ConfigError(f"overrides name unknown nodes {', '.join(sorted(unknown))}; "
                              f"nodes: {', '.join(sorted(nodes))}")
        self.overrides = {k: dict(v) for k, v in (overrides or {}).items()}
        self._own_dir = run_dir is None
        self.run_dir = Path(tempfile.mkdtemp(prefix="teleop-graph-")) if run_dir is None \
            else run_dir
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.record = record
        self.record_topics = record_topics if record_topics is not None else config.record
        if recorder not in ("composed", "process"):
            raise ConfigError(f"recorder must be composed or process, got {recorder!r}")
        self.recorder: RecorderKind = recorder
        self.recorded: dict[str, int] = {}
        """Messages per topic in the merged bag (composed recorder), after `stop`."""
        profile = None
        if PROFILE_VARIABLE not in os.environ:
            profile = self.run_dir / "fastdds.xml"
            profile.write_text(fastdds_profile(), encoding="utf-8")
        self.env = graph_environment(self.domain_id, profile)
        self._restart_ids = iter(RESTART_PARTICIPANT_IDS)
        names = {p.name for p in config.processes}
        if not set(udp_only) <= names:
            raise ConfigError(f"udp_only names unknown processes "
                              f"{', '.join(sorted(set(udp_only) - names))}; processes: "
                              f"{', '.join(sorted(names))}")
        self.udp_only = frozenset(udp_only)
        """Processes on UDP over loopback only (`fastdds_udp_profile`): those a caller kills."""
        self.processes: dict[str, ManagedProcess] = {}
        wanted = config.realtime if realtime is None else realtime
        top = max((p.priority for p in config.processes), default=0)
        self.realtime = wanted and top > 0 and realtime_permitted(top)
        self.notes: list[str] = []
        """What the caller should tell the user (e.g. real-time scheduling not permitted)."""
        if wanted and top > 0 and not self.realtime:
            self.notes.append(
                f"SCHED_FIFO (priority up to {top}) is not permitted for this user: running "
                "with normal scheduling; expect more timing jitter (docs/nodes.md)")
        self.epoch: float | None = None
        self.result = GraphResult()
        self._session: Session | None = None
        self._node: Node | None = None
        self._parameter_clients: dict[str, Client] = {}
        self._parts: list[Path] = []

    # -- processes ------------------------------------------------------------------------

    def _overrides_file(self) -> Path | None:
        """The overrides as a params file, replaced atomically and only when they changed:
        processes spawned earlier may be reading it (seen: a node reading it empty while it
        was rewritten for the next spawn, and running on its defaults)."""
        if not self.overrides:
            return None
        path = self.run_dir / "overrides.params.yaml"
        doc = {node: {"ros__parameters": values} for node, values in self.overrides.items()}
        text = yaml.safe_dump(doc, sort_keys=False)
        if not (path.exists() and path.read_text(encoding="utf-8") == text):
            partial = path.with_name(path.name + ".partial")
            partial.write_text(text, encoding="utf-8")
            os.replace(partial, path)
        return path

    def _start_params(self, spec: ProcessSpec) -> Path | None:
        """The `epoch` of the start nodes of `spec` as its own params file (by node name)."""
        starts = [n.node for n in spec.nodes if n.node in self.config.start]
        if not starts:
            return None
        epoch = self.epoch if self.epoch is not None else PENDING_EPOCH
        path = self.run_dir / f"{spec.name}.start.params.yaml"
        doc = {node: {"ros__parameters": {"epoch": epoch}} for node in starts}
        partial = path.with_name(path.name + ".partial")
        partial.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
        os.replace(partial, path)
        return path

    def argv(self, spec: ProcessSpec) -> list[str]:
        """The command line of one process: a node's console script, or `teleop_container`
        with the nodes it composes."""
        if spec.composed:
            argv = [executable_path(CONTAINER), *(f"--node={n.executable}:{n.node}"
                                                  for n in spec.nodes), "--ros-args"]
        else:
            (node,) = spec.nodes
            argv = [executable_path(node.executable), *spec.args, "--ros-args",
                    "-r", f"__ns:={node.namespace}", "-r", f"__node:={node.basename}"]
        files = [*self.config.params, *spec.params, self._overrides_file(),
                 self._start_params(spec)]
        for f in files:
            if f is not None:
                argv += ["--params-file", str(f)]
        if self.config.time == "sim":
            argv += ["-p", "use_sim_time:=true"]
        return argv

    def _part(self, spec: ProcessSpec) -> Path:
        assert self.record is not None
        return self.run_dir / "recording" / spec.name

    def _spawn(self, spec: ProcessSpec, participant_id: int | None = None) -> ManagedProcess:
        env = dict(self.env)
        if PROFILE_VARIABLE not in os.environ and (spec.name in self.udp_only
                                                   or participant_id is not None):
            udp = spec.name in self.udp_only
            profile = self.run_dir / (f"fastdds.{spec.name}.{'udp' if udp else 'shm'}."
                                      f"{'auto' if participant_id is None else participant_id}"
                                      ".xml")
            profile.write_text((fastdds_udp_profile if udp else fastdds_profile)(participant_id),
                               encoding="utf-8")
            env[PROFILE_VARIABLE] = str(profile)
            if udp:
                env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = UDP_DISCOVERY_RANGE
        if self.record is not None and self.recorder == "composed":
            part = self._part(spec)
            if part.exists():  # a restarted process: keep what its first run recorded
                part = part.with_name(f"{part.name}.{len(list(part.parent.glob(part.name + '*')))}")
            part.parent.mkdir(parents=True, exist_ok=True)
            env = {**env, RECORD_VARIABLE: str(part)}
            self._parts.append(part)
        proc = ManagedProcess(spec.name, self.argv(spec), env, self.run_dir,
                              spec.nice, spec.priority if self.realtime else 0)
        proc.start()
        self.processes[spec.name] = proc
        return proc

    def start(self) -> None:
        """Remove the ports dead processes left on the domain (`clean_dead_ports`), start the
        probe, then every process (and the recorder process when asked)."""
        clean_dead_ports(self.domain_id)
        self._start_probe()
        try:
            for spec in self.config.processes:
                self._spawn(spec)
            if self.record is not None and self.recorder == "process":
                self._start_recorder(self.record)
        except BaseException:
            self.stop()
            raise

    def _start_recorder(self, out: Path) -> None:
        argv = record_command(out, self.record_topics, domain_id=self.domain_id,
                              use_sim_time=self.config.time == "sim")
        proc = ManagedProcess("recorder", argv, self.env, self.run_dir)
        proc.start()
        self.processes["recorder"] = proc

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send `sig` to process `name` and wait for it to exit (a deliberate fault)."""
        proc = self._process(name)
        proc.stopping = True
        proc.signal(sig)
        if proc.popen is not None:
            proc.popen.wait(timeout=SIGINT_TIMEOUT_S)

    def restart(self, name: str) -> None:
        """Start process `name` again (with the graph's epoch if it hosts a start node), as a
        Fast DDS participant with an id of its own (`RESTART_PARTICIPANT_IDS`): after a SIGKILL
        the dead participant's id, and with it its shared-memory ports, is free again, and a
        process that takes them over can end up on other segments than its peers
        (docs/nodes.md, "The harness"). With the caller's own profile, Fast DDS chooses."""
        self._process(name)
        participant_id = None
        if PROFILE_VARIABLE not in os.environ:
            participant_id = next(self._restart_ids, None)
            if participant_id is None:
                raise TeleopError(f"cannot restart {name}: the graph restarted processes "
                                  f"{len(RESTART_PARTICIPANT_IDS)} times, every participant "
                                  "id kept for restarts is taken")
        self._spawn(self.config.process(name), participant_id)

    def _process(self, name: str) -> ManagedProcess:
        proc = self.processes.get(name)
        if proc is None:
            raise ConfigError(f"no process {name!r}; processes: {', '.join(self.processes)}")
        return proc

    def check(self) -> None:
        """NodeFailedError if a process that should run has exited."""
        for proc in self.processes.values():
            status = proc.poll()
            if status is not None and not proc.stopping:
                proc.stopping = True
                tail = proc.stderr_tail()
                raise NodeFailedError(
                    f"process {proc.name} ({Path(proc.argv[0]).name}) exited "
                    f"with status {status}" + (f"; last stderr lines:\n{tail}" if tail else ""))

    def stop(self) -> GraphResult:
        """Stop the recorder, then every process; shut the probe down. Idempotent."""
        recorder = self.processes.get("recorder")
        if recorder is not None:
            stop_processes([recorder])
        stop_processes([p for n, p in self.processes.items() if n != "recorder"])
        for name, proc in self.processes.items():
            self.result.status[name] = proc.poll()
            if proc.escalated:
                self.result.escalated[name] = proc.escalated
        self._stop_probe()
        if self._parts and self.record is not None:
            parts, self._parts = [p for p in self._parts if p.exists()], []

            def unreadable(part: Path, exc: BagError) -> None:
                self.result.unreadable[part.name] = str(exc)

            self.recorded = merge_bags(parts, self.record, self.record_topics, unreadable)
            for part in parts:
                if part.name not in self.result.unreadable:
                    shutil.rmtree(part, ignore_errors=True)
        return self.result

    # -- probe ----------------------------------------------------------------------------

    def _start_probe(self) -> None:
        """The probe's session, created with the children's discovery range and profile."""
        keys = ("ROS_AUTOMATIC_DISCOVERY_RANGE", PROFILE_VARIABLE)
        self._session = Session(PROBE_NAME, domain_id=self.domain_id,
                                environment={k: self.env[k] for k in keys if k in self.env},
                                stop=self.stop_requested)
        self._node = rclpy.create_node(
            PROBE_NAME, context=self._session.context,
            parameter_overrides=[Parameter("use_sim_time", value=self.config.time == "sim")],
        )
        self._session.add(self._node)

    def _stop_probe(self) -> None:
        if self._session is not None:
            if self._node is not None:
                destroy_inputs(self._node)  # `observe`'s polled topics
            self._session.close()
            self._session = None
            self._node = None

    @property
    def node(self) -> Node:
        """The probe node (same domain as the graph): subscribe to what you want to watch."""
        if self._node is None:
            raise TeleopError("the graph is not running")
        return self._node

    def add_wake(self, wake: Callable[[], float]) -> None:
        """Run `wake` at every probe spin (before its callbacks; `teleop_runtime.session`)."""
        if self._session is None:
            raise TeleopError("the graph is not running")
        self._session.add_wake(wake)

    def now(self) -> float:
        """The probe's ROS time (s): system time, or /clock in sim-time configs."""
        return ns_to_stamp(self.node.get_clock().now().nanoseconds)

    def spin_once(self, timeout: float) -> None:
        """Process probe callbacks for at most `timeout` s (wall), then check the processes;
        StopRequested once the stop flag is set."""
        assert self._session is not None
        end = time.monotonic() + max(0.0, timeout)
        while True:
            self._session.spin_once(max(0.0, min(POLL_S, end - time.monotonic())))
            if not self._session.ok():
                raise StopRequested("stop requested")
            if time.monotonic() >= end:
                break
        self.check()

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> float:
        """Spin until `done()`; TeleopError naming `what` after `timeout` s. Returns wall s."""
        start = time.monotonic()
        while not done():
            if time.monotonic() - start > timeout:
                raise TeleopError(f"timed out after {timeout:g} s waiting for {what}")
            self.spin_once(POLL_S)
        return time.monotonic() - start

    def run(self, seconds: float) -> None:
        """Spin the probe and watch the processes for `seconds` of wall time."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0.0:
            self.spin_once(min(left, 0.1))

    # -- connection and start -------------------------------------------------------------

    def missing(self) -> list[str]:
        """Expected connections not (yet) in the graph, as text; empty when connected."""
        node = self.node
        out = []
        for topic, (pubs, subs) in self.config.expect.items():
            have_pubs = sum(1 for i in node.get_publishers_info_by_topic(topic)
                            if i.node_name != PROBE_NAME)
            have_subs = sum(1 for i in node.get_subscriptions_info_by_topic(topic)
                            if i.node_name != PROBE_NAME)
            if have_pubs < pubs or have_subs < subs:
                out.append(f"{topic}: {have_pubs}/{pubs} publishers, {have_subs}/{subs} "
                           "subscribers")
        return out

    def _not_recorded(self) -> list[str]:
        """Published topics to record that the recorder process has not subscribed to yet."""
        if self.record is None or self.recorder != "process":
            return []
        node = self.node
        wanted = self.record_topics
        if wanted is None:
            wanted = [name for name, _ in node.get_topic_names_and_types()]
        out = []
        for topic in wanted:
            publishers = [i for i in node.get_publishers_info_by_topic(topic)
                          if i.node_name not in (PROBE_NAME, RECORDER_NAME)]
            if publishers and not any(
                    i.node_name == RECORDER_NAME
                    for i in node.get_subscriptions_info_by_topic(topic)):
                out.append(f"{topic}: not recorded yet")
        return out

    def wait_connected(self, timeout: float = 30.0) -> float:
        """Wait until every expected connection exists (and the recorder subscribes to what
        it records); returns the wall seconds it took."""
        start = time.monotonic()
        # The start nodes' parameter clients now: their discovery (request and response
        # endpoints) completes while the rest connects, before `start_scenario` calls them.
        starters = [self._parameter_client(name) for name in self.config.start]
        while missing := self.missing() + self._not_recorded() + [
                f"{c.srv_name}: not ready" for c in starters if not c.service_is_ready()]:
            if time.monotonic() - start > timeout:
                raise TeleopError(f"graph not connected after {timeout:g} s: "
                                  + "; ".join(missing))
            self.spin_once(0.05)
        if self.config.time == "sim":
            self.spin_until(lambda: self.now() > 0.0, timeout, "/clock")
        return time.monotonic() - start

    def start_scenario(self, delay: float = START_DELAY_S, timeout: float = 10.0) -> float:
        """Set a common `epoch` (probe clock + delay) on the start nodes; returns it."""
        epoch = self.now() + delay
        for node_name in self.config.start:
            self.set_parameters(node_name, {"epoch": epoch}, timeout)
        self.epoch = epoch
        return epoch

    def set_parameters(
        self, node_name: str, values: Mapping[str, Any], timeout: float = 10.0
    ) -> list[SetParametersResult]:
        """Set parameters on a graph node through its parameter service; the results."""
        client = self._parameter_client(node_name)
        start = time.monotonic()
        self.spin_until(client.service_is_ready, timeout,
                        f"the parameter service of {node_name}")
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        futures = [client.call_async(request)]
        while not any(f.done() for f in futures):
            waited = time.monotonic() - start
            if waited > timeout:
                raise TeleopError(f"timed out after {timeout:g} s waiting for set_parameters "
                                  f"on {node_name} ({len(futures)} requests sent)")
            if waited > RESEND_S * len(futures):
                futures.append(client.call_async(request))
            self.spin_once(POLL_S)
        response = next(f for f in futures if f.done()).result()
        for future in futures:
            if not future.done():
                client.remove_pending_request(future)
        if response is None:
            raise TeleopError(f"set_parameters on {node_name}: no response")
        return list(response.results)

    def _parameter_client(self, node_name: str) -> Client:
        """The probe's (cached) client of `node_name`'s set_parameters service."""
        client = self._parameter_clients.get(node_name)
        if client is None:
            client = self.node.create_client(SetParameters, f"{node_name}/set_parameters")
            self._parameter_clients[node_name] = client
        return client

    def trigger(self, service: str, timeout: float = 10.0) -> tuple[bool, str]:
        """Call a std_srvs/Trigger service of the graph: (success, message)."""
        client = self.node.create_client(Trigger, service)
        try:
            self.spin_until(client.service_is_ready, timeout, f"the service {service}")
            future = client.call_async(Trigger.Request())
            self.spin_until(future.done, timeout, f"{service} to answer")
            response = future.result()
            if response is None:
                raise TeleopError(f"{service}: no response")
            return bool(response.success), str(response.message)
        finally:
            self.node.destroy_client(client)

    # -- context manager ------------------------------------------------------------------

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> Literal[False]:
        self.stop()
        if self._own_dir and exc_type is None and not self.result.unreadable:
            shutil.rmtree(self.run_dir, ignore_errors=True)
        return False

    def recording_notes(self) -> list[str]:
        """One line per recorded part that could not be read whole (after `stop`)."""
        return [f"the recording of process {name} breaks off ({why}): the bag holds it up to "
                f"there; the part is kept in {self.run_dir / 'recording' / name}"
                for name, why in self.result.unreadable.items()]


@dataclass
class Observation:
    """What the probe saw on the watched topics, in arrival order.

    `joint[topic]`: JointSamples; `wrench[topic]`: (stamp, force.x); `environment[topic]`:
    EnvironmentEstimates.
    """

    joint: dict[str, list[JointSample]] = field(default_factory=dict)
    wrench: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    environment: dict[str, list[EnvironmentEstimate]] = field(default_factory=dict)


def observe(
    graph: Graph,
    joint: Sequence[str] = (),
    wrench: Sequence[str] = (),
    environment: Sequence[str] = (),
) -> Observation:
    """Log these topics (control QoS; environment: its QoS) as the probe spins; returns once
    every topic with a publisher in the graph has matched the probe (TeleopError after
    `MATCH_TIMEOUT_S`), so that what follows is observed.

    The topics are polled (`teleop_runtime.inputs.PolledInput`, their QoS with a history of
    `SAMPLE_DEPTH`), drained at every probe spin: a callback per message would cost the test
    process ~100 µs each, and several 1 kHz topics would take a core from the graph under
    test."""
    node = graph.node
    obs = Observation()
    streams: list[tuple[PolledInput, Callable[[bytes], Any], list[Any]]] = []

    def add(msg_class: type, topic: str, qos: QoSProfile, decode: Callable[[bytes], Any],
            out: list[Any]) -> None:
        streams.append((PolledInput(node, msg_class, topic, deep(qos), time.time), decode, out))

    for topic in joint:
        add(JointState, topic, CONTROL_QOS, decode_joint_state, obs.joint.setdefault(topic, []))
    for topic in wrench:
        add(WrenchStamped, topic, EVENT_QOS, decode_wrench, obs.wrench.setdefault(topic, []))
    for topic in environment:
        add(JointState, topic, ENVIRONMENT_QOS, decode_environment,
            obs.environment.setdefault(topic, []))

    def drain() -> float:
        for stream, decode, out in streams:
            for data, _ in stream.take():
                try:
                    out.append(decode(data))
                except ValueError:
                    continue
        return POLL_S

    graph.add_wake(drain)

    def unmatched() -> list[str]:
        return [stream.topic for stream, _, _ in streams if stream.publisher_count() == 0
                and any(i.node_name != PROBE_NAME
                        for i in node.get_publishers_info_by_topic(stream.topic))]

    graph.spin_until(lambda: not unmatched(), MATCH_TIMEOUT_S,
                     "the probe's subscriptions to match their publishers")
    return obs


def watch(graph: Graph) -> dict[str, dict[str, str]]:
    """Keep the latest /diagnostics and /channel/statistics status of every node, by name."""
    latest: dict[str, dict[str, str]] = {}

    def on(msg: DiagnosticArray) -> None:
        for s in msg.status:
            latest[s.name] = {kv.key: kv.value for kv in s.values}

    for topic in (DIAGNOSTICS_TOPIC, topics.CHANNEL_STATISTICS):
        graph.node.create_subscription(DiagnosticArray, topic, on, EVENT_QOS)
    return latest


__all__ = [
    "DEFAULT_DOMAIN_ID",
    "Graph",
    "GraphConfig",
    "GraphResult",
    "ManagedProcess",
    "NodeFailedError",
    "NodeSpec",
    "Observation",
    "ProcessSpec",
    "default_domain_id",
    "list_configs",
    "load_config",
    "observe",
    "stop_processes",
    "watch",
]
