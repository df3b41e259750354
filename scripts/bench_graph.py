#!/usr/bin/env python3
"""Timing of the whole live graph (a benchmark, not a test): default config, 1 kHz, ~20 s.

Starts the graph with the harness, lets it settle, resets the channel's statistics, then
measures for `--seconds` and reports, from the nodes' own /diagnostics (counters are taken as
differences over the window; timing percentiles over each node's last 4096 samples):

- device rate: device samples per second of device time of each simulated site, and its
  overruns (periods the simulator had to catch up because it woke late, so published none);
- periods missed at the controller: gaps in the device stamps the controller saw (overruns
  plus samples the transport dropped), as a fraction of all periods;
- channel delivered: 1 − lost / sent per direction (the default config loses nothing);
- period jitter p50/p99: |interval between device samples at the controller − 1 ms|;
- added latency p50/p99: age of a remote sample on arrival at the controller minus the
  emulated delay, i.e. what the graph adds (device → controller → channel → controller);
- channel delay error p50/p99: delivered − requested delay at the channel;
- CPU of every process (from /proc, % of one core) and the load average before and after
  (other work on the machine shows there).

Usage: ``python scripts/bench_graph.py [--seconds 20] [--config default] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from teleop_bringup.graph import Graph, load_config, watch

SETTLE_S = 2.0
TARGETS = {
    "delivered_min": 0.995,
    "added_latency_p99_max_s": 0.002,
    "delay_error_p99_max_s": 0.001,
}
"""The graph's timing targets (fraction; s)."""
SITES = (("master", "/master/sim", "/master/controller"),
         ("slave", "/slave/sim", "/slave/controller"))


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _delays(config_params: list[Path]) -> dict[str, float]:
    delays = {"forward": 0.3, "backward": 0.3}
    for path in config_params:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        params = (doc.get("/channel") or {}).get("ros__parameters", {})
        for direction, value in delays.items():
            delays[direction] = float(params.get(f"{direction}.delay", value))
    return delays


def _f(values: dict[str, str], key: str) -> float:
    return float(values.get(key, "nan"))


def measure(config_name: str, seconds: float, domain_id: int, realtime: bool | None
            ) -> dict[str, Any]:
    """Run the graph and return the measured numbers."""
    config = load_config(config_name)
    delays = _delays(list(config.params))
    load_before = os.getloadavg()
    with Graph(config, domain_id=domain_id, realtime=realtime) as g:
        realtime_used = g.realtime
        g.wait_connected(60.0)
        status = watch(g)
        g.start_scenario()
        g.run(SETTLE_S)
        g.trigger("/channel/reset_statistics")
        g.run(1.1)  # every node publishes its diagnostics once
        start_status = {k: dict(v) for k, v in status.items()}
        pids = {name: p.pid for name, p in g.processes.items() if p.pid is not None}
        cpu0 = {name: _cpu_seconds(pid) for name, pid in pids.items()}
        t0 = time.monotonic()
        g.run(seconds)
        g.run(1.1)
        wall = time.monotonic() - t0
        cpu = {name: 100.0 * (_cpu_seconds(pid) - cpu0[name]) / wall
               for name, pid in pids.items()}
        end_status = {k: dict(v) for k, v in status.items()}
    load_after = os.getloadavg()

    out: dict[str, Any] = {"config": config_name, "seconds": wall, "realtime": realtime_used,
                           "cpu_percent": cpu,
                           "cpu_total_percent": sum(cpu.values()),
                           "load_average_before": load_before,
                           "load_average_after": load_after}
    for site, sim, controller in SITES:
        s0, s1 = start_status[sim], end_status[sim]
        c0, c1 = start_status[controller], end_status[controller]
        device_s = _f(s1, "stamp") - _f(s0, "stamp")
        samples = _f(s1, "samples") - _f(s0, "samples")
        overruns = _f(s1, "overruns") - _f(s0, "overruns")
        steps = _f(c1, "steps") - _f(c0, "steps")
        missed = _f(c1, "device_periods_missed") - _f(c0, "device_periods_missed")
        remote_delay = delays["backward" if site == "master" else "forward"]
        out[site] = {
            "device_rate_hz": samples / device_s,
            "overrun_fraction": overruns / (samples + overruns),
            "missed_fraction": missed / (steps + missed),
            "period_jitter_p50_s": _f(c1, "period_jitter_p50_s"),
            "period_jitter_p99_s": _f(c1, "period_jitter_p99_s"),
            "device_latency_p50_s": _f(c1, "device_latency_p50_s"),
            "device_latency_p99_s": _f(c1, "device_latency_p99_s"),
            "added_latency_p50_s": _f(c1, "remote_age_p50_s") - remote_delay,
            "added_latency_p99_s": _f(c1, "remote_age_p99_s") - remote_delay,
            "safe_transitions": _f(c1, "safe_transitions") - _f(c0, "safe_transitions"),
        }
    for direction in ("forward", "backward"):
        c = end_status[f"channel/{direction}"]
        sent = _f(c, "sent")
        out[f"channel_{direction}"] = {
            "sent": sent,
            "delivered_fraction": 1.0 - _f(c, "lost") / sent if sent else math.nan,
            "delay_p50_s": _f(c, "delay_p50_s"),
            "delay_error_p50_s": _f(c, "delay_error_p50_s"),
            "delay_error_p99_s": _f(c, "delay_error_p99_s"),
            "delay_error_max_s": _f(c, "delay_error_max_s"),
        }
    return out


def _ms(x: float) -> str:
    return f"{x * 1e3:7.3f} ms"


def report(m: dict[str, Any]) -> str:
    """Human-readable report with the targets."""
    scheduling = "SCHED_FIFO" if m["realtime"] else "normal scheduling"
    lines = [f"graph {m['config']} ({scheduling}): {m['seconds']:.1f} s measured; load average "
             f"{m['load_average_before'][0]:.2f} before, {m['load_average_after'][0]:.2f} after"]
    worst_delivered = 1.0
    worst_added = 0.0
    for site, _, _ in SITES:
        s = m[site]
        worst_delivered = min(worst_delivered, 1.0 - s["missed_fraction"])
        worst_added = max(worst_added, s["added_latency_p99_s"])
        lines += [
            f"  {site}: device {s['device_rate_hz']:7.1f} samples/s (simulator overruns "
            f"{100 * s['overrun_fraction']:.2f} %), periods missed at the controller "
            f"{100 * s['missed_fraction']:.2f} %, safe transitions {s['safe_transitions']:.0f}",
            f"    period jitter p50 {_ms(s['period_jitter_p50_s'])}  p99 "
            f"{_ms(s['period_jitter_p99_s'])};  device→controller p50 "
            f"{_ms(s['device_latency_p50_s'])}  p99 {_ms(s['device_latency_p99_s'])}",
            f"    added latency (remote age − emulated delay) p50 "
            f"{_ms(s['added_latency_p50_s'])}  p99 {_ms(s['added_latency_p99_s'])}",
        ]
    worst_error = 0.0
    for direction in ("forward", "backward"):
        c = m[f"channel_{direction}"]
        worst_delivered = min(worst_delivered, c["delivered_fraction"])
        worst_error = max(worst_error, c["delay_error_p99_s"])
        lines.append(
            f"  channel {direction}: delivered {100 * c['delivered_fraction']:.2f} % of "
            f"{c['sent']:.0f}; delay error p50 {_ms(c['delay_error_p50_s'])}  p99 "
            f"{_ms(c['delay_error_p99_s'])}  max {_ms(c['delay_error_max_s'])}")
    lines.append("  CPU (% of one core): " + ", ".join(
        f"{name} {pct:.0f}" for name, pct in m["cpu_percent"].items())
        + f"; total {m['cpu_total_percent']:.0f}")
    checks = [
        ("delivered ≥ 99.5 %", worst_delivered >= TARGETS["delivered_min"],
         f"{100 * worst_delivered:.2f} %"),
        ("added latency p99 ≤ 2 ms", worst_added <= TARGETS["added_latency_p99_max_s"],
         _ms(worst_added)),
        ("channel delay error p99 ≤ 1 ms", worst_error <= TARGETS["delay_error_p99_max_s"],
         _ms(worst_error)),
    ]
    for name, ok, value in checks:
        lines.append(f"  target {name:32s} {'met' if ok else 'MISSED'} ({value.strip()})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--config", default="default")
    parser.add_argument("--domain-id", type=int, default=90)
    parser.add_argument("--no-realtime", action="store_true",
                        help="normal scheduling even where SCHED_FIFO is permitted")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)
    m = measure(args.config, args.seconds, args.domain_id, False if args.no_realtime else None)
    print(json.dumps(m, indent=2) if args.json else report(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
