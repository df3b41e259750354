"""The master node's parameters and the configuration they build (ROS-free).

`PARAMETERS` is what `teleop_master_node` declares; `master_config` and `rendering_config`
turn a mapping of those names into the `MasterController` configuration. The node builds its
controller with them from its ROS parameters, the offline scenarios from their settings
(`teleop_bringup.experiment.scenarios`), so both run the same law from the same names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from teleop_core.control.bilateral import BilateralGains, MotionGains
from teleop_core.device import LM2070
from teleop_core.estimation.contact_models import CONTACT_MODELS
from teleop_core.parameters import Param, Value, Values
from teleop_core.site_parameters import site_config, site_parameters

from teleop_master.controller import ControlMode, ForceFeedback, MasterConfig, RenderPoint
from teleop_master.rendering import RenderingConfig

LAW_FIXED = "switching the law while running is not bumpless"

RENDER_FIXED = "the renderer is built at start-up"

_B = BilateralGains()
_R = RenderingConfig()
_M = MotionGains()

PARAMETERS: list[Param] = [
    *site_parameters(),
    Param("mode", "bilateral", "law: bilateral (4.17/4.18, 4.35/4.36) or motion (4.27)",
          choices=tuple(ControlMode), read_only=True, reason=LAW_FIXED),
    Param("predictor", True, "observer-predictor (4.19-4.26) on the delayed slave",
          read_only=True, reason=LAW_FIXED),
    Param("force_feedback", "delayed", "slave force reflected to the operator",
          choices=tuple(ForceFeedback), read_only=True, reason=LAW_FIXED),
    Param("render_point", "predicted", "where the local environment model is evaluated",
          choices=tuple(RenderPoint), read_only=True, reason=LAW_FIXED),
    Param("predictor_cutoff", 20.0, "network-disturbance filter g_nw (rad/s), 4.21", 0.1, 1e4,
          read_only=True, reason="the filter is discretised at start-up"),
    Param("slave_nominal.mass", LM2070.mass_kg,
          "slave nominal mass A_n (kg) scaling the slave command", 1e-3, 100.0,
          read_only=True, reason="must equal the slave's nominal mass"),
    Param("bilateral.position_weight", _B.position_weight, "C (1/s), 4.10", 0.0, 1e4),
    Param("bilateral.position_rate", _B.position_rate, "K_q (1/s), 4.11", 0.0, 1e4),
    Param("bilateral.force_damping", _B.force_damping, "K_y (1/s), 4.14", 0.0, 1e4),
    Param("bilateral.force_gain", _B.force_gain, "K_f/K_e (1/kg), 4.16", 0.0, 1e4),
    Param("motion.position_gain", _M.position_gain, "K_pos/A_n (1/s²) of 4.27", 0.0, 1e7),
    Param("motion.velocity_gain", _M.velocity_gain, "K_vel/A_n (1/s) of 4.27", 0.0, 1e5),
    Param("passivity", False, "time-domain passivity observer/controller at the operator port",
          read_only=True, reason=LAW_FIXED),
    Param("passivity.max_damping", 200.0, "largest damping the passivity controller adds "
          "(N s/m)", 0.0, 1e5, read_only=True, reason=LAW_FIXED),
    Param("rendering.model", "spring_damper", "contact model of the estimates (force_feedback "
          "local; must match the estimator's)", choices=tuple(CONTACT_MODELS), read_only=True,
          reason=RENDER_FIXED),
    Param("rendering.smoothing", _R.smoothing_s, "time constant of the rendered-θ update (s)",
          0.0, 10.0, read_only=True, reason=RENDER_FIXED),
    Param("rendering.tank_initial", _R.tank_initial_j, "initial energy of the rendering tank "
          "(J)", 0.0, 100.0, read_only=True, reason=RENDER_FIXED),
    Param("rendering.tank_max", _R.tank_max_j, "capacity of the rendering tank (J)", 0.0,
          100.0, read_only=True, reason=RENDER_FIXED),
]


def bilateral_gains(values: Mapping[str, Value]) -> BilateralGains:
    """The `bilateral.*` gains (4.10-4.16)."""
    return BilateralGains(**{
        name: float(values[f"bilateral.{name}"])  # type: ignore[arg-type]
        for name in ("position_weight", "position_rate", "force_damping", "force_gain")
    })


def motion_gains(values: Mapping[str, Value]) -> MotionGains:
    """The `motion.*` gains (4.25-4.27)."""
    return MotionGains(**{
        name: float(values[f"motion.{name}"])  # type: ignore[arg-type]
        for name in ("position_gain", "velocity_gain", "convergence_position",
                     "convergence_velocity")
    })


def master_config(p: Values) -> MasterConfig:
    """The controller configuration of these parameter values."""
    dt, nominal, observers = site_config(p)
    return MasterConfig(
        dt=dt,
        nominal=nominal,
        slave_nominal=replace(nominal, mass_kg=p.get_float("slave_nominal.mass")),
        observers=observers,
        mode=ControlMode(p.get_str("mode")),
        predictor=p.get_bool("predictor"),
        force_feedback=ForceFeedback(p.get_str("force_feedback")),
        render_point=RenderPoint(p.get_str("render_point")),
        bilateral=bilateral_gains(p.values),
        motion=motion_gains(p.values),
        predictor_cutoff_rad_s=p.get_float("predictor_cutoff"),
        stale_timeout_s=p.get_float("stale_timeout"),
        passivity=p.get_bool("passivity"),
        passivity_max_damping_n_s_per_m=p.get_float("passivity.max_damping"),
    )


def rendering_config(p: Values) -> RenderingConfig | None:
    """The local rendering of the estimate (force_feedback local), else None."""
    if ForceFeedback(p.get_str("force_feedback")) is not ForceFeedback.LOCAL:
        return None
    return RenderingConfig(
        model=p.get_str("rendering.model"),
        smoothing_s=p.get_float("rendering.smoothing"),
        tank_initial_j=p.get_float("rendering.tank_initial"),
        tank_max_j=p.get_float("rendering.tank_max"),
    )
