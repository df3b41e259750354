"""Site stalls shorter than the stale timeout are survived (docs/nodes.md, "Stalls").

A process of the default graph is frozen (SIGSTOP) for part of the links' stale timeout and
let go (SIGCONT): the master site, the slave site, the channel. The observer-predictor must
never be restarted from the delayed slave state (that restart is the 10 mm jump a stall used
to leave in the figure): the master's watchdog stays quiet, or — when the freeze and the
host's own scheduling gaps together outlast it — the master is safe for less than the stale
timeout and carries the predictor through (`MasterController.step`). A freeze longer than
the stale timeout does put the sites in their safe state, and they come back by themselves:
the predictor restarted after that outage (and its echo a channel delay later), every other
episode carried through (`predictor_carried` on /diagnostics).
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
FORWARD_DELAY_S = 0.3
"""The channel's delay in the default config (s)."""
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


def _counters(status: dict[str, dict[str, str]]) -> tuple[int, int, int, int]:
    """Master safe transitions, predictor starts, slave safe transitions, episodes the
    predictor was carried through."""
    master, slave = status["/master/controller"], status["/slave/controller"]
    return (int(master["safe_transitions"]), int(master["predictor_starts"]),
            int(slave["safe_transitions"]), int(master["predictor_carried"]))


def _engaged(status: dict[str, dict[str, str]]) -> bool:
    return (status["/master/controller"]["safe"] == "false"
            and status["/slave/controller"]["safe"] == "false")


def test_short_stalls_leave_the_predictor_alone_long_ones_are_safe(
        tmp_path: Path, ros_domain: int) -> None:
    # The channel in a process of its own (DESIGN §2's three processes), so that it can
    # stall alone: the network, apart from either site.
    graph = Graph(load_config("default").with_apart("/channel"), domain_id=ros_domain,
                  run_dir=tmp_path / "logs", overrides={"/master/sim": {"motion_start": 0.2}})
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
        g.spin_until(lambda: _engaged(status), 5.0, "both sites engaged after the short stalls")
        after_short = _counters(status)
        # The predictor never restarted. A site may be safe for a moment when a freeze plus
        # the host's own gaps outlast its watchdog on a busy machine (reported, not asserted):
        # the master carried the predictor through every such episode.
        visits = (after_short[0] - before[0]) // 2
        assert after_short[1] == before[1], (before, after_short, "frozen (ms)", frozen)
        assert after_short[3] - before[3] == visits, (before, after_short)
        print(f"safe episodes during the short stalls: master {visits} (carried through), "
              f"slave {(after_short[2] - before[2]) // 2}")

        _freeze(g, "channel", LONG_S)
        g.spin_until(lambda: _engaged(status) and _counters(status)[0] > after_short[0], 10.0,
                     "both sites back after a long stall")
        g.run(2 * FORWARD_DELAY_S)  # the freeze's echo, one channel delay later
        g.spin_until(lambda: _engaged(status), 5.0, "both sites engaged after the echo")
        master_safe, starts, slave_safe, carried = _counters(status)
        visits = (master_safe - after_short[0]) // 2
        restarts = starts - after_short[1]
        # Both sites went safe and came back by themselves. The master restarted the
        # predictor from the delayed state after the outage the freeze made, and after its
        # echo (the few messages the channel had queued come through alone, a delay later,
        # between two silences) when that too outlasts the timeout; every other episode (a
        # host gap on top) was brief and carried through.
        seen = (after_short, (master_safe, starts, slave_safe, carried))
        assert visits >= 1, seen
        assert slave_safe - after_short[2] >= 2, seen
        assert 1 <= restarts <= 2, seen
        assert restarts + carried - after_short[3] == visits, seen
        print(f"after the long stall: master {visits} safe episodes, {restarts} restarts")
    assert graph.result.status == dict.fromkeys(graph.processes, 0)
