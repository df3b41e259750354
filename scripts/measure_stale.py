#!/usr/bin/env python3
"""Stale → safe, measured over repeated channel kills (a measurement, not a test).

Runs the default graph, and `--kills` times: lets it run, SIGKILLs the channel, and reads
for each site what its controller measured on its own clock (`stale_to_safe_s` on
/diagnostics, published at the transition): the time from the last remote sample its link
accepted to the control period that issued the safe command (master: zero force; slave:
hold); the device applies it from its next period (+ at most 1 ms at 1 kHz). Then restarts
the channel and waits until both sites are engaged again. Prints every kill and the
distribution; the promise is ≤ 50 ms (docs/nodes.md, "Safe states").

Usage: ``python scripts/measure_stale.py [--kills 10] [--domain-id 91]``.
"""

from __future__ import annotations

import argparse
import math
import sys

from sensor_msgs.msg import JointState
from teleop_bringup.graph import Graph, load_config, watch
from teleop_core.wire import decode_joint_state
from teleop_runtime.contract import CONTROL_QOS

from teleop_core import topics


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--domain-id", type=int, default=91)
    args = parser.parse_args(argv)
    master_cmd: list[tuple[float, float]] = []
    slave_state: list[tuple[float, float]] = []
    results: list[tuple[float, float]] = []
    with Graph(load_config("default").with_apart("/channel"), domain_id=args.domain_id,
               overrides={"/master/sim": {"motion_start": 0.2}}) as g:
        def on_command(data: bytes) -> None:
            s = decode_joint_state(data)
            master_cmd.append((s.stamp, s.effort))

        def on_state(data: bytes) -> None:
            s = decode_joint_state(data)
            slave_state.append((s.stamp, s.echo_stamp))

        g.node.create_subscription(JointState, topics.MASTER_DEVICE_COMMAND, on_command,
                                   CONTROL_QOS, raw=True)
        g.node.create_subscription(JointState, topics.SLAVE_STATE, on_state, CONTROL_QOS,
                                   raw=True)
        g.wait_connected(60.0)
        status = watch(g)
        g.start_scenario()

        def engaged() -> bool:
            return (any(f != 0.0 for _, f in master_cmd[-20:]) and bool(slave_state)
                    and math.isfinite(slave_state[-1][1]))

        g.spin_until(engaged, 30.0, "the teleoperation to run")
        for kill in range(args.kills):
            g.run(1.0)
            g.kill("channel")
            g.spin_until(lambda: all(status.get(n, {}).get("safe") == "true"
                                     for n in ("/master/controller", "/slave/controller")),
                         10.0, "both sites safe")
            m = float(status["/master/controller"]["stale_to_safe_s"])
            s = float(status["/slave/controller"]["stale_to_safe_s"])
            results.append((m, s))
            print(f"kill {kill + 1}: master safe {1e3 * m:.1f} ms, slave holding "
                  f"{1e3 * s:.1f} ms after the last good sample", flush=True)
            g.restart("channel")
            g.spin_until(engaged, 30.0, "the sites to resume")
    for i, site in enumerate(("master", "slave")):
        values = sorted(r[i] * 1e3 for r in results)
        print(f"{site}: {len(values)} kills, {values[0]:.1f}-{values[-1]:.1f} ms, median "
              f"{values[len(values) // 2]:.1f} ms; within 50 ms: "
              f"{sum(v <= 50.0 for v in values)}/{len(values)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
