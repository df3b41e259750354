"""Faults on the live graph: a killed node makes the others go safe, and they resume.

The channel carries both sites' remote streams, so killing it starves the master (slave
state) and the slave (commands) at once; each must detect it within its stale timeout
(50 ms of arrivals) and go to its safe state: zero force on the master, hold on the slave.
Killing a site controller leaves its simulated device without commands: zero force after the
device's own command timeout. Restarted, everything resumes.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from teleop_bringup.graph import RESTART_PARTICIPANT_IDS, Graph, load_config, observe
from teleop_core.samples import JointSample

from teleop_core import topics

pytestmark = pytest.mark.ros

DELAY_S = 0.02
STALE_S = 0.05
DEVICE_TIMEOUT_S = 0.05
HOLD_FORCE_LIMIT_N = 3.0
SLACK_S = 0.05
"""Transport and scheduling slack (s) between the kill and the nodes' clocks."""


RESUME_S = 30.0
"""Bound on a restarted node's start-up, discovery and route resolution (s)."""
WINDOW_S = 0.4
"""How far past a kill the streams are watched (s of stamps)."""


def _first_after(samples: list[JointSample], t: float) -> list[JointSample]:
    return [s for s in samples if s.stamp > t]


def _stall(stamps: list[float]) -> float:
    """The longest pause between consecutive stamps, when longer than the slack (s)."""
    stalled = max((b - a for a, b in itertools.pairwise(stamps)), default=0.0)
    return stalled if stalled > SLACK_S else 0.0


def _goes_safe(
    g: Graph, samples: list[JointSample], since: float, is_safe: Callable[[JointSample], bool],
    what: str, timeout: float = STALE_S,
) -> JointSample:
    """The first safe output after `since`; checks it stays safe and came in time.

    In time: within the timeout (+ slack) of `since`, or, if the node did not run for a
    while after `since` (no output: DDS can block a process for about a second after a
    peer was SIGKILLed), within the timeout after it ran again. Spins until the output is
    safe or has run past that deadline.
    """
    def judged() -> bool:
        later = _first_after(samples, since)
        stamps = [since] + [s.stamp for s in later]
        return (any(is_safe(s) for s in later)
                or stamps[-1] > since + timeout + SLACK_S + _stall(stamps))

    g.spin_until(judged, 10.0, f"the {what} to go safe or run past its deadline")
    later = _first_after(samples, since)
    first = next((i for i, s in enumerate(later) if is_safe(s)), None)
    stamps = [since] + [s.stamp for s in later[: None if first is None else first + 1]]
    stalled = _stall(stamps)
    assert first is not None, (f"{what} not safe {(stamps[-1] - since) * 1e3:.1f} ms after "
                               f"the loss (longest pause of its output {stalled * 1e3:.1f} ms)")
    assert all(is_safe(s) for s in later[first:]), f"{what} left the safe state"
    took = later[first].stamp - since
    print(f"{what}: safe {took * 1e3:.1f} ms after the loss (longest pause of its output "
          f"{stalled * 1e3:.1f} ms)")
    assert took <= timeout + SLACK_S + stalled
    return later[first]


def _udp_bound(port: int) -> bool:
    """Whether some process has a UDP socket bound to `port` (/proc/net/udp)."""
    lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    return any(int(line.split()[1].rsplit(":", 1)[1], 16) == port for line in lines)


def _wait_past(g: Graph, streams: list[list[JointSample]], t: float) -> None:
    """Spin until every stream has a sample stamped after t (a stalled process may take a
    while: DDS can block a writer for about a second after a peer was SIGKILLed)."""
    g.spin_until(lambda: all(s and s[-1].stamp > t for s in streams), 10.0,
                 "the streams to continue after the kill")


def test_kill_and_restart(tmp_path: Path, ros_domain: int) -> None:
    overrides = {
        "/channel": {"forward.delay": DELAY_S, "backward.delay": DELAY_S},
        "/master/sim": {"motion_start": 0.2},
    }
    # The slave controller and the channel in processes of their own: each dies while the
    # rest lives on (the other nodes stay composed: one process per node does not fit two
    # cores, docs/nodes.md).
    # Both on UDP only: a process SIGKILLed inside a shared-memory port's critical section can
    # leave a live peer blocked in `publish` to that port (docs/nodes.md, "The harness").
    config = load_config("default").with_apart("/slave/controller").with_apart("/channel")
    graph = Graph(config, domain_id=ros_domain, overrides=overrides, run_dir=tmp_path / "logs",
                  udp_only=("channel", "slave_controller"))
    with graph as g:
        g.wait_connected(30.0)
        obs = observe(g, [topics.MASTER_DEVICE_COMMAND, topics.SLAVE_STATE,
                          topics.SLAVE_DEVICE_COMMAND, topics.SLAVE_DEVICE_STATE])
        master_cmd = obs.joint[topics.MASTER_DEVICE_COMMAND]
        slave_state = obs.joint[topics.SLAVE_STATE]
        slave_cmd = obs.joint[topics.SLAVE_DEVICE_COMMAND]
        slave_device = obs.joint[topics.SLAVE_DEVICE_STATE]
        g.start_scenario()
        g.spin_until(lambda: any(s.effort != 0.0 for s in master_cmd[-50:]) and bool(slave_state)
                     and math.isfinite(slave_state[-1].echo_stamp), 20.0,
                     "the teleoperation to run")
        g.run(0.5)

        # The channel dies: both remote streams stop at once (no message is in flight
        # after the kill: the channel held them). Device stamps follow the wall clock.
        killed = time.time()
        g.kill("channel")
        _wait_past(g, [master_cmd, slave_state, slave_cmd], killed + WINDOW_S)
        _goes_safe(g, master_cmd, killed, lambda s: s.effort == 0.0, "master")
        holding = _goes_safe(g, slave_state, killed, lambda s: math.isnan(s.echo_stamp), "slave")
        assert all(abs(s.effort) <= HOLD_FORCE_LIMIT_N
                   for s in _first_after(slave_cmd, holding.stamp))

        # Back: both sites leave the safe state.
        g.restart("channel")
        g.spin_until(lambda: math.isfinite(slave_state[-1].echo_stamp)
                     and any(s.effort != 0.0 for s in master_cmd[-20:]), RESUME_S,
                     "the sites to resume after the channel restart")
        g.run(0.5)  # settled again, as before the first kill (routes, delay lines refilled)
        # ... as a participant of its own, not the dead one's (docs/nodes.md, "The harness"):
        # the metatraffic port of id 31 (RTPS 9.6.1.1).
        assert _udp_bound(7400 + 250 * ros_domain + 10 + 2 * RESTART_PARTICIPANT_IDS[0])

        # The slave controller dies: the master sees the slave states stop (after those in
        # flight) and goes safe; the slave's device gets no command: zero force.
        killed = time.time()
        g.kill("slave_controller")
        _wait_past(g, [master_cmd, slave_device], killed + WINDOW_S)
        _goes_safe(g, master_cmd, killed + DELAY_S, lambda s: s.effort == 0.0, "master")
        _goes_safe(g, slave_device, killed, lambda s: s.effort == 0.0, "slave device",
                   DEVICE_TIMEOUT_S)
        restarted = time.time()
        g.restart("slave_controller")
        # Resumed through the restarted controller: a state of its own. The last one seen is
        # still the killed controller's, and the channel can deliver its states late, on which
        # the master leaves its safe state for a moment: the test took that for the resume and
        # stopped the graph ~50 ms after the restart, while the new interpreter was starting
        # (a SIGINT there ends it with status -2 or 1, `teleop_runtime.launch`).
        g.spin_until(lambda: slave_state[-1].stamp > restarted
                     and math.isfinite(slave_state[-1].echo_stamp)
                     and any(s.effort != 0.0 for s in master_cmd[-20:]), RESUME_S,
                     "the slave to resume")
    assert graph.result.status == dict.fromkeys(graph.processes, 0), graph.result.status
