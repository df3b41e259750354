"""One simulated site: a `LinearMotor` and the load it pushes on (operator or environment).

The force command is held over each `advance` (zero-order hold, as a drive holds its current
reference between controller periods); the load is evaluated once per integration step from
the true position and velocity. Ground truth is returned next to the measurement so that
evaluation can compare estimates with what really happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

from teleop_sim.operators import Load
from teleop_sim.plant import LinearMotor


@dataclass(frozen=True, slots=True)
class DeviceReading:
    """A measurement and the ground truth at the same instant (SI, DESIGN's sign).

    `sample`: what the device reports (quantised position, filtered velocity, applied force);
    `external_force_n`: the true force the device exerts on its load at `sample.stamp`.
    """

    sample: JointSample
    true_position_m: float
    true_velocity_m_s: float
    external_force_n: float


class SimulatedDevice:
    """A motor driving a load. Own the motor: stepping it elsewhere desynchronises the load."""

    __slots__ = ("_f", "_load", "_motor")

    def __init__(self, motor: LinearMotor, load: Load) -> None:
        """Couple `motor` to `load` at the motor's current state."""
        self._motor = motor
        self._load = load
        self._f = self._load_force()

    def _load_force(self) -> float:
        m = self._motor
        return self._load.force(m.time_s, m.position_m, m.velocity_m_s)

    @property
    def motor(self) -> LinearMotor:
        """The simulated axis."""
        return self._motor

    @property
    def load(self) -> Load:
        """What the axis pushes on."""
        return self._load

    def advance(self, force_command_n: float, duration_s: float) -> DeviceReading:
        """Hold the command u (N) for round(duration_s·rate) steps; return the new reading.

        Raises ConfigError for a non-finite command or a negative or non-finite duration.
        """
        if not math.isfinite(force_command_n):
            raise ConfigError(f"force command must be finite, got {force_command_n!r} N")
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ConfigError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        motor = self._motor
        step = motor.step
        force = self._load.force
        f = self._f
        for _ in range(round(duration_s * motor.rate_hz)):
            step(force_command_n, f)
            f = force(motor.time_s, motor.position_m, motor.velocity_m_s)
        self._f = f
        return self.read()

    def read(self) -> DeviceReading:
        """The reading now, without stepping."""
        m = self._motor
        return DeviceReading(m.measure(), m.position_m, m.velocity_m_s, self._f)
