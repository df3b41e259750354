"""The site controllers' observers under a late command and missed device periods."""

from __future__ import annotations

import math

from teleop_core.control.observers import FrictionModel, ReactionForceObserver
from teleop_core.device import LM2070
from teleop_core.samples import JointSample
from teleop_core.site import ObserverConfig
from teleop_slave.controller import SlaveConfig, SlaveController

DT = 1e-3


def test_late_commands_and_missed_periods_read_as_no_external_force() -> None:
    """A frictionless nominal plant in the slave's safe hold: each command reaches the device
    one period late and every 7th sample comes 3 periods after the last. The RFOB, fed what
    the device reports it applied over the elapsed periods, reads no external force; fed the
    controller's own last command over one period, it would read newtons."""
    observers = ObserverConfig(friction=FrictionModel())
    slave = SlaveController(SlaveConfig(dt=DT, observers=observers))
    naive = ReactionForceObserver(LM2070.mass_kg, observers.rfob_cutoff_rad_s, DT)
    t, q, v = 0.0, 0.0, 0.05  # moving when the hold starts: the hold brakes it
    for observer in (slave.rfob, slave.acceleration.dob, naive):
        observer.reset(v)  # observers start at the plant's velocity, not at rest
    commands = [0.0, 0.0]  # the device applies the command of two steps back: one step late
    worst = worst_naive = 0.0
    for k in range(400):
        periods = 3 if k % 7 == 6 else 1
        applied = commands[-2]
        for _ in range(periods):  # held over the elapsed periods, as the sim node does
            v += applied / LM2070.mass_kg * DT
            q += v * DT
        t += periods * DT
        out = slave.step(JointSample(t, q, v, applied, math.nan))
        assert out is not None
        assert out.safe  # no master link: the hold
        worst = max(worst, abs(out.state.effort))
        worst_naive = max(worst_naive, abs(naive.update(commands[-1], v)))
        commands.append(out.force_command_n)
    assert worst < 1e-9
    assert worst_naive > 0.1
