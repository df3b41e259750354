"""Closed-loop runs of the thesis scenarios and the `teleop experiment` command line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from teleop_bringup.cli import main
from teleop_bringup.experiment.metrics import compute_metrics
from teleop_bringup.experiment.runner import run
from teleop_bringup.experiment.scenarios import scenario
from teleop_core.bag import bag_info, iter_joint_samples

from teleop_core import topics


def _metrics(name: str, *assignments: str) -> dict[str, object]:
    chosen = scenario(name)
    return compute_metrics(run(chosen.build(chosen.resolve(list(assignments)))))


def test_delayed_motion_control_tracks_with_the_predictor_and_not_without() -> None:
    """thesis-6.2.2, 300 ms each way: free-motion RMSE < 2 % of A; PD on delayed data fails."""
    with_predictor = _metrics("thesis-6.2.2")
    without = _metrics("thesis-6.2.2", "predictor=off")
    amplitude = float(with_predictor["reference_amplitude_m"])  # type: ignore[arg-type]
    rmse = float(with_predictor["position_rmse_free_m"])  # type: ignore[arg-type]
    assert with_predictor["stable"] is True
    assert rmse < 0.02 * amplitude
    assert without["stable"] is False or float(without["position_rmse_free_m"]) > 5 * rmse  # type: ignore[arg-type]


def test_bilateral_control_without_delay_is_transparent() -> None:
    m = _metrics("thesis-6.2.1")
    assert m["stable"] is True
    assert float(m["position_rmse_m"]) < 1e-4  # type: ignore[arg-type]
    peak = float(m["peak_contact_force_n"])  # type: ignore[arg-type]
    assert peak > 1.0
    assert float(m["force_transparency_rmse_n"]) < 0.25 * peak  # type: ignore[arg-type]


def test_a_run_is_a_pure_function_of_its_settings() -> None:
    def signals(seed: int) -> dict[str, np.ndarray]:
        chosen = scenario("thesis-6.2.2")
        return run(chosen.build(chosen.resolve(["duration=2.5", f"seed={seed}"]))).signals

    a, b, c = signals(7), signals(7), signals(8)
    assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)
    assert not np.array_equal(a["f_s"], c["f_s"])


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["thesis-9.9"], "unknown scenario 'thesis-9.9'"),
        (["thesis-6.2.2", "--set", "gain=3"], "unknown key 'gain'"),
        (["thesis-6.2.2", "--set", "delay=-0.1"], "delay=-0.1: out of range"),
        (["thesis-6.2.2", "--set", "predictor=maybe"], "predictor=maybe: expected on or off"),
        (["thesis-6.2.2", "--set", "force_feedback=telepathy"], "force_feedback=telepathy"),
        (["thesis-6.2.2", "--set", "delay"], "expected key=value"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["experiment", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err
    assert len(err.splitlines()) == 1
    assert not out.exists()


def test_outputs_bag_metrics_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["experiment", "thesis-6.2.2", "--set", "duration=1.0", "--out", str(out), "--json"]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    stored = json.loads((out / "metrics.json").read_text())
    assert stored["metrics"]["position_rmse_m"] == pytest.approx(printed["position_rmse_m"])
    assert stored["settings"]["delay"] == 0.3
    assert (out / "responses.png").stat().st_size > 10_000
    info = bag_info(out / "bag")
    names = {t.name for t in info.topics}
    assert {topics.MASTER_STATE, topics.SLAVE_STATE, topics.SLAVE_DEVICE_COMMAND,
            topics.SLAVE_SIM_ENVIRONMENT_FORCE} <= names
    samples = list(iter_joint_samples(out / "bag", topics.SLAVE_STATE))
    assert len(samples) == 1000  # 1 s at the default 1 kHz bag rate
    answered = [s for s in samples if math.isfinite(s.echo_stamp)]
    assert answered
    assert all(s.stamp - s.echo_stamp == pytest.approx(0.3, abs=2e-3) for s in answered)
