"""LinearMotor and SimulatedDevice against analytic results (thesis 4.1–4.4)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_sim.environments import FreeSpace, KelvinVoigt
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice

RATE = 5000.0
H = 1.0 / RATE


def motor(params: DeviceParameters = LM2070, seed: int = 0, **kw: float) -> LinearMotor:
    kw.setdefault("force_noise_n", 0.0)
    return LinearMotor(params, rate_hz=RATE, rng=np.random.default_rng(seed), **kw)


def frictionless(**changes: float) -> DeviceParameters:
    return dataclasses.replace(
        LM2070, coulomb_friction_n=0.0, viscous_friction_n_s_per_m=0.0, **changes
    )


def run(m: LinearMotor, force: float, steps: int, external: float = 0.0) -> None:
    for _ in range(steps):
        m.step(force, external)


def test_constant_force_follows_parabola_minus_coulomb() -> None:
    params = dataclasses.replace(LM2070, viscous_friction_n_s_per_m=0.0)
    m = motor(params)
    force, n = 1.0, 1000
    run(m, force, n)
    a = (force - params.coulomb_friction_n) / params.mass_kg
    t = n * H
    assert m.time_s == pytest.approx(t, rel=1e-12)
    assert m.velocity_m_s == pytest.approx(a * t, rel=1e-12)
    # semi-implicit Euler: q_n = a h² n(n+1)/2 = a t²/2 + a h t/2
    assert m.position_m == pytest.approx(a * H * H * n * (n + 1) / 2, rel=1e-12)
    assert abs(m.position_m - a * t * t / 2) <= a * H * t


def test_external_force_opposes_motion_in_design_sign() -> None:
    m = motor(frictionless())
    run(m, 0.0, 500, external=2.0)  # the device pushes on its load with 2 N: load pushes back
    assert m.velocity_m_s == pytest.approx(-2.0 / LM2070.mass_kg * 500 * H, rel=1e-12)


def test_viscous_decay_rate_is_b_over_a() -> None:
    params = dataclasses.replace(LM2070, coulomb_friction_n=0.0)
    m = motor(params, initial_position_m=-0.04)
    run(m, 5.0, 200)
    v0 = m.velocity_m_s
    n = 1000
    run(m, 0.0, n)
    rate = math.log(v0 / m.velocity_m_s) / (n * H)
    assert rate == pytest.approx(params.viscous_friction_n_s_per_m / params.mass_kg, rel=1e-3)


@pytest.mark.parametrize("force", [0.3, -0.3, 0.0])
def test_force_below_coulomb_does_not_move_it(force: float) -> None:
    m = motor()
    run(m, force, 2000)
    assert m.position_m == 0.0
    assert m.velocity_m_s == 0.0
    assert m.measure().velocity == 0.0


def test_force_below_coulomb_with_ripple_does_not_move_it() -> None:
    m = motor(force_noise_n=0.02)
    run(m, LM2070.coulomb_friction_n - 6 * 0.02, 20000)
    assert m.position_m == 0.0


def test_force_above_coulomb_breaks_away() -> None:
    m = motor()
    run(m, LM2070.coulomb_friction_n + 0.05, 10)
    assert m.velocity_m_s > 0.0


def test_coasting_stops_and_stays_stopped_without_sign_flips() -> None:
    m = motor()
    run(m, 3.0, 200)
    velocities = []
    for _ in range(5000):
        m.step(0.0, 0.0)
        velocities.append(m.velocity_m_s)
    v = np.array(velocities)
    assert np.all(v >= 0.0)
    stop = int(np.argmax(v == 0.0))
    assert stop > 0
    assert np.all(v[stop:] == 0.0)


def test_spring_with_friction_settles_inside_the_friction_band() -> None:
    k, push = 2000.0, 4.0
    env = KelvinVoigt(stiffness=k, damping=0.0, contact_position=0.0)
    m = motor()
    velocities = []
    for _ in range(20000):
        m.step(push, env.force(m.time_s, m.position_m, m.velocity_m_s))
        velocities.append(m.velocity_m_s)
    v = np.array(velocities)
    assert np.all(v[-10000:] == 0.0)
    # Coulomb friction removes 2 F_c/k of amplitude per half cycle: from push/k that is
    # at most push/(2 F_c) reversals, then it sticks for good
    flips = np.count_nonzero(np.diff(np.sign(v[v != 0.0])))
    assert 1 <= flips <= push / (2 * LM2070.coulomb_friction_n)
    assert abs(k * m.position_m - push) <= LM2070.coulomb_friction_n


def test_without_coulomb_friction_reversals_do_not_stick() -> None:
    # F_c = 0: the integrator must be plain semi-implicit Euler (viscous implicit) through
    # every velocity reversal, with no artificial stop
    params = dataclasses.replace(LM2070, coulomb_friction_n=0.0)
    k, push, a_mass, b = 2000.0, 4.0, params.mass_kg, params.viscous_friction_n_s_per_m
    m = motor(params)
    q = v = 0.0
    reversals = 0
    for _ in range(2000):
        spring = k * q if q > 0.0 else 0.0
        m.step(push, spring)
        v_next = (v + H * (push - spring) / a_mass) / (1.0 + H * b / a_mass)
        reversals += v_next * v < 0.0
        v = v_next
        q += H * v
        assert m.velocity_m_s == pytest.approx(v, rel=1e-9, abs=1e-15)
        assert m.position_m == pytest.approx(q, rel=1e-9, abs=1e-15)
    assert reversals >= 8


@pytest.mark.parametrize("command", [100.0, -100.0, 1e9, -1e9])
def test_saturation_clamps_the_applied_force(command: float) -> None:
    limit = math.copysign(LM2070.force_limit_n, command)
    m, ref = motor(), motor()
    m.step(command, 0.0)
    ref.step(limit, 0.0)
    assert m.applied_force_n == limit
    assert m.measure().effort == limit
    assert m.velocity_m_s == ref.velocity_m_s


def test_end_stops_clamp_position_and_zero_velocity() -> None:
    m = motor(frictionless())
    run(m, 11.0, 3000)
    assert m.position_m == LM2070.position_max_m
    assert m.velocity_m_s == 0.0
    run(m, -11.0, 5000)
    assert m.position_m == LM2070.position_min_m


def test_position_is_floored_to_half_micron_counts() -> None:
    res = LM2070.encoder_resolution_m
    m = motor(position_noise_m=0.0)
    for _ in range(3000):
        m.step(0.5, 0.0)
        sample = m.measure()
        counts = sample.position / res
        assert counts == pytest.approx(round(counts), abs=1e-6)
        assert sample.position <= m.position_m + 1e-15
        assert m.position_m - sample.position < res
    assert m.position_m > 100 * res


def test_velocity_estimate_converges_to_constant_velocity() -> None:
    m = motor(frictionless())
    run(m, 2.0, 100)  # accelerate, then coast at constant velocity
    v_true = m.velocity_m_s
    estimates = []
    for _ in range(2000):
        m.step(0.0, 0.0)
        estimates.append(m.measure().velocity)
    assert m.velocity_m_s == v_true
    settled = np.array(estimates[50:])  # 50 steps = 10 ms = 20 filter time constants
    assert np.mean(settled) == pytest.approx(v_true, rel=1e-3)
    assert np.max(np.abs(settled - v_true)) < LM2070.encoder_resolution_m / H


@pytest.mark.parametrize("g", [500.0, 2000.0])
def test_velocity_filter_is_the_exact_first_order_lag(g: float) -> None:
    # a velocity step v1 after one step, no friction, negligible quantisation:
    # the pseudo-derivative must give v̂_n = v1 (1 − e^{−g n h}) exactly
    m = motor(frictionless(encoder_resolution_m=1e-13), velocity_filter_rad_s=g)
    m.step(2.0, 0.0)
    v1 = m.velocity_m_s
    for n in range(2, 30):
        m.step(0.0, 0.0)
        assert m.measure().velocity == pytest.approx(v1 * (1.0 - math.exp(-g * n * H)), rel=1e-5)


def test_frictionless_spring_oscillates_with_the_analytic_period_and_no_decay() -> None:
    k, push = 2000.0, 4.0
    env = KelvinVoigt(stiffness=k, damping=0.0, contact_position=0.0)
    m = motor(frictionless())
    peaks, times, previous = [], [], 0.0
    for _ in range(int(2.0 * RATE)):
        m.step(push, env.force(m.time_s, m.position_m, m.velocity_m_s))
        if previous > 0.0 >= m.velocity_m_s:
            peaks.append(m.position_m)
            times.append(m.time_s)
        previous = m.velocity_m_s
    period = 2 * math.pi * math.sqrt(LM2070.mass_kg / k)
    assert np.mean(np.diff(times)) == pytest.approx(period, rel=5e-3)
    assert len(peaks) >= 20
    assert peaks[-1] == pytest.approx(2 * push / k, rel=2e-3)  # symplectic: amplitude kept


def test_measure_reports_stamp_and_effort() -> None:
    m = motor()
    run(m, 1.5, 7)
    s = m.measure()
    assert s.stamp == pytest.approx(7 * H)
    assert s.effort == 1.5
    assert s.is_finite()


def test_same_seed_reproduces_noisy_run_and_other_seed_does_not() -> None:
    def trace(seed: int) -> list[tuple[float, float]]:
        m = motor(seed=seed, force_noise_n=0.05, position_noise_m=1e-6)
        out = []
        for k in range(6000):  # crosses a noise block boundary
            m.step(0.5 * math.sin(k * H * 20.0), 0.0)
            s = m.measure()
            out.append((s.position, s.velocity))
        return out

    assert trace(3) == trace(3)
    assert trace(3) != trace(4)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rate_hz": 0.0},
        {"rate_hz": math.nan},
        {"force_noise_n": -0.1},
        {"position_noise_m": math.inf},
        {"velocity_filter_rad_s": 0.0},
        {"initial_position_m": 0.2},
    ],
)
def test_bad_constructor_arguments_raise(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ConfigError):
        LinearMotor(rng=np.random.default_rng(0), **kwargs)


def test_bad_parameters_raise() -> None:
    with pytest.raises(ConfigError, match="mass_kg"):
        LinearMotor(dataclasses.replace(LM2070, mass_kg=0.0), rng=np.random.default_rng(0))
    with pytest.raises(ConfigError, match="travel"):
        LinearMotor(
            dataclasses.replace(LM2070, position_min_m=0.1), rng=np.random.default_rng(0)
        )


def test_non_finite_step_inputs_raise() -> None:
    m = motor()
    with pytest.raises(ConfigError):
        m.step(math.nan, 0.0)
    with pytest.raises(ConfigError):
        m.step(0.0, math.inf)
    assert m.time_s == 0.0


# --- SimulatedDevice -----------------------------------------------------------------------


def test_advance_holds_the_command_and_matches_manual_stepping() -> None:
    env = KelvinVoigt(stiffness=3000.0, damping=5.0, contact_position=0.002)
    dev = SimulatedDevice(motor(force_noise_n=0.02), env)
    ref = motor(force_noise_n=0.02)
    for k in range(40):
        cmd = 3.0 + math.sin(0.3 * k)
        reading = dev.advance(cmd, 0.001)
        for _ in range(5):
            ref.step(cmd, env.force(ref.time_s, ref.position_m, ref.velocity_m_s))
    assert reading.sample == ref.measure()
    assert reading.true_position_m == ref.position_m
    assert reading.true_velocity_m_s == ref.velocity_m_s
    assert reading.external_force_n == env.force(ref.time_s, ref.position_m, ref.velocity_m_s)
    assert reading.external_force_n > 0.0
    assert reading.sample.stamp == pytest.approx(0.04)


def test_advance_rounds_the_number_of_steps_and_read_does_not_step() -> None:
    dev = SimulatedDevice(motor(), FreeSpace())
    dev.advance(1.0, 0.00029)  # 1.45 steps -> 1
    assert dev.read().sample.stamp == pytest.approx(H)
    dev.advance(1.0, 0.0)
    assert dev.read().sample.stamp == pytest.approx(H)
    assert dev.read() == dev.read()


@pytest.mark.parametrize("command", [math.nan, math.inf, -math.inf])
def test_non_finite_command_never_reaches_the_integrator(command: float) -> None:
    dev = SimulatedDevice(motor(), FreeSpace())
    with pytest.raises(ConfigError, match="command"):
        dev.advance(command, 0.01)
    assert dev.motor.time_s == 0.0


@pytest.mark.parametrize("duration", [-0.001, math.nan, math.inf])
def test_bad_duration_raises(duration: float) -> None:
    dev = SimulatedDevice(motor(), FreeSpace())
    with pytest.raises(ConfigError, match="duration"):
        dev.advance(0.0, duration)
