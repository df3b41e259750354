"""DriveClient (CANopen master, CST) against the emulated drive on the in-process virtual bus."""

import itertools
import math
import random
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample
from teleop_hardware.bus import BusConfig
from teleop_hardware.cia402 import DriveClient, DriveConfig
from teleop_hardware.emulated_drive import EmulatedDrive
from teleop_hardware.errors import DriveError
from teleop_hardware.profile import (
    CYCLE_PERIOD,
    HEARTBEAT_TIME,
    MAX_TORQUE,
    MODES_OF_OPERATION_DISPLAY,
    SAFE_STATES,
    TARGET_TORQUE,
    DriveFault,
    DriveState,
    Identity,
)
from teleop_hardware.safety import SafetyLimits, Trip
from teleop_hardware.scaling import DriveScaling
from teleop_sim.environments import FreeSpace
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice


def wait_until(condition: Callable[[], bool], timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.002)
    return condition()


def limits(watchdog_s: float = 5.0, heartbeat_timeout_s: float = 0.3) -> SafetyLimits:
    return SafetyLimits(11.64, -0.045, 0.045, watchdog_s, heartbeat_timeout_s)


@dataclass
class Bench:
    channel: str
    drive: EmulatedDrive
    clients: list[DriveClient] = field(default_factory=list)
    samples: list[JointSample] = field(default_factory=list)
    events: list[str] = field(default_factory=list)

    def client(self, config: DriveConfig | None = None, lim: SafetyLimits | None = None,
               ) -> DriveClient:
        c = DriveClient(
            BusConfig("virtual", self.channel), config or DriveConfig(), lim or limits(),
            on_sample=self.samples.append, on_event=self.events.append,
        )
        self.clients.append(c)
        return c

    def enabled(self, config: DriveConfig | None = None, lim: SafetyLimits | None = None,
                ) -> DriveClient:
        c = self.client(config, lim)
        c.connect()
        c.configure()
        c.enable()
        return c

    def assert_safe(self, client: DriveClient) -> None:
        """Zero torque on the bus and a drive state without torque."""
        assert wait_until(lambda: self.drive.object_value(TARGET_TORQUE) == 0)
        assert wait_until(lambda: self.drive.state in SAFE_STATES)
        assert wait_until(lambda: client.state in SAFE_STATES)


@pytest.fixture
def bench() -> Iterator[Bench]:
    channel = f"client-{uuid.uuid4().hex}"
    plant = SimulatedDevice(LinearMotor(rng=np.random.default_rng(0)), FreeSpace())
    drive = EmulatedDrive.on_bus(plant, BusConfig("virtual", channel))
    b = Bench(channel, drive)
    try:
        yield b
    finally:
        for c in b.clients:
            c.disconnect()
        drive.close()


def test_connect_reads_the_identity(bench: Bench) -> None:
    c = bench.client()
    identity = c.connect()
    assert (identity.vendor_id, identity.product_code) == (0, 0x0402000A)
    assert c.connected
    # NMT commands are unconfirmed: the drive's receive thread takes it a moment later
    assert wait_until(lambda: bench.drive.nmt_state == "PRE-OPERATIONAL")


def test_wrong_identity_is_refused_and_disconnects(bench: Bench) -> None:
    c = bench.client(DriveConfig(identity=Identity(vendor_id=0x147, product_code=1)))
    with pytest.raises(ConfigError, match="expected vendor 0x00000147"):
        c.connect()
    assert not c.connected


def test_no_drive_at_the_node_id(bench: Bench) -> None:
    c = bench.client(DriveConfig(node_id=5))
    with pytest.raises(DriveError, match="node 5"):
        c.connect()
    assert not c.connected


def test_connect_waits_for_a_drive_that_boots_later() -> None:
    """A master started together with its drive may ask before the drive is on the bus: it
    asks again until `connect_timeout_s`, and connects once the drive is there."""
    channel = f"late-{uuid.uuid4().hex}"
    client = DriveClient(BusConfig("virtual", channel), DriveConfig(connect_timeout_s=10.0),
                         limits())
    drives: list[EmulatedDrive] = []

    def boot_later() -> None:
        time.sleep(0.7)  # > 2 SDO timeouts (0.3 s each)
        plant = SimulatedDevice(LinearMotor(rng=np.random.default_rng(0)), FreeSpace())
        drives.append(EmulatedDrive.on_bus(plant, BusConfig("virtual", channel)))

    booting = threading.Thread(target=boot_later)
    booting.start()
    try:
        start = time.monotonic()
        identity = client.connect()
        assert time.monotonic() - start >= 0.7
        assert identity.product_code == 0x0402000A
        client.configure()  # the drive reached PRE-OPERATIONAL: configure works as usual
    finally:
        booting.join()
        client.disconnect()
        for drive in drives:
            drive.close()


def test_connect_gives_up_after_the_timeout(bench: Bench) -> None:
    c = bench.client(DriveConfig(node_id=5, connect_timeout_s=0.8))
    start = time.monotonic()
    with pytest.raises(DriveError, match=r"node 5: no identity: .*No SDO.*asked for 0.8 s"):
        c.connect()
    assert 0.8 <= time.monotonic() - start < 5.0
    assert not c.connected


def test_rated_torque_mismatch_is_refused(bench: Bench) -> None:
    c = bench.client(DriveConfig(scaling=DriveScaling(rated_force_n=4.0)))
    c.connect()
    with pytest.raises(ConfigError, match="0x6076"):
        c.configure()


def test_configure_writes_the_cst_setup(bench: Bench) -> None:
    c = bench.client(DriveConfig(rate_hz=500.0, heartbeat_timeout_s=0.3))
    c.connect()
    c.configure()
    drive = bench.drive
    assert drive.object_value(MODES_OF_OPERATION_DISPLAY) == 10
    assert drive.object_value(CYCLE_PERIOD) == 2000  # µs
    assert drive.object_value(HEARTBEAT_TIME) == 100  # ms, a third of the timeout
    assert drive.object_value(MAX_TORQUE) == 3233  # 11.64 N in per mille of 3.6 N
    assert drive.state is DriveState.SWITCH_ON_DISABLED


def test_commanded_force_reaches_the_plant_and_comes_back(bench: Bench) -> None:
    c = bench.enabled()
    assert bench.drive.state is DriveState.OPERATION_ENABLED
    assert c.trip_reason is None
    c.command(-1.0)
    # torque actual is the force applied, quantised to per mille of 3.6 N
    assert wait_until(lambda: bench.samples[-1].effort == pytest.approx(-0.2780 * 3.6))
    assert bench.drive.object_value(TARGET_TORQUE) == -278
    assert wait_until(lambda: bench.drive.reading.true_velocity_m_s < -0.01)
    stamps = [s.stamp for s in bench.samples]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    c.disable()
    assert bench.drive.state is DriveState.SWITCH_ON_DISABLED
    assert bench.drive.object_value(TARGET_TORQUE) == 0
    assert not c.cycling
    # NMT commands are unconfirmed: the drive's receive thread takes it a moment later
    assert wait_until(lambda: bench.drive.nmt_state == "PRE-OPERATIONAL")


def test_force_is_saturated_before_the_drive(bench: Bench) -> None:
    c = bench.enabled(lim=SafetyLimits(2.0, -0.045, 0.045, 5.0, 0.3))
    c.command(50.0)
    assert wait_until(lambda: bench.drive.object_value(TARGET_TORQUE) == 556)  # 2 N
    c.command(math.nan)
    assert c.stats.dropped_commands == 1
    assert bench.drive.object_value(TARGET_TORQUE) == 556


def test_supervisor_limit_above_the_drive_limit_is_refused(bench: Bench) -> None:
    with pytest.raises(ConfigError, match="exceeds"):
        bench.client(lim=SafetyLimits(20.0, -0.045, 0.045, 5.0, 0.3))


def test_watchdog_trip_quick_stops(bench: Bench) -> None:
    c = bench.enabled(lim=limits(watchdog_s=0.02))
    c.command(0.5)
    assert wait_until(lambda: c.trip_reason is Trip.WATCHDOG)
    assert wait_until(lambda: bench.drive.state is DriveState.QUICK_STOP_ACTIVE)
    bench.assert_safe(c)
    assert "safe state: command watchdog" in bench.events
    c.disable()
    assert bench.drive.state is DriveState.SWITCH_ON_DISABLED
    c.enable()  # re-arm after a deliberate disable/enable
    assert c.trip_reason is None
    assert bench.drive.state is DriveState.OPERATION_ENABLED


def test_lost_heartbeat_quick_stops(bench: Bench) -> None:
    c = bench.enabled(DriveConfig(heartbeat_timeout_s=0.3), limits(heartbeat_timeout_s=0.3))
    c.command(0.2)
    time.sleep(0.15)  # heartbeats keep arriving: nothing trips
    assert c.trip_reason is None
    bench.drive.stop_heartbeat()
    assert wait_until(lambda: c.trip_reason is Trip.HEARTBEAT)
    assert wait_until(lambda: bench.drive.state is DriveState.QUICK_STOP_ACTIVE)
    bench.assert_safe(c)


def test_drive_fault_and_its_reset(bench: Bench) -> None:
    c = bench.enabled()
    c.command(1.0)
    assert wait_until(lambda: bench.drive.object_value(TARGET_TORQUE) == 278)
    bench.drive.inject_fault(DriveFault.FOLLOWING_ERROR)
    assert wait_until(lambda: c.trip_reason is Trip.FAULT)
    assert wait_until(lambda: c.state is DriveState.FAULT)
    bench.assert_safe(c)
    assert any(e.startswith("EMCY Code 0x8611") for e in bench.events)
    c.disable()  # deactivation does not reset a fault
    assert bench.drive.state is DriveState.FAULT
    c.enable()  # activation does: fault reset edge, then up to OPERATION ENABLED
    assert bench.drive.state is DriveState.OPERATION_ENABLED
    assert c.trip_reason is None
    assert wait_until(lambda: "EMCY error reset" in bench.events)
    assert bench.drive.object_value(TARGET_TORQUE) == 0  # the old command is forgotten


def test_estop_quick_stops_and_latches(bench: Bench) -> None:
    c = bench.enabled()
    c.command(1.0)
    assert wait_until(lambda: bench.drive.object_value(TARGET_TORQUE) == 278)
    assert c.quick_stop()
    assert not c.quick_stop()  # already latched
    assert wait_until(lambda: bench.drive.state is DriveState.QUICK_STOP_ACTIVE)
    c.command(1.0)
    time.sleep(0.02)
    bench.assert_safe(c)
    assert c.trip_reason is Trip.ESTOP


def test_client_and_drive_in_two_processes_over_udp_multicast() -> None:
    """The console script's drive in its own process; the client here (no shared memory)."""
    node_id = random.randint(2, 127)
    bus = BusConfig("udp_multicast", "239.74.163.2", port=random.randint(20000, 40000))
    proc = subprocess.Popen(
        [sys.executable, "-m", "teleop_hardware.emulated_drive", "--interface",
         "udp_multicast", "--channel", bus.channel, "--port", str(bus.port),
         "--node-id", str(node_id)],
        stdout=subprocess.PIPE, text=True,
    )
    samples: list[JointSample] = []
    client = DriveClient(bus, DriveConfig(node_id=node_id), limits(), on_sample=samples.append)
    try:
        assert proc.stdout is not None
        assert f"node {node_id} on {bus}" in proc.stdout.readline()
        client.connect()
        client.configure()
        client.enable()
        assert client.state is DriveState.OPERATION_ENABLED
        client.command(0.5)
        assert wait_until(lambda: samples[-1].effort == pytest.approx(0.139 * 3.6))
        assert wait_until(lambda: samples[-1].position > 0.0)
        client.disable()
        assert client.state is DriveState.SWITCH_ON_DISABLED
        assert samples[-1].effort == 0.0
    finally:
        client.disconnect()
        proc.terminate()
        assert proc.wait(timeout=10) == 0


def test_enable_without_configure_is_an_error(bench: Bench) -> None:
    c = bench.client()
    c.connect()
    with pytest.raises(DriveError, match="not configured"):
        c.enable()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"interface": "pcan"}, "can.interface"),
        ({"channel": ""}, "can.channel"),
        ({"bitrate": 42}, "can.bitrate"),
        ({"port": 80}, "can.port"),
    ],
)
def test_bus_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        BusConfig(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"node_id": 0}, "node_id"), ({"rate_hz": 1e6}, "rate_hz"),
     ({"heartbeat_timeout_s": 0.0}, "heartbeat")],
)
def test_drive_config_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        DriveConfig(**kwargs)  # type: ignore[arg-type]
