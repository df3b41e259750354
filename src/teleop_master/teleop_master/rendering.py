"""Local rendering of the estimated remote environment on the master (thesis 4.4, 4.28-4.36).

The master evaluates the contact model that the slave's estimator fits — the very
`ContactModel` class, rebuilt from the model name in `/master/remote/environment` — at the
predicted slave position (or the master's own), so the operator feels contact at once instead
of one round trip later.

Parameters arrive delayed and change while the operator may be pressing into the virtual
surface. Two rules keep an update from making the force jump or injecting energy:

1. Smoothing: the rendered θ and q_e approach the newest estimate through a first-order
   filter of time constant `smoothing_s`, so the force is continuous in time.
2. Energy tank (after Ferraguti et al., "A tank-based approach to impedance control with
   variable stiffness", ICRA 2013): the virtual environment stores V(θ, δ) (the model's
   `potential`). A parameter step that raises V at the current penetration must be paid from
   a tank that is filled only by the energy the rendered law has dissipated (∫F·q̇ dt − ΔV at
   fixed θ, i.e. the damping work) and is capped at `tank_max_j`. When the tank cannot pay,
   the step is taken partially or deferred — typically to the end of the contact, where
   V = 0 and any update is free. Hence the energy the rendered environment can return to the
   operator never exceeds what the operator put into it plus `tank_initial_j`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from teleop_core.errors import ConfigError, EstimationError
from teleop_core.estimation.contact_models import ContactModel, make_contact_model
from teleop_core.samples import EnvironmentEstimate

_isfinite = math.isfinite


DEFAULT_PARAMETER_LIMITS: Mapping[str, float] = {
    "stiffness": 2e5,
    "damping": 200.0,
    "mass": 2.0,
    "hardening": 1e12,
}
"""Plausibility bounds of rendered parameters (SI): three times the stiffest material of the
simulator, a damping well above any material's, a mass far above the displaced mass."""


@dataclass(frozen=True)
class RenderingConfig:
    """How the master renders the estimate (SI units)."""

    model: str = "spring_damper"
    """Contact model expected in the estimates (must match the slave's estimator)."""
    model_options: Mapping[str, float] = field(default_factory=dict)
    smoothing_s: float = 0.05
    tank_initial_j: float = 0.002
    tank_max_j: float = 0.02
    parameter_limits: Mapping[str, float] = field(
        default_factory=lambda: dict(DEFAULT_PARAMETER_LIMITS)
    )
    """Upper bound per parameter name: estimates are clipped to it before rendering, so a
    wound-up estimate (e.g. the damping after a long static contact) cannot be rendered."""

    def __post_init__(self) -> None:
        for name in ("smoothing_s", "tank_initial_j", "tank_max_j"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"rendering {name} must be finite and >= 0, got {value!r}")
        if self.tank_initial_j > self.tank_max_j:
            raise ConfigError("rendering tank_initial_j must not exceed tank_max_j")


class EstimatedEnvironment:
    """`EnvironmentRenderer` of the master: the latest estimate, updated passively."""

    def __init__(self, config: RenderingConfig) -> None:
        self.config = config
        self.model: ContactModel = make_contact_model(config.model, **dict(config.model_options))
        n = len(self.model.parameter_names)
        self._target = list(self.model.initial_theta)
        self._smooth = list(self._target)
        self._theta = list(self._target)
        self._target_q_e = math.nan
        self._smooth_q_e = math.nan
        self._q_e = math.nan
        self._n = n
        self.tank_j = config.tank_initial_j
        self._last_time = math.nan
        self._gain_dt = self._gain_smoothing = self._gain = math.nan
        self._last_position = 0.0
        self._last_force = 0.0
        self._last_stored = 0.0
        self.rejected = 0
        self.deferred_updates = 0

    @property
    def theta(self) -> tuple[float, ...]:
        """Parameters being rendered now."""
        return tuple(self._theta)

    @property
    def contact_position(self) -> float:
        """Surface position being rendered now (m; NaN before the first contact)."""
        return self._q_e

    def update(self, estimate: EnvironmentEstimate, now: float) -> None:
        """Take a new (delayed) estimate; malformed or non-finite ones are counted and ignored."""
        if estimate.model != self.model.name:
            self.rejected += 1
            return
        try:
            theta = self.model.theta_from(estimate.parameters)
        except EstimationError:  # a malformed estimate must never stop the master
            self.rejected += 1
            return
        q_e = estimate.contact_position
        if not (all(map(math.isfinite, theta)) and math.isfinite(q_e)):
            self.rejected += 1
            return
        limits = self.config.parameter_limits
        self._target = [
            min(value, limits.get(name, math.inf))
            for name, value in zip(self.model.parameter_names, theta, strict=True)
        ]
        self._target_q_e = q_e
        if not math.isfinite(self._q_e):  # first surface ever: nothing stored yet, take it
            self._smooth_q_e = self._q_e = q_e

    def force(self, position: float, velocity: float, now: float) -> float:
        """Rendered f̂_s (N, ≥ 0) at this position and velocity, at local time `now`."""
        dt = now - self._last_time if _isfinite(self._last_time) else 0.0
        self._last_time = now
        if not _isfinite(self._q_e):
            return 0.0
        smooth = self._smooth
        if dt > 0.0:
            smoothing = self.config.smoothing_s
            if dt != self._gain_dt or smoothing != self._gain_smoothing:  # once per period length
                self._gain_dt, self._gain_smoothing = dt, smoothing
                self._gain = 1.0 - math.exp(-dt / smoothing) if smoothing > 0.0 else 1.0
            a = self._gain
            target = self._target
            for i in range(self._n):
                smooth[i] += a * (target[i] - smooth[i])
            self._smooth_q_e += a * (self._target_q_e - self._smooth_q_e)
        # Energy the stored state would gain by moving to the smoothed parameters here. The
        # model is evaluated in contact only (δ > 0): force and potential V(θ, δ) are 0 outside.
        model = self.model
        theta = self._theta
        pen = position - self._q_e
        stored = model.potential(theta, pen) if pen > 0.0 else 0.0
        pen = position - self._smooth_q_e
        stored_new = model.potential(smooth, pen) if pen > 0.0 else 0.0
        cost = stored_new - stored
        if cost <= self.tank_j:
            theta[:] = smooth
            self._q_e = self._smooth_q_e
            self.tank_j -= cost
        else:
            # Take the share of the step the tank can pay (V is not linear in q_e, so check the
            # actual cost); keep the rendered state when even that is too dear. The tank never
            # goes negative.
            share = self.tank_j / cost if cost > 0.0 else 0.0
            keep_theta, keep_q_e = theta[:], self._q_e
            for i in range(self._n):
                theta[i] += share * (smooth[i] - theta[i])
            self._q_e += share * (self._smooth_q_e - self._q_e)
            pen = position - self._q_e
            stored_new = model.potential(theta, pen) if pen > 0.0 else 0.0
            if stored_new - stored <= self.tank_j:
                self.tank_j -= stored_new - stored
            else:
                theta[:] = keep_theta
                self._q_e = keep_q_e
                stored_new = stored
            self.deferred_updates += 1
        penetration = position - self._q_e  # stored_new is the potential at it
        f = model.force(theta, penetration, velocity) if penetration > 0.0 else 0.0
        # Fill the tank with what the law dissipated over the last period: the operator's work
        # on the rendered environment (trapezoid over the forces actually rendered) minus the
        # change of stored energy due to the motion at the previous parameters. Signed, so
        # that rounding or an inconsistent velocity cannot mint energy.
        if dt > 0.0:
            work = 0.5 * (f + self._last_force) * (position - self._last_position)
            tank = self.tank_j + work - (stored - self._last_stored)
            max_j = self.config.tank_max_j
            self.tank_j = 0.0 if tank < 0.0 else tank if tank < max_j else max_j
        self._last_position = position
        self._last_force = f
        self._last_stored = stored_new
        return f
