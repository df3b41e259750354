"""What the machine did while something ran: the host's steal and the busy CPU (/proc/stat).

These machines are virtual: when the host's own CPUs are oversubscribed it takes time from the
guest ("steal", the 8th field of /proc/stat's cpu line), and the live graph's timing degrades
with it whatever the graph does (docs/nodes.md, "Measured"). Every live figure the project
reports — the demo's, the benchmark's, a live test's — says how much the host took meanwhile.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")


def process_cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) process `pid` has used so far (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text(encoding="ascii").rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _ticks(path: Path) -> tuple[int, int, int] | None:
    """(steal, idle + iowait, all) CPU ticks since boot, None where /proc/stat is not."""
    try:
        fields = [int(v) for v in path.read_text(encoding="ascii").split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return None
    if len(fields) < 8:
        return None
    return fields[7], fields[3] + fields[4], sum(fields)


@dataclass(frozen=True)
class HostLoad:
    """Steal and busy CPU over a window, in % of all cores (a 2-core machine has 200)."""

    steal_percent: float
    busy_percent: float
    cores: int

    def __str__(self) -> str:
        return (f"host steal {self.steal_percent:.0f} %, busy {self.busy_percent:.0f} % of "
                f"{100 * self.cores} %")


class HostMeter:
    """Starts a window when made; `read` gives the load since then (None off Linux)."""

    def __init__(self, path: Path = PROC_STAT) -> None:
        self._path = path
        self._start = _ticks(path)

    def read(self) -> HostLoad | None:
        """The load since the meter was made (None when not measurable or no tick passed)."""
        end = _ticks(self._path)
        if self._start is None or end is None or end[2] <= self._start[2]:
            return None
        total = end[2] - self._start[2]
        steal = (end[0] - self._start[0]) / total
        idle = (end[1] - self._start[1]) / total
        cores = os.cpu_count() or 1
        return HostLoad(100.0 * cores * steal, 100.0 * cores * (1.0 - steal - idle), cores)
