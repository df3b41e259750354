"""A slave-site bag replayed through the live estimator node = `teleop estimate` on that bag.

The estimator node runs in its own process with the parameters of `EstimateConfig()` (what
`teleop estimate` runs without options: spring_damper + rls, λ 0.999, threshold 0.5 N, filter
matching at 500 rad/s, refined latch; the node's own defaults differ in threshold and latch,
so all are set explicitly). `teleop bag play` runs in another process, started paused and
resumed once its publisher is matched. /slave/environment is published after every sample
(publish_period below the bag's 1 ms spacing), so the last estimate is the one after the last
sample, which is what `estimate_bag` reports.

Tolerance: rel 1e-12, i.e. none beyond float printing. The node decodes the CDR doubles
bit-exactly and runs the same `EnvironmentEstimator.step` on the same samples in the same order
as `estimate_bag`, so the two are bit-identical (checked offline) once every sample arrived
once and in order. /slave/state is best effort (control QoS), so the node's counters must show
all of the bag's samples and none dropped before the comparison is made: one lost sample in
contact moves the estimates by far more than the tolerance.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from teleop_bringup.estimate import EstimateConfig, estimate_bag
from teleop_bringup.graph import Graph, ManagedProcess, load_config, observe, stop_processes
from teleop_core.bag.decode import iter_joint_arrays
from teleop_core.samples import EnvironmentEstimate
from teleop_runtime.contract import EVENT_QOS
from teleop_runtime.diagnostics import DIAGNOSTICS_TOPIC

from teleop_core import topics

pytestmark = pytest.mark.ros

BAG = Path(__file__).resolve().parents[2] / "bags" / "thesis-6.2.4-1"
"""Stiff rubber, repeated force steps from a standoff: ten contact onsets for the latch."""
TRUE_STIFFNESS = 6000.0
"""Ground truth of that bag (bags/dataset.json), N/m."""
ESTIMATOR = "/slave/estimator"
PLAYER = "teleop_bag_player"
PRIORITY = 20
"""SCHED_FIFO priority of estimator and player where permitted: on a loaded machine a
best-effort subscriber that falls 10 samples (10 ms) behind loses samples."""
SLOW_RATE = 0.25
"""Playback rate without SCHED_FIFO: the subscriber may then stall 40 ms without a loss."""
ATTEMPTS = 3
"""Replays at most, each with a fresh estimator, while samples are lost (load, not a defect:
/slave/state is best effort). A mismatch after a complete replay fails at once."""
BUDGET_S = 30.0
"""No further attempt is started after this (s): keeps the test under a minute."""
PUBLISH_PERIOD_S = 1e-4
"""Shorter than the bag's sample spacing: one estimate per sample."""


def node_parameters(config: EstimateConfig) -> dict[str, object]:
    """The estimator node's parameters that reproduce `config` (the offline estimator)."""
    built = config.build()
    forgetting = built.estimator.forgetting if config.forgetting is None else config.forgetting
    return {
        "model": config.model,
        "estimator": config.estimator,
        "forgetting": float(forgetting),
        "window": config.window or 0,
        "contact_threshold": config.contact_threshold_n,
        "contact_latch": config.contact_latch,
        "force_lag": config.force_lag_rad_s or 0.0,
        "publish_period": PUBLISH_PERIOD_S,
    }


def _graph_config(tmp_path: Path, params: dict[str, object]) -> Path:
    """A graph of the estimator alone, with `params`."""
    (tmp_path / "estimator.params.yaml").write_text(
        yaml.safe_dump({ESTIMATOR: {"ros__parameters": params}}), encoding="utf-8")
    path = tmp_path / "estimator-alone.yaml"
    path.write_text(yaml.safe_dump({
        "description": "the estimator node alone, for a bag replay",
        "params": ["estimator.params.yaml"],
        "realtime": True,
        "processes": [{"name": "estimator", "executable": "teleop_estimator_node",
                       "node": ESTIMATOR, "priority": PRIORITY}],
        "expect": {topics.SLAVE_STATE: [0, 1]},
    }), encoding="utf-8")
    return path


def replay(run_dir: Path, params: dict[str, object], last_stamp: float, domain_id: int
           ) -> tuple[dict[str, str], EnvironmentEstimate | None, str]:
    """Play the bag through a fresh estimator node: its final /diagnostics counters, its
    estimate after the sample stamped `last_stamp` (None if that never came), the player's
    summary. All on ROS domain `domain_id`."""
    run_dir.mkdir()
    graph = Graph(load_config(_graph_config(run_dir, params)), domain_id=domain_id,
                  run_dir=run_dir)
    player = ManagedProcess(
        "player",
        [str(Path(sys.executable).parent / "teleop"), "bag", "play", str(BAG), "--start-paused",
         "--delay", "0", "--rate", "1.0" if graph.realtime else str(SLOW_RATE),
         "--node-name", PLAYER, "--topics", topics.SLAVE_STATE],
        graph.env, run_dir, priority=PRIORITY if graph.realtime else 0)
    counters: dict[str, str] = {}
    with graph as g:
        try:
            g.wait_connected(timeout=20.0)
            seen = observe(g, environment=[topics.SLAVE_ENVIRONMENT])
            estimates = seen.environment[topics.SLAVE_ENVIRONMENT]

            def on_diagnostics(msg: DiagnosticArray) -> None:
                for status in msg.status:
                    if status.name == ESTIMATOR:
                        counters.update({kv.key: kv.value for kv in status.values})

            g.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_diagnostics,
                                       EVENT_QOS)
            player.start()

            def matched() -> bool:
                """The player's publisher is matched with the estimator's input, as the
                estimator reports it. That the probe sees both endpoints says nothing about
                whether they have discovered each other: seen here, 2 s later (its first
                ~2 600 samples lost to the estimator, in every attempt of some runs)."""
                return int(counters.get("state_publishers", "0")) >= 1

            g.spin_until(matched, 20.0, "the player's publisher to be matched")
            assert counters["samples"] == "0"  # paused: nothing was played yet
            assert g.trigger(f"/{PLAYER}/resume") == (True, "resumed")
            g.spin_until(lambda: player.poll() is not None, 40.0, "the end of the playback")
            assert player.poll() == 0, player.stderr_tail()
            end = time.monotonic()
            while time.monotonic() - end < 3.0 and not (
                    estimates and estimates[-1].stamp == last_stamp):
                g.spin_once(0.05)
            end = time.monotonic()
            g.spin_until(lambda: time.monotonic() - end > 1.5, 3.0, "a fresh /diagnostics")
        finally:
            stop_processes([player])
    final = estimates[-1] if estimates and estimates[-1].stamp == last_stamp else None
    summary = player.stdout_path.read_text(encoding="utf-8").strip().splitlines()
    return counters, final, summary[0] if summary else ""


def test_replayed_bag_through_live_estimator_matches_offline(
        tmp_path: Path, ros_domain: int) -> None:
    config = EstimateConfig()
    assert config.estimator == "rls"  # λ is a node parameter of rls
    expected = estimate_bag(BAG, config)
    stamps = [float(s) for chunk in iter_joint_arrays(BAG, topics.SLAVE_STATE)
              for s in chunk.stamp]
    assert expected.samples == len(stamps) == 6000
    assert abs(expected.parameters["stiffness"] / TRUE_STIFFNESS - 1.0) < 0.05

    lost = []
    deadline = time.monotonic() + BUDGET_S
    for attempt in range(ATTEMPTS):
        counters, final, summary = replay(tmp_path / f"attempt-{attempt}",
                                          node_parameters(config), stamps[-1], ros_domain)
        print(f"attempt {attempt}: {counters.get('samples')} samples; {summary}; {counters}")
        assert counters["dropped_out_of_order"] == "0", counters
        assert counters["dropped_nonfinite"] == "0", counters
        assert counters["rejected"] == "0", counters
        if counters["samples"] == str(len(stamps)) and final is not None:
            break
        lost.append(len(stamps) - int(counters["samples"]))
        if time.monotonic() > deadline:
            break
    else:
        pytest.fail(f"best-effort /slave/state lost samples in every replay ({lost} of "
                    f"{len(stamps)}): no meaningful comparison on this machine")
    if final is None or counters["samples"] != str(len(stamps)):
        pytest.fail(f"best-effort /slave/state lost samples ({lost} of {len(stamps)}) and "
                    "the time budget is spent: no meaningful comparison")
    # Every sample reached the estimator once, in order: the comparison is meaningful.
    assert counters["contact_samples"] == str(expected.contact_samples), counters
    assert final.model == config.model
    live = {**final.parameters, "contact_position": final.contact_position}
    assert set(live) == set(expected.parameters)
    for name, value in expected.parameters.items():
        assert math.isfinite(value), name
        assert live[name] == pytest.approx(value, rel=1e-12, abs=0.0), name
