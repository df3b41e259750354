"""The thesis' experiments as runnable scenarios (thesis ch. 6, DESIGN §5).

Every scenario is a set of default settings over one table of keys (`SETTINGS`), and a builder
that composes the simulated devices, the site controllers and the delay lines from them.
Timelines are in seconds of simulated time. The operator's reference is at rest until
`motion_start` (the link is up by then: one round trip), then q_ref = A (1 − cos 2πf(t − t₀)),
so no scenario starts with a jump.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np
from teleop_bringup.experiment.node_parameters import (
    ESTIMATOR,
    MASTER,
    MASTER_SIM,
    SLAVE,
    SLAVE_SIM,
    node_parameters,
    node_values,
)
from teleop_bringup.experiment.runner import Setup
from teleop_bringup.experiment.settings import (
    Setting,
    SettingTable,
    Value,
    network_settings,
    network_spec,
)
from teleop_channel.delay_line import DelayLine
from teleop_channel.delay_models import build_delay_model
from teleop_core.control.bilateral import BilateralGains, MotionGains
from teleop_core.errors import ConfigError
from teleop_core.estimation.contact_models import CONTACT_MODELS
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N
from teleop_core.estimation.estimator import (
    STANDSTILL_SPEED_M_S,
    EnvironmentEstimator,
)
from teleop_core.estimation.rls import ESTIMATORS
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.site import STALE_TIMEOUT_S
from teleop_estimator.config import environment_estimator
from teleop_master.config import master_config as build_master_config
from teleop_master.config import rendering_config
from teleop_master.controller import (
    ControlMode,
    ForceFeedback,
    MasterController,
    RenderPoint,
)
from teleop_master.rendering import EstimatedEnvironment, RenderingConfig
from teleop_sim.config import simulated_site
from teleop_sim.environments import MATERIALS, Environment, scenario_environment
from teleop_sim.operators import (
    REFERENCE_KINDS,
    Reference,
    operator_reference,
)
from teleop_slave.config import slave_config
from teleop_slave.controller import SlaveController

RENDERING_SOURCES = ("estimate", "ground_truth")
"""`rendering.source`: the slave's estimate through the backward path, or the true material."""

SIM_RATE_HZ = 5000.0
"""Integration rate of the simulated devices (the thesis rig's 5 kHz)."""


def _gain_settings(prefix: str, gains: object, unit_doc: str) -> list[Setting]:
    return [
        Setting(f"{prefix}.{f.name}", float(getattr(gains, f.name)), f"{unit_doc} {f.name}", 0.0)
        for f in fields(gains)  # type: ignore[arg-type]
    ]


SETTINGS = SettingTable(
    [
        Setting("duration", 8.0, "simulated time (s)", 0.01, 600.0),
        Setting("seed", 1, "seed of every random generator of the run", 0, 2**31 - 1),
        Setting("control_rate_hz", 5000.0, "controller rate (Hz); the devices run at 5 kHz",
                100.0, SIM_RATE_HZ),
        Setting("mode", "bilateral", "master law", choices=tuple(ControlMode)),
        Setting("predictor", True, "observer-predictor (4.19-4.26) on the delayed slave"),
        Setting("force_feedback", "delayed", "slave force reflected to the operator",
                choices=tuple(ForceFeedback)),
        Setting("render_point", "predicted", "where the local model is evaluated",
                choices=tuple(RenderPoint)),
        Setting("material", "hard_sponge", "environment material after contact_start",
                choices=tuple(MATERIALS)),
        Setting("hard_material", "", "material replacing `material` at hard_start ('' none)",
                choices=("", *MATERIALS)),
        Setting("contact_position", 0.015, "environment surface position q_e (m)", -0.04, 0.04),
        Setting("contact_start", 3.0, "time the environment appears (s)", 0.0, 600.0),
        Setting("hard_start", 6.0, "time hard_material replaces material (s)", 0.0, 600.0),
        Setting("backing_material", "", "material behind `material`, reached in mid-contact "
                "('' none)", choices=("", *MATERIALS)),
        Setting("backing_depth", 0.004, "depth of the backing surface behind q_e (m)",
                0.0, 0.04),
        Setting("reference", "cosine", "operator reference: A(1-cos), repeated steps 0→2A, "
                "or band-limited random around A", choices=REFERENCE_KINDS),
        Setting("motion_start", 1.0, "time the operator starts to move (s)", 0.0, 600.0),
        Setting("amplitude", 0.01, "operator reference amplitude A (m): q_ref = A(1-cos)",
                0.0, 0.02),
        Setting("frequency", 0.5, "operator reference frequency (Hz)", 0.01, 10.0),
        Setting("operator.stiffness", 400.0, "hand stiffness K_h (N/m)", 0.0, 1e5),
        Setting("operator.damping", 20.0, "hand damping B_h (N s/m)", 0.0, 1e4),
        Setting("dob_cutoff", 1000.0, "DOB bandwidth g (rad/s)", 1.0, 1e4),
        Setting("rfob_cutoff", 500.0, "RFOB bandwidth g_r (rad/s)", 1.0, 1e4),
        Setting("predictor_cutoff", 20.0, "network-disturbance filter g_nw (rad/s)", 0.1, 1e4),
        Setting("stale_timeout", STALE_TIMEOUT_S, "link watchdog on both sites (s)", 0.001, 10.0),
        Setting("passivity", False, "time-domain passivity observer/controller on the master"),
        Setting("estimator.model", "spring_damper", "contact model fitted at the slave and "
                "rendered at the master", choices=tuple(CONTACT_MODELS)),
        Setting("estimator.estimator", "rls", "RLS variant", choices=tuple(ESTIMATORS)),
        Setting("estimator.forgetting", 0.999, "forgetting factor λ", 1e-6, 1.0),
        Setting("estimator.directional_forgetting", True, "forget only along the regressor "
                "(rls, averaged_rls): no wind-up in static contact"),
        Setting("estimator.window", 0, "window r (averaged / sliding); 0 = its default",
                0, 100000),
        Setting("estimator.contact_threshold", DEFAULT_THRESHOLD_N,
                "contact detection threshold (N)", 1e-6, 100.0),
        Setting("estimator.standstill_speed", 0.0, "rows slower than this are not fed: at rest "
                "the RFOB force carries the stiction (m/s; 0 = all)", 0.0, 1.0),
        Setting("estimator.force_lag", True, "match the RFOB lag in the regressors"),
        Setting("estimator.contact_latch", "refined", "contact position: refined by a joint "
                "affine fit, or the thesis' threshold crossing", choices=("refined", "crossing")),
        Setting("estimate_period", 0.01, "period of /slave/environment (s)", 0.0002, 1.0),
        Setting("rendering.source", "estimate", "what the master renders (force_feedback "
                "local): the slave's delayed estimate, or the true material from the start (a "
                "reference: the best any estimate could do)", choices=RENDERING_SOURCES),
        Setting("rendering.smoothing", 0.05, "time constant of the rendered-θ update (s)",
                0.0, 10.0),
        *_gain_settings("bilateral", BilateralGains(), "bilateral gain"),
        *_gain_settings("motion", MotionGains(), "motion gain"),
        *network_settings(),
    ]
)


@dataclass(frozen=True)
class Scenario:
    """A named experiment: defaults over `SETTINGS` and the facts its metrics need."""

    name: str
    summary: str
    defaults: Mapping[str, Value]

    def resolve(self, assignments: list[str]) -> dict[str, Value]:
        """Scenario defaults overlaid with `key=value` assignments (ConfigError on bad input)."""
        return SETTINGS.resolve(assignments, self.defaults)

    def build(self, values: Mapping[str, Value]) -> Setup:
        """Compose the run from resolved settings."""
        return build_teleoperation(self.name, values)


_LOCAL_FEEDBACK: dict[str, Value] = {
    "duration": 12.0, "delay": 0.3, "mode": "bilateral", "predictor": True,
    "force_feedback": "local", "estimator.model": "spring_damper_affine",
    "estimator.standstill_speed": STANDSTILL_SPEED_M_S, "contact_start": 0.0,
    "contact_position": 0.01,
    "motion_start": 1.0, "bilateral.force_damping": 10.0, "bilateral.force_gain": 8.0,
}
"""Common settings of the 6.2.5 experiments: 300 ms each way, estimator at the slave. The
contact model is the affine spring-damper F = k q + b q̇ + c, whose surface q_e = −c/k is fitted
with k and b (docs/teleoperation.md: on the hardening sponges the latched model (5.8) misplaced
the surface by up to 2 mm; `--set estimator.model=spring_damper` restores the thesis' model),
and rows at standstill are not fed (the sponges' 1-2 N contacts against the RFOB's ±0.35 N of
stiction at rest)."""

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "thesis-6.2.1",
            "bilateral control without delay (4.17/4.18): free motion, then contact from 3 s",
            {"duration": 8.0, "delay": 0.0, "mode": "bilateral", "predictor": False,
             "force_feedback": "delayed", "material": "stiff_rubber", "contact_start": 3.0},
        ),
        Scenario(
            "thesis-6.2.2",
            "motion control with 300 ms each way (4.19-4.27): free until 3 s, soft "
            "environment, hard environment after 6 s",
            {"duration": 9.0, "delay": 0.3, "mode": "motion", "predictor": True,
             "force_feedback": "none", "material": "soft_sponge", "hard_material": "stiff_rubber",
             "contact_start": 3.0, "hard_start": 6.0, "motion_start": 1.5,
             "frequency": 2.0 / 3.0},
        ),
        Scenario(
            "thesis-6.2.5-1",
            "delay + local force feedback (4.28-4.36), soft sponge, repeated pushes",
            {**_LOCAL_FEEDBACK, "material": "soft_sponge", "reference": "steps",
             "amplitude": 0.01, "frequency": 0.25},
        ),
        Scenario(
            "thesis-6.2.5-2",
            "delay + local force feedback, medium sponge, free and contact motion alternating",
            {**_LOCAL_FEEDBACK, "material": "medium_sponge", "reference": "cosine",
             "frequency": 0.5},
        ),
        Scenario(
            "thesis-6.2.5-3",
            "delay + local force feedback, hard sponge, random position reference",
            {**_LOCAL_FEEDBACK, "material": "hard_sponge", "reference": "random",
             "frequency": 0.5},
        ),
        Scenario(
            "material-change",
            "beyond the thesis: soft sponge on stiff rubber, reached in mid-contact 4 mm below "
            "the surface; local force feedback, passivity layer on (compare --set passivity=off)",
            {**_LOCAL_FEEDBACK, "material": "soft_sponge", "backing_material": "stiff_rubber",
             "backing_depth": 0.004, "reference": "cosine", "frequency": 0.5,
             "passivity": True},
        ),
    )
}


def scenario(name: str) -> Scenario:
    """Scenario by name; ConfigError listing the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ConfigError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}") from None


def _reference(values: Mapping[str, Value], rng: np.random.Generator) -> Reference:
    """The operator's intended motion, starting at rest at 0 (before the Delayed shift)."""
    return operator_reference(str(values["reference"]), float(values["amplitude"]),
                              float(values["frequency"]), float(values["duration"]), rng)


def _environment(values: Mapping[str, Value]) -> Environment:
    return scenario_environment(
        str(values["material"]),
        float(values["contact_position"]),
        contact_start=float(values["contact_start"]),
        hard_material=str(values["hard_material"]),
        hard_start=float(values["hard_start"]),
        backing_material=str(values["backing_material"]),
        backing_depth=float(values["backing_depth"]),
    )


def _ground_truth(values: Mapping[str, Value]) -> tuple[RenderingConfig, EnvironmentEstimate]:
    """The slave's true material as a rendered model and the one estimate that sets it.

    Kelvin–Voigt materials are the spring-damper model (5.9 without mass), Hunt–Crossley ones
    the hunt_crossley model with the material's exponent; the surface is the true q_e.
    """
    if values["hard_material"] or values["backing_material"]:
        raise ConfigError("rendering.source=ground_truth needs one material: the true "
                          "environment of hard_material or backing_material is not one model")
    preset = MATERIALS[str(values["material"])]
    params = {"stiffness": preset.stiffness, "damping": preset.damping}
    if preset.model == "kelvin_voigt":
        config = RenderingConfig(model="spring_damper", smoothing_s=0.0)
    else:
        config = RenderingConfig(model="hunt_crossley",
                                 model_options={"exponent": preset.exponent}, smoothing_s=0.0)
    truth = EnvironmentEstimate(0.0, config.model, params, float(values["contact_position"]),
                                False, {})
    return config, truth


def build_teleoperation(name: str, values: Mapping[str, Value]) -> Setup:
    """Master with a hand tracking q_ref, slave against a scheduled environment, two delay lines."""
    rate = float(values["control_rate_hz"])
    ratio = SIM_RATE_HZ / rate
    if abs(ratio - round(ratio)) > 1e-9:
        raise ConfigError(f"control_rate_hz={rate:g}: must divide {SIM_RATE_HZ:g} Hz")
    dt = 1.0 / rate
    seed = int(values["seed"])
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]
    amplitude = float(values["amplitude"])
    motion_start = float(values["motion_start"])
    # The devices, the controllers, the estimator and the rendering are built from the nodes'
    # parameters through the nodes' own builders (one configuration source per role).
    params = node_parameters(values)
    master_device, _ = simulated_site(node_values(params, MASTER_SIM))
    slave_device, _ = simulated_site(node_values(params, SLAVE_SIM))
    master_values = node_values(params, MASTER)
    master_config = build_master_config(master_values)
    feedback = master_config.force_feedback
    estimator: EnvironmentEstimator | None = None
    environment_line: DelayLine[EnvironmentEstimate] | None = None
    renderer: EstimatedEnvironment | None = None
    truth: EnvironmentEstimate | None = None
    if feedback is ForceFeedback.LOCAL and values["rendering.source"] == "ground_truth":
        config, truth = _ground_truth(values)
        renderer = EstimatedEnvironment(config)
    elif feedback is ForceFeedback.LOCAL:
        estimator = environment_estimator(node_values(params, ESTIMATOR))
        environment_line = DelayLine(build_delay_model(network_spec(values, "backward")), rngs[5])
        rendering = rendering_config(master_values)
        assert rendering is not None
        renderer = EstimatedEnvironment(rendering)
    master = MasterController(master_config, renderer)
    if truth is not None:
        master.on_environment(truth, 0.0)
    slave = SlaveController(slave_config(node_values(params, SLAVE)))
    forward: DelayLine[JointSample] = DelayLine(
        build_delay_model(network_spec(values, "forward")), rngs[2]
    )
    backward: DelayLine[JointSample] = DelayLine(
        build_delay_model(network_spec(values, "backward")), rngs[3]
    )
    contact = float(values["contact_start"])
    return Setup(
        scenario=name,
        duration_s=float(values["duration"]),
        dt=dt,
        master_device=master_device,
        slave_device=slave_device,
        master=master,
        slave=slave,
        forward=forward,
        backward=backward,
        environment=environment_line,
        estimator=estimator,
        estimate_period_s=node_values(params, ESTIMATOR).get_float("publish_period"),
        reference_amplitude_m=amplitude,
        motion_start_s=motion_start,
        free_motion_end_s=contact if contact > 0.0 else math.inf,
        surface_known_at_s=0.0 if truth is not None else math.inf,
        settings=dict(values),
    )

