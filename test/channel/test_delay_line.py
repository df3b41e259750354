"""DelayLine scheduling (exact delay, order, duplicates, loss, model change) and its statistics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from teleop_channel.delay_line import DelayLine
from teleop_channel.delay_models import (
    ConstantDelay,
    Duplicate,
    Loss,
    UniformJitter,
)
from teleop_channel.statistics import PERCENTILES, ChannelStatistics
from teleop_core.errors import ConfigError

DT = 1.0 / 5000.0


class _Scripted:
    """Delays taken in turn from a list (deterministic model for ordering tests)."""

    def __init__(self, delays: list[tuple[float, ...]]) -> None:
        self._delays = iter(delays)

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        return next(self._delays)


def _run(line: DelayLine[int], n: int, extra: int) -> list[tuple[int, int]]:
    """Push k at tick k for n ticks, pop at every tick for n + extra ticks: (tick, item) pairs."""
    out = []
    for k in range(n + extra):
        if k < n:
            line.push(k, k * DT)
        out.extend((k, item) for item in line.pop_due(k * DT))
    return out


def test_constant_delay_delivers_on_the_exact_tick() -> None:
    line: DelayLine[int] = DelayLine(ConstantDelay(0.3), np.random.default_rng(0))
    out = _run(line, 5000, 2000)
    assert [tick - item for tick, item in out] == [1500] * 5000
    assert line.pending == 0
    assert line.next_due() is None
    stats = line.statistics.as_dict()
    assert stats["sent"] == stats["delivered"] == 5000
    assert stats["lost"] == stats["duplicated"] == stats["reordered"] == 0
    assert stats["delay_p50_s"] == pytest.approx(0.3, abs=1e-12)
    assert stats["delay_max_s"] == pytest.approx(0.3, abs=1e-12)
    assert np.max(np.abs(line.statistics.delay_errors())) < 1e-12


def test_pop_time_measures_the_real_lateness_of_early_and_late_deliveries() -> None:
    """A delivery `early` before it is due records that as a negative error, not as on time
    (the channel node's tolerance), and a late pop its lateness."""
    line: DelayLine[str] = DelayLine(ConstantDelay(0.3), np.random.default_rng(0),
                                     measure_pop_time=True)
    line.push("early", 0.0)
    line.push("late", 0.001)
    assert line.pop_due(0.2999, early=0.0) == []
    assert line.pop_due(0.2999, early=2e-4) == ["early"]
    assert line.pop_due(0.3015) == ["late"]
    assert line.statistics.delay_errors() == pytest.approx([-1e-4, 5e-4], abs=1e-12)


def test_pop_due_order_next_due_and_pending() -> None:
    line: DelayLine[str] = DelayLine(_Scripted([(0.5,), (0.1,), (0.2,)]), np.random.default_rng(0))
    for name, t in (("a", 0.0), ("b", 0.1), ("c", 0.2)):
        assert line.push(name, t) == 1
    assert line.pending == 3
    assert line.next_due() == pytest.approx(0.2)
    assert line.pop_due(0.19) == []
    assert line.pop_due(0.2) == ["b"]
    assert line.pop_due(1.0) == ["c", "a"]  # due 0.4, then 0.5
    assert line.pop_due(2.0) == []
    assert line.statistics.reordered == 1  # a (sent 0.0) after c (sent 0.2)


def test_large_jitter_reorders_and_preserve_order_does_not() -> None:
    model = UniformJitter(0.05, 0.05)
    free: DelayLine[int] = DelayLine(model, np.random.default_rng(1))
    fifo: DelayLine[int] = DelayLine(model, np.random.default_rng(1), preserve_order=True)
    items_free = [item for _, item in _run(free, 2000, 1000)]
    items_fifo = [item for _, item in _run(fifo, 2000, 1000)]
    assert sorted(items_free) == items_fifo == list(range(2000))
    assert items_free != items_fifo
    assert free.statistics.reordered > 0
    assert fifo.statistics.reordered == 0
    errors = fifo.statistics.delay_errors()
    assert errors.min() > -1e-12  # held back, never early
    assert errors.max() > 0.01
    assert np.max(np.abs(free.statistics.delay_errors())) < 1e-12


def test_duplicates_are_delivered_twice() -> None:
    line: DelayLine[int] = DelayLine(
        Duplicate(ConstantDelay(0.1), 1.0, 0.01), np.random.default_rng(0)
    )
    out = _run(line, 100, 1000)
    assert sorted(item for _, item in out) == sorted(list(range(100)) * 2)
    assert line.statistics.duplicated == 100
    assert line.statistics.delivered == 200


def test_lost_messages_are_never_scheduled() -> None:
    line: DelayLine[int] = DelayLine(Loss(ConstantDelay(0.1), 1.0), np.random.default_rng(0))
    assert line.push(1, 0.0) == 0
    assert line.pending == 0
    assert line.pop_due(10.0) == []
    assert line.statistics.lost == line.statistics.sent == 1


def test_set_model_affects_subsequent_pushes_only() -> None:
    line: DelayLine[str] = DelayLine(ConstantDelay(0.3), np.random.default_rng(0))
    line.push("old", 0.0)
    line.set_model(ConstantDelay(0.1))
    line.push("new", 0.0)
    assert line.pop_due(0.1) == ["new"]
    assert line.pop_due(0.3) == ["old"]


def test_preserve_order_holds_after_a_delay_drop() -> None:
    line: DelayLine[str] = DelayLine(
        ConstantDelay(0.3), np.random.default_rng(0), preserve_order=True
    )
    line.push("old", 0.0)
    line.set_model(ConstantDelay(0.1))
    line.push("new", 0.01)
    assert line.pop_due(0.2) == []
    assert line.pop_due(0.3) == ["old", "new"]
    assert line.statistics.delay_errors()[1] == pytest.approx(0.19)


def test_measure_pop_time_reports_lateness() -> None:
    line: DelayLine[int] = DelayLine(
        ConstantDelay(0.3), np.random.default_rng(0), measure_pop_time=True
    )
    line.push(0, 1.0)
    assert line.pop_due(1.302) == [0]
    assert line.statistics.delays()[0] == pytest.approx(0.302)
    assert line.statistics.delay_errors()[0] == pytest.approx(0.002)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.lists(st.floats(0.0, 1.0), max_size=3).map(tuple), min_size=1, max_size=40),
    st.booleans(),
)
def test_every_scheduled_delivery_arrives_once_in_order(
    delays: list[tuple[float, ...]], preserve_order: bool
) -> None:
    line: DelayLine[int] = DelayLine(
        _Scripted(delays), np.random.default_rng(0), preserve_order=preserve_order
    )
    scheduled = sum(line.push(k, k * 0.01) for k in range(len(delays)))
    delivered: list[int] = []
    last_due = -1.0
    while (due := line.next_due()) is not None:
        assert due >= last_due
        last_due = due
        delivered.extend(line.pop_due(due))
    assert sorted(delivered) == sorted(k for k, d in enumerate(delays) for _ in d)
    assert len(delivered) == scheduled == line.statistics.delivered
    if preserve_order:
        assert delivered == sorted(delivered)
        assert line.statistics.reordered == 0


def test_statistics_percentiles_match_numpy() -> None:
    rng = np.random.default_rng(3)
    requested = rng.uniform(0.1, 0.5, 5000)
    delivered = requested + rng.exponential(0.01, 5000)
    stats = ChannelStatistics(capacity=8192)
    for r, d in zip(requested, delivered, strict=True):
        stats.record_sent(1)
        stats.record_delivery(0.0, float(r), float(d))
    out = stats.as_dict()
    for q, expected in zip(PERCENTILES, np.percentile(delivered, PERCENTILES), strict=True):
        assert out[f"delay_p{q}_s"] == pytest.approx(expected, rel=1e-12)
    error = delivered - requested
    for q, expected in zip(PERCENTILES, np.percentile(error, PERCENTILES), strict=True):
        assert out[f"delay_error_p{q}_s"] == pytest.approx(expected, rel=1e-9)
    assert out["delay_max_s"] == delivered.max()
    assert out["delay_error_max_s"] == pytest.approx(error.max(), rel=1e-12)
    assert out["delay_mean_s"] == pytest.approx(delivered.mean(), rel=1e-12)


def test_statistics_sample_is_bounded_and_systematic() -> None:
    values = np.arange(1000, dtype=float)
    stats = ChannelStatistics(capacity=16)
    for v in values:
        stats.record_delivery(0.0, 0.0, float(v))
    sample = stats.delays()
    assert len(sample) <= 16
    stride = int(sample[1] - sample[0])
    assert stride & (stride - 1) == 0  # a power of two
    np.testing.assert_array_equal(sample, values[::stride])
    assert stats.as_dict()["delay_max_s"] == 999.0
    assert stats.as_dict()["delay_mean_s"] == pytest.approx(499.5)
    assert stats.as_dict()["delay_p50_s"] == pytest.approx(499.5, abs=stride)


def test_statistics_counts_reorder_and_reset() -> None:
    stats = ChannelStatistics()
    for copies in (1, 0, 2, 3):
        stats.record_sent(copies)
    for send in (0.0, 0.2, 0.1, 0.1, 0.3, 0.0):
        stats.record_delivery(send, 0.1, 0.1)
    out = stats.as_dict()
    assert (out["sent"], out["lost"], out["duplicated"]) == (4, 1, 3)
    assert (out["delivered"], out["reordered"]) == (6, 2)
    stats.reset()
    out = stats.as_dict()
    assert out["sent"] == out["delivered"] == out["reordered"] == 0
    assert all(np.isnan(out[key]) for key in out if key.endswith("_s"))
    stats.record_delivery(5.0, 0.1, 0.1)
    assert stats.reordered == 0


@pytest.mark.parametrize("capacity", [0, 1, 7])
def test_statistics_capacity_must_be_even(capacity: int) -> None:
    with pytest.raises(ConfigError, match="capacity"):
        ChannelStatistics(capacity)
