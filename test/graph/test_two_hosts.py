"""The two sites on two hosts: network namespaces joined by a veth pair, DDS over UDP.

Host `master` runs the master-site simulator and the master controller, host `slave` the
slave-site simulator, the slave controller, the estimator and the channel (the emulated
300 ms each way sits at the slave site). Both hosts get their own network namespace with one
end of a veth pair (10.200.N.1/24 and .2/24, test addresses inside the namespaces only) and a
multicast route on it for DDS discovery; Fast DDS runs with the UDPv4 transport only
(FASTDDS_BUILTIN_TRANSPORTS, no shared memory between the hosts) and
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET. An observer on the master host records what arrives
there: the delayed slave state, the master state and every node's /diagnostics (those of the
slave host cross the link too). Both simulators get one scenario epoch a few seconds ahead,
long enough for discovery; the checks are made over the `RUN_S` after it.

Skipped where the machine does not allow it: not root, no `ip`, or namespaces/veth that cannot
be created. Namespaces and processes are removed in a `finally` in every case.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from teleop_bringup.graph import Graph, ManagedProcess, load_config, stop_processes

pytestmark = pytest.mark.ros

DOMAIN_ID = 81
STARTUP_S = 8.0
"""From spawning to the scenario epoch: process start-up plus DDS discovery (up to ~3 s)."""
RUN_S = 5.0
"""The checked span after the epoch (s)."""
FORWARD_DELAY_S = 0.3
"""The channel's master → slave delay in the default config (s)."""
MAX_BRIEF_OUTAGES = 2
"""Safe-state visits a controller may make during the run (stalls of the shared machine)."""
MASTER_HOST = ("master_sim", "master")
OBSERVER_PRIORITY = 20
"""SCHED_FIFO priority of the observer where permitted (below the 1 kHz chain's 25-30)."""
OBSERVER = '''\
"""Records on the master host: slave state as received there, master state, /diagnostics.
The two 1 kHz streams are taken every few milliseconds from deep histories (no executor event
per message: the probe takes a few percent of a core, not a fifth, and loses nothing when it
is scheduled late); /diagnostics arrives through the executor."""
import json
import sys
import time

import rclpy
from rclpy.experimental.events_executor import EventsExecutor
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from teleop_runtime.contract import EVENT_QOS, SAMPLE_QOS
from teleop_runtime.diagnostics import DIAGNOSTICS_TOPIC
from teleop_runtime.inputs import PolledInput
from teleop_core.wire import decode_joint_state

until, out = float(sys.argv[1]), sys.argv[2]
rclpy.init()
node = rclpy.create_node("teleop_netns_observer")
data = {"slave": [], "master": [], "diagnostics": []}
streams = {key: PolledInput(node, JointState, topic, SAMPLE_QOS, time.time)
           for key, topic in (("slave", "/master/remote/slave_state"),
                              ("master", "/master/state"))}


def on_diagnostics(msg):
    now = time.time()
    for s in msg.status:
        data["diagnostics"].append([now, s.name, {kv.key: kv.value for kv in s.values}])


node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics, EVENT_QOS)
executor = EventsExecutor()
executor.add_node(node)
while time.time() < until:
    executor.spin_once(timeout_sec=0.005)
    for key, stream in streams.items():
        for raw, _ in stream.take():
            s = decode_joint_state(raw)
            data[key].append([s.stamp, s.position, s.velocity, s.effort])
with open(out, "w", encoding="utf-8") as f:
    json.dump(data, f)
'''


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@contextmanager
def two_hosts() -> Iterator[tuple[tuple[str, str], tuple[str, str]]]:
    """Namespaces (master, slave) joined by a veth pair, and the pair's ends in them; skips
    where that is not possible."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    if shutil.which("ip") is None:
        pytest.skip("iproute2 (`ip`) is not installed")
    tag = f"{os.getpid() % 100000}"
    hosts = (f"teleop-m-{tag}", f"teleop-s-{tag}")
    links = (f"tlm{tag}", f"tls{tag}")
    subnet = f"10.200.{os.getpid() % 250}"
    created: list[str] = []
    try:
        try:
            for host in hosts:
                _ip("netns", "add", host)
                created.append(host)
            _ip("link", "add", links[0], "type", "veth", "peer", "name", links[1])
            for i, (host, link) in enumerate(zip(hosts, links, strict=True)):
                _ip("link", "set", link, "netns", host)
                _ip("-n", host, "addr", "add", f"{subnet}.{i + 1}/24", "dev", link)
                _ip("-n", host, "link", "set", link, "up")
                _ip("-n", host, "link", "set", "lo", "up")
                _ip("-n", host, "route", "add", "224.0.0.0/4", "dev", link)
                _ip("netns", "exec", host, "true")
        except subprocess.CalledProcessError as exc:
            pytest.skip(f"cannot create the test network ({' '.join(exc.cmd)}): "
                        f"{exc.stderr.strip()}")
        yield hosts, links
    finally:
        for host in created:
            subprocess.run(["ip", "netns", "del", host], check=False, capture_output=True,
                           timeout=10)
        subprocess.run(["ip", "link", "del", links[0]], check=False, capture_output=True,
                       timeout=10)


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_STATIC_PEERS",
                        "ROS_LOCALHOST_ONLY")}
    env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4", PYTHONUNBUFFERED="1")
    return env


def _rx_bytes(host: str, link: str) -> int:
    """Bytes received on `link` in namespace `host`."""
    shown = subprocess.run(["ip", "-n", host, "-j", "-s", "link", "show", "dev", link],
                           check=True, capture_output=True, text=True, timeout=10)
    return int(json.loads(shown.stdout)[0]["stats64"]["rx"]["bytes"])


def _in(host: str, argv: Sequence[str]) -> list[str]:
    return ["ip", "netns", "exec", host, *argv]


def _diagnostics(data: dict[str, Any], name: str, start: float, end: float) -> list[dict[str, str]]:
    return [values for t, n, values in data["diagnostics"] if n == name and start <= t <= end]


def test_master_and_slave_sites_on_two_hosts(tmp_path: Path) -> None:
    graph = Graph(load_config("default"), domain_id=DOMAIN_ID, run_dir=tmp_path)
    env = _env()
    out = tmp_path / "observed.json"
    script = tmp_path / "observer.py"
    script.write_text(OBSERVER, encoding="utf-8")
    processes: list[ManagedProcess] = []
    with two_hosts() as ((master_host, slave_host), (master_link, _)):
        try:
            epoch = time.time() + STARTUP_S
            end = epoch + RUN_S
            observer = ManagedProcess(
                "observer", _in(master_host, [sys.executable, str(script), str(end), str(out)]),
                env, tmp_path, priority=OBSERVER_PRIORITY if graph.realtime else 0)
            observer.start()
            processes.append(observer)
            graph.epoch = epoch  # the start nodes get it in their params file
            for spec in graph.config.processes:
                host = master_host if spec.name in MASTER_HOST else slave_host
                proc = ManagedProcess(spec.name, _in(host, graph.argv(spec)), env,
                                      tmp_path, spec.nice,
                                      spec.priority if graph.realtime else 0)
                proc.start()
                processes.append(proc)
            while observer.running() and time.time() < end + 10.0:
                for proc in processes[1:]:
                    assert proc.running(), f"{proc.name} exited:\n{proc.stderr_tail()}"
                time.sleep(0.1)
            assert observer.poll() == 0, observer.stderr_tail()
        finally:
            stop_processes(processes)
        received = _rx_bytes(master_host, master_link)
    data = json.loads(out.read_text(encoding="utf-8"))

    # The slave state crossed the link to the master host, finite, all through the run.
    slave = np.array([s for s in data["slave"] if epoch <= s[0] <= end], dtype=float)
    assert len(slave) > 0.5 * RUN_S * 1000.0, len(data["slave"])
    assert np.isfinite(slave).all()
    assert slave[0, 0] < epoch + 0.5
    assert slave[-1, 0] > end - 0.5
    # The master controller took them too: its own count between its first and last report
    # in the window (the system's consumption, whatever share of the machine the observer got).
    timed = [(t, values) for t, n, values in data["diagnostics"]
             if n == "/master/controller" and epoch <= t <= end]
    assert len(timed) >= 2, len(timed)
    (t0, first), (t1, last) = timed[0], timed[-1]
    taken = int(last["remote_received"]) - int(first["remote_received"])
    assert taken > 0.5 * (t1 - t0) * 1000.0, (taken, t1 - t0)
    # It came over the veth: at least the slave state's JointState payloads (~100 B at 1 kHz).
    assert received > 100 * len(data["slave"]), received
    # Neither controller is in its safe state after start-up (their /diagnostics cross too):
    # engaged, and left at most for brief outages (one in, one out each) when a scheduling
    # stall of this shared 2-core machine outlasts the 50 ms link watchdog. Brief: no two
    # consecutive 1 s reports find it safe, and it is engaged at the last one (an outage may
    # overlap one report instant).
    for name in ("/master/controller", "/slave/controller"):
        reports = _diagnostics(data, name, epoch, end)
        assert len(reports) >= RUN_S - 2.0, (name, len(reports))
        safe = [r["safe"] == "true" for r in reports]
        assert not any(a and b for a, b in itertools.pairwise(safe)), (name, reports)
        assert not safe[-1], (name, reports)
        transitions = [int(r["safe_transitions"]) for r in reports]
        assert transitions[-1] - transitions[0] <= 2 * MAX_BRIEF_OUTAGES, (name, reports)
    # The slave follows the master: q_s(t) ≈ q_m(t − forward delay) once the operator moves.
    master = np.array([s for s in data["master"] if s[0] <= end], dtype=float)
    assert np.isfinite(master).all()
    moving = slave[slave[:, 0] >= epoch + 1.5]
    reference = np.interp(moving[:, 0] - FORWARD_DELAY_S, master[:, 0], master[:, 1])
    travel = float(np.ptp(reference))
    error = float(np.sqrt(np.mean((moving[:, 1] - reference) ** 2)))
    print(f"slave samples {len(slave)} observed, {taken} taken by the master controller in "
          f"{t1 - t0:.2f} s, master-host veth received {received / 1e6:.2f} MB, "
          f"master travel {travel * 1e3:.2f} mm, tracking rms {error * 1e3:.3f} mm")
    assert travel > 5e-3
    assert error < 0.1 * travel
    assert math.isfinite(error)
