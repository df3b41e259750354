#!/usr/bin/env python3
"""Cycle rate, jitter and round trips of the CiA 402 CST exchange, client and emulated drive.

By default the emulated drive runs in its own process (`python -m teleop_hardware.emulated_drive`)
and the client in this one, over `udp_loopback` (`--interface udp_multicast`: python-can's own,
for comparison); `--interface virtual` puts both in this process instead. The client plays a
controller: on every device state it sends the next force command, each a distinct value below
the LM2070's Coulomb friction (so the axis stays put and no limit interferes), and recognises
it when the drive's torque actual echoes it.

Reported (p50 / p99 / max, ms):
- cycle period: between the SYNCs that produced consecutive samples (nominal 1/rate);
- jitter: |period − 1/rate|;
- SYNC→state: SYNC sent until its TPDO2 (position/velocity) is received (the bus round trip);
- command→state: `command()` called until a state carries that force as torque actual (waits
  for the next SYNC, one drive period in which the force is applied, then the bus round trip).
And the CPU of the client process and of the drive's (% of one core).
"""

from __future__ import annotations

import argparse
import math
import random
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

import numpy as np
from teleop_bringup.host import process_cpu_seconds
from teleop_core.samples import JointSample
from teleop_hardware.bus import DEFAULT_UDP_GROUP, UDP_INTERFACES, BusConfig
from teleop_hardware.cia402 import DriveClient, DriveConfig
from teleop_hardware.emulated_drive import EmulatedDrive, build_plant
from teleop_hardware.safety import SafetyLimits
from teleop_hardware.scaling import DriveScaling

LEVELS = 61
"""Distinct command values, 0.01 N apart in [−0.3, 0.3] N (below 0.35 N Coulomb friction)."""


class Probe:
    """The controller side: one new command per state; records every timing."""

    def __init__(self, scaling: DriveScaling) -> None:
        self.scaling = scaling
        self.client: DriveClient | None = None
        self.lock = threading.Lock()
        self.recording = False
        self.k = 0
        self.sent: dict[int, float] = {}
        self.stamps: list[float] = []
        self.latencies: list[float] = []
        self.round_trips: list[float] = []

    def on_sample(self, sample: JointSample) -> None:
        now = time.monotonic()
        client = self.client
        if client is None:
            return
        with self.lock:
            if self.recording:
                self.stamps.append(sample.stamp)
                self.latencies.append(client.latency_s)
                echoed = self.sent.pop(round(sample.effort * 1000.0 / self.scaling.rated_force_n),
                                       None)
                if echoed is not None:
                    self.round_trips.append(now - echoed)
            self.k = (self.k + 1) % LEVELS
            force = 0.3 * (self.k - LEVELS // 2) / (LEVELS // 2)
            self.sent[self.scaling.n_to_permille(force)] = time.monotonic()
        client.command(force)


def percentiles(values: Sequence[float] | np.ndarray) -> str:
    """'p50 / p99 / max' of `values` (s) in ms."""
    if len(values) == 0:
        return "no data"
    a = np.asarray(values) * 1e3
    return f"{np.percentile(a, 50):7.3f} / {np.percentile(a, 99):7.3f} / {a.max():7.3f}"


def start_drive_process(bus: BusConfig, node_id: int) -> subprocess.Popen[str]:
    """The emulated drive as its own process on `bus`; waits for its ready line."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop_hardware.emulated_drive", "--interface", bus.interface,
         "--channel", bus.channel, "--port", str(bus.port), "--node-id", str(node_id)],
        stdout=subprocess.PIPE, text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if "teleop_emulated_drive: node" not in line:
        proc.kill()
        raise SystemExit(f"emulated drive did not start: {line!r}")
    return proc


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--interface", choices=(*UDP_INTERFACES, "virtual"),
                        default="udp_loopback")
    parser.add_argument("--channel", default=DEFAULT_UDP_GROUP)
    parser.add_argument("--port", type=int, default=random.randint(20000, 40000),
                        help="UDP port (random: a bus of its own)")
    parser.add_argument("--node-id", type=int, default=random.randint(2, 127))
    parser.add_argument("--rate", type=float, default=1000.0, help="cycle rate, Hz")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured duration")
    args = parser.parse_args(argv)

    scaling = DriveScaling()
    probe = Probe(scaling)
    bus = BusConfig(args.interface, args.channel, port=args.port)
    proc = None
    drive = None
    if args.interface in UDP_INTERFACES:
        proc = start_drive_process(bus, args.node_id)
    else:
        drive = EmulatedDrive.on_bus(build_plant(None, 0.01, False, 0), bus,
                                     node_id=args.node_id)
    client = DriveClient(
        bus,
        DriveConfig(node_id=args.node_id, rate_hz=args.rate, scaling=scaling),
        SafetyLimits(scaling.force_limit_n, -0.045, 0.045, watchdog_s=0.5,
                     heartbeat_timeout_s=0.5),
        on_sample=probe.on_sample, stamp_clock=time.monotonic,
    )
    probe.client = client
    try:
        client.connect()
        client.configure()
        client.enable()
        client.command(0.0)
        time.sleep(0.5)  # warm-up
        cycles0 = client.stats.cycles
        overruns0 = client.stats.overruns
        cpu0, wall0 = time.process_time(), time.monotonic()
        drive_cpu0 = process_cpu_seconds(proc.pid) if proc is not None else 0.0
        with probe.lock:
            probe.recording = True
        time.sleep(args.seconds)
        with probe.lock:
            probe.recording = False
        wall = time.monotonic() - wall0
        cpu = (time.process_time() - cpu0) / wall
        drive_cpu = ((process_cpu_seconds(proc.pid) - drive_cpu0) / wall if proc is not None
                     else math.nan)
        stats = client.stats
        trip = client.trip_reason
        client.disable()
    finally:
        client.disconnect()
        if drive is not None:
            drive.close()
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=10)

    period = 1.0 / args.rate
    periods = np.diff(probe.stamps)
    cycles = stats.cycles - cycles0
    where = ("client and drive in separate processes" if proc is not None
             else "client and drive in one process")
    print(f"CiA 402 CST exchange over {bus} ({where}), {args.rate:g} Hz, "
          f"{args.seconds:g} s")
    print(f"  SYNCs sent {cycles}, states received {len(probe.stamps)} "
          f"({cycles / args.seconds:.1f} Hz), overruns {stats.overruns - overruns0}, "
          f"unanswered {stats.unanswered}, trip {trip}, CPU of the client process "
          f"{100 * cpu:.0f} %, of the drive process {100 * drive_cpu:.0f} %")
    print("                   p50 /     p99 /     max  (ms)")
    print(f"  cycle period  {percentiles(periods)}")
    print(f"  jitter        {percentiles(np.abs(periods - period))}")
    print(f"  SYNC->state   {percentiles(probe.latencies)}")
    print(f"  command->state{percentiles(probe.round_trips)}  "
          f"({len(probe.round_trips)} echoes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
