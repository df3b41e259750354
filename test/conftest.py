"""Fixtures shared by the tests that start ROS nodes."""

from __future__ import annotations

import itertools
import os
from collections.abc import Generator, Iterator

import pytest
from teleop_bringup.host import HostMeter
from teleop_bringup.processes import clean_dead_ports

_DOMAINS = itertools.cycle(range(100 + (os.getpid() % 12) * 10, 110 + (os.getpid() % 12) * 10))
"""Ten ROS domain ids for this pytest run, chosen from its pid: two runs on one machine (a
developer's and CI's) rarely share one, and a test never reuses the previous test's."""
_HELD: set[int] = set()
"""Ids that a `ros_domain_module` holds: no other fixture hands them out meanwhile."""


def _fresh_domain() -> int:
    return next(d for d in _DOMAINS if d not in _HELD)


def _isolate(monkeypatch: pytest.MonkeyPatch, domain: int) -> None:
    clean_dead_ports(domain)  # an earlier test's SIGKILLed processes (docs/nodes.md)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """An isolated ROS domain for one test: `ROS_DOMAIN_ID` set to a fresh id and discovery
    kept on this host (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`) for the test and every
    process it starts; returns the id (pass it to `Graph(domain_id=...)` or rclpy.init)."""
    domain = _fresh_domain()
    _isolate(monkeypatch, domain)
    return domain


@pytest.fixture(scope="module")
def ros_domain_module() -> Iterator[int]:
    """`ros_domain` for module-scoped fixtures (a graph or rclpy context that the tests of a
    module share): one id from the same pool, set for the whole module and held meanwhile, so
    a test of the module that asks for `ros_domain` gets another one."""
    domain = _fresh_domain()
    _HELD.add(domain)
    try:
        with pytest.MonkeyPatch.context() as monkeypatch:
            _isolate(monkeypatch, domain)
            yield domain
    finally:
        _HELD.discard(domain)



HOST_LOAD = pytest.StashKey[str]()
"""What `pytest_runtest_call` measured for a live test."""


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, None, None]:
    """Measure what the machine did while a live (`ros`) test ran: its report carries the
    host's steal and the busy CPU (`teleop_bringup.host`; a section shown with a failure)."""
    if item.get_closest_marker("ros") is None:
        return (yield)
    meter = HostMeter()
    try:
        return (yield)
    finally:
        load = meter.read()
        if load is not None:
            item.stash[HOST_LOAD] = str(load)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
        item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    """Attach the host load measured during a live test's call to its report."""
    report = yield
    if call.when == "call" and HOST_LOAD in item.stash:
        report.sections.append(("host", item.stash[HOST_LOAD]))
    return report
