"""`teleop estimate`: the fast JointState decoder, the JSON result, figures, bad input, and the
must-show figures on a Kelvin–Voigt contact simulated through the full slave-site loop."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from teleop_bringup.cli import main
from teleop_bringup.dataset import Experiment, SinusoidMotion, write_bag
from teleop_bringup.estimate import EstimateConfig, convergence_time, estimate_bag
from teleop_core.bag import BagWriter, iter_joint_samples, iter_messages, iter_raw
from teleop_core.bag.decode import iter_joint_arrays
from teleop_core.bag.writer import JOINT_STATE, TYPESTORE
from teleop_core.samples import JointSample
from teleop_core.wire import encode_joint_state, encode_wrench, ns_to_stamp
from teleop_sim.environments import MATERIALS

STATE = "/slave/state"
SURFACE = 0.01


@pytest.fixture(scope="module")
def kv_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """stiff rubber (Kelvin–Voigt 6 kN/m, 10 N·s/m), 1 Hz sinusoid 4 mm before to 1 mm into it,
    through LinearMotor + DOB + RFOB at 5 kHz, written to a bag."""
    path = tmp_path_factory.mktemp("kv") / "kv"
    experiment = Experiment("kv", "stiff_rubber", SURFACE,
                            SinusoidMotion(0.0025, 1.0, SURFACE - 0.0015), 4.0)
    write_bag(experiment, path, np.random.default_rng(11))
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    out, err = capsys.readouterr()
    return status, out, err


# --- chunked JointState decoding ---------------------------------------------------------


def joint_state_cdr(
    stamp_ns: int, joint: str, position: float, velocity: float, effort: float
) -> bytes:
    """The codec's one-joint JointState (no echo) at `stamp_ns`."""
    return encode_joint_state(JointSample(ns_to_stamp(stamp_ns), position, velocity, effort),
                              joint)


def test_the_bag_writer_stores_the_codec_bytes(tmp_path: Path) -> None:
    sample = JointSample(12.3456789, 0.0123, -0.004, 2.5)
    with BagWriter(tmp_path / "b") as bag:
        bag.write_joint_sample(STATE, sample, "slave")
        bag.write_wrench("/w", 12.3456789, -1.25)
    (_, _, _, js), = iter_raw(tmp_path / "b", STATE)
    (_, _, _, w), = iter_raw(tmp_path / "b", "/w")
    assert encode_joint_state(sample, "slave") == bytes(js)
    assert encode_wrench(12.3456789, -1.25, "") == bytes(w)


def _write_states(path: Path, messages: list[bytes]) -> None:
    with BagWriter(path) as bag:
        bag.add_topic(STATE, JOINT_STATE)
        for i, data in enumerate(messages):
            bag.write_raw(STATE, i * 1000, data)


def _joint_state(stamp_ns: int, names: list[str], position: list[float], velocity: list[float],
                 effort: list[float], frame: str = "x", little: bool = True) -> bytes:
    msg = TYPESTORE.types[JOINT_STATE](
        header=TYPESTORE.types["std_msgs/msg/Header"](
            stamp=TYPESTORE.types["builtin_interfaces/msg/Time"](
                sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
            frame_id=frame),
        name=names, position=np.array(position, dtype=float),
        velocity=np.array(velocity, dtype=float), effort=np.array(effort, dtype=float))
    return bytes(TYPESTORE.serialize_cdr(msg, JOINT_STATE, little_endian=little))


def test_decoder_equals_the_generic_reader_on_mixed_layouts(tmp_path: Path) -> None:
    messages = [joint_state_cdr(i * 200_000, "slave", 0.01 * i, 0.1, -0.5 * i) for i in range(9)]
    messages += [
        _joint_state(2_000_000, ["a", "b"], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]),
        _joint_state(2_100_000, ["slave", "echo_stamp"], [0.5, 7.25], [0.2, 0.0], [1.5, 0.0]),
        _joint_state(2_200_000, ["j"], [0.3], [], []),  # empty arrays → NaN
        _joint_state(2_300_000, [], [], [], [], frame="a long frame id"),
        _joint_state(2_400_000, ["big"], [0.7], [0.8], [0.9], little=False),
        joint_state_cdr(2_500_000, "slave", math.nan, 0.0, 1.0),
        joint_state_cdr(1_700_000_000_123_456_789, "slave", 0.1, 0.2, 0.3),  # epoch stamp
    ]
    _write_states(tmp_path / "mixed", messages)
    scalar = np.array([tuple(s) for s in iter_joint_samples(tmp_path / "mixed", STATE)])
    for chunk_size in (1, 4, 4096):
        fast = np.concatenate([np.column_stack(c) for c in
                               iter_joint_arrays(tmp_path / "mixed", STATE, chunk=chunk_size)])
        np.testing.assert_array_equal(fast, scalar)
    # the codec reads the layouts rosbags' generic deserializer reads, to the ulp of a stamp
    generic = [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) / 10**9  # type: ignore[attr-defined]
               for _, _, m in iter_messages(tmp_path / "mixed", STATE)]
    np.testing.assert_array_equal(scalar[:-1, 0], generic[:-1])
    np.testing.assert_allclose(scalar[-1, 0], generic[-1], rtol=1e-15)  # epoch: within an ulp


def test_decoder_rejects_corrupt_messages(tmp_path: Path) -> None:
    good = joint_state_cdr(0, "slave", 0.0, 0.0, 0.0)
    _write_states(tmp_path / "bad", [good, good[:30]])
    from teleop_core.errors import BagError

    with pytest.raises(BagError, match=r"message 2 .* does not decode"):
        list(iter_joint_arrays(tmp_path / "bad", STATE))


# --- the must-show figures -------------------------------------------------------------


def test_must_show_kelvin_voigt_stiffness_surface_and_reconstruction(
    kv_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truth = MATERIALS["stiff_rubber"]
    status, out, err = _run([ "estimate", str(kv_bag), "--json"], capsys)
    assert status == 0, err
    result = json.loads(out)
    p = result["parameters"]
    assert set(p) == {"stiffness", "damping", "contact_position"}
    assert abs(p["stiffness"] / truth.stiffness - 1.0) < 0.03
    assert abs(p["contact_position"] - SURFACE) < 0.2e-3
    assert result["force_reconstruction_rmse_n"] <= 1.5 * result["batch_rmse_n"]
    assert result["samples"] == 20000
    assert 0 < result["contact_samples"] < result["samples"]
    assert set(result["convergence_time_s"]) == set(p)
    # the thesis' crossing latch on the same data: the bias the refinement removes
    status, out, _ = _run(["estimate", str(kv_bag), "--json", "--latch", "crossing"], capsys)
    crossing = json.loads(out)["parameters"]
    assert crossing["stiffness"] / truth.stiffness - 1.0 > 0.05
    assert crossing["contact_position"] - SURFACE > 50e-6


@pytest.mark.parametrize(
    ("model", "names"),
    [("mass_spring_damper", {"mass", "damping", "stiffness"}),
     ("hardening_spring", {"stiffness", "damping", "hardening"}),
     ("spring_damper_affine", {"stiffness", "damping", "offset"}),
     ("hunt_crossley", {"stiffness", "damping"})],
)
def test_each_model_reports_its_parameters(kv_bag: Path, model: str, names: set[str],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _run(["estimate", str(kv_bag), "--json", "--model", model,
                             "--estimator", "averaged_rls", "--window", "20"], capsys)
    assert status == 0, err
    result = json.loads(out)
    assert set(result["parameters"]) == names | {"contact_position"}
    assert result["estimator"] == "averaged_rls"


def test_out_writes_figures_trace_and_json(kv_bag: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(["estimate", str(kv_bag), "--out", str(tmp_path / "o"),
                           "--estimator", "sliding_window_rls", "--window", "300"], capsys)
    assert status == 0
    for name in ("estimate.json", "trace.csv", "force.png", "parameters.png"):
        assert (tmp_path / "o" / name).stat().st_size > 0
        assert name in out
    header = (tmp_path / "o" / "trace.csv").read_text().splitlines()[0]
    assert header.endswith("stiffness,damping,contact_position")
    assert "samples/s" in out


def test_constant_memory_trace_is_bounded(kv_bag: Path) -> None:
    result = estimate_bag(kv_bag, EstimateConfig(trace_points=100, trace_period_s=2e-4))
    assert 50 <= len(result.trace.stamp) < 100
    assert result.samples == 20000


def test_convergence_time_is_the_last_exit_from_the_band() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    assert convergence_time(t, np.array([0.0, 50.0, 120.0, 95.0, 100.0]), 1.0) == 2.0
    assert convergence_time(t, np.array([100.0] * 5), 0.0) == 0.0
    assert math.isnan(convergence_time(t, np.array([1.0] * 5), math.nan))


# --- bad input ---------------------------------------------------------------------------


def _truncated(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    mcap = next(dst.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    (dst / "metadata.yaml").unlink()
    return dst


def _nan_bag(path: Path) -> Path:
    with BagWriter(path) as bag:
        for i in range(100):
            effort = math.nan if i == 40 else 0.0
            bag.write_joint_sample(STATE, JointSample(i * 1e-3, 0.0, 0.0, effort), "slave")
    return path


@pytest.mark.parametrize(
    ("make", "extra", "message"),
    [
        (lambda b, t: b, ["--topic", "/nothing"], "topic /nothing not in bag"),
        (lambda b, t: b, ["--topic", "/slave/sim/environment_force"], "has type"),
        (lambda b, t: _truncated(b, t / "cut"), [], "truncated or corrupt"),
        (lambda b, t: _nan_bag(t / "nan"), [], "non-finite effort"),
        (lambda b, t: t / "missing", [], "does not exist"),
        (lambda b, t: b, ["--forgetting", "1.5"], "forgetting factor"),
        (lambda b, t: b, ["--forgetting", "0"], "forgetting factor"),
        (lambda b, t: b, ["--estimator", "averaged_rls", "--window", "1"], "shorter than"),
        (lambda b, t: b, ["--estimator", "sliding_window_rls", "--window", "2", "--model",
                          "hardening_spring"], "shorter than the 3 parameters"),
        (lambda b, t: b, ["--model", "maxwell"], "unknown contact model 'maxwell'"),
        (lambda b, t: b, ["--estimator", "kalman"], "unknown estimator 'kalman'"),
        (lambda b, t: b, ["--window", "10"], "window does not apply to 'rls'"),
        (lambda b, t: b, ["--estimator", "sliding_window_rls", "--forgetting", "0.99"],
         "does not apply to sliding_window_rls"),
        (lambda b, t: b, ["--contact-threshold", "-1"], "threshold"),
        (lambda b, t: b, ["--force-lag", "-5"], "--force-lag"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(kv_bag: Path, tmp_path: Path, make: object,
                                          extra: list[str], message: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    bag = make(kv_bag, tmp_path)  # type: ignore[operator]
    status, out, err = _run(["estimate", str(bag), *extra], capsys)
    assert status == 2
    assert message in err
    assert "Traceback" not in err
    assert err.count("\n") == 1
    assert out == ""


def test_skip_nonfinite_counts_instead_of_failing(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(["estimate", str(_nan_bag(tmp_path / "nan")), "--json",
                           "--skip-nonfinite"], capsys)
    assert status == 0
    result = json.loads(out)
    assert result["samples"] == 100
    assert result["rejected"] == 1
    assert result["contact_samples"] == 0
