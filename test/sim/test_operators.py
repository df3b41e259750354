"""References, force profiles and operator loads acting on the master."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from teleop_core.device import LM2070
from teleop_core.errors import ConfigError
from teleop_sim.operators import (
    ForceOperator,
    Hold,
    ImpedanceOperator,
    PiecewiseLinear,
    RandomReference,
    Reference,
    RepeatedSteps,
    Sinusoid,
    StepForce,
    Steps,
)
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice


def references() -> list[Reference]:
    return [
        Hold(0.01),
        Sinusoid(0.035, 1.5, offset=0.002, phase=0.4),
        Steps([(0.1, 0.01), (0.13, -0.02), (0.5, 0.0)], rise_time=0.05),  # overlapping
        RandomReference(0.02, 3.0, 2.0, np.random.default_rng(1), offset=0.005),
    ]


@pytest.mark.parametrize("ref", references(), ids=lambda r: type(r).__name__)
def test_velocity_is_the_derivative_of_position(ref: Reference) -> None:
    h = 1e-7
    for t in np.linspace(0.0, 1.0, 401) + 1.234e-4:  # off the Steps' breakpoints
        numeric = (ref.position(t + h) - ref.position(t - h)) / (2 * h)
        assert ref.velocity(t) == pytest.approx(numeric, rel=1e-5, abs=1e-6)


def test_sinusoid_values() -> None:
    s = Sinusoid(0.035, 2.0, offset=0.01)
    assert s.position(0.125) == pytest.approx(0.045)  # quarter period
    assert s.velocity(0.0) == pytest.approx(0.035 * 2 * math.pi * 2.0)


def test_steps_reach_each_level_after_the_rise_time() -> None:
    rise = 0.02
    s = Steps([(1.0, 0.01), (2.0, -0.005)], rise_time=rise, initial=0.002)
    assert s.position(0.99) == 0.002
    assert s.position(1.0 + rise / 2) == pytest.approx((0.002 + 0.01) / 2)
    assert s.position(1.0 + rise) == pytest.approx(0.01)
    assert s.position(1.5) == pytest.approx(0.01)
    assert s.position(9.0) == pytest.approx(-0.005)
    assert s.velocity(1.5) == 0.0
    assert s.velocity(1.0) == pytest.approx(0.0, abs=1e-12)
    peak = math.pi * 0.008 / (2 * rise)
    assert s.velocity(1.0 + rise / 2) == pytest.approx(peak)
    grid = np.linspace(0.9, 2.1, 5001)
    assert max(abs(s.velocity(t)) for t in grid) <= math.pi * 0.015 / (2 * rise) + 1e-12


def test_random_reference_is_reproducible_bounded_and_smooth() -> None:
    def make(seed: int) -> RandomReference:
        return RandomReference(0.02, 2.0, 5.0, np.random.default_rng(seed), offset=0.01)

    a, b, c = make(7), make(7), make(8)
    grid = np.linspace(0.0, 5.0, 20001)
    ra = np.array([a.position(t) for t in grid])
    assert np.array_equal(ra, [b.position(t) for t in grid])
    assert not np.array_equal(ra, [c.position(t) for t in grid])
    peak = np.max(np.abs(ra - 0.01))
    assert 0.99 * 0.02 <= peak <= 0.02 * 1.001
    # band-limited: |ṙ| ≤ 2π·bandwidth·Σa, and the components' frequencies are in band
    va = np.array([a.velocity(t) for t in grid])
    assert np.max(np.abs(va)) <= 2 * math.pi * 2.0 * 8 * 0.02


def test_hold() -> None:
    assert Hold(0.3).position(12.0) == 0.3
    assert Hold(0.3).velocity(12.0) == 0.0


def test_force_profiles() -> None:
    step = StepForce(5.0, start=1.0)
    assert step.force(0.999) == 0.0
    assert step.force(1.0) == 5.0
    pulses = RepeatedSteps(11.64, period=2.0, duty=0.25, start=1.0)
    assert [pulses.force(t) for t in (0.5, 1.0, 1.49, 1.5, 2.9, 3.0, 3.4)] == [
        0.0, 11.64, 11.64, 0.0, 0.0, 11.64, 11.64,
    ]
    pw = PiecewiseLinear([(0.0, 0.0), (1.0, 4.0), (3.0, -2.0)])
    assert [pw.force(t) for t in (-1.0, 0.5, 1.0, 2.0, 3.0, 10.0)] == pytest.approx(
        [0.0, 2.0, 4.0, 1.0, -2.0, -2.0]
    )


@pytest.mark.parametrize(
    "build",
    [
        lambda: Sinusoid(-0.01, 1.0),
        lambda: Sinusoid(0.01, math.nan),
        lambda: Steps([]),
        lambda: Steps([(1.0, 0.0), (1.0, 0.01)]),
        lambda: Steps([(1.0, 0.0)], rise_time=0.0),
        lambda: RandomReference(0.01, 0.1, 5.0, np.random.default_rng(0)),
        lambda: RandomReference(0.01, 1.0, 5.0, np.random.default_rng(0), components=0),
        lambda: RepeatedSteps(1.0, period=0.0, duty=0.5),
        lambda: RepeatedSteps(1.0, period=1.0, duty=1.5),
        lambda: PiecewiseLinear([]),
        lambda: PiecewiseLinear([(1.0, 0.0), (0.0, 1.0)]),
        lambda: StepForce(math.inf, 0.0),
        lambda: ImpedanceOperator(Hold(0.0), stiffness=-1.0),
        lambda: ImpedanceOperator(Hold(0.0), max_force=0.0),
    ],
)
def test_bad_arguments_raise(build: object) -> None:
    assert callable(build)
    with pytest.raises(ConfigError):
        build()


def test_force_operator_sign() -> None:
    op = ForceOperator(StepForce(3.0, 0.0))
    assert op.force(1.0, 0.02, -0.1) == -3.0  # hand pushes toward +q: f_m = −F_hand


def test_impedance_operator_formula_and_saturation() -> None:
    ref = Sinusoid(0.01, 1.0)
    op = ImpedanceOperator(ref, stiffness=400.0, damping=20.0, max_force=20.0)
    t, q, v = 0.1, 0.003, 0.02
    hand = 400.0 * (ref.position(t) - q) + 20.0 * (ref.velocity(t) - v)
    assert op.hand_force(t, q, v) == pytest.approx(hand)
    assert op.force(t, q, v) == pytest.approx(-hand)
    assert op.force(0.0, -0.2, 0.0) == -20.0
    assert op.force(0.0, 0.2, 0.0) == 20.0
    unbounded = ImpedanceOperator(Hold(0.0), max_force=math.inf)
    assert unbounded.force(0.0, -0.2, 0.0) == pytest.approx(-80.0)


def device(load: ImpedanceOperator | ForceOperator, **changes: float) -> SimulatedDevice:
    params = dataclasses.replace(LM2070, **changes)
    m = LinearMotor(params, rng=np.random.default_rng(0), force_noise_n=0.0)
    return SimulatedDevice(m, load)


def test_impedance_operator_steady_state_against_a_constant_command() -> None:
    k, r, cmd = 400.0, 0.01, 2.0
    dev = device(ImpedanceOperator(Hold(r), stiffness=k, damping=20.0), coulomb_friction_n=0.0)
    reading = dev.advance(cmd, 1.0)  # ζ ≈ 0.87, ω = 32 rad/s: settled after 1 s
    assert reading.true_position_m == pytest.approx(r + cmd / k, abs=1e-7)
    assert reading.external_force_n == pytest.approx(cmd, abs=1e-4)  # f_m = −F_hand = u
    assert reading.sample.position == pytest.approx(r + cmd / k, abs=LM2070.encoder_resolution_m)


def test_impedance_operator_with_friction_stops_within_the_band() -> None:
    k, r = 400.0, 0.01
    dev = device(ImpedanceOperator(Hold(r), stiffness=k, damping=20.0))
    reading = dev.advance(0.0, 1.0)
    assert reading.true_velocity_m_s == 0.0
    assert abs(reading.true_position_m - r) <= LM2070.coulomb_friction_n / k


def test_force_operator_accelerates_the_master_toward_plus_q() -> None:
    force = 1.0
    dev = device(
        ForceOperator(StepForce(force, 0.0)), coulomb_friction_n=0.0, viscous_friction_n_s_per_m=0.0
    )
    reading = dev.advance(0.0, 0.1)
    a = force / LM2070.mass_kg
    assert reading.true_velocity_m_s == pytest.approx(a * 0.1, rel=1e-9)
    assert reading.external_force_n == -force
