"""Observer-predictor (4.19-4.26) under constant delay on a nominal slave."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from teleop_channel.delay_line import DelayLine
from teleop_channel.delay_models import ConstantDelay
from teleop_core.control.bilateral import MotionGains
from teleop_core.control.predictor import ObserverPredictor
from teleop_core.device import LM2070
from teleop_core.samples import JointSample
from teleop_core.site import ObserverConfig
from teleop_master.controller import ControlMode, ForceFeedback, MasterConfig, MasterController
from teleop_slave.controller import SlaveConfig, SlaveController

DT = 1e-3
FRICTIONLESS = ObserverConfig(friction=ObserverConfig().friction.__class__())
IDEAL = replace(LM2070, position_min_m=-1e3, position_max_m=1e3, speed_limit_m_s=1e3)
"""The ideal plant of `_run` has no end stops: without the predictor it leaves the LM2070's
travel and speed, whose samples the controllers' guards would drop."""


def _run(delay_c: float, delay_m: float, seconds: float, q_s0: float,
         predictor: bool = True, push: float = 0.0,
         lost: tuple[float, float] = (math.inf, math.inf)) -> dict[str, np.ndarray]:
    """Nominal slave plant; `push` (N) is an unmodelled force on the slave during 1.0-1.1 s;
    the slave states sent during `lost` (s) never arrive."""
    gains = MotionGains()
    master = MasterController(MasterConfig(
        dt=DT, observers=FRICTIONLESS, mode=ControlMode.MOTION, predictor=predictor,
        force_feedback=ForceFeedback.NONE, motion=gains, slave_nominal=IDEAL))
    slave = SlaveController(SlaveConfig(dt=DT, observers=FRICTIONLESS, convergence=gains,
                                        nominal=IDEAL))
    rng = np.random.default_rng(0)
    fwd: DelayLine[JointSample] = DelayLine(ConstantDelay(delay_c), rng)
    bwd: DelayLine[JointSample] = DelayLine(ConstantDelay(delay_m), rng)
    mass = LM2070.mass_kg
    q_s, v_s = q_s0, 0.0
    applied = 0.0  # what the slave plant applied over the last period (its device/state effort)
    n = int(seconds / DT)
    log = {k: np.full(n, math.nan) for k in ("t", "q_m", "q_s", "q_hat", "safe", "starts")}
    starts = 0
    for k in range(n):
        t = k * DT
        q_m = 0.005 * (1 - math.cos(2 * math.pi * 0.5 * t))
        v_m = 0.005 * 2 * math.pi * 0.5 * math.sin(2 * math.pi * 0.5 * t)
        for c in fwd.pop_due(t):
            slave.on_command(c, t)
        for s in bwd.pop_due(t):
            master.on_slave_state(s, t)
        started = master.predictor is not None and master.predictor.started
        m_out = master.step(JointSample(t, q_m, v_m, 0.0))
        s_out = slave.step(JointSample(t, q_s, v_s, applied))
        assert m_out is not None
        assert s_out is not None
        starts += master.predictor is not None and master.predictor.started and not started
        log["safe"][k], log["starts"][k] = m_out.safe, starts
        if m_out.slave_command is not None:
            fwd.push(m_out.slave_command, t)
        if not lost[0] <= t < lost[1]:
            bwd.push(s_out.state, t)
        log["t"][k], log["q_m"][k], log["q_s"][k] = t, q_m, q_s
        log["q_hat"][k] = m_out.slave_position
        external = push if 1.0 <= t < 1.1 else 0.0
        applied = s_out.force_command_n
        v_s += (applied + external) / mass * DT  # nominal plant A_n q̈ = F
        q_s += v_s * DT
    return log


def test_prediction_converges_to_the_undelayed_slave_state() -> None:
    """A disturbance the model does not know makes them differ; they re-converge (4.21-4.26)."""
    d_c, d_m = 0.15, 0.10
    log = _run(d_c, d_m, 6.0, q_s0=0.002, push=2.0)
    shift = round(d_c / DT)
    error = np.abs(log["q_hat"][:-shift] - log["q_s"][shift:])
    t = log["t"][:-shift]
    before = (t > 0.5) & (t < 0.8)
    after_push = (t > 0.9) & (t < 1.5)
    late = t > 4.0
    assert np.max(error[before]) < 1e-9
    assert np.max(error[after_push]) > 1e-4
    assert np.max(error[late]) < 1e-3 * np.max(error[after_push])


def test_tracking_under_delay_needs_the_predictor() -> None:
    d = 0.3
    with_predictor = _run(d, d, 8.0, q_s0=0.0)
    without = _run(d, d, 8.0, q_s0=0.0, predictor=False)
    shift = round(d / DT)

    def rms(log: dict[str, np.ndarray]) -> float:
        e = log["q_s"][shift:] - log["q_m"][:-shift]
        late = log["t"][shift:] > 4.0
        return float(np.sqrt(np.mean(e[late] ** 2)))

    assert rms(with_predictor) < 0.02 * 0.005
    assert not np.isfinite(rms(without)) or rms(without) > 5 * rms(with_predictor)


def test_a_brief_safe_episode_is_carried_through_a_long_one_restarts() -> None:
    """Slave states lost for 50 ms: the master's link goes stale, it sends no command for the
    ~15 ms it is safe, the slave holds the last one, and so does the predictor over those
    periods — no restart, the prediction stays on the slave. Lost for 200 ms: safe for longer
    than the slave's watchdog, the predictor restarts from the delayed state, once."""
    d = 0.3
    shift = round(d / DT)
    for lost_s, restarts in ((0.05, 0), (0.2, 1)):
        log = _run(d, d, 4.0, q_s0=0.0, lost=(2.0, 2.0 + lost_s))
        t = log["t"]
        assert log["safe"][(t > 2.0 + d) & (t < 2.0 + d + lost_s)].any()
        assert log["starts"][-1] - log["starts"][t < 2.0][-1] == restarts
        # The prediction against the slave it predicts (one forward delay later), after the
        # link is back: millimetres off after a restart; carried through, on it from the
        # second period (the first still shows the model before the held periods: the
        # slave's travel over them, ~0.2 mm here).
        error = np.abs(log["q_hat"][:-shift] - log["q_s"][shift:])
        back = 2.0 + d + lost_s
        first = (t[:-shift] > back) & (t[:-shift] < back + 0.1)
        later = (t[:-shift] > back + 0.01) & (t[:-shift] < back + 0.1)
        if restarts:
            assert np.nanmax(error[later]) > 1e-3
        else:
            assert np.nanmax(error[first]) < 5e-4
            assert np.nanmax(error[later]) < 1e-9


def test_skipped_master_periods_hold_the_last_command_in_the_model() -> None:
    """The master's device skips periods 5-7: the slave held command 4 over them, and so does
    the model, which then agrees with one advanced every period under that same command."""
    gains = MotionGains()
    every, gapped = ObserverPredictor(DT, gains), ObserverPredictor(DT, gains)
    for p in (every, gapped):
        p.start(0.0, 0.0)

    def command(k: int) -> tuple[float, float, float]:
        return (0.5 if k < 5 else 0.1 * k, 1e-4 * k, 1e-3)

    for k in range(12):
        held = command(min(k, 4)) if 4 <= k <= 7 else command(k)
        every.advance(k * DT, *held)
        if not 5 <= k <= 7:
            gapped.advance(k * DT, *command(k))
    assert gapped.q_model == pytest.approx(every.q_model, rel=1e-12)
    assert gapped.v_model == pytest.approx(every.v_model, rel=1e-12)


def test_history_lookup_interpolates_and_refuses_outside_its_span() -> None:
    p = ObserverPredictor(DT, MotionGains(), cutoff_rad_s=10.0, history_s=0.01)
    p.start(0.0, 1.0)
    for k in range(30):
        p.advance(k * DT, 0.0, k * DT, 1.0)  # convergence target = the model's own path
    assert not p.correct(0.0, 1.0, 0.5, echo_stamp=0.0)  # forgotten (history 10 ms)
    assert not p.correct(0.0, 1.0, 0.5, echo_stamp=math.nan)
    assert p.correct(0.025, 1.0, 0.5, echo_stamp=0.025)
    q_hat, v_hat = p.prediction()
    assert q_hat == pytest.approx(p.q_model, abs=1e-6)
    assert v_hat == pytest.approx(p.v_model, abs=1e-6)
