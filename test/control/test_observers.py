"""DOB (4.5) and RFOB (4.7) against their first-order analytic responses."""

from __future__ import annotations

import math

import pytest
from teleop_core.control.acceleration import AccelerationController
from teleop_core.control.observers import (
    DisturbanceObserver,
    FirstOrderLowPass,
    FrictionModel,
    ReactionForceObserver,
    SamplePeriods,
)
from teleop_core.errors import ConfigError

MASS = 0.4
DT = 1e-4


def test_low_pass_is_exact_for_held_input() -> None:
    lp = FirstOrderLowPass(50.0, DT)
    for _ in range(200):
        lp.update(1.0)
    assert lp.y == pytest.approx(1.0 - math.exp(-50.0 * 200 * DT), rel=1e-12)


def test_dob_is_exactly_zero_on_a_nominal_discrete_plant_at_any_bandwidth() -> None:
    """Backward-Euler observers: τ̂ = LPF(F_{k-1} − A Δv/dt) vanishes when A Δv/dt = F_{k-1}."""
    dt = 1e-3
    dob = DisturbanceObserver(MASS, 1000.0, dt)
    v, applied = 0.0, 0.0
    for k in range(2000):
        assert abs(dob.update(applied, v)) < 1e-9
        applied = math.sin(0.01 * k) + 0.5
        v += applied / MASS * dt


@pytest.mark.parametrize("gap", [2, 3, 7])
def test_a_sample_gap_is_one_step_over_the_missed_periods(gap: int) -> None:
    """The device misses `gap` − 1 periods under a held 5 N: the nominal plant still reads as
    no disturbance (DOB) and no external force (RFOB); taken as one period, it reads as
    −(gap − 1)·5·g·dt/(1 + g·dt) N."""
    dt, force = 1e-3, 5.0
    dob = DisturbanceObserver(MASS, 1000.0, dt)
    rfob = ReactionForceObserver(MASS, 500.0, dt)
    naive = DisturbanceObserver(MASS, 1000.0, dt)
    v = 0.0
    for k in range(50):
        periods = gap if k == 25 else 1
        v += force / MASS * dt * periods
        assert abs(dob.update(force, v, periods)) < 1e-9
        assert abs(rfob.update(force, v, periods)) < 1e-9
        wrong = naive.update(force, v)
        if k == 25:
            assert wrong == pytest.approx(-(gap - 1) * force * 1.0 / 2.0, rel=1e-9)


def test_controllers_count_the_periods_between_device_stamps() -> None:
    periods = SamplePeriods(1e-3)
    assert [periods.since_last(t) for t in (5.0, 5.001, 5.004, 5.004, 5.0049, 5.0065)] \
        == [1, 1, 3, 1, 1, 2]


def test_dob_estimate_follows_a_step_disturbance_with_its_time_constant() -> None:
    g = 200.0
    dob = DisturbanceObserver(MASS, g, DT)
    disturbance = 1.5
    v = 0.0
    estimates = []
    for _ in range(int(0.05 / DT)):
        estimates.append(dob.update(0.0, v))
        v += -disturbance / MASS * DT  # plant: A q̈ = F − τ_dis with F = 0
    for k in (int(1 / g / DT), int(2 / g / DT), int(5 / g / DT)):
        expected = disturbance * (1.0 - math.exp(-g * k * DT))
        assert estimates[k] == pytest.approx(expected, abs=0.01 * disturbance)


def test_acceleration_control_leaves_the_integrated_estimation_error() -> None:
    """Closed loop: a step disturbance d changes the velocity by −d/(A_n g) (4.6)."""
    g, dt = 300.0, 1e-5
    ctrl = AccelerationController(DisturbanceObserver(MASS, g, dt), force_limit_n=100.0)
    v = 0.0
    disturbance = 2.0
    for _ in range(int(0.1 / dt)):
        force = ctrl.command(0.0, v)
        v += (force - disturbance) / MASS * dt
    assert v == pytest.approx(-disturbance / (MASS * g), rel=0.01)


def test_acceleration_command_is_saturated_and_can_be_tightened() -> None:
    ctrl = AccelerationController(DisturbanceObserver(MASS, 100.0, DT), force_limit_n=5.0)
    assert ctrl.command(1e6, 0.0) == 5.0
    assert ctrl.command(-1e6, 0.0, force_limit_n=2.0) == -2.0
    assert ctrl.command(-1e6, 0.0, force_limit_n=50.0) == -5.0


def test_rfob_recovers_a_known_external_force_with_friction_removed() -> None:
    g_r = 400.0
    friction = FrictionModel(coulomb_n=0.3, viscous_n_s_per_m=2.0)
    rfob = ReactionForceObserver(MASS, g_r, DT, friction)
    external = 3.0
    v = 0.05
    drive = friction.force(v) + external  # cruising: friction and contact balance the drive
    rfob.reset(v)
    out = []
    for _ in range(int(0.05 / DT)):
        out.append(rfob.update(drive, v))
        v += (drive - friction.force(v) - external) / MASS * DT
    assert out[-1] == pytest.approx(external, rel=1e-6)
    k = int(1 / g_r / DT)
    assert out[k] == pytest.approx(external * (1 - math.exp(-1)), abs=0.05 * external)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_observers_reject_bad_bandwidths(bad: float) -> None:
    with pytest.raises(ConfigError, match="cutoff"):
        DisturbanceObserver(MASS, bad, DT)
    with pytest.raises(ConfigError, match="mass"):
        ReactionForceObserver(bad, 100.0, DT)
