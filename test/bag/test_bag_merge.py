"""merge_bags: the per-process parts of a composed graph's recording into one bag, in log-time
order, every message kept; a damaged part is an error, or reported and merged up to the damage."""

from __future__ import annotations

from pathlib import Path

import pytest
from teleop_core.bag import BagWriter, iter_joint_samples
from teleop_core.bag.merge import merge_bags
from teleop_core.errors import BagError
from teleop_core.samples import JointSample


def _part(path: Path, topic: str, stamps: list[float]) -> Path:
    with BagWriter(path) as bag:
        for stamp in stamps:
            bag.write_joint_sample(topic, JointSample(stamp, stamp, 0.0, 0.0), "axis")
    return path


def _damaged(path: Path) -> Path:
    """A part whose process was killed before its writer wrote anything readable."""
    path.mkdir()
    (path / f"{path.name}.mcap").write_bytes(b"\x00" * 64)
    return path


def test_parts_are_interleaved_by_log_time_and_nothing_is_lost(tmp_path: Path) -> None:
    master = _part(tmp_path / "master", "/master/state", [1.0, 1.002, 1.004])
    slave = _part(tmp_path / "slave", "/slave/state", [1.001, 1.003])
    counts = merge_bags([master, slave], tmp_path / "bag")
    assert counts == {"/master/state": 3, "/slave/state": 2}
    assert [s.stamp for s in iter_joint_samples(tmp_path / "bag", "/slave/state")] \
        == pytest.approx([1.001, 1.003])
    assert merge_bags([master, slave], tmp_path / "only", topics=["/slave/state"]) \
        == {"/slave/state": 2}


def test_a_damaged_part_is_an_error_naming_it(tmp_path: Path) -> None:
    good = _part(tmp_path / "master", "/master/state", [1.0])
    bad = _damaged(tmp_path / "slave")
    with pytest.raises(BagError, match="slave"):
        merge_bags([good, bad], tmp_path / "bag")


def test_a_damaged_part_is_reported_and_the_rest_merged(tmp_path: Path) -> None:
    good = _part(tmp_path / "master", "/master/state", [1.0, 1.001])
    bad = _damaged(tmp_path / "slave")
    reported: list[tuple[Path, str]] = []
    counts = merge_bags([good, bad], tmp_path / "bag",
                        on_unreadable=lambda part, exc: reported.append((part, str(exc))))
    assert counts == {"/master/state": 2}
    assert [part for part, _ in reported] == [bad]
    assert "not a bag" in reported[0][1]
    assert len(list(iter_joint_samples(tmp_path / "bag", "/master/state"))) == 2
