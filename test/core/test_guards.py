"""Sample guards: hostile or implausible input is dropped and counted, genuine input never is."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from teleop_bringup.experiment.runner import Recording, Setup, run
from teleop_bringup.experiment.scenarios import SCENARIOS, scenario
from teleop_core.device import LM2070
from teleop_core.errors import ConfigError
from teleop_core.guards import (
    COUNTER_KEYS,
    Plausibility,
    Rejection,
    SampleGuard,
)
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.site import RemoteLink
from teleop_master.controller import MasterConfig, MasterController
from teleop_master.rendering import EstimatedEnvironment, RenderingConfig
from teleop_slave.controller import SlaveConfig, SlaveController

DT = 1e-3
STATE = Plausibility.for_state(LM2070)
NAN = math.nan


def _sample(k: int, q: float = 0.01, v: float = 0.0, f: float = 0.0,
            echo: float = NAN) -> JointSample:
    return JointSample(k * DT, q, v, f, echo)


def _feed(guard: SampleGuard, samples: list[JointSample], lag: float = 0.0) -> list[bool]:
    return [guard.accept(s, s.stamp + lag) for s in samples]


def test_limits_come_from_the_device() -> None:
    assert (STATE.position_min_m, STATE.position_max_m) == pytest.approx((-0.06, 0.06))
    assert STATE.speed_max_m_s == pytest.approx(3.0 * LM2070.speed_limit_m_s)
    assert STATE.force_max_n == pytest.approx(100.0 * LM2070.force_limit_n)
    command = Plausibility.for_command(LM2070)
    assert command.force_max_n == pytest.approx(2.0 * LM2070.force_limit_n)
    assert not command.kinematics
    with pytest.raises(ConfigError):
        Plausibility(position_min_m=0.1, position_max_m=0.0)
    with pytest.raises(ConfigError):
        Plausibility(speed_max_m_s=NAN)
    with pytest.raises(ConfigError):
        SampleGuard(future_tolerance_s=-1.0)


@pytest.mark.parametrize(
    ("bad", "reason"),
    [
        (JointSample(0.002, NAN, 0.0, 0.0), Rejection.NONFINITE),
        (JointSample(0.002, 0.01, 0.0, math.inf), Rejection.NONFINITE),
        (JointSample(NAN, 0.01, 0.0, 0.0), Rejection.NONFINITE),
        (JointSample(0.002, 0.01, 0.0, 0.0, -math.inf), Rejection.NONFINITE),
        (JointSample(0.002, 1e30, 0.0, 0.0), Rejection.IMPLAUSIBLE),
        (JointSample(0.002, 0.01, 1e30, 0.0), Rejection.IMPLAUSIBLE),
        (JointSample(0.002, 0.01, 0.0, -1e30), Rejection.IMPLAUSIBLE),
        (JointSample(0.002, 0.04, 0.0, 0.0), Rejection.IMPLAUSIBLE),  # 30 mm in 1 ms
        (JointSample(0.001, 0.01, 0.0, 0.0), Rejection.OUT_OF_ORDER),  # duplicate stamp
        (JointSample(0.0005, 0.01, 0.0, 0.0), Rejection.OUT_OF_ORDER),
        (JointSample(0.2, 0.01, 0.0, 0.0), Rejection.FUTURE),
        (JointSample(0.002, 0.01, 0.0, 0.0, 0.2), Rejection.FUTURE),  # echo from the future
    ],
)
def test_every_rejection_reason_is_counted(bad: JointSample, reason: Rejection) -> None:
    guard = SampleGuard(STATE)
    assert guard.accept(_sample(1), 0.1)
    assert not guard.accept(bad, 0.1)
    assert guard.counts == {r: int(r is reason) for r in Rejection}
    assert guard.last == _sample(1)  # a rejected sample moves nothing
    assert guard.accept(JointSample(0.003, 0.0105, 0.0, 0.0), 0.1)
    assert guard.counters("remote_")[f"remote_dropped_{reason.value}"] == 1


def test_layout_errors_of_a_codec_are_counted_in_the_same_place() -> None:
    guard = SampleGuard(STATE)
    guard.reject(Rejection.LAYOUT)
    assert guard.counters() == {key: int(r is Rejection.LAYOUT) for r, key in COUNTER_KEYS.items()}
    assert guard.dropped == 1


def test_a_rejected_future_stamp_never_latches_the_order_guard() -> None:
    """One message stamped int32-max seconds used to stop the stream for good."""
    guard = SampleGuard(STATE)
    assert _feed(guard, [_sample(k) for k in range(1, 5)]) == [True] * 4
    assert not guard.accept(JointSample(float(2**31), 0.01, 0.0, 0.0), 5 * DT)
    assert _feed(guard, [_sample(k) for k in range(5, 100)]) == [True] * 95
    assert guard.counts[Rejection.FUTURE] == 1
    assert guard.last_stamp == pytest.approx(99 * DT)


def test_a_slow_clock_within_the_tolerance_is_not_the_future() -> None:
    guard = SampleGuard(STATE, future_tolerance_s=0.005)
    assert guard.accept(_sample(10), 10 * DT - 0.004)
    assert not guard.accept(_sample(20), 20 * DT - 0.006)


def test_position_steps_are_judged_against_the_stamp_difference() -> None:
    """A jump is implausible only if faster than the speed bound allows; a later genuine
    sample after a gap is accepted (the allowance grows with the stamps), so no lockout."""
    guard = SampleGuard(STATE)
    assert guard.accept(_sample(1, q=0.0), 1.0)
    assert not guard.accept(_sample(2, q=0.05), 1.0)
    assert guard.accept(_sample(30, q=0.05), 1.0)  # 50 mm in 29 ms: under 9.6 m/s


def test_an_effort_only_stream_checks_the_effort_alone() -> None:
    guard = SampleGuard(Plausibility.for_command(LM2070))
    assert guard.accept(JointSample(0.001, NAN, NAN, 11.64), 0.001)
    assert not guard.accept(JointSample(0.002, NAN, NAN, 30.0), 0.002)
    assert not guard.accept(JointSample(0.003, NAN, NAN, NAN), 0.003)
    assert guard.counts[Rejection.IMPLAUSIBLE] == guard.counts[Rejection.NONFINITE] == 1


def test_fault_latch_sets_after_consecutive_implausible_and_clears_after_recovery() -> None:
    guard = SampleGuard(STATE, fault_after=3, recover_after=10)
    k = 1
    assert guard.accept(_sample(k), k * DT)
    for _ in range(2):  # two in a row, then a good one: no fault
        k += 1
        assert not guard.accept(_sample(k, q=1e30), k * DT)
    k += 1
    assert guard.accept(_sample(k), k * DT)
    assert not guard.faulted
    for _ in range(3):
        k += 1
        guard.accept(_sample(k, v=1e30), k * DT)
    assert guard.faulted
    assert guard.fault_reason.startswith("implausible: velocity")
    for i in range(10):
        assert guard.faulted
        k += 1
        assert guard.accept(_sample(k), k * DT)
        k += 1
        assert not guard.accept(_sample(k - 1), k * DT)  # duplicates leave the latch alone
        if i == 4:  # a non-finite sample restarts the recovery
            k += 1
            assert not guard.accept(_sample(k, f=NAN), k * DT)
            assert guard.faulted
    assert guard.faulted  # 10 accepted, but the streak restarted after the 5th
    for _ in range(5):
        k += 1
        guard.accept(_sample(k), k * DT)
    assert not guard.faulted


def test_remote_link_is_not_fresh_while_faulted() -> None:
    link = RemoteLink(0.05, STATE)
    k = 1
    assert link.accept(_sample(k), k * DT)
    for _ in range(3):
        k += 1
        assert not link.accept(JointSample(float(2**31), 0.01, 0.0, 0.0), k * DT)
    assert link.faulted
    assert link.fault_reason.startswith("future")
    for _ in range(9):
        k += 1
        assert link.accept(_sample(k), k * DT)
        assert not link.fresh(k * DT)
    k += 1
    assert link.accept(_sample(k), k * DT)
    assert link.fresh(k * DT)
    assert not link.accept(_sample(k, q=NAN), k * DT)
    assert not link.accept(_sample(k), k * DT)
    assert (link.dropped_nonfinite, link.dropped_out_of_order) == (1, 1)
    assert not link.fresh(k * DT + 0.06)  # stale


def _slave_state_run(hostile: dict[float, list[JointSample]], seconds: float = 1.6) -> Recording:
    """thesis-6.2.2 (300 ms each way, predictor); `hostile` samples reach the master's slave
    link at the given times, just before the genuine one."""
    chosen = scenario("thesis-6.2.2")
    setup = chosen.build(chosen.resolve([f"duration={seconds}", "motion_start=0.7"]))
    master = setup.master
    on_slave_state = master.on_slave_state

    def injected(sample: JointSample, now: float) -> bool:
        for at, samples in hostile.items():
            if abs(now - at) < 0.5 * setup.dt:
                for bad in samples:
                    on_slave_state(bad, now)
        return on_slave_state(sample, now)

    master.on_slave_state = injected  # type: ignore[method-assign]
    return run(setup)


def test_absurd_remote_slave_states_never_reach_the_actuators() -> None:
    """Position or velocity 1e30 on the remote slave state (once saturated both actuators for
    seconds) are dropped: the run is bit-identical to one without them."""
    genuine = _slave_state_run({})
    hostile = _slave_state_run({
        1.0: [JointSample(0.7, 1e30, 0.0, 0.0, 0.4)],
        1.2: [JointSample(0.9, 0.01, 1e30, 0.0, 0.6)],
        1.3: [JointSample(float(2**31), 0.01, 0.0, 0.0, 0.7)],
    })
    for name, values in genuine.signals.items():
        assert np.array_equal(values, hostile[name], equal_nan=True), name


def test_a_stream_of_absurd_slave_states_puts_the_master_in_its_safe_state() -> None:
    genuine = _slave_state_run({})
    hostile = _slave_state_run({1.0: [JointSample(0.7, 1e30, 0.0, 0.0)] * 3})
    t = hostile["t"]
    assert np.any(hostile["master_safe"][(t > 1.0) & (t < 1.01)] == 1.0)
    assert not np.any(genuine["master_safe"][t > 0.7])
    # The prediction stays where the slave is (it restarts from the delayed measurement after
    # the safe state, as after any outage); no actuator saturates, as 1e30 once made both do.
    assert np.nanmax(np.abs(hostile["q_s_hat"])) < 1.5 * np.nanmax(np.abs(genuine["q_s_hat"]))
    assert np.nanmax(np.abs(hostile["u_s"])) < 0.5 * LM2070.force_limit_n
    assert np.nanmax(np.abs(hostile["u_m"])) < 0.5 * LM2070.force_limit_n


def test_controllers_drop_absurd_and_future_device_samples() -> None:
    slave = SlaveController(SlaveConfig(dt=DT))
    master = MasterController(MasterConfig(dt=DT))
    for controller in (slave, master):
        assert controller.step(JointSample(DT, 0.0, 0.0, 0.0)) is not None
        assert controller.step(JointSample(2 * DT, 1e30, 0.0, 0.0)) is None
        assert controller.step(JointSample(3 * DT, 0.0, 0.0, 1e30)) is None
        assert controller.step(JointSample(4 * DT, 0.0, 0.0, 0.0), now=4 * DT - 0.1) is None
        assert controller.step(JointSample(5 * DT, 0.0, 0.0, 0.0), now=5 * DT) is not None
        guard = controller.device_guard
        assert guard.counts[Rejection.IMPLAUSIBLE] == 2
        assert guard.counts[Rejection.FUTURE] == 1
        assert controller.dropped_device_samples == 3
        assert guard.faulted  # three in a row: safe state until it recovers
        out = controller.step(JointSample(6 * DT, 0.0, 0.0, 0.0))
        assert out is not None
        assert out.safe


def _estimate(k: float, b: float, q_e: float, t: float = 0.0,
              model: str = "spring_damper") -> EnvironmentEstimate:
    return EnvironmentEstimate(t, model, {"stiffness": k, "damping": b}, q_e, True)


def test_environment_estimates_are_rejected_or_clipped() -> None:
    env = EstimatedEnvironment(RenderingConfig())
    for estimate in (
        _estimate(1e30, 10.0, 0.01),  # implausible
        _estimate(1000.0, -1e30, 0.01),
        _estimate(1000.0, 10.0, 1e30),  # surface outside the travel
        _estimate(1000.0, 10.0, 0.01, t=float(2**31)),  # from the future
        _estimate(1000.0, 10.0, math.inf),
    ):
        env.update(estimate, 1.0)
    counts = env.rejections.counts
    assert (counts[Rejection.IMPLAUSIBLE], counts[Rejection.FUTURE],
            counts[Rejection.NONFINITE]) == (3, 1, 1)
    assert env.force(0.02, 0.0, 1.0) == 0.0  # nothing was taken
    env.update(_estimate(1000.0, 10.0, NAN), 1.0)  # before the first contact: ignored
    assert (env.rejected, env.without_surface) == (5, 1)
    env.update(_estimate(-500.0, -400.0, 0.01), 1.0)  # an honest transient: clipped
    assert env.rejected == 5
    assert env.force(0.02, 0.1, 1.1) == 0.0


def test_an_affine_estimate_must_place_its_surface_where_its_parameters_do() -> None:
    env = EstimatedEnvironment(RenderingConfig(model="spring_damper_affine"))

    def affine(k: float, c: float, q_e: float) -> EnvironmentEstimate:
        return EnvironmentEstimate(0.0, "spring_damper_affine",
                                   {"stiffness": k, "damping": 0.0, "offset": c}, q_e, True)

    env.update(affine(2.0, 6.6, -3.3), 0.0)  # q_e = -c/k far outside the travel: honest
    env.update(affine(-5.0, 1.0, 0.01), 0.0)  # k <= 0: the latched surface, in the travel
    assert env.rejected == 0
    env.update(affine(1e-25, 0.0, -1e30), 0.0)  # q_e disagrees with -c/k
    env.update(affine(-5.0, 1.0, 1.0), 0.0)  # latched surface outside the travel
    assert env.rejections.counts[Rejection.IMPLAUSIBLE] == 2


def _quick(name: str) -> Setup:
    """A short run of `name` that still reaches contact (and, for 6.2.2, both materials)."""
    chosen = scenario(name)
    short = ["duration=1.6", "motion_start=0.2", "frequency=1.5"]
    if chosen.defaults.get("contact_start", 3.0):
        short += ["contact_start=0.5", "hard_start=1.0"]
    return chosen.build(chosen.resolve(short))


@pytest.mark.parametrize("name", [*SCENARIOS, "predictor-off"])
def test_genuine_data_never_trips_a_guard(name: str) -> None:
    """Short offline runs of every scenario (and 6.2.2 without predictor, whose slave hits its
    end stops at 2 m/s, RFOB 250 N): every guard counter is zero, no guard faults."""
    if name == "predictor-off":
        chosen = scenario("thesis-6.2.2")
        setup = chosen.build(chosen.resolve(["predictor=off", "duration=1.6", "contact_start=0.5",
                                             "motion_start=0.2"]))
    else:
        setup = _quick(name)
    recording = run(setup)
    assert np.all(np.isfinite(recording["u_m"]))
    master, slave = setup.master, setup.slave
    for guard in (master.link, slave.link, master.device_guard, slave.device_guard):
        assert guard.dropped == 0, guard.counters()
        assert not guard.faulted
    if master.renderer is not None:
        assert isinstance(master.renderer, EstimatedEnvironment)
        assert master.renderer.rejected == 0, master.renderer.rejections.counters()


def test_the_master_link_judges_the_slave_device() -> None:
    """The master's remote link takes its bounds from `slave_nominal`."""
    long_slave = replace(LM2070, position_min_m=-0.5, position_max_m=0.5)
    master = MasterController(MasterConfig(dt=DT, slave_nominal=long_slave))
    assert master.link.accept(JointSample(DT, 0.3, 0.0, 0.0), DT)
    assert not master.device_guard.accept(JointSample(DT, 0.3, 0.0, 0.0), DT)
