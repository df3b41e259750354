"""The sim node's parameters and the simulated site they build (ROS-free).

`PARAMETERS` is what `teleop_sim_node` declares; `simulated_site` builds the site of a
mapping of those names — the LM2070 plant and its load (the operator at the master, the
scheduled environment at the slave) on scenario time — for the node and for the offline
scenarios, with the same random streams for the same `seed` (`SeedSequence(seed).spawn(6)`:
0 the master's plant, 1 the slave's, 4 the operator's random reference).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from teleop_core.device import LM2070
from teleop_core.parameters import Param, Value, Values

from teleop_sim.environments import MATERIALS, Environment, scenario_environment
from teleop_sim.operators import (
    REFERENCE_KINDS,
    Delayed,
    ImpedanceOperator,
    Load,
    Reference,
    ScenarioClock,
    operator_reference,
)
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice

ROLES = ("master", "slave")
LOAD = "the load is built at start-up"

PARAMETERS: list[Param] = [
    Param("role", "master", "which site: master (operator) or slave (environment)",
          choices=ROLES, read_only=True, reason="fixes the topics and the load"),
    Param("rate_hz", 1000.0, "device period rate: device/state messages per second (Hz)",
          10.0, 5000.0, read_only=True, reason="the controllers are discretised for it"),
    Param("sim_rate_hz", 5000.0, "plant integration rate (Hz); rate_hz must divide it",
          100.0, 50000.0, read_only=True, reason="the plant is discretised for it"),
    Param("seed", 1, "seed of the device noise and random reference (the streams of "
          "`teleop experiment`)",
          0, 2**31 - 1, read_only=True, reason="noise streams are drawn at start-up"),
    Param("force_noise", 0.02, "std of the actuator force ripple (N)", 0.0, 10.0,
          read_only=True, reason="the plant is built at start-up"),
    Param("initial_position", 0.0, "initial position (m)", -0.04, 0.04, read_only=True,
          reason="the plant is built at start-up"),
    Param("command_timeout", 0.05, "zero force when no command came for this long (s)",
          0.001, 10.0),
    Param("setpoint_latency", 0, "device periods a command waits before it is applied: 0 over "
          "the period it arrived in, 1 from the next (a CiA 402 drive in CST applies a "
          "setpoint at the SYNC after it arrives)", 0, 100, read_only=True,
          reason="the setpoint queue is built at start-up"),
    Param("catch_up", 30, "real time, with its controller in the process: a tick that wakes "
          "up to this many periods late runs each of them (state, control, publish), so a "
          "short stall of the process loses no period; later than that, or standalone, it "
          "advances the missed periods in one step under the held command (1: always so)",
          1, 1000),
    Param("publish_clock", False, "publish /clock and run on simulated time", read_only=True,
          reason="the time base cannot change while running"),
    Param("time_scale", 1.0, "simulated seconds per real second with publish_clock", 0.01,
          100.0),
    Param("epoch", 0.0, "ROS time (s) of scenario time 0; 0: the node's start", 0.0),
    Param("joint", "", "joint name in the messages ('' = the role)", read_only=True,
          reason="names the messages"),
    Param("reference", "cosine", "master: operator reference: A(1-cos), repeated steps 0→2A, "
          "or band-limited random around A", choices=REFERENCE_KINDS, read_only=True, reason=LOAD),
    Param("amplitude", 0.01, "master: operator reference amplitude A (m)", 0.0, 0.02,
          read_only=True, reason=LOAD),
    Param("frequency", 0.5, "master: operator reference frequency (Hz)", 0.01, 10.0,
          read_only=True, reason=LOAD),
    Param("reference_duration", 12.0, "master: span of the steps and random references (s)",
          0.1, 3600.0, read_only=True, reason=LOAD),
    Param("motion_start", 1.0, "master: scenario time the operator starts to move (s)",
          0.0, 600.0, read_only=True, reason=LOAD),
    Param("operator.stiffness", 400.0, "master: hand stiffness K_h (N/m)", 0.0, 1e5,
          read_only=True, reason=LOAD),
    Param("operator.damping", 20.0, "master: hand damping B_h (N s/m)", 0.0, 1e4,
          read_only=True, reason=LOAD),
    Param("operator.max_force", 20.0, "master: hand force bound (N)", 0.1, 1e3,
          read_only=True, reason=LOAD),
    Param("material", "medium_sponge", "slave: environment material from contact_start",
          choices=tuple(MATERIALS), read_only=True, reason=LOAD),
    Param("contact_position", 0.015, "slave: environment surface q_e (m)", -0.04, 0.04,
          read_only=True, reason=LOAD),
    Param("contact_start", 0.0, "slave: scenario time the environment appears (s)", 0.0,
          600.0, read_only=True, reason=LOAD),
    Param("hard_material", "", "slave: material replacing `material` at hard_start ('' none)",
          choices=("", *MATERIALS), read_only=True, reason=LOAD),
    Param("hard_start", 6.0, "slave: scenario time hard_material replaces material (s)", 0.0,
          600.0, read_only=True, reason=LOAD),
    Param("backing_material", "", "slave: material behind `material`, reached in mid-contact "
          "('' none)", choices=("", *MATERIALS), read_only=True, reason=LOAD),
    Param("backing_depth", 0.004, "slave: depth of the backing surface behind q_e (m)", 0.0,
          0.04, read_only=True, reason=LOAD),
]


def validate(values: Mapping[str, Value]) -> str | None:
    """Why these values do not make a site, or None."""
    ratio = float(values["sim_rate_hz"]) / float(values["rate_hz"])  # type: ignore[arg-type]
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        return (f"rate_hz = {values['rate_hz']} must divide sim_rate_hz = "
                f"{values['sim_rate_hz']}")
    hard = values["hard_material"]
    if hard and float(values["hard_start"]) <= float(values["contact_start"]):  # type: ignore[arg-type]
        return "hard_start must come after contact_start"
    return None


def _environment(p: Values) -> Environment:
    return scenario_environment(
        p.get_str("material"),
        p.get_float("contact_position"),
        contact_start=p.get_float("contact_start"),
        hard_material=p.get_str("hard_material"),
        hard_start=p.get_float("hard_start"),
        backing_material=p.get_str("backing_material"),
        backing_depth=p.get_float("backing_depth"),
    )


def _reference(p: Values, rng: np.random.Generator) -> Reference:
    """The operator's intended motion from rest at 0, as `teleop experiment` builds it."""
    return operator_reference(p.get_str("reference"), p.get_float("amplitude"),
                              p.get_float("frequency"), p.get_float("reference_duration"), rng)


def _operator(p: Values, rng: np.random.Generator) -> Load:
    return ImpedanceOperator(
        Delayed(_reference(p, rng), p.get_float("motion_start")),
        stiffness=p.get_float("operator.stiffness"),
        damping=p.get_float("operator.damping"),
        max_force=p.get_float("operator.max_force"),
    )


def simulated_site(p: Values) -> tuple[SimulatedDevice, ScenarioClock]:
    """The simulated device of these parameter values and its load's scenario clock."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(p.get_int("seed"))
            .spawn(6)]
    master = p.get_str("role") == "master"
    load = ScenarioClock(_operator(p, rngs[4]) if master else _environment(p))
    motor = LinearMotor(
        LM2070, rate_hz=p.get_float("sim_rate_hz"), rng=rngs[0 if master else 1],
        force_noise_n=p.get_float("force_noise"),
        initial_position_m=p.get_float("initial_position"),
    )
    return SimulatedDevice(motor, load), load
