"""DeviceBehaviour: hold, timeout, setpoint latency, dropped commands — analytic, device time."""

from __future__ import annotations

import math

import pytest
from teleop_core.errors import ConfigError
from teleop_sim.device_behaviour import DeviceBehaviour

T = 1e-3
"""Device period (s)."""


def periods(device: DeviceBehaviour, n: int, first: int = 0) -> list[float]:
    """The forces of periods first..first+n-1 (period k starts at k·T)."""
    return [device.period(k * T) for k in range(first, first + n)]


def test_a_command_is_held_until_the_next_one() -> None:
    device = DeviceBehaviour(command_timeout_s=10.0)
    assert periods(device, 3) == [0.0, 0.0, 0.0]  # nothing yet: zero force
    assert device.take(3 * T, 2.5, 3 * T)
    assert periods(device, 5, first=3) == [2.5] * 5  # zero-order hold
    assert device.take(8 * T, -1.0, 8 * T)
    assert periods(device, 2, first=8) == [-1.0, -1.0]
    assert device.commands == 2
    assert (device.command, device.command_stamp) == (-1.0, 8 * T)


def test_the_last_command_of_a_period_is_the_one_applied() -> None:
    device = DeviceBehaviour()
    for force in (1.0, 2.0, 3.0):
        device.take(0.0, force, 0.0)
    assert device.period(0.0) == 3.0
    assert device.commands == 3


def test_zero_force_exactly_after_the_timeout_of_device_time() -> None:
    """A command that arrived in period a is applied over every period whose start is at most
    `timeout` after a·T; from the first period that starts later on, zero force."""
    timeout = 5 * T
    device = DeviceBehaviour(command_timeout_s=timeout)
    assert device.period(0.0) == 0.0
    assert device.zero_force  # no command yet: the safe state
    device.take(0.0, 1.5, 0.0)  # arrived in period 0
    forces = []
    flags = []
    for k in range(10):
        forces.append(device.period(k * T))
        flags.append(device.zero_force)
    assert forces == [1.5] * 6 + [0.0] * 4  # periods 0..5 start ≤ 5 T after the arrival
    assert flags == [False] * 6 + [True] * 4
    device.take(10 * T, 0.5, 10 * T)  # a new command resumes the hold
    assert device.period(10 * T) == 0.5
    assert not device.zero_force


def test_the_timeout_may_change_while_running() -> None:
    device = DeviceBehaviour(command_timeout_s=1.0)
    device.take(0.0, 1.0, 0.0)
    assert device.period(0.5) == 1.0
    device.command_timeout_s = 0.25
    assert device.period(0.5) == 0.0
    with pytest.raises(ConfigError):
        device.command_timeout_s = 0.0
    with pytest.raises(ConfigError):
        device.command_timeout_s = math.nan


def test_without_a_timeout_the_hold_lasts_for_ever() -> None:
    device = DeviceBehaviour()
    device.take(0.0, 2.0, 0.0)
    assert device.period(1e9) == 2.0
    assert not device.zero_force


@pytest.mark.parametrize("latency", [0, 1, 2, 5])
def test_a_latency_of_n_periods_delays_by_n_periods(latency: int) -> None:
    """A force step in period 3 shows in period 3 + N; the zeros before it too."""
    device = DeviceBehaviour(command_timeout_s=1.0, setpoint_latency=latency)
    forces = []
    for k in range(12):
        if k == 3:
            device.take(k * T, 4.0, k * T)
        forces.append(device.period(k * T))
    assert forces == [0.0] * (3 + latency) + [4.0] * (9 - latency)


def test_with_latency_the_timeout_zero_is_delayed_too() -> None:
    device = DeviceBehaviour(command_timeout_s=2 * T, setpoint_latency=1)
    device.take(0.0, 1.0, 0.0)
    assert periods(device, 6) == [0.0, 1.0, 1.0, 1.0, 0.0, 0.0]


def test_upcoming_is_the_next_periods_force_once_there_is_a_latency() -> None:
    device = DeviceBehaviour(setpoint_latency=1)
    device.take(0.0, 3.0, 0.0)
    assert device.period(0.0) == 0.0  # period 0 ends; its setpoint is period 1's force
    assert device.upcoming == 3.0
    assert device.period(T) == 3.0
    with pytest.raises(ConfigError):
        _ = DeviceBehaviour().upcoming


def test_non_finite_and_out_of_order_commands_are_dropped_and_counted() -> None:
    device = DeviceBehaviour()
    assert device.take(1.0, 2.0, 0.0)
    assert not device.take(2.0, math.nan, 0.0)
    assert not device.take(2.0, math.inf, 0.0)
    assert not device.take(math.nan, 1.0, 0.0)
    assert not device.take(0.5, 7.0, 0.0)  # older than the held command
    assert device.take(1.0, 3.0, 0.0)  # the same stamp is not out of order
    assert device.period(0.0) == 3.0
    assert (device.commands, device.dropped_nonfinite, device.dropped_out_of_order) == (2, 3, 1)


def test_reset_forgets_the_command_and_the_waiting_forces() -> None:
    device = DeviceBehaviour(setpoint_latency=2)
    device.take(5.0, 1.0, 0.0)
    periods(device, 3)
    device.reset()
    assert device.command == 0.0
    assert periods(device, 3, first=3) == [0.0, 0.0, 0.0]
    assert device.take(0.0, 1.0, 0.0)  # stamps start over
    assert device.commands == 2  # the counters stay


def test_bad_latency_is_refused() -> None:
    with pytest.raises(ConfigError):
        DeviceBehaviour(setpoint_latency=-1)
