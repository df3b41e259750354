"""Ground-truth 1-DOF direct-drive linear motor (thesis 4.1–4.4), integrated at a fixed rate.

Continuous model, SI units, DESIGN's sign (f = force the device exerts on its load):

    A q̈ = F_act + w − F_fric(q̇, ·) − f,      F_act = sat(u, ±F_max),
    F_fric = F_c sgn(q̇) + B q̇                (stick at q̇ = 0 while |F_act + w − f| ≤ F_c),

with w the actuator force ripple (white Gaussian, one draw per step). One step of h = 1/rate is
semi-implicit Euler with the viscous term implicit (docs/simulator.md):

    v⁺ = (v + h (F − F_c s)/A) / (1 + h B/A),   q⁺ = q + h v⁺,     F = F_act + w − f,

where s = sgn(v), or at rest the sign of F if |F| > F_c (otherwise v⁺ = 0). When v⁺ changes
sign the step is recomputed with the friction of the new direction; if the result has the old
sign again, the slider sticks (v⁺ = 0). The travel limits are hard end stops.

The encoder is incremental: the measured position is floor(q/Δ)·Δ for the resolution Δ; the
velocity is the pseudo-derivative g s/(s + g) of the measured position, discretised exactly
for a piecewise-linear position between samples:
v̂_k = α v̂_{k−1} + (1 − α)(q_k − q_{k−1})/h, α = exp(−g h).
"""

from __future__ import annotations

import math

import numpy as np
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

_isfinite = math.isfinite
_floor = math.floor
_NAN = math.nan
_new = tuple.__new__
"""Builds a `JointSample` without the NamedTuple's Python-level `__new__` (5 kHz path)."""

_NOISE_BLOCK = 4096
"""Number of normal deviates drawn from the generator at a time."""


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _non_negative(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


def _check_parameters(params: DeviceParameters) -> None:
    _positive("mass_kg", params.mass_kg)
    _positive("force_limit_n", params.force_limit_n)
    _non_negative("coulomb_friction_n", params.coulomb_friction_n)
    _non_negative("viscous_friction_n_s_per_m", params.viscous_friction_n_s_per_m)
    _positive("encoder_resolution_m", params.encoder_resolution_m)
    if not (
        math.isfinite(params.position_min_m)
        and math.isfinite(params.position_max_m)
        and params.position_min_m < params.position_max_m
    ):
        raise ConfigError(
            f"travel limits must be finite with min < max, got "
            f"[{params.position_min_m!r}, {params.position_max_m!r}]"
        )


class LinearMotor:
    """The simulated axis: true state, saturated actuator, friction, end stops and encoder.

    `step` costs a few µs of plain-float arithmetic; noise comes from `rng` in blocks.
    """

    __slots__ = (
        "_alpha",
        "_applied",
        "_counts",
        "_fc",
        "_fmax",
        "_h",
        "_h_inv_mass",
        "_noise",
        "_noise_i",
        "_params",
        "_pos_noise",
        "_pos_noise_i",
        "_pos_std",
        "_q",
        "_q_max",
        "_q_min",
        "_rate",
        "_res",
        "_ripple_std",
        "_rng",
        "_steps",
        "_v",
        "_vel_est",
        "_vel_gain",
        "_visc_div",
    )

    def __init__(
        self,
        params: DeviceParameters = LM2070,
        *,
        rate_hz: float = 5000.0,
        rng: np.random.Generator,
        position_noise_m: float = 0.0,
        force_noise_n: float = 0.02,
        velocity_filter_rad_s: float = 2000.0,
        initial_position_m: float = 0.0,
    ) -> None:
        """Build the axis at rest at `initial_position_m` (m), time 0.

        `position_noise_m`: std (m) of Gaussian noise added before quantisation (0: an
        incremental encoder has none); `force_noise_n`: std (N) of the actuator force ripple;
        `velocity_filter_rad_s`: cut-off g (rad/s) of the velocity pseudo-derivative.
        """
        _check_parameters(params)
        self._params = params
        self._rate = _positive("rate_hz", rate_hz)
        self._pos_std = _non_negative("position_noise_m", position_noise_m)
        self._ripple_std = _non_negative("force_noise_n", force_noise_n)
        g = _positive("velocity_filter_rad_s", velocity_filter_rad_s)
        if not (
            math.isfinite(initial_position_m)
            and params.position_min_m <= initial_position_m <= params.position_max_m
        ):
            raise ConfigError(
                f"initial_position_m {initial_position_m!r} is outside the travel "
                f"[{params.position_min_m}, {params.position_max_m}] m"
            )
        self._rng = rng
        h = 1.0 / self._rate
        self._h = h
        self._h_inv_mass = h / params.mass_kg
        self._visc_div = 1.0 / (1.0 + h * params.viscous_friction_n_s_per_m / params.mass_kg)
        self._fc = float(params.coulomb_friction_n)
        self._fmax = float(params.force_limit_n)
        self._q_min = float(params.position_min_m)
        self._q_max = float(params.position_max_m)
        self._res = float(params.encoder_resolution_m)
        self._alpha = math.exp(-g * h)
        self._vel_gain = (1.0 - self._alpha) * self._res / h
        self._noise: list[float] = self._draw(self._ripple_std)
        self._noise_i = 0
        self._pos_noise: list[float] = self._draw(self._pos_std)
        self._pos_noise_i = 0
        self._steps = 0
        self._q = float(initial_position_m)
        self._v = 0.0
        self._applied = 0.0
        self._counts = self._quantise(self._q)
        self._vel_est = 0.0

    def _draw(self, std: float) -> list[float]:
        """A block of N(0, std²) deviates (empty, drawing nothing, when std is 0)."""
        if std == 0.0:
            return []
        block: list[float] = (std * self._rng.standard_normal(_NOISE_BLOCK)).tolist()
        return block

    def _quantise(self, q: float) -> int:
        """Encoder count of true position `q` (m), with the optional pre-quantisation noise."""
        if self._pos_std:
            i = self._pos_noise_i
            if i == _NOISE_BLOCK:
                self._pos_noise = self._draw(self._pos_std)
                i = 0
            q += self._pos_noise[i]
            self._pos_noise_i = i + 1
        return math.floor(q / self._res)

    def step(self, force_command_n: float, external_force_n: float) -> tuple[float, float, float]:
        """Advance one step of 1/rate_hz s under force command u (N) and load force f (N).

        u is saturated at ±force_limit_n; f is the force the device exerts on its load (the
        load pushes back with −f). Returns the new true state: time (s), position q (m) and
        velocity q̇ (m/s). Raises ConfigError for a non-finite command or load force.
        """
        if not (_isfinite(force_command_n) and _isfinite(external_force_n)):
            raise ConfigError(
                f"non-finite input to the motor: command {force_command_n!r} N, "
                f"external force {external_force_n!r} N"
            )
        fmax = self._fmax
        u = float(force_command_n)
        if u > fmax:
            u = fmax
        elif u < -fmax:
            u = -fmax
        self._applied = u
        f = u - external_force_n
        if self._ripple_std:
            i = self._noise_i
            if i == _NOISE_BLOCK:
                self._noise = self._draw(self._ripple_std)
                i = 0
            f += self._noise[i]
            self._noise_i = i + 1
        fc = self._fc
        hm = self._h_inv_mass
        v = self._v
        if v > 0.0:
            vn = (v + hm * (f - fc)) * self._visc_div
            if vn < 0.0:
                vn = min((v + hm * (f + fc)) * self._visc_div, 0.0)
        elif v < 0.0:
            vn = (v + hm * (f + fc)) * self._visc_div
            if vn > 0.0:
                vn = max((v + hm * (f - fc)) * self._visc_div, 0.0)
        elif f > fc:
            vn = hm * (f - fc) * self._visc_div
        elif f < -fc:
            vn = hm * (f + fc) * self._visc_div
        else:
            vn = 0.0
        q = self._q + self._h * vn
        if q > self._q_max:
            q = self._q_max
            vn = 0.0
        elif q < self._q_min:
            q = self._q_min
            vn = 0.0
        self._q = q
        self._v = vn
        steps = self._steps = self._steps + 1
        counts = self._quantise(q) if self._pos_std else _floor(q / self._res)
        self._vel_est = self._alpha * self._vel_est + self._vel_gain * (counts - self._counts)
        self._counts = counts
        return steps * self._h, q, vn

    @property
    def params(self) -> DeviceParameters:
        """The true device parameters."""
        return self._params

    @property
    def rate_hz(self) -> float:
        """Integration rate (Hz)."""
        return self._rate

    @property
    def time_s(self) -> float:
        """Simulated time (s): steps taken / rate_hz."""
        return self._steps * self._h

    @property
    def position_m(self) -> float:
        """True position q (m)."""
        return self._q

    @property
    def velocity_m_s(self) -> float:
        """True velocity q̇ (m/s)."""
        return self._v

    @property
    def applied_force_n(self) -> float:
        """Actuator force of the last step after saturation (N), as the drive reports it."""
        return self._applied

    def measure(self) -> JointSample:
        """What the rig measures now: quantised position, filtered velocity, applied force."""
        return _new(
            JointSample,
            (self._steps * self._h, self._counts * self._res, self._vel_est, self._applied, _NAN),
        )
