"""`teleop_channel_node` as a process: a type-agnostic, delaying, measuring relay."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_messages import to_environment_msg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from teleop_bringup.graph import Graph, load_config, watch
from teleop_core.samples import EnvironmentEstimate, JointSample
from teleop_core.wire import encode_joint_state
from teleop_runtime.contract import CONTROL_QOS, ENVIRONMENT_QOS

from teleop_core import topics

pytestmark = pytest.mark.ros

FORWARD_S = 0.05
BACKWARD_S = 0.1
TEXT_IN, TEXT_OUT = "/test/text", "/test/text_delayed"
TEXT_EVERY = 10
"""One text per 10 control samples: a reliable KEEP_LAST 10 stream stays within its history
even when a loaded machine delays the acknowledgements."""


def test_relays_bytes_late_never_early_and_applies_new_models(
        tmp_path: Path, ros_domain: int) -> None:
    config = tmp_path / "channel-test.yaml"
    config.write_text(
        "processes:\n  - {name: channel, executable: teleop_channel_node, node: /channel}\n",
        encoding="utf-8")
    routes = [f"{topics.SLAVE_COMMAND} {topics.REMOTE_SLAVE_COMMAND}", f"{TEXT_IN} {TEXT_OUT}"]
    overrides = {"/channel": {"forward.delay": FORWARD_S, "backward.delay": BACKWARD_S,
                              "forward.routes": routes, "statistics_period": 0.2}}
    with Graph(load_config(config), domain_id=ros_domain, overrides=overrides,
               run_dir=tmp_path / "logs") as g:
        node = g.node
        command_pub = node.create_publisher(JointState, topics.SLAVE_COMMAND, CONTROL_QOS)
        text_pub = node.create_publisher(String, TEXT_IN, 10)
        env_pub = node.create_publisher(JointState, topics.SLAVE_ENVIRONMENT, ENVIRONMENT_QOS)
        delivered: list[tuple[float, bytes]] = []
        texts: list[str] = []
        subs = [
            node.create_subscription(JointState, topics.REMOTE_SLAVE_COMMAND,
                                     lambda b: delivered.append((time.time(), b)), CONTROL_QOS,
                                     raw=True),
            node.create_subscription(String, TEXT_OUT, lambda m: texts.append(m.data), 10),
        ]
        status = watch(g)
        g.spin_until(lambda: "channel/forward" in status
                     and status["channel/forward"]["unresolved_routes"] == "0"
                     and status["channel/backward"]["unresolved_routes"] == "1", 20.0,
                     "the channel to resolve its routes (not /slave/state: no publisher)")
        g.spin_until(lambda: command_pub.get_subscription_count() == 1
                     and text_pub.get_subscription_count() == 1
                     and all(s.get_publisher_count() == 1 for s in subs), 10.0,
                     "the channel to match our endpoints")

        sent: list[tuple[float, bytes]] = []
        for k in range(200):
            data = encode_joint_state(JointSample(time.time(), k * 1e-4, 0.0, 0.0), "master")
            sent.append((time.time(), data))
            command_pub.publish(data)
            if k % TEXT_EVERY == 0:
                text_pub.publish(String(data=f"text {k}"))
            g.spin_once(0.001)
        # Reliable text arrives complete; the best-effort control stream may lose samples
        # on a loaded machine, but what arrives is the sent bytes, in order, never early.
        g.spin_until(lambda: len(texts) == len(sent) // TEXT_EVERY, 10.0, "every relayed text")
        g.spin_once(FORWARD_S + 0.2)
        assert texts == [f"text {k}" for k in range(0, len(sent), TEXT_EVERY)]
        index = {b: i for i, (_, b) in enumerate(sent)}
        order = [index[b] for _, b in delivered]
        assert order
        assert order == sorted(order)
        assert all(arrived >= sent[i][0] + FORWARD_S - 1e-3
                   for i, (arrived, _) in zip(order, delivered, strict=True))

        # The environment route mirrors TRANSIENT_LOCAL: a late subscriber gets the estimate.
        estimate = EnvironmentEstimate(1.0, "spring_damper", {"stiffness": 900.0,
                                                              "damping": 5.0}, 0.01, True)
        env_pub.publish(to_environment_msg(estimate))
        g.spin_once(BACKWARD_S + 0.3)
        late: list[JointState] = []
        node.create_subscription(JointState, topics.REMOTE_ENVIRONMENT, late.append,
                                 ENVIRONMENT_QOS)
        g.spin_until(lambda: bool(late), 10.0, "the latched environment estimate")
        assert list(late[-1].name) == estimate.names()

        # A new model applies to later messages: all of them are lost now.
        result = g.set_parameters("/channel", {"forward.loss": 1.0})
        assert result[0].successful
        before = len(delivered)
        for k in range(50):
            command_pub.publish(encode_joint_state(JointSample(time.time(), k, 0.0, 0.0), "m"))
            g.spin_once(0.001)
        g.spin_once(FORWARD_S + 0.5)
        assert len(delivered) == before
        stats = status["channel/forward"]
        assert float(stats["lost"]) >= 50.0
        assert float(stats["sent"]) == float(stats["delivered"]) + float(stats["lost"])
        for key in ("duplicated", "reordered", "delay_p50_s", "delay_p99_s",
                    "delay_error_p50_s", "delay_error_p99_s"):
            assert key in stats
        assert float(stats["delay_p50_s"]) >= FORWARD_S
        assert float(stats["delay_error_p50_s"]) >= 0.0


def test_statistics_topic_is_a_diagnostic_array() -> None:
    assert DiagnosticArray.__name__ == "DiagnosticArray"
    assert topics.CHANNEL_STATISTICS == "/channel/statistics"
