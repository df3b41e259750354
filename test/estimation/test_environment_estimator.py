"""Slave-side environment estimation on a synthetic Kelvin-Voigt contact with an RFOB-like lag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from teleop_core.errors import ConfigError
from teleop_core.estimation import (
    ContactDetector,
    EnvironmentEstimator,
    RecursiveLeastSquares,
    make_contact_model,
    make_environment_estimator,
)
from teleop_core.estimation.estimator import STANDSTILL_SPEED_M_S
from teleop_core.samples import EnvironmentEstimate, JointSample

K, B, Q_E = 3000.0, 15.0, 0.012  # N/m, N·s/m, m
G_R = 300.0  # RFOB bandwidth, rad/s
DT = 2e-4  # 5 kHz
THRESHOLD = 0.3  # N


def kelvin_voigt(seed: int, seconds: float = 3.0) -> list[JointSample]:
    """1 Hz in-out motion from 1 mm before the surface to 2 mm into it; f̂ = G_R/(s+G_R) F + noise.

    The lag is the RFOB's discretisation (y ← y + (1 − e^{−g dt})(u − y)); the position is
    quantised to the 0.5 µm encoder step, the velocity and force carry white noise.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds / DT)) * DT
    w = 2.0 * math.pi
    q = Q_E - 1e-3 + 1.5e-3 * (1.0 - np.cos(w * t))
    v = 1.5e-3 * w * np.sin(w * t)
    d = q - Q_E
    force = np.where(d > 0.0, np.maximum(K * d + B * v, 0.0), 0.0)
    alpha = 1.0 - math.exp(-G_R * DT)
    lagged = np.empty_like(force)
    y = 0.0
    for i, f in enumerate(force):
        y += alpha * (f - y)
        lagged[i] = y
    lagged += 0.03 * rng.normal(size=t.size)
    q_measured = np.round(q / 0.5e-6) * 0.5e-6
    v_measured = v + 2e-4 * rng.normal(size=t.size)
    return [
        JointSample(*row)
        for row in zip(t.tolist(), q_measured.tolist(), v_measured.tolist(), lagged.tolist(),
                       strict=True)
    ]


def episode_ends(
    est: EnvironmentEstimator, samples: list[JointSample]
) -> list[EnvironmentEstimate]:
    """The estimate at the end of every contact episode longer than 0.2 s."""
    ends = []
    start = math.nan
    for s in samples:
        was = est.in_contact
        est.update(s)
        if est.in_contact and not was:
            start = s.stamp
        if was and not est.in_contact and s.stamp - start > 0.2:
            ends.append(est.estimate(s.stamp))
    return ends


@pytest.mark.parametrize("estimator", ["rls", "averaged_rls"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_affine_model_with_filter_matching_recovers_stiffness_and_surface(
    estimator: str, seed: int
) -> None:
    est = make_environment_estimator(
        "spring_damper_affine", estimator, contact_threshold_n=THRESHOLD, force_lag_rad_s=G_R
    )
    ends = episode_ends(est, kelvin_voigt(seed))
    assert len(ends) >= 3
    for e in ends:
        assert e.model == "spring_damper_affine"
        assert abs(e.parameters["stiffness"] / K - 1.0) < 0.03
        assert abs(e.contact_position - Q_E) < 0.2e-3
        assert abs(e.parameters["damping"] / B - 1.0) < 0.2
        assert not e.in_contact
    assert est.contact_samples < est.samples


def test_without_filter_matching_the_lag_biases_the_damping_by_k_over_g() -> None:
    # f̂ ≈ F(t − 1/g_r) ≈ k δ + (b − k/g_r) δ̇: the unmatched fit finds b − k/g_r = 5 N·s/m
    matched, unmatched = (
        make_environment_estimator(
            "spring_damper_affine", contact_threshold_n=THRESHOLD, force_lag_rad_s=lag
        )
        for lag in (G_R, None)
    )
    samples = kelvin_voigt(0)
    b_matched = episode_ends(matched, samples)[-1].parameters["damping"]
    b_unmatched = episode_ends(unmatched, samples)[-1].parameters["damping"]
    assert b_matched == pytest.approx(B, rel=0.1)
    assert b_unmatched == pytest.approx(B - K / G_R, abs=1.5)


def test_latched_surface_is_deeper_by_the_threshold_and_the_lag() -> None:
    # the thesis' q_e: first sample with f̂ > threshold. At the crossing k Δ + b q̇ = f_th,
    # and the RFOB lag adds q̇/g_r: Δ ≈ (f_th − b q̇)/k + q̇/g_r
    est = make_environment_estimator(
        "spring_damper", contact_threshold_n=THRESHOLD, force_lag_rad_s=G_R
    )
    ends = episode_ends(est, kelvin_voigt(1))
    v_c = 1.5e-3 * 2.0 * math.pi * math.sin(math.acos(1.0 - 1.0 / 1.5))  # q̇ at the surface
    expected = (THRESHOLD - B * v_c) / K + v_c / G_R
    for e in ends:
        assert e.contact_position - Q_E == pytest.approx(expected, abs=0.03e-3)
        assert abs(e.parameters["stiffness"] / K - 1.0) < 0.1  # biased by the latch, see docs


def test_estimates_are_held_between_contacts() -> None:
    est = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD)
    samples = kelvin_voigt(0, seconds=1.5)
    ends = episode_ends(est, samples[:5000])  # first contact ends near t = 0.8 s
    assert len(ends) == 1
    held = est.estimate(1.0)
    for s in samples[5000:5500]:  # free motion
        est.update(s)
        assert not est.in_contact
    assert est.estimate(1.1).parameters == held.parameters
    assert est.estimator.samples == est.contact_samples


def _to_second_contact(est: EnvironmentEstimator) -> tuple[tuple[float, ...], np.ndarray]:
    """Run through the first episode; return θ̂, P before and stop at the second's first row."""
    samples = iter(kelvin_voigt(0, seconds=1.5))
    for s in samples:  # first episode, then free motion
        est.update(s)
        if s.stamp > 1.0:
            break
    theta, cov = est.estimator.theta_tuple, est.estimator.covariance
    for s in samples:
        est.update(s)
        if est.in_contact:
            return theta, cov
    raise AssertionError("no second contact")


def test_new_contact_restarts_the_covariance_from_the_last_estimate() -> None:
    est = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD)
    assert est.reset_on_contact  # latch-relative regressor
    theta, cov = _to_second_contact(est)
    p0 = make_contact_model("spring_damper").initial_covariance
    assert cov[0, 0] < 1e-3 * p0[0]  # well determined before the restart
    # first row of an episode: δ = 0, so after the restart P_kk = P0_kk and k̂ is the old one
    assert est.estimator.covariance[0, 0] == p0[0]
    assert est.estimator.theta_tuple[0] == theta[0]


def test_models_that_estimate_the_surface_keep_their_memory_across_contacts() -> None:
    est = make_environment_estimator("spring_damper_affine", contact_threshold_n=THRESHOLD)
    assert not est.reset_on_contact
    _, cov = _to_second_contact(est)
    assert np.all(np.diag(est.estimator.covariance) <= np.diag(cov) / 0.999)


def test_estimate_layout_round_trips() -> None:
    est = make_environment_estimator("spring_damper_affine", contact_threshold_n=THRESHOLD)
    for s in kelvin_voigt(2, seconds=0.5):
        est.update(s)
    e = est.estimate(0.5)
    assert e.in_contact
    assert set(e.parameters) == {"stiffness", "damping", "offset"}
    assert set(e.uncertainty) == set(e.parameters)
    assert all(math.isfinite(v) and v > 0 for v in e.uncertainty.values())
    back = EnvironmentEstimate.from_named(e.stamp, e.names(), e.values())
    assert back.parameters == pytest.approx(e.parameters)
    assert back.contact_position == pytest.approx(e.contact_position)


def test_predicted_force_reconstructs_the_true_force() -> None:
    est = make_environment_estimator(
        "spring_damper_affine", contact_threshold_n=THRESHOLD, force_lag_rad_s=G_R
    )
    assert est.predicted_force(JointSample(0.0, 1.0, 0.0, 0.0)) == 0.0  # no contact yet
    errors = []
    for s in kelvin_voigt(0):
        est.update(s)
        if s.stamp > 1.0:
            d = s.position - Q_E
            true = max(K * d + B * s.velocity, 0.0) if d > 0 else 0.0
            errors.append(est.predicted_force(s) - true)
    assert float(np.sqrt(np.mean(np.square(errors)))) < 0.02  # N, force peaks near 6 N
    assert est.predicted_force(JointSample(0.0, Q_E - 1e-3, 0.0, 0.0)) == 0.0  # unilateral


def test_acceleration_is_a_filtered_velocity_difference() -> None:
    est = make_environment_estimator("mass_spring_damper", acceleration_cutoff_rad_s=200.0)
    for i in range(2000):  # constant 3 m/s², irregular 1-3 ms periods
        t = i * 2e-3 + (1e-3 if i % 2 else 0.0)
        est.update(JointSample(t, 0.0, 3.0 * t, 0.0))
    assert est.acceleration == pytest.approx(3.0, rel=1e-6)


def test_bad_samples_are_rejected_not_raised() -> None:
    est = make_environment_estimator("spring_damper")
    est.update(JointSample(0.0, 0.0, 0.0, 0.0))
    est.update(JointSample(1e-3, math.nan, 0.0, 0.0))
    est.update(JointSample(1e-3, 0.0, math.inf, 0.0))
    est.update(JointSample(2e-3, 0.0, 0.0, 0.0))
    est.update(JointSample(2e-3, 0.0, 0.0, 0.0))  # repeated stamp
    est.update(JointSample(1e-3, 0.0, 0.0, 0.0))  # older stamp
    assert est.samples == 2
    assert est.rejected == 4


@pytest.mark.parametrize(
    ("options", "word"),
    [
        ({"model": "maxwell"}, "maxwell"),
        ({"estimator": "kalman"}, "kalman"),
        ({"window": 20}, "window"),  # rls has no window
        ({"estimator": "sliding_window_rls", "forgetting": 0.99}, "forgetting"),
        ({"forgetting": 1.5}, "forgetting"),
        ({"estimator": "averaged_rls", "window": 1}, "window"),
        ({"contact_threshold_n": 0.0}, "threshold"),
        ({"hysteresis_n": 0.5}, "hysteresis"),
        ({"force_lag_rad_s": -1.0}, "force_lag_rad_s"),
        ({"acceleration_cutoff_rad_s": math.inf}, "acceleration_cutoff_rad_s"),
        ({"settling_time_constants": -1.0}, "settling_time_constants"),
        ({"model": "hunt_crossley", "model_options": {"exponent": -1.0}}, "exponent"),
    ],
)
def test_bad_options_are_config_errors_naming_the_option(options: dict, word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        make_environment_estimator(**options)


def test_model_and_estimator_sizes_must_agree() -> None:
    with pytest.raises(ConfigError, match="parameters"):
        EnvironmentEstimator(
            make_contact_model("hardening_spring"), RecursiveLeastSquares(2), ContactDetector(0.3)
        )


def _hold_with_stiction(est: EnvironmentEstimator, seed: int) -> None:
    """Load a Kelvin–Voigt contact (k 300 N/m, b 5 N·s/m, q_e 10 mm) at 2 Hz for 1 s, then hold
    at 15 mm for 3 s while f̂ reads the true force plus a stiction residual that wanders
    within ±0.3 N, as the RFOB does at rest (docs/estimation.md)."""
    rng = np.random.default_rng(seed)
    k, b, q_e, dt = 300.0, 5.0, 0.01, 2e-4
    t = 0.0
    for i in range(5000):
        q = q_e - 2e-3 + 8e-3 * (1.0 - math.cos(4 * math.pi * i * dt)) / 2.0 + 3e-3
        v = 8e-3 * 2 * math.pi * math.sin(4 * math.pi * i * dt)
        f = max(0.0, k * (q - q_e) + b * v) if q > q_e else 0.0
        est.update(JointSample(t, q, v, f + 0.01 * rng.normal(), math.nan))
        t += dt
    residual = 0.0
    for _ in range(15000):
        residual = float(np.clip(residual + 0.01 * rng.normal(), -0.3, 0.3))
        v = 2e-4 * rng.normal()
        est.update(JointSample(t, 0.015, v, k * 5e-3 + b * v + residual, math.nan))
        t += dt


@pytest.mark.parametrize("seed", [0, 1])
def test_rows_at_standstill_are_not_fed(seed: int) -> None:
    """The hold's rows (|q̇| < 3 mm/s) carry the stiction, not the material: with the gate the
    estimate after the hold is the one before it; without it the hold pulls it away."""
    kwargs = {"contact_threshold_n": 0.2, "contact_latch": "crossing"}
    gated = make_environment_estimator("spring_damper_affine",
                                       standstill_speed_m_s=STANDSTILL_SPEED_M_S, **kwargs)
    ungated = make_environment_estimator("spring_damper_affine", **kwargs)
    _hold_with_stiction(gated, seed)
    _hold_with_stiction(ungated, seed)
    assert gated.in_contact
    assert ungated.in_contact
    kept, pulled = gated.estimate(0.0), ungated.estimate(0.0)
    assert kept.parameters["stiffness"] == pytest.approx(300.0, rel=0.01)
    assert kept.parameters["damping"] == pytest.approx(5.0, rel=0.02)
    assert kept.contact_position == pytest.approx(0.01, abs=20e-6)
    assert abs(pulled.contact_position - 0.01) > 100e-6  # the hold moved the fitted surface


def test_standstill_speed_must_be_finite_and_non_negative() -> None:
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(ConfigError, match="standstill_speed_m_s"):
            make_environment_estimator(standstill_speed_m_s=bad)
