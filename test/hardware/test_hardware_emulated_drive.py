"""The emulated CiA 402 drive, stepped SYNC by SYNC by a bare canopen master (no client)."""

import math
import threading
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import canopen
import numpy as np
import pytest
from canopen.emcy import EmcyError
from canopen.pdo import PdoMap
from teleop_core.device import LM2070
from teleop_core.errors import ConfigError
from teleop_hardware.bus import BusConfig
from teleop_hardware.emulated_drive import MAX_CATCH_UP_S, EmulatedDrive
from teleop_hardware.profile import (
    CW_ENABLE_OPERATION,
    CW_FAULT_RESET,
    CW_SHUTDOWN,
    CW_SWITCH_ON,
    EDS_PATH,
    EMULATED_IDENTITY,
    SW_INTERNAL_LIMIT,
    DriveFault,
    DriveState,
)
from teleop_sim.environments import FreeSpace
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice

T = 1e-3  # SYNC period = the EDS default of 0x1006 (µs)


@dataclass
class Rig:
    drive: EmulatedDrive
    network: canopen.Network
    node: canopen.RemoteNode
    motion: int = 0
    cond: threading.Condition = field(default_factory=threading.Condition)

    def on_motion(self, pdo: PdoMap) -> None:
        del pdo
        with self.cond:
            self.motion += 1
            self.cond.notify_all()

    def sync(self, n: int = 1) -> None:
        """n SYNCs in lock step: each waits for the drive's TPDO2."""
        for _ in range(n):
            with self.cond:
                before = self.motion
                self.network.sync.transmit()
                assert self.cond.wait_for(lambda b=before: self.motion > b, timeout=2.0)

    def enable(self) -> None:
        _enable(self.node)
        assert self.drive.state is DriveState.OPERATION_ENABLED


def _enable(node: canopen.RemoteNode) -> None:
    """Through the CiA 402 state machine to OPERATION ENABLED, by SDO."""
    for word in (CW_SHUTDOWN, CW_SWITCH_ON, CW_ENABLE_OPERATION):
        node.sdo[0x6040].raw = word


@pytest.fixture
def rig() -> Iterator[Rig]:
    channel = f"emu-{uuid.uuid4().hex}"
    motor = LinearMotor(rng=np.random.default_rng(3), force_noise_n=0.0)
    drive = EmulatedDrive.on_bus(SimulatedDevice(motor, FreeSpace()), BusConfig("virtual", channel),
                                 real_time=False)  # stepped SYNC by SYNC, in lock step
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05
    network.connect(interface="virtual", channel=channel)
    node = canopen.RemoteNode(1, canopen.import_od(EDS_PATH, 1))
    network.add_node(node)
    rig = Rig(drive, network, node)
    node.tpdo.read()  # the drive's default mapping: TPDO1 status + torque, TPDO2 q + q̇
    node.tpdo[2].add_callback(rig.on_motion)
    node.sdo[0x6060].raw = 10
    node.nmt.state = "OPERATIONAL"
    try:
        yield rig
    finally:
        network.disconnect()
        drive.close()


def test_identity_and_profile_objects(rig: Rig) -> None:
    sdo = rig.node.sdo
    assert sdo[0x1018][1].raw == EMULATED_IDENTITY.vendor_id
    assert sdo[0x1018][2].raw == EMULATED_IDENTITY.product_code
    assert sdo[0x1000].raw & 0xFFFF == 402  # CiA 402 device
    assert sdo[0x6502].raw & 0x200  # CST supported
    assert sdo[0x6061].raw == 10
    od = canopen.import_od(EDS_PATH, 1)
    assert od.device_information.vendor_number == EMULATED_IDENTITY.vendor_id
    assert od.device_information.product_number == EMULATED_IDENTITY.product_code


def test_only_no_mode_and_cst_are_accepted(rig: Rig) -> None:
    with pytest.raises(canopen.SdoAbortedError) as err:
        rig.node.sdo[0x6060].raw = 1  # profile position
    assert err.value.code == 0x06090030
    assert rig.node.sdo[0x6061].raw == 10


def test_constant_force_from_rest_matches_the_analytic_response(rig: Rig) -> None:
    """A q̈ = F − F_c − B q̇ from rest: q(t) = a (t − τ(1 − e^(−t/τ))), τ = A/B, a = (F−F_c)/B."""
    rig.enable()
    rig.node.sdo[0x6071].raw = 556  # per mille of 3.6 N
    n = 100
    rig.sync(n)
    force = 556 * 3.6 / 1000
    tau = LM2070.mass_kg / LM2070.viscous_friction_n_s_per_m
    a = (force - LM2070.coulomb_friction_n) / LM2070.viscous_friction_n_s_per_m

    def q(t: float) -> float:
        return a * (t - tau * (1.0 - math.exp(-t / tau)))

    assert rig.drive.reading.true_position_m == pytest.approx(q(n * T), rel=0.01)
    # the TPDO of SYNC k carries the values latched at SYNC k, before the k-th advance
    tpdo1, tpdo2 = rig.node.tpdo[1], rig.node.tpdo[2]
    assert tpdo2.map[0].raw * 0.5e-6 == pytest.approx(q((n - 1) * T), rel=0.01)
    assert tpdo2.map[1].raw * 1e-6 == pytest.approx(a * (1 - math.exp(-(n - 1) * T / tau)),
                                                   rel=0.02)
    assert tpdo1.map[1].raw == 556  # torque actual = the force applied over the last period
    assert DriveState(rig.drive.state) is DriveState.OPERATION_ENABLED


def _map_rpdo1(rig: Rig, trans_type: int) -> PdoMap:
    """RPDO1 = controlword + target torque (the client's CST layout), then NMT start again."""
    rig.node.rpdo.read()
    rpdo = rig.node.rpdo[1]
    rpdo.clear()
    rpdo.add_variable(0x6040)
    rpdo.add_variable(0x6071)
    rpdo.cob_id = 0x201
    rpdo.trans_type = trans_type
    rpdo.enabled = True
    rpdo.save()
    rig.node.nmt.state = "OPERATIONAL"  # the drive reads the mapping at NMT start
    rig.node.sdo[0x1006].raw = 1000  # an SDO round trip: the NMT command was processed
    return rpdo


def _send_rpdo(rpdo: PdoMap, controlword: int, torque: int) -> None:
    for var in rpdo.map:
        var.raw = controlword if var.index == 0x6040 else torque
    rpdo.transmit()


def test_a_synchronous_rpdo_is_applied_at_the_next_sync(rig: Rig) -> None:
    """Setpoint latency 1: taken at SYNC k, applied over [t_k, t_k+1], reported at k+1."""
    rig.enable()
    rpdo = _map_rpdo1(rig, trans_type=1)
    _send_rpdo(rpdo, CW_ENABLE_OPERATION, 556)
    rig.node.sdo[0x1006].raw = 1000  # the RPDO has arrived: it waits for the SYNC
    assert rig.drive.object_value(0x6071) == 0
    rig.sync()
    assert rig.node.tpdo[1].map[1].raw == 0  # latched before the RPDO is applied
    assert rig.node.sdo[0x6071].raw == 556
    rig.sync()
    assert rig.node.tpdo[1].map[1].raw == 556
    assert rig.drive.setpoint.upcoming == 556


def test_an_event_driven_rpdo_is_applied_on_arrival(rig: Rig) -> None:
    rig.enable()
    rpdo = _map_rpdo1(rig, trans_type=255)
    _send_rpdo(rpdo, CW_SHUTDOWN, 0)
    rig.node.sdo[0x1006].raw = 1000  # the RPDO has arrived, no SYNC in between
    assert rig.drive.state is DriveState.READY_TO_SWITCH_ON


def test_a_short_rpdo_is_dropped(rig: Rig, caplog: pytest.LogCaptureFixture) -> None:
    rig.enable()
    _map_rpdo1(rig, trans_type=1)
    rig.network.send_message(0x201, b"\x0f\x00\x2c")  # 3 of the mapping's 4 bytes
    rig.sync(2)
    assert rig.node.tpdo[1].map[1].raw == 0
    assert rig.drive.state is DriveState.OPERATION_ENABLED
    assert "RPDO 0x201 of 3 bytes dropped" in caplog.text


def test_sdo_reads_the_values_of_the_latest_sync(rig: Rig) -> None:
    rig.enable()
    rig.node.sdo[0x6071].raw = 556
    rig.sync(20)
    tpdo1, tpdo2 = rig.node.tpdo[1], rig.node.tpdo[2]
    assert rig.node.sdo[0x6064].raw == tpdo2.map[0].raw != 0
    assert rig.node.sdo[0x606C].raw == tpdo2.map[1].raw
    assert rig.node.sdo[0x6077].raw == tpdo1.map[1].raw == 556
    assert rig.node.sdo[0x6041].raw == tpdo1.map[0].raw


def test_max_torque_clamps_and_flags_internal_limit(rig: Rig) -> None:
    rig.enable()
    rig.node.sdo[0x6072].raw = 500
    rig.node.sdo[0x6071].raw = -1000
    rig.sync(2)
    tpdo1 = rig.node.tpdo[1]
    assert tpdo1.map[1].raw == -500
    assert tpdo1.map[0].raw & SW_INTERNAL_LIMIT


def test_no_torque_unless_operation_enabled(rig: Rig) -> None:
    rig.node.sdo[0x6071].raw = 2000
    rig.sync(20)
    assert rig.drive.reading.true_position_m == 0.0
    rig.node.sdo[0x6040].raw = CW_SHUTDOWN
    rig.node.sdo[0x6040].raw = CW_SWITCH_ON
    rig.sync(20)
    assert rig.drive.reading.true_position_m == 0.0
    assert rig.drive.state is DriveState.SWITCHED_ON


def test_sync_is_ignored_outside_nmt_operational(rig: Rig) -> None:
    rig.sync(3)
    rig.node.nmt.state = "PRE-OPERATIONAL"
    rig.node.sdo[0x1006].raw = 1000  # an SDO round trip: the NMT command was processed
    rig.network.sync.transmit()
    rig.node.sdo[0x1006].raw = 1000  # and so was the SYNC
    assert rig.drive.syncs == 3


def test_fault_sends_emcy_removes_torque_and_resets_on_bit7_edge(rig: Rig) -> None:
    received: list[EmcyError] = []
    got = threading.Event()

    def on_emcy(err: EmcyError) -> None:
        received.append(err)
        got.set()

    rig.node.emcy.add_callback(on_emcy)
    rig.enable()
    rig.drive.inject_fault(DriveFault.OVERCURRENT)
    assert got.wait(2.0)
    assert received[0].code == 0x2310
    assert received[0].register == 0x03
    sdo = rig.node.sdo
    assert sdo[0x603F].raw == 0x2310
    assert sdo[0x1001].raw == 0x03
    sdo[0x6071].raw = 2000
    rig.sync(20)
    assert rig.drive.reading.true_position_m == 0.0
    assert rig.node.tpdo[1].map[0].raw & 0x4F == 0x08  # FAULT
    sdo[0x6040].raw = CW_ENABLE_OPERATION  # ignored in FAULT
    assert rig.drive.state is DriveState.FAULT
    got.clear()
    sdo[0x6040].raw = CW_FAULT_RESET
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED
    assert got.wait(2.0)
    assert received[-1].code == 0x0000  # EMCY error reset
    assert sdo[0x603F].raw == 0
    assert sdo[0x1001].raw == 0


def test_heartbeat_runs_and_can_be_stopped(rig: Rig) -> None:
    beats: list[int] = []
    cond = threading.Condition()

    def on_beat(state: int) -> None:
        with cond:
            beats.append(state)
            cond.notify_all()

    rig.node.nmt.add_heartbeat_callback(on_beat)
    rig.node.sdo[0x1017].raw = 10
    with cond:
        assert cond.wait_for(lambda: len(beats) >= 3, timeout=2.0)
    assert beats[-1] == 5  # OPERATIONAL
    rig.drive.stop_heartbeat()
    with cond:
        before = len(beats)
        assert not cond.wait_for(lambda: len(beats) > before + 1, timeout=0.1)


def test_reset_node_boots_again_with_defaults(rig: Rig) -> None:
    rig.enable()
    rig.node.sdo[0x6072].raw = 100
    boot = threading.Event()
    rig.node.nmt.add_heartbeat_callback(lambda state: state == 0 and boot.set())
    rig.node.nmt.state = "RESET"
    assert boot.wait(2.0)
    assert rig.node.sdo[0x6061].raw == 0
    assert rig.node.sdo[0x6072].raw == 3233  # the drive's own scaling
    assert rig.drive.state is DriveState.SWITCH_ON_DISABLED
    assert rig.drive.nmt_state == "PRE-OPERATIONAL"


def test_attach_to_a_shared_network_and_leave_it() -> None:
    network = canopen.Network()
    network.NOTIFIER_CYCLE = 0.05
    network.connect(interface="virtual", channel=f"shared-{uuid.uuid4().hex}")
    try:
        motor = LinearMotor(rng=np.random.default_rng(0))
        drive = EmulatedDrive(SimulatedDevice(motor, FreeSpace()), node_id=9)
        drive.attach(network)
        assert 9 in network
        assert drive.nmt_state == "PRE-OPERATIONAL"
        drive.close()
        assert 9 not in network
        assert 0x80 not in network.subscribers
    finally:
        network.disconnect()


def test_node_id_out_of_range() -> None:
    motor = LinearMotor(rng=np.random.default_rng(0))
    with pytest.raises(ConfigError, match="node_id"):
        EmulatedDrive(SimulatedDevice(motor, FreeSpace()), node_id=128)


@contextmanager
def _timed_drives() -> Iterator[tuple[dict[bool, EmulatedDrive], Callable[[float], None],
                                      list[canopen.RemoteNode]]]:
    """A real-time and a stepped drive, enabled and holding 556 ‰, on one virtual bus;
    `sync(t)`: one SYNC received at time t (s) by both, delivered in this thread; the
    master's view of the two (SDO)."""
    channel = f"timed-{uuid.uuid4().hex}"
    networks = []
    drives = {}
    nodes = []
    try:
        for node_id, real_time in ((1, True), (2, False)):
            motor = LinearMotor(rng=np.random.default_rng(3), force_noise_n=0.0)
            drives[real_time] = EmulatedDrive(SimulatedDevice(motor, FreeSpace()),
                                              node_id=node_id, real_time=real_time)
        for _ in range(2):  # the drives' network and the master's
            network = canopen.Network()
            network.NOTIFIER_CYCLE = 0.05
            network.connect(interface="virtual", channel=channel)
            networks.append(network)
        for drive in drives.values():
            drive.attach(networks[0])
        for node_id in (1, 2):
            node = canopen.RemoteNode(node_id, canopen.import_od(EDS_PATH, node_id))
            networks[1].add_node(node)
            nodes.append(node)
            node.sdo[0x6060].raw = 10
            node.nmt.state = "OPERATIONAL"
            _enable(node)
            node.sdo[0x6071].raw = 556
        yield drives, lambda t: networks[0].notify(0x80, bytearray(), t), nodes
    finally:
        for network in networks:
            network.disconnect()
        for drive in drives.values():
            drive.close()


def _plant_time(drive: EmulatedDrive) -> float:
    return drive._plant.motor.time_s  # type: ignore[attr-defined]


def test_a_late_sync_finds_the_real_time_plant_moved_on() -> None:
    with _timed_drives() as (drives, sync, _):
        # A master's absolute schedule: a cycle late by less than a period is followed by an
        # early one, one late by 1.5 periods by one sent at once; no SYNC is missed.
        times = [k * T for k in range(30)]
        times[10] += 0.6 * T
        times[20] += 1.5 * T
        times[21] = times[20]
        # An overrun at k = 30: sent 2.5 periods late, the schedule restarts from there; the
        # SYNCs of periods 30 and 31 were never sent.
        times += [32.5 * T + k * T for k in range(10)]
        real, stepped = drives[True], drives[False]
        for k, t in enumerate(times):
            sync(t)
            if k == 29:  # ahead by the period caught up at k = 20: the SYNC sent at once after
                # it left that period owed, to be given back (at k = 30) instead of integrated
                assert _plant_time(real) == pytest.approx(_plant_time(stepped) + T)
        assert (real.syncs, stepped.syncs) == (40, 40)
        assert stepped.caught_up == 0
        assert _plant_time(stepped) == pytest.approx(40 * T)
        # One at k = 20, which the next SYNCs gave back, then the two missed (at k = 30, that
        # period given back counted in): as many as the master skipped.
        assert real.caught_up == 2
        assert real.summary() == "40 SYNCs, 2 periods caught up"  # its exit line
        # After the last SYNC's period: the SYNC's time + T, less the half period it trails by.
        assert _plant_time(real) == pytest.approx(times[-1] + T - 0.5 * T)
        # Under the held force the whole way: ahead of the stepped plant by those periods.
        assert real.reading.true_position_m > stepped.reading.true_position_m
        assert real.object_value(0x6077) == stepped.object_value(0x6077)  # torque actual


def test_a_long_sync_gap_restarts_the_real_time_plant() -> None:
    with _timed_drives() as (drives, sync, nodes):
        for k in range(5):
            sync(k * T)
        sync(4 * T + MAX_CATCH_UP_S + 2 * T)
        sync(4 * T + MAX_CATCH_UP_S + 3 * T)
        real = drives[True]
        assert real.caught_up == 0
        assert _plant_time(real) == pytest.approx(7 * T)
        nodes[0].sdo[0x1006].raw = 0  # no SYNC period: nothing to be late by, nothing integrated
        sync(4 * T + MAX_CATCH_UP_S + 9 * T)
        assert (real.syncs, real.caught_up) == (8, 0)
        assert _plant_time(real) == pytest.approx(7 * T)
