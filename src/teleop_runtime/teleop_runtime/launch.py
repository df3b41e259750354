"""Console-script entry: a stop asked for while a node process is still starting ends it cleanly.

A node process spends its first second or so importing rclpy, numpy and its package, longer on
two busy cores; a SIGINT then (the harness stopping a graph it has just started, a restarted
node stopped at once, Ctrl-C) used to raise KeyboardInterrupt inside some import and end the
process with a traceback and status 1 or -2 instead of a clean stop. Every node's console
script therefore enters through its package's `__main__` (also ``python -m PACKAGE``), which
calls `launch` from this module: it imports only the standard library, makes SIGINT and
SIGTERM set `STARTUP_STOP` before anything heavy is imported, and then runs the node module's
`main`. `teleop_runtime.session.run` takes the same flag over, so a stop asked for during the
start-up is seen at the first check and the process exits with status 0. (The interpreter's
own start, before the console script runs, stays unguarded: up to about 0.1 s here, the
editable installs' import hooks included.)
"""

from __future__ import annotations

import importlib
import signal
import threading
from types import FrameType

STARTUP_STOP = threading.Event()
"""Set by SIGINT or SIGTERM from the moment `launch` starts (the process's stop flag)."""


def _stop(signum: int, frame: FrameType | None) -> None:
    STARTUP_STOP.set()


def launch(module: str) -> int:
    """Guard the start-up, import `module` and return its ``main()`` (the exit status)."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _stop)
    status: int = importlib.import_module(module).main()
    return status
