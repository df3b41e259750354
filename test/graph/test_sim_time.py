"""The `sim-time` graph: /clock from the master-site simulator, the slave site in lockstep."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from teleop_bringup.graph import Graph, load_config, observe
from teleop_runtime.contract import CLOCK_QOS, EVENT_QOS, from_time
from teleop_runtime.diagnostics import DIAGNOSTICS_TOPIC

from teleop_core import topics

pytestmark = pytest.mark.ros

RATE_HZ = 250.0
LAG_PERIODS = 50
"""How far the probe may see the slave site behind the clock at the end (latency)."""


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_sim_time_graph_runs_in_lockstep(tmp_path: Path, scale: float, ros_domain: int) -> None:
    config = load_config("sim-time")
    overrides = {"/master/sim": {"time_scale": scale, "motion_start": 0.2},
                 "/channel": {"forward.delay": 0.05, "backward.delay": 0.05}}
    with Graph(config, domain_id=ros_domain, overrides=overrides,
               run_dir=tmp_path / "logs") as g:
        g.wait_connected(30.0)
        clock: list[tuple[float, float]] = []
        g.node.create_subscription(
            Clock, topics.CLOCK, lambda m: clock.append((time.monotonic(), from_time(m.clock))),
            CLOCK_QOS)
        pacing: list[tuple[float, float, float]] = []
        """(paced_s, stamp, slipped_s) of each /master/sim report: its own real time."""

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for s in msg.status:
                if s.name == "/master/sim":
                    values = {kv.key: kv.value for kv in s.values}
                    if values["stamp"] != "nan":
                        pacing.append((float(values["paced_s"]), float(values["stamp"]),
                                       float(values["slipped_s"])))

        g.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                                   EVENT_QOS)
        obs = observe(g, [topics.MASTER_DEVICE_STATE, topics.SLAVE_DEVICE_STATE,
                          topics.SLAVE_STATE])
        epoch = g.start_scenario(delay=0.1)
        assert epoch < 1e6  # simulated seconds since the simulator started, not wall time
        g.spin_until(lambda: g.now() > epoch + 0.5 + 1.0 * scale and len(pacing) >= 3, 30.0,
                     "simulated time")

        assert len(clock) >= 10, f"the probe took {len(clock)} /clock messages"  # to measure
        (w0, c0), (w1, c1) = clock[len(clock) // 4], clock[-1]
        ratio = (c1 - c0) / (w1 - w0)
        # Never faster than asked (the probe's view of /clock); and on the simulator's own real
        # time, exactly time_scale except while its schedule slipped (a tick that woke up late:
        # simulated time stands still meanwhile). How often a loaded machine makes it slip is
        # printed, not asserted: the pace is checked, not the machine.
        (r0, s0, slip0), (r1, s1, slip1) = pacing[0], pacing[-1]
        paced = (s1 - s0) / (r1 - r0 - (slip1 - slip0))
        print(f"time scale {scale}: simulated/real = {ratio:.3f}; slipped "
              f"{slip1 - slip0:.3f} of {r1 - r0:.3f} s; simulated/(real - slipped) = {paced:.3f}")
        assert ratio <= 1.2 * scale
        assert 0.9 * scale <= paced <= 1.1 * scale

        # Both sites on the clock's period grid (same phase: multiples of 1/rate from 0), the
        # stepping slave site keeping up with the clock.
        for topic in (topics.MASTER_DEVICE_STATE, topics.SLAVE_DEVICE_STATE):
            stamps = [s.stamp * RATE_HZ for s in obs.joint[topic]]
            assert stamps
            assert all(abs(k - round(k)) < 1e-6 for k in stamps)
        # The slave site steps on /clock, so it is never truly ahead of it; the probe may take
        # its last /clock later than the slave's last state, which is latency, not lockstep.
        slave_stamps = [s.stamp for s in obs.joint[topics.SLAVE_DEVICE_STATE]]
        assert c1 - max(slave_stamps) <= LAG_PERIODS / RATE_HZ
        # The slave applies master commands: most of its states in the last simulated 0.5 s
        # answer one (a scheduling stall on a loaded machine may trip a watchdog briefly).
        states = obs.joint[topics.SLAVE_STATE]
        slave = [s for s in states if s.stamp > c1 - 0.5]
        assert slave, (c1, len(states), states[-1:])
        assert sum(math.isfinite(s.echo_stamp) for s in slave) >= 0.5 * len(slave)
        assert any(s.effort != 0.0 for s in obs.joint[topics.MASTER_DEVICE_STATE])
    assert g.result.status == dict.fromkeys(g.processes, 0)
