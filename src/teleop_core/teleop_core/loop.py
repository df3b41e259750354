"""Supervision of a callback-driven control loop: timing measures and the output guard.

ROS-free; the nodes feed them from their callbacks and report them on /diagnostics.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable

import numpy as np
import numpy.ma  # at start-up: np.percentile's first call imports it, a 30 ms pause


class OutputGuard:
    """A non-finite controller output never reaches the actuator: zero force instead.

    The controller's state is corrupt after such an output, so the fault latches in effect;
    it is counted and logged once.
    """

    __slots__ = ("_log", "_what", "faults")

    def __init__(self, what: str, log: Callable[[str], object]) -> None:
        self._log = log
        self._what = what
        self.faults = 0

    def ok(self, *values: float) -> bool:
        """True when every value is finite; otherwise count (and log the first time)."""
        if all(map(math.isfinite, values)):
            return True
        if not self.faults:
            self._log(f"{self._what}: non-finite controller output {values}: zero force")
        self.faults += 1
        return False


class TimingWindow:
    """The last `size` values of a timing quantity (s), for p50/p99/max in diagnostics."""

    __slots__ = ("_count", "_values")

    def __init__(self, size: int = 4096) -> None:
        self._values = array("d", bytes(8 * size))
        self._count = 0

    def add(self, value: float) -> None:
        """Record one value (s)."""
        values = self._values
        values[self._count % len(values)] = value
        self._count += 1

    def summary(self, name: str) -> dict[str, float]:
        """`{name}_p50_s`, `{name}_p99_s`, `{name}_max_s` over the window (NaN when empty)."""
        n = min(self._count, len(self._values))
        if not n:
            return {f"{name}_p50_s": math.nan, f"{name}_p99_s": math.nan,
                    f"{name}_max_s": math.nan}
        data = np.frombuffer(self._values, dtype=np.float64)[:n]
        p50, p99 = np.percentile(data, (50, 99))
        return {f"{name}_p50_s": float(p50), f"{name}_p99_s": float(p99),
                f"{name}_max_s": float(data.max())}


class LoopTiming:
    """Timing of a callback-driven control loop on its ROS clock (DESIGN §6 timing measures).

    `period_jitter`: |arrival interval − dt| of the device samples; `device_latency`: arrival
    − stamp of a device sample; `remote_age`: arrival − stamp of a remote sample (the network
    delay plus what the graph adds to it); `missed`: device periods whose sample never came
    (stamp gaps: the device skipped them, or the transport lost them).
    """

    __slots__ = ("_dt", "_last", "_last_stamp", "device_latency", "missed", "period_jitter",
                 "remote_age")

    def __init__(self, dt: float) -> None:
        self._dt = dt
        self._last = math.nan
        self._last_stamp = math.nan
        self.missed = 0
        self.period_jitter = TimingWindow()
        self.device_latency = TimingWindow()
        self.remote_age = TimingWindow()

    def device(self, now: float, stamp: float) -> None:
        """A device sample stamped `stamp` arrived at `now` (s)."""
        if self._last == self._last:  # not NaN
            self.period_jitter.add(abs(now - self._last - self._dt))
            gap = round((stamp - self._last_stamp) / self._dt) - 1
            if gap > 0:
                self.missed += gap
        self._last = now
        self._last_stamp = stamp
        self.device_latency.add(now - stamp)

    def remote(self, now: float, stamp: float) -> None:
        """A remote sample stamped `stamp` arrived at `now` (s)."""
        self.remote_age.add(now - stamp)

    def summary(self) -> dict[str, float | int]:
        """Missed periods and the three windows' percentiles, for /diagnostics."""
        return {"device_periods_missed": self.missed,
                **self.period_jitter.summary("period_jitter"),
                **self.device_latency.summary("device_latency"),
                **self.remote_age.summary("remote_age")}
