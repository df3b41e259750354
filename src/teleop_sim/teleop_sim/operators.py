"""What acts on the master device: position references, force profiles and operator models.

`Reference` gives a desired position r(t) (m) and its exact derivative ṙ(t) (m/s).
`ForceProfile` gives an operator force F(t) (N), positive toward the environment (+q).
A `Load` is anything the simulated device pushes on, returning the force the device exerts on
it in DESIGN's sign; for an operator that is f = −F_hand, so a hand pushing toward +q gives
f < 0. The environments of `teleop_sim.environments` are loads too.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from teleop_core.errors import ConfigError

_TWO_PI = 2.0 * math.pi
_sin, _cos = math.sin, math.cos


class Reference(Protocol):
    """A position reference r(t) (m) with its derivative ṙ(t) (m/s); t in s."""

    def position(self, t: float) -> float:
        """r(t) (m)."""
        ...

    def velocity(self, t: float) -> float:
        """ṙ(t) (m/s)."""
        ...

    def state(self, t: float) -> tuple[float, float]:
        """(r(t), ṙ(t)), equal to (position(t), velocity(t)); one call per simulation step."""
        ...


class ForceProfile(Protocol):
    """An operator force F(t) (N), positive toward the environment; t in s."""

    def force(self, t: float) -> float:
        """F(t) (N)."""
        ...


class Load(Protocol):
    """Whatever the device pushes on: force (N) the device exerts on it, DESIGN's sign."""

    def force(self, t: float, position: float, velocity: float) -> float:
        """Force on the load (N) at time t (s), device position (m) and velocity (m/s)."""
        ...


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return float(value)


def _non_negative(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _increasing_times(what: str, times: Sequence[float]) -> list[float]:
    checked = [_finite(f"{what} time", float(t)) for t in times]
    if any(b <= a for a, b in itertools.pairwise(checked)):
        raise ConfigError(f"{what} times must strictly increase, got {checked}")
    return checked


class Hold:
    """Constant reference r = value (m)."""

    __slots__ = ("_value",)

    def __init__(self, value: float) -> None:
        """Hold `value` (m)."""
        self._value = _finite("value", value)

    def position(self, t: float) -> float:
        """The held value (m)."""
        return self._value

    def velocity(self, t: float) -> float:
        """0 m/s."""
        return 0.0

    def state(self, t: float) -> tuple[float, float]:
        """(value, 0) (m, m/s)."""
        return self._value, 0.0


class Delayed:
    """A reference that starts at `start` (s): r(t) = inner(t − start), held at inner(0) before."""

    __slots__ = ("_inner", "_start")

    def __init__(self, inner: Reference, start: float) -> None:
        """Validate a finite start ≥ 0."""
        self._inner = inner
        self._start = _non_negative("start", start)

    def position(self, t: float) -> float:
        """inner(max(t − start, 0)) (m)."""
        return self._inner.position(t - self._start if t > self._start else 0.0)

    def velocity(self, t: float) -> float:
        """0 before start, then the inner velocity (m/s)."""
        return self._inner.velocity(t - self._start) if t > self._start else 0.0

    def state(self, t: float) -> tuple[float, float]:
        """(position(t), velocity(t)) (m, m/s)."""
        if t > self._start:
            return self._inner.state(t - self._start)
        return self._inner.position(0.0), 0.0


class Sinusoid:
    """r(t) = offset + amplitude·sin(2π f t + phase); amplitude, offset in m, f in Hz, phase rad."""

    __slots__ = ("_a", "_offset", "_phase", "_w")

    def __init__(
        self, amplitude: float, frequency_hz: float, offset: float = 0.0, phase: float = 0.0
    ) -> None:
        """Validate amplitude ≥ 0, frequency ≥ 0, finite offset and phase."""
        self._a = _non_negative("amplitude", amplitude)
        self._w = _TWO_PI * _non_negative("frequency_hz", frequency_hz)
        self._offset = _finite("offset", offset)
        self._phase = _finite("phase", phase)

    def position(self, t: float) -> float:
        """r(t) (m)."""
        return self._offset + self._a * _sin(self._w * t + self._phase)

    def velocity(self, t: float) -> float:
        """ṙ(t) = 2π f·amplitude·cos(2π f t + phase) (m/s)."""
        return self._a * self._w * _cos(self._w * t + self._phase)

    def state(self, t: float) -> tuple[float, float]:
        """(r(t), ṙ(t)) (m, m/s)."""
        angle = self._w * t + self._phase
        return self._offset + self._a * _sin(angle), self._a * self._w * _cos(angle)


class Steps:
    """Staircase of levels, each step shaped as a raised-cosine transition of `rise_time` s.

    `levels` = [(t_i, value_i), ...] with strictly increasing t_i (s): from t_i the reference
    moves from the previous level (`initial` before the first) to value_i (m), arriving at
    t_i + rise_time; r is the superposition Σ Δ_i S((t − t_i)/T), S(x) = (1 − cos πx)/2 on
    [0, 1], so ṙ is continuous with peak π Δ/(2T) even when transitions overlap.
    """

    __slots__ = ("_cum", "_deltas", "_half_pi_over_t", "_initial", "_pi_over_t", "_rise", "_t")

    def __init__(
        self, levels: Sequence[tuple[float, float]], *, rise_time: float = 0.05,
        initial: float = 0.0,
    ) -> None:
        """Validate: non-empty levels, increasing times, finite values, rise_time > 0 (s)."""
        if not levels:
            raise ConfigError("Steps needs at least one (time, value) level")
        self._t = _increasing_times("Steps", [t for t, _ in levels])
        values = [_finite("Steps value", float(v)) for _, v in levels]
        self._initial = _finite("initial", initial)
        self._rise = _positive("rise_time", rise_time)
        previous = [self._initial, *values[:-1]]
        self._deltas = [v - p for v, p in zip(values, previous, strict=True)]
        self._cum = list(itertools.accumulate(self._deltas, initial=self._initial))
        self._pi_over_t = math.pi / self._rise
        self._half_pi_over_t = 0.5 * self._pi_over_t

    def _active(self, t: float) -> tuple[int, int]:
        """Indices [done, started): steps finished before t, and steps started by t."""
        return (
            bisect.bisect_right(self._t, t - self._rise),
            bisect.bisect_right(self._t, t),
        )

    def position(self, t: float) -> float:
        """r(t) (m)."""
        done, started = self._active(t)
        r = self._cum[done]
        for i in range(done, started):
            r += 0.5 * self._deltas[i] * (1.0 - math.cos(self._pi_over_t * (t - self._t[i])))
        return r

    def velocity(self, t: float) -> float:
        """ṙ(t) (m/s)."""
        done, started = self._active(t)
        v = 0.0
        for i in range(done, started):
            v += self._half_pi_over_t * self._deltas[i] * math.sin(
                self._pi_over_t * (t - self._t[i])
            )
        return v

    def state(self, t: float) -> tuple[float, float]:
        """(r(t), ṙ(t)) (m, m/s)."""
        return self.position(t), self.velocity(t)


class RandomReference:
    """Smooth band-limited random motion: offset + Σ a sin(2π f_i t + φ_i), i = 1…components.

    f_i ~ U[1/duration, bandwidth_hz], φ_i ~ U[0, 2π) drawn from `rng` (same seed, same
    signal); equal a, scaled so that the peak |r − offset| over [0, duration] s equals
    `amplitude` (m). The formula continues past `duration`, where the peak may differ.
    """

    __slots__ = ("_a", "_offset", "_phi", "_w")

    def __init__(
        self, amplitude: float, bandwidth_hz: float, duration: float,
        rng: np.random.Generator, *, offset: float = 0.0, components: int = 8,
    ) -> None:
        """Draw the components; needs bandwidth_hz·duration > 1 and components ≥ 1."""
        amp = _non_negative("amplitude", amplitude)
        bw = _positive("bandwidth_hz", bandwidth_hz)
        dur = _positive("duration", duration)
        if bw * dur <= 1.0:
            raise ConfigError(
                f"bandwidth_hz·duration must exceed 1 (at least one cycle), got {bw * dur!r}"
            )
        if components < 1:
            raise ConfigError(f"components must be >= 1, got {components!r}")
        self._offset = _finite("offset", offset)
        freqs = rng.uniform(1.0 / dur, bw, components)
        phases = rng.uniform(0.0, _TWO_PI, components)
        grid = np.linspace(0.0, dur, math.ceil(40.0 * bw * dur) + 1)
        shape = np.sin(np.outer(grid, _TWO_PI * freqs) + phases).sum(axis=1)
        peak = float(np.max(np.abs(shape)))
        self._a = amp / peak
        self._w: list[float] = (_TWO_PI * freqs).tolist()
        self._phi: list[float] = phases.tolist()

    def position(self, t: float) -> float:
        """r(t) (m)."""
        s = 0.0
        for w, phi in zip(self._w, self._phi, strict=True):
            s += math.sin(w * t + phi)
        return self._offset + self._a * s

    def velocity(self, t: float) -> float:
        """ṙ(t) (m/s)."""
        s = 0.0
        for w, phi in zip(self._w, self._phi, strict=True):
            s += w * math.cos(w * t + phi)
        return self._a * s

    def state(self, t: float) -> tuple[float, float]:
        """(r(t), ṙ(t)) (m, m/s)."""
        return self.position(t), self.velocity(t)


class StepForce:
    """F(t) = level (N) from `start` (s) on, 0 before."""

    __slots__ = ("_level", "_start")

    def __init__(self, level: float, start: float) -> None:
        """Validate finite level (N) and start (s)."""
        self._level = _finite("level", level)
        self._start = _finite("start", start)

    def force(self, t: float) -> float:
        """F(t) (N)."""
        return self._level if t >= self._start else 0.0


class RepeatedSteps:
    """Rectangular force pulses: `level` (N) for duty·period of every period (s) from `start`.

    Thesis 6.2.4.2 exp. 1 repeats the saturating 11.64 N step (THESIS_FORCE_LIMIT_N).
    """

    __slots__ = ("_level", "_on", "_period", "_start")

    def __init__(self, level: float, period: float, duty: float, start: float = 0.0) -> None:
        """Validate finite level, period > 0 (s), 0 < duty ≤ 1, finite start (s)."""
        self._level = _finite("level", level)
        self._period = _positive("period", period)
        if not (math.isfinite(duty) and 0.0 < duty <= 1.0):
            raise ConfigError(f"duty must be in (0, 1], got {duty!r}")
        self._on = duty * self._period
        self._start = _finite("start", start)

    def force(self, t: float) -> float:
        """F(t) (N)."""
        if t < self._start:
            return 0.0
        return self._level if (t - self._start) % self._period < self._on else 0.0


class PiecewiseLinear:
    """F(t) interpolated linearly through `points` [(t_i, F_i), ...] (s, N); held outside."""

    __slots__ = ("_f", "_t")

    def __init__(self, points: Sequence[tuple[float, float]]) -> None:
        """Validate: non-empty, strictly increasing finite times, finite forces."""
        if not points:
            raise ConfigError("PiecewiseLinear needs at least one (time, force) point")
        self._t = _increasing_times("PiecewiseLinear", [t for t, _ in points])
        self._f = [_finite("PiecewiseLinear force", float(f)) for _, f in points]

    def force(self, t: float) -> float:
        """F(t) (N)."""
        i = bisect.bisect_right(self._t, t)
        if i == 0:
            return self._f[0]
        if i == len(self._t):
            return self._f[-1]
        t0, t1 = self._t[i - 1], self._t[i]
        f0, f1 = self._f[i - 1], self._f[i]
        return f0 + (f1 - f0) * (t - t0) / (t1 - t0)


class ForceOperator:
    """An operator who applies a prescribed force F(t) whatever the device does: f = −F(t)."""

    __slots__ = ("_profile",)

    def __init__(self, profile: ForceProfile) -> None:
        """Apply `profile` (N, + toward the environment)."""
        self._profile = profile

    def force(self, t: float, position: float, velocity: float) -> float:
        """−F(t) (N), DESIGN's sign."""
        return -self._profile.force(t)


class ImpedanceOperator:
    """A hand as a spring-damper pulling the device toward a reference, with bounded force.

    F_hand = sat(K_h (r − q) + B_h (ṙ − q̇), ±max_force), f = −F_hand. Defaults: K_h = 400 N/m,
    B_h = 20 N·s/m (a relaxed grip: arm stiffness of a few hundred N/m, near-critical
    damping with the 0.4 kg slider) and 20 N, a firm but comfortable push.
    """

    __slots__ = ("_b", "_fmax", "_k", "_reference")

    def __init__(
        self, reference: Reference, *, stiffness: float = 400.0, damping: float = 20.0,
        max_force: float = 20.0,
    ) -> None:
        """Validate K_h ≥ 0 (N/m), B_h ≥ 0 (N·s/m), max_force > 0 (N; math.inf allowed)."""
        self._reference = reference
        self._k = _non_negative("stiffness", stiffness)
        self._b = _non_negative("damping", damping)
        if not (max_force > 0.0):
            raise ConfigError(f"max_force must be > 0, got {max_force!r}")
        self._fmax = float(max_force)

    def hand_force(self, t: float, position: float, velocity: float) -> float:
        """F_hand (N), + toward the environment."""
        return -self.force(t, position, velocity)

    def force(self, t: float, position: float, velocity: float) -> float:
        """−F_hand (N), DESIGN's sign."""
        r, r_dot = self._reference.state(t)
        f = self._k * (r - position) + self._b * (r_dot - velocity)
        fmax = self._fmax
        return -fmax if f > fmax else fmax if f < -fmax else -f


REFERENCE_KINDS = ("cosine", "steps", "random")
"""Names of the operator motions `operator_reference` builds."""


def operator_reference(
    kind: str, amplitude: float, frequency_hz: float, duration_s: float, rng: np.random.Generator
) -> Reference:
    """The operator's intended motion from rest at 0 (shift it with `Delayed`).

    ``cosine``: A(1 − cos 2πft); ``steps``: repeated raised-cosine steps 0 → 2A → 0 of period
    1/f; ``random``: band-limited random motion around A of bandwidth f over `duration_s`.
    The scenarios of `teleop experiment` and the sim node both build their operator with it.
    """
    if kind == "cosine":
        return Sinusoid(amplitude, frequency_hz, offset=amplitude, phase=-0.5 * math.pi)
    if kind == "steps":
        period = 1.0 / _positive("frequency_hz", frequency_hz)
        count = math.ceil(duration_s * frequency_hz) + 1
        levels = [(k * period + half, 2.0 * amplitude * (1 - i))
                  for k in range(count) for i, half in enumerate((0.0, 0.5 * period))]
        return Steps(levels, rise_time=min(0.2, 0.25 * period))
    if kind == "random":
        return RandomReference(amplitude, frequency_hz, duration_s, rng, offset=amplitude)
    raise ConfigError(f"unknown reference {kind!r}; known: {', '.join(REFERENCE_KINDS)}")


class ScenarioClock:
    """A load seen on scenario time: it gets t + `offset` (s) instead of the motor's time.

    The sim node and the emulated drive set `offset` when the harness starts the scenario, so
    both sites' operator and environment timelines begin together.
    """

    __slots__ = ("inner", "offset")

    def __init__(self, inner: Load) -> None:
        self.inner = inner
        self.offset = 0.0

    def force(self, t: float, position: float, velocity: float) -> float:
        """The inner load's force (N) at scenario time t + offset."""
        return self.inner.force(t + self.offset, position, velocity)
