"""The graph's child processes: spawning with scheduling and DDS environment, stopping.

Every process starts in its own session with the graph's ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the Fast DDS profile `fastdds_profile` (and
PR_SET_PDEATHSIG, so no process outlives the harness; SCHED_FIFO where the config asks and the
user may). `stop_processes` stops with SIGINT, then SIGTERM, then SIGKILL (after asking for
the Python stacks of what still runs: `STACK_DUMP_SIGNAL`).
"""

from __future__ import annotations

import ctypes
import fcntl
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from teleop_core.errors import ConfigError, TeleopError
from teleop_runtime.session import STACK_DUMP_SIGNAL

DEFAULT_DOMAIN_ID = 42
"""ROS_DOMAIN_ID of the graph when neither the caller nor the environment chooses one."""
STDERR_TAIL = 15
"""Lines of a failed process's stderr quoted in the report."""
SIGINT_TIMEOUT_S = 5.0
SIGTERM_TIMEOUT_S = 3.0
STACK_DUMP_WAIT_S = 0.3
"""Time a hanging process gets to write its stacks (STACK_DUMP_SIGNAL) before SIGKILL (s)."""
_PR_SET_PDEATHSIG = 1
_prctl = ctypes.CDLL(None, use_errno=True).prctl
"""Resolved here, so that the child between fork and exec only makes the system call."""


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


def executable_path(name: str) -> str:
    """The console script `name` of this environment (or on the PATH)."""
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


_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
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
    <rtps>{participant_id}
      <userTransports>
        <transport_id>teleop_shm</transport_id>
        <transport_id>teleop_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
LOCALHOST_PARTICIPANT_IDS = 32
"""Participant ids rmw_fastrtps announces to on localhost under
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (its UDP transport's maxInitialPeersRange): a
participant with a higher id is heard by nobody it has not heard first."""


def fastdds_profile(participant_id: int | None = None) -> str:
    """Fast DDS participant profile of the graph: the builtin transports (shared memory, UDP),
    with the shared-memory port health check cut from 1 s to 50 ms. When a process dies with a
    full port (SIGKILL), the writers to it otherwise block for that health check, which stalls
    a 1 kHz controller for a second (docs/nodes.md). Not used when the caller chose a profile.

    `participant_id` fixes the participant's id, hence its ports (else Fast DDS takes the
    lowest free one): a process restarted after a SIGKILL gets an id nobody used, so it does not
    inherit the dead participant's shared-memory ports (docs/nodes.md, "The harness")."""
    element = "" if participant_id is None else _participant_element(participant_id)
    return _PROFILE.format(participant_id=element)


def _participant_element(participant_id: int) -> str:
    if not 0 <= participant_id < LOCALHOST_PARTICIPANT_IDS:
        raise ConfigError(f"participant id {participant_id} is outside the "
                          f"0..{LOCALHOST_PARTICIPANT_IDS - 1} discovered on localhost")
    return f"\n      <participantID>{participant_id}</participantID>"


_UDP_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>teleop_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <maxInitialPeersRange>{peers}</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="teleop_graph_udp" is_default_profile="true">
    <rtps>{participant_id}
      <userTransports>
        <transport_id>teleop_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""
UDP_DISCOVERY_RANGE = "SYSTEM_DEFAULT"
"""ROS_AUTOMATIC_DISCOVERY_RANGE of a UDP-only process: under LOCALHOST rmw_fastrtps adds its
own shared-memory transport to any profile's; the UDP profile keeps discovery and data on
127.0.0.1 itself (loopback only, unicast announcements to the localhost ids)."""


def fastdds_udp_profile(participant_id: int | None = None) -> str:
    """`fastdds_profile` for a process on UDP over loopback only, no shared memory: one the
    caller will SIGKILL. A process killed inside a shared-memory port's critical section
    leaves that port's lock held, and a live peer that writes there can stay blocked in
    `publish` (docs/nodes.md, "The harness"); on UDP a process holds nothing of anyone's."""
    element = "" if participant_id is None else _participant_element(participant_id)
    return _UDP_PROFILE.format(peers=LOCALHOST_PARTICIPANT_IDS, participant_id=element)


PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"
SHARED_MEMORY_DIR = Path("/dev/shm")
"""Where Fast DDS keeps its shared-memory ports on Linux (boost.interprocess)."""
PORTS_PER_DOMAIN = 250
"""RTPS port numbers of a domain: 7400 + 250 d and the 249 after it (RTPS 9.6.1.1)."""


def clean_dead_ports(domain_id: int, shm_dir: Path = SHARED_MEMORY_DIR) -> list[int]:
    """Remove the shared-memory ports of `domain_id` that no live process reads; returns
    their numbers.

    A port is three files: the segment `fastrtps_port<N>`, the lock its reader holds while
    it lives (`_el`, `_sl`), and the named mutex `sem.fastrtps_port<N>_mutex`. A SIGKILLed
    process leaves its port behind, and with it, if it died holding them, a locked named
    mutex and a locked mutex in the segment: the next process of the domain that takes that
    port number over waits for their 1-2 s timeouts, at its start and at its teardown
    (docs/nodes.md, "The harness"). Removed, as `fastdds shm clean` does (for one domain
    here): a port whose reader lock is released. While no process of the domain runs (no
    reader lock held), also a port with no reader lock at all: one a writer recreated for a
    dead reader (with the domain in use, a live writer may still write there, and a new
    reader of that number joins it, so it stays).
    """
    first = 7400 + PORTS_PER_DOMAIN * domain_id
    ports = []
    for number in range(first, first + PORTS_PER_DOMAIN):
        name = f"fastrtps_port{number}"
        files = [shm_dir / name, shm_dir / f"{name}_el", shm_dir / f"{name}_sl",
                 shm_dir / f"sem.{name}_mutex"]
        if any(f.exists() for f in files):
            ports.append((number, files))
    live = {number for number, files in ports if any(_locked(f) for f in files[1:3])}
    in_use = bool(live)
    removed = []
    for number, files in ports:
        if number in live or (in_use and not any(f.exists() for f in files[1:3])):
            continue
        for f in files:
            f.unlink(missing_ok=True)
        removed.append(number)
    return removed


def _locked(lock_file: Path) -> bool:
    """Whether a live process holds `lock_file` (Fast DDS' RobustExclusiveLock: flock)."""
    try:
        fd = os.open(lock_file, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def graph_environment(domain_id: int, profile: Path | None) -> dict[str, str]:
    """The environment of the graph's processes."""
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
