"""Fixtures shared by the tests that start ROS nodes."""

from __future__ import annotations

import itertools
import os

import pytest

_DOMAINS = itertools.cycle(range(100 + (os.getpid() % 12) * 10, 110 + (os.getpid() % 12) * 10))
"""Ten ROS domain ids for this pytest run, chosen from its pid: two runs on one machine (a
developer's and CI's) rarely share one, and a test never reuses the previous test's."""


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """An isolated ROS domain for one test: `ROS_DOMAIN_ID` set to a fresh id and discovery
    kept on this host (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`) for the test and every
    process it starts; returns the id (pass it to `Graph(domain_id=...)` or rclpy.init)."""
    domain = next(_DOMAINS)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain
