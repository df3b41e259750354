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


def _float(values: Mapping[str, Value], key: str) -> float:
    value = values[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"setting {key} = {value!r} is not a number")
    return float(value)


def _int(values: Mapping[str, Value], key: str) -> int:
    value = values[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"setting {key} = {value!r} is not an integer")
    return value


def node_parameters(values: Mapping[str, Value]) -> NodeParameters:
    """The parameters of every node for resolved scenario settings (those the nodes have:
    `live_parameters` refuses settings the live graph cannot reproduce)."""
    predictor = bool(values["predictor"])
    site: dict[str, Value] = {
        "rate_hz": _float(values, "control_rate_hz"),
        "dob_cutoff": _float(values, "dob_cutoff"),
        "rfob_cutoff": _float(values, "rfob_cutoff"),
        "stale_timeout": _float(values, "stale_timeout"),
        "motion.convergence_position":
            _float(values, "motion.convergence_position") if predictor else 0.0,
        "motion.convergence_velocity":
            _float(values, "motion.convergence_velocity") if predictor else 0.0,
    }
    master: dict[str, Value] = {
        **site,
        "mode": values["mode"],
        "predictor": predictor,
        "force_feedback": values["force_feedback"],
        "render_point": values["render_point"],
        "predictor_cutoff": _float(values, "predictor_cutoff"),
        **{f"bilateral.{name}": _float(values, f"bilateral.{name}")
           for name in BilateralGains.__dataclass_fields__},
        "motion.position_gain": _float(values, "motion.position_gain"),
        "motion.velocity_gain": _float(values, "motion.velocity_gain"),
        "passivity": bool(values["passivity"]),
        "rendering.model": values["estimator.model"],
        "rendering.smoothing": _float(values, "rendering.smoothing"),
    }
    estimator: dict[str, Value] = {
        "model": values["estimator.model"],
        "estimator": values["estimator.estimator"],
        "forgetting": _float(values, "estimator.forgetting"),
        "directional_forgetting": bool(values["estimator.directional_forgetting"]),
        "window": _int(values, "estimator.window"),
        "contact_threshold": _float(values, "estimator.contact_threshold"),
        "contact_latch": values["estimator.contact_latch"],
        "standstill_speed": _float(values, "estimator.standstill_speed"),
        "force_lag": _float(values, "rfob_cutoff") if values["estimator.force_lag"] else 0.0,
        "publish_period": _float(values, "estimate_period"),
    }
    channel: dict[str, Value] = {"seed": _int(values, "seed")}
    for direction in ("forward", "backward"):
        for key, spec in DELAY_PARAMETERS.items():
            value = values[f"{direction}.{key}"]
            channel[f"{direction}.{key}"] = value if isinstance(spec.default, str) else float(
                value)  # type: ignore[arg-type]
    sim = {"rate_hz": _float(values, "control_rate_hz"), "seed": _int(values, "seed")}
    master_sim: dict[str, Value] = {
        **sim, "role": "master", "reference": values["reference"],
        "amplitude": _float(values, "amplitude"), "frequency": _float(values, "frequency"),
        "reference_duration": _float(values, "duration"),
        "motion_start": _float(values, "motion_start"),
        "operator.stiffness": _float(values, "operator.stiffness"),
        "operator.damping": _float(values, "operator.damping"),
    }
    slave_sim: dict[str, Value] = {
        **sim, "role": "slave", "material": values["material"],
        "contact_position": _float(values, "contact_position"),
        "contact_start": _float(values, "contact_start"),
        "hard_material": values["hard_material"], "hard_start": _float(values, "hard_start"),
        "backing_material": values["backing_material"],
        "backing_depth": _float(values, "backing_depth"),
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
