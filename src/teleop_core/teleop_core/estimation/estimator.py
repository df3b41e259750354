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

Standstill (`standstill_speed_m_s`). The RFOB removes the nominal friction F_c tanh(q̇/v_s) + B q̇
(4.7, v_s = 1 mm/s); at rest the device sticks and the actual friction is anywhere in ±F_c, which
f̂ then carries (up to 0.35 N at rest on the LM2070, ±0.1 N in motion). Rows with
|q̇| < `standstill_speed_m_s` are filtered but not fed: a static hold in contact then teaches
the estimator neither the stiction nor a wound-up direction. `STANDSTILL_SPEED_M_S` = 3 v_s,
where the compensation reaches 99.5 % of F_c, is the value for light contacts (the sponges of
6.2.5, 1–2 N, where ±0.35 N is large); on stiff contacts, which are mostly static and carry
forces for which the stiction is small, the gate discards most of the information, so the
default is 0 (every row in contact is fed).

Restart at a new contact (`reset_on_contact`): the estimator restarts with P = P0 (and empty
windows) but from the last θ̂, so the rendered environment does not drop to zero while the new
episode converges. By default (None) this happens for models whose regressor is relative to the
latched q_e, which moves with every episode; models that estimate q_e regress on the absolute
position, their old rows stay valid, and a restart would only cost a transient while the
nearly collinear first rows of an episode (q ≈ constant vs. the constant regressor) settle.

Contact latch (`contact_latch`). "crossing" is the thesis' q_e: the position at the first sample
above the threshold. f̂ must first rise to the threshold and lags the true force, so that
position lies deeper than the surface by Δ ≈ (f_th − b q̇)/k + q̇/g_r, and the unmodelled offset
k·Δ biases k̂ up by a few per cent (and b̂ with it). "refined" keeps the crossing as the
detection event and the fallback, and corrects q_e once the data can tell where the surface is:
a surface fit, an exponentially weighted RLS (λ = 0.999) of the affine law F = k q + b q̇ + c on
the same (filter-matched) rows in absolute position, gives q_e* = −c/k, consistent across
contacts. The 2-parameter fit cannot do this itself: along a near-constant approach speed the
offset k·Δ and b q̇ are collinear, so θ̂ of a wrongly anchored episode carries the offset in b̂,
and any touch depth computed from that θ̂ undoes the correction. At the first velocity reversal
in contact at least `refine_after_s` after the rows began (loading and unloading rows make k,
b and c separable), q_e moves to q_e* and the episode's estimation restarts (estimator from its
θ̂ with P0, filter matching and settling anew) so rows of the old anchor are dropped; this
repeats at later reversals until q_e moves by less than 5 µm. Once q_e* has been used, each
new contact is placed at q_e* at once, unless the crossing lies implausibly far from it
(q_c − q_e* outside [0, 2(f_th/k* + |q̇_c| τ) + 50 µm], τ = 1/g_r or 5 ms unmatched: the
surface has moved), in which case the crossing stands until the surface fit has followed.
With anchors that agree between contacts a new contact does not restart the covariance
(`reset_on_contact` defaults to off). Models that estimate q_e themselves are not refined.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from teleop_core.control.observers import FrictionModel
from teleop_core.errors import ConfigError
from teleop_core.estimation.contact_models import (
    AffineSpringDamper,
    ContactModel,
    make_contact_model,
)
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N, ContactDetector, ContactState
from teleop_core.estimation.rls import Estimator, RecursiveLeastSquares, make_estimator
from teleop_core.samples import EnvironmentEstimate, JointSample

DEFAULT_ACCELERATION_CUTOFF_RAD_S = 2.0 * math.pi * 50.0
"""Bandwidth of the velocity-difference acceleration estimate (rad/s)."""

CONTACT_LATCHES = ("crossing", "refined")
"""Where q_e is placed: the thesis' threshold crossing, or the model-refined touch position."""

STANDSTILL_SPEED_M_S = 3.0 * FrictionModel.smoothing_velocity_m_s
"""Standstill gate for light contacts (m/s): slower rows carry the RFOB's stiction (module doc)."""
SURFACE_FIT_FORGETTING = 0.999
"""λ of the refined latch's affine surface fit."""
_UNMATCHED_LAG_S = 5e-3
"""Force lag assumed by the plausibility check of a refined latch without filter matching (s)."""
_LATCH_TOLERANCE_M = 5e-6
"""A refinement that would move q_e by less than this (10 encoder steps, k·5 µm = 0.03 N at
6 kN/m) leaves q_e and the estimator as they are and ends the episode's refining."""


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
        contact_latch: str = "crossing",
        refine_after_s: float = 0.02,
        standstill_speed_m_s: float = 0.0,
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
        if contact_latch not in CONTACT_LATCHES:
            raise ConfigError(
                f"unknown contact_latch {contact_latch!r}; known: {', '.join(CONTACT_LATCHES)}"
            )
        self.reset_on_contact = (
            not model.estimates_contact_position and contact_latch == "crossing"
            if reset_on_contact is None else bool(reset_on_contact)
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
        if not (isinstance(refine_after_s, int | float) and math.isfinite(refine_after_s)
                and refine_after_s >= 0.0):
            raise ConfigError(f"refine_after_s must be finite and ≥ 0 s, got {refine_after_s!r}")
        if not (isinstance(standstill_speed_m_s, int | float)
                and math.isfinite(standstill_speed_m_s) and standstill_speed_m_s >= 0.0):
            raise ConfigError(
                f"standstill_speed_m_s must be finite and ≥ 0 m/s, got {standstill_speed_m_s!r}"
            )
        self.standstill_speed_m_s = float(standstill_speed_m_s)
        self.contact_latch = contact_latch
        self.refine_after_s = float(refine_after_s)
        self._refine = contact_latch == "refined" and not model.estimates_contact_position
        self._trusted = False  # θ̂ has been refined once: it can place the next latch at once
        self._refining = False
        self._q_e = math.nan
        self._latch = (math.nan, 0.0)  # q_c, q̇_c at the crossing
        surface = AffineSpringDamper()
        self._surface = RecursiveLeastSquares(
            3, forgetting=SURFACE_FIT_FORGETTING, p0=surface.initial_covariance,
        )
        self._surface_f = (0.0, 0.0)  # filter-matched q, q̇ of the surface fit
        self._rows_since = math.nan  # stamp of the first row since the last (re)start
        self._restart = False
        self._row: tuple[tuple[float, ...], float] | None = None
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
        """Contact position q_e to render from (m): the model's or the latched one (refined
        with `contact_latch="refined"`); NaN before the first contact."""
        return self.model.contact_position(self.estimator.theta_tuple, self._q_e)

    @property
    def row(self) -> tuple[tuple[float, ...], float] | None:
        """(φ, y) fed to the estimator by the last `update`; None when it fed none."""
        return self._row

    def update(self, sample: JointSample) -> None:
        """Take one `/slave/state` sample; updates θ̂ only while in contact."""
        self.step(sample[0], sample[1], sample[2], sample[3])

    def step(self, stamp: float, position: float, velocity: float, force: float) -> None:
        """`update` on plain values: stamp s, q m, q̇ m/s, f̂ N (for offline loops)."""
        self._row = None
        isfinite = math.isfinite
        if not (isfinite(stamp) and isfinite(position) and isfinite(velocity)
                and isfinite(force)):
            self._rejected += 1
            return
        dt = stamp - self._stamp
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
        reversal = velocity <= 0.0 < self._velocity
        self._stamp = stamp
        self._velocity = velocity
        self._samples += 1

        state = self._state = self.detector.update(position, force)
        if not state.in_contact:
            return
        model = self.model
        if state.new_contact:
            self._new_episode(state.contact_position, velocity)
        elif self._refining and reversal and stamp - self._rows_since >= self.refine_after_s:
            self._refine_latch()
        x = position if model.estimates_contact_position else position - self._q_e
        phi = model.regressor(x, velocity, self._acceleration)
        q_s, v_s = position, velocity
        if self.force_lag_rad_s is not None:
            if self._restart:
                self._phi_f = phi
                self._surface_f = (position, velocity)
                self._settled_at = stamp + self._settling_s
            else:
                alpha = self._lag_alpha
                old = self._phi_f
                if len(phi) == 2:
                    phi = (old[0] + alpha * (phi[0] - old[0]), old[1] + alpha * (phi[1] - old[1]))
                else:
                    phi = tuple(f + alpha * (p - f) for p, f in zip(phi, old, strict=True))
                self._phi_f = phi
                if self._refine:
                    q_f, v_f = self._surface_f
                    q_s = q_f + alpha * (position - q_f)
                    v_s = v_f + alpha * (velocity - v_f)
                    self._surface_f = (q_s, v_s)
            self._restart = False
            if stamp < self._settled_at:
                return
        self._restart = False
        if abs(velocity) < self.standstill_speed_m_s:
            return
        if math.isnan(self._rows_since):
            self._rows_since = stamp
        self.estimator.update(phi, force)
        if self._refine:
            self._surface.update((q_s, v_s, 1.0), force)
        self._row = (phi, force)
        self._contact_samples += 1

    def _new_episode(self, q_c: float, v_c: float) -> None:
        """First in-contact sample: latch q_e (at the fitted surface once trusted), restart."""
        self._q_e = q_c
        if self._refine:
            self._latch = (q_c, v_c)
            if self._trusted:
                surface = self._fitted_surface()
                if surface is not None:
                    self._q_e = surface
            self._refining = True
        if self.reset_on_contact:
            self.estimator.reset(self.estimator.theta_tuple)
        self._begin_rows()

    def _refine_latch(self) -> None:
        """Move q_e to the fitted surface and restart the episode's estimation from there."""
        surface = self._fitted_surface()
        if surface is None:
            return
        self._trusted = True
        if abs(surface - self._q_e) <= _LATCH_TOLERANCE_M:
            self._refining = False
            return
        self._q_e = surface
        self.estimator.reset(self.estimator.theta_tuple)
        self._begin_rows()

    def _fitted_surface(self) -> float | None:
        """q_e* = −c/k of the surface fit, if plausible for the last crossing (module doc)."""
        k, _, c = self._surface.theta_tuple
        if not k > 0.0:
            return None
        q_e = -c / k
        q_c, v_c = self._latch
        lag = (_UNMATCHED_LAG_S if self.force_lag_rad_s is None
               else 1.0 / self.force_lag_rad_s)
        depth = q_c - q_e
        limit = 2.0 * (self.detector.threshold_n / k + abs(v_c) * lag) + 50e-6
        return q_e if 0.0 <= depth <= limit else None

    def _begin_rows(self) -> None:
        """Rows restart: filter matching from the next φ, settling, refinement timer."""
        self._restart = True
        self._rows_since = math.nan

    def predicted_force(self, sample: JointSample) -> float:
        """Rendered force F(θ̂, φ) (N) at the sample's position and velocity, unilateral.

        Uses the acceleration estimate of the last `update`; 0 before any contact.
        """
        theta = self.estimator.theta_tuple
        q_e = self.model.contact_position(theta, self._q_e)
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
            contact_position=self.model.contact_position(theta, self._q_e),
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
    contact_threshold_n: float = DEFAULT_THRESHOLD_N,
    hysteresis_n: float | None = None,
    min_samples: int = 1,
    force_lag_rad_s: float | None = None,
    reset_on_contact: bool | None = None,
    acceleration_cutoff_rad_s: float = DEFAULT_ACCELERATION_CUTOFF_RAD_S,
    settling_time_constants: float = 3.0,
    contact_latch: str = "crossing",
    refine_after_s: float = 0.02,
    model_options: Mapping[str, float] | None = None,
    directional_forgetting: bool = True,
    standstill_speed_m_s: float = 0.0,
) -> EnvironmentEstimator:
    """Build a complete estimator from names and options; bad values raise ConfigError.

    `forgetting` (λ, default 0.999) applies to rls and averaged_rls, `window` (r samples) to
    averaged_rls (default 10) and sliding_window_rls (default 500); None means the estimator's
    default. `p0` (scalar P0 diagonal) defaults to the model's `initial_covariance`.
    `force_lag_rad_s` is the RFOB bandwidth g_r for filter matching (None: off), with
    `settling_time_constants`, `contact_latch` ("crossing" or "refined"), `refine_after_s` and
    `standstill_speed_m_s` as in `EnvironmentEstimator`; `directional_forgetting` (rls and
    averaged_rls) as in `rls`.
    """
    contact_model = make_contact_model(model, **dict(model_options or {}))
    options: dict[str, object] = {
        "theta0": contact_model.initial_theta,
        "p0": contact_model.initial_covariance if p0 is None else p0,
    }
    if forgetting is not None:
        options["forgetting"] = forgetting
    if estimator != "sliding_window_rls":
        options["directional_forgetting"] = directional_forgetting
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
        contact_latch=contact_latch,
        refine_after_s=refine_after_s,
        standstill_speed_m_s=standstill_speed_m_s,
    )
