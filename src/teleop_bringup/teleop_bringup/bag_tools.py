"""Record a live ROS graph into a rosbag2 MCAP bag and play a bag back (no rosbag2 needed).

The one import for callers of ``teleop bag record|play``: it re-exports the recording
(`record`, `record_command`, `RecordProcess`, `RecordSummary` from `teleop_bringup.bag_record`),
the playback (`play`, `Schedule`, `LatenessHistogram`, `PlaySummary` from
`teleop_bringup.bag_play`) and their shared QoS rules, names and type helpers
(`recording_qos`, `playback_qos`, `message_class`, `parse_remaps` from
`teleop_bringup.bag_common`). Each call runs in its own `teleop_runtime.session.Session`
(private context, EventsExecutor), so it can run next to other nodes of the same process. Bag
problems are `BagError`s, bad arguments `ConfigError`s; arguments and the bag's index are
checked before any bag is created or anything published.
"""

from __future__ import annotations

from teleop_runtime.contract import CONTROL_QOS
from teleop_runtime.recording import bag_qos

from teleop_bringup.bag_common import (
    DEFAULT_DEPTH,
    RECORD_DEPTH,
    Log,
    message_class,
    parse_remaps,
    playback_qos,
    recording_qos,
)
from teleop_bringup.bag_play import (
    ACK_TIMEOUT_S,
    BEST_EFFORT_LINGER_S,
    DEFAULT_CLOCK_HZ,
    LatenessHistogram,
    PlaySummary,
    Schedule,
    play,
)
from teleop_bringup.bag_record import (
    DISCOVERY_PERIOD_S,
    GRAPH_TOPICS,
    RecordProcess,
    RecordSummary,
    record,
    record_command,
)

__all__ = [
    "ACK_TIMEOUT_S",
    "BEST_EFFORT_LINGER_S",
    "CONTROL_QOS",
    "DEFAULT_CLOCK_HZ",
    "DEFAULT_DEPTH",
    "DISCOVERY_PERIOD_S",
    "GRAPH_TOPICS",
    "RECORD_DEPTH",
    "LatenessHistogram",
    "Log",
    "PlaySummary",
    "RecordProcess",
    "RecordSummary",
    "Schedule",
    "bag_qos",
    "message_class",
    "parse_remaps",
    "play",
    "playback_qos",
    "record",
    "record_command",
    "recording_qos",
]
