"""A node process asked to stop while it is still starting stops cleanly (`teleop_runtime.launch`).

The harness may stop a process it has just started (a graph stopped at once, a node restarted
and stopped); the process is then still importing rclpy and its package. Every console script
guards SIGINT and SIGTERM before those imports: the stop is seen at the first check, the exit
status is 0 and nothing is printed as an error.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
NODES = [["teleop_sim_node"], ["teleop_master_node"], ["teleop_slave_node"],
         ["teleop_estimator_node"], ["teleop_channel_node"], ["teleop_hardware_node"],
         ["teleop_container", "--node", "teleop_sim_node:/master/sim",
          "--node", "teleop_master_node:/master/controller"]]


def _guarded(pid: int) -> bool:
    """Whether the process catches SIGTERM yet: `launch` has run (Python leaves it default)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="ascii")
    except OSError:
        return False
    caught = int(status.split("SigCgt:")[1].split()[0], 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.usefixtures("ros_domain")  # the node processes inherit its environment
def test_a_stop_during_the_start_up_is_a_clean_exit(sig: signal.Signals) -> None:
    procs = [(exe, subprocess.Popen([str(BIN / exe), *args], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)) for exe, *args in NODES]
    try:
        for exe, proc in procs:
            deadline = time.monotonic() + 20.0
            while not _guarded(proc.pid):
                assert proc.poll() is None, (exe, proc.communicate())
                assert time.monotonic() < deadline, f"{exe} never guarded its start-up"
                time.sleep(0.002)
            proc.send_signal(sig)  # still importing, most likely: the guard is its first step
        for exe, proc in procs:
            _, err = proc.communicate(timeout=30)
            assert proc.returncode == 0, (exe, err)
            assert "Traceback" not in err, (exe, err)
    finally:
        for _, proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
