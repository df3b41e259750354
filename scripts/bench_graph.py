#!/usr/bin/env python3
"""Timing of the whole live graph, layouts side by side (a benchmark, not a test).

Runs the default config at 1 kHz with every topic recorded (the composed recorder) in each
layout — `composed` (two processes: the master site, the slave site with the channel),
`channel-apart` (DESIGN §2's three: master site, slave site, channel) and `per-node` (one
process per node) — under normal scheduling and, where permitted, SCHED_FIFO, alternating
the layouts `--rounds` times so that machine noise hits them alike. For each run, from the
nodes' own /diagnostics (counters as differences over the measured window, timing
percentiles over each node's last 4096 samples) and from the bag:

- CPU of every process (% of one core, /proc), the harness itself included;
- the host's steal time over the same window (/proc/stat): on a shared virtual machine the
  host takes CPU from it when oversubscribed, and every figure of that run suffers;
- per node, the fraction of its input samples it consumed: controllers (device samples
  published → control periods run), estimator (slave states → samples estimated), channel
  (messages published into it → taken), the controllers' remote inputs (delivered by the
  channel → received);
- per 1 kHz stream, the fraction of its published messages that are in the bag (log time
  between two diagnostics reports of its publisher) and the bag's receive − publish time;
- period jitter, added latency (remote age − emulated delay), channel delay error: p50/p99.

`--config can` measures the CAN graph instead (the hardware nodes publish the device states,
the emulated drives are processes of the graph and count in its CPU).

Usage: ``python scripts/bench_graph.py [--seconds 20] [--rounds 1]
[--layouts composed,channel-apart,per-node]
[--scheduling normal,fifo] [--config default] [--json]``. The table in
docs/nodes.md comes from this script.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from teleop_bringup.graph import Graph, load_config, watch
from teleop_bringup.graph_config import GraphConfig, Layout
from teleop_bringup.host import HostMeter, process_cpu_seconds
from teleop_bringup.processes import realtime_permitted
from teleop_core.bag import iter_raw
from teleop_core.wire import decode_joint_state

SETTLE_S = 2.0
TARGETS = {"consumed_min": 0.995, "recorded_min": 0.995, "added_latency_p99_max_s": 0.002,
           "delay_error_p99_max_s": 0.001, "cpu_total_max_percent": 100.0}
"""The issue's targets (fractions; s; % of the machine's 200 %)."""
DELAY_S = 0.3
"""Emulated delay of the default config, each way."""
DEVICE_EXECUTABLES = ("teleop_sim_node", "teleop_hardware_node")
"""The nodes that publish a site's device states."""
STREAMS = {
    # topic: (publishing node, its diagnostics key); "/master/sim" and "/slave/sim" stand for
    # the site's device node (`_device_nodes`)
    "/master/device/state": ("/master/sim", "published /master/device/state"),
    "/master/device/command": ("/master/controller", "published /master/device/command"),
    "/master/slave_command": ("/master/controller", "published /master/slave_command"),
    "/slave/device/state": ("/slave/sim", "published /slave/device/state"),
    "/slave/device/command": ("/slave/controller", "published /slave/device/command"),
    "/slave/state": ("/slave/controller", "published /slave/state"),
    "/slave/remote/slave_command": ("channel", "published /slave/remote/slave_command"),
    "/master/remote/slave_state": ("channel", "published /master/remote/slave_state"),
}


def _self_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _f(values: dict[str, str], key: str) -> float:
    return float(values.get(key, "nan"))


def _d(a: dict[str, dict[str, str]], b: dict[str, dict[str, str]], node: str, key: str) -> float:
    return _f(b.get(node, {}), key) - _f(a.get(node, {}), key)


def _channel_published(status: dict[str, dict[str, str]], topic: str) -> float:
    for name, values in status.items():
        if name.startswith("channel/") and f"published {topic}" in values:
            return _f(values, f"published {topic}")
    return math.nan


def _device_nodes(config: GraphConfig) -> dict[str, str]:
    """"/master/sim", "/slave/sim" -> the node that publishes that site's device states."""
    found = {f"/{n.namespace.strip('/')}/sim": n.node for n in config.nodes
             if n.executable in DEVICE_EXECUTABLES}
    if set(found) != {"/master/sim", "/slave/sim"}:
        raise SystemExit(f"bench_graph: config {config.name} has no device node per site")
    return found


def _snapshot(status: dict[str, dict[str, str]], device: dict[str, str]
              ) -> dict[str, dict[str, str]]:
    """A copy of the latest diagnostics, each site's device node under "/<site>/sim" (a node
    that only bears that name, such as the CAN graph's emulated drives, is left out)."""
    names = {node: alias for alias, node in device.items()}
    return {names.get(k, k): dict(v) for k, v in status.items() if k not in device
            or k in names}


def measure(layout: str, fifo: bool, seconds: float, domain_id: int,
            config_name: str = "default") -> dict[str, Any]:
    """Run the graph `config_name` in `layout` and return the measured numbers."""
    config = load_config(config_name)
    device = _device_nodes(config)
    if layout == "channel-apart":
        config = config.with_apart("/channel")
    bag = Path(tempfile.mkdtemp(prefix="teleop-bench-")) / "bag"
    marks: list[tuple[float, dict[str, dict[str, str]]]] = []
    split: Layout = "per-node" if layout == "per-node" else "composed"
    with Graph(config, domain_id=domain_id, realtime=fifo, layout=split, record=bag) as g:
        realtime_used = g.realtime
        g.wait_connected(60.0)
        status = watch(g)
        g.start_scenario()
        g.run(SETTLE_S)
        g.trigger("/channel/reset_statistics")
        g.run(1.1)
        start = _snapshot(status, device)
        marks.append((time.time(), start))
        pids = {name: p.pid for name, p in g.processes.items() if p.pid is not None}
        cpu0 = {name: process_cpu_seconds(pid) for name, pid in pids.items()}
        self0 = _self_cpu()
        host = HostMeter()
        t0 = time.monotonic()
        g.run(seconds)
        wall = time.monotonic() - t0
        load = host.read()
        cpu = {name: 100.0 * (process_cpu_seconds(pid) - cpu0[name]) / wall
               for name, pid in pids.items()}
        cpu["harness"] = 100.0 * (_self_cpu() - self0) / wall
        end = _snapshot(status, device)
        marks.append((time.time(), end))
        g.run(0.5)
    out: dict[str, Any] = {"config": config.name, "layout": layout, "realtime": realtime_used,
                           "seconds": wall,
                           "cpu_percent": cpu, "cpu_total_percent": sum(cpu.values()),
                           "steal_percent": load.steal_percent if load else math.nan}
    a, b = start, end
    consumed = {
        "/master/controller": _d(a, b, "/master/controller", "steps")
        / _d(a, b, "/master/sim", "published /master/device/state"),
        "/slave/controller": _d(a, b, "/slave/controller", "steps")
        / _d(a, b, "/slave/sim", "published /slave/device/state"),
        "/slave/estimator": _d(a, b, "/slave/estimator", "received")
        / _d(a, b, "/slave/controller", "published /slave/state"),
        "/channel forward": _d(a, b, "channel/forward", "sent")
        / _d(a, b, "/master/controller", "published /master/slave_command"),
        "/channel backward": _d(a, b, "channel/backward", "sent")
        / (_d(a, b, "/slave/controller", "published /slave/state")
           + _d(a, b, "/slave/estimator", "published /slave/environment")),
        "/master/controller remote": (_d(a, b, "/master/controller", "remote_received")
                                      + _d(a, b, "/master/controller", "environment_received"))
        / _d(a, b, "channel/backward", "delivered"),
        "/slave/controller remote": _d(a, b, "/slave/controller", "remote_received")
        / _d(a, b, "channel/forward", "delivered"),
    }
    out["consumed"] = consumed
    out["recorded"], out["record_latency_p99_s"] = _recorded(bag, marks)
    for site, delay in (("master", DELAY_S), ("slave", DELAY_S)):
        c = b[f"/{site}/controller"]
        out[site] = {
            "period_jitter_p50_s": _f(c, "period_jitter_p50_s"),
            "period_jitter_p99_s": _f(c, "period_jitter_p99_s"),
            "added_latency_p50_s": _f(c, "remote_age_p50_s") - delay,
            "added_latency_p99_s": _f(c, "remote_age_p99_s") - delay,
            "safe_transitions": _d(a, b, f"/{site}/controller", "safe_transitions"),
        }
    for direction in ("forward", "backward"):
        c = b[f"channel/{direction}"]
        out[f"channel_{direction}"] = {
            "delay_error_p50_s": _f(c, "delay_error_p50_s"),
            "delay_error_p99_s": _f(c, "delay_error_p99_s"),
        }
    return out


def _recorded(bag: Path, marks: list[tuple[float, dict[str, dict[str, str]]]]
              ) -> tuple[dict[str, float], float]:
    """Per stream: messages in the bag published inside the window / messages published in
    it; and the p99 of log time − stamp for the device states (receive − publish)."""
    (t0, a), (t1, b) = marks
    counts = dict.fromkeys(STREAMS, 0)
    lags: list[float] = []
    for topic, _, log_ns, data in iter_raw(bag, list(STREAMS)):
        if t0 <= log_ns * 1e-9 <= t1:
            counts[topic] += 1
            if topic.endswith("device/state"):
                lags.append(log_ns * 1e-9 - decode_joint_state(data).stamp)
    out = {}
    for topic, (node, key) in STREAMS.items():
        published = (_channel_published(b, topic) - _channel_published(a, topic)
                     if node == "channel" else _d(a, b, node, key))
        out[topic] = counts[topic] / published if published else math.nan
    lags.sort()
    return out, lags[int(0.99 * (len(lags) - 1))] if lags else math.nan


def _ms(x: float) -> str:
    return f"{x * 1e3:.2f} ms"


def _layout(m: dict[str, Any]) -> str:
    return m["layout"] if m["config"] == "default" else f"{m['config']} {m['layout']}"


def _scheduling(m: dict[str, Any]) -> str:
    return "SCHED_FIFO" if m["realtime"] else "normal"


def report(runs: list[dict[str, Any]]) -> str:
    """One table row per run, and the targets."""
    lines = ["| layout | scheduling | CPU total (% of 200) | host steal | per process | "
             "consumed (min) | recorded (min) | jitter p50/p99 | added latency p50/p99 | "
             "delay error p50/p99 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for m in runs:
        per = ", ".join(f"{n} {c:.0f}" for n, c in m["cpu_percent"].items())
        consumed = min(m["consumed"].values())
        recorded = min(m["recorded"].values())
        jitter = max(m[s]["period_jitter_p99_s"] for s in ("master", "slave"))
        jitter50 = max(m[s]["period_jitter_p50_s"] for s in ("master", "slave"))
        added = max(m[s]["added_latency_p99_s"] for s in ("master", "slave"))
        added50 = max(m[s]["added_latency_p50_s"] for s in ("master", "slave"))
        error = max(m[f"channel_{d}"]["delay_error_p99_s"] for d in ("forward", "backward"))
        error50 = max(m[f"channel_{d}"]["delay_error_p50_s"] for d in ("forward", "backward"))
        lines.append(
            f"| {_layout(m)} | {_scheduling(m)} | "
            f"{m['cpu_total_percent']:.0f} | {m['steal_percent']:.0f} | {per} | "
            f"{100 * consumed:.2f} % | "
            f"{100 * recorded:.2f} % | {_ms(jitter50)} / {_ms(jitter)} | "
            f"{_ms(added50)} / {_ms(added)} | {_ms(error50)} / {_ms(error)} |")
    lines.append("")
    lines.append("targets: CPU ≤ 100 % of the machine's 200 %, consumed and recorded ≥ 99.5 %, "
                 "added latency p99 ≤ 2 ms, channel delay error p99 ≤ 1 ms; host steal: % of "
                 "the 200 % the virtual machine's host took while the run was measured")
    for m in runs:
        worst = min(m["consumed"], key=m["consumed"].__getitem__)
        worst_rec = min(m["recorded"], key=m["recorded"].__getitem__)
        lines.append(f"  {_layout(m):13s} {_scheduling(m)}: least "
                     f"consumed {worst} {100 * m['consumed'][worst]:.2f} %, least recorded "
                     f"{worst_rec} {100 * m['recorded'][worst_rec]:.2f} %, bag receive − "
                     f"publish p99 {_ms(m['record_latency_p99_s'])}, safe transitions "
                     f"{m['master']['safe_transitions']:.0f}/{m['slave']['safe_transitions']:.0f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--layouts", default="composed,channel-apart,per-node")
    parser.add_argument("--scheduling", default="normal,fifo")
    parser.add_argument("--config", default="default",
                        help="graph config: default, can, or a file with the same sites")
    parser.add_argument("--domain-id", type=int, default=90)
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = parser.parse_args(argv)
    schedules = [s == "fifo" for s in args.scheduling.split(",")]
    if True in schedules and not realtime_permitted(30):
        print("bench_graph: SCHED_FIFO not permitted for this user: normal scheduling only",
              file=sys.stderr)
        schedules = [False]
    runs = []
    for _ in range(args.rounds):
        for fifo in schedules:
            for layout in args.layouts.split(","):
                runs.append(measure(layout, fifo, args.seconds, args.domain_id, args.config))
                print(report(runs[-1:]).splitlines()[2], file=sys.stderr, flush=True)
    print(json.dumps(runs, indent=2) if args.json else report(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
