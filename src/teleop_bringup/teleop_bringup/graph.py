"""Launch-free harness of the live node graph: every node its own process, one context manager.

A *graph config* (``config/<name>.yaml``) lists the processes (console script and node name),
the ROS 2 params files they all get, the nodes whose scenario clock (`epoch`) is started once
the graph is connected, the topology that counts as connected, and the time mode::

    description: one line
    extends: default            # optional: inherit everything, params are appended
    time: real                  # real | sim (every process gets use_sim_time)
    params: [default.params.yaml]
    processes:                  # nice (optional, 0-19): lower priority, e.g. the estimator
      - {name: master_sim, executable: teleop_sim_node, node: /master/sim, priority: 30}
      - {name: drive, executable: teleop_emulated_drive, node: /sim, args: [--operator]}
    start: [/master/sim]
    realtime: true              # SCHED_FIFO at each process's `priority`, where permitted
    expect: {/master/device/state: [1, 1]}   # topic: [publishers, subscribers] at least
    record: [/master/device/state]           # what --record records (default: everything)

`Graph` starts the processes in their own session with the chosen ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the Fast DDS profile `FASTDDS_PROFILE` (and
PR_SET_PDEATHSIG, so no process outlives the harness; SCHED_FIFO where the config asks and the
user may), waits for the topology from a probe node, sets the common `epoch`, watches the
processes while it spins the probe, and stops everything with SIGINT, then SIGTERM, then SIGKILL
(after asking for the Python stacks of what still runs: `STACK_DUMP_SIGNAL`). A process that
exits on its own is a `NodeFailedError` naming it, with its last stderr lines. docs/nodes.md
describes the graph, its time modes and its measured timing.
"""

from __future__ import annotations

import ctypes
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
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
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from teleop_core.contract import CONTROL_QOS, ENVIRONMENT_QOS, EVENT_QOS, from_environment_msg
from teleop_core.errors import ConfigError, TeleopError
from teleop_core.node_runtime import (
    DIAGNOSTICS_TOPIC,
    STACK_DUMP_SIGNAL,
    decode_joint_state,
    decode_wrench,
)
from teleop_core.samples import EnvironmentEstimate, JointSample

from teleop_bringup.bag_tools import record_command
from teleop_core import topics

DEFAULT_DOMAIN_ID = 42
"""ROS_DOMAIN_ID of the graph when neither the caller nor the environment chooses one."""
PENDING_EPOCH = 1.0e12
"""`epoch` the start nodes are launched with: a time far ahead, so their scenario waits."""
START_DELAY_S = 0.2
"""The scenario starts this long (probe clock) after the graph was found connected."""
PROBE_NAME = "teleop_graph_probe"
RECORDER_NAME = "teleop_bag_recorder"
"""Node name of `teleop bag record` (teleop_bringup.bag_tools). The recorder runs with normal
scheduling: under SCHED_FIFO it would push the real-time share past the kernel's throttling
limit (95 %) and stall the whole chain."""
STDERR_TAIL = 15
"""Lines of a failed process's stderr quoted in the report."""
SIGINT_TIMEOUT_S = 5.0
SIGTERM_TIMEOUT_S = 3.0
STACK_DUMP_WAIT_S = 0.3
"""Time a hanging process gets to write its stacks (STACK_DUMP_SIGNAL) before SIGKILL (s)."""
POLL_S = 0.02
"""Longest probe spin between two process checks (s)."""
_PR_SET_PDEATHSIG = 1
_prctl = ctypes.CDLL(None, use_errno=True).prctl
"""Resolved here, so that the child between fork and exec only makes the system call."""


def config_dirs() -> list[Path]:
    """Where named configs are looked for: the source tree, then the installed share dir."""
    here = Path(__file__).resolve().parent.parent / "config"
    share = Path(sys.prefix) / "share" / "teleop_bringup" / "config"
    return [d for d in (here, share) if d.is_dir()]


def list_configs() -> list[str]:
    """Names of the graph configs found (files with a `processes` list or an `extends`)."""
    names: set[str] = set()
    for d in config_dirs():
        for path in d.glob("*.yaml"):
            if path.name.endswith(".params.yaml"):
                continue
            names.add(path.stem)
    return sorted(names)


@dataclass(frozen=True)
class ProcessSpec:
    """One process of the graph: a console script running one node."""

    name: str
    executable: str
    node: str
    """Fully qualified node name, e.g. /master/sim (sets __ns and __node)."""
    params: tuple[Path, ...] = ()
    """Params files of this process only (after the graph's)."""
    nice: int = 0
    """Scheduling niceness added to the process (0: as the harness; > 0: yields the CPU to
    the real-time chain, e.g. for the estimator, whose output is decimated)."""
    priority: int = 0
    """SCHED_FIFO priority (1-99) when the graph runs real-time scheduling; 0: normal."""
    args: tuple[str, ...] = ()
    """Program arguments before `--ros-args` (e.g. the options of `teleop_emulated_drive`)."""

    @property
    def namespace(self) -> str:
        """The node's namespace."""
        return self.node.rsplit("/", 1)[0] or "/"

    @property
    def basename(self) -> str:
        """The node's name without namespace."""
        return self.node.rsplit("/", 1)[1]


@dataclass(frozen=True)
class GraphConfig:
    """A parsed graph config (see the module docstring)."""

    name: str
    path: Path
    description: str
    time: Literal["real", "sim"]
    params: tuple[Path, ...]
    processes: tuple[ProcessSpec, ...]
    start: tuple[str, ...]
    expect: Mapping[str, tuple[int, int]]
    record: tuple[str, ...] | None
    realtime: bool = False
    """Run the processes with a `priority` under SCHED_FIFO, where permitted."""

    def process(self, name: str) -> ProcessSpec:
        """The process called `name` (ConfigError listing the names)."""
        for p in self.processes:
            if p.name == name:
                return p
        raise ConfigError(
            f"config {self.name}: no process {name!r}; "
            f"processes: {', '.join(p.name for p in self.processes)}")


def _resolve_config_path(name_or_file: str | Path) -> Path:
    candidate = Path(name_or_file)
    if candidate.suffix in (".yaml", ".yml") or candidate.exists():
        if not candidate.is_file():
            raise ConfigError(f"graph config {candidate}: no such file")
        return candidate.resolve()
    for d in config_dirs():
        path = d / f"{name_or_file}.yaml"
        if path.is_file():
            return path
    raise ConfigError(
        f"unknown graph config {str(name_or_file)!r}; known: {', '.join(list_configs())}")


def _load_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"graph config {path}: cannot read: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"graph config {path}: expected a mapping at the top level")
    return data


def _strings(path: Path, data: Mapping[str, Any], key: str) -> list[str]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"graph config {path}: {key} must be a list of strings")
    return list(value)


def _params_file(path: Path, name: str) -> Path:
    file = (path.parent / name).resolve()
    if not file.is_file():
        raise ConfigError(f"graph config {path}: params file {name} not found")
    return file


_KEYS = {"description", "extends", "time", "params", "processes", "start", "expect", "record",
         "realtime"}


def load_config(name_or_file: str | Path, _seen: tuple[Path, ...] = ()) -> GraphConfig:
    """A graph config by name (config/<name>.yaml) or path; ConfigError says what is wrong."""
    path = _resolve_config_path(name_or_file)
    if path in _seen:
        raise ConfigError(f"graph config {path}: `extends` loops")
    data = _load_yaml(path)
    unknown = set(data) - _KEYS
    if unknown:
        raise ConfigError(f"graph config {path}: unknown keys {', '.join(sorted(unknown))}")
    base = load_config(str(data["extends"]), (*_seen, path)) if "extends" in data else None
    params = tuple(_params_file(path, n) for n in _strings(path, data, "params"))
    processes: tuple[ProcessSpec, ...] = base.processes if base else ()
    if "processes" in data:
        raw = data["processes"]
        if not isinstance(raw, list):
            raise ConfigError(f"graph config {path}: processes must be a list")
        specs = []
        for entry in raw:
            if not isinstance(entry, dict) or not {"name", "executable", "node"} <= set(entry):
                raise ConfigError(
                    f"graph config {path}: each process needs name, executable and node")
            nice, priority = entry.get("nice", 0), entry.get("priority", 0)
            if not (isinstance(nice, int) and 0 <= nice <= 19):
                raise ConfigError(f"graph config {path}: nice must be an integer in [0, 19]")
            if not (isinstance(priority, int) and 0 <= priority <= 99):
                raise ConfigError(f"graph config {path}: priority must be an integer in "
                                  "[0, 99]")
            node = str(entry["node"])
            args = entry.get("args", [])
            if not (isinstance(args, list) and all(isinstance(a, str) for a in args)):
                raise ConfigError(f"graph config {path}: args of {node} must be a list of "
                                  "strings")
            if not node.startswith("/") or node.endswith("/"):
                raise ConfigError(f"graph config {path}: node {node!r} must be /ns/name")
            specs.append(ProcessSpec(
                str(entry["name"]), str(entry["executable"]), node,
                tuple(_params_file(path, n) for n in _strings(path, entry, "params")), nice,
                priority, tuple(args)))
        processes = tuple(specs)
    names = [p.name for p in processes]
    if not processes or len(set(names)) != len(names):
        raise ConfigError(f"graph config {path}: needs processes with distinct names")
    time_mode = data.get("time", base.time if base else "real")
    if time_mode not in ("real", "sim"):
        raise ConfigError(f"graph config {path}: time must be real or sim, got {time_mode!r}")
    expect: dict[str, tuple[int, int]] = dict(base.expect) if base else {}
    for topic, counts in (data.get("expect") or {}).items():
        if not (isinstance(counts, list) and len(counts) == 2
                and all(isinstance(c, int) and c >= 0 for c in counts)):
            raise ConfigError(
                f"graph config {path}: expect {topic}: needs [publishers, subscribers]")
        expect[str(topic)] = (counts[0], counts[1])
    nodes = {p.node for p in processes}
    start = tuple(_strings(path, data, "start")) if "start" in data else (
        base.start if base else ())
    if set(start) - nodes:
        raise ConfigError(f"graph config {path}: start names unknown nodes "
                          f"{', '.join(sorted(set(start) - nodes))}")
    record = (tuple(_strings(path, data, "record")) if "record" in data
              else base.record if base else None)
    realtime = data.get("realtime", base.realtime if base else False)
    if not isinstance(realtime, bool):
        raise ConfigError(f"graph config {path}: realtime must be true or false")
    return GraphConfig(
        name=path.stem,
        path=path,
        description=str(data.get("description", base.description if base else "")),
        time=time_mode,
        params=(*(base.params if base else ()), *params),
        processes=processes,
        start=start,
        expect=expect,
        record=record,
        realtime=realtime,
    )


class NodeFailedError(TeleopError):
    """A process of the graph exited while it should have been running."""


def realtime_permitted(priority: int) -> bool:
    """Whether this user may run processes under SCHED_FIFO at `priority` (root, or an
    RLIMIT_RTPRIO that allows it, e.g. from /etc/security/limits.conf)."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return os.geteuid() == 0 or soft == resource.RLIM_INFINITY or soft >= priority


def _child_setup(nice: int, priority: int) -> Callable[[], None]:
    """What runs in the child before exec: lower its priority by `nice` or put it under
    SCHED_FIFO at `priority`, and get SIGKILL when the harness dies, whatever way it dies."""
    param = os.sched_param(priority)

    def setup() -> None:
        if nice:
            os.nice(nice)
        if priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, param)
        _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    return setup


def _executable(name: str) -> str:
    local = Path(sys.executable).parent / name
    if local.is_file():
        return str(local)
    found = shutil.which(name)
    if found is None:
        raise ConfigError(f"executable {name!r} not found (run scripts/bootstrap.sh)")
    return found


class ManagedProcess:
    """One child process with its logs; stop escalates SIGINT → SIGTERM → SIGKILL."""

    def __init__(
        self, name: str, argv: Sequence[str], env: Mapping[str, str], logs: Path,
        nice: int = 0, priority: int = 0,
    ) -> None:
        self.name = name
        self.nice = nice
        self.priority = priority
        self.argv = list(argv)
        self.env = dict(env)
        self.stdout_path = logs / f"{name}.stdout"
        self.stderr_path = logs / f"{name}.stderr"
        self.popen: subprocess.Popen[bytes] | None = None
        self.stopping = False
        self.escalated = ""

    def start(self) -> None:
        """Spawn the process in its own session (it dies with the harness)."""
        with self.stdout_path.open("ab") as out, self.stderr_path.open("ab") as err:
            self.popen = subprocess.Popen(
                self.argv, env=self.env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                # Only nice, sched_setscheduler and prctl run in the child before exec (no locks).
                start_new_session=True, preexec_fn=_child_setup(self.nice, self.priority),  # noqa: PLW1509
            )
        self.stopping = False
        self.escalated = ""

    @property
    def pid(self) -> int | None:
        """Process id while started."""
        return self.popen.pid if self.popen is not None else None

    def poll(self) -> int | None:
        """Exit status, or None while running (or never started)."""
        return self.popen.poll() if self.popen is not None else None

    def running(self) -> bool:
        """True while the process is alive."""
        return self.popen is not None and self.popen.poll() is None

    def signal(self, sig: int) -> None:
        """Send `sig` if running."""
        if self.running():
            assert self.popen is not None
            self.popen.send_signal(sig)

    def stderr_tail(self, lines: int = STDERR_TAIL) -> str:
        """The last lines of the process's stderr."""
        try:
            text = self.stderr_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.rstrip().splitlines()[-lines:])


def stop_processes(processes: Sequence[ManagedProcess]) -> None:
    """SIGINT all, wait; SIGTERM the rest, wait; SIGKILL the rest. Always reaps every child."""
    live = [p for p in processes if p.running()]
    for p in live:
        p.stopping = True
    for sig, timeout, label in ((signal.SIGINT, SIGINT_TIMEOUT_S, ""),
                                (signal.SIGTERM, SIGTERM_TIMEOUT_S, "SIGTERM"),
                                (signal.SIGKILL, math.inf, "SIGKILL")):
        live = [p for p in live if p.running()]
        if not live:
            break
        if sig == signal.SIGKILL:  # first the stacks of what hangs, into its stderr log
            for p in live:
                p.signal(STACK_DUMP_SIGNAL)
            time.sleep(STACK_DUMP_WAIT_S)
        for p in live:
            if label:
                p.escalated = label
            p.signal(sig)
        deadline = time.monotonic() + timeout
        while any(p.running() for p in live) and time.monotonic() < deadline:
            time.sleep(0.01)
    for p in processes:
        if p.popen is not None:
            p.popen.wait()


FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>teleop_shm</transport_id>
      <type>SHM</type>
      <healthy_check_timeout_ms>50</healthy_check_timeout_ms>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>teleop_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="teleop_graph" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>teleop_shm</transport_id>
        <transport_id>teleop_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
"""Fast DDS participant profile of the graph: the builtin transports (shared memory, UDP),
with the shared-memory port health check cut from 1 s to 50 ms. When a process dies with a
full port (SIGKILL), the writers to it otherwise block for that health check, which stalls a
1 kHz controller for a second (docs/nodes.md). Not used when the caller chose a profile."""
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def _env(domain_id: int, profile: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    if profile is not None:
        env[PROFILE_VARIABLE] = str(profile)
    return env


def default_domain_id() -> int:
    """ROS_DOMAIN_ID from the environment, else the project default."""
    text = os.environ.get("ROS_DOMAIN_ID", "")
    try:
        return int(text) if text else DEFAULT_DOMAIN_ID
    except ValueError:
        raise ConfigError(f"ROS_DOMAIN_ID={text!r} is not an integer") from None


Overrides = Mapping[str, Mapping[str, Any]]
"""Parameter overrides: node name (/ns/name) → parameter → value (YAML-typed: 0.1, not 0)."""


@dataclass
class GraphResult:
    """How the processes ended: exit status per process and how they were stopped."""

    status: dict[str, int | None] = field(default_factory=dict)
    escalated: dict[str, str] = field(default_factory=dict)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, which then no longer raise or kill (pass it to
    `Graph(stop=…)`, which ends its spin with KeyboardInterrupt once it is set)."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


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
    ) -> None:
        self.config = config
        self.stop_requested = stop
        """Set (e.g. by `stop_on_signals`) to end the current spin with KeyboardInterrupt."""
        self.domain_id = default_domain_id() if domain_id is None else domain_id
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"ROS domain id {self.domain_id} must be in [0, 232]")
        nodes = {p.node for p in config.processes}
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
        profile = None
        if PROFILE_VARIABLE not in os.environ:
            profile = self.run_dir / "fastdds.xml"
            profile.write_text(FASTDDS_PROFILE, encoding="utf-8")
        self.env = _env(self.domain_id, profile)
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
        self._context: Context | None = None
        self._node: Node | None = None
        self._executor: Executor | None = None
        self._parameter_clients: dict[str, Client] = {}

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

    def argv(self, spec: ProcessSpec, extra: Mapping[str, Any] | None = None) -> list[str]:
        """The command line of one process."""
        argv = [_executable(spec.executable), *spec.args, "--ros-args",
                "-r", f"__ns:={spec.namespace}", "-r", f"__node:={spec.basename}"]
        for f in (*self.config.params, *spec.params):
            argv += ["--params-file", str(f)]
        overrides = self._overrides_file()
        if overrides is not None:
            argv += ["--params-file", str(overrides)]
        if self.config.time == "sim":
            argv += ["-p", "use_sim_time:=true"]
        for key, value in (extra or {}).items():
            argv += ["-p", f"{key}:={yaml.safe_dump(value, default_flow_style=True).strip()}"
                     .replace("\n...", "")]
        return argv

    def _spawn(self, spec: ProcessSpec) -> ManagedProcess:
        extra: dict[str, Any] = {}
        if spec.node in self.config.start:
            extra["epoch"] = self.epoch if self.epoch is not None else PENDING_EPOCH
        proc = ManagedProcess(spec.name, self.argv(spec, extra), self.env, self.run_dir,
                              spec.nice, spec.priority if self.realtime else 0)
        proc.start()
        self.processes[spec.name] = proc
        return proc

    def start(self) -> None:
        """Start the probe, then every process (and the recorder when asked)."""
        self._start_probe()
        try:
            for spec in self.config.processes:
                self._spawn(spec)
            if self.record is not None:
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
        """Start process `name` again (with the graph's epoch if it is a start node)."""
        self._process(name)
        self._spawn(self.config.process(name))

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
        return self.result

    # -- probe ----------------------------------------------------------------------------

    def _start_probe(self) -> None:
        """The probe's participant, created with the children's discovery range and profile
        (the process environment is restored afterwards)."""
        keys = ("ROS_AUTOMATIC_DISCOVERY_RANGE", PROFILE_VARIABLE)
        saved = {k: os.environ.get(k) for k in keys}
        for k in keys:
            if k in self.env:
                os.environ[k] = self.env[k]
        try:
            context = Context()
            rclpy.init(context=context, domain_id=self.domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            self._context = context
            self._node = rclpy.create_node(
                PROBE_NAME, context=context,
                parameter_overrides=[Parameter("use_sim_time",
                                               value=self.config.time == "sim")],
            )
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self._executor = EventsExecutor(context=context)
        self._executor.add_node(self._node)

    def _stop_probe(self) -> None:
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
        if self._node is not None:
            self._node.destroy_node()
            self._node = None
        if self._context is not None:
            try_shutdown(context=self._context)
            self._context = None

    @property
    def node(self) -> Node:
        """The probe node (same domain as the graph): subscribe to what you want to watch."""
        if self._node is None:
            raise TeleopError("the graph is not running")
        return self._node

    def now(self) -> float:
        """The probe's ROS time (s): system time, or /clock in sim-time configs."""
        return float(self.node.get_clock().now().nanoseconds) * 1e-9

    def spin_once(self, timeout: float) -> None:
        """Process probe callbacks for at most `timeout` s (wall), then check the processes."""
        assert self._executor is not None
        end = time.monotonic() + max(0.0, timeout)
        stop = self.stop_requested
        while True:
            self._executor.spin_once(timeout_sec=max(0.0, min(POLL_S, end - time.monotonic())))
            if stop is not None and stop.is_set():
                # Raised here, between spins: a KeyboardInterrupt raised by Python's handler
                # inside a probe callback reaches the EventsExecutor, which turns it into
                # "RuntimeError: Unable to convert call argument '0' to Python object".
                raise KeyboardInterrupt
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
        """Published topics to record that the recorder has not subscribed to yet."""
        if self.record is None:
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
        while missing := self.missing() + self._not_recorded():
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
        client = self._parameter_clients.get(node_name)
        if client is None:
            client = self.node.create_client(SetParameters, f"{node_name}/set_parameters")
            self._parameter_clients[node_name] = client
        self.spin_until(client.service_is_ready, timeout,
                        f"the parameter service of {node_name}")
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"set_parameters on {node_name}")
        response = future.result()
        if response is None:
            raise TeleopError(f"set_parameters on {node_name}: no response")
        return list(response.results)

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
        if self._own_dir and exc_type is None:
            shutil.rmtree(self.run_dir, ignore_errors=True)
        return False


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
    """Subscribe the probe to these topics (control QoS; environment: its QoS) and log them."""
    node = graph.node
    obs = Observation()

    def logger(decode: Callable[[bytes], Any], out: list[Any]) -> Callable[[bytes], None]:
        def on(data: bytes) -> None:
            try:
                out.append(decode(data))
            except ValueError:
                return

        return on

    for topic in joint:
        node.create_subscription(JointState, topic, logger(
            decode_joint_state, obs.joint.setdefault(topic, [])), CONTROL_QOS, raw=True)
    for topic in wrench:
        node.create_subscription(WrenchStamped, topic, logger(
            decode_wrench, obs.wrench.setdefault(topic, [])), EVENT_QOS, raw=True)
    for topic in environment:
        estimates = obs.environment.setdefault(topic, [])

        def on_estimate(msg: JointState, out: list[EnvironmentEstimate] = estimates) -> None:
            try:
                out.append(from_environment_msg(msg))
            except ValueError:
                return

        node.create_subscription(JointState, topic, on_estimate, ENVIRONMENT_QOS)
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
    "Observation",
    "ProcessSpec",
    "default_domain_id",
    "list_configs",
    "load_config",
    "observe",
    "stop_processes",
    "watch",
]
