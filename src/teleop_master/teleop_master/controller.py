"""Master site controller: bilateral law, observer-predictor, and local force feedback.

Per period the master (thesis 4.2-4.4):
1. estimates its own external force f_m with the RFOB (4.7);
2. takes the slave state it works with — the latest delayed measurement, or the
   observer-predictor's undelayed estimate (4.19-4.26) — and the slave force it reflects:
   the delayed measured f_s (`delayed`), the force of the estimated environment rendered
   locally (`local`, 4.28-4.36), or none;
3. evaluates the law: `bilateral` (4.17/4.18, or 4.35/4.36 with predicted values) gives both
   acceleration references; `motion` (4.27, thesis 6.2.2) leaves the master free and sends the
   PD reference on q_m − q̂_s to the slave;
4. optionally adds the damping of the time-domain passivity controller
   (`teleop_core.control.passivity`) when the operator port has become active;
5. turns its own reference into a force with the DOB (4.5) and sends the slave its reference
   as a force for the slave's nominal model (A_n·q̈_s, the "K_n i_ref" of 4.27), together with
   q_m and q̇_m, which the slave's convergence terms (4.26) act on.
A stale slave link (nothing for `stale_timeout_s`) puts the master in its safe state: zero
force and no slave command, so the slave's own watchdog holds it too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from teleop_core.control.bilateral import BilateralGains, MotionGains, bilateral_accelerations
from teleop_core.control.passivity import PassivityObserverController
from teleop_core.control.predictor import ObserverPredictor
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.site import ObserverConfig, RemoteLink, device_observers


class ControlMode(StrEnum):
    """Which law the master runs."""

    BILATERAL = "bilateral"
    MOTION = "motion"


class ForceFeedback(StrEnum):
    """Which slave force the master reflects to the operator."""

    LOCAL = "local"
    DELAYED = "delayed"
    NONE = "none"


class RenderPoint(StrEnum):
    """Where the local environment model is evaluated."""

    PREDICTED = "predicted"
    MASTER = "master"


class EnvironmentRenderer(Protocol):
    """The estimated remote environment, rendered on the master (4.28-4.36)."""

    def update(self, estimate: EnvironmentEstimate, now: float) -> None:
        """Take a new (delayed) estimate."""

    def force(self, position: float, velocity: float, now: float) -> float:
        """Force f̂_s (N, DESIGN sign) the slave would feel at this position and velocity."""


@dataclass(frozen=True)
class MasterConfig:
    """Parameters of the master site controller (SI units)."""

    dt: float
    nominal: DeviceParameters = LM2070
    slave_nominal: DeviceParameters = LM2070
    observers: ObserverConfig = field(default_factory=ObserverConfig)
    mode: ControlMode = ControlMode.BILATERAL
    predictor: bool = True
    force_feedback: ForceFeedback = ForceFeedback.DELAYED
    render_point: RenderPoint = RenderPoint.PREDICTED
    bilateral: BilateralGains = field(default_factory=BilateralGains)
    motion: MotionGains = field(default_factory=MotionGains)
    predictor_cutoff_rad_s: float = 20.0
    stale_timeout_s: float = 0.05
    passivity: bool = False
    """Time-domain passivity observer/controller at the operator port (bilateral mode)."""
    passivity_max_damping_n_s_per_m: float = 200.0


@dataclass(frozen=True, slots=True)
class MasterOutput:
    """One period's result of the master."""

    force_command_n: float
    state: JointSample
    slave_command: JointSample | None
    slave_position: float
    slave_velocity: float
    slave_force: float
    safe: bool


class MasterController:
    """Master of the teleoperation pair; the ROS node and the offline runner both run this."""

    def __init__(self, config: MasterConfig, renderer: EnvironmentRenderer | None = None) -> None:
        if config.force_feedback is ForceFeedback.LOCAL and renderer is None:
            raise ConfigError("force_feedback=local needs an environment renderer")
        self.config = config
        self.renderer = renderer
        self.acceleration, self.rfob = device_observers(config.nominal, config.observers, config.dt)
        self.link = RemoteLink(config.stale_timeout_s)
        self.predictor = (
            ObserverPredictor(config.dt, config.motion, config.predictor_cutoff_rad_s)
            if config.predictor
            else None
        )
        self.passivity = (
            PassivityObserverController(config.dt, config.passivity_max_damping_n_s_per_m)
            if config.passivity
            else None
        )
        self.dropped_device_samples = 0
        self.dropped_environment = 0

    def on_slave_state(self, sample: JointSample, now: float) -> bool:
        """A (delayed) slave state arrived at local time `now`; False when dropped."""
        if not self.link.accept(sample, now):
            return False
        if self.predictor is not None and self.predictor.started:
            self.predictor.correct(
                sample.position, sample.velocity, sample.stamp, sample.echo_stamp
            )
        return True

    def on_environment(self, estimate: EnvironmentEstimate, now: float) -> None:
        """A (delayed) environment estimate arrived."""
        if self.renderer is None:
            self.dropped_environment += 1
            return
        self.renderer.update(estimate, now)

    def step(self, device: JointSample) -> MasterOutput | None:
        """One control period on a master device sample; None when it is not finite."""
        if not device.is_finite():
            self.dropped_device_samples += 1
            return None
        cfg = self.config
        now, q_m, v_m = device.stamp, device.position, device.velocity
        f_m = self.rfob.update(self.acceleration.applied_force_n, v_m)
        state = JointSample(now, q_m, v_m, f_m)
        remote = self.link.last
        if remote is None or not self.link.fresh(now):
            if self.predictor is not None:
                self.predictor.started = False
            u = self.acceleration.hold_zero(v_m)
            return MasterOutput(u, state, None, float("nan"), float("nan"), 0.0, safe=True)

        if self.predictor is not None:
            if not self.predictor.started:
                self.predictor.start(remote.position, remote.velocity)
            q_s, v_s = self.predictor.prediction()
        else:
            q_s, v_s = remote.position, remote.velocity

        if cfg.force_feedback is ForceFeedback.LOCAL:
            assert self.renderer is not None
            if cfg.render_point is RenderPoint.PREDICTED:
                f_s = self.renderer.force(q_s, v_s, now)
            else:
                f_s = self.renderer.force(q_m, v_m, now)
        elif cfg.force_feedback is ForceFeedback.DELAYED:
            f_s = remote.effort
        else:
            f_s = 0.0

        if cfg.mode is ControlMode.BILATERAL:
            a_m, a_s = bilateral_accelerations(cfg.bilateral, q_m, v_m, f_m, q_s, v_s, f_s)
            if self.passivity is not None:
                a_m += self.passivity.update(-f_m, v_m) / cfg.nominal.mass_kg
            u = self.acceleration.command(a_m, v_m)
        else:
            a_s = cfg.motion.pd(q_m, v_m, q_s, v_s)
            u = 0.0

        if self.predictor is not None:
            self.predictor.advance(now, a_s, q_m, v_m)
        command = JointSample(now, q_m, v_m, cfg.slave_nominal.mass_kg * a_s)
        return MasterOutput(u, state, command, q_s, v_s, f_s, safe=False)
