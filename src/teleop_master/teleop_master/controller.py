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
A stale slave link (nothing for `stale_timeout_s`), a faulted one or a faulted device stream
puts the master in its safe state: zero force and no slave command, so the slave's own watchdog
holds it too.

Every input passes a guard first (`teleop_core.guards`): device samples (`device_guard`,
plausible for `nominal`), slave states (`link`, plausible for `slave_nominal`, echo stamps
not from the future) and environment estimates (the renderer's checks, `rendering`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NamedTuple, Protocol

from teleop_core.control.bilateral import BilateralGains, MotionGains, bilateral_accelerations
from teleop_core.control.observers import SamplePeriods
from teleop_core.control.passivity import PassivityObserverController
from teleop_core.control.predictor import ObserverPredictor
from teleop_core.device import LM2070, DeviceParameters
from teleop_core.errors import ConfigError
from teleop_core.guards import DEFAULT_FUTURE_TOLERANCE_S, Plausibility, SampleGuard
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.site import STALE_TIMEOUT_S, ObserverConfig, RemoteLink, device_observers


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
    stale_timeout_s: float = STALE_TIMEOUT_S
    future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S
    """How far an input's stamp may lead the local clock (s; `teleop_core.guards`)."""
    passivity: bool = False
    """Time-domain passivity observer/controller at the operator port (bilateral mode)."""
    passivity_max_damping_n_s_per_m: float = 200.0


class MasterOutput(NamedTuple):
    """One period's result of the master."""

    force_command_n: float
    state: JointSample
    slave_command: JointSample | None
    slave_position: float
    slave_velocity: float
    slave_force: float
    safe: bool


_LOCAL, _DELAYED = ForceFeedback.LOCAL, ForceFeedback.DELAYED
_PREDICTED, _BILATERAL = RenderPoint.PREDICTED, ControlMode.BILATERAL
"""Enum members as module constants: `Enum.MEMBER` costs an attribute look-up through the
enum class on every control period."""
_NAN = math.nan
_new = tuple.__new__
"""Builds the NamedTuples of the control period without their Python-level `__new__`."""


class MasterController:
    """Master of the teleoperation pair; the ROS node and the offline runner both run this."""

    def __init__(self, config: MasterConfig, renderer: EnvironmentRenderer | None = None) -> None:
        if config.force_feedback is ForceFeedback.LOCAL and renderer is None:
            raise ConfigError("force_feedback=local needs an environment renderer")
        self.config = config
        self.renderer = renderer
        self.acceleration, self.rfob = device_observers(config.nominal, config.observers, config.dt)
        self.link = RemoteLink(config.stale_timeout_s, Plausibility.for_state(config.slave_nominal),
                               config.future_tolerance_s)
        self.device_guard = SampleGuard(Plausibility.for_state(config.nominal),
                                        config.future_tolerance_s)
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
        self.sample_periods = SamplePeriods(config.dt)
        self.dropped_environment = 0
        self._withheld_since: float | None = None
        """Stamp of the first period of the current safe episode (no slave command sent)."""

    def on_slave_state(self, sample: JointSample, now: float) -> bool:
        """A (delayed) slave state arrived at local time `now`; False when dropped."""
        if not self.link.accept(sample, now):
            return False
        predictor = self.predictor
        if predictor is not None and predictor.started:
            stamp, position, velocity, _, echo_stamp = sample
            predictor.correct(position, velocity, stamp, echo_stamp)
        return True

    def on_environment(self, estimate: EnvironmentEstimate, now: float) -> None:
        """A (delayed) environment estimate arrived."""
        if self.renderer is None:
            self.dropped_environment += 1
            return
        self.renderer.update(estimate, now)

    @property
    def dropped_device_samples(self) -> int:
        """Device samples the guard dropped, for any reason."""
        return self.device_guard.dropped

    def step(self, device: JointSample, now: float | None = None) -> MasterOutput | None:
        """One control period on a master device sample; None when the device guard drops it.

        The period's time is the sample's stamp; `now` (the local clock) only serves the
        guard's future-stamp check, skipped when None.
        """
        device_guard = self.device_guard
        if not device_guard.accept(device, device[0] if now is None else now):
            return None
        now, q_m, v_m, effort, _ = device
        cfg = self.config
        acceleration = self.acceleration
        periods = self.sample_periods.since_last(now)
        # The force the device applied over the last period(s), as it reports it: under a
        # late command that is not the controller's last command (docs/control.md).
        f_m = self.rfob.update(effort, v_m, periods)
        state = _new(JointSample, (now, q_m, v_m, f_m, _NAN))
        link = self.link
        remote = link.last
        predictor = self.predictor
        if remote is None or not link.fresh(now) or device_guard.faulted:
            # No slave command goes out. The slave holds the last one until its own watchdog
            # (the same stale timeout) switches it to its hold, and the predictor models that
            # hold over the skipped periods (`ObserverPredictor.advance`): a safe episode
            # shorter than the timeout is carried through, a longer one restarts the
            # predictor from the delayed slave state when the link is back.
            if self._withheld_since is None:  # the episode begins
                self._withheld_since = now
            elif predictor is not None and now - self._withheld_since > link.timeout_s:
                predictor.started = False
            u = acceleration.hold_zero(v_m)
            return _new(MasterOutput, (u, state, None, _NAN, _NAN, 0.0, True))
        self._withheld_since = None

        if predictor is not None:
            if not predictor.started:
                predictor.start(remote.position, remote.velocity)
            q_s, v_s = predictor.prediction()
        else:
            q_s, v_s = remote.position, remote.velocity

        feedback = cfg.force_feedback
        if feedback is _LOCAL:
            assert self.renderer is not None
            if cfg.render_point is _PREDICTED:
                f_s = self.renderer.force(q_s, v_s, now)
            else:
                f_s = self.renderer.force(q_m, v_m, now)
        elif feedback is _DELAYED:
            f_s = remote.effort
        else:
            f_s = 0.0

        if cfg.mode is _BILATERAL:
            a_m, a_s = bilateral_accelerations(cfg.bilateral, q_m, v_m, f_m, q_s, v_s, f_s)
            if self.passivity is not None:
                # The damping force enters the master's half of the common mode, as a force the
                # operator is to feel (through the force servo), not the slave's.
                a_m += 0.5 * cfg.bilateral.force_gain * self.passivity.update(-f_m, v_m)
            u = acceleration.command(a_m, v_m, periods=periods, applied_force_n=effort)
        else:
            a_s = cfg.motion.pd(q_m, v_m, q_s, v_s)
            u = 0.0

        if predictor is not None:
            predictor.advance(now, a_s, q_m, v_m)
        command = _new(JointSample, (now, q_m, v_m, cfg.slave_nominal.mass_kg * a_s, _NAN))
        return _new(MasterOutput, (u, state, command, q_s, v_s, f_s, False))
