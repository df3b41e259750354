"""The wire codec: CDR bytes of every message layout the project exchanges, without rclpy.

Building a `sensor_msgs/JointState` object and letting rclpy convert it costs ~16 µs per
publish and ~15 µs per take; the control streams carry hundreds of thousands of them per
minute on two cores. The codec writes and reads the CDR bytes directly: nodes publish them
with `Publisher.publish(bytes)` and take them with `create_subscription(..., raw=True)`, the
bag writer stores the same bytes and the bag reader reads them back. Layouts (docs/nodes.md),
each defined once in `layouts`:

- `JointSample` <-> one-joint `sensor_msgs/JointState` (`name = [joint]`, one value per array;
  a finite `echo_stamp` adds the entry `echo_stamp` whose position is that stamp);
- `EnvironmentEstimate` <-> `sensor_msgs/JointState` as a stamped named vector;
- ground-truth force <-> `geometry_msgs/WrenchStamped` (force.x only).

Two paths over the same layouts: `scalar` (one message: the nodes, the typed bag helpers) and
`arrays` (numpy chunks: bulk bag writing and reading), byte for byte the same. `stamps` is the
one conversion between seconds and ROS time. Reference: rclpy's serialization of the same
messages (test/nodes/test_wire_codec.py, test/ros_messages.py).
"""

from teleop_core.wire.arrays import (
    JointArrays,
    Payloads,
    decode_joint_arrays,
    encode_joint_arrays,
    encode_wrench_arrays,
)
from teleop_core.wire.layouts import (
    ENVIRONMENT_FRAME,
    JOINT_STATE,
    WRENCH_STAMPED,
    MalformedMessageError,
)
from teleop_core.wire.scalar import (
    decode_environment,
    decode_joint_state,
    decode_or_nan,
    decode_wrench,
    encode_clock,
    encode_environment,
    encode_joint_state,
    encode_wrench,
)
from teleop_core.wire.stamps import (
    NS_PER_S,
    fields_to_stamp,
    ns_fields,
    ns_to_stamp,
    ns_to_stamps,
    stamp_fields,
    stamp_to_ns,
    stamps_to_ns,
)

__all__ = [
    "ENVIRONMENT_FRAME",
    "JOINT_STATE",
    "NS_PER_S",
    "WRENCH_STAMPED",
    "JointArrays",
    "MalformedMessageError",
    "Payloads",
    "decode_environment",
    "decode_joint_arrays",
    "decode_joint_state",
    "decode_or_nan",
    "decode_wrench",
    "encode_clock",
    "encode_environment",
    "encode_joint_arrays",
    "encode_joint_state",
    "encode_wrench",
    "encode_wrench_arrays",
    "fields_to_stamp",
    "ns_fields",
    "ns_to_stamp",
    "ns_to_stamps",
    "stamp_fields",
    "stamp_to_ns",
    "stamps_to_ns",
]
