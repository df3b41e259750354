"""Disturbance observer (4.5) and reaction-force observer (4.7), discrete time.

Both are implemented in the pseudo-derivative form that never differentiates the velocity:
with the plant A_n q̈ = F − τ_dis (4.3, F = K_n i_ref),

    τ̂_dis = g/(s+g) · (F − A_n s q̇) = LPF_g(F + g A_n q̇) − g A_n q̇,

and the low-pass g/(s+g) of the observers is discretised by backward Euler,
y ← y + α(u − y) with α = g·dt/(1 + g·dt). With that choice the pseudo-derivative is exactly
the low-pass of the backward-difference acceleration, τ̂_k = LPF(F_{k−1} − A_n (q̇_k − q̇_{k−1})/dt),
so a nominal plant gives τ̂ = 0 at any g·dt (the zero-order-hold-exact α = 1 − e^{−g·dt}
would leave an error of order g·dt, which is 1 for g = 1000 rad/s at 1 kHz).

A sample that comes `periods` > 1 control periods after the previous one (the device missed
periods under a held command, as a late simulator or a lost bus frame does) is one backward-
Euler step of length periods·dt: the velocity change is then divided by the time it took, and a
nominal plant still gives τ̂ = 0. Taken as one period, a 3-period gap under 5 N would read as
−5 N of disturbance at g·dt = 1, and the DOB would command it away. The RFOB is the
same filter with the known (nominal) friction removed from the input, so that f̂ estimates
only the external force, in DESIGN's sign: the force the device exerts on its surroundings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop_core.errors import ConfigError

_exp, _tanh = math.exp, math.tanh


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be a finite positive number, got {value!r}")
    return float(value)


def _backward_euler_alpha(cutoff_rad_s: float, dt: float) -> float:
    """α = g·dt/(1 + g·dt) of the backward-Euler low-pass y ← y + α(u − y)."""
    g_dt = _positive("cutoff_rad_s", cutoff_rad_s) * _positive("dt", dt)
    return g_dt / (1.0 + g_dt)


class _GapAlphas:
    """α of a backward-Euler step over k ≥ 1 periods, k·g·dt/(1 + k·g·dt), cached by k."""

    __slots__ = ("_cache", "_g_dt")

    def __init__(self, cutoff_rad_s: float, dt: float) -> None:
        self._g_dt = _positive("cutoff_rad_s", cutoff_rad_s) * _positive("dt", dt)
        self._cache: dict[int, float] = {}

    def __call__(self, periods: int) -> float:
        alpha = self._cache.get(periods)
        if alpha is None:
            g_dt = self._g_dt * max(1, periods)
            alpha = self._cache[periods] = g_dt / (1.0 + g_dt)
        return alpha


class FirstOrderLowPass:
    """y' = g (u − y): exact for an input held over each period, or backward Euler."""

    __slots__ = ("_alpha", "_dt", "_var_alpha", "_var_dt", "cutoff_rad_s", "y")

    def __init__(
        self, cutoff_rad_s: float, dt: float, initial: float = 0.0, *, backward_euler: bool = False
    ) -> None:
        self.cutoff_rad_s = _positive("cutoff_rad_s", cutoff_rad_s)
        self._dt = _positive("dt", dt)
        self._alpha = (
            _backward_euler_alpha(self.cutoff_rad_s, self._dt)
            if backward_euler
            else 1.0 - math.exp(-self.cutoff_rad_s * self._dt)
        )
        self._var_dt = self._var_alpha = 0.0
        self.y = initial

    def update(self, u: float) -> float:
        """Advance one period with input u; return the new output."""
        self.y += self._alpha * (u - self.y)
        return self.y

    def update_dt(self, u: float, dt: float) -> float:
        """Advance by a period dt other than the nominal one (variable-rate input)."""
        if dt > 0.0:
            if dt != self._var_dt:
                self._var_dt, self._var_alpha = dt, 1.0 - _exp(-self.cutoff_rad_s * dt)
            self.y += self._var_alpha * (u - self.y)
        return self.y


class SamplePeriods:
    """Control periods from the previous device sample to this one (≥ 1), from their stamps.

    A device that misses periods (a late simulator, a lost bus frame) delivers its next sample
    k·dt after the last; the observers then take one k-period step (module docstring).
    """

    __slots__ = ("_dt", "_last")

    def __init__(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(f"control period must be positive, got {dt!r}")
        self._dt = dt
        self._last = math.nan

    def since_last(self, stamp: float) -> int:
        """Periods since the previous stamp given (1 for the first, and when not later)."""
        elapsed = stamp - self._last
        self._last = stamp
        return round(elapsed / self._dt) if elapsed > 1.5 * self._dt else 1


@dataclass(frozen=True)
class FrictionModel:
    """Nominal Coulomb + viscous friction B q̇ of (4.4), smoothed near zero velocity."""

    coulomb_n: float = 0.0
    viscous_n_s_per_m: float = 0.0
    smoothing_velocity_m_s: float = 1e-3

    def force(self, velocity: float) -> float:
        """Friction force (N) opposing the motion at the given velocity (m/s)."""
        return (
            self.coulomb_n * _tanh(velocity / self.smoothing_velocity_m_s)
            + self.viscous_n_s_per_m * velocity
        )


class DisturbanceObserver:
    """DOB (4.5): τ̂_dis from the applied force command and the measured velocity.

    The backward-Euler low-pass is inlined (state `_y`) since it runs at the control rate.
    """

    __slots__ = ("_alpha", "_cutoff", "_gain", "_gap_alpha", "_y", "mass_kg")

    def __init__(self, mass_kg: float, cutoff_rad_s: float, dt: float) -> None:
        self.mass_kg = _positive("mass_kg", mass_kg)
        self._alpha = _backward_euler_alpha(cutoff_rad_s, dt)
        self._gap_alpha = _GapAlphas(cutoff_rad_s, dt)
        self._cutoff = float(cutoff_rad_s)
        self._gain = cutoff_rad_s * mass_kg
        self._y = 0.0

    @property
    def cutoff_rad_s(self) -> float:
        """Observer bandwidth g (rad/s)."""
        return self._cutoff

    def update(self, applied_force_n: float, velocity_m_s: float, periods: int = 1) -> float:
        """`periods` (≥ 1) periods under the applied force F = K_n i (N), ending at velocity
        q̇ (m/s) → τ̂_dis (N)."""
        g_v = self._gain * velocity_m_s
        alpha = self._alpha if periods == 1 else self._gap_alpha(periods)
        y = self._y
        y = self._y = y + alpha * (applied_force_n + g_v - y)
        return y - g_v

    def reset(self, velocity_m_s: float = 0.0) -> None:
        """Restart with zero disturbance estimate at the given velocity."""
        self._y = self._gain * velocity_m_s


class ReactionForceObserver:
    """RFOB (4.7): f̂ = g_r/(s+g_r) · (F − A_n q̈ − B(q̇)) in pseudo-derivative form (N).

    The backward-Euler low-pass and `FrictionModel.force` are inlined (state `_y`, the friction
    coefficients cached when `friction` is set) since this runs at the control rate.
    """

    __slots__ = (
        "_alpha", "_coulomb", "_cutoff", "_friction", "_gain", "_gap_alpha", "_smoothing",
        "_viscous", "_y", "mass_kg",
    )

    def __init__(
        self,
        mass_kg: float,
        cutoff_rad_s: float,
        dt: float,
        friction: FrictionModel | None = None,
    ) -> None:
        self.mass_kg = _positive("mass_kg", mass_kg)
        self._alpha = _backward_euler_alpha(cutoff_rad_s, dt)
        self._gap_alpha = _GapAlphas(cutoff_rad_s, dt)
        self._cutoff = float(cutoff_rad_s)
        self._gain = cutoff_rad_s * mass_kg
        self._y = 0.0
        self.friction = friction or FrictionModel()

    @property
    def cutoff_rad_s(self) -> float:
        """Observer bandwidth g_r (rad/s)."""
        return self._cutoff

    @property
    def friction(self) -> FrictionModel:
        """The nominal friction removed from the input (4.4)."""
        return self._friction

    @friction.setter
    def friction(self, friction: FrictionModel) -> None:
        self._friction = friction
        self._coulomb = friction.coulomb_n
        self._viscous = friction.viscous_n_s_per_m
        self._smoothing = friction.smoothing_velocity_m_s

    def update(self, applied_force_n: float, velocity_m_s: float, periods: int = 1) -> float:
        """`periods` (≥ 1) periods → external force estimate f̂ (N), positive when pressing
        outward (the module docstring says how a gap is taken)."""
        g_v = self._gain * velocity_m_s
        friction = (  # FrictionModel.force, term for term
            self._coulomb * _tanh(velocity_m_s / self._smoothing) + self._viscous * velocity_m_s
        )
        u = applied_force_n + g_v - friction
        alpha = self._alpha if periods == 1 else self._gap_alpha(periods)
        y = self._y
        y = self._y = y + alpha * (u - y)
        return y - g_v

    def reset(self, velocity_m_s: float = 0.0) -> None:
        """Restart with zero force estimate at the given velocity."""
        self._y = self._gain * velocity_m_s
