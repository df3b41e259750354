"""CiA 402 (drives and motion control) definitions shared by the client and the emulated drive.

Object indices, the power state machine of the drive (states, statusword encoding, controlword
commands and the device-side transitions 2–16 of CiA 402's state diagram), the identity object
and the EMCY codes this project uses. The state names are canopen's `State402` names.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from importlib.resources import files

from canopen.objectdictionary import ODVariable
from canopen.pdo import PdoBase, PdoMap, PdoVariable
from canopen.profiles.p402 import State402

from teleop_hardware.errors import DriveError

EDS_PATH = str(files("teleop_hardware").joinpath("data", "cia402_cst.eds"))
"""The bundled object dictionary (EDS) of the emulated drive."""

# Communication profile (CiA 301)
ERROR_REGISTER = 0x1001
SYNC_COB_ID = 0x1005
SYNC_ID = 0x80
"""CAN id of SYNC (0x1005's default; neither side supports changing it)."""
CYCLE_PERIOD = 0x1006
"""Communication cycle period = SYNC period (µs)."""
HEARTBEAT_TIME = 0x1017
"""Producer heartbeat time (ms)."""
IDENTITY = 0x1018
# Drive profile (CiA 402)
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
MOTOR_RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
SUPPORTED_DRIVE_MODES = 0x6502

CYCLIC_SYNCHRONOUS_TORQUE = 10
"""Mode of operation 10 (CST)."""
CST_SUPPORTED = 0x0200
"""Bit of 0x6502 that advertises CST."""

CW_DISABLE_VOLTAGE = State402.CW_DISABLE_VOLTAGE
CW_QUICK_STOP = State402.CW_QUICK_STOP
CW_SHUTDOWN = State402.CW_SHUTDOWN
CW_SWITCH_ON = State402.CW_SWITCH_ON
CW_ENABLE_OPERATION = State402.CW_OPERATION_ENABLED
CW_FAULT_RESET = 0x0080

SW_VOLTAGE_ENABLED = 0x0010
SW_REMOTE = 0x0200
SW_INTERNAL_LIMIT = 0x0800


class DriveState(StrEnum):
    """States of the CiA 402 power state machine (canopen's names)."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


_STATUSWORD: dict[DriveState, int] = {
    DriveState.NOT_READY_TO_SWITCH_ON: 0x0000,
    DriveState.SWITCH_ON_DISABLED: 0x0040,
    DriveState.READY_TO_SWITCH_ON: 0x0021,
    DriveState.SWITCHED_ON: 0x0023 | SW_VOLTAGE_ENABLED,
    DriveState.OPERATION_ENABLED: 0x0027 | SW_VOLTAGE_ENABLED,
    DriveState.QUICK_STOP_ACTIVE: 0x0007 | SW_VOLTAGE_ENABLED,
    DriveState.FAULT_REACTION_ACTIVE: 0x000F | SW_VOLTAGE_ENABLED,
    DriveState.FAULT: 0x0008,
}

SAFE_STATES = frozenset(
    {
        DriveState.SWITCH_ON_DISABLED,
        DriveState.READY_TO_SWITCH_ON,
        DriveState.SWITCHED_ON,
        DriveState.QUICK_STOP_ACTIVE,
        DriveState.FAULT,
    }
)
"""States in which the drive applies no torque (QUICK STOP ACTIVE: torque ramped to zero)."""


def statusword(state: DriveState) -> int:
    """Statusword 0x6041 of `state` (with the 'remote' bit 9 set)."""
    return _STATUSWORD[state] | SW_REMOTE


def decode_statusword(word: int) -> DriveState | None:
    """State encoded by statusword `word` (CiA 402 masks), None when no state matches."""
    for name, (mask, bits) in State402.SW_MASK.items():
        if word & mask == bits:
            return DriveState(name)
    return None


def transition(state: DriveState, controlword: int, previous_controlword: int) -> DriveState:
    """Device side of the CiA 402 state diagram: the state after receiving `controlword`.

    Bits: 0 switch on, 1 enable voltage, 2 quick stop (active low), 3 enable operation,
    7 fault reset (acts on its rising edge, transition 15). NOT READY TO SWITCH ON and
    FAULT REACTION ACTIVE leave by themselves (transitions 1 and 14), not by command.
    """
    if state is DriveState.FAULT:
        rising = controlword & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET
        return DriveState.SWITCH_ON_DISABLED if rising else state
    if state in (DriveState.NOT_READY_TO_SWITCH_ON, DriveState.FAULT_REACTION_ACTIVE):
        return state
    if not controlword & 0x02:  # disable voltage: 7, 9, 10, 12
        return DriveState.SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop: 11 from OPERATION ENABLED, else 7, 10
        if state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
            return DriveState.QUICK_STOP_ACTIVE
        return DriveState.SWITCH_ON_DISABLED
    if state is DriveState.QUICK_STOP_ACTIVE:  # only enable operation leaves it (16)
        return DriveState.OPERATION_ENABLED if controlword & 0x0F == 0x0F else state
    if not controlword & 0x01:  # shutdown: 2, 6, 8
        return DriveState.READY_TO_SWITCH_ON
    if state is DriveState.SWITCH_ON_DISABLED:  # switch on needs READY TO SWITCH ON first
        return state
    if not controlword & 0x08:  # switch on / disable operation: 3, 5
        return DriveState.SWITCHED_ON
    return DriveState.OPERATION_ENABLED  # enable operation: 4 (3 + 4 from READY TO SWITCH ON)


def pdo_maps(pdos: PdoBase) -> list[PdoMap]:
    """The PDO maps of a node's RPDO or TPDO set, in PDO number order."""
    maps = pdos.map
    return [] if maps is None else [maps[n] for n in sorted(maps)]


def pdo_variable_struct(var: PdoVariable) -> struct.Struct:
    """The struct of one PDO variable (DriveError unless whole bytes at a byte boundary)."""
    data_type = var.od.data_type
    packer = None if data_type is None else ODVariable.STRUCT_TYPES.get(data_type)
    if packer is None or var.offset is None or var.offset % 8 or var.length != 8 * packer.size:
        raise DriveError(f"PDO variable 0x{var.index:04X} is not byte-aligned")
    return packer


def pdo_layout(pdo: PdoMap) -> struct.Struct:
    """The struct of a PDO's data: its byte-aligned variables back to back. The cyclic paths
    pack and unpack PDOs with it instead of canopen's per-variable accessors (bit arithmetic
    and a debug-log formatting per access)."""
    return struct.Struct("<" + "".join(
        pdo_variable_struct(var).format.lstrip("<") for var in pdo.map))


class DriveFault(IntEnum):
    """EMCY error codes (CiA 402) that the emulated drive can be made to raise."""

    OVERCURRENT = 0x2310
    FOLLOWING_ERROR = 0x8611

    @property
    def error_register(self) -> int:
        """Error register 0x1001 bits: generic (bit 0) plus current (bit 1) or profile (bit 5)."""
        return 0x03 if self is DriveFault.OVERCURRENT else 0x21


@dataclass(frozen=True, slots=True)
class Identity:
    """Identity object 0x1018 (vendor-ID, product code, revision, serial number)."""

    vendor_id: int
    product_code: int
    revision: int = 0
    serial: int = 0


EMULATED_IDENTITY = Identity(
    vendor_id=0x00000000, product_code=0x0402000A, revision=0x00010000, serial=1
)
"""Identity of the emulated drive, as in the bundled EDS."""
