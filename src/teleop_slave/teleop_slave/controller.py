"""Slave site controller: applies the master's delayed command with DOB acceleration control.

Per period (thesis 4.3-4.4): the RFOB estimates the contact force f_s (4.7); the command from
the master carries the slave force reference A_n·q̈_ref (the "K_n i_ref" of 4.27/4.36) and the
master's state at its issue time; the slave adds the convergence terms toward that state
(4.26) and the DOB turns the acceleration into a force (4.5). Its state goes back stamped with
the measurement time and an `echo_stamp` for the observer-predictor. A stale, missing or faulted
command link, or a faulted device stream, puts the slave in its safe state: hold the current
position with a soft, force-limited PD, and say so in `SlaveOutput.safe`.

Every input passes a `teleop_core.guards.SampleGuard` first: the device samples
(`device_guard`, plausible for the nominal device) and the master's commands (`link`,
plausible for the same kind of device: the pair is two LM2070-like axes, DESIGN §1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from teleop_core.control.bilateral import MotionGains
from teleop_core.control.observers import SamplePeriods
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.guards import DEFAULT_FUTURE_TOLERANCE_S, Plausibility, SampleGuard
from teleop_core.samples import JointSample
from teleop_core.site import STALE_TIMEOUT_S, ObserverConfig, RemoteLink, device_observers


@dataclass(frozen=True)
class SlaveConfig:
    """Parameters of the slave site controller (SI units)."""

    dt: float
    nominal: DeviceParameters = LM2070
    observers: ObserverConfig = field(default_factory=ObserverConfig)
    convergence: MotionGains = field(default_factory=MotionGains)
    stale_timeout_s: float = STALE_TIMEOUT_S
    future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S
    """How far an input's stamp may lead the local clock (s; `teleop_core.guards`)."""
    hold_stiffness: float = 400.0
    """Safe-state position gain (1/s²)."""
    hold_damping: float = 40.0
    """Safe-state velocity gain (1/s)."""
    hold_force_limit_n: float = 3.0
    """Force bound of the safe state (N)."""


class SlaveOutput(NamedTuple):
    """One period's result: device force command, the state to publish, and whether safe."""

    force_command_n: float
    state: JointSample
    safe: bool


_NAN = math.nan
_new = tuple.__new__
"""Builds the NamedTuples of the control period without their Python-level `__new__`."""


class SlaveController:
    """Slave of the teleoperation pair; the ROS node and the offline runner both run this."""

    def __init__(self, config: SlaveConfig) -> None:
        self.config = config
        self.acceleration, self.rfob = device_observers(config.nominal, config.observers, config.dt)
        plausible = Plausibility.for_state(config.nominal)
        self.link = RemoteLink(config.stale_timeout_s, plausible, config.future_tolerance_s)
        self.device_guard = SampleGuard(plausible, config.future_tolerance_s)
        self._hold_position: float | None = None
        self.sample_periods = SamplePeriods(config.dt)

    def on_command(self, command: JointSample, now: float) -> bool:
        """A (delayed) command from the master arrived at local time `now`."""
        return self.link.accept(command, now)

    @property
    def dropped_device_samples(self) -> int:
        """Device samples the guard dropped, for any reason."""
        return self.device_guard.dropped

    def step(self, device: JointSample, now: float | None = None) -> SlaveOutput | None:
        """One control period on a device sample; None when the device guard drops it.

        The period's time is the sample's stamp; `now` (the local clock) only serves the
        guard's future-stamp check, skipped when None.
        """
        device_guard = self.device_guard
        if not device_guard.accept(device, device[0] if now is None else now):
            return None
        now, q, v, effort, _ = device
        cfg = self.config
        acceleration = self.acceleration
        periods = self.sample_periods.since_last(now)
        # The force the device applied over the last period(s), as it reports it: under a
        # late command that is not the controller's last command (docs/control.md).
        force = self.rfob.update(effort, v, periods)
        link = self.link
        command = link.last
        if command is None or not link.fresh(now) or device_guard.faulted:
            if self._hold_position is None:
                self._hold_position = q
            a = cfg.hold_stiffness * (self._hold_position - q) - cfg.hold_damping * v
            u = acceleration.command(a, v, cfg.hold_force_limit_n, periods, effort)
            return _new(SlaveOutput, (u, _new(JointSample, (now, q, v, force, _NAN)), True))
        self._hold_position = None
        issued, q_m, v_m, force_ref, _ = command  # the master's stamp, state and A_n·q̈_ref
        a = force_ref / cfg.nominal.mass_kg + cfg.convergence.convergence(q_m, v_m, q, v)
        u = acceleration.command(a, v, periods=periods, applied_force_n=effort)
        echo = issued + (now - link.last_arrival)
        return _new(SlaveOutput, (u, _new(JointSample, (now, q, v, force, echo)), False))
