"""What the site controllers share: link supervision and the observers of one device."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FunctionType
from typing import Any, TypeVar, cast

from teleop_core.control.acceleration import AccelerationController
from teleop_core.control.observers import (
    DisturbanceObserver,
    FrictionModel,
    ReactionForceObserver,
)
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.guards import (
    ANY_FINITE,
    DEFAULT_FUTURE_TOLERANCE_S,
    Plausibility,
    Rejection,
    SampleGuard,
)

STALE_TIMEOUT_S = 0.035
"""Default link watchdog (s): nothing accepted from the other site for this long puts a site in
its safe state. 35 ms leaves 15 ms of the 50 ms promise (safe within 50 ms of the last good
sample) for the device period in which the change is noticed, the one in which the safe
command is applied, and scheduling (docs/nodes.md, "Safe states")."""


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


_F = TypeVar("_F", bound=Callable[..., Any])


def _own_code(method: _F) -> _F:
    """`method` with a code object of its own. CPython specialises attribute access per code
    object and for one type: a controller calls `accept` on a RemoteLink and on a SampleGuard
    every period, and through one shared code object that costs ~1 µs per period."""
    f = cast(FunctionType, method)
    copy = FunctionType(f.__code__.replace(), f.__globals__, f.__name__, f.__defaults__,
                        f.__closure__)
    copy.__doc__, copy.__qualname__ = f.__doc__, f.__qualname__
    return cast(_F, copy)


class RemoteLink(SampleGuard):
    """Freshness and order of one incoming remote stream, judged on arrival (not on age).

    Under a long network delay every remote sample is old; what matters is that samples keep
    *arriving*. A sample is accepted by the `SampleGuard` rules (finite, plausible, newer than
    the last accepted one, not from the future); the link is stale when nothing was accepted
    for `timeout_s` of local time, and not fresh either while the guard is `faulted`.
    """

    __slots__ = ("timeout_s",)

    def __init__(
        self,
        timeout_s: float,
        plausibility: Plausibility = ANY_FINITE,
        future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S,
        *,
        fault_after: int = 3,
        recover_after: int = 10,
    ) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f"stale timeout must be positive, got {timeout_s!r}")
        super().__init__(plausibility, future_tolerance_s,
                         fault_after=fault_after, recover_after=recover_after)
        self.timeout_s = timeout_s

    accept = _own_code(SampleGuard.accept)

    @property
    def dropped_nonfinite(self) -> int:
        """Samples dropped as non-finite."""
        return self.counts[Rejection.NONFINITE]

    @property
    def dropped_out_of_order(self) -> int:
        """Samples dropped as not newer than the last accepted one."""
        return self.counts[Rejection.OUT_OF_ORDER]

    def fresh(self, now: float) -> bool:
        """True while samples keep arriving and the stream is not faulted."""
        return now - self.last_arrival <= self.timeout_s and not self.faulted
