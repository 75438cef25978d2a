"""EMCY decoding and the fault codes the client reports in ``Measurement.drive_fault``.

Codes below 0x10000 are CANopen/Maxon EMCY error codes as sent by the drive; codes
from 0x10000 are raised by the client itself (link supervision).
"""

from firmware.compat import const

# EMCY error codes of the EPOS2 (maxon's EPOS2 firmware specification, error code
# list; the EPOS family's table as quoted by public drivers, e.g. libEPOS's
# epos_error_table, and REFERENCE.md). 0x8100 is CiA 301's generic "communication"
# class, which the EPOS2 does not send: its CAN errors are the 0x81xx codes below.
NO_ERROR = const(0x0000)
GENERIC = const(0x1000)
OVERCURRENT = const(0x2310)
OVERVOLTAGE = const(0x3210)
UNDERVOLTAGE = const(0x3220)
OVERTEMPERATURE = const(0x4210)
SUPPLY_5V_LOW = const(0x5113)
SUPPLY_OUTPUT_STAGE_LOW = const(0x5114)
INTERNAL_SOFTWARE = const(0x6100)
SOFTWARE_PARAMETER = const(0x6320)
POSITION_SENSOR = const(0x7320)
CAN_OVERRUN_LOST = const(0x8110)
CAN_OVERRUN = const(0x8111)
CAN_PASSIVE = const(0x8120)
HEARTBEAT_ERROR = const(0x8130)  # heartbeat / life guard: what a lost master heartbeat raises
CAN_COB_ID_COLLISION = const(0x8150)
CAN_BUS_OFF = const(0x81FD)
CAN_RX_QUEUE_OVERRUN = const(0x81FE)
CAN_TX_QUEUE_OVERRUN = const(0x81FF)
CAN_PDO_LENGTH = const(0x8210)
FOLLOWING_ERROR = const(0x8611)
HALL_SENSOR = const(0xFF01)
INDEX_PROCESSING = const(0xFF02)
ENCODER_RESOLUTION = const(0xFF03)
HALL_SENSOR_NOT_FOUND = const(0xFF04)
NEGATIVE_LIMIT_SWITCH = const(0xFF06)
POSITIVE_LIMIT_SWITCH = const(0xFF07)
HALL_ANGLE_DETECTION = const(0xFF08)
SOFTWARE_POSITION_LIMIT = const(0xFF09)
POSITION_SENSOR_BREACH = const(0xFF0A)
SYSTEM_OVERLOADED = const(0xFF0B)

# Client-side faults.
DRIVE_SILENT = const(0x10001)  # heartbeat (or TPDO) missing for longer than the bound
DRIVE_REBOOTED = const(0x10002)  # boot-up message while running
DRIVE_FAULT_STATE = const(0x10003)  # statusword in FAULT without an EMCY seen
CAN_LINK = const(0x10004)  # the CAN port reported the link gone
DRIVE_NOT_OPERATIONAL = const(0x10005)  # heartbeat reports an NMT state other than operational
DRIVE_DISABLED = const(0x10006)  # statusword left Operation Enabled while running

_TABLE = (
    (NO_ERROR, "NO_ERROR"),
    (GENERIC, "GENERIC_ERROR"),
    (OVERCURRENT, "OVERCURRENT"),
    (OVERVOLTAGE, "OVERVOLTAGE"),
    (UNDERVOLTAGE, "UNDERVOLTAGE"),
    (OVERTEMPERATURE, "OVERTEMPERATURE"),
    (SUPPLY_5V_LOW, "SUPPLY_5V_LOW"),
    (SUPPLY_OUTPUT_STAGE_LOW, "SUPPLY_OUTPUT_STAGE_LOW"),
    (INTERNAL_SOFTWARE, "INTERNAL_SOFTWARE_ERROR"),
    (SOFTWARE_PARAMETER, "SOFTWARE_PARAMETER_ERROR"),
    (POSITION_SENSOR, "POSITION_SENSOR_ERROR"),
    (CAN_OVERRUN_LOST, "CAN_OVERRUN_OBJECTS_LOST"),
    (CAN_OVERRUN, "CAN_OVERRUN"),
    (CAN_PASSIVE, "CAN_PASSIVE"),
    (HEARTBEAT_ERROR, "HEARTBEAT_ERROR"),
    (CAN_COB_ID_COLLISION, "CAN_COB_ID_COLLISION"),
    (CAN_BUS_OFF, "CAN_BUS_OFF"),
    (CAN_RX_QUEUE_OVERRUN, "CAN_RX_QUEUE_OVERRUN"),
    (CAN_TX_QUEUE_OVERRUN, "CAN_TX_QUEUE_OVERRUN"),
    (CAN_PDO_LENGTH, "CAN_PDO_LENGTH_ERROR"),
    (FOLLOWING_ERROR, "FOLLOWING_ERROR"),
    (HALL_SENSOR, "HALL_SENSOR_ERROR"),
    (INDEX_PROCESSING, "INDEX_PROCESSING_ERROR"),
    (ENCODER_RESOLUTION, "ENCODER_RESOLUTION_ERROR"),
    (HALL_SENSOR_NOT_FOUND, "HALL_SENSOR_NOT_FOUND"),
    (NEGATIVE_LIMIT_SWITCH, "NEGATIVE_LIMIT_SWITCH"),
    (POSITIVE_LIMIT_SWITCH, "POSITIVE_LIMIT_SWITCH"),
    (HALL_ANGLE_DETECTION, "HALL_ANGLE_DETECTION_ERROR"),
    (SOFTWARE_POSITION_LIMIT, "SOFTWARE_POSITION_LIMIT"),
    (POSITION_SENSOR_BREACH, "POSITION_SENSOR_BREACH"),
    (SYSTEM_OVERLOADED, "SYSTEM_OVERLOADED"),
    (DRIVE_SILENT, "DRIVE_SILENT"),
    (DRIVE_REBOOTED, "DRIVE_REBOOTED"),
    (DRIVE_FAULT_STATE, "DRIVE_FAULT_STATE"),
    (CAN_LINK, "CAN_LINK"),
    (DRIVE_NOT_OPERATIONAL, "DRIVE_NOT_OPERATIONAL"),
    (DRIVE_DISABLED, "DRIVE_DISABLED"),
)


def decode(data, dlc):
    """EMCY error code (UINT16) of a frame, or -1 when the frame is too short.

    An EMCY frame is [code lo, code hi, error register, 5 manufacturer bytes].
    """
    if dlc < 2:
        return -1
    return data[0] | (data[1] << 8)


def fault_name(code):
    """Readable name of an EMCY or client fault code (for logs, never per tick)."""
    for value, name in _TABLE:
        if value == code:
            return name
    if 0xFF00 <= code <= 0xFFFF:
        return "MAXON_0x%04X" % code
    if 0x8000 <= code <= 0x8FFF:
        return "COMMUNICATION_0x%04X" % code
    return "FAULT_0x%X" % code
