"""What an emulated network path did: counts and delivered-delay percentiles in constant memory.

Feeds the channel diagnostics and the timing measure "channel delay error (requested vs
delivered)" of the design (§6). Delays are in seconds.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.ma  # at start-up: np.percentile's first call imports it, a 30 ms pause
import numpy.typing as npt
from teleop_core.errors import ConfigError

PERCENTILES = (50, 90, 99)
"""Percentiles reported by :meth:`ChannelStatistics.as_dict` (with the exact max)."""


class ChannelStatistics:
    """Counts of sent, delivered, lost, duplicated and reordered messages, and delay percentiles.

    Percentiles come from a deterministic systematic sample of at most ``capacity`` deliveries:
    every delivery is kept until the sample is full, then every other kept value is dropped and
    the stride doubles, so the sample always spans the whole run evenly and is exact (numpy's
    percentiles of all values) while no more than ``capacity`` deliveries have been recorded.
    Max and mean are exact. A delivery counts as reordered when its send time is older than the
    previous delivery's. The sample lives in two preallocated arrays, so a report
    (`as_dict`, once a second in the channel node's loop) converts no lists: ~0.2 ms rather
    than ~1 ms per direction here (warm, full sample).
    """

    sent: int
    """Messages offered to the path."""
    delivered: int
    """Deliveries made (a duplicated message counts once per copy)."""
    lost: int
    """Messages with no delivery at all."""
    duplicated: int
    """Extra copies scheduled beyond the first."""
    reordered: int
    """Deliveries whose send time is older than the previous delivery's."""

    def __init__(self, capacity: int = 8192) -> None:
        if capacity < 2 or capacity % 2:
            raise ConfigError(f"statistics capacity = {capacity} must be an even number ≥ 2")
        self._capacity = capacity
        self.reset()

    def reset(self) -> None:
        """Forget everything recorded so far."""
        self.sent = self.delivered = self.lost = self.duplicated = self.reordered = 0
        self._last_send = -math.inf
        self._delay_sum = 0.0
        self._delay_max = -math.inf
        self._error_max = -math.inf
        self._stride = 1
        self._kept = 0
        self._delays = np.empty(self._capacity)
        self._errors = np.empty(self._capacity)

    def record_sent(self, copies: int) -> None:
        """One message offered to the path, scheduled for ``copies`` deliveries (0 = lost)."""
        self.sent += 1
        if copies != 1:
            if copies == 0:
                self.lost += 1
            elif copies > 1:
                self.duplicated += copies - 1

    def record_delivery(
        self, send_time: float, requested_delay: float, delivered_delay: float
    ) -> None:
        """One delivery (s): the delay the model asked for and the delay it actually got."""
        if send_time < self._last_send:
            self.reordered += 1
        self._last_send = send_time
        error = delivered_delay - requested_delay
        self._delay_sum += delivered_delay
        # Comparisons, not max(): this runs once per delivery (5 kHz per path offline).
        if delivered_delay > self._delay_max:  # noqa: PLR1730
            self._delay_max = delivered_delay
        if error > self._error_max:  # noqa: PLR1730
            self._error_max = error
        n = self.delivered
        self.delivered = n + 1
        if n % self._stride == 0:
            kept = self._kept
            self._delays[kept] = delivered_delay
            self._errors[kept] = error
            kept += 1
            if kept == self._capacity:
                kept //= 2
                self._delays[:kept] = self._delays[::2]
                self._errors[:kept] = self._errors[::2]
                self._stride *= 2
            self._kept = kept

    def delays(self) -> npt.NDArray[np.float64]:
        """The sampled delivered delays (s), in delivery order."""
        return self._delays[:self._kept].copy()

    def delay_errors(self) -> npt.NDArray[np.float64]:
        """The sampled delay errors, delivered − requested (s), in delivery order."""
        return self._errors[:self._kept].copy()

    def as_dict(self) -> dict[str, float]:
        """Flat key → value (counts; s) for diagnostic_msgs; percentiles NaN before any delivery."""
        out = {
            "sent": float(self.sent),
            "delivered": float(self.delivered),
            "lost": float(self.lost),
            "duplicated": float(self.duplicated),
            "reordered": float(self.reordered),
            "delay_mean_s": self._delay_sum / self.delivered if self.delivered else math.nan,
        }
        kept = self._kept
        for name, sample, peak in (
            ("delay", self._delays, self._delay_max),
            ("delay_error", self._errors, self._error_max),
        ):
            values = np.percentile(sample[:kept], PERCENTILES) if kept else [math.nan] * 3
            for q, value in zip(PERCENTILES, values, strict=True):
                out[f"{name}_p{q}_s"] = float(value)
            out[f"{name}_max_s"] = peak if kept else math.nan
        return out
