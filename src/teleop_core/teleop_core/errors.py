"""Exceptions of the teleop stack; the CLI turns each into a one-line message and exit status 2."""


class TeleopError(Exception):
    """Base class of every error this project raises on purpose."""


class ConfigError(TeleopError, ValueError):
    """A parameter, scenario, key or value is unknown or out of its range."""


class BagError(TeleopError):
    """A bag is missing, malformed, truncated, or lacks the topic or type asked for."""


class EstimationError(TeleopError):
    """An estimator or contact model was asked for something it cannot do."""


class StopRequested(TeleopError):  # noqa: N818 - a request, not an error condition
    """A stop flag (SIGINT, SIGTERM or the caller's) was set while a session was spinning; the
    CLI reports it as an interruption (status 130), not as an error."""
