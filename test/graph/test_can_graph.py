"""The `can` graph: the default loop with both devices behind CANopen (emulated CiA 402 drives).

Runs a short scenario through `default` (sim nodes, with the drives' one-period setpoint
latency: SETPOINT_LATENCY) and through `can` (per site an emulated drive on its own
udp_loopback port, and a site process composing the `teleop_hardware_node` with its
controller), both at TEST_RATE_HZ (500 Hz, the `can` config's rate), each recorded by the composed
recorder; checks that the CAN graph connects, that the loop runs (device samples at about the
configured rate, every controller served ≥ MIN_CONSUMED of its drive's samples, neither
controller in its safe state once the scenario runs), that every stream the metrics use is in
the bag (≥ MIN_RECORDED_FRACTION of the periods, #11's delivery target), and that its
closed-loop metrics (position tracking RMSE, force transparency RMSE with the drives' ground
truth) stay within a band of the sim-node run. docs/hardware.md ("Full graph through CAN")
lists measured numbers.

The metrics come from the bag, not from a subscriber of the test's: every sample is there,
whatever the test process's own scheduling. The overrides (rate, ports) go into a params file
written once (not Graph's `overrides=`, whose file is rewritten while processes start); the
scenario starts only once both controllers report being out of their safe state; "engaged" is
judged by the controllers' own counters and by the recorded prediction / echo; a run in which
a controller left its engaged state is measured once more (its metrics would measure the
outage). Each run prints what it measured, the recorded fractions and the CPU of every
process, and keeps its recording (recording.npz, the bag) in the run's directory.
"""

from __future__ import annotations

import dataclasses
import math
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from teleop_bringup.commands.demo import (
    MIN_RECORDED_FRACTION,
    live_recording,
    recorded_signals,
    scenario_values,
    surface_arrival,
)
from teleop_bringup.experiment.metrics import compute_metrics
from teleop_bringup.experiment.scenarios import build_teleoperation
from teleop_bringup.graph import Graph, GraphConfig, load_config, watch
from teleop_bringup.host import process_cpu_seconds
from teleop_runtime.contract import EVENT_QOS
from teleop_runtime.diagnostics import DIAGNOSTICS_TOPIC

pytestmark = pytest.mark.ros

DOMAIN_ID = 75
DURATION_S = 6.0
"""Scenario span: rest until 1 s, then the operator's A(1 − cos) pushes the slave into the
sponge at 10 mm from about 1.5 s on."""
TAIL_S = 0.5
ENGAGED_FROM_S = 0.5
"""After 0.5 s of scenario time the link has been up for longer than the watchdogs: from then
on neither controller may be in its safe state."""
TEST_RATE_HZ = 500.0
"""Rate of both runs (Hz): the `can` config's, which stays at 500 Hz for the timing targets.
At 1 kHz this test's comparison holds since the emulated plant runs in real time (session 14,
3 runs: |ΔRMSE| ≤ 0.014 mm; before, 0.041–0.135 mm, two of three outside the band), but the
CAN graph's added latency and delay error p99 are 3–12 ms (docs/hardware.md, "Session 14")."""
SETPOINT_LATENCY = 1
"""Device periods the sim nodes of the `default` run hold a command back (their
`setpoint_latency`): a CiA 402 drive in CST applies a setpoint at the SYNC after it arrives,
one period later than a sim node does by default. Without it the CAN path tracks 0.2 mm worse
at 500 Hz (docs/hardware.md), which is the drive's timing, not the CAN path's."""
DEVICES = {"default": ("/master/sim", "/slave/sim"),
           "can": ("/master/hardware", "/slave/hardware")}
"""The device nodes of each config (their /diagnostics count the samples they published)."""
CONTROLLERS = ("/master/controller", "/slave/controller")
MIN_RATE_FRACTION = 0.9
"""Device samples per second, at least, as a fraction of the configured rate (counted by the
device nodes themselves, from /diagnostics)."""
MIN_CONSUMED = 0.995
"""Fraction of its device's samples each controller must have consumed over the scenario
(in-process: the hardware node's `served` over its drive's completed samples; #11's delivery
target)."""
POSITION_BAND_M = 0.1e-3
"""|RMSE_can − RMSE_default| allowed for position tracking (m), set at 250 Hz (2.4× the range
of `default` over 6 runs there). At 500 Hz, composed (6 runs): `can` 0.507–0.544 mm,
`default` 0.464–0.536 mm, differences −0.018–0.080 mm."""
FORCE_BAND_N = 0.1
"""|RMSE_can − RMSE_default| allowed for force transparency (N), set at 250 Hz (1.7× the range
of `can` there). At 500 Hz (6 runs): `can` 1.109–1.145 N, `default` 1.112–1.141 N."""


@dataclasses.dataclass
class Run:
    """What one config's run measured."""

    metrics: dict[str, Any]
    rates: dict[str, float]
    """Device samples per second, from the device nodes' own counters."""
    engaged: dict[str, bool]
    """Per controller: out of its safe state from ENGAGED_FROM_S on, by its own /diagnostics
    (safe transitions counted by the node) and by the recording (NaN prediction / echo)."""
    coverage: dict[str, float]
    """Per recorded stream: its samples in the bag over the scenario, as a fraction of the
    samples its site's device produced meanwhile."""
    consumed: dict[str, float]
    """Per device node: over the scenario, the samples its controller was served (hardware
    node) or called with (sim node) over those its device produced."""


def _isolated(config: GraphConfig) -> tuple[GraphConfig, dict[str, dict[str, Any]]]:
    """`config` on two fresh udp_loopback ports (so that a `teleop graph --config can` on this
    machine cannot share our buses); the hardware nodes' port overrides."""
    base = random.randint(41000, 42900)
    ports = {"/master": base, "/slave": base + 1}
    processes = []
    for spec in config.processes:
        args = list(spec.args)
        drives = [n for n in spec.nodes if n.executable == "teleop_emulated_drive"]
        if drives:  # a drive is a process of its own (its args are its command line)
            (drive,) = spec.nodes
            args[args.index("--port") + 1] = str(ports[drive.namespace])
        processes.append(dataclasses.replace(spec, args=tuple(args)))
    overrides = {n.node: {"can.port": ports[n.namespace]} for n in config.nodes
                 if n.executable == "teleop_hardware_node"}
    return dataclasses.replace(config, processes=tuple(processes)), overrides


def _with_params(config: GraphConfig, values: dict[str, dict[str, Any]], path: Path
                 ) -> GraphConfig:
    """`config` with one more params file (`values`, per node), written once before any
    process starts. (Graph's `overrides=` rewrites its overrides file at every spawn, and a
    process already started can read it in between, empty: it then runs on the defaults, e.g.
    a sim node at 1 kHz, seen once here.)"""
    doc = {node: {"ros__parameters": v} for node, v in values.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return dataclasses.replace(config, params=(*config.params, path))


def rate_hz(config: GraphConfig) -> float:
    """The `/**` rate_hz of `config` (its params files in order, the last one wins)."""
    rate = math.nan
    for path in config.params:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        rate = float(((doc.get("/**") or {}).get("ros__parameters") or {}).get("rate_hz", rate))
    return rate


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(first, last) scenario times of the runs of True in `mask`."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(round(float(t[a]), 3), round(float(t[b - 1]), 3))
            for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _run(name: str, rate: float, tmp_path: Path) -> Run:
    """One DURATION_S run of config `name` with every node at `rate` Hz."""
    config = load_config(name)
    params: dict[str, dict[str, Any]] = {}
    if name == "can":
        config, params = _isolated(config)
    for n in config.nodes:
        params.setdefault(n.node, {})["rate_hz"] = rate
    if name == "default":
        for node in DEVICES[name]:
            params[node]["setpoint_latency"] = SETPOINT_LATENCY
    run_dir = tmp_path
    config = _with_params(config, params, run_dir / "test.params.yaml")
    setup = build_teleoperation("thesis-6.2.5-2",
                                scenario_values(config.params, DURATION_S, rate))
    bag = run_dir / "bag"
    with Graph(config, domain_id=DOMAIN_ID, run_dir=run_dir, record=bag) as g:
        counts: dict[str, list[tuple[float, int, int]]] = {n: [] for n in DEVICES[name]}
        """Per device node: (stamp, samples, served) of each report; served is the hardware
        node's hand-over count (the sim node calls its controller for every sample)."""
        safety: dict[str, list[tuple[float, bool, int]]] = {n: [] for n in CONTROLLERS}

        def on_diagnostics(msg: DiagnosticArray) -> None:
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            for st in msg.status:
                values = {kv.key: kv.value for kv in st.values}
                if st.name in counts:
                    samples = int(values["samples"])
                    counts[st.name].append(
                        (stamp, samples, int(values.get("served", samples))))
                elif st.name in safety:
                    safety[st.name].append(
                        (stamp, values["safe"] == "true", int(values["safe_transitions"])))

        g.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                                   EVENT_QOS)
        took = g.wait_connected(40.0)
        # Connected is the topology; the links come up after it (a hardware node may still be
        # configuring): start once both controllers have reported being out of the safe state,
        # so that there is a report of theirs before ENGAGED_FROM_S to count from.
        took += g.spin_until(lambda: all(r and not r[-1][1] for r in safety.values()), 20.0,
                             "both controllers out of their safe state")
        statuses = watch(g)
        epoch = g.start_scenario()
        start = time.monotonic()
        pids = {n: proc.pid for n, proc in g.processes.items() if proc.pid is not None}
        cpu0 = {n: process_cpu_seconds(pid) for n, pid in pids.items()}
        g.spin_until(lambda: g.now() >= epoch + DURATION_S + TAIL_S, DURATION_S + 20.0,
                     "the end of the scenario")
        wall = time.monotonic() - start
        cpu = {n: round(100.0 * (process_cpu_seconds(pid) - cpu0[n]) / wall)
               for n, pid in pids.items()}
        hardware = {n: dict(s) for n, s in statuses.items() if n.endswith("/hardware")}
    assert g.result.status == dict.fromkeys(g.processes, 0), g.result
    joint, wrench = recorded_signals(bag)
    rec = live_recording(joint, wrench, epoch, setup, wall, surface_arrival(bag))
    signals: dict[str, Any] = {k: rec[k] for k in rec.signals}
    np.savez_compressed(run_dir / "recording.npz", **signals)  # for a look after a failure
    metrics = compute_metrics(rec)
    rates = {}
    for node, seen in counts.items():
        (t0, n0, _), (t1, n1, _) = seen[0], seen[-1]
        assert t1 - t0 >= 1.0, f"{node}: too few diagnostics"
        rates[node] = (n1 - n0) / (t1 - t0)
    # In the bag over the scenario, per stream, against what its site's device produced (its
    # own count): the drives' stamps are SYNC receive times, off the 1 ms grid by their
    # jitter, so the demo's count of grid periods with a sample would not measure the bag.
    site_rate = {node.split("/")[1]: r for node, r in rates.items()}
    coverage = {}
    for topic, stamps in [*((t, [s.stamp for s in v]) for t, v in joint.items()),
                          *((t, [st for st, _ in v]) for t, v in wrench.items())]:
        since = np.asarray(stamps) - epoch
        count = np.count_nonzero((since >= 0.0) & (since < DURATION_S))
        coverage[topic] = round(float(count) / (DURATION_S * site_rate[topic.split("/")[1]]), 4)
    # Over the scenario, from the device nodes' reports (a hardware node's drive cycles from
    # its activation on, before the controller is attached to it).
    consumed = {}
    for node, seen in counts.items():
        during = [r for r in seen if r[0] >= epoch]
        assert len(during) >= 2, f"{node}: too few diagnostics during the scenario"
        (_, n0, s0), (_, n1, s1) = during[0], during[-1]
        consumed[node] = round((s1 - s0) / (n1 - n0), 4)
    late = rec["t"] >= ENGAGED_FROM_S
    seen_safe = {"master": _spans(rec["t"], late & (rec["master_safe"] > 0)),
                  "slave": _spans(rec["t"], late & (rec["slave_safe"] > 0))}
    engaged = {}
    for site, controller in zip(("master", "slave"), CONTROLLERS, strict=True):
        # The node's own count: unchanged from its last report at or before ENGAGED_FROM_S
        # (by then out of the safe state) to its last one, which still reports engaged.
        reports = safety[controller]
        before = [r for r in reports if r[0] <= epoch + ENGAGED_FROM_S]
        own = bool(before) and not before[-1][1] and not reports[-1][1] \
            and reports[-1][2] == before[-1][2]
        engaged[site] = own and not seen_safe[site]
    print(f"{name}: connected in {took:.1f} s; device samples/s "
          f"{ {n: round(r, 1) for n, r in rates.items()} }; "
          f"position RMSE {metrics['position_rmse_m'] * 1e3:.3f} mm, force transparency RMSE "
          f"{metrics['force_transparency_rmse_n']:.3f} N over {metrics['samples_contact']} "
          f"contact samples, peak contact force {metrics['peak_contact_force_n']:.2f} N; "
          f"engaged {engaged} (safe spans in the recording {seen_safe}, controllers' "
          f"reports (stamp − epoch, safe, transitions) "
          f"{ {c: [(round(t - epoch, 1), sf, n) for t, sf, n in v] for c, v in safety.items()} }); "
          f"recorded {coverage}; drive samples the controllers consumed {consumed}; "
          f"CPU % of a core {cpu}; {hardware}")
    return Run(metrics, rates, engaged, coverage, consumed)


def test_can_graph_matches_the_sim_graph(tmp_path: Path) -> None:
    rate = TEST_RATE_HZ
    assert rate <= rate_hz(load_config("can"))
    runs = {}
    for name in ("default", "can"):
        run = _run(name, rate, tmp_path / name / "1")
        if not all(run.engaged.values()):
            # A controller stalled past its watchdog: the metrics measure the outage, not the
            # loop. Measure once more; a second such run fails below.
            print(f"{name}: engaged {run.engaged}: measuring again")
            run = _run(name, rate, tmp_path / name / "2")
        runs[name] = run
    sim, can = runs["default"], runs["can"]

    for run in (sim, can):
        assert min(run.coverage.values()) >= MIN_RECORDED_FRACTION, run.coverage
        assert all(c >= MIN_CONSUMED for c in run.consumed.values()), run.consumed
        assert all(r >= MIN_RATE_FRACTION * rate for r in run.rates.values()), run.rates
        assert run.engaged == {"master": True, "slave": True}
        assert run.metrics["stable"]
        assert run.metrics["samples_contact"] > 0  # the sponge was reached: transparency counts
        assert math.isfinite(run.metrics["force_transparency_rmse_n"])
    assert abs(can.metrics["position_rmse_m"] - sim.metrics["position_rmse_m"]) \
        <= POSITION_BAND_M
    assert abs(can.metrics["force_transparency_rmse_n"]
               - sim.metrics["force_transparency_rmse_n"]) <= FORCE_BAND_N
