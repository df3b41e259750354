"""Site stalls shorter than the stale timeout are survived (docs/nodes.md, "Stalls").

A process of the default graph is frozen (SIGSTOP) for part of the links' stale timeout and
let go (SIGCONT): the master site, the slave site, the channel. The observer-predictor must
never be restarted from the delayed slave state (that restart is the 10 mm jump a stall used
to leave in the figure): the master's watchdog stays quiet, or — when the freeze and the
host's own scheduling gaps together outlast it — the master is safe for less than the stale
timeout and carries the predictor through (`MasterController.step`). A freeze longer than
the stale timeout does put the sites in their safe state, and they come back by themselves,
the predictor restarted once per return.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from teleop_bringup.graph import Graph, load_config, watch

pytestmark = pytest.mark.ros

SHORT_S = 0.02
"""Freeze length: well inside the 35 ms stale timeout, with room for scheduling."""
LONG_S = 0.3
SPACING_S = 0.5
"""Between two freezes (s). A freeze's gap reaches the other site one channel delay (300 ms)
later: with freezes 0.3 s apart it arrived as the next one began, two 20 ms stalls made one
40 ms outage, beyond the watchdog, and the master went safe (in 2 of 3 runs alone on a quiet
machine). 0.5 s keeps the delayed gaps 0.2 s away from the freezes."""


def _freeze(g: Graph, name: str, seconds: float) -> float:
    """Stop process `name` for `seconds`; returns how long it really was stopped (s). The
    test process itself would be late to send SIGCONT on two loaded cores (seen: 34 ms for
    20): it holds SCHED_FIFO for the freeze where it may (root here), so the stall is the
    one the test means."""
    pid = g.processes[name].pid
    assert pid is not None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        realtime = True
    except PermissionError:
        realtime = False
    try:
        start = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        return time.monotonic() - start
    finally:
        if realtime:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _counters(status: dict[str, dict[str, str]]) -> tuple[int, int, int]:
    master, slave = status["/master/controller"], status["/slave/controller"]
    return (int(master["safe_transitions"]), int(master["predictor_starts"]),
            int(slave["safe_transitions"]))


def test_short_stalls_leave_the_predictor_alone_long_ones_are_safe(
        tmp_path: Path, ros_domain: int) -> None:
    graph = Graph(load_config("default"), domain_id=ros_domain, run_dir=tmp_path / "logs",
                  overrides={"/master/sim": {"motion_start": 0.2}})
    with graph as g:
        g.wait_connected(60.0)
        status = watch(g)
        g.start_scenario()
        g.spin_until(lambda: "/master/controller" in status
                     and int(status["/master/controller"]["predictor_starts"]) >= 1
                     and status["/master/controller"]["safe"] == "false", 30.0,
                     "the teleoperation to run")
        g.run(1.2)
        before = _counters(status)
        frozen = []
        for name in ("master", "slave", "channel") * 3:
            frozen.append((name, round(1e3 * _freeze(g, name, SHORT_S), 1)))
            g.run(SPACING_S)
        g.run(1.2)
        after_short = _counters(status)
        # The predictor never restarted. (A site may be safe for a moment when a freeze plus
        # the host's own gaps outlast its watchdog on a busy machine: reported, not asserted;
        # the master carries the predictor through such a moment.)
        assert after_short[1] == before[1], (before, after_short, "frozen (ms)", frozen)
        print(f"safe transitions during the short stalls: master {after_short[0] - before[0]}, "
              f"slave {after_short[2] - before[2]}")

        _freeze(g, "channel", LONG_S)
        g.spin_until(lambda: status["/master/controller"]["safe"] == "false"
                     and status["/slave/controller"]["safe"] == "false"
                     and _counters(status)[0] > after_short[0], 10.0,
                     "both sites back after a long stall")
        master_safe, starts, slave_safe = _counters(status)
        # In and out (twice, when the few messages the channel had queued during the freeze
        # come through alone, a delay later, between two silences), and the predictor
        # restarted from the delayed state each time the master came back.
        assert master_safe - after_short[0] in (2, 4)
        assert slave_safe - after_short[2] in (2, 4)
        assert starts - after_short[1] == (master_safe - after_short[0]) // 2
    assert graph.result.status == dict.fromkeys(graph.processes, 0)
