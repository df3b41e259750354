"""Parameters both site controllers (master, slave) declare, and what they configure."""

from __future__ import annotations

from dataclasses import replace

from teleop_core.control.bilateral import MotionGains
from teleop_core.control.observers import FrictionModel
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.parameters import Param, Values
from teleop_core.site import STALE_TIMEOUT_S, ObserverConfig

OBSERVERS_FIXED = "the observers are discretised at start-up"
NOMINAL_FIXED = "the nominal model is fixed at start-up"
CONVERGENCE_FIXED = "must equal the other site's value and the predictor's model"


def site_parameters() -> list[Param]:
    """Parameters both site controllers declare: rate, observers, nominal model, watchdog."""
    return [
        Param("rate_hz", 1000.0, "control rate = device rate (Hz); dt = 1/rate_hz", 10.0,
              10_000.0, read_only=True, reason="the controller is discretised for it"),
        Param("dob_cutoff", ObserverConfig().dob_cutoff_rad_s, "DOB bandwidth g (rad/s), 4.5",
              1.0, 1e4, read_only=True, reason=OBSERVERS_FIXED),
        Param("rfob_cutoff", ObserverConfig().rfob_cutoff_rad_s,
              "RFOB bandwidth g_r (rad/s), 4.7", 1.0, 1e4, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("friction.coulomb", LM2070.coulomb_friction_n,
              "nominal Coulomb friction the RFOB removes (N)", 0.0, 100.0, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("friction.viscous", LM2070.viscous_friction_n_s_per_m,
              "nominal viscous friction the RFOB removes (N s/m)", 0.0, 1e4, read_only=True,
              reason=OBSERVERS_FIXED),
        Param("nominal.mass", LM2070.mass_kg, "nominal moving mass A_n (kg)", 1e-3, 100.0,
              read_only=True, reason=NOMINAL_FIXED),
        Param("nominal.force_limit", LM2070.force_limit_n, "actuator force saturation (N)",
              1e-3, 1e4, read_only=True, reason=NOMINAL_FIXED),
        Param("stale_timeout", STALE_TIMEOUT_S,
              "remote link watchdog: safe state when nothing arrived for this long (s)",
              0.001, 10.0),
        Param("motion.convergence_position", MotionGains().convergence_position,
              "K_cp/A_n (1/s²) of the convergence terms 4.25/4.26", 0.0, 1e7, read_only=True,
              reason=CONVERGENCE_FIXED),
        Param("motion.convergence_velocity", MotionGains().convergence_velocity,
              "K_cd/A_n (1/s) of the convergence terms 4.25/4.26", 0.0, 1e5, read_only=True,
              reason=CONVERGENCE_FIXED),
        Param("joint", "", "joint name in the messages ('' = the site name)", read_only=True,
              reason="names the messages"),
    ]


def site_config(p: Values) -> tuple[float, DeviceParameters, ObserverConfig]:
    """(dt, nominal device, observer configuration) from the `site_parameters` values."""
    nominal = replace(LM2070, mass_kg=p.get_float("nominal.mass"),
                      force_limit_n=p.get_float("nominal.force_limit"))
    observers = ObserverConfig(
        dob_cutoff_rad_s=p.get_float("dob_cutoff"),
        rfob_cutoff_rad_s=p.get_float("rfob_cutoff"),
        friction=FrictionModel(p.get_float("friction.coulomb"), p.get_float("friction.viscous")),
    )
    return 1.0 / p.get_float("rate_hz"), nominal, observers
