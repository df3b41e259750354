"""Drive units <-> SI (teleop_hardware.scaling)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from teleop_core.errors import ConfigError
from teleop_hardware.scaling import INT16_MAX, DriveScaling


def test_lm2070_defaults() -> None:
    s = DriveScaling()
    assert s.encoder_resolution_m == 0.5e-6
    assert s.rated_force_n == 3.6
    assert s.force_limit_n == 11.64
    # 11.64 N / 3.6 N = 3.2333 -> 3233 per mille, rounded down so the drive never exceeds it
    assert s.max_torque_permille == 3233
    assert s.rated_torque_mn == 3600


def test_position_and_velocity() -> None:
    s = DriveScaling()
    assert s.counts_to_m(2000) == pytest.approx(1e-3)
    assert s.m_to_counts(1e-3) == 2000
    assert s.m_to_counts(-0.25e-6 - 1e-12) == -1  # nearest count
    assert s.velocity_to_m_s(-1500) == pytest.approx(-1.5e-3)
    assert s.m_s_to_velocity(0.0125) == 12500


def test_torque_per_mille_of_rated() -> None:
    s = DriveScaling()
    assert s.permille_to_n(1000) == pytest.approx(3.6)
    assert s.n_to_permille(1.8) == 500
    assert s.n_to_permille(-0.0036) == -1
    # saturation at the force limit, both signs
    assert s.n_to_permille(100.0) == 3233
    assert s.n_to_permille(-100.0) == -3233


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_force_never_becomes_a_torque(bad: float) -> None:
    with pytest.raises(ConfigError, match="not finite"):
        DriveScaling().n_to_permille(bad)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("encoder_resolution_m", 0.0),
        ("velocity_unit_m_s", -1e-6),
        ("rated_force_n", math.nan),
        ("force_limit_n", math.inf),
    ],
)
def test_invalid_factors_are_rejected(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=field):
        DriveScaling(**{field: value})


def test_force_limit_must_fit_int16() -> None:
    with pytest.raises(ConfigError, match="per mille"):
        DriveScaling(rated_force_n=0.001, force_limit_n=40.0)
    assert DriveScaling(rated_force_n=1.0, force_limit_n=INT16_MAX / 1000).max_torque_permille == (
        INT16_MAX
    )


def test_position_out_of_int32_is_rejected() -> None:
    with pytest.raises(ConfigError, match="INTEGER32"):
        DriveScaling().m_to_counts(2000.0)


@given(st.integers(min_value=-(2**31), max_value=2**31 - 1))
def test_counts_round_trip(counts: int) -> None:
    s = DriveScaling()
    assert s.m_to_counts(s.counts_to_m(counts)) == counts


@given(st.floats(min_value=-11.64, max_value=11.64))
def test_torque_quantisation_is_half_a_per_mille(force: float) -> None:
    s = DriveScaling()
    assert abs(s.permille_to_n(s.n_to_permille(force)) - force) <= 0.5 * 3.6e-3 + 1e-12
