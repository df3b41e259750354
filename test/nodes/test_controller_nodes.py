"""Master and slave nodes as processes, with the test as their devices and their remote site.

Every device sample is answered in its own callback; non-finite and out-of-order samples are
dropped and counted; a missing or stopped remote stream is the safe state (master: zero force
and no slave command; slave: hold, no echo), left when the stream comes back.
"""

from __future__ import annotations

import math
import time

import pytest
from sensor_msgs.msg import JointState
from teleop_bringup.graph import Graph, load_config, observe, watch
from teleop_core.control.bilateral import BilateralGains
from teleop_core.device import LM2070
from teleop_core.samples import JointSample
from teleop_core.wire import encode_joint_state
from teleop_runtime.contract import CONTROL_QOS

from teleop_core import topics

pytestmark = pytest.mark.ros

DT = 1e-3
STAMP_TOL = 1e-6
"""Stamps travel as integer nanoseconds: compare them to within a microsecond."""


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory, ros_domain_module: int) -> Graph:
    tmp = tmp_path_factory.mktemp("controllers")
    config = tmp / "controllers-test.yaml"
    config.write_text(
        "processes:\n"
        "  - {name: master, executable: teleop_master_node, node: /master/controller}\n"
        "  - {name: slave, executable: teleop_slave_node, node: /slave/controller}\n"
        "expect:\n"
        "  /master/device/state: [0, 1]\n  /master/remote/slave_state: [0, 1]\n"
        "  /master/device/command: [1, 0]\n  /master/slave_command: [1, 0]\n"
        "  /slave/device/state: [0, 1]\n  /slave/remote/slave_command: [0, 1]\n"
        "  /slave/device/command: [1, 0]\n  /slave/state: [1, 0]\n",
        encoding="utf-8")
    with Graph(load_config(config), domain_id=ros_domain_module, run_dir=tmp / "logs") as g:
        g.wait_connected(30.0)
        yield g

PAST_S = 0.2
"""The rig's stamps start this far in the past: a few dozen periods of k·DT ahead of the
start stay behind the nodes' clocks (samples from the future are dropped, docs/nodes.md)."""


class Rig:
    """The test side: fake devices and remote streams, and what the nodes answer."""

    def __init__(self, g: Graph) -> None:
        self.g = g
        node = g.node
        self.pubs = {t: node.create_publisher(JointState, t, CONTROL_QOS) for t in (
            topics.MASTER_DEVICE_STATE, topics.REMOTE_SLAVE_STATE, topics.SLAVE_DEVICE_STATE,
            topics.REMOTE_SLAVE_COMMAND)}
        self.obs = observe(g, [topics.MASTER_DEVICE_COMMAND, topics.SLAVE_COMMAND,
                               topics.SLAVE_DEVICE_COMMAND, topics.SLAVE_STATE])
        self.status = watch(g)
        g.spin_once(0.5)

    def send(self, topic: str, sample: JointSample) -> None:
        # The device streams carry the site's joint (the controllers check the layout).
        joint = "master" if topic == topics.MASTER_DEVICE_STATE else (
            "slave" if topic == topics.SLAVE_DEVICE_STATE else "x")
        self.pubs[topic].publish(encode_joint_state(sample, joint))

    def got(self, topic: str) -> list[JointSample]:
        return self.obs.joint[topic]

    def answered(self, topic: str, stamp: float) -> JointSample:
        """Wait for the node's answer stamped `stamp` on `topic`."""
        out = self.got(topic)
        self.g.spin_until(lambda: any(abs(s.stamp - stamp) < STAMP_TOL for s in out), 10.0,
                          f"{topic} @ {stamp}")
        return next(s for s in out if abs(s.stamp - stamp) < STAMP_TOL)

    def counters(self, node: str) -> dict[str, str]:
        self.g.spin_once(1.1)
        self.g.spin_until(lambda: node in self.status, 5.0, f"diagnostics of {node}")
        return self.status[node]


@pytest.fixture(scope="module")
def rig(graph: Graph) -> Rig:
    return Rig(graph)


def test_master_safe_until_slave_arrives_then_tracks_and_goes_safe_again(rig: Rig) -> None:
    device, remote = topics.MASTER_DEVICE_STATE, topics.REMOTE_SLAVE_STATE
    t = time.time() - PAST_S  # stamps never from the future (the guards drop those)
    for k in range(20):  # no slave state yet: zero force, no slave command
        stamp = t + k * DT
        rig.send(device, JointSample(stamp, 0.001, 0.0, 0.0))
        assert rig.answered(topics.MASTER_DEVICE_COMMAND, stamp).effort == 0.0
    assert not rig.got(topics.SLAVE_COMMAND)

    t = time.time() - PAST_S  # stamps never from the future (the guards drop those)
    for k in range(40):  # the slave lags 1 mm behind: the law pulls it forward
        stamp = t + k * DT
        rig.send(remote, JointSample(stamp - 0.3, 0.0, 0.0, 0.0, stamp - 0.3))
        rig.send(device, JointSample(stamp, 0.001, 0.0, 0.0))
        rig.answered(topics.MASTER_DEVICE_COMMAND, stamp)
    rig.answered(topics.SLAVE_COMMAND, stamp)
    first = rig.got(topics.SLAVE_COMMAND)[0]
    # First period out of the safe state: predictor started at the slave's 0, all at rest,
    # no forces, so (4.18) gives q̈_s = ½·C·K_q·(q_m − q_s) and the command is A_n·q̈_s.
    gains = BilateralGains()
    expected = LM2070.mass_kg * 0.5 * gains.position_weight * gains.position_rate * 0.001
    assert first.position == 0.001
    assert first.effort == pytest.approx(expected, rel=1e-9)

    rig.send(device, JointSample(stamp + DT, math.nan, 0.0, 0.0))  # non-finite: dropped
    rig.send(device, JointSample(stamp - 0.01, 0.0, 0.0, 0.0))  # out of order: dropped
    rig.send(remote, JointSample(stamp, math.inf, 0.0, 0.0))  # remote non-finite: dropped
    rig.send(remote, JointSample(stamp - 1.0, 0.0, 0.0, 0.0))  # remote out of order: dropped

    time.sleep(0.1)  # the slave stream stops: stale after stale_timeout (0.05 s)
    stale = time.time()
    rig.send(device, JointSample(stale, 0.001, 0.0, 0.0))
    assert rig.answered(topics.MASTER_DEVICE_COMMAND, stale).effort == 0.0
    assert all(s.stamp < stale - STAMP_TOL for s in rig.got(topics.SLAVE_COMMAND))
    c = rig.counters("/master/controller")
    assert (c["device_dropped_nonfinite"], c["device_dropped_out_of_order"]) == ("1", "1")
    assert (c["remote_dropped_nonfinite"], c["remote_dropped_out_of_order"]) == ("1", "1")
    assert c["safe"] == "true"
    assert int(c["safe_transitions"]) == 2

    back = time.time()  # the stream comes back: the master leaves the safe state
    rig.send(remote, JointSample(back - 0.3, 0.001, 0.0, 0.0, back - 0.3))
    rig.send(device, JointSample(back, 0.001, 0.0, 0.0))
    rig.answered(topics.SLAVE_COMMAND, back)
    c = rig.counters("/master/controller")
    assert (c["safe"], int(c["safe_transitions"])) == ("false", 3)
    # The safe episode lasted one control period (the stale sample above), well inside the
    # stale timeout: the predictor was carried through it, not restarted.
    assert (c["predictor_starts"], c["predictor_carried"]) == ("1", "1")


def test_slave_holds_without_commands_and_echoes_when_commanded(rig: Rig) -> None:
    device, remote = topics.SLAVE_DEVICE_STATE, topics.REMOTE_SLAVE_COMMAND
    t = time.time() - PAST_S  # stamps never from the future (the guards drop those)
    for k in range(20):  # no command: hold at 2 mm, pushing back from 2.5 mm, no echo
        stamp = t + k * DT
        rig.send(device, JointSample(stamp, 0.002 if k == 0 else 0.0025, 0.0, 0.0))
        state = rig.answered(topics.SLAVE_STATE, stamp)
        assert math.isnan(state.echo_stamp)
    assert rig.answered(topics.SLAVE_DEVICE_COMMAND, stamp).effort < 0.0

    for _ in range(20):  # commanded: the state echoes the applied command's master time
        stamp = time.time()  # device time follows the wall clock, as the sim's does
        rig.send(remote, JointSample(stamp - 0.3, 0.0025, 0.0, 0.0))
        rig.send(device, JointSample(stamp, 0.0025, 0.0, 0.0))
        state = rig.answered(topics.SLAVE_STATE, stamp)
    # echo = command stamp + (device time − command arrival): the command's master time,
    # less the transport latency of the command (arrival after the device stamp was taken).
    assert state.echo_stamp == pytest.approx(stamp - 0.3, abs=0.05)
    assert state.echo_stamp <= stamp - 0.3

    rig.send(device, JointSample(stamp + DT, math.nan, 0.0, 0.0))
    rig.send(remote, JointSample(stamp - 2.0, 0.0, 0.0, 0.0))
    # The remote stream is taken at the next control period (teleop_runtime.inputs).
    rig.send(device, JointSample(stamp + 2 * DT, 0.0025, 0.0, 0.0))
    rig.answered(topics.SLAVE_STATE, stamp + 2 * DT)
    c = rig.counters("/slave/controller")
    assert c["device_dropped_nonfinite"] == "1"
    assert c["remote_dropped_out_of_order"] == "1"
    assert all(abs(s.stamp - stamp - DT) > STAMP_TOL for s in rig.got(topics.SLAVE_DEVICE_COMMAND))
