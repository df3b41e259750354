#!/usr/bin/env python3
"""The bare shape of the live graph, two layouts side by side (a benchmark, not a test).

What the processes and message events of a 1 kHz period cost on this machine with no control
work at all: each process wakes every millisecond (`EventsExecutor.spin_once(timeout)`, as
`teleop_runtime.session` does), takes its 1 kHz inputs polled from raw subscriptions on a node
no executor spins (as `teleop_runtime.inputs.PolledInput`) and publishes one raw JointState per
output. `three`: master → channel → slave → channel → master, three processes, four DDS
messages a period (DESIGN §2's layout). `two`: the channel inside the slave's process, two DDS
messages a period (the default graph's layout). The layouts alternate `--rounds` times, so
that the host's noise hits both alike; per run: CPU of each process (% of one core, /proc) and
the host's steal over the same window.

Usage: ``python scripts/bench_shape.py [--rounds 3] [--seconds 6]``. docs/nodes.md quotes it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from teleop_bringup.host import HostMeter, process_cpu_seconds

PERIOD_S = 1e-3
ROUTES = {
    # role: (inputs, outputs)
    "master": (["/shape/to_master"], ["/shape/from_master"]),
    "slave": (["/shape/to_slave"], ["/shape/from_slave"]),
    "channel": (["/shape/from_master", "/shape/from_slave"],
                ["/shape/to_slave", "/shape/to_master"]),
    "slave_with_channel": (["/shape/from_master"], ["/shape/to_master"]),
}
LAYOUTS = {"three": ("master", "slave", "channel"), "two": ("master", "slave_with_channel")}


def process(role: str, seconds: float) -> None:
    """One process of the shape: wake, take, publish, every period, for `seconds`."""
    import rclpy  # noqa: PLC0415 - only in the child processes
    from rclpy.experimental.events_executor import EventsExecutor  # noqa: PLC0415
    from rclpy.serialization import serialize_message  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415
    from teleop_runtime.contract import CONTROL_QOS  # noqa: PLC0415

    rclpy.init()
    node = rclpy.create_node(f"shape_{role}")
    polled = rclpy.create_node(f"_shape_{role}_inputs")
    executor = EventsExecutor()
    executor.add_node(node)
    inputs, outputs = ROUTES[role]
    subs = [polled.create_subscription(JointState, t, lambda _: None, CONTROL_QOS, raw=True)
            for t in inputs]
    pubs = [node.create_publisher(JointState, t, CONTROL_QOS) for t in outputs]
    data = serialize_message(JointState(name=["x"], position=[0.0], velocity=[0.0],
                                        effort=[0.0]))
    due = time.monotonic()
    end = due + seconds
    while due < end:
        due += PERIOD_S
        for sub in subs:
            with sub.handle:
                while sub.handle.take_message(sub.msg_type, True) is not None:
                    pass
        for pub in pubs:
            pub.publish(data)
        wait = due - time.monotonic()
        if wait > 0.0:
            executor.spin_once(timeout_sec=wait)
        else:
            due = time.monotonic()
    rclpy.shutdown()


def measure(layout: str, seconds: float, domain_id: int) -> tuple[list[float], float]:
    """CPU % of each process of `layout` over `seconds` of steady state, and the host steal."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    settle = 4.0
    procs = [subprocess.Popen([sys.executable, __file__, "--role", role,
                               "--seconds", str(settle + seconds + 1.0)], env=env)
             for role in LAYOUTS[layout]]
    try:
        time.sleep(settle)
        cpu0 = [process_cpu_seconds(p.pid) for p in procs]
        host = HostMeter()
        t0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - t0
        cpu = [100.0 * (process_cpu_seconds(p.pid) - c) / wall
               for p, c in zip(procs, cpu0, strict=True)]
        load = host.read()
    finally:
        for p in procs:
            p.wait(timeout=30)
    return cpu, load.steal_percent if load else float("nan")


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--domain-id", type=int, default=89)
    parser.add_argument("--role", choices=sorted(ROUTES), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role:
        process(args.role, args.seconds)
        return 0
    print("| round | layout | processes | CPU total (% of 200) | per process | host steal |")
    print("|---|---|---|---|---|---|")
    for k in range(1, args.rounds + 1):
        for layout, roles in LAYOUTS.items():
            cpu, steal = measure(layout, args.seconds, args.domain_id)
            per = ", ".join(f"{r} {c:.0f}" for r, c in zip(roles, cpu, strict=True))
            print(f"| {k} | {layout} | {len(cpu)} | {sum(cpu):.0f} | {per} | {steal:.0f} % |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
