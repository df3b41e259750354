"""Errors of the hardware area."""

from teleop_core.errors import TeleopError


class DriveError(TeleopError):
    """A drive did not answer, refused a configuration or failed a state change on the bus."""
