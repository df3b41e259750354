"""Refined contact latch: q_e placed where the model says the touch happened (estimator.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from teleop_core.errors import ConfigError
from teleop_core.estimation import EnvironmentEstimator, make_environment_estimator
from teleop_core.samples import EnvironmentEstimate, JointSample

K, B, Q_E = 3000.0, 15.0, 0.012  # N/m, N·s/m, m
G_R = 300.0  # rad/s
DT = 2e-4
THRESHOLD = 0.3


def contact_cycles(seed: int | None, seconds: float = 3.0, lag: float | None = G_R,
                   noise: float = 0.03) -> list[JointSample]:
    """1 Hz in-out motion 1 mm before to 2 mm into a Kelvin–Voigt surface; f̂ = lag(F) + noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds / DT)) * DT
    w = 2.0 * math.pi
    q = Q_E - 1e-3 + 1.5e-3 * (1.0 - np.cos(w * t))
    v = 1.5e-3 * w * np.sin(w * t)
    d = q - Q_E
    force = np.where(d > 0.0, np.maximum(K * d + B * v, 0.0), 0.0)
    if lag is not None:
        alpha = 1.0 - math.exp(-lag * DT)
        y = 0.0
        for i, f in enumerate(force):
            y += alpha * (f - y)
            force[i] = y
    force += noise * rng.normal(size=t.size)
    q_measured = np.round(q / 0.5e-6) * 0.5e-6
    return [JointSample(*r) for r in zip(t.tolist(), q_measured.tolist(), v.tolist(),
                                         force.tolist(), strict=True)]


def episode_ends(est: EnvironmentEstimator,
                 samples: list[JointSample]) -> list[EnvironmentEstimate]:
    """The estimate at the end of every contact longer than 0.2 s (noise makes short ones)."""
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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_refined_latch_removes_the_stiffness_bias_of_the_crossing(seed: int) -> None:
    samples = contact_cycles(seed)
    results = {}
    for latch in ("crossing", "refined"):
        est = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD,
                                         force_lag_rad_s=G_R, contact_latch=latch)
        results[latch] = episode_ends(est, samples)
    crossing, refined = results["crossing"], results["refined"]
    assert len(crossing) == len(refined) == 3
    # the thesis' latch: q_e deeper by (f_th − b q̇)/k + q̇/g_r, k̂ biased up by several %
    assert crossing[-1].contact_position - Q_E > 50e-6
    assert crossing[-1].parameters["stiffness"] / K - 1.0 > 0.03
    for e in refined[1:]:  # the first contact converges at its first reversal
        assert abs(e.contact_position - Q_E) < 10e-6
        assert abs(e.parameters["stiffness"] / K - 1.0) < 0.01
        assert abs(e.parameters["damping"] / B - 1.0) < 0.15


def test_refined_latch_is_the_surface_of_the_affine_fit() -> None:
    samples = contact_cycles(5)
    refined = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD,
                                         force_lag_rad_s=G_R, contact_latch="refined")
    affine = make_environment_estimator("spring_damper_affine", contact_threshold_n=THRESHOLD,
                                        force_lag_rad_s=G_R)
    for r, a in zip(episode_ends(refined, samples), episode_ends(affine, samples),
                    strict=True):
        assert r.contact_position == pytest.approx(a.contact_position, abs=5e-6)


def test_the_first_loading_phase_keeps_the_crossing() -> None:
    # before the first velocity reversal in contact, k, b and the offset are not separable
    est = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD,
                                     force_lag_rad_s=G_R, contact_latch="refined")
    crossing = None
    for s in contact_cycles(6, seconds=0.45):  # the turnaround comes at 0.5 s
        est.update(s)
        if est.in_contact and crossing is None:
            crossing = s.position
    assert crossing is not None
    assert est.contact_position == crossing


def test_a_moved_surface_falls_back_to_the_crossing() -> None:
    est = make_environment_estimator("spring_damper", contact_threshold_n=THRESHOLD,
                                     force_lag_rad_s=G_R, contact_latch="refined")
    samples = contact_cycles(7, seconds=1.0)
    episode_ends(est, samples)
    fitted = est.contact_position
    assert abs(fitted - Q_E) < 10e-6
    moved = Q_E + 3e-3  # the surface is 3 mm further now: its crossing is far past q_e*
    t = samples[-1].stamp
    est.update(JointSample(t + DT, moved, 0.01, 0.0))
    est.update(JointSample(t + 2 * DT, moved + 1e-4, 0.01, 1.0))
    assert est.in_contact
    assert est.contact_position == moved + 1e-4


def test_the_crossing_latch_and_the_affine_model_ignore_the_refinement() -> None:
    samples = contact_cycles(3)
    ends = {}
    for latch in ("crossing", "refined"):
        est = make_environment_estimator("spring_damper_affine", contact_threshold_n=THRESHOLD,
                                         force_lag_rad_s=G_R, contact_latch=latch)
        ends[latch] = episode_ends(est, samples)
    assert [e.parameters for e in ends["crossing"]] == [e.parameters for e in ends["refined"]]
    default = make_environment_estimator("spring_damper")
    assert default.contact_latch == "crossing"
    assert default.reset_on_contact


def test_refined_latch_keeps_the_memory_across_contacts() -> None:
    # anchors agree between episodes, so a new contact does not restart the covariance
    est = make_environment_estimator("spring_damper", contact_latch="refined")
    assert not est.reset_on_contact


@pytest.mark.parametrize(
    ("options", "word"),
    [({"contact_latch": "bisect"}, "contact_latch"), ({"refine_after_s": -1.0}, "refine_after_s"),
     ({"refine_after_s": math.nan}, "refine_after_s")],
)
def test_bad_latch_options(options: dict, word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        make_environment_estimator("spring_damper", **options)


def test_step_equals_update() -> None:
    samples = contact_cycles(4, seconds=1.0)
    a = make_environment_estimator("spring_damper", contact_latch="refined",
                                   force_lag_rad_s=G_R)
    b = make_environment_estimator("spring_damper", contact_latch="refined",
                                   force_lag_rad_s=G_R)
    for s in samples:
        a.update(s)
        b.step(s.stamp, s.position, s.velocity, s.effort)
        assert (a.row is None) == (b.row is None)
    assert a.estimate(1.0) == b.estimate(1.0)
