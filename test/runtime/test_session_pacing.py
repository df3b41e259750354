"""`Session.spin_once` sleeps until the earliest moment a wake asked for, each wake's wait
counted from its own return (a fake clock: no timing is measured)."""

from __future__ import annotations

import pytest
from teleop_runtime.session import Session

from teleop_runtime import session as session_module

pytestmark = pytest.mark.ros


class _FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class _RecordingExecutor:
    def __init__(self, waits: list[float]) -> None:
        self.waits = waits

    def spin_once(self, timeout_sec: float) -> None:
        self.waits.append(timeout_sec)


def test_a_wake_followed_by_slow_work_is_not_overslept(
    ros_domain: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = _FakeClock()
    waits: list[float] = []

    def relay() -> float:  # due again in 0.5 ms
        return 5e-4

    def site_period() -> float:  # takes 0.3 ms, due again in 1 ms
        clock.now += 3e-4
        return 1e-3

    with Session("pacing_test", domain_id=ros_domain) as session:
        session.add_wake(relay)
        session.add_wake(site_period)
        with monkeypatch.context() as patch:
            patch.setattr(session_module.time, "monotonic", clock)
            patch.setattr(session, "executor", _RecordingExecutor(waits))
            session.spin_once()
            session.spin_once(1e-4)
    # The relay's 0.5 ms count from its return, before the 0.3 ms of the site's period;
    # the caller's bound counts from the call, and the site's period used it up.
    assert waits == [pytest.approx(2e-4, abs=1e-12), 0.0]
