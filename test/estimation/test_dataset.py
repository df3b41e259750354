"""Simulated estimation data sets: the table 6.1 protocol, the slave-site loop, bags, `bags/`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from teleop_bringup.cli import main
from teleop_bringup.comparison import load
from teleop_bringup.dataset import (
    DEVICE,
    ESTIMATION_SURFACE_M,
    MANIFEST,
    TABLE_6_1_MATERIALS,
    Experiment,
    ForceSteps,
    SinusoidMotion,
    estimation_experiments,
    generate,
    read_manifest,
    saturation_depth,
    seeds,
    simulate,
    table_6_1,
    write_bag,
)
from teleop_core.bag import bag_info, iter_wrench
from teleop_core.device import THESIS_FORCE_LIMIT_N
from teleop_core.errors import ConfigError
from teleop_sim.environments import MATERIALS

REPO = Path(__file__).resolve().parents[2]
BAGS = REPO / "bags"


def _run(exp: Experiment, seed: int = 0) -> np.ndarray:
    return np.array(list(simulate(exp, np.random.default_rng(seed))))


def test_table_6_1_is_five_materials_by_eighteen_references() -> None:
    experiments = table_6_1()
    assert len(experiments) == 90
    assert len({e.name for e in experiments}) == 90
    for name in TABLE_6_1_MATERIALS:
        mine = [e for e in experiments if e.material == name]
        sines = [e for e in mine if isinstance(e.motion, SinusoidMotion)]
        steps = [e for e in mine if isinstance(e.motion, ForceSteps)]
        assert len(sines) == 10
        assert len(steps) == 8
        for e in sines:
            assert isinstance(e.motion, SinusoidMotion)
            assert e.motion.amplitude_m == 0.035
            depth = e.motion.centre_m + e.motion.amplitude_m - e.contact_position_m
            assert 0.0 < depth <= 0.010 + 1e-12
            assert depth < saturation_depth(MATERIALS[name])  # below the actuator limit
            assert e.duration_s >= 2.0 / e.motion.frequency_hz - 1e-9
        for e in steps:
            assert isinstance(e.motion, ForceSteps)
            assert e.motion.level_n <= 0.5 * THESIS_FORCE_LIMIT_N + 1e-12
            # the deepest static push still fits the stroke
            push = (e.motion.level_n / MATERIALS[name].stiffness) ** (1.0 / MATERIALS[name]
                                                                       .exponent)
            assert e.contact_position_m + push < DEVICE.position_max_m


def test_simulation_is_reproducible_from_the_seed() -> None:
    exp = estimation_experiments(1.0)[2]
    a, b, c = _run(exp, 3), _run(exp, 3), _run(exp, 4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert len(a) == 5000


def test_position_loop_presses_a_kelvin_voigt_surface_to_k_times_depth() -> None:
    # quasi-static: 0.05 Hz into stiff rubber (6 kN/m) up to 1 mm; the DOB tracks the reference,
    # the true force is k·δ (+ b·q̇, tiny at this speed) and the RFOB differs from it only by
    # the friction it cannot model at a crawl (≤ F_c: the slider sticks, tanh(q̇/1 mm/s) ≪ 1)
    q_e = 0.01
    exp = Experiment("slow", "stiff_rubber", q_e, SinusoidMotion(0.001, 0.05, q_e), 10.0)
    _t, q, _v, f, f_env = _run(exp).T
    deep = q - q_e > 0.5e-3
    k = MATERIALS["stiff_rubber"].stiffness
    np.testing.assert_allclose(f_env[deep], k * (q[deep] - q_e), atol=0.05)
    assert np.max(np.abs(f[deep] - f_env[deep])) < DEVICE.coulomb_friction_n + 0.05
    free = q < q_e - 0.3e-3
    assert np.all(f_env[free] == 0.0)
    assert np.max(np.abs(f[free])) < DEVICE.coulomb_friction_n + 0.05


def test_force_steps_reach_their_level_and_start_from_free_motion() -> None:
    q_e = 0.005
    level = 3.0
    exp = Experiment("steps", "hard_sponge", q_e, ForceSteps(level, 1.0, 0.5, q_e - 0.005), 2.0)
    t, _q, _v, f, f_env = _run(exp).T
    plateau = ((t % 1.0) > 0.4) & ((t % 1.0) < 0.5)
    assert np.mean(f[plateau]) == pytest.approx(level, rel=0.03)
    assert np.mean(f_env[plateau]) == pytest.approx(level, rel=0.06)
    released = (t % 1.0) > 0.9
    assert np.all(f_env[released] == 0.0)
    assert np.max(f[(t % 1.0) < 0.01]) < 0.5  # the smooth step makes no false contact


def test_bag_holds_state_and_ground_truth_decimated(tmp_path: Path) -> None:
    exp = estimation_experiments(0.5)[1]
    written = write_bag(exp, tmp_path / "b", np.random.default_rng(0), rate_hz=1000.0)
    assert written == 500
    info = {t.name: (t.msgtype, t.count) for t in bag_info(tmp_path / "b").topics}
    assert info == {"/slave/state": ("sensor_msgs/msg/JointState", 500),
                    "/slave/sim/environment_force": ("geometry_msgs/msg/WrenchStamped", 500)}
    full = _run(exp)[::5]
    data = load(tmp_path / "b", "/slave/state")
    np.testing.assert_allclose(data.stamp, full[:, 0], atol=1e-12)
    np.testing.assert_array_equal(data.position, full[:, 1])
    np.testing.assert_array_equal(data.effort, full[:, 3])
    truth = np.array(list(iter_wrench(tmp_path / "b", "/slave/sim/environment_force")))
    np.testing.assert_array_equal(truth[:, 1], full[:, 4])


def test_generate_in_parallel_writes_the_same_bags(tmp_path: Path) -> None:
    experiments = estimation_experiments(1.0)
    serial = list(generate(experiments, tmp_path / "a", 5, rate_hz=1000.0))
    parallel = list(generate(experiments, tmp_path / "b", 5, rate_hz=1000.0, jobs=2))
    assert [n for *_, n in serial] == [n for *_, n in parallel] == [1000] * 3
    for e in experiments:
        a, b = load(tmp_path / "a" / e.name, "/slave/state"), load(tmp_path / "b" / e.name,
                                                                   "/slave/state")
        np.testing.assert_array_equal(np.column_stack(a), np.column_stack(b))


def test_cli_generates_lists_and_refuses_to_overwrite(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "d"
    args = ["dataset", "thesis-6.2.4", "--out", str(out), "--rate", "1000", "--only", "6.2.4-2"]
    assert main(args) == 0
    assert "1 bags" in capsys.readouterr().out
    manifest = read_manifest(out)
    assert set(manifest) == {"thesis-6.2.4-2"}
    assert manifest["thesis-6.2.4-2"]["material"] == "soft_sponge"
    assert json.loads((out / MANIFEST).read_text())["rate_hz"] == 1000.0
    assert main(args) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["dataset", "table-6.1", "--list"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 90
    assert main(["dataset", "table-9.9", "--out", str(out)]) == 2
    assert "unknown data set" in capsys.readouterr().err
    assert main(["dataset", "thesis-6.2.4", "--out", str(out), "--rate", "9000"]) == 2


def test_experiment_validation() -> None:
    with pytest.raises(ConfigError, match="unknown material"):
        Experiment("x", "wood", 0.01, SinusoidMotion(0.01, 1.0, 0.0), 1.0)
    with pytest.raises(ConfigError, match="stroke"):
        Experiment("x", "soft_sponge", 0.05, SinusoidMotion(0.01, 1.0, 0.0), 1.0)
    with pytest.raises(ConfigError, match="rate"):
        write_bag(estimation_experiments(0.1)[0], Path("/nonexistent/x"),
                  np.random.default_rng(0), rate_hz=0.0)


def test_sample_bags_are_small_documented_and_regenerate_exactly(tmp_path: Path) -> None:
    readme = (BAGS / "README.md").read_text(encoding="utf-8")
    manifest = read_manifest(BAGS)
    experiments = estimation_experiments()
    total = 0
    for e in experiments:
        path = BAGS / e.name
        size = sum(p.stat().st_size for p in path.iterdir())
        total += size
        assert f"`{e.name}`" in readme
        assert manifest[e.name]["material"] == e.material
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        assert meta["rosbag2_bagfile_information"]["message_count"] == 2 * 6000
    assert total < 5 * 2**20
    # the committed bags are `teleop dataset thesis-6.2.4 --rate 1000` with the default seed 1
    rng = seeds(1, len(experiments))
    for e, r in zip(experiments, rng, strict=True):
        if e.name != "thesis-6.2.4-3":
            continue
        write_bag(e, tmp_path / e.name, r, rate_hz=1000.0)
        mine, committed = load(tmp_path / e.name, "/slave/state"), load(BAGS / e.name,
                                                                         "/slave/state")
        np.testing.assert_array_equal(np.column_stack(mine), np.column_stack(committed))
    assert math.isclose(ESTIMATION_SURFACE_M, 0.01)
