"""Emulated network: per-direction delay, jitter, trace, loss, reorder and duplication.

ROS-free core (``delay_models``, ``delay_line``, ``statistics``) shared by the offline closed-loop
runner and the channel node, which relays serialized messages through one DelayLine per path.
"""

from teleop_channel.delay_line import DUE_TOLERANCE_S, DelayLine
from teleop_channel.delay_models import (
    DELAY_PARAMETERS,
    JITTER_DISTRIBUTIONS,
    TRACE_INTERPOLATIONS,
    ConstantDelay,
    DelayModel,
    Duplicate,
    GaussianJitter,
    Loss,
    ParameterSpec,
    Spikes,
    TraceDelay,
    UniformJitter,
    build_delay_model,
)
from teleop_channel.statistics import PERCENTILES, ChannelStatistics

__all__ = [
    "DELAY_PARAMETERS",
    "DUE_TOLERANCE_S",
    "JITTER_DISTRIBUTIONS",
    "PERCENTILES",
    "TRACE_INTERPOLATIONS",
    "ChannelStatistics",
    "ConstantDelay",
    "DelayLine",
    "DelayModel",
    "Duplicate",
    "GaussianJitter",
    "Loss",
    "ParameterSpec",
    "Spikes",
    "TraceDelay",
    "UniformJitter",
    "build_delay_model",
]
