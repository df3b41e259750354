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

Rejection and clipping. `update` drops and counts (`rejections`, per `teleop_core.guards.
Rejection`) an estimate that cannot come from an estimator fitting this device's data: another
model or missing names (`layout`), a non-finite stamp or value (`nonfinite`), a stamp later than
`now + future_tolerance_s` (`future`), a parameter beyond `plausible_magnitudes` or a contact
position outside `contact_position_range_m` (the travel plus the guards' margin), or, for a
model that estimates it, other than the one its θ places (`implausible`). A parameter is
implausible when its share of the force at a typical contact (`TYPICAL_CONTACT`: 1 mm, 10 mm/s,
1 m/s², the model's own regressor, so the bound is in each model's units) exceeds
`implausible_force_n`. Honest estimates do leave the model's physical bounds transiently: the
offline scenarios send k down to −574 N/m and b down to −560 N·s/m (a share of 6 N), the
Hunt–Crossley λ up to 2.9e6 N·s/m^2.2 (7 N), and q_e = −c/k of the affine model down to −3.3 m
while k is near 0. Those, and wound-up estimates above `parameter_limits`, are rendered clipped
(to the bounds in the model's force law, to `parameter_limits` here), not rejected. An estimate
before the first contact (q_e NaN) is ignored and counted in `without_surface`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from teleop_core.device import LM2070
from teleop_core.errors import ConfigError, EstimationError
from teleop_core.estimation.contact_models import ContactModel, make_contact_model
from teleop_core.guards import (
    DEFAULT_FUTURE_TOLERANCE_S,
    Plausibility,
    Rejection,
    RejectionCounter,
)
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

TYPICAL_CONTACT = (1e-3, 1e-2, 1.0)
"""Regression coordinate (m), velocity (m/s) and acceleration (m/s²) of a typical contact, at
which a parameter's share of the force is judged."""

DEFAULT_IMPLAUSIBLE_FORCE_N = 1e4 * LM2070.force_limit_n
"""Share of the force at `TYPICAL_CONTACT` above which a parameter is implausible (N): 1000×
the largest share of an honest transient (k̂ of the Hunt–Crossley model, ~100 N), 10× that of
a damping wound up to 1e6 N·s/m; a broken or hostile sender, not an estimator."""

_TRAVEL = Plausibility.of_device(LM2070)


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
    implausible_force_n: float = DEFAULT_IMPLAUSIBLE_FORCE_N
    """A parameter whose share of the force at `TYPICAL_CONTACT` exceeds this (N) makes the
    estimate implausible: rejected, not clipped."""
    contact_position_range_m: tuple[float, float] = (
        _TRAVEL.position_min_m, _TRAVEL.position_max_m
    )
    """Plausible contact positions (m): the slave's travel plus the guards' margin."""
    future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S
    """How far an estimate's stamp may lead the master's clock (s)."""

    def __post_init__(self) -> None:
        for name in ("smoothing_s", "tank_initial_j", "tank_max_j", "future_tolerance_s",
                     "implausible_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"rendering {name} must be finite and >= 0, got {value!r}")
        if self.tank_initial_j > self.tank_max_j:
            raise ConfigError("rendering tank_initial_j must not exceed tank_max_j")
        lo, hi = self.contact_position_range_m
        if not lo < hi:
            raise ConfigError(f"rendering contact_position_range_m {lo!r}..{hi!r} is empty")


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
        self.rejections = RejectionCounter()
        force = config.implausible_force_n
        self._magnitudes = tuple(  # |θ_i| bound: its share of `force` at a typical contact
            force / abs(phi) if phi else math.inf for phi in self.model.regressor(*TYPICAL_CONTACT)
        )
        self.without_surface = 0
        self.deferred_updates = 0

    @property
    def rejected(self) -> int:
        """Estimates dropped for any reason (`rejections` has them per reason)."""
        return self.rejections.dropped

    @property
    def theta(self) -> tuple[float, ...]:
        """Parameters being rendered now."""
        return tuple(self._theta)

    @property
    def contact_position(self) -> float:
        """Surface position being rendered now (m; NaN before the first contact)."""
        return self._q_e

    def update(self, estimate: EnvironmentEstimate, now: float) -> None:
        """Take a new (delayed) estimate, arrived at local time `now`; drop and count one that
        is malformed, non-finite, from the future or implausible (module docstring)."""
        reject = self.rejections.reject
        model = self.model
        if estimate.model != model.name:
            reject(Rejection.LAYOUT)
            return
        try:
            theta = model.theta_from(estimate.parameters)
        except EstimationError:  # a malformed estimate must never stop the master
            reject(Rejection.LAYOUT)
            return
        q_e = estimate.contact_position
        stamp = estimate.stamp
        if not (math.isfinite(stamp) and all(map(math.isfinite, theta)) and not math.isinf(q_e)):
            reject(Rejection.NONFINITE)
            return
        if not stamp <= now + self.config.future_tolerance_s:
            reject(Rejection.FUTURE)
            return
        if math.isnan(q_e):  # no contact seen yet: no surface to render
            self.without_surface += 1
            return
        if not self._plausible(theta, q_e):
            reject(Rejection.IMPLAUSIBLE)
            return
        limits = self.config.parameter_limits
        self._target = [
            min(value, limits.get(name, math.inf))
            for name, value in zip(self.model.parameter_names, theta, strict=True)
        ]
        self._target_q_e = q_e
        if not math.isfinite(self._q_e):  # first surface ever: nothing stored yet, take it
            self._smooth_q_e = self._q_e = q_e

    def _plausible(self, theta: tuple[float, ...], q_e: float) -> bool:
        """Parameter shares of the typical force within bounds; q_e in the travel, or the one
        θ places."""
        for value, magnitude in zip(theta, self._magnitudes, strict=True):
            if not abs(value) <= magnitude:
                return False
        if self.model.estimates_contact_position:
            placed = self.model.contact_position(theta, math.nan)
            if not math.isnan(placed):  # the slave sent this very value (EnvironmentEstimator)
                return q_e == placed
        lo, hi = self.config.contact_position_range_m
        return lo <= q_e <= hi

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
