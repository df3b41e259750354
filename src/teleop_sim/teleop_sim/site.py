"""One simulated site: a `LinearMotor` and the load it pushes on (operator or environment).

The force command is held over each `advance` (zero-order hold, as a drive holds its current
reference between controller periods); the load is evaluated once per integration step from
the true position and velocity. Ground truth is returned next to the measurement so that
evaluation can compare estimates with what really happened.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

from teleop_sim.operators import Load
from teleop_sim.plant import LinearMotor


class DeviceReading(NamedTuple):
    """A measurement and the ground truth at the same instant (SI, DESIGN's sign).

    `sample`: what the device reports (quantised position, filtered velocity, applied force);
    `external_force_n`: the true force the device exerts on its load at `sample.stamp`.
    """

    sample: JointSample
    true_position_m: float
    true_velocity_m_s: float
    external_force_n: float


_new = tuple.__new__
"""Builds a `DeviceReading` without the NamedTuple's Python-level `__new__` (5 kHz path)."""


class SimulatedDevice:
    """A motor driving a load. Own the motor: stepping it elsewhere desynchronises the load."""

    __slots__ = ("_duration_s", "_f", "_load", "_motor", "_steps_per_advance")

    def __init__(self, motor: LinearMotor, load: Load) -> None:
        """Couple `motor` to `load` at the motor's current state."""
        self._motor = motor
        self._load = load
        self._f = load.force(motor.time_s, motor.position_m, motor.velocity_m_s)
        self._duration_s = 0.0
        self._steps_per_advance = 0

    @property
    def motor(self) -> LinearMotor:
        """The simulated axis."""
        return self._motor

    @property
    def load(self) -> Load:
        """What the axis pushes on."""
        return self._load

    def _steps_for(self, duration_s: float) -> int:
        """round(duration_s·rate), then cached with `duration_s` for the next advances."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ConfigError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        self._steps_per_advance = round(duration_s * self._motor.rate_hz)
        self._duration_s = duration_s
        return self._steps_per_advance

    @property
    def external_force_n(self) -> float:
        """True force (N) the device exerts on its load now, DESIGN's sign."""
        return self._f

    def advance(self, force_command_n: float, duration_s: float) -> DeviceReading:
        """Hold the command u (N) for round(duration_s·rate) steps; return the new reading.

        Raises ConfigError for a non-finite command or a negative or non-finite duration.
        """
        sample = self.advance_sample(force_command_n, duration_s)
        m = self._motor
        return _new(DeviceReading, (sample, m.position_m, m.velocity_m_s, self._f))

    def advance_sample(self, force_command_n: float, duration_s: float) -> JointSample:
        """`advance`, returning the measurement only (the offline runner's per-period call).

        The ground truth stays readable: `motor.position_m`, `motor.velocity_m_s`,
        `external_force_n`.
        """
        steps = (
            self._steps_per_advance
            if duration_s == self._duration_s
            else self._steps_for(duration_s)
        )
        if not steps and not math.isfinite(force_command_n):  # else the motor's check raises
            raise ConfigError(f"force command must be finite, got {force_command_n!r} N")
        motor, load = self._motor, self._load
        f = self._f
        while steps:  # a while loop: `for` over range(1) costs more than the test
            t, q, v = motor.step(force_command_n, f)
            f = load.force(t, q, v)
            steps -= 1
        self._f = f
        return motor.measure()

    def read(self) -> DeviceReading:
        """The reading now, without stepping."""
        m = self._motor
        return _new(DeviceReading, (m.measure(), m.position_m, m.velocity_m_s, self._f))
