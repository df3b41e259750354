"""Plain data exchanged between the blocks; the ROS messages are conversions of these.

`JointSample` is what a `sensor_msgs/JointState` with one joint carries. `EnvironmentEstimate`
is the one definition of the `/slave/environment` named-vector layout (DESIGN §2): the ROS
adapter writes `names()`/`values()` into `JointState.name`/`JointState.position` and reads
them back with `EnvironmentEstimate.from_named`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

_isfinite = math.isfinite


class JointSample(NamedTuple):
    """One stamped 1-DOF sample: position (m), velocity (m/s), effort (N); stamp in seconds.

    For `/{master,slave}/state` the effort is the RFOB external force with DESIGN's sign
    (positive when the device presses on its surroundings); for `device/state` it is the
    force the actuator applied; for `device/command` only `effort` (the force command) matters.
    `echo_stamp` carries, where it applies, the stamp of the remote sample this one answers
    (used by the observer-predictor to match delayed measurements to its model history).
    """

    stamp: float
    position: float
    velocity: float
    effort: float
    echo_stamp: float = math.nan

    def is_finite(self) -> bool:
        """True when stamp, position, velocity and effort are all finite."""
        stamp, position, velocity, effort, _ = self
        return (
            _isfinite(stamp) and _isfinite(position) and _isfinite(velocity) and _isfinite(effort)
        )


ECHO_NAME = "echo_stamp"
"""Second `JointState.name` entry of a sample that answers a remote one; its position is the
echoed stamp (s). Written by `contract.to_joint_state` and `bag.BagWriter.write_joint_sample`."""

CONTACT_FLAG = "in_contact"
CONTACT_POSITION = "contact_position"
UNCERTAINTY_PREFIX = "sigma_"


@dataclass(frozen=True)
class EnvironmentEstimate:
    """Contact-model parameters estimated at the slave, as sent to the master.

    Layout on the wire (JointState used as a stamped named vector):
    ``name = [model, *parameter names, "contact_position", "in_contact", *("sigma_" + p)]``,
    ``position`` = the matching values; the first entry carries the model name in ``name``
    and 0.0 in ``position``. `in_contact` is 1.0 or 0.0; `sigma_p` is the one-standard-
    deviation uncertainty of parameter p (NaN when unknown).
    """

    stamp: float
    model: str
    parameters: Mapping[str, float]
    contact_position: float
    in_contact: bool
    uncertainty: Mapping[str, float] = field(default_factory=dict)

    def names(self) -> list[str]:
        """Names in wire order."""
        params = list(self.parameters)
        return [self.model, *params, CONTACT_POSITION, CONTACT_FLAG] + [
            UNCERTAINTY_PREFIX + p for p in params
        ]

    def values(self) -> list[float]:
        """Values in wire order (see `names`)."""
        params = list(self.parameters)
        return [
            0.0,
            *(float(self.parameters[p]) for p in params),
            float(self.contact_position),
            1.0 if self.in_contact else 0.0,
        ] + [float(self.uncertainty.get(p, math.nan)) for p in params]

    @classmethod
    def from_named(
        cls, stamp: float, names: Sequence[str], values: Sequence[float]
    ) -> EnvironmentEstimate:
        """Inverse of `names`/`values`; raises ValueError on a malformed layout."""
        if len(names) != len(values) or len(names) < 3:
            raise ValueError("environment vector: names and values differ in length or are short")
        model = names[0]
        try:
            cp = names.index(CONTACT_POSITION)
            flag = names.index(CONTACT_FLAG)
        except ValueError as exc:
            raise ValueError(f"environment vector without {exc}") from None
        params = {n: float(v) for n, v in zip(names[1:cp], values[1:cp], strict=True)}
        sigmas = {
            n[len(UNCERTAINTY_PREFIX):]: float(v)
            for n, v in zip(names[flag + 1:], values[flag + 1:], strict=True)
            if n.startswith(UNCERTAINTY_PREFIX)
        }
        return cls(
            stamp=stamp,
            model=model,
            parameters=params,
            contact_position=float(values[cp]),
            in_contact=values[flag] >= 0.5,
            uncertainty=sigmas,
        )
