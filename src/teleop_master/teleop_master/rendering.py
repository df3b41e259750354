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


@dataclass(frozen=True)
class RenderingConfig:
    """How the master renders the estimate (SI units)."""

    model: str = "spring_damper"
    """Contact model expected in the estimates (must match the slave's estimator)."""
    model_options: Mapping[str, float] = field(default_factory=dict)
    smoothing_s: float = 0.05
    tank_initial_j: float = 0.002
    tank_max_j: float = 0.02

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
        self._last_penetration = 0.0
        self._last_velocity = 0.0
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
        self._target = list(theta)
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
            share = self.tank_j / cost if cost > 0.0 else 0.0
            for i in range(self._n):
                theta[i] += share * (smooth[i] - theta[i])
            self._q_e += share * (self._smooth_q_e - self._q_e)
            pen = position - self._q_e
            stored_new = model.potential(theta, pen) if pen > 0.0 else 0.0
            self.tank_j -= stored_new - stored
            self.deferred_updates += 1
        penetration = position - self._q_e  # stored_new is the potential at it
        last = self._last_penetration
        f = model.force(theta, penetration, velocity) if penetration > 0.0 else 0.0
        # Fill the tank with what the law dissipated over the last period at fixed θ:
        # trapezoidal work minus the change of stored energy (exact for a pure spring).
        if dt > 0.0:
            if last > 0.0:
                f_last = model.force(theta, last, self._last_velocity)
                stored_last = model.potential(theta, last)
            else:
                f_last = stored_last = 0.0
            work = 0.5 * (f + f_last) * (penetration - last)
            dissipated = work - (stored_new - stored_last)
            tank = self.tank_j + (dissipated if dissipated > 0.0 else 0.0)
            max_j = self.config.tank_max_j
            self.tank_j = tank if tank < max_j else max_j
        self._last_penetration = penetration
        self._last_velocity = velocity
        return f
