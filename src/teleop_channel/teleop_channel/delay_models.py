"""One-way delay models of an emulated network path (seconds, per message).

A model answers, for one message sent at ``send_time``, the one-way delays with which it is
delivered: ``()`` lost, ``(d,)`` delivered once, ``(d1, d2)`` duplicated. Models compose by
wrapping (``Loss(Duplicate(Spikes(UniformJitter(0.3, 0.02), ...), ...), ...)``); stateful models
(spikes, burst loss, trace alignment) must be called in send order, one instance per direction.
All randomness comes from the ``numpy.random.Generator`` passed to each call. The thesis uses a
constant 300 ms in both channels (6.2.2); the other models widen the test envelope of the
time-stamp-driven predictor (4.19–4.27).
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import Protocol

import numpy as np
from teleop_core.errors import ConfigError


class DelayModel(Protocol):
    """Delays (s) with which one message is delivered: () lost, (d,) normal, (d1, d2) duplicated."""

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """One-way delays for the message sent at ``send_time`` (s)."""
        ...


def _check_range(name: str, value: float, minimum: float, maximum: float) -> float:
    """``value`` as float if finite and in [minimum, maximum], else ConfigError naming ``name``."""
    if not (math.isfinite(value) and minimum <= value <= maximum):
        raise ConfigError(f"{name} = {value!r} must be finite, in [{minimum:g}, {maximum:g}]")
    return float(value)


class ConstantDelay:
    """Every message arrives after exactly ``delay`` seconds (thesis 6.2.2: 0.3 s)."""

    def __init__(self, delay: float) -> None:
        self._deliveries = (_check_range("delay", delay, 0.0, math.inf),)

    @property
    def delay(self) -> float:
        """The one-way delay (s)."""
        return self._deliveries[0]

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """``(delay,)`` whatever the send time."""
        return self._deliveries


class UniformJitter:
    """Delay ``delay + U(−jitter, +jitter)`` s, clamped at 0 when ``jitter > delay``."""

    def __init__(self, delay: float, jitter: float) -> None:
        self._low = _check_range("delay", delay, 0.0, math.inf) - _check_range(
            "jitter", jitter, 0.0, math.inf
        )
        self._width = 2.0 * jitter

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """One delivery, uniformly jittered."""
        return (max(0.0, self._low + self._width * rng.random()),)


class GaussianJitter:
    """Delay ``N(delay, std²)`` s truncated at 0 (redrawn while negative, so no atom at 0)."""

    def __init__(self, delay: float, std: float) -> None:
        self._delay = _check_range("delay", delay, 0.0, math.inf)
        self._std = _check_range("std", std, 0.0, math.inf)

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """One delivery from the truncated normal (acceptance ≥ 1/2 since delay ≥ 0)."""
        while True:
            d = self._delay + self._std * float(rng.standard_normal())
            if d >= 0.0:
                return (d,)


class Spikes:
    """Adds ``magnitude`` s to ``base`` while a spike is active.

    Spike onsets form a Poisson process of rate ``rate_hz`` starting at the first send time;
    each spike lasts ``duration`` s and overlapping spikes do not stack. Onsets are drawn from the
    rng lazily as send times advance, so a run is reproducible from the seed. A send time earlier
    than the previous one (a clock jump back) restarts the process there. The abrupt end of a
    spike lets later messages overtake earlier ones unless the line preserves order.
    """

    def __init__(self, base: DelayModel, rate_hz: float, magnitude: float, duration: float) -> None:
        self._base = base
        rate = _check_range("rate_hz", rate_hz, 0.0, math.inf)
        self._mean_gap = 1.0 / rate if rate > 0.0 else 0.0
        self._magnitude = _check_range("magnitude", magnitude, 0.0, math.inf)
        self._duration = _check_range("duration", duration, 0.0, math.inf)
        self._last_time = math.nan
        self._last_onset = -math.inf
        self._next_onset = math.inf

    def active(self, send_time: float, rng: np.random.Generator) -> bool:
        """Whether a spike covers ``send_time``; advances the onset process to it."""
        if not self._mean_gap:
            return False
        if not send_time >= self._last_time:  # first call (nan) or clock jump back
            self._last_onset = -math.inf
            self._next_onset = send_time + rng.exponential(self._mean_gap)
        self._last_time = send_time
        while self._next_onset <= send_time:
            self._last_onset = self._next_onset
            self._next_onset += rng.exponential(self._mean_gap)
        return send_time - self._last_onset < self._duration

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """The base deliveries, each delayed by ``magnitude`` during a spike."""
        base = self._base.deliveries(send_time, rng)
        if self.active(send_time, rng):
            return tuple(d + self._magnitude for d in base)
        return base


def _parse_sample(row: Sequence[str]) -> tuple[float, float] | None:
    """``(time, delay)`` from a CSV row of two finite numbers, else None."""
    if len(row) != 2:
        return None
    try:
        t, d = float(row[0]), float(row[1])
    except ValueError:
        return None
    return (t, d) if math.isfinite(t) and math.isfinite(d) else None


TRACE_INTERPOLATIONS = ("linear", "hold")
"""How TraceDelay fills between samples: piecewise-linear or zero-order hold."""


class TraceDelay:
    """Delay over time from a measured trace (seconds against seconds).

    Trace time is relative to the first send time the model sees (so a trace recorded from 0
    replays from the first message whatever the clock's epoch); before the first and after the
    last sample the end values hold. ``interpolation`` is ``"linear"`` or ``"hold"``.
    """

    def __init__(
        self, times: Sequence[float], delays: Sequence[float], interpolation: str = "linear"
    ) -> None:
        if len(times) != len(delays) or not times:
            raise ConfigError(
                f"delay trace needs equally many times and delays, at least one "
                f"(got {len(times)} and {len(delays)})"
            )
        if interpolation not in TRACE_INTERPOLATIONS:
            raise ConfigError(
                f"trace interpolation {interpolation!r} is not one of {TRACE_INTERPOLATIONS}"
            )
        self._times = [float(t) for t in times]
        self._delays = [_check_range("trace delay", d, 0.0, math.inf) for d in delays]
        for i in range(1, len(self._times)):
            if not self._times[i] > self._times[i - 1]:
                raise ConfigError(
                    f"delay trace times must increase: sample {i} at {self._times[i]!r} s "
                    f"follows {self._times[i - 1]!r} s"
                )
        self._linear = interpolation == "linear"
        self._offset = math.nan

    @classmethod
    def from_file(cls, path: str | Path, interpolation: str = "linear") -> TraceDelay:
        """Read a CSV trace with header ``time_s,delay_s``; ConfigError names file and line."""
        times: list[float] = []
        delays: list[float] = []
        try:
            with Path(path).open(newline="", encoding="utf-8") as f:
                rows = list(enumerate(csv.reader(f), start=1))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise ConfigError(f"delay trace {path}: cannot read: {exc}") from exc
        if not rows or [c.strip() for c in rows[0][1]] != ["time_s", "delay_s"]:
            raise ConfigError(f"delay trace {path} line 1: header must be 'time_s,delay_s'")
        for line, row in rows[1:]:
            if not any(c.strip() for c in row):
                continue
            sample = _parse_sample(row)
            if sample is None:
                raise ConfigError(
                    f"delay trace {path} line {line}: expected two numbers "
                    f"'time_s,delay_s', got {','.join(row)!r}"
                )
            t, d = sample
            if d < 0.0:
                raise ConfigError(f"delay trace {path} line {line}: negative delay {d!r} s")
            if times and not t > times[-1]:
                raise ConfigError(
                    f"delay trace {path} line {line}: time {t!r} s does not increase "
                    f"(previous {times[-1]!r} s)"
                )
            times.append(t)
            delays.append(d)
        if not times:
            raise ConfigError(f"delay trace {path}: no samples after the header")
        return cls(times, delays, interpolation)

    def delay_at(self, trace_time: float) -> float:
        """Trace delay (s) at ``trace_time`` (s, on the trace's own axis)."""
        times, delays = self._times, self._delays
        i = bisect.bisect_right(times, trace_time)
        if i == 0:
            return delays[0]
        if i == len(times):
            return delays[-1]
        if not self._linear:
            return delays[i - 1]
        t0 = times[i - 1]
        d0 = delays[i - 1]
        return d0 + (delays[i] - d0) * (trace_time - t0) / (times[i] - t0)

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """One delivery at the trace delay; the first call aligns the trace start to it."""
        if math.isnan(self._offset):
            self._offset = self._times[0] - send_time
        return (self.delay_at(send_time + self._offset),)


class Loss:
    """Drops whole messages (all copies) with stationary probability ``probability``.

    A two-state Gilbert–Elliott chain (lossless Good state, lossy Bad state) whose mean loss-burst
    length is ``burst_length`` messages: P(Bad→Good) = r = 1/L, P(Good→Bad) = p·r/(1 − p). A
    burst length at or below 1/(1 − p), the default 1 included, gives independent (Bernoulli)
    losses, since with L = 1/(1 − p) the chain's transition probabilities both equal p.
    """

    def __init__(self, base: DelayModel, probability: float, burst_length: float = 1.0) -> None:
        self._base = base
        p = _check_range("loss probability", probability, 0.0, 1.0)
        burst = _check_range("loss burst_length", burst_length, 1.0, math.inf)
        if p < 1.0:
            r = 1.0 / max(burst, 1.0 / (1.0 - p))
            self._enter_bad = p * r / (1.0 - p)
            self._stay_bad = 1.0 - r
        else:
            self._enter_bad = self._stay_bad = 1.0
        self._probability = p
        self._bad: bool | None = None

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """The base deliveries, or () while the chain is in its Bad state."""
        u = rng.random()
        if self._bad is None:
            self._bad = u < self._probability  # first message: stationary distribution
        else:
            self._bad = u < (self._stay_bad if self._bad else self._enter_bad)
        return () if self._bad else self._base.deliveries(send_time, rng)


class Duplicate:
    """With probability ``probability`` a delivered message arrives again ``spacing`` s later."""

    def __init__(self, base: DelayModel, probability: float, spacing: float) -> None:
        self._base = base
        self._probability = _check_range("duplicate probability", probability, 0.0, 1.0)
        self._spacing = _check_range("duplicate spacing", spacing, 0.0, math.inf)

    def deliveries(self, send_time: float, rng: np.random.Generator) -> tuple[float, ...]:
        """The base deliveries, plus one copy after the last with probability ``probability``."""
        base = self._base.deliveries(send_time, rng)
        if base and rng.random() < self._probability:
            return (*base, base[-1] + self._spacing)
        return base


JITTER_DISTRIBUTIONS: dict[str, Callable[[float, float], DelayModel]] = {
    "uniform": UniformJitter,
    "gaussian": GaussianJitter,
}
"""Jitter models by name: (delay, jitter) → model; jitter is the half-width or the std (s)."""


@dataclass(frozen=True)
class ParameterSpec:
    """One key of :func:`build_delay_model`: default, range (floats) or choices (strings)."""

    default: float | str
    description: str
    minimum: float = 0.0
    maximum: float = math.inf
    choices: tuple[str, ...] = ()


DELAY_PARAMETERS: dict[str, ParameterSpec] = {
    "delay": ParameterSpec(0.3, "constant or mean one-way delay (s); unused when trace is set"),
    "jitter": ParameterSpec(
        0.0, "jitter (s): half-width (uniform) or standard deviation (gaussian)"
    ),
    "jitter_distribution": ParameterSpec(
        "uniform", "jitter distribution", choices=tuple(JITTER_DISTRIBUTIONS)
    ),
    "spike_rate_hz": ParameterSpec(0.0, "mean rate of delay-spike onsets (Poisson, 1/s)"),
    "spike_magnitude": ParameterSpec(0.0, "delay added during a spike (s)"),
    "spike_duration": ParameterSpec(0.0, "duration of one spike (s)"),
    "trace": ParameterSpec(
        "", "CSV delay trace 'time_s,delay_s' replacing delay and jitter; empty for none"
    ),
    "trace_interpolation": ParameterSpec(
        "linear", "interpolation between trace samples", choices=TRACE_INTERPOLATIONS
    ),
    "loss": ParameterSpec(0.0, "stationary message-loss probability", maximum=1.0),
    "loss_burst": ParameterSpec(
        1.0, "mean loss-burst length (messages); ≤ 1/(1 − loss) means independent", minimum=1.0
    ),
    "duplicate": ParameterSpec(0.0, "probability that a message is delivered twice", maximum=1.0),
    "duplicate_spacing": ParameterSpec(0.001, "delay of the duplicate after the original (s)"),
}
"""Keys accepted by :func:`build_delay_model`, for ROS parameter descriptors and CLI checks."""


def _resolve(spec: Mapping[str, object]) -> dict[str, float | str]:
    """Defaults overlaid with ``spec``, each value type- and range-checked."""
    values: dict[str, float | str] = {k: p.default for k, p in DELAY_PARAMETERS.items()}
    for key, value in spec.items():
        param = DELAY_PARAMETERS.get(key)
        if param is None:
            raise ConfigError(
                f"unknown delay parameter {key!r} = {value!r} "
                f"(known: {', '.join(DELAY_PARAMETERS)})"
            )
        if isinstance(param.default, str):
            if not isinstance(value, str) or (param.choices and value not in param.choices):
                expected = f"one of {param.choices}" if param.choices else "a string"
                raise ConfigError(f"delay parameter {key!r} = {value!r} must be {expected}")
            values[key] = value
        else:
            if isinstance(value, bool) or not isinstance(value, Real):
                raise ConfigError(f"delay parameter {key!r} = {value!r} must be a number")
            values[key] = _check_range(
                f"delay parameter {key!r}", float(value), param.minimum, param.maximum
            )
    return values


def build_delay_model(spec: Mapping[str, object]) -> DelayModel:
    """Model from a flat parameter dict (keys of :data:`DELAY_PARAMETERS`, missing = default).

    Composition: base (trace, or constant / jitter around ``delay``) → spikes → duplicate → loss;
    layers whose parameters make them no-ops are left out. Jitter on top of a trace is rejected
    (a measured trace already holds its delay variation).
    """
    v = _resolve(spec)
    num: dict[str, float] = {k: x for k, x in v.items() if isinstance(x, float)}
    trace = str(v["trace"])
    model: DelayModel
    if trace:
        if num["jitter"] > 0.0:
            raise ConfigError(
                f"delay parameter 'jitter' = {num['jitter']!r} cannot be combined with "
                f"'trace' = {trace!r}: a trace already holds its delay variation"
            )
        try:
            model = TraceDelay.from_file(trace, str(v["trace_interpolation"]))
        except ConfigError as exc:
            raise ConfigError(f"delay parameter 'trace' = {trace!r}: {exc}") from exc
    elif num["jitter"] > 0.0:
        model = JITTER_DISTRIBUTIONS[str(v["jitter_distribution"])](num["delay"], num["jitter"])
    else:
        model = ConstantDelay(num["delay"])
    if num["spike_rate_hz"] > 0.0 and num["spike_magnitude"] > 0.0 and num["spike_duration"] > 0.0:
        model = Spikes(model, num["spike_rate_hz"], num["spike_magnitude"], num["spike_duration"])
    if num["duplicate"] > 0.0:
        model = Duplicate(model, num["duplicate"], num["duplicate_spacing"])
    if num["loss"] > 0.0:
        model = Loss(model, num["loss"], num["loss_burst"])
    return model
