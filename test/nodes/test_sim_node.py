"""`teleop_sim_node` as a process: device period, zero-order hold, timeout, dropped commands."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from sensor_msgs.msg import JointState
from teleop_bringup.graph import Graph, load_config, observe, watch
from teleop_core.samples import JointSample
from teleop_core.wire import encode_joint_state
from teleop_runtime.contract import CONTROL_QOS
from teleop_runtime.session import Session
from teleop_sim.node import SimNode

pytestmark = pytest.mark.ros

RATE_HZ = 500.0
TIMEOUT_S = 0.05


def test_device_holds_times_out_and_drops_bad_commands(tmp_path: Path, ros_domain: int) -> None:
    config = tmp_path / "sim-test.yaml"
    config.write_text(
        "processes:\n  - {name: sim, executable: teleop_sim_node, node: /master/sim}\n"
        "expect: {/master/device/state: [1, 0], /master/device/command: [0, 1]}\n",
        encoding="utf-8")
    # The operator never starts (its scenario clock runs from the node's start): this test is
    # about the device, and a slow start-up on a busy machine must not move it.
    overrides = {"/master/sim": {"rate_hz": RATE_HZ, "command_timeout": TIMEOUT_S,
                                 "motion_start": 600.0}}
    with Graph(load_config(config), domain_id=ros_domain, overrides=overrides,
               run_dir=tmp_path / "logs") as g:
        g.wait_connected(30.0)
        obs = observe(g, ["/master/device/state"])
        status = watch(g)
        states = obs.joint["/master/device/state"]
        pub = g.node.create_publisher(JointState, "/master/device/command", CONTROL_QOS)
        g.spin_until(lambda: len(states) > 50, 20.0, "device samples")

        # At rest, no command: zero force, no motion (the operator waits for the epoch).
        assert all(s.effort == 0.0 and s.position == 0.0 for s in states)
        ticks = [(b.stamp - a.stamp) * RATE_HZ for a, b in itertools.pairwise(states)]
        assert all(abs(k - round(k)) < 1e-3 and round(k) >= 1 for k in ticks)

        def command(force: float, stamp: float) -> None:
            pub.publish(encode_joint_state(JointSample(stamp, math.nan, math.nan, force),
                                           "master"))

        # A held command pushes the slider toward +q against the hand's spring.
        last = states[-1].stamp
        for k in range(150):
            command(2.0, last + k * 1e-3)
            g.spin_once(1.0 / RATE_HZ)
        pushed = states[-1]
        assert pushed.effort == 2.0
        assert pushed.position > 1e-3

        # Non-finite and out-of-order commands are dropped: the held 2 N stays.
        command(math.nan, last + 1.0)
        command(5.0, last)
        g.spin_once(0.002)
        assert states[-1].effort == 2.0

        # No command for longer than the timeout: the device applies zero force.
        g.spin_until(lambda: states[-1].stamp > pushed.stamp + 5 * TIMEOUT_S, 10.0,
                     "samples after the command timeout")
        assert states[-1].effort == 0.0
        g.spin_until(lambda: "/master/sim" in status, 5.0, "diagnostics")
        g.spin_once(1.1)
        counters = status["/master/sim"]
        assert int(counters["dropped_nonfinite"]) == 1
        assert int(counters["dropped_out_of_order"]) == 1
        assert counters["zero_force"] == "true"


def test_the_clock_source_slips_only_when_late_and_says_by_how_much(ros_domain: int) -> None:
    """publish_clock: one period per tick at time_scale; a tick later than a period runs one
    period and the schedule slips by its lateness (`slipped_s`), never faster than asked."""
    args = ["--ros-args", "-p", "publish_clock:=true", "-p", "time_scale:=2.0",
            "-p", "rate_hz:=100.0", "-p", "role:=master"]
    with Session("test_pacing", args, domain_id=ros_domain) as session:
        node = SimNode(session.context, "sim", clock=session.clock)
        session.add(node, node.wake)
        real = [100.0]
        node._pace = lambda: real[0]  # the real-time clock it paces on
        period = 0.01 / 2.0
        assert node.wake() == pytest.approx(period)  # the start: stamp 0, nothing run yet
        for _ in range(10):  # on time: one period per tick
            real[0] += period
            node.wake()
        assert node.stamp == pytest.approx(0.1)
        assert node.slipped_s == 0.0
        real[0] += 0.5 * period  # not due: nothing runs
        node.wake()
        assert node.stamp == pytest.approx(0.1)
        real[0] += 1.1 * period  # 0.6 of a period late: that period, on schedule
        node.wake()
        real[0] += 0.45 * period  # the next one due again
        node.wake()
        assert node.stamp == pytest.approx(0.12)
        assert node.slipped_s == 0.0
        real[0] += 0.25  # a quarter of a second late: one period, then the schedule slips
        late = real[0] - (100.0 + 13 * period)
        node.wake()
        node.wake()
        assert node.stamp == pytest.approx(0.13)
        assert node.slipped_s == pytest.approx(late)
        counters = node.counters()
        assert counters["paced_s"] == pytest.approx(real[0] - 100.0)
        # simulated time = time_scale · (real − slipped), to the tick
        assert node.stamp == pytest.approx(2.0 * (counters["paced_s"] - node.slipped_s),
                                           abs=0.01)
