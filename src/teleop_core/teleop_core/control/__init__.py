"""Discrete-time motion-control blocks of thesis ch. 4, ROS-free.

Observers (DOB 4.5, RFOB 4.7), DOB-based acceleration control, the bilateral laws without
delay (4.10-4.18) and with delay (4.28-4.36), the PD motion law (4.27) and the observer-predictor
for the delayed slave (4.19-4.26). The site controllers in `teleop_master.controller` and
`teleop_slave.controller` compose these; the ROS nodes and the offline runner run those.
"""

from teleop_core.control.acceleration import AccelerationController
from teleop_core.control.bilateral import BilateralGains, MotionGains, bilateral_accelerations
from teleop_core.control.observers import (
    DisturbanceObserver,
    FirstOrderLowPass,
    FrictionModel,
    ReactionForceObserver,
)
from teleop_core.control.predictor import ObserverPredictor

__all__ = [
    "AccelerationController",
    "BilateralGains",
    "DisturbanceObserver",
    "FirstOrderLowPass",
    "FrictionModel",
    "MotionGains",
    "ObserverPredictor",
    "ReactionForceObserver",
    "bilateral_accelerations",
]
