"""`clean_dead_ports`: the shared-memory ports SIGKILLed processes leave behind, and only those."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from teleop_bringup.processes import clean_dead_ports

DOMAIN = 3
FIRST = 7400 + 250 * DOMAIN


def _port(shm: Path, number: int, *suffixes: str) -> list[Path]:
    """The files of port `number`: the segment, its named mutex and the lock files asked."""
    name = f"fastrtps_port{number}"
    files = [shm / name, shm / f"sem.{name}_mutex", *(shm / f"{name}{s}" for s in suffixes)]
    for f in files:
        f.write_bytes(b"")
    return files


def _hold(lock_file: Path, how: int) -> int:
    fd = os.open(lock_file, os.O_RDONLY)
    fcntl.flock(fd, how | fcntl.LOCK_NB)
    return fd


def test_only_ports_without_a_live_reader_of_the_domain_go(tmp_path: Path) -> None:
    """A port is alive while its reader holds its lock file (flock, as Fast DDS does)."""
    read_exclusive = _port(tmp_path, FIRST + 11, "_el")  # a participant's unicast port, alive
    read_shared = _port(tmp_path, FIRST + 1, "_sl")  # a multicast port, alive
    dead = _port(tmp_path, FIRST + 13, "_el")  # its reader was SIGKILLed: lock released
    recreated = _port(tmp_path, FIRST + 15)  # a writer's for a dead reader: no lock at all
    other_domain = _port(tmp_path, FIRST + 250 + 11, "_el")
    orphan_mutex = tmp_path / f"sem.fastrtps_port{FIRST + 17}_mutex"
    orphan_mutex.write_bytes(b"")
    held = [_hold(read_exclusive[2], fcntl.LOCK_EX), _hold(read_shared[2], fcntl.LOCK_SH)]
    try:
        removed = clean_dead_ports(DOMAIN, tmp_path)
    finally:
        for fd in held:
            os.close(fd)
    # The domain is in use: a live writer may still write to the port it recreated.
    assert removed == [FIRST + 13]
    assert all(f.exists() for f in read_exclusive + read_shared + other_domain + recreated)
    assert orphan_mutex.exists()
    assert not any(f.exists() for f in dead)
    assert not (tmp_path / f"fastrtps_port{FIRST + 15}_el").exists()  # no lock file made up
    # Their readers gone, nobody runs on the domain: every port of it goes, no other.
    assert clean_dead_ports(DOMAIN, tmp_path) == [FIRST + 1, FIRST + 11, FIRST + 15, FIRST + 17]
    assert not any(f.exists() for f in [*read_exclusive, *read_shared, *recreated, orphan_mutex])
    assert all(f.exists() for f in other_domain)
