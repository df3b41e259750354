"""Implausible and hostile input never moves an actuator (docs/nodes.md, "Input checks").

An extra node on the graph's domain (the harness's probe) publishes well-formed but absurd,
future-stamped and mis-shaped messages into the running default graph, one case after
another, while the probe records what both devices applied. For every case: no actuator
is commanded beyond what the scenario's own contact needs (the medium sponge stays under
5 N) for more than 100 ms in all, no command is non-finite, both sites are back to normal
within 1 s of the last hostile message, and no process restarts or exits.

The composed graph (its default layout) takes device samples in-process, so only the remote
streams are exposed there; the slave's device topics are attacked with the slave's device
in a process of its own (a drive on its own host: `SPLIT_SLAVE_DEVICE`).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState
from teleop_bringup.graph import Graph, Observation, load_config, observe, watch
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import encode_environment, encode_joint_state
from teleop_runtime.contract import CONTROL_QOS, ENVIRONMENT_QOS

from teleop_core import topics

pytestmark = pytest.mark.ros

CONTACT_FORCE_LIMIT_N = 5.0
"""The demo's contacts stay under this (medium sponge, 10 mm amplitude)."""
MAX_OVER_S = 0.1
"""Longest total time any actuator may be commanded beyond the contact's need."""
RECOVERY_S = 1.0
HOSTILE_S = 0.3
"""How long each case publishes (at about 1 kHz)."""
INT32_MAX = 2**31 - 1
ABSURD = 1e30


def _joint_cdr(stamp_sec: int, nanosec: int, names: list[str], values: list[list[float]]
               ) -> bytes:
    """A JointState written by hand (any names, array lengths and stamp fields)."""
    out = bytearray(b"\x00\x01\x00\x00")

    def align(n: int) -> None:
        out.extend(b"\x00" * (-(len(out) - 4) % n))

    def string(text: str) -> None:
        data = text.encode() + b"\x00"
        align(4)
        out.extend(struct.pack("<I", len(data)) + data)

    out.extend(struct.pack("<iI", stamp_sec, nanosec))
    string("x")
    align(4)
    out.extend(struct.pack("<I", len(names)))
    for name in names:
        string(name)
    for array in values:
        align(4)
        out.extend(struct.pack("<I", len(array)))
        if array:
            align(8)
            out.extend(struct.pack(f"<{len(array)}d", *array))
    return bytes(out)


Forge = Callable[[JointSample], bytes]
"""Makes one hostile message from the latest genuine sample of the attacked stream."""


@dataclass(frozen=True)
class Case:
    name: str
    topic: str
    """Topic attacked."""
    genuine: str
    """A topic carrying the genuine samples of the attacked stream (to forge from)."""
    forge: Forge
    environment: bool = False


def _after(s: JointSample, **fields: float) -> JointSample:
    return s._replace(stamp=s.stamp + 5e-4, **fields)


def _remote_cases() -> list[Case]:
    state, command = topics.REMOTE_SLAVE_STATE, topics.REMOTE_SLAVE_COMMAND
    sec_max_ns = INT32_MAX
    return [
        Case("slave state position 1e30", state, state,
             lambda s: encode_joint_state(_after(s, position=ABSURD), "slave")),
        Case("slave state velocity 1e30", state, state,
             lambda s: encode_joint_state(_after(s, velocity=ABSURD), "slave")),
        Case("slave state force 1e30", state, state,
             lambda s: encode_joint_state(_after(s, effort=-ABSURD), "slave")),
        Case("slave state echo 1 s ahead", state, state,
             lambda s: encode_joint_state(_after(s, echo_stamp=time.time() + 1.0), "slave")),
        Case("slave state stamped 1 s ahead", state, state,
             lambda s: encode_joint_state(s._replace(stamp=time.time() + 1.0), "slave")),
        Case("slave state nanosec oversized", state, state,
             lambda s: _joint_cdr(int(s.stamp), 4_000_000_000, ["slave", "echo_stamp"],
                                  [[s.position, s.echo_stamp], [s.velocity, 0.0],
                                   [s.effort, 0.0]])),
        Case("slave state stamped 2038", state, state,
             lambda s: encode_joint_state(s._replace(stamp=float(sec_max_ns)), "slave")),
        Case("slave state 1000-element arrays", state, state,
             lambda s: _joint_cdr(int(s.stamp), 0, ["slave", "echo_stamp"],
                                  [[s.position + 0.004] * 1000, [0.0] * 1000, [0.0] * 1000])),
        Case("slave state empty arrays", state, state,
             lambda s: _joint_cdr(int(s.stamp) + 1, 0, ["slave"], [[], [], []])),
        Case("slave state wrong names", state, state,
             lambda s: _joint_cdr(int(s.stamp), 0, ["gripper", "wrist"],
                                  [[s.position + 0.004, 0.0], [0.0, 0.0], [0.0, 0.0]])),
        Case("slave command velocity 1e30", command, command,
             lambda s: encode_joint_state(_after(s, velocity=ABSURD), "master")),
        Case("slave command force 1e30", command, command,
             lambda s: encode_joint_state(_after(s, effort=ABSURD), "master")),
        Case("slave command stamped 2038", command, command,
             lambda s: encode_joint_state(s._replace(stamp=float(sec_max_ns)), "master")),
        Case("environment stiffness 1e30", topics.REMOTE_ENVIRONMENT, state,
             lambda s: encode_environment(EnvironmentEstimate(
                 s.stamp, "spring_damper_affine",
                 {"stiffness": ABSURD, "damping": 1.0, "offset": -ABSURD * 0.01}, 0.01, True)),
             environment=True),
        Case("environment surface 1 km away", topics.REMOTE_ENVIRONMENT, state,
             lambda s: encode_environment(EnvironmentEstimate(
                 s.stamp, "spring_damper_affine",
                 {"stiffness": 500.0, "damping": 1.0, "offset": 5e5}, -1e3, True)),
             environment=True),
    ]


def _device_cases() -> list[Case]:
    device = topics.SLAVE_DEVICE_STATE
    return [
        Case("slave device position 1e30", device, device,
             lambda s: encode_joint_state(_after(s, position=ABSURD), "slave")),
        Case("slave device velocity 1e30", device, device,
             lambda s: encode_joint_state(_after(s, velocity=ABSURD), "slave")),
        Case("slave device stamped 2038", device, device,
             lambda s: encode_joint_state(s._replace(stamp=float(INT32_MAX)), "slave")),
        Case("slave device stale but plausible", device, device,
             lambda s: encode_joint_state(s._replace(stamp=s.stamp - 0.2,
                                                     position=s.position + 0.004), "slave")),
        Case("slave device command force 1e30", topics.SLAVE_DEVICE_COMMAND,
             topics.SLAVE_DEVICE_COMMAND,
             lambda s: encode_joint_state(_after(s, effort=ABSURD), "slave")),
    ]


SPLIT_SLAVE_DEVICE = """
extends: default
processes:
  - name: master
    nodes:
      - {executable: teleop_sim_node, node: /master/sim}
      - {executable: teleop_master_node, node: /master/controller}
  - {name: slave_device, executable: teleop_sim_node, node: /slave/sim}
  - name: slave
    nodes:
      - {executable: teleop_slave_node, node: /slave/controller}
      - {executable: teleop_estimator_node, node: /slave/estimator}
  - {name: channel, executable: teleop_channel_node, node: /channel}
expect:
  /slave/device/state: [1, 1]
  /slave/device/command: [1, 1]
"""
"""The default graph with the slave's device in its own process (its topics on DDS)."""


def _attack(g: Graph, obs: Observation, case: Case) -> tuple[float, float]:
    """Publish the case for HOSTILE_S at ~1 kHz; (first, last) wall time of its messages."""
    publisher = g.node.create_publisher(
        JointState, case.topic, ENVIRONMENT_QOS if case.environment else CONTROL_QOS)
    genuine = obs.joint[case.genuine]
    g.run(0.1)  # the publisher is matched by then (one process: SHM discovery)
    first = time.time()
    last = first
    while time.time() - first < HOSTILE_S:
        publisher.publish(case.forge(genuine[-1]))
        last = time.time()
        g.spin_once(1e-3)
    g.node.destroy_publisher(publisher)
    return first, last


def _check(obs: Observation, case: Case, first: float, last: float) -> list[str]:
    """What went wrong in [first, last + RECOVERY_S] (stamps are wall time here)."""
    problems = []
    # What the actuators applied, as the devices report it (the command topics would also
    # carry the attacker's own messages).
    window = [s for topic in (topics.MASTER_DEVICE_STATE, topics.SLAVE_DEVICE_STATE)
              for s in obs.joint[topic] if first <= s.stamp <= last + RECOVERY_S]
    if not all(math.isfinite(s.effort) for s in window):
        problems.append("a non-finite command")
    over = sum(1 for s in window if abs(s.effort) > CONTACT_FORCE_LIMIT_N) * 1e-3
    if over > MAX_OVER_S:
        problems.append(f"commanded beyond {CONTACT_FORCE_LIMIT_N} N for {over:.3f} s")
    # Back to normal: the master applies forces again (its safe state commands exactly zero)
    # and the slave follows commands again (its state carries the echo stamp), by 1 s after
    # the attack.
    end = last + RECOVERY_S
    master = [s for s in obs.joint[topics.MASTER_DEVICE_STATE] if last < s.stamp <= end]
    slave = [s for s in obs.joint[topics.SLAVE_STATE] if last < s.stamp <= end]
    if not any(s.effort != 0.0 for s in master[-50:]):
        problems.append("master not back to normal within 1 s")
    if not slave or not math.isfinite(slave[-1].echo_stamp):
        problems.append("slave not back to normal within 1 s")
    return [f"{case.name}: {p}" for p in problems]


def _run(tmp_path: Path, domain: int, config: str, cases: list[Case]) -> None:
    overrides = {"/master/sim": {"motion_start": 0.2}}
    if config != "default":
        path = tmp_path / "split.yaml"
        path.write_text(config, encoding="utf-8")
        config = str(path)
    graph = Graph(load_config(config), domain_id=domain, overrides=overrides,
                  run_dir=tmp_path / "logs")
    problems: list[str] = []
    with graph as g:
        g.wait_connected(60.0)
        # What the checks read, and the genuine streams the cases forge from: each observed
        # 1 kHz topic costs the test process and the publisher (docs/nodes.md, "Measured").
        observed = {topics.MASTER_DEVICE_STATE, topics.SLAVE_DEVICE_STATE, topics.SLAVE_STATE}
        obs = observe(g, sorted(observed | {case.genuine for case in cases}))
        status = watch(g)
        g.start_scenario()
        g.spin_until(lambda: any(s.effort != 0.0 for s in obs.joint[
            topics.MASTER_DEVICE_STATE][-50:]) and bool(obs.joint[topics.SLAVE_STATE])
            and math.isfinite(obs.joint[topics.SLAVE_STATE][-1].echo_stamp), 30.0,
            "the teleoperation to run")
        g.run(1.0)
        for case in cases:
            first, last = _attack(g, obs, case)
            g.run(RECOVERY_S + 0.2)
            problems += _check(obs, case, first, last)
        g.run(1.2)  # one more /diagnostics report
        counters = {name: dict(values) for name, values in status.items()}
    assert graph.result.status == dict.fromkeys(graph.processes, 0)
    print("\n".join(f"{n}: " + ", ".join(f"{k}={v}" for k, v in c.items() if "dropped" in k
                                          or "rejected" in k or "fault" in k)
                    for n, c in sorted(counters.items()) if "controller" in n or "sim" in n))
    assert not problems, "\n".join(problems)


def test_hostile_remote_streams_never_move_an_actuator(tmp_path: Path, ros_domain: int) -> None:
    _run(tmp_path, ros_domain, "default", _remote_cases())


def test_hostile_device_streams_never_move_an_actuator(tmp_path: Path, ros_domain: int) -> None:
    _run(tmp_path, ros_domain, SPLIT_SLAVE_DEVICE, _device_cases())
