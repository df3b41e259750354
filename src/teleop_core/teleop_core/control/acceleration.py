"""DOB-based acceleration control: F = A_n q̈_ref + τ̂_dis, saturated (4.5, thesis ch. 4.1.1)."""

from __future__ import annotations

import math

from teleop_core.control.observers import DisturbanceObserver
from teleop_core.errors import ConfigError


class AccelerationController:
    """Makes the plant behave as the nominal double integrator A_n q̈ = A_n q̈_ref.

    The DOB is fed the *saturated* command, i.e. the force the actuator really applies, so
    that saturation does not wind the disturbance estimate up.
    """

    __slots__ = ("applied_force_n", "dob", "force_limit_n")

    def __init__(self, dob: DisturbanceObserver, force_limit_n: float) -> None:
        if not (math.isfinite(force_limit_n) and force_limit_n > 0.0):
            raise ConfigError(f"force_limit_n must be positive, got {force_limit_n!r}")
        self.dob = dob
        self.force_limit_n = float(force_limit_n)
        self.applied_force_n = 0.0
        """Last saturated force command (N); read-only by convention (a plain attribute, since
        both site controllers read it every control period)."""

    def command(
        self,
        acceleration_ref: float,
        velocity_m_s: float,
        force_limit_n: float | None = None,
        periods: int = 1,
        applied_force_n: float | None = None,
    ) -> float:
        """Force command (N) for the acceleration reference q̈_ref (m/s²).

        `force_limit_n` tightens the saturation for this period (never loosens it); `periods`
        is how many control periods the velocity sample comes after the previous one;
        `applied_force_n` is the force the device reports it applied since then (default: the
        last command, which a command that reached the device late was not).
        """
        dob = self.dob
        disturbance = dob.update(
            self.applied_force_n if applied_force_n is None else applied_force_n,
            velocity_m_s, periods,
        )
        force = dob.mass_kg * acceleration_ref + disturbance
        limit = self.force_limit_n
        if force_limit_n is not None and force_limit_n < limit:
            limit = force_limit_n
        applied = limit if force > limit else -limit if force < -limit else force
        self.applied_force_n = applied
        return applied

    def hold_zero(self, velocity_m_s: float) -> float:
        """Safe state: command zero force and restart the DOB from rest."""
        self.applied_force_n = 0.0
        self.dob.reset(velocity_m_s)
        return 0.0
