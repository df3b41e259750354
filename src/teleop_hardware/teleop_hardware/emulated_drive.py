"""An emulated CiA 402 drive in cyclic synchronous torque mode, wrapping the site simulator.

The drive is a canopen `LocalNode` serving the bundled EDS (`profile.EDS_PATH`): SDO server,
NMT slave with heartbeat producer (0x1017), EMCY producer, the CiA 402 power state machine
(`profile.transition`), modes of operation 0x6060/0x6061 (only 0 and 10 = CST accepted) and
the PDO mapping the master configures (read when NMT enters OPERATIONAL). On each SYNC, in
NMT OPERATIONAL, it does what a drive does at its synchronisation point:

1. latch the actual values of time t_k and send the synchronous TPDOs: statusword,
   position (counts), velocity (velocity units), torque actual (per mille of 0x6076), the
   TPDOs of one SYNC back to back (`bus.send_frames`: one datagram on `udp_loopback`);
2. apply the synchronous RPDOs received since the previous SYNC (controlword, target torque);
3. advance the plant by the SYNC period T (0x1006, µs) holding the force
   F = sat(target torque, ±max torque 0x6072) · F_r / 1000 in OPERATION ENABLED, else 0 —
   so the torque actual reported at t_{k+1} is the force applied over [t_k, t_{k+1}].

The plant runs in real time, as a motor does (`real_time`, the default): a SYNC that comes a
whole period or more late (the master's cycle overran, and the SYNCs of the periods in between
were never sent) first integrates the whole periods it missed, under the force held meanwhile,
before step 1. The account is exact: SYNCs that come early after a late one (a schedule
catching up) give that time back, so over any stretch the plant's time follows the SYNCs'
timestamps to within a period. On `udp_loopback` and `virtual` a frame's timestamp is its send
time, so a drive process that wakes up late does not take its own lateness for the master's.
A gap longer than `MAX_CATCH_UP_S` (the master stopped, it is not late) is not integrated.
Stepped (`real_time` off) the plant advances exactly T per SYNC whenever it comes: a bench
that steps the drive SYNC by SYNC. Stepped, a skipped period is lost plant time: the motor
stands still over it while its load's scenario time runs on (docs/hardware.md "Session 14").

The target torque goes through `teleop_sim.device_behaviour.DeviceBehaviour`, the device
behaviour the simulated device node has too, with `setpoint_latency` 1: every write of 0x6071
(an RPDO applied at the SYNC, or an SDO download) is a setpoint taken in the period
[t_{k-1}, t_k] in which it arrived; the SYNC at t_k ends that period, and the last setpoint
taken in it is the one held (zero-order hold) over [t_k, t_{k+1}] and on until the next one —
exactly what `teleop_sim_node` does with `setpoint_latency` 1. Because that force is known
when the period starts (`DeviceBehaviour.upcoming`), the drive integrates the period at its
SYNC, before the period runs, instead of when it ends as the sim node does; the TPDOs of a SYNC
go out before that integration. What the drive does differently from the sim node:

- no command timeout: without new setpoints the drive holds the last one for ever (as a real
  drive without its own communication supervision does); stopping a silent master is the
  CANopen master's watchdog and heartbeat supervision (`teleop_hardware.safety`);
- no order or finite checks that could fire: setpoints are int16 values ordered by the bus,
  with no stamps of their own (their stamp is the drive's device time, the plant time at the
  SYNC that started the period);
- the held setpoint is in per mille of the rated torque and is gated by the power state
  machine (OPERATION ENABLED, CST mode) and clamped to 0x6072 when it is applied, not when it
  arrives; an NMT reset node forgets it (the EDS default 0).

The PDOs take a short path, as the client's do: the mapping the master configured is read at
NMT start into one struct per PDO (`profile.pdo_layout`); the drive subscribes to its RPDOs
itself and applies them at the SYNC from that struct, and sends its TPDOs packed from integers
it keeps for the actual values (served to SDO uploads by a read callback, never stored) and
for the objects each SYNC reads (`_CACHED`, kept up to date on every write and reset). That
is what makes the emulation cheap enough for 1 kHz: canopen's per-variable accessors cost
about 0.2 ms of CPU a SYNC here (docs/hardware.md, "Session 13").

Quick stop (QUICK STOP ACTIVE) removes the torque at once and stays there (option code 6
with an instant ramp). `inject_fault` raises an EMCY and enters FAULT; a rising edge of
controlword bit 7 resets it (EMCY "error reset"). `stop_heartbeat` silences the heartbeat.
`main` runs one drive as its own process on a bus (console script `teleop_emulated_drive`).
Given `--ros-args` it is also a ROS node (`teleop_graph`'s `can` config): the load runs on
scenario time t = SYNC time − `epoch` (ROS parameter, like `teleop_sim_node`'s) and the drive
publishes the ground truth its plant owns (`/master/sim/operator_force` with `--operator`,
`/slave/sim/environment_force` with `--material`), stamped with the SYNC's timestamp.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import struct
import sys
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import FrameType, TracebackType
from typing import Protocol

import canopen
import numpy as np
from canopen import SdoAbortedError
from canopen.objectdictionary import ODVariable
from teleop_core.errors import ConfigError, TeleopError
from teleop_core.samples import JointSample
from teleop_sim.device_behaviour import DeviceBehaviour
from teleop_sim.environments import FreeSpace
from teleop_sim.environments import material as build_material
from teleop_sim.operators import Delayed, ImpedanceOperator, Load, ScenarioClock, Sinusoid
from teleop_sim.plant import LinearMotor
from teleop_sim.site import SimulatedDevice

from teleop_hardware.bus import (
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    INTERFACES,
    BusConfig,
    open_network,
    send_frames,
)
from teleop_hardware.profile import (
    CONTROLWORD,
    CYCLE_PERIOD,
    CYCLIC_SYNCHRONOUS_TORQUE,
    EDS_PATH,
    ERROR_CODE,
    ERROR_REGISTER,
    MAX_TORQUE,
    MODES_OF_OPERATION,
    MODES_OF_OPERATION_DISPLAY,
    MOTOR_RATED_TORQUE,
    POSITION_ACTUAL,
    STATUSWORD,
    SW_INTERNAL_LIMIT,
    SYNC_ID,
    TARGET_TORQUE,
    TORQUE_ACTUAL,
    VELOCITY_ACTUAL,
    DriveFault,
    DriveState,
    pdo_layout,
    pdo_maps,
    statusword,
    transition,
)
from teleop_hardware.scaling import INT16_MAX, DriveScaling

NMT_START, NMT_RESET_NODE, NMT_RESET_COMMUNICATION, NMT_PRE_OPERATIONAL = 1, 129, 130, 128
_ABORT_VALUE_RANGE = 0x06090030
REFERENCES = ("sinusoid", "cosine")
"""Operator references: A sin(2πft), or A(1 − cos 2πft) from rest (`teleop_sim_node`'s)."""
SyncHook = Callable[[float], None]
"""Called at each SYNC in NMT OPERATIONAL, before the drive latches: the SYNC's timestamp (s)."""
_ACTUALS = (STATUSWORD, POSITION_ACTUAL, VELOCITY_ACTUAL, TORQUE_ACTUAL)
"""Latched at each SYNC into integers, served from them (`EmulatedDrive._on_read`)."""
_CACHED = (CYCLE_PERIOD, MAX_TORQUE, MODES_OF_OPERATION_DISPLAY, MOTOR_RATED_TORQUE)
"""Read at each SYNC: kept as integers beside the object store."""
_WRITE_HANDLED = frozenset((CONTROLWORD, TARGET_TORQUE, MODES_OF_OPERATION, *_CACHED))
"""Objects whose writes the drive acts on or caches (`EmulatedDrive._written`)."""
MAX_CATCH_UP_S = 1.0
"""Longest SYNC gap (s) the real-time plant integrates at the next SYNC; a longer one (the
master stopped cycling) restarts the plant's time from that SYNC instead."""
_log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class _Tpdo:
    """A synchronous TPDO as the SYNC sends it: sent at every `every`-th SYNC, its data
    `layout` packed from `objects` (index, subindex)."""

    cob_id: int
    every: int
    layout: struct.Struct
    objects: tuple[tuple[int, int], ...]


@dataclass(frozen=True, slots=True)
class _Rpdo:
    """An RPDO as it is applied: at once (`immediate`, event-driven) or at the next SYNC; its
    data `layout` unpacked into `objects` (index, subindex, byte offset, size)."""

    immediate: bool
    layout: struct.Struct
    objects: tuple[tuple[int, int, int, int], ...]


class Reading(Protocol):
    """What the plant returns: the measured sample (SI)."""

    @property
    def sample(self) -> JointSample:
        """Measured position (m), velocity (m/s), applied force (N) at the reading time."""
        ...


class Plant(Protocol):
    """The simulated axis behind the drive (`teleop_sim.site.SimulatedDevice` fits)."""

    def advance(self, force_command_n: float, duration_s: float) -> Reading:
        """Hold force u (N) for `duration_s` (s); return the reading at the end."""
        ...

    def read(self) -> Reading:
        """The reading now, without stepping."""
        ...


class EmulatedDrive:
    """A CiA 402 CST drive for `plant` as CANopen node `node_id` (see module docstring).

    Thread-safe: bus callbacks run in the network's notifier thread, `inject_fault` and
    `stop_heartbeat` may come from any thread.
    """

    def __init__(
        self,
        plant: Plant,
        *,
        node_id: int = 1,
        scaling: DriveScaling | None = None,
        eds_path: str = EDS_PATH,
        on_sync: SyncHook | None = None,
        real_time: bool = True,
    ) -> None:
        """Build the node (not yet on a bus); `scaling` converts the plant's SI values;
        `on_sync` sees every SYNC the drive acts on (ground truth, scenario time);
        `real_time` integrates the periods a late SYNC skipped (module docstring)."""
        if not 1 <= node_id <= 127:
            raise ConfigError(f"node_id must be in 1..127, got {node_id}")
        self._plant = plant
        self._scaling = scaling if scaling is not None else DriveScaling()
        self._node = canopen.LocalNode(node_id, canopen.import_od(eds_path, node_id))
        self._od = self._node.object_dictionary
        self._lock = threading.RLock()
        self._state = DriveState.NOT_READY_TO_SWITCH_ON
        self._controlword = 0
        self._values: dict[int, int] = {}
        """The `_CACHED` objects' values."""
        self._actuals: dict[int, int] = {}
        """The `_ACTUALS` latched at the latest SYNC (the statusword also on each transition)."""
        self._tpdos: list[_Tpdo] = []
        self._rpdos: dict[int, _Rpdo] = {}
        """The RPDOs mapped at NMT start, by CAN id."""
        self._pending: dict[int, bytes] = {}
        """Synchronous RPDO data received since the last SYNC (the latest per RPDO)."""
        self._syncs = 0
        self._limited = False
        self._setpoint = DeviceBehaviour(setpoint_latency=1)
        """Target torque (per mille): hold and one period of setpoint latency (module doc)."""
        self._time_s = 0.0
        """Device time (s): the plant time integrated so far."""
        self._period_start_s = 0.0
        """Device time at the start of the period in progress (the last SYNC's plant time)."""
        self._real_time = real_time
        self._last_sync_s = math.nan
        """Timestamp of the previous SYNC acted on (s); NaN until the first after NMT start."""
        self._behind_s = 0.0
        """Time the plant trails the SYNCs' timestamps by, beyond the whole periods caught up
        (s; negative while it is ahead: a late SYNC's catch-up that the next SYNCs, early,
        give back)."""
        self._caught_up = 0
        self._reading = plant.read()
        self._network: canopen.Network | None = None
        self._owns_network = False
        self._node_id = node_id
        self._on_sync_hook = on_sync
        self._node.add_read_callback(self._on_read)  # type: ignore[no-untyped-call]
        self._node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]
        self._reset_objects(communication_only=False)

    # -- bus attachment -------------------------------------------------------------------

    @classmethod
    def on_bus(
        cls,
        plant: Plant,
        bus: BusConfig,
        *,
        node_id: int = 1,
        scaling: DriveScaling | None = None,
        on_sync: SyncHook | None = None,
        real_time: bool = True,
    ) -> EmulatedDrive:
        """A drive on its own connection to `bus`, booted (DriveError if the bus fails)."""
        drive = cls(plant, node_id=node_id, scaling=scaling, on_sync=on_sync,
                    real_time=real_time)
        network = open_network(bus)
        drive._owns_network = True
        drive.attach(network)
        return drive

    def attach(self, network: canopen.Network) -> None:
        """Join `network` and boot: boot-up message, PRE-OPERATIONAL, heartbeat per 0x1017."""
        network.add_node(self._node)
        network.subscribe(SYNC_ID, self._on_sync)
        network.subscribe(0, self._on_nmt)
        self._network = network
        with self._lock:
            self._enter(DriveState.SWITCH_ON_DISABLED)
            self._boot()

    def close(self) -> None:
        """Stop the heartbeat and leave the bus (disconnecting it when this drive opened it)."""
        network = self._network
        if network is None:
            return
        with self._lock:
            self._node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
            self._network = None
        if self._owns_network:
            network.disconnect()
        else:
            network.unsubscribe(SYNC_ID, self._on_sync)
            network.unsubscribe(0, self._on_nmt)
            for cob_id in self._rpdos:
                network.unsubscribe(cob_id, self._on_rpdo)
            del network[self._node_id]

    def __enter__(self) -> EmulatedDrive:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- test hooks and inspection --------------------------------------------------------

    @property
    def node_id(self) -> int:
        """CANopen node id."""
        return self._node_id

    @property
    def state(self) -> DriveState:
        """Current CiA 402 state."""
        return self._state

    @property
    def syncs(self) -> int:
        """SYNCs processed in NMT OPERATIONAL."""
        return self._syncs

    @property
    def caught_up(self) -> int:
        """Periods integrated for SYNCs that came a period or more late (`real_time`)."""
        return self._caught_up

    def summary(self) -> str:
        """What the drive did, for its exit line: SYNCs and periods caught up."""
        return f"{self._syncs} SYNCs, {self._caught_up} periods caught up"

    @property
    def nmt_state(self) -> str:
        """NMT state name (canopen's names)."""
        return str(self._node.nmt.state)

    @property
    def setpoint(self) -> DeviceBehaviour:
        """The target torque's hold and latency (per mille; counters of the setpoints)."""
        return self._setpoint

    @property
    def reading(self) -> Reading:
        """The plant reading at the latest SYNC."""
        return self._reading

    def object_value(self, index: int) -> int:
        """Current value of integer object `index` (sub-index 0) of the drive."""
        with self._lock:
            return self._get(index)

    def inject_fault(self, fault: DriveFault) -> None:
        """Enter FAULT through FAULT REACTION ACTIVE; send EMCY `fault` and set 0x603F/0x1001."""
        with self._lock:
            self._enter(DriveState.FAULT_REACTION_ACTIVE)
            self._store(ERROR_CODE, int(fault))
            self._store(ERROR_REGISTER, fault.error_register)
            if self._network is not None:
                self._node.emcy.send(int(fault), fault.error_register)
            self._enter(DriveState.FAULT)

    def stop_heartbeat(self) -> None:
        """Stop producing heartbeats (as a drive whose CAN link or firmware died would)."""
        with self._lock:
            self._node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]

    # -- object store ---------------------------------------------------------------------

    def _var(self, index: int) -> ODVariable:
        obj = self._od[index]
        if not isinstance(obj, ODVariable):
            raise TeleopError(f"object 0x{index:04X} is not a variable in the drive's EDS")
        return obj

    def _store(self, index: int, value: int) -> None:
        self._node.data_store.setdefault(index, {})[0] = self._var(index).encode_raw(value)
        if index in _CACHED:
            self._values[index] = value

    def _get(self, index: int) -> int:
        value = self._values.get(index)
        if value is not None:
            return value
        return int(self._var(index).decode_raw(self._node.get_data(index, 0)))

    def _on_read(self, index: int, subindex: int, od: ODVariable) -> int | None:
        """Read hook of the object store: the actual values from their integers."""
        del od
        return self._actuals.get(index) if subindex == 0 else None

    def _reset_objects(self, *, communication_only: bool) -> None:
        """Restore EDS defaults (0x1000–0x1FFF only when `communication_only`)."""
        store = self._node.data_store
        for index in list(store):
            if not communication_only or 0x1000 <= index <= 0x1FFF:
                del store[index]
        if not communication_only:
            self._store(MOTOR_RATED_TORQUE, self._scaling.rated_torque_mn)
            self._store(MAX_TORQUE, self._scaling.max_torque_permille)
            self._controlword = 0
            self._pending.clear()
            self._setpoint.reset()
        self._values.clear()
        for index in _CACHED:
            self._values[index] = self._get(index)
        self._publish_actuals()

    # -- state machine --------------------------------------------------------------------

    def _enter(self, state: DriveState) -> None:
        if state is self._state:
            return
        if self._state is DriveState.FAULT and self._network is not None:
            self._store(ERROR_CODE, 0)
            self._store(ERROR_REGISTER, 0)
            self._node.emcy.reset()
        self._state = state
        self._actuals[STATUSWORD] = statusword(state)

    def _apply_controlword(self, word: int) -> None:
        self._enter(transition(self._state, word, self._controlword))
        self._controlword = word

    def _on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        """Write hook of the object store (SDO downloads)."""
        if subindex == 0 and index in _WRITE_HANDLED:
            self._written(index, int(od.decode_raw(data)))

    def _written(self, index: int, value: int) -> None:
        """Act on a write of `value` to object `index` (an SDO download or an applied RPDO);
        SdoAbortedError refuses it."""
        with self._lock:
            if index == CONTROLWORD:
                self._apply_controlword(value)
            elif index == TARGET_TORQUE:
                start = self._period_start_s
                self._setpoint.take(start, float(value), start)
            elif index == MODES_OF_OPERATION:
                if value not in (0, CYCLIC_SYNCHRONOUS_TORQUE):
                    raise SdoAbortedError(_ABORT_VALUE_RANGE)
                self._store(MODES_OF_OPERATION_DISPLAY, value)
            if index in _CACHED:
                self._values[index] = value

    # -- bus callbacks --------------------------------------------------------------------

    def _boot(self) -> None:
        nmt = self._node.nmt
        nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
        nmt.send_command(NMT_RESET_NODE)  # boot-up message
        nmt.send_command(NMT_PRE_OPERATIONAL)  # starts the heartbeat per 0x1017

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """After canopen's NMT slave: map PDOs on start, restore defaults on reset."""
        del can_id, timestamp
        command, target = data[0], data[1]
        if target not in (0, self._node_id):
            return
        with self._lock:
            if command == NMT_START:
                self._map_pdos()
                self._last_sync_s = math.nan  # the plant's real time starts at the next SYNC
                self._behind_s = 0.0
            elif command in (NMT_RESET_NODE, NMT_RESET_COMMUNICATION):
                self._reset_objects(communication_only=command == NMT_RESET_COMMUNICATION)
                if command == NMT_RESET_NODE:
                    self._state = DriveState.NOT_READY_TO_SWITCH_ON
                    self._enter(DriveState.SWITCH_ON_DISABLED)
                self._boot()

    def _map_pdos(self) -> None:
        """Read the PDO configuration the master wrote into `_Tpdo` and `_Rpdo`s; take the
        RPDOs from canopen's PdoMaps, and never listen to our own TPDOs."""
        network = self._network
        if network is None:
            return
        node = self._node
        node.rpdo.read()  # type: ignore[no-untyped-call]
        node.tpdo.read()  # type: ignore[no-untyped-call]
        for old in self._rpdos:
            network.unsubscribe(old, self._on_rpdo)
        self._tpdos, self._rpdos = [], {}
        self._pending.clear()
        tpdos = pdo_maps(node.tpdo)
        for pdo in [*pdo_maps(node.rpdo), *tpdos]:
            cob_id = pdo.cob_id
            if cob_id is None:
                continue
            if pdo.on_message in network.subscribers.get(cob_id, []):
                network.unsubscribe(cob_id, pdo.on_message)
            if not pdo.enabled:
                continue
            try:
                layout = pdo_layout(pdo)
            except TeleopError as exc:
                _log.warning("node %d: PDO 0x%03X not used: %s", self._node_id, cob_id, exc)
                continue
            every = pdo.trans_type or 0
            if pdo in tpdos:
                if 1 <= every <= 240:
                    self._tpdos.append(_Tpdo(cob_id, every, layout, tuple(
                        (var.index, var.subindex) for var in pdo.map)))
                continue
            self._rpdos[cob_id] = _Rpdo(every >= 254, layout, tuple(
                (var.index, var.subindex, (var.offset or 0) // 8, var.length // 8)
                for var in pdo.map))
            network.subscribe(cob_id, self._on_rpdo)

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """An RPDO: applied at once if event-driven, else kept for the next SYNC."""
        del timestamp
        rpdo = self._rpdos.get(can_id)
        if rpdo is None:
            return
        if len(data) < rpdo.layout.size:
            _log.warning("node %d: RPDO 0x%03X of %d bytes dropped (mapped: %d)",
                         self._node_id, can_id, len(data), rpdo.layout.size)
            return
        with self._lock:
            if rpdo.immediate:
                self._apply_rpdo(rpdo, bytes(data))
            else:
                self._pending[can_id] = bytes(data)

    def _apply_rpdo(self, rpdo: _Rpdo, data: bytes) -> None:
        """Write each mapped object as an SDO download would (a refused value is skipped)."""
        store = self._node.data_store
        for (index, subindex, offset, size), value in zip(
                rpdo.objects, rpdo.layout.unpack_from(data), strict=True):
            try:
                self._written(index, value)
            except SdoAbortedError:
                _log.warning("node %d: RPDO value %d for 0x%04X refused", self._node_id,
                             value, index)
                continue
            store.setdefault(index, {})[subindex] = data[offset:offset + size]

    def _tpdo_value(self, index: int, subindex: int) -> int:
        """A TPDO object's value: an actual value, else the object store's."""
        actual = self._actuals.get(index) if subindex == 0 else None
        if actual is not None:
            return actual
        obj = self._od[index]
        var = obj if isinstance(obj, ODVariable) else obj[subindex]
        return int(var.decode_raw(self._node.get_data(index, subindex)))

    def _publish_actuals(self) -> None:
        """Latch the actual values of the latest reading."""
        s = self._reading.sample
        scaling = self._scaling
        rated = self._get(MOTOR_RATED_TORQUE) / 1000.0
        torque = round(s.effort * 1000.0 / rated) if rated > 0.0 else 0
        actuals = self._actuals
        actuals[STATUSWORD] = statusword(self._state) | (SW_INTERNAL_LIMIT * self._limited)
        actuals[POSITION_ACTUAL] = scaling.m_to_counts(s.position)
        actuals[VELOCITY_ACTUAL] = scaling.m_s_to_velocity(s.velocity)
        actuals[TORQUE_ACTUAL] = min(max(torque, -INT16_MAX), INT16_MAX)

    def _force(self) -> float:
        """Force (N) the power stage applies until the next SYNC."""
        self._limited = False
        if (
            self._state is not DriveState.OPERATION_ENABLED
            or self._get(MODES_OF_OPERATION_DISPLAY) != CYCLIC_SYNCHRONOUS_TORQUE
        ):
            return 0.0
        limit = self._get(MAX_TORQUE)
        target = self._setpoint.upcoming
        applied = min(max(target, -limit), limit)
        self._limited = applied != target
        return applied * self._get(MOTOR_RATED_TORQUE) / 1e6

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del can_id, data
        with self._lock:
            network = self._network
            if network is None or self._node.nmt.state != "OPERATIONAL":
                return
            self._syncs += 1
            if self._real_time:
                self._catch_up(timestamp)
            if self._on_sync_hook is not None:
                self._on_sync_hook(timestamp)
            self._publish_actuals()
            value = self._tpdo_value
            frames = [(tpdo.cob_id, tpdo.layout.pack(*(value(*obj) for obj in tpdo.objects)))
                      for tpdo in self._tpdos if self._syncs % tpdo.every == 0]
            if frames:
                send_frames(network, frames)
            pending, self._pending = self._pending, {}
            for cob_id, rpdo_data in pending.items():
                self._apply_rpdo(self._rpdos[cob_id], rpdo_data)
            # End the period that started at the previous SYNC: its last setpoint is the force
            # of the period that starts now, integrated right away.
            self._setpoint.period(self._period_start_s)
            self._period_start_s = self._time_s
            force = self._force()
            duration = self._get(CYCLE_PERIOD) * 1e-6
            self._reading = self._plant.advance(force, duration)
            self._time_s += duration

    def _catch_up(self, timestamp: float) -> None:
        """Real time: integrate the whole periods this SYNC's lateness spans (module doc)."""
        last, self._last_sync_s = self._last_sync_s, timestamp
        if math.isnan(last):
            return
        period = self._get(CYCLE_PERIOD) * 1e-6
        if period <= 0.0:  # 0x1006 = 0: no SYNC period to be late by
            return
        # Exact accounting: SYNCs that come early after a late one (the master's schedule
        # catching up) give back what the late one was ahead of them.
        behind = self._behind_s + (timestamp - last) - period
        if abs(behind) > MAX_CATCH_UP_S:
            _log.warning("node %d: a SYNC %.3f s after the last one: the plant's time "
                         "restarts here", self._node_id, timestamp - last)
            self._behind_s = 0.0
            return
        missed = max(0, int(behind // period))
        self._behind_s = behind - missed * period
        if missed:
            # Still the previous period's setpoint: this SYNC has not ended its period yet.
            self._reading = self._plant.advance(self._force(), missed * period)
            self._time_s += missed * period
            self._caught_up += missed


def build_plant(
    material: str | None, contact_position_m: float, operator: bool, seed: int, *,
    reference: str = "sinusoid", motion_start_s: float = 0.0,
) -> SimulatedDevice:
    """A `SimulatedDevice` on an LM2070 at 5 kHz with the load the options ask for, behind a
    `ScenarioClock` (offset 0: the load runs on plant time). The operator tracks a 1 cm,
    0.5 Hz `reference` (`REFERENCES`) that starts at `motion_start_s` (s)."""
    load: Load
    if operator:
        if reference not in REFERENCES:
            raise ConfigError(f"reference must be one of {', '.join(REFERENCES)}, "
                              f"got {reference!r}")
        motion = (Sinusoid(amplitude=0.01, frequency_hz=0.5) if reference == "sinusoid" else
                  Sinusoid(0.01, 0.5, offset=0.01, phase=-0.5 * math.pi))
        load = ImpedanceOperator(Delayed(motion, motion_start_s))
    elif material is not None:
        load = build_material(material, contact_position_m)
    else:
        load = FreeSpace()
    motor = LinearMotor(rng=np.random.default_rng(seed))
    return SimulatedDevice(motor, ScenarioClock(load))


def _run_ros_node(args: argparse.Namespace, bus: BusConfig, argv: Sequence[str]) -> int:
    """The drive as ROS node: `epoch` parameter, ground-truth WrenchStamped per SYNC."""
    # rclpy only when asked for: the drive itself stays ROS-free.
    from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415
    from rclpy.context import Context  # noqa: PLC0415
    from rclpy.node import Node  # noqa: PLC0415
    from teleop_core.parameters import Param, Value  # noqa: PLC0415
    from teleop_core.wire import encode_wrench  # noqa: PLC0415
    from teleop_runtime.contract import EVENT_QOS  # noqa: PLC0415
    from teleop_runtime.outlet import EvaluationOutlet  # noqa: PLC0415
    from teleop_runtime.parameters import Parameters  # noqa: PLC0415
    from teleop_runtime.session import Component, Session, run  # noqa: PLC0415

    from teleop_core import topics  # noqa: PLC0415

    program = "teleop_emulated_drive"

    class DriveNode(Node):
        """The ROS side of one emulated drive: scenario clock and ground truth."""

        def __init__(self, context: Context) -> None:
            super().__init__(program, context=context)
            self.plant = plant = build_plant(
                args.material, args.contact_position, args.operator, args.seed,
                reference=args.reference, motion_start_s=args.motion_start)
            assert isinstance(plant.load, ScenarioClock)
            self.clock = plant.load
            self.params = Parameters(self, [Param(
                "epoch", 0.0, "ROS time (s) of scenario time 0; 0: the drive's first SYNC",
                0.0)], apply=self._apply)
            self.epoch = self.params.get_float("epoch")
            self.first = math.nan
            self.joint = "master" if args.operator else "slave"
            self.topic = topics.MASTER_SIM_OPERATOR_FORCE if args.operator else (
                topics.SLAVE_SIM_ENVIRONMENT_FORCE)
            self.truth = EvaluationOutlet(self, WrenchStamped, self.topic, EVENT_QOS)
            self.drive = EmulatedDrive.on_bus(plant, bus, node_id=args.node_id,
                                              on_sync=self.on_sync, real_time=not args.stepped)

        def _apply(self, changed: Mapping[str, Value]) -> None:
            if "epoch" in changed:
                self.epoch = self.params.get_float("epoch")

        def on_sync(self, stamp: float) -> None:
            """Scenario time for the coming period; the true force (N) at this SYNC."""
            plant_time = self.plant.motor.time_s
            if math.isnan(self.first):
                self.first = stamp - plant_time
            base = self.epoch if self.epoch > 0.0 else self.first
            self.clock.offset = stamp - base - plant_time
            if self.truth.wanted:
                self.truth.publish(encode_wrench(stamp, self.plant.external_force_n,
                                                 self.joint))

        def destroy_node(self) -> None:
            """Leave the bus, then go."""
            self.drive.close()
            print(f"{program}: {self.drive.summary()}", flush=True)
            super().destroy_node()  # type: ignore[no-untyped-call]

    def build(session: Session) -> list[Component]:
        node = DriveNode(session.context)
        print(f"{program}: node {node.drive.node_id} on {bus}, ground truth on {node.topic}",
              flush=True)
        return [(node, None)]

    return run(program, build, argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script `teleop_emulated_drive`: one emulated drive on a bus until SIGINT/SIGTERM."""
    parser = argparse.ArgumentParser(
        prog="teleop_emulated_drive",
        description="Emulated CiA 402 CST drive (LM2070 simulator) as a CANopen node.",
    )
    parser.add_argument("--node-id", type=int, default=1, help="CANopen node id (1..127)")
    parser.add_argument("--interface", default="udp_loopback", choices=INTERFACES,
                        help="python-can interface")
    parser.add_argument(
        "--channel", default=DEFAULT_UDP_GROUP,
        help="bus channel (udp_loopback, udp_multicast: multicast group address)",
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_UDP_PORT,
        help="UDP port of a udp_loopback / udp_multicast bus: one port per bus",
    )
    parser.add_argument("--bitrate", type=int, default=1_000_000)
    load = parser.add_mutually_exclusive_group()
    load.add_argument("--material", help="slave site: environment preset of teleop_sim")
    load.add_argument(
        "--operator", action="store_true",
        help="master site: an impedance operator tracking a 1 cm, 0.5 Hz reference",
    )
    parser.add_argument("--reference", choices=REFERENCES, default="sinusoid",
                        help="operator reference: A sin(2πft), or A(1 − cos 2πft) from rest")
    parser.add_argument("--motion-start", type=float, default=0.0,
                        help="scenario time the operator starts to move (s)")
    parser.add_argument(
        "--contact-position", type=float, default=0.01, help="environment surface (m)"
    )
    parser.add_argument("--seed", type=int, default=0, help="simulator noise seed")
    parser.add_argument(
        "--stepped", action="store_true",
        help="advance the plant by one SYNC period per SYNC whenever it comes (default: in "
             "real time, a late SYNC first integrates the periods it missed)",
    )
    full = list(sys.argv[1:] if argv is None else argv)
    ros = "--ros-args" in full
    args = parser.parse_args(full[:full.index("--ros-args")] if ros else full)
    if ros:
        try:
            bus = BusConfig(args.interface, args.channel, args.bitrate, args.port)
        except TeleopError as exc:
            print(f"teleop_emulated_drive: {exc}", file=sys.stderr)
            return 2
        return _run_ros_node(args, bus, [sys.argv[0], *full])
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        bus = BusConfig(args.interface, args.channel, args.bitrate, args.port)
        plant = build_plant(args.material, args.contact_position, args.operator, args.seed,
                            reference=args.reference, motion_start_s=args.motion_start)
        drive = EmulatedDrive.on_bus(plant, bus, node_id=args.node_id,
                                     real_time=not args.stepped)
    except TeleopError as exc:
        print(f"teleop_emulated_drive: {exc}", file=sys.stderr)
        return 2
    with drive:
        print(
            f"teleop_emulated_drive: node {drive.node_id} on {bus}",
            flush=True,
        )
        while not stop.wait(0.2):
            pass
    print(f"teleop_emulated_drive: {drive.summary()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

