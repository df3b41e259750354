"""`teleop demo` rebuilds the offline signals from the live topics: same metrics, same data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from teleop_bringup.commands.demo import (
    JOINT_TOPICS,
    REMOTE_ENVIRONMENT_TOPIC,
    WRENCH_TOPICS,
    live_recording,
    recorded_fraction,
    recording_gaps,
    scenario_values,
    surface_arrival,
)
from teleop_bringup.experiment.metrics import compute_metrics
from teleop_bringup.experiment.runner import Recording, run
from teleop_bringup.experiment.scenarios import build_teleoperation
from teleop_bringup.graph import load_config
from teleop_core.bag import BagWriter
from teleop_core.samples import EnvironmentEstimate, JointSample

EPOCH = 1.7e9
"""Wall-clock-like stamps: the live graph stamps with ROS system time."""
SCENARIO = "thesis-6.2.5-2"


def _topics(rec: Recording, keep: np.ndarray) -> tuple[dict[str, list[JointSample]],
                                                        dict[str, list[tuple[float, float]]]]:
    """The live topics the graph would have published for an offline run (rows `keep`)."""
    s = {k: v[keep] for k, v in rec.signals.items()}
    stamps = EPOCH + s["t"]
    nan = math.nan
    rows = {
        "/master/device/state": zip(stamps, s["q_m"], s["v_m"], s["u_m"], [nan] * len(stamps),
                                    strict=True),
        "/master/device/command": ((t, nan, nan, u, nan)
                                   for t, u in zip(stamps, s["u_m"], strict=True)),
        "/master/slave_prediction": zip(stamps, s["q_s_hat"], s["v_s_hat"], s["f_s_hat"],
                                        [nan] * len(stamps), strict=True),
        "/slave/state": zip(stamps, s["q_s"], s["v_s"], s["f_s"], EPOCH + s["echo"], strict=True),
        "/slave/device/command": ((t, nan, nan, u, nan)
                                  for t, u in zip(stamps, s["u_s"], strict=True)),
    }
    joint = {topic: [JointSample(*map(float, row)) for row in rows[topic]]
             for topic in JOINT_TOPICS}
    wrench = {
        "/master/sim/operator_force": list(zip(stamps.tolist(), s["f_operator"].tolist(),
                                                strict=True)),
        "/slave/sim/environment_force": list(zip(stamps.tolist(),
                                                 s["f_environment"].tolist(), strict=True)),
    }
    assert set(wrench) == set(WRENCH_TOPICS)
    return joint, wrench


@pytest.fixture(scope="module")
def offline() -> tuple[Recording, dict[str, object]]:
    values = scenario_values(load_config("default").params, 4.0, 1000.0)
    return run(build_teleoperation(SCENARIO, values)), values


def test_complete_topics_give_the_offline_metrics(
    offline: tuple[Recording, dict[str, object]],
) -> None:
    rec, values = offline
    joint, wrench = _topics(rec, np.ones(rec["t"].shape, dtype=bool))
    live = live_recording(joint, wrench, EPOCH, build_teleoperation(SCENARIO, values), 4.0)
    got, want = compute_metrics(live), compute_metrics(rec)
    for key in ("position_rmse_m", "force_transparency_rmse_n", "peak_contact_force_n",
                "max_abs_command_n"):
        # Stamps near 1.7e9 s resolve 0.24 µs: the resampled grid is off by that much.
        assert got[key] == pytest.approx(want[key], rel=1e-3, abs=1e-9), key
    # ... which may move each end of a contact episode by one sample.
    boundaries = int(np.count_nonzero(np.diff((rec["f_environment"] > 0.0).astype(int))))
    assert abs(got["samples_contact"] - want["samples_contact"]) <= boundaries
    assert got["stable"] == want["stable"]
    assert recorded_fraction(joint, wrench, EPOCH, live.setup) == dict.fromkeys(
        [*JOINT_TOPICS, *WRENCH_TOPICS], 1.0)


def test_missing_samples_are_interpolated_and_counted(
    offline: tuple[Recording, dict[str, object]],
) -> None:
    rec, values = offline
    keep = np.ones(rec["t"].shape, dtype=bool)
    keep[1::10] = False  # a tenth of the samples lost
    joint, wrench = _topics(rec, keep)
    setup = build_teleoperation(SCENARIO, values)
    live = live_recording(joint, wrench, EPOCH, setup, 4.0)
    fractions = recorded_fraction(joint, wrench, EPOCH, setup)
    assert all(f == pytest.approx(0.9, abs=1e-3) for f in fractions.values())
    gaps = recording_gaps(joint, wrench, EPOCH, setup)
    assert all(g == pytest.approx(2 * setup.dt, abs=1e-6) for g in gaps.values())
    q = live["q_m"]
    assert np.all(np.isfinite(q))
    assert np.max(np.abs(q - rec["q_m"])) < 1e-4  # linear between the kept samples
    got, want = compute_metrics(live), compute_metrics(rec)
    assert got["position_rmse_m"] == pytest.approx(want["position_rmse_m"], rel=0.05)


def test_a_hole_in_the_recording_is_measured(
    offline: tuple[Recording, dict[str, object]],
) -> None:
    rec, values = offline
    keep = np.ones(rec["t"].shape, dtype=bool)
    keep[(rec["t"] > 1.0) & (rec["t"] < 1.2)] = False  # 0.2 s without samples
    joint, wrench = _topics(rec, keep)
    gaps = recording_gaps(joint, wrench, EPOCH, build_teleoperation(SCENARIO, values))
    assert all(0.2 - 1e-6 <= g <= 0.2 + rec["t"][1] + 1e-6 for g in gaps.values())


def test_surface_arrival_is_the_log_time_of_the_first_renderable_estimate(tmp_path: Path) -> None:
    """What the master received, by the recorder's clock: no surface, then a surface with no
    stiffness yet (the estimator's prior), then the first one it can render."""
    bag = tmp_path / "bag"
    estimates = [
        (0.5, EnvironmentEstimate(0.2, "spring_damper_affine",
                                  {"stiffness": 0.0, "damping": 0.0, "offset": 0.0},
                                  math.nan, False, {})),
        (1.0, EnvironmentEstimate(0.7, "spring_damper_affine",
                                  {"stiffness": -5.0, "damping": 0.0, "offset": 0.1},
                                  0.012, True, {})),
        (1.5, EnvironmentEstimate(1.2, "spring_damper_affine",
                                  {"stiffness": 250.0, "damping": 2.0, "offset": -2.5},
                                  0.01, True, {})),
    ]
    with BagWriter(bag) as writer:
        for log_s, estimate in estimates:
            writer.write_environment(REMOTE_ENVIRONMENT_TOPIC, estimate,
                                     log_time_ns=round((EPOCH + log_s) * 1e9))
    assert surface_arrival(bag) == pytest.approx(EPOCH + 1.5, abs=1e-6)
    empty = tmp_path / "empty"
    with BagWriter(empty) as writer:
        writer.write_environment(REMOTE_ENVIRONMENT_TOPIC, estimates[0][1],
                                 log_time_ns=round(EPOCH * 1e9))
    assert surface_arrival(empty) == math.inf
