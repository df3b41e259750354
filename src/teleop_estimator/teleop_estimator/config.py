"""The estimator node's parameters and the estimator they build (ROS-free).

`PARAMETERS` is what `teleop_estimator_node` declares; `environment_estimator` builds the
`EnvironmentEstimator` of a mapping of those names, for the node and the offline scenarios.
"""

from __future__ import annotations

from teleop_core.estimation.contact_models import CONTACT_MODELS
from teleop_core.estimation.detection import DEFAULT_THRESHOLD_N
from teleop_core.estimation.estimator import EnvironmentEstimator, make_environment_estimator
from teleop_core.estimation.rls import ESTIMATORS
from teleop_core.parameters import Param, Values

RESTART = "changing the estimator restarts the estimation: restart the node"

PARAMETERS: list[Param] = [
    Param("model", "spring_damper", "contact model (5.7-5.9 and variants)",
          choices=tuple(CONTACT_MODELS), read_only=True, reason=RESTART),
    Param("estimator", "rls", "least-squares estimator (5.11-5.18)", choices=tuple(ESTIMATORS),
          read_only=True, reason=RESTART),
    Param("forgetting", 0.999, "forgetting factor λ (rls, averaged_rls)", 0.5, 1.0,
          read_only=True, reason=RESTART),
    Param("directional_forgetting", True, "forget only along the regressor (rls, averaged_rls; "
          "no wind-up in static contact)", read_only=True, reason=RESTART),
    Param("window", 0, "window r in samples (averaged_rls, sliding_window_rls; 0 = default)",
          0, 1_000_000, read_only=True, reason=RESTART),
    Param("contact_threshold", DEFAULT_THRESHOLD_N, "contact when the RFOB force exceeds this (N)",
          1e-3, 100.0, read_only=True, reason=RESTART),
    Param("contact_latch", "refined", "contact position q_e: the threshold crossing (thesis) "
          "or refined by the model fit", choices=("crossing", "refined"), read_only=True,
          reason=RESTART),
    Param("standstill_speed", 0.0, "rows slower than this are not fed: at rest the RFOB force "
          "carries the stiction (m/s; 0 = all)", 0.0, 1.0, read_only=True, reason=RESTART),
    Param("force_lag", 500.0, "RFOB bandwidth g_r for filter matching (rad/s; 0 = off)", 0.0,
          1e5, read_only=True, reason=RESTART),
    Param("publish_period", 0.01, "period of /slave/environment in sample time (s)", 1e-4,
          10.0),
]


def environment_estimator(p: Values) -> EnvironmentEstimator:
    """The estimator of these parameter values (λ only where the estimator forgets)."""
    window = p.get_int("window")
    force_lag = p.get_float("force_lag")
    estimator_name = p.get_str("estimator")
    return make_environment_estimator(
        p.get_str("model"),
        estimator_name,
        forgetting=p.get_float("forgetting") if estimator_name != "sliding_window_rls"
        else None,
        window=window or None,
        directional_forgetting=p.get_bool("directional_forgetting"),
        contact_threshold_n=p.get_float("contact_threshold"),
        force_lag_rad_s=force_lag if force_lag > 0.0 else None,
        contact_latch=p.get_str("contact_latch"),
        standstill_speed_m_s=p.get_float("standstill_speed"),
    )
