"""The channel's routes: which topic goes to which delayed copy, per direction."""

from __future__ import annotations

from dataclasses import dataclass

from teleop_core.errors import ConfigError

from teleop_core import topics

DIRECTIONS = ("forward", "backward")
QOS_NAMES = ("control", "environment", "event")
"""Route QoS by name (`teleop_runtime.contract` profiles)."""
DEFAULT_ROUTES = {
    "forward": [f"{topics.SLAVE_COMMAND} {topics.REMOTE_SLAVE_COMMAND}"],
    "backward": [
        f"{topics.SLAVE_STATE} {topics.REMOTE_SLAVE_STATE}",
        f"{topics.SLAVE_ENVIRONMENT} {topics.REMOTE_ENVIRONMENT}",
    ],
}

@dataclass(frozen=True)
class RouteSpec:
    """One parsed route: source and destination topics, optional type and QoS name."""

    source: str
    destination: str
    msg_type: str = ""
    qos: str = ""

    @classmethod
    def parse(cls, text: str) -> RouteSpec:
        """``"SOURCE DESTINATION [TYPE [QOS]]"``; ConfigError on a malformed route."""
        fields = text.split()
        if not 2 <= len(fields) <= 4:
            raise ConfigError(
                f"route {text!r}: expected 'SOURCE DESTINATION [TYPE [QOS]]'")
        spec = cls(*fields)
        for topic in (spec.source, spec.destination):
            if not topic.startswith("/"):
                raise ConfigError(f"route {text!r}: topic {topic!r} must be absolute")
        if spec.source == spec.destination:
            raise ConfigError(f"route {text!r}: source and destination are the same topic")
        if spec.msg_type and spec.msg_type.count("/") != 2:
            raise ConfigError(f"route {text!r}: type {spec.msg_type!r} must be pkg/msg/Name")
        if spec.qos and spec.qos not in QOS_NAMES:
            raise ConfigError(
                f"route {text!r}: QoS {spec.qos!r} is not one of {', '.join(QOS_NAMES)}")
        return spec
