"""What the site controllers share: link supervision and the observers of one device."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from teleop_core.control.acceleration import AccelerationController
from teleop_core.control.observers import (
    DisturbanceObserver,
    FrictionModel,
    ReactionForceObserver,
)
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

_isfinite = math.isfinite


@dataclass(frozen=True)
class ObserverConfig:
    """Bandwidths of the DOB and the RFOB (rad/s) and the nominal friction the RFOB removes."""

    dob_cutoff_rad_s: float = 1000.0
    rfob_cutoff_rad_s: float = 500.0
    friction: FrictionModel = field(
        default_factory=lambda: FrictionModel(
            LM2070.coulomb_friction_n, LM2070.viscous_friction_n_s_per_m
        )
    )


def device_observers(
    nominal: DeviceParameters, config: ObserverConfig, dt: float
) -> tuple[AccelerationController, ReactionForceObserver]:
    """DOB acceleration controller and RFOB of one device with nominal A_n (4.5, 4.7)."""
    dob = DisturbanceObserver(nominal.mass_kg, config.dob_cutoff_rad_s, dt)
    rfob = ReactionForceObserver(nominal.mass_kg, config.rfob_cutoff_rad_s, dt, config.friction)
    return AccelerationController(dob, nominal.force_limit_n), rfob


class RemoteLink:
    """Freshness and order of one incoming remote stream, judged on arrival (not on age).

    Under a long network delay every remote sample is old; what matters is that samples keep
    *arriving*. A sample is accepted when finite and newer than the last accepted one; the link
    is stale when nothing was accepted for `timeout_s` of local time.
    """

    __slots__ = ("dropped_nonfinite", "dropped_out_of_order", "last", "last_arrival", "timeout_s")

    def __init__(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f"stale timeout must be positive, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.last: JointSample | None = None
        self.last_arrival = -math.inf
        self.dropped_nonfinite = 0
        self.dropped_out_of_order = 0

    def accept(self, sample: JointSample, now: float) -> bool:
        """Keep `sample` if finite and in order; count and drop it otherwise."""
        stamp, position, velocity, effort, _ = sample  # JointSample.is_finite, inlined
        if not (_isfinite(stamp) and _isfinite(position) and _isfinite(velocity)
                and _isfinite(effort)):
            self.dropped_nonfinite += 1
            return False
        last = self.last
        if last is not None and stamp <= last.stamp:
            self.dropped_out_of_order += 1
            return False
        self.last = sample
        self.last_arrival = now
        return True

    def fresh(self, now: float) -> bool:
        """True while samples keep arriving."""
        return now - self.last_arrival <= self.timeout_s
