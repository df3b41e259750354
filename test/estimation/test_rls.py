"""Estimators for Φθ = Y (5.10-5.18): equivalences with batch least squares and robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from teleop_core.errors import ConfigError, EstimationError
from teleop_core.estimation.rls import (
    ESTIMATORS,
    AveragedRLS,
    RecursiveLeastSquares,
    SlidingWindowLS,
    make_estimator,
)

SIZES = (2, 3, 4)  # 2 and 3 run the plain-float kernels, 4 the numpy one


def _data(seed: int, n: int, rows: int, noise: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(rows, n)) * rng.uniform(0.5, 2.0, size=n)
    theta = rng.normal(scale=3.0, size=n)
    return x, x @ theta + noise * rng.normal(size=rows)


def _feed(est: object, x: np.ndarray, y: np.ndarray) -> None:
    for row, target in zip(x.tolist(), y.tolist(), strict=True):
        est.update(row, target)  # type: ignore[attr-defined]


def _lstsq(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.linalg.lstsq(x, y, rcond=None)[0]


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> bool:
    return bool(np.linalg.norm(a - b) <= rel * np.linalg.norm(b))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.sampled_from(SIZES), rows=st.integers(12, 120))
def test_rls_without_forgetting_is_batch_least_squares(seed: int, n: int, rows: int) -> None:
    x, y = _data(seed, n, rows)
    assume(np.linalg.cond(x) < 30.0)
    est = RecursiveLeastSquares(n, forgetting=1.0, p0=1e8)
    _feed(est, x, y)
    assert _close(est.theta, _lstsq(x, y), 1e-6)
    assert est.samples == rows


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from(SIZES),
    window=st.integers(8, 40),
    extra=st.integers(0, 100),
)
def test_sliding_window_is_batch_least_squares_over_the_last_rows(
    seed: int, n: int, window: int, extra: int
) -> None:
    rows = window + extra  # extra > window also exercises the exact re-summation
    x, y = _data(seed, n, rows)
    # The rows that left the window are large: downdating them must not leave a residue.
    x[: max(rows - window, 0)] *= 50.0
    assume(np.linalg.cond(x[-window:]) < 30.0)
    est = SlidingWindowLS(n, window=window, p0=1e10)
    _feed(est, x, y)
    assert _close(est.theta, _lstsq(x[-window:], y[-window:]), 1e-6)


@pytest.mark.parametrize("n", SIZES)
def test_averaged_rls_is_rls_on_the_running_means(n: int) -> None:
    x, y = _data(7, n, 300)
    window = 10
    averaged = AveragedRLS(n, window=window, forgetting=0.98)
    _feed(averaged, x, y)
    reference = RecursiveLeastSquares(n, forgetting=0.98)
    data = np.column_stack([x, y])
    for i in range(len(data)):
        mean = data[max(0, i + 1 - window): i + 1].mean(axis=0)  # (5.14), (5.15)
        reference.update(mean[:n].tolist(), float(mean[n]))
    assert _close(averaged.theta, reference.theta, 1e-9)
    assert np.allclose(averaged.covariance, reference.covariance, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_uncertainty_is_unknown_until_there_are_more_rows_than_parameters(name: str) -> None:
    est = make_estimator(name, 3)
    x, y = _data(3, 3, 3)
    _feed(est, x, y)
    assert np.all(np.isnan(est.uncertainty()))
    est.update([1.0, 2.0, 3.0], 1.0)
    assert np.all(np.isfinite(est.uncertainty()))


@pytest.mark.parametrize(
    ("name", "options"), [("rls", {"forgetting": 1.0}), ("sliding_window_rls", {"window": 400})]
)
def test_uncertainty_is_the_least_squares_standard_error(name: str, options: dict) -> None:
    n, rows = 3, 400
    x, y = _data(3, n, rows, noise=0.5)
    est = make_estimator(name, n, p0=1e10, **options)
    _feed(est, x, y)
    residual = y - x @ _lstsq(x, y)
    sigma2 = residual @ residual / (rows - n)
    expected = np.sqrt(np.diag(np.linalg.inv(x.T @ x)) * sigma2)
    assert np.allclose(est.uncertainty(), expected, rtol=1e-6)


@pytest.mark.parametrize("n", SIZES)
def test_forgetting_tracks_a_step_in_stiffness(n: int) -> None:
    rng = np.random.default_rng(11)
    theta = np.linspace(1.0, 2.0, n)
    est = RecursiveLeastSquares(n, forgetting=0.99)
    for step in range(3000):
        if step == 1000:
            theta[0] *= 3.0  # the environment gets stiffer
        phi = rng.normal(size=n)
        est.update(phi.tolist(), float(phi @ theta + 0.01 * rng.normal()))
        if step == 999:
            assert abs(est.theta[0] - 1.0) < 0.01
    # memory 1/(1-λ) = 100 samples: 2000 samples later the old value is forgotten
    assert abs(est.theta[0] - 3.0) < 0.01


def test_without_forgetting_the_step_is_averaged_not_tracked() -> None:
    rng = np.random.default_rng(11)
    est = RecursiveLeastSquares(2, forgetting=1.0)
    for step in range(2000):
        k = 1.0 if step < 1000 else 3.0
        phi = rng.normal(size=2)
        est.update(phi.tolist(), float(k * phi[0] + phi[1]))
    assert 1.5 < est.theta[0] < 2.5


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_rows_are_skipped_and_counted(name: str, n: int, bad: float) -> None:
    x, y = _data(5, n, 30)
    est = make_estimator(name, n, **({"window": 20} if name != "rls" else {}))
    _feed(est, x, y)
    before, cov = est.theta, est.covariance
    est.update([bad] + [1.0] * (n - 1), 1.0)
    est.update([1.0] * n, bad)
    assert est.rejected == 2
    assert est.samples == 30
    assert np.array_equal(est.theta, before)
    assert np.array_equal(est.covariance, cov)


@pytest.mark.parametrize("name", ["rls", "averaged_rls"])
@pytest.mark.parametrize("n", SIZES)
def test_covariance_stays_bounded_without_excitation(name: str, n: int) -> None:
    p0, lam = 100.0, 0.99
    est = make_estimator(name, n, forgetting=lam, p0=p0)
    rng = np.random.default_rng(2)
    _feed(est, rng.normal(size=(50, n)), rng.normal(size=50))
    direction = [1.0] + [0.0] * (n - 1)  # only one direction excited, then none at all
    for phi in ([direction] * 50_000, [[0.0] * n] * 50_000):
        for row in phi:
            est.update(row, 0.0)
    # without the bound tr(P) would be ~ p0 λ^-1e5 = inf; with it, tr(P0⁻¹P) ≤ n/λ
    trace = float(np.trace(est.covariance))
    assert math.isfinite(trace)
    assert trace <= n * p0 / lam * (1 + 1e-12)
    assert np.all(np.isfinite(est.theta))


def test_poorly_excited_direction_keeps_its_information_when_bounded() -> None:
    est = RecursiveLeastSquares(2, forgetting=0.9, p0=1.0)
    for _ in range(10_000):
        est.update([1.0, 0.0], 2.0)
    p = est.covariance
    assert p[0, 0] < 0.2  # the excited direction is still well determined
    assert p[1, 1] <= 2.0 / 0.9
    # while the bound holds forgetting off the recursion is plain LS, converging like 1/N
    assert est.theta[0] == pytest.approx(2.0, rel=1e-3)


@pytest.mark.parametrize("n", SIZES)
def test_directional_forgetting_discounts_information_only_along_the_row(n: int) -> None:
    """R⁺ = R − (1−λ) φφᵀ/(φᵀPφ) + φφᵀ and the standard gain K = Pφ/(λ + φᵀPφ) (module doc)."""
    lam = 0.95
    est = RecursiveLeastSquares(n, forgetting=lam, p0=1.0, covariance_limit=math.inf,
                                directional_forgetting=True)
    rng = np.random.default_rng(4)
    for _ in range(200):
        phi, y = rng.normal(size=n), float(rng.normal())
        p, theta = est.covariance, est.theta
        r = float(phi @ p @ phi)
        info = np.linalg.inv(p) - (1.0 - lam) * np.outer(phi, phi) / r + np.outer(phi, phi)
        est.update(phi.tolist(), y)
        assert np.allclose(np.linalg.inv(est.covariance), info, rtol=1e-7, atol=1e-9)
        gain = p @ phi / (lam + r)
        assert np.allclose(est.theta, theta + gain * (y - phi @ theta), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", ["rls", "averaged_rls"])
@pytest.mark.parametrize("directional", [False, True])
def test_static_hold_winds_up_exponential_forgetting_only(name: str, directional: bool) -> None:
    """A contact hold (δ constant, q̇ ≈ 0) after an excited phase, force y = kδ + bq̇ + noise.
    In the hold the force also carries a residual that follows the sign of the velocity noise
    (the RFOB's friction compensation at standstill): exponential forgetting loses what it knew
    about b and b̂ fits that residual; directional forgetting keeps b."""
    k, b, lam = 300.0, 20.0, 0.999
    est = make_estimator(name, 2, forgetting=lam, p0=(1e5, 1e3),
                         directional_forgetting=directional)
    rng = np.random.default_rng(8)
    t = np.arange(2000) * 2e-4  # 0.4 s of 2 Hz loading and unloading at 5 kHz
    for d, v in zip(5e-3 * (1.0 + np.sin(4 * np.pi * t)), 5e-3 * 4 * np.pi * np.cos(4 * np.pi * t),
                    strict=True):
        est.update([d, v], k * d + b * v + 0.01 * rng.normal())
    excited = est.covariance[1, 1]
    assert est.theta[1] == pytest.approx(b, rel=0.05)
    for _ in range(25_000):  # a 5 s hold
        v = 1e-4 * rng.normal()
        residual = 0.05 * math.tanh(v / 1e-4)
        est.update([5e-3, v], k * 5e-3 + b * v + residual + 0.01 * rng.normal())
    if directional:
        assert est.covariance[1, 1] < 2.0 * excited
        assert est.theta[1] == pytest.approx(b, rel=0.05)
    else:
        assert est.covariance[1, 1] > 100.0 * excited
        assert abs(est.theta[1] - b) > 0.25 * b


def test_directional_forgetting_must_be_a_bool() -> None:
    with pytest.raises(ConfigError, match="directional_forgetting"):
        make_estimator("rls", 2, directional_forgetting="yes")


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_reset_restores_the_prior(name: str) -> None:
    est = make_estimator(name, 2, p0=10.0, theta0=(1.0, -1.0))
    x, y = _data(1, 2, 40)
    _feed(est, x, y)
    est.reset()
    assert np.array_equal(est.theta, [1.0, -1.0])
    assert np.allclose(est.covariance, 10.0 * np.eye(2))
    est.reset((3.0, 4.0))
    assert est.theta_tuple == (3.0, 4.0)
    assert est.samples == 40  # counters are lifetime totals


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_regressor_of_the_wrong_length_is_an_estimation_error(name: str) -> None:
    est = make_estimator(name, 3)
    with pytest.raises(EstimationError, match="3"):
        est.update([1.0, 2.0], 1.0)


@pytest.mark.parametrize("forgetting", [0.0, -0.5, 1.0001, math.nan])
def test_forgetting_outside_the_unit_interval_is_rejected(forgetting: float) -> None:
    with pytest.raises(ConfigError, match="forgetting"):
        RecursiveLeastSquares(2, forgetting=forgetting)
    with pytest.raises(ConfigError, match="forgetting"):
        AveragedRLS(2, forgetting=forgetting)


@pytest.mark.parametrize("cls", [AveragedRLS, SlidingWindowLS])
def test_window_shorter_than_the_parameters_is_rejected(cls: type) -> None:
    with pytest.raises(ConfigError, match="underdetermined"):
        cls(3, window=2)
    with pytest.raises(ConfigError, match="window"):
        cls(3, window=2.5)


@pytest.mark.parametrize(
    ("options", "word"),
    [
        ({"p0": -1.0}, "p0"),
        ({"p0": (1.0, 2.0, 3.0)}, "p0"),
        ({"theta0": (1.0,)}, "theta0"),
        ({"covariance_limit": 0.0}, "covariance_limit"),
        ({"smoothing": 3}, "smoothing"),
    ],
)
def test_bad_options_are_config_errors_naming_the_option(options: dict, word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        make_estimator("rls", 2, **options)


def test_unknown_estimator_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match="averaged_rls, rls, sliding_window_rls"):
        make_estimator("kalman", 2)
    with pytest.raises(ConfigError, match="n_params"):
        make_estimator("rls", 0)
