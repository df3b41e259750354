"""Bilateral control laws in the acceleration dimension (thesis 4.2 and 4.4).

Without delay (4.10-4.18) the master and slave acceleration references are

    q̈_m = ½[−(C+K_q)(q̇_m − q̇_s) − C K_q (q_m − q_s)] + ½[−K_y (q̇_m + q̇_s) − (K_f/K_e)(f_m + f_s)]
    q̈_s = ½[−K_y (q̇_m + q̇_s) − (K_f/K_e)(f_m + f_s)] − ½[−(C+K_q)(q̇_m − q̇_s) − C K_q (q_m − q_s)]

so that the differential mode q_m − q_s obeys Δ̈ + (C+K_q)Δ̇ + C K_q Δ = 0 (poles −C, −K_q;
4.11-4.12) and the common mode obeys Σ̈ + K_y Σ̇ = −(K_f/K_e)(f_m + f_s) (4.16). With delay and
local force feedback (4.35-4.36) the same law is evaluated with the predicted slave state
(q̂_s, q̂̇_s) and the rendered force f̂_s; the thesis' (4.34)-(4.36) print q̈ in several velocity
terms, which we read as q̇ (the no-delay derivation 4.15-4.18 it repeats).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from teleop_core.errors import ConfigError


def _check_non_negative(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not (math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"{f.name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class BilateralGains:
    """Gains of (4.10)-(4.18)."""

    position_weight: float = 40.0
    """C (1/s): weight of position in ε_q (4.10)."""
    position_rate: float = 80.0
    """K_q (1/s): decay rate of ε_q (4.11)."""
    force_damping: float = 40.0
    """K_y (1/s): common-mode velocity damping (4.14)."""
    force_gain: float = 4.0
    """K_f/K_e (1/kg): common-mode force gain (4.16)."""

    def __post_init__(self) -> None:
        _check_non_negative(self)


@dataclass(frozen=True)
class MotionGains:
    """PD motion law (4.27) and convergence terms (4.25, 4.26), in acceleration units."""

    position_gain: float = 900.0
    """K_pos/A_n (1/s²) acting on q_m − q̂_s."""
    velocity_gain: float = 50.0
    """K_vel/A_n (1/s) acting on q̇_m − q̂̇_s."""
    convergence_position: float = 100.0
    """K_cp/A_n (1/s²), applied identically at the slave and in its model."""
    convergence_velocity: float = 20.0
    """K_cd/A_n (1/s), applied identically at the slave and in its model."""

    def __post_init__(self) -> None:
        _check_non_negative(self)

    def pd(self, q_m: float, v_m: float, q_s: float, v_s: float) -> float:
        """Slave acceleration reference of (4.27) (m/s²)."""
        return self.position_gain * (q_m - q_s) + self.velocity_gain * (v_m - v_s)

    def convergence(self, q_target: float, v_target: float, q: float, v: float) -> float:
        """Convergence acceleration (4.25)/(4.26) toward the commanded master state (m/s²)."""
        return self.convergence_position * (q_target - q) + self.convergence_velocity * (
            v_target - v
        )


def bilateral_accelerations(
    gains: BilateralGains,
    q_m: float,
    v_m: float,
    f_m: float,
    q_s: float,
    v_s: float,
    f_s: float,
) -> tuple[float, float]:
    """(q̈_m, q̈_s) references of (4.17)/(4.18), or (4.35)/(4.36) with predicted slave values."""
    c, kq = gains.position_weight, gains.position_rate
    differential = -(c + kq) * (v_m - v_s) - c * kq * (q_m - q_s)
    common = -gains.force_damping * (v_m + v_s) - gains.force_gain * (f_m + f_s)
    return 0.5 * (common + differential), 0.5 * (common - differential)
