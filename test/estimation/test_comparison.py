"""The models × estimators comparison (`teleop compare`) on small simulated and exact bags."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from teleop_bringup.cli import main
from teleop_bringup.comparison import ESTIMATORS, MODELS, compare, format_table
from teleop_bringup.dataset import (
    MANIFEST,
    Experiment,
    SinusoidMotion,
    generate,
    write_manifest,
)
from teleop_bringup.estimate import EstimateConfig
from teleop_core.bag import BagWriter
from teleop_core.samples import JointSample

K, B, Q_E = 4000.0, 20.0, 0.01


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Kelvin–Voigt and a Hunt–Crossley recording, 2 s at 1 kHz, with their manifest."""
    out = tmp_path_factory.mktemp("set")
    experiments = [
        Experiment("rubber", "stiff_rubber", Q_E, SinusoidMotion(0.0025, 1.0, Q_E - 0.0015), 2.0),
        Experiment("sponge", "soft_sponge", Q_E, SinusoidMotion(0.008, 1.0, Q_E), 2.0),
    ]
    list(generate(experiments, out, 3, rate_hz=1000.0))
    write_manifest(out / MANIFEST, experiments, 3, 1000.0)
    return out


def test_every_pair_is_scored_over_every_bag(simulated: Path) -> None:
    result = compare(simulated, EstimateConfig(), jobs=1)
    assert [(p.model, p.estimator) for p in result.pairs] == [
        (m, e) for m in MODELS for e in ESTIMATORS]
    assert len(result.scores) == 9 * 2
    for p in result.pairs:
        assert p.bags == 2
        assert p.rmse_n > 0.0
        assert p.batch_ratio > 0.0
        assert math.isfinite(p.k_error)  # from the Kelvin–Voigt bag only
        assert 0.0 <= p.q_e_error_m < 5e-3
        assert p.row_cost_us > 0.0
        assert p.sample_cost_us > 0.0
        if p.model == "spring_damper":
            assert math.isnan(p.third_positive)
            assert p.k_error < 0.05
        else:
            assert 0.0 <= p.third_positive <= 1.0
    table = format_table(result)
    for name in (*MODELS, *ESTIMATORS):
        assert name in table


def _exact_bag(path: Path) -> None:
    """Kelvin–Voigt force with no lag, noise or friction: f̂ = k δ + b q̇ exactly."""
    t = np.arange(4000) * 1e-3
    w = 2.0 * math.pi
    q = Q_E - 1e-3 + 1.5e-3 * (1.0 - np.cos(w * t))
    v = 1.5e-3 * w * np.sin(w * t)
    f = np.where(q > Q_E, np.maximum(K * (q - Q_E) + B * v, 0.0), 0.0)
    with BagWriter(path) as bag:
        for row in zip(t.tolist(), q.tolist(), v.tolist(), f.tolist(), strict=True):
            bag.write_joint_sample("/slave/state", JointSample(*row), "slave")


def test_exact_data_every_estimator_recovers_the_law(tmp_path: Path) -> None:
    _exact_bag(tmp_path / "exact")
    config = EstimateConfig(force_lag_rad_s=None, contact_threshold_n=0.3)
    result = compare(tmp_path, config, models=("spring_damper",), jobs=1)
    for score in result.scores:
        assert score.parameters["stiffness"] == pytest.approx(K, rel=1e-3)
        assert score.parameters["damping"] == pytest.approx(B, rel=1e-2)
        assert score.parameters["contact_position"] == pytest.approx(Q_E, abs=1e-6)
    assert all(math.isnan(p.k_error) for p in result.pairs)  # no manifest: no truth


def test_cli_prints_the_table_and_json(simulated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(simulated), "--jobs", "2", "--models", "spring_damper",
                 "--estimators", "rls", "sliding_window_rls"]) == 0
    out = capsys.readouterr().out
    assert "spring_damper        rls" in out
    assert "sliding_window_rls" in out
    assert main(["compare", str(simulated), "--jobs", "1", "--json", "--models",
                 "spring_damper", "--estimators", "rls"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["pairs"][0]["model"] == "spring_damper"


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["compare", "/nonexistent"], "not a folder of bags"),
     (["compare", "{tmp}"], "holds no bags"),
     (["compare", "{set}", "--models", "maxwell"], "unknown contact model"),
     (["compare", "{set}", "--jobs", "-1"], "--jobs")],
)
def test_cli_rejects_bad_input(simulated: Path, tmp_path: Path, argv: list[str], message: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    argv = [a.format(tmp=tmp_path, set=simulated) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
