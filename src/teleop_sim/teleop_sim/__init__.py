"""ROS-free device simulator: the LM2070-like motor, environments, operator models, a site.

`plant.LinearMotor` is the true axis (friction, saturation, end stops, 0.5 µm encoder, 5 kHz);
`environments` the ground-truth materials the slave touches; `operators` the references, force
profiles and hand models acting on the master; `site.SimulatedDevice` couples a motor to its
load. The ROS device node (`teleop_sim.node`) wraps these; it is not imported here.
Equations and parameter values: docs/simulator.md.
"""

from teleop_sim.environments import (
    MATERIALS,
    Environment,
    FreeSpace,
    HuntCrossley,
    KelvinVoigt,
    LayeredEnvironment,
    MaterialPreset,
    ScheduledEnvironment,
    material,
    scenario_environment,
)
from teleop_sim.operators import (
    Delayed,
    ForceOperator,
    ForceProfile,
    Hold,
    ImpedanceOperator,
    Load,
    PiecewiseLinear,
    RandomReference,
    Reference,
    RepeatedSteps,
    ScenarioClock,
    Sinusoid,
    StepForce,
    Steps,
    operator_reference,
)
from teleop_sim.plant import LinearMotor
from teleop_sim.site import DeviceReading, SimulatedDevice

__all__ = [
    "MATERIALS",
    "Delayed",
    "DeviceReading",
    "Environment",
    "ForceOperator",
    "ForceProfile",
    "FreeSpace",
    "Hold",
    "HuntCrossley",
    "ImpedanceOperator",
    "KelvinVoigt",
    "LayeredEnvironment",
    "LinearMotor",
    "Load",
    "MaterialPreset",
    "PiecewiseLinear",
    "RandomReference",
    "Reference",
    "RepeatedSteps",
    "ScenarioClock",
    "ScheduledEnvironment",
    "SimulatedDevice",
    "Sinusoid",
    "StepForce",
    "Steps",
    "material",
    "operator_reference",
    "scenario_environment",
]
