"""What a device does with the force commands it receives, ROS-free and on injected time.

`DeviceBehaviour` is the device side of the command path, shared by the simulated device node
(`teleop_sim.node`) and the emulated CiA 402 drive (`teleop_hardware.emulated_drive`):

- **checks** (`teleop_core.guards.SampleGuard`, the guard of every other input too): a
  command with a non-finite force or stamp, a force beyond what the device can be commanded
  (`plausibility`: twice its saturation), a stamp from the future (after the current device
  period + `future_tolerance_s`) or not after the last accepted one, is dropped and counted
  (`dropped_nonfinite`, `dropped_implausible`, `dropped_future`, `dropped_out_of_order`); a
  rejected stamp never becomes the order reference; accepted ones are counted in
  `commands`;
- **zero-order hold**: the last accepted command stays in force until the next one;
- **command timeout**: over a period that starts more than `command_timeout_s` after the
  start of the period in which the held command arrived, the device applies zero force, its
  safe state (`zero_force` says so; the hold resumes with the next command);
- **setpoint latency**: the force of a period waits `setpoint_latency` device periods before
  it is applied. 0 applies a command over the period it arrived in (a device that integrates
  the period when it ends, as the sim node does); 1 applies it from the next period on, as a
  CiA 402 drive in cyclic synchronous torque mode applies a setpoint at the SYNC after it
  arrived.

Time is the device's (s): the caller passes the start of the current device period to `take`
and the start of each period to `period`; nothing here reads a clock. Per device period the
caller calls `period(start)` once and applies the force it returns over that period; between
two such calls, `take(stamp, force, start)` for each command received.

With `setpoint_latency` ≥ 1 the force of the coming period is known when it starts
(`upcoming`): a device that integrates a period when it begins (the emulated drive, at its
SYNC) applies `upcoming` over it.
"""

from __future__ import annotations

import math
from collections import deque

from teleop_core.errors import ConfigError
from teleop_core.guards import Plausibility, Rejection, SampleGuard
from teleop_core.samples import JointSample

NO_FUTURE_CHECK_S = 1e9
"""Default future tolerance: a billion seconds, no check (a device without a clock model)."""
ANY_FINITE_COMMAND = Plausibility(kinematics=False)
"""Command checks that accept every finite force (a device without a known limit)."""
_NAN = math.nan
_new = tuple.__new__


class DeviceBehaviour:
    """Checks, hold, timeout and setpoint latency of one device's force commands (see the
    module docstring). Not thread-safe: call it from one thread, or under the caller's lock."""

    __slots__ = (
        "_arrival", "_held", "_held_stamp", "_latency", "_queue", "_timeout", "commands",
        "guard", "zero_force",
    )

    def __init__(self, *, command_timeout_s: float = math.inf, setpoint_latency: int = 0,
                 plausibility: Plausibility = ANY_FINITE_COMMAND,
                 future_tolerance_s: float = NO_FUTURE_CHECK_S) -> None:
        """`command_timeout_s` (s, > 0; inf: hold for ever), `setpoint_latency` (periods,
        ≥ 0), the command checks (`Plausibility.for_command(device)`, a future tolerance in
        s). ConfigError for values out of range."""
        if not isinstance(setpoint_latency, int) or setpoint_latency < 0:
            raise ConfigError(f"setpoint_latency must be an integer >= 0, got "
                              f"{setpoint_latency!r}")
        self._latency = setpoint_latency
        self._timeout = math.inf
        self.command_timeout_s = command_timeout_s
        self.commands = 0
        """Commands accepted."""
        self.guard = SampleGuard(plausibility, future_tolerance_s)
        """The command checks and their counters."""
        self.zero_force = False
        """True when the latest `period` replaced the held command by zero (timeout)."""
        self._held = 0.0
        self._held_stamp = -math.inf
        self._arrival = -math.inf
        self._queue: deque[float] = deque()
        self.reset()

    @property
    def command_timeout_s(self) -> float:
        """Zero force once the held command is older than this (s); may change at any time."""
        return self._timeout

    @command_timeout_s.setter
    def command_timeout_s(self, value: float) -> None:
        if not value > 0.0:  # also refuses NaN
            raise ConfigError(f"command_timeout_s must be > 0 s, got {value!r}")
        self._timeout = value

    @property
    def setpoint_latency(self) -> int:
        """Device periods a period's force waits before it is applied."""
        return self._latency

    @property
    def command(self) -> float:
        """The held command (N): the last accepted one, 0 before any."""
        return self._held

    @property
    def command_stamp(self) -> float:
        """Stamp of the held command (s); −inf before any."""
        return self._held_stamp

    @property
    def upcoming(self) -> float:
        """The force the next `period` returns (N), fixed already when `setpoint_latency` ≥ 1
        (ConfigError when it is 0: the next period's force is not known yet)."""
        if not self._queue:
            raise ConfigError("with setpoint_latency 0 the coming period's force is not "
                              "known before it ends")
        return self._queue[0]

    @property
    def dropped_nonfinite(self) -> int:
        """Commands dropped for a non-finite force or stamp."""
        return self.guard.counts[Rejection.NONFINITE]

    @property
    def dropped_out_of_order(self) -> int:
        """Commands dropped for a stamp not after the last accepted one."""
        return self.guard.counts[Rejection.OUT_OF_ORDER]

    def reset(self) -> None:
        """Forget the held command and the forces waiting (as at power-up: zero force);
        the counters stay."""
        old = getattr(self, "guard", None)
        if old is not None:  # a fresh order reference, the same checks and counts
            self.guard = SampleGuard(old.plausibility, old.future_tolerance_s)
            self.guard.counts = old.counts
        self._held = 0.0
        self._held_stamp = -math.inf
        self._arrival = -math.inf
        self._queue = deque([0.0] * self._latency)
        self.zero_force = False

    def take(self, stamp: float, force_n: float, now: float) -> bool:
        """A command `force_n` (N) stamped `stamp` (s) arriving in the device period that
        started at `now` (s): held if finite and in order (True), else dropped and counted."""
        sample = _new(JointSample, (stamp, _NAN, _NAN, force_n, _NAN))
        if stamp == self._held_stamp and math.isfinite(force_n) and (
                self.guard.plausibility.violation(sample) is None):
            pass  # a second command for the same period replaces the first
        elif not self.guard.accept(sample, now):
            return False
        self._held = force_n
        self._held_stamp = stamp
        self._arrival = now
        self.commands += 1
        return True

    def period(self, start: float) -> float:
        """The force (N) to apply over the device period that starts at `start` (s): the held
        command, or zero when it timed out at `start`, delayed by `setpoint_latency`
        periods. Call once per period, in order."""
        fresh = start - self._arrival <= self._timeout
        self.zero_force = not fresh
        force = self._held if fresh else 0.0
        queue = self._queue
        if queue:
            queue.append(force)
            force = queue.popleft()
        return force
