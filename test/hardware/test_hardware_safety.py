"""Safety supervisor and the CiA 402 state machine (ROS-free, no bus)."""

import math

import pytest
from canopen.profiles.p402 import State402
from teleop_core.errors import ConfigError
from teleop_hardware.profile import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    DriveState,
    decode_statusword,
    statusword,
    transition,
)
from teleop_hardware.safety import SafetyLimits, SafetySupervisor, Trip

LIMITS = SafetyLimits(
    force_limit_n=5.0, position_min_m=-0.01, position_max_m=0.02, watchdog_s=0.01,
    heartbeat_timeout_s=0.1,
)


def armed(now: float = 0.0) -> SafetySupervisor:
    sup = SafetySupervisor(LIMITS)
    sup.arm(now)
    return sup


def test_starts_stopped_and_applies_nothing_before_arm() -> None:
    sup = SafetySupervisor(LIMITS)
    assert sup.trip_reason is Trip.STOPPED
    sup.command(3.0, 0.0)
    assert sup.output(0.0, 0.0) == 0.0


def test_no_command_yet_means_zero_force_and_no_watchdog() -> None:
    sup = armed()
    assert sup.output(0.05, 0.0) == 0.0
    assert sup.trip_reason is None


def test_saturates_at_the_force_limit() -> None:
    sup = armed()
    sup.command(12.0, 0.0)
    assert sup.output(0.001, 0.0) == 5.0
    assert sup.limited
    sup.command(-7.0, 0.001)
    assert sup.output(0.002, 0.0) == -5.0
    sup.command(2.0, 0.002)
    assert sup.output(0.003, 0.0) == 2.0
    assert not sup.limited


def test_soft_limits_remove_only_the_outward_push() -> None:
    sup = armed()
    sup.command(2.0, 0.0)
    assert sup.output(0.001, 0.021) == 0.0  # beyond max, pushing further out
    sup.command(-2.0, 0.001)
    assert sup.output(0.002, 0.021) == -2.0  # beyond max, pulling back in
    assert sup.output(0.003, -0.011) == 0.0  # beyond min, pushing further out
    sup.command(2.0, 0.003)
    assert sup.output(0.004, -0.011) == 2.0
    assert sup.output(0.005, math.nan) == 0.0  # no position measured yet


def test_watchdog_trips_after_the_gap_and_latches() -> None:
    sup = armed()
    sup.command(1.0, 0.0)
    assert sup.output(0.01, 0.0) == 1.0  # exactly the allowed gap
    assert sup.output(0.0101, 0.0) == 0.0
    assert sup.trip_reason is Trip.WATCHDOG
    sup.command(1.0, 0.011)  # a fresh command does not release the latch
    assert sup.output(0.012, 0.0) == 0.0
    sup.arm(0.02)
    assert sup.trip_reason is None
    assert sup.output(0.021, 0.0) == 0.0  # arm forgets the old command


def test_non_finite_commands_are_dropped_counted_and_do_not_feed_the_watchdog() -> None:
    sup = armed()
    sup.command(1.5, 0.0)
    for t, bad in ((0.004, math.nan), (0.008, math.inf)):
        assert not sup.command(bad, t)
    assert sup.dropped == 2
    assert sup.output(0.009, 0.0) == 1.5
    assert sup.output(0.011, 0.0) == 0.0
    assert sup.trip_reason is Trip.WATCHDOG


def test_heartbeat_loss_trips() -> None:
    sup = armed()
    for k in range(1, 10):
        t = 0.01 * k
        sup.command(1.0, t)
        sup.heartbeat(t)
        assert sup.output(t, 0.0) == 1.0
    sup.command(1.0, 0.2)
    assert sup.output(0.2, 0.0) == 0.0  # last heartbeat at 0.09 s, timeout 0.1 s
    assert sup.trip_reason is Trip.HEARTBEAT


def test_first_trip_is_kept() -> None:
    sup = armed()
    assert sup.trip(Trip.ESTOP)
    assert not sup.trip(Trip.FAULT)
    assert sup.trip_reason is Trip.ESTOP


@pytest.mark.parametrize(
    "kwargs",
    [
        {"force_limit_n": 0.0},
        {"watchdog_s": math.nan},
        {"heartbeat_timeout_s": -1.0},
        {"position_min_m": 0.03},
    ],
)
def test_invalid_limits(kwargs: dict[str, float]) -> None:
    values = {
        "force_limit_n": 5.0, "position_min_m": -0.01, "position_max_m": 0.02,
        "watchdog_s": 0.01, "heartbeat_timeout_s": 0.1,
    }
    values.update(kwargs)
    with pytest.raises(ConfigError):
        SafetyLimits(**values)


@pytest.mark.parametrize("state", list(DriveState))
def test_statusword_encodes_each_state_as_canopen_decodes_it(state: DriveState) -> None:
    word = statusword(state)
    assert decode_statusword(word) is state
    masks = State402.SW_MASK
    matches = [name for name, (mask, bits) in masks.items() if word & mask == bits]
    assert matches == [state.value]


S = DriveState


@pytest.mark.parametrize(
    ("state", "word", "expected"),
    [
        (S.SWITCH_ON_DISABLED, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 2
        (S.READY_TO_SWITCH_ON, CW_SWITCH_ON, S.SWITCHED_ON),  # 3
        (S.SWITCHED_ON, CW_ENABLE_OPERATION, S.OPERATION_ENABLED),  # 4
        (S.OPERATION_ENABLED, CW_SWITCH_ON, S.SWITCHED_ON),  # 5
        (S.SWITCHED_ON, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 6
        (S.READY_TO_SWITCH_ON, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 7
        (S.OPERATION_ENABLED, CW_SHUTDOWN, S.READY_TO_SWITCH_ON),  # 8
        (S.OPERATION_ENABLED, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 9
        (S.SWITCHED_ON, CW_QUICK_STOP, S.SWITCH_ON_DISABLED),  # 10
        (S.OPERATION_ENABLED, CW_QUICK_STOP, S.QUICK_STOP_ACTIVE),  # 11
        (S.QUICK_STOP_ACTIVE, CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),  # 12
        (S.QUICK_STOP_ACTIVE, CW_ENABLE_OPERATION, S.OPERATION_ENABLED),  # 16
        (S.QUICK_STOP_ACTIVE, CW_SHUTDOWN, S.QUICK_STOP_ACTIVE),
        (S.SWITCH_ON_DISABLED, CW_ENABLE_OPERATION, S.SWITCH_ON_DISABLED),
        (S.SWITCH_ON_DISABLED, CW_SWITCH_ON, S.SWITCH_ON_DISABLED),
        (S.FAULT, CW_ENABLE_OPERATION, S.FAULT),
        (S.FAULT_REACTION_ACTIVE, CW_FAULT_RESET, S.FAULT_REACTION_ACTIVE),
    ],
)
def test_device_transitions(state: DriveState, word: int, expected: DriveState) -> None:
    assert transition(state, word, previous_controlword=0) is expected


def test_fault_reset_acts_on_the_rising_edge_only() -> None:
    assert transition(S.FAULT, CW_FAULT_RESET, 0) is S.SWITCH_ON_DISABLED  # 15
    assert transition(S.FAULT, CW_FAULT_RESET, CW_FAULT_RESET) is S.FAULT


def test_canopen_path_to_operation_enabled_reaches_it_on_the_emulated_machine() -> None:
    """BaseNode402's transition table, applied to our device side, ends in OPERATION ENABLED."""
    for start in (S.SWITCH_ON_DISABLED, S.FAULT, S.QUICK_STOP_ACTIVE, S.SWITCHED_ON):
        state, previous = start, 0
        for _ in range(6):
            if state is S.OPERATION_ENABLED:
                break
            nxt = State402.next_state_indirect(state.value)
            if (state.value, "OPERATION ENABLED") in State402.TRANSITIONTABLE:
                nxt = "OPERATION ENABLED"
            word = State402.TRANSITIONTABLE[(state.value, nxt)]
            state, previous = transition(state, word, previous), word
        assert state is S.OPERATION_ENABLED, start
