"""Contact models (thesis 5.7–5.9, plus an affine and a Hunt–Crossley variant).

Each model is one definition serving both sides of the loop: the regressor row φ of the linear
regression Φθ = Y (5.10) that the slave's estimator fits to the RFOB force, and the unilateral
force law F(θ, δ, δ̇, δ̈) that the master renders from the transmitted θ.

δ = q − q_e is the penetration past the contact position q_e (m), positive into the environment
(DESIGN sign); δ̇ = q̇ (m/s) and δ̈ = q̈ (m/s²) since q_e is constant during a contact. Forces are
in N, positive when the device presses on the environment. Rendering is unilateral: zero at or
before the surface and never a pulling force; parameters are clipped to their physical bounds
first, so a transiently negative estimate can never make the rendered environment active.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Protocol

from teleop_core.errors import ConfigError, EstimationError

_NONNEGATIVE = (0.0, math.inf)
_FREE = (-math.inf, math.inf)

# Typical regressor magnitudes of a thesis-like contact (1 mm, 10 mm/s, 1 m/s², 10 mm from the
# origin) and the prior weight that sets each model's P0: the initial information 1/P0_ii is
# _PRIOR_WEIGHT times that of one typical sample, so the prior is negligible after a few samples
# whatever the units of a parameter (ν in N/m³ needs P0 ~ 1e22, a mass ~ 1e4).
_PENETRATION_M = 1e-3
_VELOCITY_M_S = 1e-2
_ACCELERATION_M_S2 = 1.0
_POSITION_M = 1e-2
_PRIOR_WEIGHT = 1e-4


def _p0(*typical_regressors: float) -> tuple[float, ...]:
    return tuple(1.0 / (_PRIOR_WEIGHT * phi * phi) for phi in typical_regressors)


class ContactModel(Protocol):
    """A contact force law linear in its parameters θ: F = φ(x, δ̇, δ̈)ᵀθ inside the contact."""

    @property
    def name(self) -> str:
        """Registry key; also the model name sent in the environment estimate."""
        ...

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of θ's entries, in order (the wire names of `EnvironmentEstimate.parameters`)."""
        ...

    @property
    def bounds(self) -> tuple[tuple[float, float], ...]:
        """Physical (lower, upper) bound per parameter; rendering clips θ to them."""
        ...

    @property
    def initial_theta(self) -> tuple[float, ...]:
        """θ before any estimate: all zero, i.e. render nothing until contact has been seen."""
        ...

    @property
    def initial_covariance(self) -> tuple[float, ...]:
        """Diagonal of the RLS prior covariance P0, scaled to typical regressor magnitudes."""
        ...

    @property
    def estimates_contact_position(self) -> bool:
        """True when θ carries q_e: the regression coordinate x is then the absolute position q
        instead of the penetration from the latched contact position."""
        ...

    def regressor(
        self, x: float, velocity: float, acceleration: float
    ) -> tuple[float, ...]:
        """Row φ for the regression coordinate x (δ, or q if `estimates_contact_position`)."""
        ...

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        """Unilateral rendered force (N) at penetration δ past `contact_position` (≥ 0)."""
        ...

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        """Elastic energy (J) the rendered law stores at penetration δ: ∫₀^δ F(θ, x, 0) dx."""
        ...

    def contact_position(self, theta: Sequence[float], latched: float) -> float:
        """Contact position q_e (m) to render from: θ's own, or the detector's latched one."""
        ...

    def parameters(self, theta: Sequence[float]) -> dict[str, float]:
        """θ as a name → value mapping (unclipped estimates)."""
        ...

    def theta_from(self, parameters: Mapping[str, float]) -> tuple[float, ...]:
        """Inverse of `parameters`; raises EstimationError when a name is missing."""
        ...


class _LinearContactModel:
    """Shared plumbing of the models; subclasses define the law and its metadata."""

    name: str
    parameter_names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    initial_covariance: tuple[float, ...]
    estimates_contact_position = False

    @property
    def initial_theta(self) -> tuple[float, ...]:
        return (0.0,) * len(self.parameter_names)

    def contact_position(self, theta: Sequence[float], latched: float) -> float:
        return latched

    def parameters(self, theta: Sequence[float]) -> dict[str, float]:
        if len(theta) != len(self.parameter_names):
            raise EstimationError(
                f"{self.name}: θ has {len(theta)} entries, expected {len(self.parameter_names)}"
            )
        return {n: float(v) for n, v in zip(self.parameter_names, theta, strict=True)}

    def theta_from(self, parameters: Mapping[str, float]) -> tuple[float, ...]:
        missing = [n for n in self.parameter_names if n not in parameters]
        if missing:
            raise EstimationError(f"{self.name}: parameters lack {', '.join(missing)}")
        return tuple(float(parameters[n]) for n in self.parameter_names)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class SpringDamper(_LinearContactModel):
    """Model 3 (5.9), the thesis' choice: F = b δ̇ + k δ; θ = (k N/m, b N·s/m)."""

    name = "spring_damper"
    parameter_names = ("stiffness", "damping")
    bounds = (_NONNEGATIVE, _NONNEGATIVE)
    initial_covariance = _p0(_PENETRATION_M, _VELOCITY_M_S)

    def regressor(self, x: float, velocity: float, acceleration: float) -> tuple[float, ...]:
        return (x, velocity)

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        if not penetration > 0.0:
            return 0.0
        k, b = theta
        f = (k if k > 0.0 else 0.0) * penetration + (b if b > 0.0 else 0.0) * velocity
        return f if f > 0.0 else 0.0

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        if not penetration > 0.0:
            return 0.0
        k = theta[0]
        return 0.5 * (k if k > 0.0 else 0.0) * penetration * penetration


class MassSpringDamper(_LinearContactModel):
    """Model 1 (5.7): F = m δ̈ + b δ̇ + k δ; θ = (m kg, b N·s/m, k N/m)."""

    name = "mass_spring_damper"
    parameter_names = ("mass", "damping", "stiffness")
    bounds = (_NONNEGATIVE, _NONNEGATIVE, _NONNEGATIVE)
    initial_covariance = _p0(_ACCELERATION_M_S2, _VELOCITY_M_S, _PENETRATION_M)

    def regressor(self, x: float, velocity: float, acceleration: float) -> tuple[float, ...]:
        return (acceleration, velocity, x)

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        if not penetration > 0.0:
            return 0.0
        m, b, k = theta
        f = (
            (m if m > 0.0 else 0.0) * acceleration
            + (b if b > 0.0 else 0.0) * velocity
            + (k if k > 0.0 else 0.0) * penetration
        )
        return f if f > 0.0 else 0.0

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        if not penetration > 0.0:
            return 0.0
        k = theta[2]
        return 0.5 * (k if k > 0.0 else 0.0) * penetration * penetration


class HardeningSpring(_LinearContactModel):
    """Model 2 (5.8): F = b δ̇ + k δ + ν δ³; θ = (k N/m, b N·s/m, ν N/m³)."""

    name = "hardening_spring"
    parameter_names = ("stiffness", "damping", "hardening")
    bounds = (_NONNEGATIVE, _NONNEGATIVE, _NONNEGATIVE)
    initial_covariance = _p0(_PENETRATION_M, _VELOCITY_M_S, _PENETRATION_M**3)

    def regressor(self, x: float, velocity: float, acceleration: float) -> tuple[float, ...]:
        return (x, velocity, x * x * x)

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        if not penetration > 0.0:
            return 0.0
        k, b, nu = theta
        f = (
            ((k if k > 0.0 else 0.0) + (nu if nu > 0.0 else 0.0) * penetration * penetration)
            * penetration
            + (b if b > 0.0 else 0.0) * velocity
        )
        return f if f > 0.0 else 0.0

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        if not penetration > 0.0:
            return 0.0
        k, _, nu = theta
        d2 = penetration * penetration
        return 0.5 * (k if k > 0.0 else 0.0) * d2 + 0.25 * (nu if nu > 0.0 else 0.0) * d2 * d2


class AffineSpringDamper(_LinearContactModel):
    """Spring–damper that also estimates the contact position (beyond the thesis).

    Regression on the absolute position: F = k q + b q̇ + c with c = −k q_e, θ = (k N/m,
    b N·s/m, c N); q_e = −c/k (m). It removes the bias of the latched q_e, which the RFOB lag
    and the detection threshold place deeper than the true surface. Rendering uses the same
    law written from the estimated surface, F = k δ + b δ̇ with δ = q − q_e.
    """

    name = "spring_damper_affine"
    parameter_names = ("stiffness", "damping", "offset")
    bounds = (_NONNEGATIVE, _NONNEGATIVE, _FREE)
    initial_covariance = _p0(_POSITION_M, _VELOCITY_M_S, 1.0)
    estimates_contact_position = True

    def regressor(self, x: float, velocity: float, acceleration: float) -> tuple[float, ...]:
        return (x, velocity, 1.0)

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        if not penetration > 0.0:
            return 0.0
        k, b, _ = theta
        f = (k if k > 0.0 else 0.0) * penetration + (b if b > 0.0 else 0.0) * velocity
        return f if f > 0.0 else 0.0

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        if not penetration > 0.0:
            return 0.0
        k = theta[0]
        return 0.5 * (k if k > 0.0 else 0.0) * penetration * penetration

    def contact_position(self, theta: Sequence[float], latched: float) -> float:
        """−c/k when the stiffness estimate is positive, else the latched position."""
        k, _, c = theta
        if k > 0.0:
            q_e = -c / k
            if math.isfinite(q_e):
                return q_e
        return latched


class HuntCrossley(_LinearContactModel):
    """Hunt–Crossley law F = k δⁿ + λ δⁿ δ̇ (beyond the thesis), linear in θ = (k, λ).

    The exponent n is a fixed model option (default 1.5, Hertzian contact); k is in N/mⁿ and
    λ in N·s/m^(n+1). Both sites must be configured with the same n. The regressor is zero for
    δ ≤ 0, where the law gives no force.
    """

    name = "hunt_crossley"
    parameter_names = ("stiffness", "damping")
    bounds = (_NONNEGATIVE, _NONNEGATIVE)

    def __init__(self, exponent: float = 1.5) -> None:
        if not (isinstance(exponent, int | float) and math.isfinite(exponent) and exponent > 0):
            raise ConfigError(f"hunt_crossley exponent must be finite and > 0, got {exponent!r}")
        self.exponent = float(exponent)
        typical = _PENETRATION_M**self.exponent
        self.initial_covariance = _p0(typical, typical * _VELOCITY_M_S)

    def regressor(self, x: float, velocity: float, acceleration: float) -> tuple[float, ...]:
        if not x > 0.0:
            return (0.0, 0.0)
        d_n: float = x**self.exponent
        return (d_n, d_n * velocity)

    def force(
        self,
        theta: Sequence[float],
        penetration: float,
        velocity: float,
        acceleration: float = 0.0,
    ) -> float:
        if not penetration > 0.0:
            return 0.0
        k, lam = theta
        d_n: float = penetration**self.exponent
        f = d_n * ((k if k > 0.0 else 0.0) + (lam if lam > 0.0 else 0.0) * velocity)
        return f if f > 0.0 else 0.0

    def potential(self, theta: Sequence[float], penetration: float) -> float:
        if not penetration > 0.0:
            return 0.0
        k = theta[0]
        n = self.exponent
        d_n1: float = penetration ** (n + 1.0)
        return (k if k > 0.0 else 0.0) * d_n1 / (n + 1.0)

    def __repr__(self) -> str:
        return f"HuntCrossley(exponent={self.exponent})"


CONTACT_MODELS: dict[str, Callable[..., ContactModel]] = {
    SpringDamper.name: SpringDamper,
    MassSpringDamper.name: MassSpringDamper,
    HardeningSpring.name: HardeningSpring,
    AffineSpringDamper.name: AffineSpringDamper,
    HuntCrossley.name: HuntCrossley,
}
"""Contact models by name."""


def make_contact_model(name: str, **options: float) -> ContactModel:
    """Build the contact model `name` with its options (only hunt_crossley has one: exponent)."""
    try:
        factory = CONTACT_MODELS[name]
    except KeyError:
        raise ConfigError(
            f"unknown contact model {name!r}; known: {', '.join(sorted(CONTACT_MODELS))}"
        ) from None
    try:
        return factory(**options)
    except TypeError as exc:
        raise ConfigError(f"contact model {name!r}: bad options {options!r} ({exc})") from None
