"""`teleop demo`'s verdict: the live run against the offline run of the same scenario."""

from __future__ import annotations

import math

from teleop_bringup.commands.demo import off_bar

OFFLINE = {"position_rmse_m": 2e-4, "force_transparency_rmse_known_n": 0.12,
           "recorded_fraction": None}


def _live(tracking: float, transparency: float, recorded: float) -> dict[str, float]:
    return {"position_rmse_m": tracking, "force_transparency_rmse_known_n": transparency,
            "recorded_fraction": recorded}


def test_a_live_run_within_the_bar_meets_it() -> None:
    assert off_bar(_live(2.9e-4, 0.23, 0.995), OFFLINE) == []


def test_each_miss_is_named() -> None:
    missed = off_bar(_live(3.1e-4, 0.25, 0.99), OFFLINE)
    assert [m.split()[0] for m in missed] == [
        "position_rmse_m", "force_transparency_rmse_known_n", "recorded_fraction"]
    assert "1.55x" in missed[0]


def test_a_metric_that_could_not_be_computed_misses() -> None:
    assert len(off_bar(_live(math.nan, 0.1, math.nan), OFFLINE)) == 2
