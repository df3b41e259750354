"""Unit conversion between a CiA 402 drive's integers and SI units.

The process data of a cyclic synchronous torque drive (CiA 402, mode 10) are integers:

- position actual 0x6064: encoder counts; q = counts · Δ (m), Δ = encoder resolution;
- velocity actual 0x606C: "velocity units"; q̇ = value · u_v (m/s);
- target torque 0x6071 / torque actual 0x6077 / max torque 0x6072: per mille of the motor
  rated torque 0x6076 (for a linear motor: rated force, mN in 0x6076); F = value · F_r / 1000.

The defaults are those of the thesis rig: Faulhaber LM2070 with a 0.5 µm encoder (thesis 6.1),
3.6 N continuous (rated) force, and the thesis' 11.64 N actuator saturation (6.2.4.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop_core.device import LM2070, THESIS_FORCE_LIMIT_N
from teleop_core.errors import ConfigError

INT16_MAX = 32767
"""Largest value of the INTEGER16 torque objects 0x6071 / 0x6077."""
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
LM2070_RATED_FORCE_N = 3.6
"""Continuous (rated) force of the LM2070 used as the torque reference 0x6076, N."""


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _int32(name: str, value: float) -> int:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    n = round(value)
    if not INT32_MIN <= n <= INT32_MAX:
        raise ConfigError(f"{name} {value!r} does not fit the drive's INTEGER32 object")
    return n


@dataclass(frozen=True, slots=True)
class DriveScaling:
    """Conversion factors of one axis; validated on construction (raises ConfigError).

    `force_limit_n` must be representable in the INTEGER16 per-mille torque objects.
    """

    encoder_resolution_m: float = LM2070.encoder_resolution_m
    """Δ: metres per position count of 0x6064 (m)."""
    velocity_unit_m_s: float = 1.0e-6
    """u_v: metres per second per unit of 0x606C (m/s); the emulated drive reports µm/s."""
    rated_force_n: float = LM2070_RATED_FORCE_N
    """F_r: force that 1000 per mille of torque stands for (motor rated torque 0x6076), N."""
    force_limit_n: float = THESIS_FORCE_LIMIT_N
    """Saturation of the actuator force, N; written to the drive as max torque 0x6072."""

    def __post_init__(self) -> None:
        _positive("encoder_resolution_m", self.encoder_resolution_m)
        _positive("velocity_unit_m_s", self.velocity_unit_m_s)
        _positive("rated_force_n", self.rated_force_n)
        _positive("force_limit_n", self.force_limit_n)
        if self.force_limit_n * 1000.0 / self.rated_force_n > INT16_MAX + 1e-6:
            raise ConfigError(
                f"force_limit_n {self.force_limit_n} N is more than {INT16_MAX} per mille of "
                f"rated_force_n {self.rated_force_n} N and cannot be sent as a torque"
            )

    def counts_to_m(self, counts: int) -> float:
        """Position actual (counts) to metres."""
        return counts * self.encoder_resolution_m

    def m_to_counts(self, position_m: float) -> int:
        """Metres to the nearest position count; ConfigError when not an INTEGER32."""
        return _int32("position", position_m / self.encoder_resolution_m)

    def velocity_to_m_s(self, value: int) -> float:
        """Velocity actual (velocity units) to m/s."""
        return value * self.velocity_unit_m_s

    def m_s_to_velocity(self, velocity_m_s: float) -> int:
        """m/s to the nearest velocity unit; ConfigError when not an INTEGER32."""
        return _int32("velocity", velocity_m_s / self.velocity_unit_m_s)

    def permille_to_n(self, permille: int) -> float:
        """Torque object (per mille of rated) to newtons."""
        return permille * self.rated_force_n / 1000.0

    def n_to_permille(self, force_n: float) -> int:
        """Newtons to the nearest per mille of rated, saturated at ±`max_torque_permille`.

        Raises ConfigError for a non-finite force (a NaN must never reach a drive).
        """
        if not math.isfinite(force_n):
            raise ConfigError(f"force {force_n!r} N is not finite")
        limit = self.max_torque_permille
        return min(max(round(force_n * 1000.0 / self.rated_force_n), -limit), limit)

    @property
    def max_torque_permille(self) -> int:
        """`force_limit_n` in per mille of rated, rounded down (value for 0x6072)."""
        return math.floor(self.force_limit_n * 1000.0 / self.rated_force_n + 1e-9)

    @property
    def rated_torque_mn(self) -> int:
        """Rated force in the drive's 0x6076 unit (mN, as mN·m for a rotary motor)."""
        return round(self.rated_force_n * 1000.0)
