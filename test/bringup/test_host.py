"""`teleop_bringup.host`: the host's steal and the busy CPU over a window, from /proc/stat."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from teleop_bringup.host import HostLoad, HostMeter, process_cpu_seconds


def _stat(path: Path, user: int, idle: int, iowait: int, steal: int) -> None:
    # cpu  user nice system idle iowait irq softirq steal guest guest_nice
    path.write_text(f"cpu  {user} 0 0 {idle} {iowait} 0 0 {steal} 0 0\ncpu0 1 2 3\n",
                    encoding="ascii")


def test_steal_and_busy_are_shares_of_every_core(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    _stat(stat, user=1000, idle=5000, iowait=10, steal=300)
    meter = HostMeter(stat)
    # 100 ticks more: 50 busy, 20 idle, 10 iowait, 20 stolen.
    _stat(stat, user=1050, idle=5020, iowait=20, steal=320)
    load = meter.read()
    cores = os.cpu_count() or 1
    assert load == HostLoad(pytest.approx(20.0 * cores), pytest.approx(50.0 * cores), cores)
    assert str(load).startswith("host steal ")


def test_nothing_measured_is_none_not_an_error(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    assert HostMeter(stat).read() is None  # no such file
    _stat(stat, user=1, idle=1, iowait=0, steal=0)
    assert HostMeter(stat).read() is None  # no tick passed
    stat.write_text("cpu  garbage\n", encoding="ascii")
    assert HostMeter(stat).read() is None


def test_process_cpu_seconds_counts_what_the_process_used() -> None:
    before = process_cpu_seconds(os.getpid())
    end = os.times().elapsed + 0.3
    while os.times().elapsed < end:  # busy for 0.3 s of wall time
        pass
    used = process_cpu_seconds(os.getpid()) - before
    assert 0.0 < used <= 0.3 + 2 * 0.01 * 2  # ticks of 10 ms, either end
