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
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from teleop_channel.delay_line import DelayLine
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_master.controller import ForceFeedback, MasterController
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
    surface_known_at_s: float = math.inf
    """Time the master has a surface from before the run (ground-truth rendering: 0), s."""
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

_ROW = struct.Struct(f"{len(SIGNALS) - 1}d")
"""Binary layout of the signals of one period (t excluded: it is k·dt)."""


@dataclass
class Recording:
    """The logged signals (numpy arrays by name), estimates, and run facts."""

    setup: Setup
    signals: dict[str, np.ndarray]
    estimates: list[EnvironmentEstimate]
    wall_seconds: float
    surface_known_at_s: float = math.inf
    """Time the master first had information on the environment (s; inf: never, or not
    recorded): the first estimate with a contact surface and a positive stiffness (local
    feedback), or the first slave force above the contact threshold (delayed feedback)."""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def renders_surface(estimate: EnvironmentEstimate) -> bool:
    """The estimate gives the master a surface with a positive stiffness to render."""
    return math.isfinite(estimate.contact_position) and estimate.parameters.get(
        "stiffness", 0.0) > 0.0


def run(setup: Setup, progress: Progress | None = None) -> Recording:
    """Run the closed loop for `setup.duration_s`; see the module docstring for the order."""
    dt = setup.dt
    steps = round(setup.duration_s / dt)
    md, sd = setup.master_device, setup.slave_device
    master, slave = setup.master, setup.slave
    fwd, bwd, env_line = setup.forward, setup.backward, setup.environment
    estimator = setup.estimator
    estimate_every = max(1, round(setup.estimate_period_s / dt))
    rows = bytearray()  # one packed row of doubles per period: all signals but t
    pack_row = _ROW.pack
    estimates: list[EnvironmentEstimate] = []
    known_at = setup.surface_known_at_s
    watch_force = master.config.force_feedback is ForceFeedback.DELAYED
    report_every = max(1, steps // 20)
    # Bound methods: the loop below runs at the control rate.
    fwd_push, fwd_pop, bwd_push, bwd_pop = fwd.push, fwd.pop_due, bwd.push, bwd.pop_due
    on_command, on_slave_state = slave.on_command, master.on_slave_state
    master_step, slave_step = master.step, slave.step
    m_advance, s_advance = md.advance_sample, sd.advance_sample
    m_sample, _, _, f_operator = md.read()
    s_sample, _, _, f_environment = sd.read()
    start = time.perf_counter()
    for k in range(steps):
        t = k * dt
        for command in fwd_pop(t):
            on_command(command, t)
        for state in bwd_pop(t):
            on_slave_state(state, t)
            if watch_force and state[3] > DEFAULT_THRESHOLD_N and known_at == math.inf:
                known_at = t
        if env_line is not None:
            for estimate in env_line.pop_due(t):
                master.on_environment(estimate, t)
                if known_at == math.inf and renders_surface(estimate):
                    known_at = t

        m_out = master_step(m_sample)
        s_out = slave_step(s_sample)
        if m_out is None or s_out is None:
            raise RuntimeError("simulated device produced a non-finite sample")
        u_m, m_state, slave_command, q_s_hat, v_s_hat, f_s_hat, m_safe = m_out
        u_s, s_state, s_safe = s_out
        if slave_command is not None:
            fwd_push(slave_command, t)
        bwd_push(s_state, t)
        if estimator is not None:
            estimator.update(s_state)
            if env_line is not None and k % estimate_every == 0:
                estimate = estimator.estimate(t)
                estimates.append(estimate)
                env_line.push(estimate, t)

        _, q_m, v_m, f_m, _ = m_state  # the device's q, q̇ and the RFOB force
        _, q_s, v_s, f_s, echo = s_state  # echo is NaN while the slave is safe
        rows += pack_row(  # in SIGNALS order; the safe flags are packed as 1.0 / 0.0
            q_m, v_m, f_m, u_m, f_operator, q_s, v_s, f_s, u_s, f_environment, echo,
            q_s_hat, v_s_hat, f_s_hat, m_safe, s_safe,
        )

        m_sample = m_advance(u_m, dt)
        s_sample = s_advance(u_s, dt)
        f_operator, f_environment = md.external_force_n, sd.external_force_n
        if progress is not None and k % report_every == 0:
            progress(t, setup.duration_s)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(setup.duration_s, setup.duration_s)
    table = np.frombuffer(rows, dtype=float).reshape(steps, len(SIGNALS) - 1)
    signals = {"t": np.arange(steps) * dt}  # the loop's k·dt, bit for bit
    signals.update((name, table[:, i].copy()) for i, name in enumerate(SIGNALS[1:]))
    return Recording(setup, signals, estimates, wall, known_at)
