"""A scenario's settings as the ROS parameters of every node of the live graph.

One configuration source per role: each node package has its parameter table and a
ROS-free builder keyed by the ROS parameter names (`teleop_master.config.master_config`,
`teleop_slave.config.slave_config`, `teleop_estimator.config.environment_estimator`,
`teleop_channel.config`). The offline scenarios do not configure the controllers
themselves: they map their settings to those parameters here and build through the same
builders, so a graph that runs with these parameters runs the same laws as `teleop
experiment` (test/experiment/test_node_parameters.py checks the `default` graph against
thesis-6.2.5-2). `teleop params SCENARIO [--set k=v]` prints them as a ROS 2 params file.

Cross-node rules live here, once: without the observer-predictor (`predictor=off`) there are
no convergence terms (4.25/4.26 belong to its structure), at the master *and* at the slave.
"""

from __future__ import annotations

from collections.abc import Mapping

from teleop_channel.config import PARAMETERS as CHANNEL_PARAMETERS
from teleop_channel.delay_models import DELAY_PARAMETERS
from teleop_core.control.bilateral import BilateralGains
from teleop_core.errors import ConfigError
from teleop_core.parameters import Value, Values, values_of
from teleop_estimator.config import PARAMETERS as ESTIMATOR_PARAMETERS
from teleop_master.config import PARAMETERS as MASTER_PARAMETERS
from teleop_sim.config import PARAMETERS as SIM_PARAMETERS
from teleop_sim.config import validate as validate_site
from teleop_slave.config import PARAMETERS as SLAVE_PARAMETERS

MASTER_SIM = "/master/sim"
SLAVE_SIM = "/slave/sim"
MASTER = "/master/controller"
SLAVE = "/slave/controller"
ESTIMATOR = "/slave/estimator"
CHANNEL = "/channel"

NodeParameters = dict[str, dict[str, Value]]
"""Node name (/ns/name) → parameter → value."""

TABLES = {MASTER_SIM: SIM_PARAMETERS, SLAVE_SIM: SIM_PARAMETERS, MASTER: MASTER_PARAMETERS,
          SLAVE: SLAVE_PARAMETERS, ESTIMATOR: ESTIMATOR_PARAMETERS, CHANNEL: CHANNEL_PARAMETERS}
"""Parameter tables of the nodes whose configuration the offline runner builds."""


def node_parameters(values: Mapping[str, Value]) -> NodeParameters:
    """The parameters of every node for resolved scenario settings (those the nodes have:
    `live_parameters` refuses settings the live graph cannot reproduce)."""
    v = Values(values)
    predictor = bool(values["predictor"])
    site: dict[str, Value] = {
        "rate_hz": v.get_float("control_rate_hz"),
        "dob_cutoff": v.get_float("dob_cutoff"),
        "rfob_cutoff": v.get_float("rfob_cutoff"),
        "stale_timeout": v.get_float("stale_timeout"),
        "motion.convergence_position":
            v.get_float("motion.convergence_position") if predictor else 0.0,
        "motion.convergence_velocity":
            v.get_float("motion.convergence_velocity") if predictor else 0.0,
    }
    master: dict[str, Value] = {
        **site,
        "mode": values["mode"],
        "predictor": predictor,
        "force_feedback": values["force_feedback"],
        "render_point": values["render_point"],
        "predictor_cutoff": v.get_float("predictor_cutoff"),
        **{f"bilateral.{name}": v.get_float(f"bilateral.{name}")
           for name in BilateralGains.__dataclass_fields__},
        "motion.position_gain": v.get_float("motion.position_gain"),
        "motion.velocity_gain": v.get_float("motion.velocity_gain"),
        "passivity": bool(values["passivity"]),
        "rendering.model": values["estimator.model"],
        "rendering.smoothing": v.get_float("rendering.smoothing"),
    }
    estimator: dict[str, Value] = {
        "model": values["estimator.model"],
        "estimator": values["estimator.estimator"],
        "forgetting": v.get_float("estimator.forgetting"),
        "directional_forgetting": bool(values["estimator.directional_forgetting"]),
        "window": v.get_int("estimator.window"),
        "contact_threshold": v.get_float("estimator.contact_threshold"),
        "contact_latch": values["estimator.contact_latch"],
        "standstill_speed": v.get_float("estimator.standstill_speed"),
        "force_lag": v.get_float("rfob_cutoff") if values["estimator.force_lag"] else 0.0,
        "publish_period": v.get_float("estimate_period"),
    }
    channel: dict[str, Value] = {"seed": v.get_int("seed")}
    for direction in ("forward", "backward"):
        for key, spec in DELAY_PARAMETERS.items():
            value = values[f"{direction}.{key}"]
            channel[f"{direction}.{key}"] = value if isinstance(spec.default, str) else float(
                value)  # type: ignore[arg-type]
    sim = {"rate_hz": v.get_float("control_rate_hz"), "seed": v.get_int("seed")}
    master_sim: dict[str, Value] = {
        **sim, "role": "master", "reference": values["reference"],
        "amplitude": v.get_float("amplitude"), "frequency": v.get_float("frequency"),
        "reference_duration": v.get_float("duration"),
        "motion_start": v.get_float("motion_start"),
        "operator.stiffness": v.get_float("operator.stiffness"),
        "operator.damping": v.get_float("operator.damping"),
    }
    slave_sim: dict[str, Value] = {
        **sim, "role": "slave", "material": values["material"],
        "contact_position": v.get_float("contact_position"),
        "contact_start": v.get_float("contact_start"),
        "hard_material": values["hard_material"], "hard_start": v.get_float("hard_start"),
        "backing_material": values["backing_material"],
        "backing_depth": v.get_float("backing_depth"),
    }
    return {MASTER_SIM: master_sim, SLAVE_SIM: slave_sim, MASTER: master, SLAVE: site,
            ESTIMATOR: estimator, CHANNEL: channel}


def live_parameters(values: Mapping[str, Value]) -> NodeParameters:
    """`node_parameters`, ConfigError for a scenario the live nodes cannot run as set."""
    if values["rendering.source"] != "estimate":
        raise ConfigError("rendering.source=ground_truth is an offline reference only")
    return node_parameters(values)


def node_values(parameters: NodeParameters, node: str) -> Values:
    """The complete, checked parameter values of `node` (its table's defaults overlaid)."""
    validate = validate_site if TABLES[node] is SIM_PARAMETERS else None
    return Values(values_of(TABLES[node], parameters.get(node, {}), validate))
