"""Delay models: distributions against analytic binomial / CLT bounds, traces, config errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from teleop_channel.delay_models import (
    DELAY_PARAMETERS,
    ConstantDelay,
    DelayModel,
    Duplicate,
    GaussianJitter,
    Loss,
    Spikes,
    TraceDelay,
    UniformJitter,
    build_delay_model,
)
from teleop_core.errors import ConfigError


def _single(model: DelayModel, n: int, seed: int = 0, dt: float = 1e-3) -> np.ndarray:
    """Delays of n messages each delivered exactly once."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        (d,) = model.deliveries(k * dt, rng)
        out.append(d)
    return np.array(out)


def _lost(model: DelayModel, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([not model.deliveries(k * 1e-3, rng) for k in range(n)])


def _burst_lengths(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive True values."""
    padded = np.concatenate(([0], lost.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return edges[1::2] - edges[::2]


def test_constant_delay_is_exact() -> None:
    model = ConstantDelay(0.3)
    rng = np.random.default_rng(0)
    assert all(model.deliveries(t, rng) == (0.3,) for t in np.linspace(0.0, 10.0, 101))


def test_uniform_jitter_bounds_and_mean() -> None:
    delay, jitter, n = 0.3, 0.02, 20_000
    d = _single(UniformJitter(delay, jitter), n)
    assert d.min() >= delay - jitter
    assert d.max() <= delay + jitter
    assert d.min() < delay - 0.99 * jitter  # the whole interval is used
    assert d.max() > delay + 0.99 * jitter
    se = jitter / math.sqrt(3.0) / math.sqrt(n)
    assert abs(d.mean() - delay) < 5 * se


def test_uniform_jitter_clamps_at_zero() -> None:
    n = 20_000
    d = _single(UniformJitter(0.01, 0.02), n)
    assert d.min() == 0.0
    p = 0.25  # P(0.01 + U(-0.02, 0.02) < 0)
    assert abs(np.mean(d == 0.0) - p) < 5 * math.sqrt(p * (1 - p) / n)


def test_gaussian_jitter_is_truncated_not_clamped() -> None:
    mu, sigma, n = 0.01, 0.02, 20_000
    d = _single(GaussianJitter(mu, sigma), n)
    assert d.min() > 0.0  # redrawn, so no atom at 0
    alpha = -mu / sigma
    pdf = math.exp(-0.5 * alpha**2) / math.sqrt(2 * math.pi)
    tail = 0.5 * math.erfc(alpha / math.sqrt(2))  # 1 - Phi(alpha)
    expected = mu + sigma * pdf / tail
    assert abs(d.mean() - expected) < 5 * d.std() / math.sqrt(n)


def test_spikes_deterministic_from_seed_and_cover_expected_fraction() -> None:
    base, rate, magnitude, duration = 0.3, 1.0, 0.1, 0.2

    def run(seed: int) -> np.ndarray:
        return _single(Spikes(ConstantDelay(base), rate, magnitude, duration), 200_000, seed, 0.01)

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    in_spike = np.isclose(a, base + magnitude)
    assert np.all(in_spike | np.isclose(a, base))
    # Non-stacking spikes: P(active) = P(an onset within the last `duration`) = 1 - exp(-λ·dur).
    assert abs(in_spike.mean() - (1 - math.exp(-rate * duration))) < 0.02
    onsets = np.count_nonzero(np.diff(in_spike.astype(np.int8)) == 1)
    # 2000 s at 1 Hz: ~2000 onsets, of which a fraction exp(-λ·dur) starts a separate run.
    expected = rate * 2000.0 * math.exp(-rate * duration)
    assert abs(onsets - expected) < 5 * math.sqrt(expected)


def test_spikes_survive_a_clock_jump_back() -> None:
    model = Spikes(ConstantDelay(0.3), 5.0, 0.1, 0.5)
    rng = np.random.default_rng(0)
    values = [model.deliveries(t, rng)[0] for t in (*np.arange(0, 5, 0.01), *np.arange(0, 5, 0.01))]
    assert set(np.round(values, 12)) == {0.3, 0.4}


def test_trace_linear_and_hold_interpolation() -> None:
    times, delays = [0.0, 1.0, 3.0], [0.1, 0.3, 0.2]
    rng = np.random.default_rng(0)
    linear = TraceDelay(times, delays)
    hold = TraceDelay(times, delays, "hold")
    start = 100.0  # trace time 0 is aligned to the first send time
    for model in (linear, hold):
        assert model.deliveries(start, rng) == (0.1,)
    assert linear.deliveries(start + 0.5, rng)[0] == pytest.approx(0.2)
    assert linear.deliveries(start + 2.5, rng)[0] == pytest.approx(0.225)
    assert linear.deliveries(start + 10.0, rng) == (0.2,)
    assert hold.deliveries(start + 0.999, rng) == (0.1,)
    assert hold.deliveries(start + 1.0, rng) == (0.3,)
    assert hold.deliveries(start + 2.5, rng) == (0.3,)
    assert hold.deliveries(start + 10.0, rng) == (0.2,)
    assert linear.delay_at(-1.0) == 0.1


def test_trace_from_file(tmp_path: Path) -> None:
    path = tmp_path / "trace.csv"
    path.write_text("time_s,delay_s\n0,0.3\n2,0.5\n\n")
    model = TraceDelay.from_file(path)
    assert model.delay_at(1.0) == pytest.approx(0.4)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "line 1: header"),
        ("t,d\n0,0.3\n", "line 1: header"),
        ("time_s,delay_s\n", "no samples"),
        ("time_s,delay_s\n0,0.3\nabc,0.3\n", "line 3: expected two numbers"),
        ("time_s,delay_s\n0,0.3\n1\n", "line 3: expected two numbers"),
        ("time_s,delay_s\n0,0.3,7\n", "line 2: expected two numbers"),
        ("time_s,delay_s\n0,nan\n", "line 2: expected two numbers"),
        ("time_s,delay_s\n0,0.3\n1,-0.1\n", "line 3: negative delay"),
        ("time_s,delay_s\n0,0.3\n1,0.3\n1,0.3\n", "line 4: time 1.0 s does not increase"),
        ("time_s,delay_s\n0,0.3\n2,0.3\n1,0.3\n", "line 4: time 1.0 s does not increase"),
    ],
)
def test_trace_file_errors_name_file_and_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"bad\.csv") as info:
        TraceDelay.from_file(path)
    assert fragment in str(info.value)


def test_trace_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"missing\.csv: cannot read"):
        TraceDelay.from_file(tmp_path / "missing.csv")


@pytest.mark.parametrize(
    ("times", "delays", "interpolation"),
    [([], [], "linear"), ([0.0], [0.1, 0.2], "linear"), ([0.0], [0.1], "cubic")],
)
def test_trace_constructor_errors(
    times: list[float], delays: list[float], interpolation: str
) -> None:
    with pytest.raises(ConfigError):
        TraceDelay(times, delays, interpolation)


def test_bernoulli_loss_fraction_and_independence() -> None:
    p, n = 0.1, 50_000
    lost = _lost(Loss(ConstantDelay(0.3), p), n)
    assert abs(lost.mean() - p) < 5 * math.sqrt(p * (1 - p) / n)
    # Independent losses: burst lengths are geometric with mean 1/(1-p).
    assert abs(_burst_lengths(lost).mean() - 1 / (1 - p)) < 0.05


def test_burst_loss_mean_burst_length_and_fraction() -> None:
    p, burst, n = 0.1, 5.0, 200_000
    lost = _lost(Loss(ConstantDelay(0.3), p, burst), n)
    lengths = _burst_lengths(lost)
    # Geometric lengths, mean L, std sqrt(L(L-1)); ~n·p/L bursts.
    se = math.sqrt(burst * (burst - 1)) / math.sqrt(len(lengths))
    assert abs(lengths.mean() - burst) < 5 * se
    rho = 1 - 1 / burst - p / (burst * (1 - p))  # lag-1 correlation of the chain
    se_fraction = math.sqrt(p * (1 - p) / n * (1 + rho) / (1 - rho))
    assert abs(lost.mean() - p) < 5 * se_fraction


@pytest.mark.parametrize(("p", "expected"), [(0.0, False), (1.0, True)])
def test_loss_extremes(p: float, expected: bool) -> None:
    assert np.all(_lost(Loss(ConstantDelay(0.3), p, 3.0), 1000) == expected)


def test_duplicate_count_and_spacing() -> None:
    p, spacing, n = 0.2, 0.005, 20_000
    model = Duplicate(ConstantDelay(0.3), p, spacing)
    rng = np.random.default_rng(0)
    results = [model.deliveries(k * 1e-3, rng) for k in range(n)]
    doubles = [r for r in results if len(r) == 2]
    assert all(r == (0.3,) for r in results if len(r) == 1)
    assert abs(len(doubles) / n - p) < 5 * math.sqrt(p * (1 - p) / n)
    assert all(r[0] == 0.3 and r[1] == pytest.approx(0.3 + spacing) for r in doubles)


def test_loss_drops_duplicates_too() -> None:
    model = Loss(Duplicate(ConstantDelay(0.3), 1.0, 0.01), 1.0)
    assert model.deliveries(0.0, np.random.default_rng(0)) == ()


def test_build_defaults_and_composition(tmp_path: Path) -> None:
    assert isinstance(build_delay_model({}), ConstantDelay)
    assert build_delay_model({}).deliveries(0.0, np.random.default_rng(0)) == (0.3,)
    defaults = {key: spec.default for key, spec in DELAY_PARAMETERS.items()}
    assert isinstance(build_delay_model(defaults), ConstantDelay)
    assert isinstance(build_delay_model({"jitter": 0.01}), UniformJitter)
    assert isinstance(
        build_delay_model({"jitter": 0.01, "jitter_distribution": "gaussian"}), GaussianJitter
    )
    full = build_delay_model(
        {
            "jitter": 0.01,
            "spike_rate_hz": 1,
            "spike_magnitude": 0.1,
            "spike_duration": 0.1,
            "duplicate": 0.1,
            "loss": 0.1,
            "loss_burst": 2,
        }
    )
    assert isinstance(full, Loss)
    trace = tmp_path / "t.csv"
    trace.write_text("time_s,delay_s\n0,0.2\n")
    model = build_delay_model({"trace": str(trace), "trace_interpolation": "hold"})
    assert model.deliveries(5.0, np.random.default_rng(0)) == (0.2,)


def test_parameter_specs_are_consistent() -> None:
    for key, spec in DELAY_PARAMETERS.items():
        assert spec.description, key
        if isinstance(spec.default, str):
            assert not spec.choices or spec.default in spec.choices
        else:
            assert spec.minimum <= spec.default <= spec.maximum


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("jiter", 0.01),
        ("delay", -0.1),
        ("delay", math.nan),
        ("delay", math.inf),
        ("delay", "0.3"),
        ("delay", True),
        ("jitter", -0.01),
        ("jitter_distribution", "cauchy"),
        ("jitter_distribution", 1.0),
        ("spike_rate_hz", -1.0),
        ("spike_magnitude", -0.1),
        ("spike_duration", -0.1),
        ("loss", 1.5),
        ("loss", -0.1),
        ("loss_burst", 0.5),
        ("duplicate", 2.0),
        ("duplicate_spacing", -0.001),
        ("trace", "/nonexistent/trace.csv"),
        ("trace", 3.0),
        ("trace_interpolation", "cubic"),
    ],
)
def test_build_rejects_bad_key_or_value_naming_it(key: str, value: object) -> None:
    with pytest.raises(ConfigError) as info:
        build_delay_model({key: value})
    message = str(info.value)
    assert repr(key) in message
    assert repr(value) in message


def test_build_rejects_malformed_trace_and_jitter_on_trace(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,delay_s\n0,x\n")
    with pytest.raises(ConfigError, match=r"'trace' = .*bad\.csv.*line 2"):
        build_delay_model({"trace": str(bad)})
    good = tmp_path / "good.csv"
    good.write_text("time_s,delay_s\n0,0.3\n")
    with pytest.raises(ConfigError, match=r"'jitter' = 0\.01"):
        build_delay_model({"trace": str(good), "jitter": 0.01})
