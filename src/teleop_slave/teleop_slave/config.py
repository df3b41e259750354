"""The slave node's parameters and the configuration they build (ROS-free).

`PARAMETERS` is what `teleop_slave_node` declares; `slave_config` turns a mapping of those
names into the `SlaveController` configuration, for the node and for the offline scenarios.
"""

from __future__ import annotations

from dataclasses import replace

from teleop_core.control.bilateral import MotionGains
from teleop_core.parameters import Param, Values
from teleop_core.site_parameters import site_config, site_parameters

from teleop_slave.controller import SlaveConfig

_DEFAULT = SlaveConfig(dt=1e-3)

PARAMETERS: list[Param] = [
    *site_parameters(),
    Param("hold_stiffness", _DEFAULT.hold_stiffness, "safe-state position gain (1/s²)",
          0.0, 1e6),
    Param("hold_damping", _DEFAULT.hold_damping, "safe-state velocity gain (1/s)", 0.0, 1e4),
    Param("hold_force_limit", _DEFAULT.hold_force_limit_n, "safe-state force bound (N)",
          0.0, 1e3),
]


def slave_config(p: Values) -> SlaveConfig:
    """The controller configuration of these parameter values."""
    dt, nominal, observers = site_config(p)
    convergence = replace(
        MotionGains(),
        convergence_position=p.get_float("motion.convergence_position"),
        convergence_velocity=p.get_float("motion.convergence_velocity"),
    )
    return SlaveConfig(
        dt=dt, nominal=nominal, observers=observers, convergence=convergence,
        stale_timeout_s=p.get_float("stale_timeout"),
        hold_stiffness=p.get_float("hold_stiffness"),
        hold_damping=p.get_float("hold_damping"),
        hold_force_limit_n=p.get_float("hold_force_limit"),
    )
