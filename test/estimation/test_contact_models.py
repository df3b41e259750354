"""Contact models (5.7-5.9 + affine + Hunt-Crossley): regression row ≡ rendered law, unilateral."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from teleop_core.errors import ConfigError, EstimationError
from teleop_core.estimation.contact_models import (
    CONTACT_MODELS,
    ContactModel,
    make_contact_model,
)

NAMES = sorted(CONTACT_MODELS)
finite = st.floats(-1e3, 1e3, allow_nan=False)
small = st.floats(-0.02, 0.02, allow_nan=False)


def _clip(model: ContactModel, theta: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(min(max(t, lo), hi) for t, (lo, hi) in zip(theta, model.bounds, strict=True))


def _row_force(
    model: ContactModel, theta: tuple[float, ...], d: float, v: float, a: float
) -> float:
    """φᵀθ for the same state as `force(θ, δ=d, ...)`."""
    x = d + model.contact_position(theta, 0.0) if model.estimates_contact_position else d
    return float(np.dot(model.regressor(x, v, a), theta))


@pytest.mark.parametrize("name", NAMES)
def test_metadata_is_consistent(name: str) -> None:
    model = make_contact_model(name)
    n = len(model.parameter_names)
    assert model.name == name
    assert len(model.bounds) == len(model.initial_theta) == len(model.initial_covariance) == n
    assert len(model.regressor(1e-3, 0.01, 1.0)) == n
    assert all(lo < hi for lo, hi in model.bounds)
    assert all(p > 0 for p in model.initial_covariance)
    assert model.initial_theta == (0.0,) * n


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=200, deadline=None)
@given(theta=st.lists(finite, min_size=3, max_size=3), d=small, v=finite, a=finite)
def test_rendering_is_unilateral_and_clips_parameters(
    name: str, theta: list[float], d: float, v: float, a: float
) -> None:
    model = make_contact_model(name)
    th = tuple(theta[: len(model.parameter_names)])
    f = model.force(th, d, v, a)
    assert f >= 0.0
    if d <= 0.0:
        assert f == 0.0
    assert f == model.force(_clip(model, th), d, v, a)


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=200, deadline=None)
@given(
    theta=st.lists(st.floats(0.0, 1e4), min_size=3, max_size=3),
    d=st.floats(1e-6, 0.02),
    v=st.floats(-0.1, 0.1),
    a=st.floats(-10.0, 10.0),
)
def test_regression_row_and_rendered_law_are_one_definition(
    name: str, theta: list[float], d: float, v: float, a: float
) -> None:
    model = make_contact_model(name)
    th = tuple(theta[: len(model.parameter_names)])
    if model.estimates_contact_position:
        th = (th[0] + 1.0, th[1], -(th[0] + 1.0) * 0.01)  # surface at q_e = 0.01 m
    expected = _row_force(model, th, d, v, a)
    assert model.force(th, d, v, a) == pytest.approx(max(expected, 0.0), rel=1e-9, abs=1e-9)


def test_thesis_laws() -> None:
    d, v, a = 2e-3, 0.05, 3.0
    assert make_contact_model("spring_damper").force((1000.0, 20.0), d, v) == pytest.approx(
        20.0 * v + 1000.0 * d
    )  # (5.9)
    assert make_contact_model("mass_spring_damper").force((0.1, 20.0, 1000.0), d, v, a) == (
        pytest.approx(0.1 * a + 20.0 * v + 1000.0 * d)
    )  # (5.7)
    assert make_contact_model("hardening_spring").force((1000.0, 20.0, 1e8), d, v) == (
        pytest.approx(20.0 * v + 1000.0 * d + 1e8 * d**3)
    )  # (5.8)


def test_withdrawing_fast_never_pulls() -> None:
    model = make_contact_model("spring_damper")
    assert model.force((1000.0, 50.0), 1e-3, -1.0) == 0.0  # k δ + b δ̇ = 1 - 50 < 0


def test_affine_model_reports_the_surface_and_renders_from_it() -> None:
    model = make_contact_model("spring_damper_affine")
    k, q_e = 2000.0, 0.0123
    theta = (k, 10.0, -k * q_e)
    assert model.contact_position(theta, latched=0.02) == pytest.approx(q_e)
    assert model.regressor(0.015, 0.1, 5.0) == (0.015, 0.1, 1.0)  # absolute position
    assert model.force(theta, 0.015 - q_e, 0.0) == pytest.approx(
        float(np.dot(model.regressor(0.015, 0.0, 0.0), theta))
    )
    assert model.contact_position((0.0, 10.0, 5.0), latched=0.02) == 0.02
    assert model.contact_position((-1.0, 10.0, 5.0), latched=0.02) == 0.02


def test_hunt_crossley_exponent_is_an_option() -> None:
    model = make_contact_model("hunt_crossley", exponent=2.0)
    assert model.force((1e6, 10.0), 1e-3, 0.0) == pytest.approx(1e6 * 1e-6)
    assert model.force((1e6, 10.0), 1e-3, 0.2) == pytest.approx(1e-6 * (1e6 + 10.0 * 0.2))
    assert model.regressor(-1e-3, 0.2, 0.0) == (0.0, 0.0)
    default = make_contact_model("hunt_crossley")
    assert default.regressor(1e-2, 0.5, 0.0) == pytest.approx((1e-3, 0.5e-3))


@pytest.mark.parametrize("name", NAMES)
def test_parameters_round_trip(name: str) -> None:
    model = make_contact_model(name)
    theta = tuple(float(i + 1) for i in range(len(model.parameter_names)))
    named = model.parameters(theta)
    assert list(named) == list(model.parameter_names)
    assert model.theta_from(named) == theta
    with pytest.raises(EstimationError, match=model.parameter_names[0]):
        model.theta_from({})
    with pytest.raises(EstimationError, match="entries"):
        model.parameters((*theta, 1.0))


def test_unknown_model_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=", ".join(NAMES)):
        make_contact_model("maxwell")


@pytest.mark.parametrize(
    ("name", "options"),
    [("spring_damper", {"exponent": 1.5}), ("hunt_crossley", {"exponent": 0.0}),
     ("hunt_crossley", {"exponent": math.inf}), ("hunt_crossley", {"n": 1.5})],
)
def test_bad_model_options(name: str, options: dict) -> None:
    with pytest.raises(ConfigError):
        make_contact_model(name, **options)
