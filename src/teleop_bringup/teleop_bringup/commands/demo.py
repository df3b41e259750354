"""`teleop demo [--out DIR] [--duration S]`: the live graph in simulation, recorded and measured.

Runs the `default` graph config (thesis 6.2.5-2: 300 ms each way, local force feedback, medium
sponge, 1 kHz) for `--duration` seconds of scenario time, records a rosbag2 MCAP bag of its
topics, then computes the metrics of `teleop experiment` from the recorded topics (the same
definitions: `experiment.metrics.compute_metrics` on signals rebuilt from the bag) and draws
the same figure. The offline closed loop of the same scenario runs next to it, so the two
columns show whether live and offline behave alike, and the exit status says it: 0 when the
live run meets `BAR` (tracking and known-contact transparency within 1.5× and 2× of offline,
≥ 99.5 % of the periods recorded), 5 when it misses it, 3 when a recorded stream has a hole
the metrics cannot bridge, 1 when a node failed. It also prints what the host took from the
machine meanwhile (`teleop_bringup.host`).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from collections.abc import Iterable, Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from teleop_core.samples import JointSample

    from teleop_bringup.experiment.runner import Recording, Setup

CONFIG = "default"
SCENARIO = "thesis-6.2.5-2"
"""The offline scenario the default config mirrors (the metrics' timeline comes from it)."""
JOINT_TOPICS = (
    "/master/device/state", "/master/device/command", "/master/slave_prediction",
    "/slave/state", "/slave/device/command",
)
"""The 1 kHz streams the metrics and the figure need (every topic is recorded). The slave's
position and velocity come from /slave/state (the device sample the controller used)."""
WRENCH_TOPICS = ("/master/sim/operator_force", "/slave/sim/environment_force")
ENVIRONMENT_TOPIC = "/slave/environment"
REMOTE_ENVIRONMENT_TOPIC = "/master/remote/environment"
SCENARIO_KEYS = {
    "/master/sim": ("amplitude", "frequency", "motion_start", "reference", "seed"),
    "/slave/sim": ("material", "contact_position", "contact_start"),
}
"""Sim parameters of the config that the offline scenario takes over (same names)."""
TAIL_S = 0.5
"""Extra run time after the scenario span, so that its last samples are in (s)."""
EXIT_NODE_FAILED = 1
EXIT_INCOMPLETE = 3
"""Status when the recording has a hole its metrics cannot bridge."""
EXIT_OFF_BAR = 5
"""Status when the live run, fully recorded, misses the bar against the offline run."""
BAR = {"position_rmse_m": 1.5, "force_transparency_rmse_known_n": 2.0}
"""The bar of a live run against the offline run of the same scenario: at most this many
times its tracking RMSE and its transparency on the known contacts (issue #11)."""
MIN_RECORDED_FRACTION = 0.995
"""And at least this fraction of every stream's device periods in the bag."""
MAX_RECORDING_GAP_S = 0.05
"""Longest stretch of scenario time a recorded stream may lack samples (s). The live signals
are interpolated linearly between recorded samples; across 50 ms (the links' stale timeout)
the scenario's 10 mm, 0.5 Hz motion deviates from its chord by at most A(2πf·h)²/8 ≈ 30 µm,
well below the tracking error the demo measures. Scattered single losses (a few per cent of
the periods, also the simulator's own skipped periods) are bridged exactly that way; a longer
hole, a stall of the recorder or of the whole graph, is not."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `teleop demo`."""
    parser.add_argument("--realtime", action="store_true",
                        help="run the graph under SCHED_FIFO where permitted (the default graph "
                             "is sized for normal scheduling; this only adds margin)")
    parser.add_argument("--out", type=Path, default=Path("out/demo"),
                        help="output folder: bag/, metrics.json, responses.png "
                             "(default: out/demo)")
    parser.add_argument("--duration", type=float, default=12.0, metavar="S",
                        help="scenario seconds to run (default 12)")
    parser.add_argument("--domain-id", type=int, default=None, metavar="N",
                        help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 42)")
    parser.add_argument("--no-bag", action="store_true",
                        help="do not record a bag: measure the topics the probe observed")
    parser.add_argument("--no-figures", action="store_true", help="do not draw the figure")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    parser.set_defaults(run=run)


def scenario_values(params_files: Sequence[Path], duration: float, rate_hz: float
                    ) -> dict[str, Any]:
    """The offline scenario's settings that match the config's sim parameters."""
    import yaml

    from teleop_bringup.experiment.scenarios import scenario

    assignments = [f"duration={duration!r}", f"control_rate_hz={rate_hz!r}"]
    for path in params_files:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        for node, keys in SCENARIO_KEYS.items():
            params = (doc.get(node) or {}).get("ros__parameters", {})
            assignments += [f"{k}={params[k]}" for k in keys if k in params]
    return scenario(SCENARIO).resolve(assignments)


def _columns(samples: Iterable[JointSample], epoch: float) -> dict[str, np.ndarray]:
    import numpy as np

    rows = np.array([(s.stamp, s.position, s.velocity, s.effort, s.echo_stamp) for s in samples],
                    dtype=float).reshape(-1, 5)
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    return {"t": rows[:, 0] - epoch, "position": rows[:, 1], "velocity": rows[:, 2],
            "effort": rows[:, 3], "echo": rows[:, 4] - epoch}


def _resample(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`values` at times `t`: linear between finite samples, NaN where the nearest is NaN."""
    import numpy as np

    finite = np.isfinite(values)
    if t_src.size == 0 or not finite.any():
        return np.full(t.shape, math.nan)
    out: np.ndarray = np.asarray(np.interp(t, t_src[finite], values[finite]), dtype=float)
    right = np.clip(np.searchsorted(t_src, t), 0, t_src.size - 1)
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(t_src[left] - t) <= np.abs(t_src[right] - t), left, right)
    out[~finite[nearest]] = math.nan
    return out


def live_recording(
    joint: Mapping[str, Sequence[JointSample]],
    wrench: Mapping[str, Sequence[tuple[float, float]]],
    epoch: float,
    setup: Setup,
    wall_seconds: float,
    surface_known_at: float = math.inf,
) -> Recording:
    """The signals of `experiment.runner.SIGNALS` rebuilt from the live topics.

    Every topic is resampled onto the offline grid t = k·dt of scenario time (stamp − epoch),
    so the offline metrics and figures apply unchanged: master and slave stamps come from two
    device clocks whose periods need not line up. `surface_known_at` (ROS time, s; inf when
    unknown) is when the master received its first renderable estimate (`surface_arrival`).
    """
    import numpy as np

    from teleop_bringup.experiment.runner import SIGNALS, Recording

    t = np.arange(round(setup.duration_s / setup.dt)) * setup.dt
    cols = {topic: _columns(samples, epoch) for topic, samples in joint.items()}

    def at(topic: str, field: str) -> np.ndarray:
        c = cols[topic]
        return _resample(c["t"], c[field], t)

    def force(topic: str) -> np.ndarray:
        rows = np.array(sorted(wrench[topic]), dtype=float).reshape(-1, 2)
        return _resample(rows[:, 0] - epoch, rows[:, 1], t)

    prediction = at("/master/slave_prediction", "position")
    echo = at("/slave/state", "echo")
    signals = {
        "t": t,
        "q_m": at("/master/device/state", "position"),
        "v_m": at("/master/device/state", "velocity"),
        "f_m": np.full(t.shape, math.nan),
        "u_m": at("/master/device/command", "effort"),
        "f_operator": force("/master/sim/operator_force"),
        "q_s": at("/slave/state", "position"),
        "v_s": at("/slave/state", "velocity"),
        "f_s": at("/slave/state", "effort"),
        "u_s": at("/slave/device/command", "effort"),
        "f_environment": force("/slave/sim/environment_force"),
        "echo": echo,
        "q_s_hat": prediction,
        "v_s_hat": at("/master/slave_prediction", "velocity"),
        "f_s_hat": at("/master/slave_prediction", "effort"),
        "master_safe": np.isnan(prediction).astype(float),
        "slave_safe": np.isnan(echo).astype(float),
    }
    assert set(signals) == set(SIGNALS)
    return Recording(setup, signals, [], wall_seconds, surface_known_at - epoch)


def surface_arrival(bag: Path) -> float:
    """Log time (ROS time, s) of the first estimate on the master's side of the channel that
    gives it a surface to render; inf when there is none. The recorder runs on the master's
    host, so its receive time is the master's to within the transport latency."""
    from teleop_core.bag import iter_logged_environment

    from teleop_bringup.experiment.runner import renders_surface

    for log_time, estimate in iter_logged_environment(bag, REMOTE_ENVIRONMENT_TOPIC):
        if renders_surface(estimate):
            return log_time
    return math.inf


def recorded_signals(bag: Path) -> tuple[dict[str, list[JointSample]],
                                  dict[str, list[tuple[float, float]]]]:
    """The JOINT_TOPICS and WRENCH_TOPICS of a recorded bag, as `live_recording` takes them."""
    from teleop_core.bag import iter_joint_samples, iter_wrench

    joint = {topic: list(iter_joint_samples(bag, topic)) for topic in JOINT_TOPICS}
    wrench = {topic: list(iter_wrench(bag, topic)) for topic in WRENCH_TOPICS}
    return joint, wrench


def run(args: argparse.Namespace) -> int:
    """Run the live graph, then measure it; the exit status of the module doc."""
    import time

    from teleop_core.errors import ConfigError
    from teleop_runtime.session import stop_on_signals

    from teleop_bringup.experiment import export
    from teleop_bringup.experiment.metrics import compute_metrics
    from teleop_bringup.experiment.runner import run as run_offline
    from teleop_bringup.experiment.scenarios import build_teleoperation
    from teleop_bringup.graph import (
        Graph,
        NodeFailedError,
        load_config,
        observe,
        watch,
    )
    from teleop_bringup.host import HostMeter

    if not (math.isfinite(args.duration) and 1.0 <= args.duration <= 600.0):
        raise ConfigError(f"--duration {args.duration:g}: must be in [1, 600] s")
    export.check_output(args.out)
    config = load_config(CONFIG)
    values = scenario_values(config.params, args.duration, 1000.0)
    setup = build_teleoperation(SCENARIO, values)
    bag = None if args.no_bag else args.out / export.BAG_DIR
    if bag is not None and bag.exists():
        if not (bag / "metadata.yaml").is_file():
            raise ConfigError(f"{bag} exists and is not a bag: remove it or choose another --out")
        shutil.rmtree(bag)  # the previous demo's recording: a rerun replaces it
    args.out.mkdir(parents=True, exist_ok=True)
    graph = Graph(config, domain_id=args.domain_id, run_dir=args.out / "logs", record=bag,
                  realtime=args.realtime, stop=stop_on_signals())
    print(f"teleop demo: starting the {config.name} graph ({config.description})", flush=True)
    for note in graph.notes:
        print(f"teleop demo: note: {note}", file=sys.stderr)
    try:
        with graph:
            took = graph.wait_connected()
            statuses = watch(graph)
            obs = observe(graph, JOINT_TOPICS, WRENCH_TOPICS) if bag is None else None
            epoch = graph.start_scenario()
            print(f"teleop demo: connected in {took:.1f} s; running {args.duration:g} s",
                  flush=True)
            start = time.monotonic()
            host = HostMeter()
            end = epoch + args.duration + TAIL_S
            graph.spin_until(lambda: graph.now() >= end, args.duration + 30.0,
                             "the end of the scenario")
            wall = time.monotonic() - start
            load = host.read()
    except NodeFailedError as exc:
        print(f"teleop demo: node failed: {exc}", file=sys.stderr)
        print(f"teleop demo: logs in {graph.run_dir}", file=sys.stderr)
        return EXIT_NODE_FAILED
    for note in graph.recording_notes():
        print(f"teleop demo: warning: {note}", file=sys.stderr)
    known_at = math.inf
    if bag is not None:
        joint, wrench = recorded_signals(bag)
        known_at = surface_arrival(bag)
    else:
        assert obs is not None
        joint, wrench = obs.joint, obs.wrench
    rec = live_recording(joint, wrench, epoch, setup, wall, known_at)
    metrics = compute_metrics(rec)
    metrics["scenario"] = f"{SCENARIO} live ({config.name} graph)"
    coverage = recorded_fraction(joint, wrench, epoch, setup)
    metrics["recorded_fraction"] = min(coverage.values())
    gaps = recording_gaps(joint, wrench, epoch, setup)
    metrics["recording_max_gap_s"] = max(gaps.values())
    if load is not None:
        metrics["host_steal_percent"] = load.steal_percent
        metrics["host_busy_percent"] = load.busy_percent
    offline = compute_metrics(run_offline(build_teleoperation(SCENARIO, values)))
    written = export.write_outputs(rec, metrics, args.out, bag_rate_hz=None,
                                   figures=not args.no_figures)
    timing = {name: statuses.get(name, {}) for name in sorted(statuses)}
    (args.out / "status.json").write_text(json.dumps(timing, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(export.json_safe({"live": metrics, "offline": offline,
                                           "status": timing}), indent=2))
    else:
        print(_side_by_side(metrics, offline))
        for name in ("channel/forward", "channel/backward"):
            s = statuses.get(name, {})
            if s:
                print(f"  {name}: delay p50 {float(s['delay_p50_s']) * 1e3:.2f} ms, delay error "
                      f"p99 {float(s['delay_error_p99_s']) * 1e3:.2f} ms, lost {s['lost']}")
        for path in [*written, args.out / "status.json", *([bag] if bag else [])]:
            print(f"  wrote {path}")
    if load is not None:
        print(f"teleop demo: while it ran: {load} (a virtual machine's host takes "
              "\"steal\" time when its own CPUs are busy: docs/nodes.md)", file=sys.stderr)
    if metrics["recording_max_gap_s"] > MAX_RECORDING_GAP_S:
        worst = max(gaps, key=gaps.__getitem__)
        print(f"teleop demo: {worst} has no sample for {gaps[worst] * 1e3:.0f} ms of the "
              f"scenario (more than {MAX_RECORDING_GAP_S * 1e3:.0f} ms): the live metrics "
              "cannot bridge that (the recorder or the graph stalled on a busy machine; see "
              "docs/nodes.md)", file=sys.stderr)
        return EXIT_INCOMPLETE
    missed = off_bar(metrics, offline)
    if missed:
        print("teleop demo: the live run misses the bar against the offline run: "
              + "; ".join(missed), file=sys.stderr)
        return EXIT_OFF_BAR
    print("teleop demo: the live run meets the bar against the offline run "
          f"({_bar_text()})", file=sys.stderr)
    return 0


def off_bar(live: Mapping[str, Any], offline: Mapping[str, Any]) -> list[str]:
    """What the live metrics miss of `BAR` and `MIN_RECORDED_FRACTION` (empty: met)."""
    missed = []
    for key, factor in BAR.items():
        ratio = float(live[key]) / float(offline[key])
        if not ratio <= factor:  # NaN misses too
            missed.append(f"{key} {float(live[key]):.4g} is {ratio:.2f}x offline "
                          f"{float(offline[key]):.4g} (at most {factor:g}x)")
    recorded = float(live["recorded_fraction"])
    if not recorded >= MIN_RECORDED_FRACTION:
        missed.append(f"recorded_fraction {recorded:.4f} (at least {MIN_RECORDED_FRACTION:g})")
    return missed


def _bar_text() -> str:
    return ", ".join([*(f"{k} <= {f:g}x" for k, f in BAR.items()),
                      f"recorded_fraction >= {MIN_RECORDED_FRACTION:g}"])


def _stamps(joint: Mapping[str, Sequence[JointSample]],
            wrench: Mapping[str, Sequence[tuple[float, float]]]) -> list[tuple[str, list[float]]]:
    return [*((t, [s.stamp for s in v]) for t, v in joint.items()),
            *((t, [s for s, _ in v]) for t, v in wrench.items())]


def recording_gaps(
    joint: Mapping[str, Sequence[JointSample]],
    wrench: Mapping[str, Sequence[tuple[float, float]]],
    epoch: float,
    setup: Setup,
) -> dict[str, float]:
    """Per topic, the longest span of the scenario [0, duration] without a sample (s)."""
    out = {}
    for topic, stamps in _stamps(joint, wrench):
        inside = sorted(t - epoch for t in stamps if 0.0 <= t - epoch <= setup.duration_s)
        edges = [0.0, *inside, setup.duration_s]
        out[topic] = max(b - a for a, b in pairwise(edges))
    return out


def recorded_fraction(
    joint: Mapping[str, Sequence[JointSample]],
    wrench: Mapping[str, Sequence[tuple[float, float]]],
    epoch: float,
    setup: Setup,
) -> dict[str, float]:
    """Per topic, the fraction of the scenario's device periods with a recorded sample."""
    periods = round(setup.duration_s / setup.dt)
    out = {}
    for topic, stamps in _stamps(joint, wrench):
        ticks = {round((stamp - epoch) / setup.dt) for stamp in stamps}
        out[topic] = len({k for k in ticks if 0 <= k < periods}) / periods
    return out


def _side_by_side(live: Mapping[str, Any], offline: Mapping[str, Any]) -> str:
    lines = [f"{'metric':32s} {'live':>12s} {'offline':>12s}"]
    for key, value in live.items():
        if key in ("scenario", "wall_seconds", "realtime_factor", "sim_seconds"):
            continue
        lines.append(f"{key:32s} {_fmt(value):>12s} {_fmt(offline.get(key)):>12s}")
    return "\n".join(lines)


def _fmt(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
