"""Online environment estimation at the slave (thesis ch. 5, 6.2.4.1; DESIGN §4).

Per `/slave/state` sample (q m, q̇ m/s, f̂ N = RFOB force): detect contact, and while in contact
feed the contact model's regressor φ and the target y = f̂ to the estimator. Between contacts θ̂
is held. Acceleration (for the mass model) is a first-order-filtered difference of the velocity,
q̈ ≈ LPF_ω((q̇_k − q̇_{k−1}) / Δt), discretised exactly from the stamp increments.

Filter matching. The RFOB force is the true contact force through g_r/(s+g_r) (4.7). Because
F = φᵀθ with constant θ, G F = (G φ)ᵀ θ: passing each regressor component through the same
first-order filter makes φ and y carry the same lag, so θ stays unbiased without differentiating
the noisy f̂. `force_lag_rad_s` = g_r enables it; the filter is discretised like the RFOB's,
φ_f ← φ_f + (1 − e^{−g_r Δt})(φ − φ_f), and restarts at φ on the first sample of each contact.
f̂ and φ_f start from different histories (the true force began before the threshold was
crossed), so the rows of the first `settling_time_constants`/g_r seconds of each contact, while
that difference decays as e^{−g_r t}, are filtered but not fed to the estimator.

Restart at a new contact (`reset_on_contact`): the estimator restarts with P = P0 (and empty
windows) but from the last θ̂, so the rendered environment does not drop to zero while the new
episode converges. By default (None) this happens for models whose regressor is relative to the
latched q_e, which moves with every episode; models that estimate q_e regress on the absolute
position, their old rows stay valid, and a restart would only cost a transient while the
nearly collinear first rows of an episode (q ≈ constant vs. the constant regressor) settle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from teleop_core.errors import ConfigError
from teleop_core.estimation.contact_models import ContactModel, make_contact_model
from teleop_core.estimation.detection import ContactDetector, ContactState
from teleop_core.estimation.rls import Estimator, make_estimator
from teleop_core.samples import EnvironmentEstimate, JointSample

DEFAULT_ACCELERATION_CUTOFF_RAD_S = 2.0 * math.pi * 50.0
"""Bandwidth of the velocity-difference acceleration estimate (rad/s)."""


def _rate(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{name} must be a finite positive rate in rad/s, got {value!r}")
    return float(value)


class EnvironmentEstimator:
    """Contact detection + regression of a contact model on the RFOB force."""

    def __init__(
        self,
        model: ContactModel,
        estimator: Estimator,
        detector: ContactDetector,
        *,
        force_lag_rad_s: float | None = None,
        reset_on_contact: bool | None = None,
        acceleration_cutoff_rad_s: float = DEFAULT_ACCELERATION_CUTOFF_RAD_S,
        settling_time_constants: float = 3.0,
    ) -> None:
        if estimator.n_params != len(model.parameter_names):
            raise ConfigError(
                f"estimator has {estimator.n_params} parameters but contact model "
                f"{model.name!r} has {len(model.parameter_names)}"
            )
        self.model = model
        self.estimator = estimator
        self.detector = detector
        self.force_lag_rad_s = (
            None if force_lag_rad_s is None else _rate("force_lag_rad_s", force_lag_rad_s)
        )
        self.reset_on_contact = (
            not model.estimates_contact_position if reset_on_contact is None
            else bool(reset_on_contact)
        )
        self.acceleration_cutoff_rad_s = _rate(
            "acceleration_cutoff_rad_s", acceleration_cutoff_rad_s
        )
        if not (
            isinstance(settling_time_constants, int | float) and settling_time_constants >= 0.0
            and math.isfinite(settling_time_constants)
        ):
            raise ConfigError(
                f"settling_time_constants must be finite and ≥ 0, got {settling_time_constants!r}"
            )
        self._settling_s = (
            0.0 if self.force_lag_rad_s is None
            else float(settling_time_constants) / self.force_lag_rad_s
        )
        self._settled_at = math.nan
        self._state: ContactState = detector.state
        self._stamp = math.nan
        self._velocity = 0.0
        self._acceleration = 0.0
        self._dt = math.nan
        self._acc_alpha = 0.0
        self._lag_alpha = 0.0
        self._phi_f: tuple[float, ...] = ()
        self._samples = 0
        self._contact_samples = 0
        self._rejected = 0

    @property
    def samples(self) -> int:
        """Samples taken (finite, with increasing stamps)."""
        return self._samples

    @property
    def contact_samples(self) -> int:
        """Samples fed to the estimator (in contact)."""
        return self._contact_samples

    @property
    def rejected(self) -> int:
        """Samples skipped: non-finite, non-increasing stamp, or refused by the estimator."""
        return self._rejected + self.estimator.rejected

    @property
    def in_contact(self) -> bool:
        """Contact flag after the last sample."""
        return self._state.in_contact

    @property
    def acceleration(self) -> float:
        """Filtered acceleration estimate after the last sample (m/s²)."""
        return self._acceleration

    @property
    def contact_position(self) -> float:
        """Contact position q_e to render from (m): the model's or the latched one; NaN before
        the first contact."""
        return self.model.contact_position(
            self.estimator.theta_tuple, self._state.contact_position
        )

    def update(self, sample: JointSample) -> None:
        """Take one `/slave/state` sample; updates θ̂ only while in contact."""
        if not sample.is_finite():
            self._rejected += 1
            return
        velocity = sample.velocity
        dt = sample.stamp - self._stamp
        if dt > 0.0:
            if dt != self._dt:
                self._dt = dt
                self._acc_alpha = 1.0 - math.exp(-self.acceleration_cutoff_rad_s * dt)
                if self.force_lag_rad_s is not None:
                    self._lag_alpha = 1.0 - math.exp(-self.force_lag_rad_s * dt)
            self._acceleration += self._acc_alpha * (
                (velocity - self._velocity) / dt - self._acceleration
            )
        elif self._samples:  # duplicated or reordered stamp (the first sample has no dt)
            self._rejected += 1
            return
        self._stamp = sample.stamp
        self._velocity = velocity
        self._samples += 1

        state = self._state = self.detector.update(sample.position, sample.effort)
        if not state.in_contact:
            return
        model = self.model
        if state.new_contact and self.reset_on_contact:
            self.estimator.reset(self.estimator.theta_tuple)
        x = (
            sample.position
            if model.estimates_contact_position
            else sample.position - state.contact_position
        )
        phi = model.regressor(x, velocity, self._acceleration)
        if self.force_lag_rad_s is not None:
            if state.new_contact:
                self._phi_f = phi
                self._settled_at = sample.stamp + self._settling_s
            else:
                alpha = self._lag_alpha
                phi = self._phi_f = tuple(
                    f + alpha * (p - f) for p, f in zip(phi, self._phi_f, strict=True)
                )
            if sample.stamp < self._settled_at:
                return
        self.estimator.update(phi, sample.effort)
        self._contact_samples += 1

    def predicted_force(self, sample: JointSample) -> float:
        """Rendered force F(θ̂, φ) (N) at the sample's position and velocity, unilateral.

        Uses the acceleration estimate of the last `update`; 0 before any contact.
        """
        theta = self.estimator.theta_tuple
        q_e = self.model.contact_position(theta, self._state.contact_position)
        if not math.isfinite(q_e):
            return 0.0
        return self.model.force(
            theta, sample.position - q_e, sample.velocity, self._acceleration
        )

    def estimate(self, stamp: float) -> EnvironmentEstimate:
        """Current estimate for `/slave/environment`, stamped `stamp` (s)."""
        theta = self.estimator.theta_tuple
        sigma = self.estimator.uncertainty().tolist()
        names = self.model.parameter_names
        return EnvironmentEstimate(
            stamp=stamp,
            model=self.model.name,
            parameters=self.model.parameters(theta),
            contact_position=self.model.contact_position(theta, self._state.contact_position),
            in_contact=self._state.in_contact,
            uncertainty=dict(zip(names, sigma, strict=True)),
        )


def make_environment_estimator(
    model: str = "spring_damper",
    estimator: str = "rls",
    *,
    forgetting: float | None = None,
    window: int | None = None,
    p0: float | None = None,
    contact_threshold_n: float = 0.3,
    hysteresis_n: float | None = None,
    min_samples: int = 1,
    force_lag_rad_s: float | None = None,
    reset_on_contact: bool | None = None,
    acceleration_cutoff_rad_s: float = DEFAULT_ACCELERATION_CUTOFF_RAD_S,
    settling_time_constants: float = 3.0,
    model_options: Mapping[str, float] | None = None,
) -> EnvironmentEstimator:
    """Build a complete estimator from names and options; bad values raise ConfigError.

    `forgetting` (λ, default 0.999) applies to rls and averaged_rls, `window` (r samples) to
    averaged_rls (default 10) and sliding_window_rls (default 500); None means the estimator's
    default. `p0` (scalar P0 diagonal) defaults to the model's `initial_covariance`.
    `force_lag_rad_s` is the RFOB bandwidth g_r for filter matching (None: off), with
    `settling_time_constants` as in `EnvironmentEstimator`.
    """
    contact_model = make_contact_model(model, **dict(model_options or {}))
    options: dict[str, object] = {
        "theta0": contact_model.initial_theta,
        "p0": contact_model.initial_covariance if p0 is None else p0,
    }
    if forgetting is not None:
        options["forgetting"] = forgetting
    if window is not None:
        options["window"] = window
    est = make_estimator(estimator, len(contact_model.parameter_names), **options)
    detector = ContactDetector(contact_threshold_n, hysteresis_n, min_samples)
    return EnvironmentEstimator(
        contact_model,
        est,
        detector,
        force_lag_rad_s=force_lag_rad_s,
        reset_on_contact=reset_on_contact,
        acceleration_cutoff_rad_s=acceleration_cutoff_rad_s,
        settling_time_constants=settling_time_constants,
    )
