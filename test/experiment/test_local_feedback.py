"""Local force feedback through the estimated environment under delay (thesis 4.4, 6.2.5).

Offline runs are deterministic: the figures asserted here are the ones docs/teleoperation.md
tabulates (`teleop sweep`), with the margins those tables show.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from teleop_bringup.cli import main
from teleop_bringup.experiment.metrics import compute_metrics, known_contacts
from teleop_bringup.experiment.runner import run
from teleop_bringup.experiment.scenarios import scenario
from teleop_core.errors import ConfigError


def _metrics(name: str, *assignments: str) -> dict[str, Any]:
    chosen = scenario(name)
    return compute_metrics(run(chosen.build(chosen.resolve(list(assignments)))))


def test_known_contacts_are_those_the_master_entered_after_it_had_a_surface() -> None:
    contact = np.array([0, 1, 1, 0, 0, 1, 1, 1, 0, 1, 1], dtype=bool)
    echo = np.arange(contact.size) - 2.0  # the master commanded each sample 2 periods earlier
    mask = known_contacts(contact, echo, known_at=2.5)
    # episodes start at 1 (echo −1), 5 (echo 3) and 9 (echo 7): the first is unknown
    assert mask.tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 0, 1, 1]
    assert not known_contacts(contact, echo, known_at=math.inf).any()
    assert known_contacts(contact, echo, known_at=-10.0).tolist() == contact.tolist()


@pytest.mark.parametrize("name", ["thesis-6.2.5-1", "thesis-6.2.5-2", "thesis-6.2.5-3"])
def test_local_feedback_is_stable_passive_and_transparent_at_one_second(name: str) -> None:
    """1 s each way: stable, passive, and on the contacts the master entered with an estimate
    the force error stays under 10 % of the peak contact force (measured 3.7-5.6 %)."""
    m = _metrics(name, "delay=1.0")
    assert m["stable"]
    assert m["passive"]
    assert m["force_transparency_rmse_known_n"] < 0.1 * m["peak_contact_force_n"]


def test_delayed_reflection_is_active_and_worse_than_local_rendering() -> None:
    """6.2.5-2 at 300 ms: the delayed slave force returns energy to the operator and errs
    > 3x the local rendering over the same kind of contacts (measured 14x)."""
    local = _metrics("thesis-6.2.5-2")
    delayed = _metrics("thesis-6.2.5-2", "force_feedback=delayed")
    assert local["passive"]
    assert not delayed["passive"]
    assert delayed["force_transparency_rmse_known_n"] > 3 * local["force_transparency_rmse_known_n"]


def test_ground_truth_rendering_bounds_the_estimate_from_below() -> None:
    """The true material rendered from the start renders the first contact too, and on the
    known contacts the estimate comes within 0.05 N of it (6.2.5-2, 300 ms)."""
    truth = _metrics("thesis-6.2.5-2", "rendering.source=ground_truth")
    estimate = _metrics("thesis-6.2.5-2")
    assert truth["force_transparency_rmse_n"] < 0.5 * estimate["force_transparency_rmse_n"]
    known = estimate["force_transparency_rmse_known_n"]
    assert truth["force_transparency_rmse_known_n"] <= known < truth[
        "force_transparency_rmse_known_n"] + 0.05


def test_ground_truth_needs_a_single_material() -> None:
    chosen = scenario("material-change")
    with pytest.raises(ConfigError, match="ground_truth needs one material"):
        chosen.build(chosen.resolve(["rendering.source=ground_truth"]))


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--feedback", "local,telepathy"], "force_feedback=telepathy"),
        (["--delays", "0.3,-1"], "need one or more delays >= 0"),
        (["--scenario", "material-change", "--feedback", "ground_truth"],
         "ground_truth needs one material"),
    ],
)
def test_sweep_rejects_bad_input_before_running(
    argv: list[str], words: str, capsys: pytest.CaptureFixture[str], tmp_path: Any
) -> None:
    out = tmp_path / "sweep"
    assert main(["sweep", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err
    assert not out.exists()
