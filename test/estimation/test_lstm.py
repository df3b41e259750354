"""LSTM baseline (table 6.2): parameter counts always; training and scoring when torch exists."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from teleop_bringup.dataset import estimation_experiments, generate
from teleop_bringup.lstm import (
    TABLE_6_2,
    LstmSettings,
    format_lstm_table,
    lstm_baseline,
    parameter_counts,
    require_torch,
)
from teleop_core.errors import ConfigError

THESIS_COUNTS = {1: 49, 2: 65, 3: 117, 4: 1401, 5: 5165, 6: 19517}


def test_architectures_have_the_table_6_2_parameter_counts() -> None:
    assert parameter_counts() == THESIS_COUNTS


def test_torch_builds_exactly_those_parameters() -> None:
    torch = pytest.importorskip("torch", reason="PyTorch is an optional extra (LSTM baseline)")
    from teleop_bringup.lstm import _network

    for number, arch in TABLE_6_2.items():
        net = _network(torch, arch)
        assert sum(p.numel() for p in net.parameters()) == THESIS_COUNTS[number]


def test_missing_torch_is_a_config_error_with_the_install_line(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import importlib

    real = importlib.import_module

    def no_torch(name: str, package: str | None = None) -> object:
        if name == "torch":
            raise ImportError("no torch")
        return real(name, package)

    monkeypatch.setattr(importlib, "import_module", no_torch)
    with pytest.raises(ConfigError, match=r"pip install torch==2\.13\.0"):
        require_torch()


@pytest.mark.parametrize(
    "settings",
    [LstmSettings(models=(7,)), LstmSettings(epochs=0), LstmSettings(train_fraction=1.0),
     LstmSettings(window_s=0.1, burn_in_s=0.2)],
)
def test_bad_settings(settings: LstmSettings) -> None:
    with pytest.raises(ConfigError):
        settings.check()


def test_training_lowers_the_loss_and_scores_against_rls(tmp_path: Path) -> None:
    pytest.importorskip("torch", reason="PyTorch is an optional extra (LSTM baseline)")
    list(generate(estimation_experiments(2.0), tmp_path, 1, rate_hz=1000.0))
    settings = LstmSettings(models=(2, 5), epochs=8, rate_hz=250.0, window_s=0.4,
                            burn_in_s=0.08, timing_steps=50)
    report = lstm_baseline(tmp_path, settings)
    assert [m.number for m in report.models] == [2, 5]
    assert report.test_samples == 3 * (500 - int(0.8 * 500))
    for m in report.models:
        assert m.parameters == THESIS_COUNTS[m.number]
        assert m.losses[-1] < m.losses[0]
        assert math.isfinite(m.test_rmse_n)
        assert m.step_us > 0.0
    assert report.rls_test_rmse_n < 1.0  # N; the online RLS needs no training
    assert np.isfinite(report.rls_test_r2)
    table = format_lstm_table(report)
    assert "5165" in table
    assert "RLS" in table
