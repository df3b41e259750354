"""CANopen master for one CiA 402 drive in cyclic synchronous torque (CST, mode 10).

`DriveClient` owns the bus connection and a cycle thread. Life cycle (each step blocking,
raising `DriveError` on a bus failure and `ConfigError` on a drive that does not fit):

- `connect`: open the python-can bus, NMT PRE-OPERATIONAL, read and check identity 0x1018
  (asking again for up to `connect_timeout_s` while the drive does not answer);
- `configure`: by SDO — check CST support 0x6502, mode 10 (0x6060, confirmed in 0x6061),
  max torque 0x6072 = force limit, check rated torque 0x6076 against the scaling, SYNC period
  0x1006, heartbeat producer 0x1017, PDO mapping RPDO1 = controlword + target torque,
  TPDO1 = statusword + torque actual, TPDO2 = position + velocity actual, all synchronous
  (transmission type 1); then canopen's `BaseNode402` takes over the state machine;
- `enable`: NMT OPERATIONAL, start the cycle, walk the state machine to OPERATION ENABLED
  (a FAULT is reset on the way: controlword bit 7 edge), arm the safety supervisor;
- `disable`: quick stop, then SWITCH ON DISABLED, stop the cycle, NMT PRE-OPERATIONAL;
  a drive in FAULT is left in FAULT (no torque);
- `disconnect`: stop everything and close the bus.

Each cycle k (period T = 1/rate) the thread asks `SafetySupervisor.output` for the force,
writes it as target torque (per mille of rated) with the controlword into RPDO1, sends RPDO1
and then SYNC at t_k. The drive latches its actual values at the SYNC and answers with TPDO1
and TPDO2; when TPDO2 arrives, `on_sample` gets JointSample(t_k, q, q̇, F_actual) (a late
TPDO2 is matched to its SYNC in order, so stamps stay unique and increasing). A trip of
the supervisor (watchdog, heartbeat loss, e-stop, bus error) writes quick stop into the
controlword; an EMCY or a FAULT statusword trips it too and writes disable voltage.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType

import can
import canopen
from canopen import SdoAbortedError, SdoCommunicationError
from canopen.emcy import EmcyError
from canopen.nmt import NmtError
from canopen.pdo import PdoMap, PdoVariable
from canopen.profiles.p402 import BaseNode402
from teleop_core.errors import ConfigError
from teleop_core.samples import JointSample

from teleop_hardware.bus import BusConfig, open_network, send_frames
from teleop_hardware.errors import DriveError
from teleop_hardware.profile import (
    CONTROLWORD,
    CST_SUPPORTED,
    CW_DISABLE_VOLTAGE,
    CW_QUICK_STOP,
    CYCLE_PERIOD,
    CYCLIC_SYNCHRONOUS_TORQUE,
    EDS_PATH,
    EMULATED_IDENTITY,
    HEARTBEAT_TIME,
    IDENTITY,
    MAX_TORQUE,
    MODES_OF_OPERATION,
    MODES_OF_OPERATION_DISPLAY,
    MOTOR_RATED_TORQUE,
    POSITION_ACTUAL,
    STATUSWORD,
    SUPPORTED_DRIVE_MODES,
    SYNC_ID,
    TARGET_TORQUE,
    TORQUE_ACTUAL,
    VELOCITY_ACTUAL,
    DriveState,
    Identity,
    decode_statusword,
    pdo_layout,
    pdo_maps,
    pdo_variable_struct,
)
from teleop_hardware.safety import SafetyLimits, SafetySupervisor, Trip
from teleop_hardware.scaling import DriveScaling

NMT_OPERATIONAL = 5
RESYNC_AFTER = 50
"""Answers in a row that leave a SYNC outstanding before the oldest is taken as unanswered."""
_BUS_ERRORS = (can.CanError, OSError, SdoCommunicationError, SdoAbortedError, NmtError)


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


@dataclass(frozen=True, slots=True)
class DriveConfig:
    """The drive on the bus and how to run it."""

    node_id: int = 1
    """CANopen node id (1..127)."""
    identity: Identity = EMULATED_IDENTITY
    """Expected vendor-ID and product code (revision and serial are not checked)."""
    rate_hz: float = 1000.0
    """Cycle (SYNC) rate (Hz); 0x1006 gets the period rounded to µs."""
    heartbeat_timeout_s: float = 0.3
    """Heartbeat consumer time (s); the drive produces every third of it (0x1017)."""
    scaling: DriveScaling = field(default_factory=DriveScaling)
    """Conversion between drive units and SI."""
    eds_path: str = EDS_PATH
    """Object dictionary of the drive (its vendor's EDS for a real drive)."""
    connect_timeout_s: float = 0.0
    """How long `connect` keeps asking a drive that does not answer (SDO timeout) before it
    gives up (s): a drive that boots after its master, e.g. when both are started together.
    0: one attempt."""

    def __post_init__(self) -> None:
        _require(1 <= self.node_id <= 127, f"node_id {self.node_id} is not in 1..127")
        _require(
            math.isfinite(self.connect_timeout_s) and 0.0 <= self.connect_timeout_s <= 600.0,
            f"connect timeout {self.connect_timeout_s!r} s is not in [0, 600] s",
        )
        _require(
            math.isfinite(self.rate_hz) and 10.0 <= self.rate_hz <= 10_000.0,
            f"rate_hz {self.rate_hz!r} is not in [10, 10000] Hz",
        )
        _require(
            math.isfinite(self.heartbeat_timeout_s) and 0.003 <= self.heartbeat_timeout_s <= 60.0,
            f"heartbeat timeout {self.heartbeat_timeout_s!r} s is not in [0.003, 60] s",
        )

    @property
    def period_us(self) -> int:
        """SYNC period (µs) for 0x1006."""
        return round(1e6 / self.rate_hz)

    @property
    def heartbeat_producer_ms(self) -> int:
        """Producer heartbeat time (ms) for 0x1017: a third of the consumer timeout."""
        return max(1, math.floor(self.heartbeat_timeout_s * 1000.0 / 3.0))


@dataclass(frozen=True, slots=True)
class CycleStats:
    """Counters of the cycle thread."""

    cycles: int
    """SYNCs sent."""
    overruns: int
    """Cycles started more than one period late (the schedule then restarts from now)."""
    samples: int
    """Complete samples received (TPDO2)."""
    dropped_commands: int
    """Non-finite force commands dropped."""
    unanswered: int
    """SYNCs taken as unanswered (a TPDO2 lost on the way)."""


class _Process:
    """The cyclic exchange set up by `configure`: PDO maps and the structs of their data.

    The hot path packs and unpacks the PDO data with these structs (`profile.pdo_layout`).
    """

    __slots__ = ("controlword", "motion", "motion_cob_id", "rpdo", "rpdo_cob_id", "status",
                 "torque", "torque_offset")

    def __init__(self, rpdo: PdoMap, tpdo1: PdoMap, tpdo2: PdoMap) -> None:
        if rpdo.cob_id is None or tpdo2.cob_id is None:
            raise DriveError("a PDO of the CST layout has no COB-ID")
        self.rpdo = rpdo
        self.rpdo_cob_id: int = rpdo.cob_id
        self.motion_cob_id: int = tpdo2.cob_id
        self.controlword: PdoVariable = rpdo.map[0]
        target = rpdo.map[1]
        self.torque = pdo_variable_struct(target)
        self.torque_offset = (target.offset or 0) // 8
        self.status = pdo_layout(tpdo1)
        """statusword, torque actual"""
        self.motion = pdo_layout(tpdo2)
        """position actual, velocity actual"""


class DriveClient:
    """CANopen master of one CST drive (see module docstring); a context manager.

    `stamp_clock` gives the sample stamps (s; the node's clock), `monotonic` the scheduling
    and supervision time (s). `on_sample` and `on_event` run in the bus receive thread.
    """

    def __init__(
        self,
        bus: BusConfig,
        config: DriveConfig,
        limits: SafetyLimits,
        *,
        on_sample: Callable[[JointSample], None] | None = None,
        on_event: Callable[[str], None] | None = None,
        stamp_clock: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        """Check that the scaling's force limit covers the supervisor's; connect nothing yet."""
        _require(
            limits.force_limit_n <= config.scaling.force_limit_n,
            f"force_limit_n {limits.force_limit_n} N exceeds the drive scaling's "
            f"{config.scaling.force_limit_n} N",
        )
        self._bus = bus
        self._config = config
        self._supervisor = SafetySupervisor(limits)
        self._on_sample = on_sample
        self._on_event = on_event
        self._stamp_clock = stamp_clock
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._network: canopen.Network | None = None
        self._node: BaseNode402 | None = None
        self._process: _Process | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._first_sample = threading.Event()
        self._reacted: Trip | None = None
        self._statusword = 0
        self._torque_actual_n = 0.0
        self._position = math.nan
        self._outstanding: deque[tuple[float, float]] = deque(maxlen=64)
        self._leftover = 0
        self._unanswered = 0
        self._latency = math.nan
        self._enabled = False
        self._cycles = 0
        self._overruns = 0
        self._samples = 0

    # -- inspection -----------------------------------------------------------------------

    @property
    def config(self) -> DriveConfig:
        """The drive configuration."""
        return self._config

    @property
    def connected(self) -> bool:
        """True between `connect` and `disconnect`."""
        return self._network is not None

    @property
    def cycling(self) -> bool:
        """True while the cycle thread runs."""
        return self._thread is not None

    @property
    def state(self) -> DriveState | None:
        """Drive state from the latest statusword (None before one arrived or if unknown)."""
        return decode_statusword(self._statusword) if self._samples else None

    @property
    def trip_reason(self) -> Trip | None:
        """The supervisor's latched trip (`Trip.STOPPED` while not enabled)."""
        return self._supervisor.trip_reason

    @property
    def latency_s(self) -> float:
        """SYNC sent to TPDO2 received for the latest sample (s)."""
        return self._latency

    @property
    def stats(self) -> CycleStats:
        """Counters of the cycle thread."""
        return CycleStats(
            self._cycles, self._overruns, self._samples, self._supervisor.dropped,
            self._unanswered,
        )

    def _require_node(self) -> BaseNode402:
        if self._node is None:
            raise DriveError("the drive client is not connected")
        return self._node

    def _event(self, text: str) -> None:
        if self._on_event is not None:
            self._on_event(text)

    # -- lifecycle ------------------------------------------------------------------------

    def connect(self) -> Identity:
        """Open the bus, put the drive in NMT PRE-OPERATIONAL, read and check its identity."""
        if self._network is not None:
            return self.identity()
        cfg = self._config
        network = open_network(self._bus)
        od = canopen.import_od(cfg.eds_path, cfg.node_id)
        node = BaseNode402(cfg.node_id, od)  # type: ignore[no-untyped-call]
        # canopen's state-change timeouts (0.4-0.8 s) are tight for a loaded host or a slow
        # bus; a drive that really does not follow still fails, only later.
        node.TIMEOUT_SWITCH_STATE_FINAL = 3.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = 1.5
        node.TIMEOUT_RESET_FAULT = 1.5
        network.add_node(node)
        node.nmt.add_heartbeat_callback(self._on_heartbeat)
        node.emcy.add_callback(self._on_emcy)
        self._network, self._node = network, node
        try:
            identity = self._first_contact()
        except DriveError:
            self.disconnect()
            raise
        want = cfg.identity
        if (identity.vendor_id, identity.product_code) != (want.vendor_id, want.product_code):
            self.disconnect()
            raise ConfigError(
                f"node {cfg.node_id} is vendor 0x{identity.vendor_id:08X} product "
                f"0x{identity.product_code:08X}, expected vendor 0x{want.vendor_id:08X} "
                f"product 0x{want.product_code:08X}"
            )
        return identity

    def _first_contact(self) -> Identity:
        """NMT PRE-OPERATIONAL and the identity, asked again while nobody answers (SDO timeout)
        until `connect_timeout_s` has passed."""
        node = self._require_node()
        timeout = self._config.connect_timeout_s
        deadline = time.monotonic() + timeout
        while True:
            node.nmt.state = "PRE-OPERATIONAL"  # lost if the drive is not up yet: sent again
            try:
                return self.identity()
            except DriveError as exc:
                silent = isinstance(exc.__cause__, SdoCommunicationError)
                if not silent or timeout <= 0.0:
                    raise
                if time.monotonic() >= deadline:
                    raise DriveError(f"{exc} (asked for {timeout:g} s)") from exc.__cause__

    def identity(self) -> Identity:
        """Identity object 0x1018 read by SDO."""
        node = self._require_node()
        nid = self._config.node_id
        try:
            record = node.sdo[IDENTITY]
            values = [int(record[sub].raw) for sub in (1, 2, 3, 4)]
        except SdoCommunicationError as exc:  # typically the SDO timeout: nobody answered
            raise DriveError(
                f"node {nid}: no identity: SDO read of 0x1018 on {self._bus} failed ({exc}); "
                f"is a drive with node id {nid} on this bus, powered, at this bitrate?"
            ) from exc
        except _BUS_ERRORS as exc:
            raise DriveError(f"node {nid}: no identity: {exc}") from exc
        return Identity(*values)

    def configure(self) -> None:
        """SDO configuration (see module docstring); the drive must be in PRE-OPERATIONAL."""
        node = self._require_node()
        cfg = self._config
        scaling = cfg.scaling
        nid = cfg.node_id
        try:
            sdo = node.sdo
            modes = int(sdo[SUPPORTED_DRIVE_MODES].raw)
            _require(bool(modes & CST_SUPPORTED), f"node {nid} does not support CST (0x6502)")
            rated = int(sdo[MOTOR_RATED_TORQUE].raw)
            _require(
                abs(rated - scaling.rated_torque_mn) <= max(1, scaling.rated_torque_mn // 1000),
                f"node {nid} rated torque 0x6076 is {rated} mN but rated_force_n is "
                f"{scaling.rated_force_n} N",
            )
            sdo[CONTROLWORD].raw = CW_DISABLE_VOLTAGE
            sdo[MODES_OF_OPERATION].raw = CYCLIC_SYNCHRONOUS_TORQUE
            mode = int(sdo[MODES_OF_OPERATION_DISPLAY].raw)
            _require(mode == CYCLIC_SYNCHRONOUS_TORQUE, f"node {nid} stays in mode {mode}")
            sdo[TARGET_TORQUE].raw = 0
            sdo[MAX_TORQUE].raw = scaling.max_torque_permille
            sdo[CYCLE_PERIOD].raw = cfg.period_us
            sdo[HEARTBEAT_TIME].raw = cfg.heartbeat_producer_ms
            self._process = self._map_pdos(node)
        except _BUS_ERRORS as exc:
            raise DriveError(f"node {nid}: configuration failed: {exc}") from exc

    def _map_pdos(self, node: BaseNode402) -> _Process:
        """Write the CST process-data layout; disable every other PDO of the drive."""
        network = node.network
        nid = self._config.node_id
        layout: dict[PdoMap, tuple[int, tuple[int, ...]]] = {
            node.rpdo[1]: (0x200, (CONTROLWORD, TARGET_TORQUE)),
            node.tpdo[1]: (0x180, (STATUSWORD, TORQUE_ACTUAL)),
            node.tpdo[2]: (0x280, (POSITION_ACTUAL, VELOCITY_ACTUAL)),
        }
        for pdo in [*pdo_maps(node.rpdo), *pdo_maps(node.tpdo)]:
            pdo.clear()
            base, objects = layout.get(pdo, (0, ()))
            for index in objects:
                pdo.add_variable(index)
            pdo.cob_id = base + nid if objects else pdo.predefined_cob_id
            pdo.trans_type = 1
            pdo.enabled = bool(objects)
        node.rpdo.save()  # type: ignore[no-untyped-call]
        node.tpdo.save()  # type: ignore[no-untyped-call]
        node.setup_pdos(upload=False)  # type: ignore[no-untyped-call]
        # Not our own RPDOs (udp_multicast echoes them), and TPDO2 straight to `_on_motion`.
        # TPDO1 stays with canopen's PdoMap, whose reception BaseNode402's state changes wait
        # for; BaseNode402 decodes every variable of its TPDOs into `tpdo_values` on each
        # reception, and of those only uses the statusword, which `_on_status` stores.
        for pdo in [*pdo_maps(node.rpdo), node.tpdo[2]]:
            cob_id = pdo.cob_id
            if cob_id is not None and pdo.on_message in network.subscribers.get(cob_id, []):
                network.unsubscribe(cob_id, pdo.on_message)
        process = _Process(node.rpdo[1], node.tpdo[1], node.tpdo[2])
        status = node.tpdo[1]
        status.callbacks.remove(node.on_TPDOs_update_callback)
        status.add_callback(self._on_status)
        network.subscribe(process.motion_cob_id, self._on_motion)
        return process

    def enable(self, timeout_s: float = 2.0) -> None:
        """NMT OPERATIONAL, start the cycle, reach OPERATION ENABLED, arm the supervisor."""
        node = self._require_node()
        process = self._process
        if process is None:
            raise DriveError("the drive is not configured")
        try:
            node.nmt.state = "OPERATIONAL"
            self._start_cycle(process)
            if not self._first_sample.wait(timeout_s):
                raise DriveError(
                    f"node {self._config.node_id}: no process data within {timeout_s} s"
                )
            node.state = DriveState.OPERATION_ENABLED.value
        except (*_BUS_ERRORS, RuntimeError, ValueError) as exc:
            self._write_controlword(CW_DISABLE_VOLTAGE)
            raise DriveError(f"node {self._config.node_id}: cannot enable: {exc}") from exc
        with self._lock:
            self._supervisor.arm(self._monotonic())
            self._reacted = None
            self._enabled = True

    def disable(self, timeout_s: float = 1.0) -> None:
        """Quick stop, then SWITCH ON DISABLED; stop the cycle; NMT PRE-OPERATIONAL.

        By controlword writes only (canopen's state setter may walk through OPERATION
        ENABLED to reach a state): quick stop until the drive shows QUICK STOP ACTIVE or
        SWITCH ON DISABLED (per its quick stop option code 0x605A), then disable voltage.
        A drive in FAULT stays in FAULT (it applies no torque; `enable` resets it).
        """
        node = self._require_node()
        with self._lock:
            self._supervisor.trip(Trip.STOPPED)
            self._enabled = False
        faulted = (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE)
        try:
            if self._thread is not None and self.state not in faulted:
                if self.state is DriveState.OPERATION_ENABLED:
                    self._write_controlword(CW_QUICK_STOP)
                    self._wait_state(
                        (DriveState.QUICK_STOP_ACTIVE, DriveState.SWITCH_ON_DISABLED, *faulted),
                        timeout_s,
                    )
                self._write_controlword(CW_DISABLE_VOLTAGE)
                self._wait_state((DriveState.SWITCH_ON_DISABLED, *faulted), timeout_s)
            node.nmt.state = "PRE-OPERATIONAL"
        except _BUS_ERRORS as exc:
            raise DriveError(f"node {self._config.node_id}: cannot disable: {exc}") from exc
        finally:
            self._stop_cycle()

    def _wait_state(self, states: tuple[DriveState, ...], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while self.state not in states:
            if time.monotonic() > end:
                raise DriveError(
                    f"node {self._config.node_id} stays in {self.state}, expected one of "
                    f"{', '.join(states)}"
                )
            time.sleep(0.5 / self._config.rate_hz)

    def disconnect(self) -> None:
        """Stop the cycle and close the bus (the drive is left as it is: call `disable` first)."""
        self._stop_cycle()
        network, self._network, self._node, self._process = self._network, None, None, None
        self._enabled = False
        if network is not None:
            network.disconnect()

    def __enter__(self) -> DriveClient:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()

    # -- commands -------------------------------------------------------------------------

    def command(self, force_n: float) -> bool:
        """Force command u (N) for the next cycles; False (dropped, counted) if not finite."""
        with self._lock:
            return self._supervisor.command(force_n, self._monotonic())

    def quick_stop(self, reason: Trip = Trip.ESTOP) -> bool:
        """Latch `reason`: zero torque and quick stop from the next cycle on; True if new."""
        with self._lock:
            return self._supervisor.trip(reason)

    # -- cycle ----------------------------------------------------------------------------

    def _write_controlword(self, word: int) -> None:
        if self._process is not None:
            self._process.controlword.raw = word

    def _start_cycle(self, process: _Process) -> None:
        if self._thread is not None:
            return
        self._first_sample.clear()
        self._position = math.nan
        self._outstanding.clear()
        self._leftover = 0
        self._samples = 0
        self._stop.clear()
        thread = threading.Thread(
            target=self._run, args=(process,), name=f"cia402-node{self._config.node_id}",
            daemon=True,
        )
        self._thread = thread
        thread.start()

    def _stop_cycle(self) -> None:
        thread, self._thread = self._thread, None
        if thread is not None:
            self._stop.set()
            thread.join()

    def _run(self, process: _Process) -> None:
        """Cycle thread: one RPDO + SYNC every period on an absolute schedule."""
        network = self._require_node().network
        rpdo, cob_id = process.rpdo, process.rpdo_cob_id
        period = 1.0 / self._config.rate_hz
        scaling = self._config.scaling
        clock = self._monotonic
        deadline = clock()
        failed = False
        while not self._stop.is_set():
            delay = deadline - clock()
            if delay > 0.0:
                time.sleep(delay)
            now = clock()
            with self._lock:
                force = self._supervisor.output(now, self._position)
                trip = self._supervisor.trip_reason
                react = trip is not None and trip is not Trip.STOPPED and trip is not self._reacted
                if react:
                    self._reacted = trip
            if react:
                self._write_controlword(
                    CW_DISABLE_VOLTAGE if trip is Trip.FAULT else CW_QUICK_STOP
                )
                self._event(f"safe state: {trip}")
            try:
                data = rpdo.data  # controlword bytes as BaseNode402 / the trip reaction wrote
                process.torque.pack_into(data, process.torque_offset,
                                         scaling.n_to_permille(force))
                with self._lock:  # before the SYNC goes out: its answer finds it
                    self._outstanding.append((self._stamp_clock(), clock()))
                send_frames(network, ((cob_id, bytes(data)), (SYNC_ID, b"")))
                failed = False
            except _BUS_ERRORS as exc:
                if not failed:
                    self._event(f"bus error: {exc}")
                    self.quick_stop(Trip.BUS)
                failed = True
            self._cycles += 1
            deadline += period
            if now - deadline > period:
                self._overruns += 1
                deadline = now + period

    # -- bus callbacks (receive thread) ---------------------------------------------------

    def _on_status(self, pdo: PdoMap) -> None:
        """TPDO1: statusword and torque actual."""
        process, node = self._process, self._node
        if process is None or node is None or len(pdo.data) != process.status.size:
            return
        word, torque = process.status.unpack(pdo.data)
        node.tpdo_values[STATUSWORD] = word
        self._statusword = word
        self._torque_actual_n = self._config.scaling.permille_to_n(torque)
        if decode_statusword(word) in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            self._fault("statusword reports FAULT")

    def _on_motion(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """TPDO2: position and velocity actual; the sample of the SYNC it answers."""
        del can_id, timestamp
        process = self._process
        if process is None or len(data) != process.motion.size:
            return
        counts, units = process.motion.unpack(data)
        scaling = self._config.scaling
        position = scaling.counts_to_m(counts)
        velocity = scaling.velocity_to_m_s(units)
        arrival = self._monotonic()
        with self._lock:
            self._position = position
            answered = self._answered_sync()
        self._samples += 1
        self._first_sample.set()
        if answered is None:
            return
        stamp, sent = answered
        self._latency = arrival - sent
        if self._on_sample is not None:
            self._on_sample(JointSample(stamp, position, velocity, self._torque_actual_n))

    def _answered_sync(self) -> tuple[float, float] | None:
        """(stamp, send time) of the SYNC the arriving TPDO2 answers; call under the lock.

        The drive answers every SYNC in order, so the answer is the oldest outstanding SYNC,
        also when answers arrive late and in bursts. A lost answer (possible on the UDP buses)
        leaves one SYNC outstanding for good: when SYNCs are left over after every one of
        `RESYNC_AFTER` answers in a row, the oldest is dropped as unanswered.
        """
        pending = self._outstanding
        if not pending:
            return None
        answered = pending.popleft()
        self._leftover = self._leftover + 1 if pending else 0
        if self._leftover >= RESYNC_AFTER:
            pending.popleft()
            self._unanswered += 1
            self._leftover = 0
        return answered

    def _fault(self, why: str) -> None:
        with self._lock:
            tripped = self._enabled and self._supervisor.trip(Trip.FAULT)
        if tripped:
            self._event(f"drive fault: {why}")

    def _on_emcy(self, error: EmcyError) -> None:
        if error.code & 0xFF00:
            self._event(f"EMCY {error}")
            self._fault(f"EMCY {error}")
        else:
            self._event("EMCY error reset")

    def _on_heartbeat(self, state: int) -> None:
        with self._lock:
            self._supervisor.heartbeat(self._monotonic())
            lost = self._enabled and state != NMT_OPERATIONAL
            tripped = lost and self._supervisor.trip(Trip.FAULT)
        if tripped:
            self._event(f"drive left NMT OPERATIONAL (heartbeat state {state})")
