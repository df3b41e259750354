"""Ground-truth environments the simulated slave touches (richer than the estimator's 5.7–5.9).

An environment returns the force f (N) the device exerts on it, DESIGN's sign: f ≥ 0 and
unilateral (it never pulls), 0 out of contact. Penetration δ = q − q_e past the contact
position q_e (m). Material presets (docs/simulator.md) are in `MATERIALS`; build one with
`material(name, contact_position)`.
"""

from __future__ import annotations

import itertools
import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

from teleop_core.errors import ConfigError


class Environment(Protocol):
    """A contact environment: force (N) the device exerts on it at time t (s), q (m), q̇ (m/s)."""

    def force(self, t: float, position: float, velocity: float) -> float:
        """Force on the environment (N), ≥ 0."""
        ...


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return float(value)


def _non_negative(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


class FreeSpace:
    """No environment: always 0 N."""

    __slots__ = ()

    def force(self, t: float, position: float, velocity: float) -> float:
        """0 N."""
        return 0.0


class KelvinVoigt:
    """Linear spring-damper contact (the thesis' model 3, eq. 5.9): F = max(0, k δ + b δ̇), δ > 0.

    stiffness k (N/m), damping b (N·s/m), contact_position q_e (m).
    """

    __slots__ = ("_b", "_k", "_qe")

    def __init__(self, stiffness: float, damping: float, contact_position: float) -> None:
        """Validate and store k ≥ 0 (N/m), b ≥ 0 (N·s/m), finite q_e (m)."""
        self._k = _non_negative("stiffness", stiffness)
        self._b = _non_negative("damping", damping)
        self._qe = _finite("contact_position", contact_position)

    @property
    def stiffness(self) -> float:
        """k (N/m)."""
        return self._k

    @property
    def damping(self) -> float:
        """b (N·s/m)."""
        return self._b

    @property
    def contact_position(self) -> float:
        """q_e (m)."""
        return self._qe

    def force(self, t: float, position: float, velocity: float) -> float:
        """max(0, k δ + b δ̇) for δ = q − q_e > 0, else 0 (N)."""
        d = position - self._qe
        if d <= 0.0:
            return 0.0
        f = self._k * d + self._b * velocity
        return f if f > 0.0 else 0.0


class HuntCrossley:
    """Nonlinear contact with penetration-scaled damping: F = max(0, k δⁿ + λ δⁿ δ̇), δ > 0.

    stiffness k (N/mⁿ), exponent n ≥ 1, damping λ (N·s/mⁿ⁺¹), contact_position q_e (m).
    The force starts from 0 at first touch (no impact jump) and the hysteresis grows with δ,
    which neither the estimator's model 3 (5.9) nor model 2 (5.8) reproduces exactly.
    """

    __slots__ = ("_k", "_lam", "_n", "_qe")

    def __init__(
        self, stiffness: float, exponent: float, damping: float, contact_position: float
    ) -> None:
        """Validate and store k ≥ 0, n ≥ 1, λ ≥ 0, finite q_e."""
        self._k = _non_negative("stiffness", stiffness)
        self._n = _finite("exponent", exponent)
        if self._n < 1.0:
            raise ConfigError(f"exponent must be >= 1, got {exponent!r}")
        self._lam = _non_negative("damping", damping)
        self._qe = _finite("contact_position", contact_position)

    @property
    def stiffness(self) -> float:
        """k (N/mⁿ)."""
        return self._k

    @property
    def exponent(self) -> float:
        """n (-)."""
        return self._n

    @property
    def damping(self) -> float:
        """λ (N·s/mⁿ⁺¹)."""
        return self._lam

    @property
    def contact_position(self) -> float:
        """q_e (m)."""
        return self._qe

    def force(self, t: float, position: float, velocity: float) -> float:
        """max(0, δⁿ (k + λ δ̇)) for δ = q − q_e > 0, else 0 (N)."""
        d = position - self._qe
        if d <= 0.0:
            return 0.0
        f = d**self._n * (self._k + self._lam * velocity)
        return f if f > 0.0 else 0.0


class ScheduledEnvironment:
    """Switches environment at given start times: segment i applies from its start on.

    `segments` = [(start_s, environment), ...] with strictly increasing finite start times;
    before the first start the device is in free space. E.g. DESIGN §5 6.2.2:
    ``[(0.0, FreeSpace()), (3.0, soft), (6.0, hard)]``.
    """

    __slots__ = ("_envs", "_starts")

    def __init__(self, segments: Sequence[tuple[float, Environment]]) -> None:
        """Validate the schedule (non-empty, strictly increasing finite start times)."""
        if not segments:
            raise ConfigError("ScheduledEnvironment needs at least one (start, environment)")
        starts = [_finite("segment start", float(s)) for s, _ in segments]
        if any(b <= a for a, b in itertools.pairwise(starts)):
            raise ConfigError(f"segment start times must strictly increase, got {starts}")
        self._starts = starts
        self._envs: list[Environment] = [FreeSpace(), *(e for _, e in segments)]

    def force(self, t: float, position: float, velocity: float) -> float:
        """Force (N) of the segment active at t."""
        return self._envs[bisect_right(self._starts, t)].force(t, position, velocity)


class LayeredEnvironment:
    """Materials in parallel, each with its own surface: e.g. a soft sponge glued on a stiff
    rubber pad that the device reaches only after compressing the sponge by some millimetres.
    The force is the sum of the layers' (each unilateral), so a change of material happens in
    mid-contact without the environment itself injecting energy (unlike a timed switch)."""

    __slots__ = ("_layers",)

    def __init__(self, layers: Sequence[Environment]) -> None:
        """At least one layer."""
        if not layers:
            raise ConfigError("LayeredEnvironment needs at least one layer")
        self._layers = tuple(layers)

    def force(self, t: float, position: float, velocity: float) -> float:
        """Sum of the layers' forces (N, ≥ 0)."""
        return sum(layer.force(t, position, velocity) for layer in self._layers)


ContactModel = Literal["kelvin_voigt", "hunt_crossley"]


@dataclass(frozen=True, slots=True)
class MaterialPreset:
    """Ground-truth parameters of one material (SI); exponent is 1 for Kelvin–Voigt.

    Units: Kelvin–Voigt k N/m, b N·s/m; Hunt–Crossley k N/mⁿ, λ N·s/mⁿ⁺¹.
    """

    model: ContactModel
    stiffness: float
    damping: float
    exponent: float
    rationale: str

    def build(self, contact_position: float) -> Environment:
        """The environment of this material with its surface at `contact_position` (m)."""
        if self.model == "kelvin_voigt":
            return KelvinVoigt(self.stiffness, self.damping, contact_position)
        return HuntCrossley(self.stiffness, self.exponent, self.damping, contact_position)


MATERIALS: dict[str, MaterialPreset] = {
    "soft_sponge": MaterialPreset(
        "hunt_crossley", 500.0, 300.0, 1.2,
        "open-cell foam: ~2 N at 1 cm, ~7.4 N at 3 cm, mild hardening",
    ),
    "medium_sponge": MaterialPreset(
        "hunt_crossley", 1000.0, 600.0, 1.3,
        "denser foam: ~2.5 N at 1 cm, ~10 N at 3 cm",
    ),
    "hard_sponge": MaterialPreset(
        "hunt_crossley", 2000.0, 1200.0, 1.4,
        "closed-cell foam: ~3 N at 1 cm, ~8.4 N at 2 cm, 11.64 N at ~2.5 cm",
    ),
    "stiff_rubber": MaterialPreset(
        "kelvin_voigt", 6000.0, 10.0, 1.0,
        "rubber pad (6.2.4 exp. 1): 11.64 N reached at ~1.9 mm; rubber is lightly damped",
    ),
    "hard_rubber": MaterialPreset(
        "kelvin_voigt", 12000.0, 20.0, 1.0,
        "harder rubber (6.2.4 exp. 3): 11.64 N reached at ~1 mm",
    ),
    "soft_plastic": MaterialPreset(
        "kelvin_voigt", 20000.0, 15.0, 1.0,
        "flexible plastic part (e.g. PE): bends, ~0.6 mm at saturation",
    ),
    "mild_plastic": MaterialPreset(
        "kelvin_voigt", 35000.0, 20.0, 1.0,
        "semi-rigid plastic (e.g. ABS sheet): ~0.33 mm at saturation",
    ),
    "pla_plastic": MaterialPreset(
        "kelvin_voigt", 60000.0, 30.0, 1.0,
        "rigid printed PLA: the contact stiffness is that of the rod, tip and fixture",
    ),
}
"""Material presets by name: the thesis' table 6.1 materials plus the sponges and rubbers of
6.2.4–6.2.5. Values and rationale are tabulated in docs/simulator.md."""


def material(name: str, contact_position: float) -> Environment:
    """Environment of preset `name` with its surface at `contact_position` (m).

    Raises ConfigError naming the known presets when `name` is unknown.
    """
    try:
        preset = MATERIALS[name]
    except KeyError:
        known = ", ".join(sorted(MATERIALS))
        raise ConfigError(f"unknown material {name!r}; known: {known}") from None
    return preset.build(contact_position)


def scenario_environment(
    name: str,
    contact_position: float,
    *,
    contact_start: float = 0.0,
    hard_material: str = "",
    hard_start: float = math.inf,
    backing_material: str = "",
    backing_depth: float = 0.0,
) -> Environment:
    """The slave's environment of a scenario: free space until `contact_start`, then material
    `name` with its surface at `contact_position` (on `backing_material`, `backing_depth`
    deeper, when given), replaced by `hard_material` from `hard_start` (when given).
    The scenarios of `teleop experiment` and the sim node both build it here."""
    surface = material(name, contact_position)
    if backing_material:
        backing = material(backing_material, contact_position + backing_depth)
        surface = LayeredEnvironment([surface, backing])
    segments: list[tuple[float, Environment]] = [(contact_start, surface)]
    if contact_start > 0.0:
        segments.insert(0, (0.0, FreeSpace()))
    if hard_material:
        if hard_start <= contact_start:
            raise ConfigError("hard_start must come after contact_start")
        segments.append((hard_start, material(hard_material, contact_position)))
    return ScheduledEnvironment(segments)
