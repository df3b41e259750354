"""Safety supervision of one torque-controlled axis: what force may reach the drive this cycle.

Pure logic, time passed in (s, any monotonic clock). Per cycle, the force sent to the drive is

    F = 0                                  when tripped (latched), no command or no q yet,
    F = 0                                  when q > q_max and u > 0, or q < q_min and u < 0,
    F = sat(u, ±F_max)                     otherwise,

with u the latest finite force command (N) and q the latest measured position (m). A trip
latches until `arm`: the command watchdog (no finite command for `watchdog_s` once commands
have started), heartbeat loss (no heartbeat for `heartbeat_timeout_s`), a drive fault, a bus
error or an e-stop. Non-finite commands are dropped and counted; they do not feed the watchdog.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from teleop_core.errors import ConfigError


class Trip(StrEnum):
    """Why the axis went to its safe state."""

    WATCHDOG = "command watchdog"
    HEARTBEAT = "heartbeat lost"
    FAULT = "drive fault"
    ESTOP = "e-stop"
    BUS = "bus error"
    STOPPED = "stopped"


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits of one axis; validated on construction (raises ConfigError)."""

    force_limit_n: float
    """|F| saturation (N)."""
    position_min_m: float
    """Soft lower position limit (m)."""
    position_max_m: float
    """Soft upper position limit (m)."""
    watchdog_s: float
    """Longest accepted gap between finite commands (s)."""
    heartbeat_timeout_s: float
    """Longest accepted gap between drive heartbeats (s)."""

    def __post_init__(self) -> None:
        for name in ("force_limit_n", "watchdog_s", "heartbeat_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} must be finite and > 0, got {value!r}")
        lo, hi = self.position_min_m, self.position_max_m
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ConfigError(
                f"soft position limits must be finite with min < max, got [{lo!r}, {hi!r}] m"
            )


class SafetySupervisor:
    """Latching supervisor; `output` gives the force for this cycle (see module docstring)."""

    __slots__ = (
        "_command",
        "_dropped",
        "_last_command",
        "_last_heartbeat",
        "_limited",
        "_limits",
        "_trip",
    )

    def __init__(self, limits: SafetyLimits) -> None:
        """Start tripped (`Trip.STOPPED`): nothing is applied before `arm`."""
        self._limits = limits
        self._command = 0.0
        self._last_command = math.nan
        self._last_heartbeat = math.nan
        self._dropped = 0
        self._limited = False
        self._trip: Trip | None = Trip.STOPPED

    @property
    def limits(self) -> SafetyLimits:
        """The limits in force."""
        return self._limits

    @property
    def trip_reason(self) -> Trip | None:
        """The latched trip, or None while armed and healthy."""
        return self._trip

    @property
    def dropped(self) -> int:
        """Number of non-finite commands dropped since construction."""
        return self._dropped

    @property
    def limited(self) -> bool:
        """True when the last `output` was reduced by the force or a soft position limit."""
        return self._limited

    def arm(self, now: float) -> None:
        """Clear the latch and the last command; the heartbeat clock starts at `now` (s)."""
        self._command = 0.0
        self._last_command = math.nan
        self._last_heartbeat = now
        self._trip = None

    def trip(self, reason: Trip) -> bool:
        """Latch `reason` (the first trip is kept); True if this call tripped the axis."""
        if self._trip is not None:
            return False
        self._trip = reason
        self._command = 0.0
        return True

    def command(self, force_n: float, now: float) -> bool:
        """Accept force command u (N) received at `now` (s); a non-finite u is dropped."""
        if not math.isfinite(force_n):
            self._dropped += 1
            return False
        self._command = float(force_n)
        self._last_command = now
        return True

    def heartbeat(self, now: float) -> None:
        """Record a heartbeat of the drive at `now` (s)."""
        self._last_heartbeat = now

    def output(self, now: float, position_m: float) -> float:
        """Force (N) to send this cycle at time `now` (s), measured position q (m; NaN: none yet).

        Trips the watchdog or heartbeat check when they have run out.
        """
        lim = self._limits
        if self._trip is None:
            if now - self._last_heartbeat > lim.heartbeat_timeout_s:
                self.trip(Trip.HEARTBEAT)
            elif now - self._last_command > lim.watchdog_s:
                self.trip(Trip.WATCHDOG)
        if self._trip is not None or math.isnan(self._last_command) or math.isnan(position_m):
            self._limited = False
            return 0.0
        u = self._command
        f = min(max(u, -lim.force_limit_n), lim.force_limit_n)
        if (position_m > lim.position_max_m and f > 0.0) or (
            position_m < lim.position_min_m and f < 0.0
        ):
            f = 0.0
        self._limited = f != u
        return f
