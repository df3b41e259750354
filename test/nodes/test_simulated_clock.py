"""`teleop_runtime.clock.SimulatedClock`: one /clock input for every node of a process."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from teleop_runtime.contract import CLOCK_QOS, to_time
from teleop_runtime.session import Session

from teleop_core import topics

pytestmark = pytest.mark.ros


def _node(session: Session, name: str, sim_time: bool) -> Node:
    return rclpy.create_node(name, context=session.context, parameter_overrides=[
        Parameter("use_sim_time", value=sim_time)])


def _seconds(node: Node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _clock_subscriptions(node: Node) -> list[str]:
    return [i.node_name for i in node.get_subscriptions_info_by_topic(topics.CLOCK)]


def test_nodes_on_simulated_time_share_one_clock_subscription(ros_domain: int) -> None:
    with Session("test_clock", domain_id=ros_domain) as session:
        heard: list[float] = []
        session.clock.listen(heard.append)
        first, second = _node(session, "first", True), _node(session, "second", True)
        wall = _node(session, "wall", False)
        for node in (first, second, wall):
            session.add(node)
        assert _clock_subscriptions(wall) == ["first"]

        publisher = wall.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
        end = time.monotonic() + 10.0
        while not heard and time.monotonic() < end:
            publisher.publish(Clock(clock=to_time(12.5)))
            session.spin_once(0.05)
        assert heard
        assert heard[-1] == 12.5
        assert _seconds(first) == _seconds(second) == 12.5
        assert _seconds(wall) > 1e9  # the node on system time stays there


def test_a_clock_source_sets_the_process_clocks_without_a_subscription(
        ros_domain: int) -> None:
    with Session("test_clock", domain_id=ros_domain) as session:
        set_clock = session.clock.drive()
        heard: list[float] = []
        session.clock.listen(heard.append)
        first, second = _node(session, "first", True), _node(session, "second", True)
        session.add(first)
        session.add(second)
        assert _clock_subscriptions(first) == []
        set_clock(3.25)
        assert _seconds(first) == _seconds(second) == 3.25
        assert heard == [3.25]
        with pytest.raises(RuntimeError, match="before any node"):
            session.clock.drive()
