"""Deterministic offline closed loop: the classes the nodes run, composed at the control rate.

Per control period k (t = k·dt), in the order the distributed graph runs them:
1. both devices are read (`SimulatedDevice.read`);
2. messages due by t are delivered from the delay lines (forward: slave commands; backward:
   slave states; environment: estimates);
3. `MasterController.step` and `SlaveController.step` compute the force commands; the slave
   state goes to the estimator and into the backward line, the slave command into the forward
   line, an estimate into the environment line every `estimate_period_s`;
4. both devices advance by dt with their command held.
Nothing here depends on the wall clock, so a run is a pure function of its settings and seed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from teleop_channel.delay_line import DelayLine
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_master.controller import MasterController
from teleop_sim.site import SimulatedDevice
from teleop_slave.controller import SlaveController

if TYPE_CHECKING:
    from teleop_core.estimation.estimator import EnvironmentEstimator

Progress = Callable[[float, float], None]
"""Called now and then with (simulated seconds done, total)."""


@dataclass
class Setup:
    """Everything one run composes."""

    scenario: str
    duration_s: float
    dt: float
    master_device: SimulatedDevice
    slave_device: SimulatedDevice
    master: MasterController
    slave: SlaveController
    forward: DelayLine[JointSample]
    backward: DelayLine[JointSample]
    environment: DelayLine[EnvironmentEstimate] | None = None
    estimator: EnvironmentEstimator | None = None
    estimate_period_s: float = 0.01
    reference_amplitude_m: float = 0.0
    motion_start_s: float = 0.0
    """Start of the operator's motion, s."""
    free_motion_end_s: float = math.inf
    """End of the free-motion segment (first contact of the scenario), s."""
    settings: dict[str, object] = field(default_factory=dict)


SIGNALS = (
    "t",
    "q_m", "v_m", "f_m", "u_m", "f_operator",
    "q_s", "v_s", "f_s", "u_s", "f_environment", "echo",
    "q_s_hat", "v_s_hat", "f_s_hat",
    "master_safe", "slave_safe",
)
"""Logged per control period. f_m, f_s: RFOB; f_operator, f_environment: ground truth in
DESIGN's sign (f_operator = force the master exerts on the hand); q_s_hat, v_s_hat, f_s_hat:
what the master used for the slave; echo: master time of the command the slave applied."""


@dataclass
class Recording:
    """The logged signals (numpy arrays by name), estimates, and run facts."""

    setup: Setup
    signals: dict[str, np.ndarray]
    estimates: list[EnvironmentEstimate]
    wall_seconds: float

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def run(setup: Setup, progress: Progress | None = None) -> Recording:
    """Run the closed loop for `setup.duration_s`; see the module docstring for the order."""
    dt = setup.dt
    steps = round(setup.duration_s / dt)
    md, sd = setup.master_device, setup.slave_device
    master, slave = setup.master, setup.slave
    fwd, bwd, env_line = setup.forward, setup.backward, setup.environment
    estimator = setup.estimator
    estimate_every = max(1, round(setup.estimate_period_s / dt))
    log: dict[str, list[float]] = {name: [] for name in SIGNALS}
    cols = [log[name].append for name in SIGNALS]
    (l_t, l_qm, l_vm, l_fm, l_um, l_fop, l_qs, l_vs, l_fs, l_us, l_fenv, l_echo,
     l_qh, l_vh, l_fh, l_msafe, l_ssafe) = cols
    estimates: list[EnvironmentEstimate] = []
    nan = math.nan
    report_every = max(1, steps // 20)
    m_read, s_read = md.read(), sd.read()
    start = time.perf_counter()
    for k in range(steps):
        t = k * dt
        for command in fwd.pop_due(t):
            slave.on_command(command, t)
        for state in bwd.pop_due(t):
            master.on_slave_state(state, t)
        if env_line is not None:
            for estimate in env_line.pop_due(t):
                master.on_environment(estimate, t)

        m_sample = m_read.sample
        s_sample = s_read.sample
        m_out = master.step(m_sample)
        s_out = slave.step(s_sample)
        if m_out is None or s_out is None:
            raise RuntimeError("simulated device produced a non-finite sample")
        if m_out.slave_command is not None:
            fwd.push(m_out.slave_command, t)
        bwd.push(s_out.state, t)
        if estimator is not None:
            estimator.update(s_out.state)
            if env_line is not None and k % estimate_every == 0:
                estimate = estimator.estimate(t)
                estimates.append(estimate)
                env_line.push(estimate, t)

        l_t(t)
        l_qm(m_sample.position)
        l_vm(m_sample.velocity)
        l_fm(m_out.state.effort)
        l_um(m_out.force_command_n)
        l_fop(m_read.external_force_n)
        l_qs(s_sample.position)
        l_vs(s_sample.velocity)
        l_fs(s_out.state.effort)
        l_us(s_out.force_command_n)
        l_fenv(s_read.external_force_n)
        l_echo(s_out.state.echo_stamp if not s_out.safe else nan)
        l_qh(m_out.slave_position)
        l_vh(m_out.slave_velocity)
        l_fh(m_out.slave_force)
        l_msafe(1.0 if m_out.safe else 0.0)
        l_ssafe(1.0 if s_out.safe else 0.0)

        m_read = md.advance(m_out.force_command_n, dt)
        s_read = sd.advance(s_out.force_command_n, dt)
        if progress is not None and k % report_every == 0:
            progress(t, setup.duration_s)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(setup.duration_s, setup.duration_s)
    signals = {name: np.asarray(values, dtype=float) for name, values in log.items()}
    return Recording(setup, signals, estimates, wall)
