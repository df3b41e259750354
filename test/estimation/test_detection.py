"""RFOB-threshold contact detection (6.2.3, 6.2.4.1): hysteresis, latching, debouncing."""

from __future__ import annotations

import math

import pytest
from teleop_core.errors import ConfigError
from teleop_core.estimation.detection import ContactDetector, ContactState


def _run(det: ContactDetector, forces: list[float]) -> list[ContactState]:
    # position i mm at sample i, so the latched position tells which sample latched it
    return [det.update(i * 1e-3, f) for i, f in enumerate(forces)]


def test_contact_starts_above_the_threshold_and_latches_the_first_crossing() -> None:
    states = _run(ContactDetector(1.0, hysteresis_n=0.0), [0.0, 0.5, 1.0, 1.2, 3.0, 2.0])
    assert [s.in_contact for s in states] == [False, False, False, True, True, True]
    assert [s.new_contact for s in states] == [False, False, False, True, False, False]
    assert states[0].contact_position != states[0].contact_position  # NaN before contact
    assert all(s.contact_position == pytest.approx(3e-3) for s in states[3:])


def test_hysteresis_keeps_contact_until_the_release_level() -> None:
    det = ContactDetector(1.0, hysteresis_n=0.4)
    states = _run(det, [1.5, 0.9, 0.7, 0.6, 0.59, 1.5])
    assert [s.in_contact for s in states] == [True, True, True, True, False, True]
    assert states[4].contact_position == pytest.approx(0.0)  # kept after release
    assert states[5].new_contact
    assert states[5].contact_position == pytest.approx(5e-3)  # re-latched at the new episode


def test_min_samples_debounces_and_still_latches_the_first_sample_of_the_run() -> None:
    det = ContactDetector(1.0, hysteresis_n=0.5, min_samples=3)
    states = _run(det, [2.0, 2.0, 0.0, 2.0, 2.0, 2.0, 2.0, 0.2, 0.2, 2.0, 0.2, 0.2, 0.2])
    assert [s.in_contact for s in states] == [
        False, False, False, False, False, True, True, True, True, True, True, True, False,
    ]
    assert states[5].new_contact
    assert states[5].contact_position == pytest.approx(3e-3)


def test_non_finite_samples_leave_the_state_unchanged() -> None:
    det = ContactDetector(1.0, hysteresis_n=0.0)
    det.update(0.0, 2.0)
    assert det.update(1.0, math.nan).in_contact
    assert not det.update(math.inf, 0.0).new_contact
    assert det.state.contact_position == 0.0
    assert not det.update(1.0, 0.0).in_contact


def test_reset_forgets_the_latched_position() -> None:
    det = ContactDetector(0.3)
    det.update(0.01, 1.0)
    det.reset()
    assert not det.state.in_contact
    assert math.isnan(det.state.contact_position)


def test_default_hysteresis_is_a_third_of_the_threshold() -> None:
    assert ContactDetector(0.3).hysteresis_n == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("args", "word"),
    [
        ((0.0,), "threshold"),
        ((-1.0,), "threshold"),
        ((math.nan,), "threshold"),
        ((1.0, 1.0), "hysteresis"),
        ((1.0, -0.1), "hysteresis"),
        ((1.0, 0.1, 0), "min_samples"),
        ((1.0, 0.1, 1.5), "min_samples"),
    ],
)
def test_invalid_settings(args: tuple, word: str) -> None:
    with pytest.raises(ConfigError, match=word):
        ContactDetector(*args)
