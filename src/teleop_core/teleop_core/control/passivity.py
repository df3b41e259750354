"""Time-domain passivity at the operator port (beyond the thesis).

Passivity observer / controller of Hannaford & Ryu (IEEE T-RO 2002), one-port form, at the
master: the observer integrates the power the operator puts into the teleoperator,

    E_k = E_{k−1} + F_h,k · q̇_m,k · dt,      F_h = −f_m (RFOB, DESIGN sign),

which stays ≥ 0 for a passive system (it returns at most what it received). When E_k < 0 —
the loop is generating energy, e.g. because the rendered model or the prediction is wrong after
a sudden change of material — the controller adds the damping α = −E_k/(q̇_m,k² dt) (bounded by
`max_damping_n_s_per_m`) that dissipates exactly the excess, and E_k is credited with it.
"""

from __future__ import annotations

import math

from teleop_core.errors import ConfigError


class PassivityObserverController:
    """One-port TDPA; `update` returns the damping force to add to the master (N)."""

    __slots__ = ("dissipated_j", "dt", "energy_j", "max_damping_n_s_per_m", "min_velocity_m_s")

    def __init__(
        self,
        dt: float,
        max_damping_n_s_per_m: float = 200.0,
        min_velocity_m_s: float = 1e-4,
    ) -> None:
        for name, value in (("dt", dt), ("max_damping_n_s_per_m", max_damping_n_s_per_m),
                            ("min_velocity_m_s", min_velocity_m_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"passivity {name} must be finite and > 0, got {value!r}")
        self.dt = dt
        self.max_damping_n_s_per_m = max_damping_n_s_per_m
        self.min_velocity_m_s = min_velocity_m_s
        self.energy_j = 0.0
        self.dissipated_j = 0.0

    def update(self, operator_force_n: float, velocity_m_s: float) -> float:
        """Observe one period; return −α q̇ (N) when the port has become active, else 0."""
        dt = self.dt
        self.energy_j += operator_force_n * velocity_m_s * dt
        if self.energy_j >= 0.0 or abs(velocity_m_s) < self.min_velocity_m_s:
            return 0.0
        alpha = min(-self.energy_j / (velocity_m_s * velocity_m_s * dt), self.max_damping_n_s_per_m)
        dissipated = alpha * velocity_m_s * velocity_m_s * dt
        self.energy_j += dissipated
        self.dissipated_j += dissipated
        return -alpha * velocity_m_s
