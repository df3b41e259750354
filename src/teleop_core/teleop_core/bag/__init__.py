"""Bag I/O without a ROS runtime: rosbag2 MCAP bags out, rosbag2/MCAP/sqlite3 bags in.

`BagWriter` writes what ``ros2 bag record -s mcap`` writes (metadata.yaml + .mcap, CDR,
offered QoS); the readers stream samples or messages in constant memory out of our bags and
out of bags of other tools, and `bag_info` summarises one. Failures are `BagError`.

Modules: `writer` (+ `bulk`, chunks of messages), `storage` (opening the storage files,
truncated-file recovery, raw records), `decode` (typed streams through `teleop_core.wire`),
`info` (``ros2 bag info``), `merge` (several bags into one).
"""

from teleop_core.bag.decode import (
    iter_environment,
    iter_joint_samples,
    iter_logged_environment,
    iter_messages,
    iter_wrench,
)
from teleop_core.bag.info import BagInfo, TopicSummary, bag_info
from teleop_core.bag.storage import iter_raw
from teleop_core.bag.writer import (
    CONTROL_QOS_PROFILE,
    ENVIRONMENT_QOS_PROFILE,
    EVENT_QOS_PROFILE,
    QOS_PROFILES,
    BagWriter,
)

__all__ = [
    "CONTROL_QOS_PROFILE",
    "ENVIRONMENT_QOS_PROFILE",
    "EVENT_QOS_PROFILE",
    "QOS_PROFILES",
    "BagInfo",
    "BagWriter",
    "TopicSummary",
    "bag_info",
    "iter_environment",
    "iter_joint_samples",
    "iter_logged_environment",
    "iter_messages",
    "iter_raw",
    "iter_wrench",
]
