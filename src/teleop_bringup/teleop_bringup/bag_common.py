"""Shared parts of `teleop bag record` and `teleop bag play`: the QoS rules, names and types.

`recording_qos` and `playback_qos` choose the subscription that matches every recorded
publisher and the publisher that replays them (the rules of ``ros2 bag record|play``),
`message_class`, `parse_remaps` and `_topic_name` resolve message types and check topic names,
and `_ros` gives each recorder or player a node in its own `teleop_runtime.session.Session`
(private context, EventsExecutor, bounded teardown), so it can run next to other nodes of the
same process. Bad arguments are `ConfigError`s. `teleop_bringup.bag_record` and
`teleop_bringup.bag_play` build on this; `teleop_bringup.bag_tools` re-exports all three.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosReliability,
)
from teleop_core.errors import ConfigError
from teleop_runtime.contract import CONTROL_QOS
from teleop_runtime.session import Session

RECORD_DEPTH = 1000
"""History depth of the recording subscriptions: 1 s of a 1 kHz stream may queue up."""
DEFAULT_DEPTH = 10
"""Playback history depth when the bag does not know the publisher's (discovery reports 0)."""
_SPIN_S = 0.05
"""Longest single wait, so stop requests and signals are seen within this time (s)."""

Log = Callable[[str], None]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


# --- QoS ---------------------------------------------------------------------------------


def recording_qos(offers: Sequence[QoSProfile]) -> QoSProfile:
    """The subscription that matches every offer: reliable only if all publishers are
    reliable, transient-local only if all are (the rule of ``ros2 bag record``)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(
        o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )




def playback_qos(offers: Sequence[Qos]) -> QoSProfile:
    """The publisher QoS for recorded offers: best effort only if every recorded publisher
    was, transient-local only if every one was, keep-last with the largest known depth
    (`DEFAULT_DEPTH` when unknown); no offers gives the control QoS. Deadline, lifespan and
    liveliness are not replayed (as ``ros2 bag play``)."""
    if not offers:
        return CONTROL_QOS
    best_effort = all(o.reliability == QosReliability.BEST_EFFORT for o in offers)
    latched = all(o.durability == QosDurability.TRANSIENT_LOCAL for o in offers)
    depth = max(
        (o.depth for o in offers if o.history == QosHistory.KEEP_LAST and o.depth > 0),
        default=DEFAULT_DEPTH,
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _policy_names(profile: QoSProfile) -> str:
    return f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}"


# --- names and types ---------------------------------------------------------------------


def message_class(msgtype: str) -> Any:
    """The rclpy message class of ``package/msg/Name``, or None if it is not installed."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        return None
    try:
        module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    except ImportError:
        return None
    return getattr(module, parts[2], None)


def _topic_name(name: str, what: str) -> str:
    """`name` made absolute (a leading ``/`` is added) and checked against ROS naming rules."""
    full = name if name.startswith("/") else "/" + name
    try:
        validate_full_topic_name(full)
    except Exception as exc:  # rclpy raises its own untyped InvalidTopicNameException
        reason = str(exc).splitlines()[0].removeprefix("Invalid topic name: ").rstrip(":")
        raise ConfigError(f"{what} {name!r} is not a valid ROS topic name: {reason}") from None
    return full


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """``FROM:=TO`` strings -> {from topic: to topic}; both must be valid topic names."""
    remap: dict[str, str] = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise ConfigError(f"--remap {item!r}: expected FROM:=TO, e.g. /a:=/b")
        remap[_topic_name(source, "remap source")] = _topic_name(target, "remap target")
    return remap


# --- rclpy context -----------------------------------------------------------------------


def _check_domain(domain_id: int | None) -> None:
    if domain_id is not None and not 0 <= domain_id <= 232:
        raise ConfigError(f"--domain-id {domain_id}: must be in [0, 232]")


@contextmanager
def _ros(
    name: str, domain_id: int | None, *, sim_time: bool = False
) -> Iterator[tuple[Node, Session]]:
    """A node in its own `Session` (private context, EventsExecutor, bounded teardown)."""
    with Session(name, domain_id=domain_id) as session:
        node = Node(
            name,
            context=session.context,
            enable_rosout=False,
            start_parameter_services=False,
            use_global_arguments=False,
            parameter_overrides=[Parameter("use_sim_time", value=sim_time)],
        )
        session.add(node)
        yield node, session


