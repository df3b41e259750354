"""Ground-truth environments: contact formulae, unilaterality, schedules, material presets."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from teleop_core.device import LM2070
from teleop_core.errors import ConfigError
from teleop_sim.environments import (
    MATERIALS,
    FreeSpace,
    HuntCrossley,
    KelvinVoigt,
    ScheduledEnvironment,
    material,
)

positions = st.floats(-0.05, 0.05)
velocities = st.floats(-2.0, 2.0)


def test_kelvin_voigt_formula() -> None:
    env = KelvinVoigt(stiffness=5000.0, damping=12.0, contact_position=0.01)
    assert env.force(0.0, 0.012, 0.0) == pytest.approx(5000.0 * 0.002)
    assert env.force(0.0, 0.012, 0.1) == pytest.approx(5000.0 * 0.002 + 12.0 * 0.1)
    assert env.force(0.0, 0.012, -1.0) == 0.0  # withdrawing faster than it recovers: no pull
    assert env.force(0.0, 0.0099, 1.0) == 0.0  # not touching
    # Kelvin–Voigt jumps at first touch by b·δ̇
    assert env.force(0.0, 0.01 + 1e-12, 0.2) == pytest.approx(12.0 * 0.2, rel=1e-6)


def test_hunt_crossley_formula_and_smooth_touch() -> None:
    k, n, lam, qe = 1500.0, 1.4, 800.0, -0.002
    env = HuntCrossley(stiffness=k, exponent=n, damping=lam, contact_position=qe)
    d = 0.015
    assert env.force(0.0, qe + d, 0.0) == pytest.approx(k * d**n)
    assert env.force(0.0, qe + d, 0.3) == pytest.approx(k * d**n + lam * d**n * 0.3)
    assert env.force(0.0, qe + d, -5.0) == 0.0
    assert env.force(0.0, qe - 1e-6, 0.3) == 0.0
    assert env.force(0.0, qe + 1e-9, 0.3) < 1e-9  # no impact jump


@given(positions, velocities, st.sampled_from(sorted(MATERIALS)), st.floats(-0.02, 0.02))
def test_every_material_is_unilateral(q: float, v: float, name: str, qe: float) -> None:
    f = material(name, qe).force(0.0, q, v)
    assert f >= 0.0
    assert math.isfinite(f)
    if q <= qe:
        assert f == 0.0


@given(positions, velocities, st.floats(0.0, 10.0))
def test_free_space_is_zero(q: float, v: float, t: float) -> None:
    assert FreeSpace().force(t, q, v) == 0.0


def test_schedule_switches_at_start_times() -> None:
    soft = KelvinVoigt(1000.0, 0.0, 0.0)
    hard = KelvinVoigt(20000.0, 0.0, 0.0)
    env = ScheduledEnvironment([(1.0, FreeSpace()), (3.0, soft), (6.0, hard)])
    q = 0.001
    assert env.force(0.5, q, 0.0) == 0.0  # before the first segment: free space
    assert env.force(2.999, q, 0.0) == 0.0
    assert env.force(3.0, q, 0.0) == pytest.approx(1.0)
    assert env.force(5.999, q, 0.0) == pytest.approx(1.0)
    assert env.force(6.0, q, 0.0) == pytest.approx(20.0)
    assert env.force(100.0, q, 0.0) == pytest.approx(20.0)
    assert env.force(1.0, q, 0.0) == 0.0


@pytest.mark.parametrize(
    "segments",
    [[], [(0.0, FreeSpace()), (0.0, FreeSpace())], [(1.0, FreeSpace()), (0.5, FreeSpace())],
     [(math.nan, FreeSpace())]],
)
def test_bad_schedule_raises(segments: list[tuple[float, FreeSpace]]) -> None:
    with pytest.raises(ConfigError):
        ScheduledEnvironment(segments)


def test_presets_exist_and_build_their_model() -> None:
    thesis = {"soft_sponge", "hard_sponge", "pla_plastic", "soft_plastic", "mild_plastic"}
    assert thesis | {"medium_sponge", "stiff_rubber", "hard_rubber"} <= set(MATERIALS)
    for name, preset in MATERIALS.items():
        env = material(name, 0.003)
        cls = KelvinVoigt if preset.model == "kelvin_voigt" else HuntCrossley
        assert isinstance(env, cls)
        assert env.contact_position == 0.003
        assert env.stiffness == preset.stiffness
        assert preset.rationale


def test_presets_order_by_hardness_and_saturate_within_travel() -> None:
    order = ["soft_sponge", "medium_sponge", "hard_sponge", "stiff_rubber", "hard_rubber",
             "soft_plastic", "mild_plastic", "pla_plastic"]
    static = [material(n, 0.0).force(0.0, 0.01, 0.0) for n in order]
    assert static == sorted(static)
    for name in order:
        p = MATERIALS[name]
        depth = (LM2070.force_limit_n / p.stiffness) ** (1.0 / p.exponent)
        assert depth < LM2070.position_max_m, name


def test_unknown_material_lists_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown material 'jelly'.*soft_sponge"):
        material("jelly", 0.0)


@pytest.mark.parametrize(
    "build",
    [
        lambda: KelvinVoigt(-1.0, 0.0, 0.0),
        lambda: KelvinVoigt(1.0, -0.1, 0.0),
        lambda: KelvinVoigt(1.0, 0.0, math.nan),
        lambda: HuntCrossley(-1.0, 1.5, 0.0, 0.0),
        lambda: HuntCrossley(1.0, 0.5, 0.0, 0.0),
        lambda: HuntCrossley(1.0, math.inf, 0.0, 0.0),
        lambda: HuntCrossley(1.0, 1.5, -2.0, 0.0),
    ],
)
def test_bad_parameters_raise(build: object) -> None:
    assert callable(build)
    with pytest.raises(ConfigError):
        build()
