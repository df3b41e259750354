"""Local rendering of the estimate: unilateral, bounded, and passive under any estimate sequence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from teleop_core.samples import EnvironmentEstimate
from teleop_master.rendering import EstimatedEnvironment, RenderingConfig

DT = 1e-3


def _estimate(k: float, b: float, q_e: float, t: float = 0.0) -> EnvironmentEstimate:
    return EnvironmentEstimate(t, "spring_damper", {"stiffness": k, "damping": b}, q_e, True)


def test_nothing_is_rendered_before_an_estimate_and_never_a_pull() -> None:
    env = EstimatedEnvironment(RenderingConfig())
    assert env.force(0.02, 0.1, 0.0) == 0.0
    env.update(_estimate(1000.0, 50.0, 0.01), 0.0)
    forces = [env.force(0.01 + 0.005 * math.sin(k * DT * 20), -0.3, k * DT) for k in range(500)]
    assert min(forces) >= 0.0
    assert env.force(0.005, 0.0, 0.6) == 0.0  # outside the surface


def test_operator_never_gets_back_more_than_it_put_in() -> None:
    """Adversarial estimates (random k, b, q_e every 10 ms) while the operator presses in and out:
    the work done on the rendered environment, ∫ f dq, never drops below −tank_initial."""
    rng = np.random.default_rng(3)
    config = RenderingConfig()
    env = EstimatedEnvironment(config)
    work, lowest, f_last, q_last = 0.0, 0.0, 0.0, 0.0
    for k in range(20_000):
        t = k * DT
        if k % 10 == 0:
            env.update(_estimate(rng.uniform(0, 5000), rng.uniform(-20, 50),
                                 rng.uniform(0.005, 0.012), t), t)
        q = 0.01 + 0.006 * math.sin(2 * math.pi * 0.7 * t) + 0.002 * math.sin(2 * math.pi * 3.1 * t)
        v = (0.006 * 2 * math.pi * 0.7 * math.cos(2 * math.pi * 0.7 * t)
             + 0.002 * 2 * math.pi * 3.1 * math.cos(2 * math.pi * 3.1 * t))
        f = env.force(q, v, t)
        if k:
            work += 0.5 * (f + f_last) * (q - q_last)
        lowest = min(lowest, work)
        f_last, q_last = f, q
        assert 0.0 <= env.tank_j <= config.tank_max_j
    assert lowest >= -config.tank_initial_j - 1e-9
    assert env.deferred_updates > 0  # the tank did have to refuse steps


def test_a_stiffer_estimate_in_mid_contact_does_not_make_the_force_jump() -> None:
    env = EstimatedEnvironment(RenderingConfig())
    env.update(_estimate(1000.0, 0.0, 0.010), 0.0)
    for k in range(300):  # press in slowly to 5 mm penetration, then hold
        f_before = env.force(0.005 + min(k, 200) * 5e-5, 0.0, k * DT)
    assert f_before == pytest.approx(5.0, rel=1e-2)  # θ still approaching k (50 ms smoothing)
    tank = env.tank_j
    env.update(_estimate(5000.0, 0.0, 0.010), 0.3)
    steps = [env.force(0.015, 0.0, 0.3 + k * DT) for k in range(1, 300)]
    # Stiffening by Δk at δ stores ½Δk δ² more, which the tank must pay: Δf = Δk δ ≤ 2 tank/δ.
    assert tank < 0.01
    assert max(steps) <= f_before + 2.0 * tank / 0.005 + 1e-9
    assert max(steps) < 0.5 * 5000.0 * 0.005
    for k in range(300):  # leave the contact: the new stiffness applies from the next one
        env.force(0.005, -0.01, 0.6 + k * DT)
    assert env.force(0.011, 0.0, 0.95) == pytest.approx(5.0, rel=1e-2)


def test_malformed_and_wound_up_estimates() -> None:
    env = EstimatedEnvironment(RenderingConfig())
    env.update(EnvironmentEstimate(0.0, "hunt_crossley", {"stiffness": 1.0, "damping": 1.0},
                                   0.01, True), 0.0)
    env.update(_estimate(math.nan, 1.0, 0.01), 0.0)
    env.update(EnvironmentEstimate(0.0, "spring_damper", {"stiffness": 1.0}, 0.01, True), 0.0)
    assert env.rejected == 3
    assert env.force(0.02, 0.0, 0.0) == 0.0
    env.update(_estimate(1000.0, 1e6, 0.01), 0.0)  # damping wound up to 1e6 N·s/m
    for k in range(1, 400):
        f = env.force(0.0101, 0.05, k * DT)
    limit = RenderingConfig().parameter_limits["damping"]
    assert env.theta[1] <= limit
    assert f <= 1000.0 * 0.0001 + limit * 0.05 + 1e-9
