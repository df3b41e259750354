"""The composed recorder writes from its own thread: every message, in order, nothing in the loop.

A session's node publishes through outlets; `ProcessRecorder` taps them, the session's paced
work hands the batches over, the writer thread writes them; `close` finishes the bag with
every message (a late outlet's topic too) and raises what the writer failed with.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from teleop_core.bag import iter_raw
from teleop_core.samples import JointSample
from teleop_core.wire import decode_joint_state, encode_joint_state
from teleop_runtime.contract import CONTROL_QOS
from teleop_runtime.outlet import Outlet
from teleop_runtime.recording import BATCH_MESSAGES, SWITCH_INTERVAL_S, ProcessRecorder
from teleop_runtime.session import Session

pytestmark = pytest.mark.ros


def _publish(outlet: Outlet, first: int, count: int) -> None:
    for k in range(first, first + count):
        outlet.publish(encode_joint_state(JointSample(1.0 + k * 1e-3, k * 1e-6, 0.0, 0.0), "x"))


def test_every_message_in_order_from_the_writer_thread(tmp_path: Path, ros_domain: int) -> None:
    bag = tmp_path / "bag"
    before = sys.getswitchinterval()
    with Session("recorder_test", domain_id=ros_domain) as session:
        node = Node("recorder_test", context=session.context)
        session.add(node)
        early = Outlet(node, JointState, "/early", CONTROL_QOS)
        recorder = ProcessRecorder(bag)
        recorder.attach(session)
        assert sys.getswitchinterval() == pytest.approx(SWITCH_INTERVAL_S)
        n = 5 * BATCH_MESSAGES + 7  # five full batches and a rest that only close writes
        for chunk in range(0, n, 50):
            _publish(early, chunk, min(50, n - chunk))
            session.spin_once(0.0)  # the paced work: hands full batches to the writer
        late = Outlet(node, JointState, "/late", CONTROL_QOS)  # a topic discovered later
        _publish(late, 0, 3)
        recorder.close()
    assert sys.getswitchinterval() == pytest.approx(before)
    assert recorder.counts == {"/early": n, "/late": 3}
    written: dict[str, list[float]] = {"/early": [], "/late": []}
    log_times = []
    for topic, msgtype, log_ns, data in iter_raw(bag):
        assert msgtype == "sensor_msgs/msg/JointState"
        written[topic].append(decode_joint_state(data).position)
        log_times.append(log_ns)
    assert written["/early"] == pytest.approx([k * 1e-6 for k in range(n)])
    assert written["/late"] == pytest.approx([0.0, 1e-6, 2e-6])
    assert log_times == sorted(log_times)  # publish order = log-time order


def test_a_write_error_is_raised_at_close(tmp_path: Path, ros_domain: int,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    with Session("recorder_test", domain_id=ros_domain) as session:
        node = Node("recorder_test", context=session.context)
        session.add(node)
        outlet = Outlet(node, JointState, "/x", CONTROL_QOS)
        recorder = ProcessRecorder(tmp_path / "bag")
        recorder.attach(session)

        def full_disk(messages: object) -> None:
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(recorder._bag, "write_many", full_disk)
        _publish(outlet, 0, BATCH_MESSAGES)
        session.spin_once(0.0)
        with pytest.raises(OSError, match="No space left"):
            recorder.close()
