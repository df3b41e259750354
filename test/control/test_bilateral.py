"""Bilateral control without delay (4.10-4.18) on ideal acceleration-controlled plants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from teleop_core.control.bilateral import BilateralGains, MotionGains, bilateral_accelerations
from teleop_core.errors import ConfigError

DT = 1e-5


def _simulate(gains: BilateralGains, q_m: float, q_s: float, k_m: float, k_s: float,
              seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Double integrators q̈ = q̈_ref; springs f = k q on each side (f in DESIGN's sign)."""
    v_m = v_s = 0.0
    n = int(seconds / DT)
    qm, qs, t = np.empty(n), np.empty(n), np.arange(n) * DT
    for i in range(n):
        qm[i], qs[i] = q_m, q_s
        a_m, a_s = bilateral_accelerations(gains, q_m, v_m, k_m * q_m, q_s, v_s, k_s * q_s)
        v_m += a_m * DT
        v_s += a_s * DT
        q_m += v_m * DT
        q_s += v_s * DT
    return t, qm, qs


def test_position_difference_decays_with_poles_c_and_kq() -> None:
    c, kq = 30.0, 70.0
    gains = BilateralGains(position_weight=c, position_rate=kq, force_damping=10.0,
                           force_gain=1.0)
    t, qm, qs = _simulate(gains, 0.004, 0.0, 0.0, 0.0, 0.2)
    d0 = 0.004
    expected = d0 * (kq * np.exp(-c * t) - c * np.exp(-kq * t)) / (kq - c)
    np.testing.assert_allclose(qm - qs, expected, atol=2e-3 * d0)


def test_force_sum_obeys_the_second_order_law_4_14() -> None:
    """Equal springs k: ε_f = k(q_m + q_s) and ε̈_f + K_y ε̇_f + (K_f/K_e)k ε_f = 0."""
    ky, cf, k = 40.0, 2.0, 1000.0
    gains = BilateralGains(position_weight=30.0, position_rate=60.0, force_damping=ky,
                           force_gain=cf)
    t, qm, qs = _simulate(gains, 0.002, 0.002, k, k, 0.3)
    eps = k * (qm + qs)
    kf = cf * k
    zeta_wn, wd = ky / 2, math.sqrt(kf - ky**2 / 4)
    e0 = eps[0]
    expected = e0 * np.exp(-zeta_wn * t) * (np.cos(wd * t) + zeta_wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(eps, expected, atol=5e-3 * e0)


def test_modes_are_split_evenly_between_the_two_sides() -> None:
    gains = BilateralGains()
    a_m, a_s = bilateral_accelerations(gains, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert a_m == pytest.approx(-a_s)
    a_m, a_s = bilateral_accelerations(gains, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    assert a_m == pytest.approx(a_s) == pytest.approx(-gains.force_gain)


def test_gains_reject_negative_values() -> None:
    with pytest.raises(ConfigError, match="position_gain"):
        MotionGains(position_gain=-1.0)
    with pytest.raises(ConfigError, match="force_gain"):
        BilateralGains(force_gain=math.nan)
