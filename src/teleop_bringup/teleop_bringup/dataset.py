"""Estimation data sets from the simulator: the thesis' table 6.1 protocol and the 6.2.4 runs.

One recording is a single slave-site closed loop at 5 kHz, composed of the project's classes:
`LinearMotor` + `SimulatedDevice` against a `teleop_sim` material, the DOB acceleration
controller and RFOB of `teleop_core.site.device_observers`, and a local controller in the
acceleration dimension (thesis 4.5, 4.7):

- position control, PD on a reference r: q̈_ref = ω²(r − q) + 2ζω(ṙ − q̇);
- force steps (6.2.4 exp. 1 and the step rows of table 6.1): during the on-part of each period
  q̈_ref = C_f (f_ref − f̂)/A_n − K_v q̇, during the off-part PD back to a standoff before
  the surface, so that every step starts from free motion. The step rises as a raised cosine
  over `ForceSteps.rise_s` (20 ms): a sharper actuator-force step makes the RFOB, whose
  velocity estimate lags, report an inertial transient above the contact threshold before
  the slider has touched anything (a false contact at the standoff).

Each period the RFOB gives f̂ from the force applied in the previous period (as
`SlaveController` does), the controller computes the next force command, and the device
advances one period. A bag holds `/slave/state` (JointState: position m, velocity m/s,
effort = f̂ N) and the ground truth `/slave/sim/environment_force` (WrenchStamped, force.x N),
written at the control rate or decimated to `rate_hz`. Everything is reproducible from the
seed; no wall clock is read. The device is the LM2070 with the 80 mm stroke of the thesis rig
(±40 mm). Table 6.1 readings and values: docs/estimation.md.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from teleop_core.bag.writer import JOINT_STATE, WRENCH_STAMPED, BagWriter
from teleop_core.device import LM2070, THESIS_FORCE_LIMIT_N, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.site import ObserverConfig, device_observers
from teleop_core.wire import JointArrays, encode_joint_arrays, encode_wrench_arrays, stamps_to_ns
from teleop_sim.environments import MATERIALS, MaterialPreset, material
from teleop_sim.operators import RandomReference, Reference, RepeatedSteps, Sinusoid
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice

from teleop_core import topics

SIM_RATE_HZ = 5000.0
"""Control and integration rate (Hz), the thesis rig's 5 kHz."""

DEVICE = replace(LM2070, position_min_m=-0.04, position_max_m=0.04)
"""The LM2070 with an 80 mm stroke (±40 mm about mid-stroke)."""

SLAVE_JOINT = "slave"

TABLE_6_1_MATERIALS = ("soft_sponge", "hard_sponge", "pla_plastic", "soft_plastic",
                       "mild_plastic")
"""Env 1-5 of table 6.1, as `teleop_sim.environments.MATERIALS` presets."""
TABLE_6_1_AMPLITUDE_M = 0.035
TABLE_6_1_FREQUENCIES_HZ = (0.1, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0)
TABLE_6_1_STEP_LEVELS = (0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.25, 0.5)
"""Step rows of table 6.1, read as force-step levels in units of the 11.64 N saturation."""
TABLE_6_1_STEP_SURFACE_M = 0.005
"""Surface of the table 6.1 force-step rows (m): 5.82 N pushes the soft sponge 24 mm in, which
fits the stroke from there (the sinusoid surface, 25 mm, would put the end stop in the way)."""
TABLE_6_1_REFERENCE_DEPTH_M = 0.010
"""Deepest reference penetration of the table 6.1 sinusoids (m), unless the material saturates
the actuator sooner (then 80 % of the saturation depth, see `table_6_1_surface`)."""


@dataclass(frozen=True)
class PositionGains:
    """PD of the local position controller: natural frequency ω (rad/s) and damping ratio ζ."""

    natural_frequency_rad_s: float = 60.0
    damping_ratio: float = 1.0


@dataclass(frozen=True)
class ForceGains:
    """Force-step controller: force gain C_f (-) and velocity damping K_v (1/s)."""

    force_gain: float = 1.0
    velocity_damping: float = 60.0


@dataclass(frozen=True)
class SinusoidMotion:
    """Position reference r = centre − amplitude·cos(2π f t): starts at rest at its minimum."""

    amplitude_m: float
    frequency_hz: float
    centre_m: float


@dataclass(frozen=True)
class RandomMotion:
    """Band-limited random position reference (`RandomReference`) about `centre_m`, faded in
    over `fade_in_s` from rest at `start_m`."""

    amplitude_m: float
    bandwidth_hz: float
    centre_m: float
    start_m: float
    fade_in_s: float = 0.5


@dataclass(frozen=True)
class ForceSteps:
    """Force pulses of `level_n` for duty·period of every period, from `standoff_m` (m)."""

    level_n: float
    period_s: float
    duty: float
    standoff_m: float
    rise_s: float = 0.02


Motion = SinusoidMotion | RandomMotion | ForceSteps


@dataclass(frozen=True)
class Experiment:
    """One recording: a material with its surface at `contact_position_m`, a motion, a length."""

    name: str
    material: str
    contact_position_m: float
    motion: Motion
    duration_s: float

    def __post_init__(self) -> None:
        if self.material not in MATERIALS:
            raise ConfigError(
                f"experiment {self.name!r}: unknown material {self.material!r}; known: "
                + ", ".join(sorted(MATERIALS))
            )
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ConfigError(f"experiment {self.name!r}: duration must be > 0 s")
        if not DEVICE.position_min_m < self.contact_position_m < DEVICE.position_max_m:
            raise ConfigError(f"experiment {self.name!r}: surface outside the stroke")

    @property
    def preset(self) -> MaterialPreset:
        """Ground-truth material parameters."""
        return MATERIALS[self.material]

    @property
    def start_position_m(self) -> float:
        """Where the slider rests at t = 0 (m)."""
        motion = self.motion
        if isinstance(motion, SinusoidMotion):
            return motion.centre_m - motion.amplitude_m
        if isinstance(motion, ForceSteps):
            return motion.standoff_m
        return motion.start_m


class SiteSample(NamedTuple):
    """One control period: stamp (s), q (m), q̇ (m/s), RFOB f̂ (N), true environment force (N)."""

    stamp: float
    position: float
    velocity: float
    force: float
    environment_force: float


def _reference(motion: SinusoidMotion | RandomMotion, duration_s: float,
               rng: np.random.Generator) -> Reference:
    if isinstance(motion, SinusoidMotion):
        return Sinusoid(motion.amplitude_m, motion.frequency_hz, offset=motion.centre_m,
                        phase=-0.5 * math.pi)
    random = RandomReference(motion.amplitude_m, motion.bandwidth_hz, duration_s, rng,
                             offset=motion.centre_m)
    return _FadeIn(random, motion.start_m, motion.fade_in_s)


class _FadeIn:
    """Blend from rest at `start` into `inner`: r = start + w(t)(inner(t) − start), with
    w = (1 − cos(π t/T))/2 for t < T, 1 after (so r and ṙ are continuous and r(0) = start)."""

    __slots__ = ("_inner", "_start", "_t")

    def __init__(self, inner: Reference, start: float, duration: float) -> None:
        self._inner, self._start, self._t = inner, start, duration

    def position(self, t: float) -> float:
        r = self._inner.position(t)
        if t >= self._t:
            return r
        w = 0.5 - 0.5 * math.cos(math.pi * t / self._t)
        return self._start + w * (r - self._start)

    def velocity(self, t: float) -> float:
        v = self._inner.velocity(t)
        if t >= self._t:
            return v
        x = math.pi * t / self._t
        w = 0.5 - 0.5 * math.cos(x)
        dw = 0.5 * math.pi / self._t * math.sin(x)
        return w * v + dw * (self._inner.position(t) - self._start)

    def state(self, t: float) -> tuple[float, float]:
        return self.position(t), self.velocity(t)


def simulate(
    experiment: Experiment,
    rng: np.random.Generator,
    *,
    observers: ObserverConfig | None = None,
    position_gains: PositionGains | None = None,
    force_gains: ForceGains | None = None,
    device: DeviceParameters = DEVICE,
) -> Iterator[SiteSample]:
    """Run the slave-site loop of `experiment` at 5 kHz; yield every control period.

    `rng` drives the motor noise and the random reference (same seed, same run).
    """
    observers = observers or ObserverConfig()
    pg = position_gains or PositionGains()
    fg = force_gains or ForceGains()
    dt = 1.0 / SIM_RATE_HZ
    motor_rng, reference_rng = rng.spawn(2)
    motor = LinearMotor(device, rate_hz=SIM_RATE_HZ, rng=motor_rng,
                        initial_position_m=experiment.start_position_m)
    site = SimulatedDevice(motor, material(experiment.material, experiment.contact_position_m))
    acceleration, rfob = device_observers(device, observers, dt)
    kp = pg.natural_frequency_rad_s**2
    kd = 2.0 * pg.damping_ratio * pg.natural_frequency_rad_s
    motion = experiment.motion
    steps = round(experiment.duration_s * SIM_RATE_HZ)
    mass = device.mass_kg
    reading = site.read()
    if isinstance(motion, ForceSteps):
        pulses = RepeatedSteps(motion.level_n, motion.period_s, motion.duty)
        standoff = motion.standoff_m
        cf, kv = fg.force_gain / mass, fg.velocity_damping
        rise = math.pi / motion.rise_s
        for k in range(steps):
            t = k * dt
            s = reading.sample
            q, v = s.position, s.velocity
            f = rfob.update(acceleration.applied_force_n, v)
            phase = t % motion.period_s
            f_ref = pulses.force(t) * (0.5 - 0.5 * math.cos(rise * phase)
                                       if phase < motion.rise_s else 1.0)
            a = cf * (f_ref - f) - kv * v if f_ref > 0.0 else kp * (standoff - q) - kd * v
            yield SiteSample(t, q, v, f, reading.external_force_n)
            reading = site.advance(acceleration.command(a, v), dt)
        return
    reference = _reference(motion, experiment.duration_s, reference_rng)
    for k in range(steps):
        t = k * dt
        s = reading.sample
        q, v = s.position, s.velocity
        f = rfob.update(acceleration.applied_force_n, v)
        r, r_dot = reference.state(t)
        a = kp * (r - q) + kd * (r_dot - v)
        yield SiteSample(t, q, v, f, reading.external_force_n)
        reading = site.advance(acceleration.command(a, v), dt)


def write_bag(
    experiment: Experiment,
    path: Path,
    rng: np.random.Generator,
    *,
    rate_hz: float = SIM_RATE_HZ,
    overwrite: bool = False,
) -> int:
    """Simulate `experiment` into a rosbag2 MCAP bag at `path`; return the samples written.

    `rate_hz` ≤ 5 kHz decimates (every round(5000/rate_hz)-th period is written).
    """
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= SIM_RATE_HZ):
        raise ConfigError(f"bag rate {rate_hz!r} Hz: must be in (0, {SIM_RATE_HZ:g}]")
    stride = max(1, round(SIM_RATE_HZ / rate_hz))
    written = 0
    with BagWriter(path, overwrite=overwrite) as bag:
        bag.add_topic(topics.SLAVE_STATE, JOINT_STATE, "control")
        bag.add_topic(topics.SLAVE_SIM_ENVIRONMENT_FORCE, WRENCH_STAMPED, "event")
        block: list[SiteSample] = []
        for k, s in enumerate(simulate(experiment, rng)):
            if k % stride:
                continue
            block.append(s)
            if len(block) == _BAG_BLOCK:
                written += _write_block(bag, block)
                block = []
        written += _write_block(bag, block)
    return written


_BAG_BLOCK = 8192
"""Samples per chunk written to the bag (the codec's array path)."""


def _write_block(bag: BagWriter, block: list[SiteSample]) -> int:
    """Write `block` as interleaved `/slave/state` and ground-truth messages; its length."""
    if not block:
        return 0
    t, q, v, f, f_env = np.array(block, dtype=np.float64).T
    state = JointArrays(t, q, v, f, np.full(len(t), math.nan))
    bag.write_interleaved(stamps_to_ns(t), [
        (topics.SLAVE_STATE, encode_joint_arrays(state, SLAVE_JOINT)),
        (topics.SLAVE_SIM_ENVIRONMENT_FORCE, encode_wrench_arrays(t, f_env)),
    ])
    return len(block)


def saturation_depth(preset: MaterialPreset) -> float:
    """Static penetration (m) at which the material pushes back with the 11.64 N saturation."""
    return float((THESIS_FORCE_LIMIT_N / preset.stiffness) ** (1.0 / preset.exponent))


def table_6_1_surface(name: str) -> float:
    """Surface position (m) of material `name` in table 6.1: the 35 mm sinusoid about
    mid-stroke reaches min(10 mm, 0.8 × saturation depth) into it, so that the position
    loop (which, through the DOB, tracks the reference into the material) stays below the
    actuator limit."""
    depth = min(TABLE_6_1_REFERENCE_DEPTH_M, 0.8 * saturation_depth(MATERIALS[name]))
    return TABLE_6_1_AMPLITUDE_M - depth


def _cycles(frequency_hz: float) -> float:
    """Length of a table 6.1 sinusoid run: two periods, at least 4 s."""
    return max(4.0, 2.0 / frequency_hz)


def table_6_1() -> list[Experiment]:
    """The table 6.1 protocol: 5 materials × (10 sinusoids of 35 mm + 8 force-step levels)."""
    experiments: list[Experiment] = []
    for name in TABLE_6_1_MATERIALS:
        q_e = table_6_1_surface(name)
        for f in TABLE_6_1_FREQUENCIES_HZ:
            experiments.append(Experiment(
                f"{name}-sine-{f:g}hz", name, q_e,
                SinusoidMotion(TABLE_6_1_AMPLITUDE_M, f, 0.0), _cycles(f),
            ))
        for level in TABLE_6_1_STEP_LEVELS:
            experiments.append(Experiment(
                f"{name}-step-{level:g}", name, TABLE_6_1_STEP_SURFACE_M,
                ForceSteps(level * THESIS_FORCE_LIMIT_N, 1.0, 0.5,
                           TABLE_6_1_STEP_SURFACE_M - 0.005), 4.0,
            ))
    return experiments


ESTIMATION_SURFACE_M = 0.01
"""Surface of the 6.2.4 experiments (m)."""


def estimation_experiments(duration_s: float = 6.0) -> list[Experiment]:
    """The three 6.2.4.2 experiments, each `duration_s` long.

    1. stiff rubber, repeated saturating force steps (11.64 N, 1 s period, 50 % duty) from a
       standoff 3 mm before the surface;
    2. soft sponge, sinusoidal position 0.5 Hz from 10 mm before to 15 mm into the surface
       (free and contact motion alternate);
    3. hard rubber, random position reference (2 Hz band, ±3 mm) about 1.5 mm into the
       surface (mostly in contact, with free intervals), faded in from 3 mm before it.
    """
    q_e = ESTIMATION_SURFACE_M
    return [
        Experiment("thesis-6.2.4-1", "stiff_rubber", q_e,
                   ForceSteps(THESIS_FORCE_LIMIT_N, 1.0, 0.5, q_e - 0.003), duration_s),
        Experiment("thesis-6.2.4-2", "soft_sponge", q_e,
                   SinusoidMotion(0.0125, 0.5, q_e + 0.0025), duration_s),
        Experiment("thesis-6.2.4-3", "hard_rubber", q_e,
                   RandomMotion(0.003, 2.0, q_e + 0.0015, q_e - 0.003), duration_s),
    ]


def describe(experiment: Experiment) -> str:
    """One line: material, surface and motion, in mm, Hz, N and s."""
    m = experiment.motion
    if isinstance(m, SinusoidMotion):
        motion = (f"sinusoid {m.amplitude_m * 1e3:g} mm at {m.frequency_hz:g} Hz about "
                  f"{m.centre_m * 1e3:g} mm")
    elif isinstance(m, RandomMotion):
        motion = (f"random ±{m.amplitude_m * 1e3:g} mm, {m.bandwidth_hz:g} Hz band, about "
                  f"{m.centre_m * 1e3:g} mm")
    else:
        motion = (f"force steps {m.level_n:.3g} N, {m.period_s:g} s period, {m.duty:.0%} on, "
                  f"from {m.standoff_m * 1e3:g} mm")
    return (f"{experiment.material}, surface {experiment.contact_position_m * 1e3:.3g} mm, "
            f"{motion}, {experiment.duration_s:g} s")


PROTOCOLS = {"table-6.1": table_6_1, "thesis-6.2.4": estimation_experiments}
"""Data set protocols by name."""


def protocol(name: str) -> list[Experiment]:
    """The experiments of protocol `name`; ConfigError listing the known ones."""
    try:
        build = PROTOCOLS[name]
    except KeyError:
        raise ConfigError(
            f"unknown data set {name!r}; known: {', '.join(sorted(PROTOCOLS))}"
        ) from None
    return build()


def seeds(seed: int, count: int) -> list[np.random.Generator]:
    """`count` independent generators from one seed (one per experiment)."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(count)]


MANIFEST = "dataset.json"
"""File of a data set folder naming each bag's experiment and ground truth."""


def manifest(experiments: Sequence[Experiment], seed: int, rate_hz: float) -> dict[str, Any]:
    """The `dataset.json` document: generation settings and, per bag, material truth + motion."""
    return {
        "seed": seed,
        "rate_hz": rate_hz,
        "control_rate_hz": SIM_RATE_HZ,
        "rfob_cutoff_rad_s": ObserverConfig().rfob_cutoff_rad_s,
        "experiments": [
            {
                "name": e.name,
                "material": e.material,
                "law": e.preset.model,
                "stiffness": e.preset.stiffness,
                "damping": e.preset.damping,
                "exponent": e.preset.exponent,
                "contact_position_m": e.contact_position_m,
                "duration_s": e.duration_s,
                "motion": {"kind": type(e.motion).__name__, **asdict(e.motion)},
            }
            for e in experiments
        ],
    }


def write_manifest(path: Path, experiments: Sequence[Experiment], seed: int,
                   rate_hz: float) -> Path:
    """Write (or extend, by experiment name) the `dataset.json` of a data set folder."""
    document = manifest(experiments, seed, rate_hz)
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
            kept = [e for e in old.get("experiments", [])
                    if e.get("name") not in {x.name for x in experiments}]
        except (OSError, ValueError, AttributeError):
            kept = []
        document["experiments"] = kept + document["experiments"]
    path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return path


def read_manifest(folder: Path) -> dict[str, dict[str, Any]]:
    """Experiment name → its `dataset.json` entry; empty when the folder has no manifest."""
    path = folder / MANIFEST
    if not path.is_file():
        return {}
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        return {str(e["name"]): dict(e) for e in document["experiments"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a data set manifest: {exc}") from None


def _write_one(
    experiment: Experiment, path: Path, rng: np.random.Generator, rate_hz: float,
    overwrite: bool,
) -> int:
    return write_bag(experiment, path, rng, rate_hz=rate_hz, overwrite=overwrite)


def generate(
    experiments: Sequence[Experiment], out: Path, seed: int, *, rate_hz: float = SIM_RATE_HZ,
    overwrite: bool = False, jobs: int = 1,
) -> Iterator[tuple[Experiment, Path, int]]:
    """Write one bag per experiment into `out/<name>`; yield (experiment, bag, samples).

    Experiment i always gets generator i of `seeds(seed, …)`, so `jobs` > 1 worker processes
    write the same bags as one.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / e.name for e in experiments]
    rngs = seeds(seed, len(experiments))
    if jobs <= 1:
        for experiment, path, rng in zip(experiments, paths, rngs, strict=True):
            yield experiment, path, _write_one(experiment, path, rng, rate_hz, overwrite)
        return
    n = len(experiments)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        counts = pool.map(_write_one, experiments, paths, rngs, [rate_hz] * n, [overwrite] * n)
        yield from zip(experiments, paths, counts, strict=True)
