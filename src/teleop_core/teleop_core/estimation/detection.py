"""Contact detection by thresholding the RFOB force (thesis 6.2.3, 6.2.4.1).

An episode starts when f̂ exceeds `threshold_n` for `min_samples` consecutive samples and ends
when f̂ stays below `threshold_n − hysteresis_n` for `min_samples` consecutive samples. The
contact position q_e is the position at the first sample above the threshold of the run that
started the episode (the thesis' "position when the force first exceeds the threshold"); it is
kept after release until the next episode. Samples with a non-finite position or force leave
the state unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop_core.errors import ConfigError


@dataclass(frozen=True, slots=True)
class ContactState:
    """Detector output for one sample; contact_position in m (NaN before the first contact)."""

    in_contact: bool
    contact_position: float
    new_contact: bool
    """True on the first in-contact sample of an episode only."""


DEFAULT_THRESHOLD_N = 0.5
"""Default contact threshold (N). It must lie above what the RFOB reads in free motion, or
friction is taken for contact (6.2.4.1): at rest, stiction holds up to the Coulomb level
(0.35 N on the LM2070, `teleop_core.device`), which the friction compensation of the RFOB
cannot remove (q̇ = 0 carries no sign), so f̂ reads up to ≈ 0.38 N with the sensor noise;
in motion f̂ stays within ≈ ±0.11 N (measured in the 6.2.5 scenarios)."""

_FREE = ContactState(in_contact=False, contact_position=math.nan, new_contact=False)


class ContactDetector:
    """Threshold detector with hysteresis and debouncing; forces in N, positions in m."""

    __slots__ = ("_candidate", "_held", "_release", "_run", "_state", "hysteresis_n",
                 "min_samples", "threshold_n")

    def __init__(
        self, threshold_n: float, hysteresis_n: float | None = None, min_samples: int = 1
    ) -> None:
        """`hysteresis_n` defaults to a third of the threshold; `min_samples` ≥ 1."""
        if not (isinstance(threshold_n, int | float) and math.isfinite(threshold_n)
                and threshold_n > 0.0):
            raise ConfigError(f"contact threshold_n must be finite and > 0 N, got {threshold_n!r}")
        if hysteresis_n is None:
            hysteresis_n = threshold_n / 3.0
        if not (isinstance(hysteresis_n, int | float) and 0.0 <= hysteresis_n < threshold_n):
            raise ConfigError(
                f"contact hysteresis_n must satisfy 0 ≤ hysteresis_n < threshold_n "
                f"({threshold_n} N), got {hysteresis_n!r}"
            )
        if isinstance(min_samples, bool) or not isinstance(min_samples, int) or min_samples < 1:
            raise ConfigError(f"contact min_samples must be an integer ≥ 1, got {min_samples!r}")
        self.threshold_n = float(threshold_n)
        self.hysteresis_n = float(hysteresis_n)
        self.min_samples = min_samples
        self._release = self.threshold_n - self.hysteresis_n
        self.reset()

    def reset(self) -> None:
        """Forget any contact, including the latched position."""
        self._state = _FREE
        self._held = _FREE
        self._run = 0
        self._candidate = math.nan

    @property
    def state(self) -> ContactState:
        """State after the last update."""
        return self._state

    def update(self, position: float, force: float) -> ContactState:
        """Advance one sample: position q (m), RFOB force f̂ (N) → the contact state."""
        state = self._state
        if state.new_contact:
            state = self._state = self._held
        if not (math.isfinite(position) and math.isfinite(force)):
            return state
        if state.in_contact:
            if force < self._release:
                self._run += 1
                if self._run >= self.min_samples:
                    self._run = 0
                    state = self._state = ContactState(False, state.contact_position, False)
            else:
                self._run = 0
        elif force > self.threshold_n:
            if self._run == 0:
                self._candidate = position
            self._run += 1
            if self._run >= self.min_samples:
                self._run = 0
                self._held = ContactState(True, self._candidate, False)
                state = self._state = ContactState(True, self._candidate, True)
        else:
            self._run = 0
        return state
