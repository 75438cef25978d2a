"""The EPOS2 70/10's own object dictionary, as the drive leaves maxon's factory: the
objects the emulator serves, their types, access, factory values and limits. Data only;
``build_dictionary(node_id)`` turns it into a canopen ObjectDictionary.

Sources (neither is our client's EDS, firmware/epos2/epos2.eds):
* /work/shared/REFERENCE.md, "Added facts (second round)": the EPOS2 70/10 dictionary as
  maxon ships it with EPOS Studio (identity, no 0x1009/0x100A, versions in 0x2003, two
  0x1016 entries, node guarding 0x100C/0x100D = 0, factory PDOs, TPDO COB-IDs with bit
  30 set, 0x6410 factory values and limits, rww access of 0x6040/0x6060/0x2030, 0x6007,
  0x605E, 0x6402, 0x2210:01 = 500, 0x2210:02); "Added facts (third round)": maxon's EPOS2
  70/10 EDS, not the older EPOS's: 0x2210:01 UNSIGNED32 16..2,500,000 (factory 500),
  0x2210:02 UNSIGNED16, factory TPDO1 COB-ID 0x40000180 + node, TPDO2-4 0xC0000280/380/480
  + node (bit 31 set: not valid).
* maxon's EDS of the EPOS 70/10 ("maxon-70_10.eds", FileRevision 16, as published in
  github.com/brtiberio/EPOS_Canopen) for the layout the reference does not spell out:
  the sub-indices of 0x1010 (1), 0x1011 (1, 5), 0x1200, 0x1800:03 inhibit time,
  0x2003:01-04, 0x2210:03-04 (types), 0x6402 type. (Its 0x2210:01, UNSIGNED16 16..7500,
  is the EPOS's, not the EPOS2's: an EPOS2 aborts a 2-byte download of it 0x06070010.)
* CiA 301/402 for 0x6007's option codes (0 no action, 1 fault, 2 disable voltage,
  3 quick stop) and 0x605E's.
Marked (unconfirmed): values no source here gives; plausible, never relied upon.
"""

from __future__ import annotations

import canopen
from canopen.objectdictionary import ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt

NODEID = object()  # a default of "$NODEID + x" is written (NODEID, x)

I8, I16, I32 = dt.INTEGER8, dt.INTEGER16, dt.INTEGER32
U8, U16, U32 = dt.UNSIGNED8, dt.UNSIGNED16, dt.UNSIGNED32
STR = dt.VISIBLE_STRING

VENDOR_ID = 0x000000FB
PRODUCT_CODE = 0x64200000  # EPOS2 70/10
REVISION = 0x21220000
SOFTWARE_VERSION = 0x2122  # 0x2003:01; the revision's high word (unconfirmed)
HARDWARE_VERSION = 0x6420  # 0x2003:02; the product code's high word (unconfirmed)
SERIAL = 0x00001234  # 0x1018:04, one drive's (unconfirmed)
DEVICE_NAME = "EPOS2"  # 0x1008 (unconfirmed)

# 0x6007 abort connection option code (CiA 402): what the drive does when its heartbeat
# consumer (0x1016) or node guarding times out
ABORT_NO_ACTION = 0
ABORT_FAULT = 1
ABORT_DISABLE_VOLTAGE = 2
ABORT_QUICK_STOP = 3
# 0x6402 motor type (maxon): brushed DC, EC sinus commutated, EC block commutated
MOTOR_DC = 1
MOTOR_EC_SINUS = 10
MOTOR_EC_BLOCK = 11
# 0x2210:02 position sensor type (maxon): incremental encoder with index, without, hall only
SENSOR_ENCODER_INDEX = 1
SENSOR_ENCODER_NO_INDEX = 2
SENSOR_HALL = 3


def _pdo_comm(index, name, cob, trans=255, tx=False):
    subs = [(0, "Highest sub-index supported", U8, "ro", 3 if tx else 2, None, None, False),
            (1, "COB-ID", U32, "rw", cob, None, None, False),
            (2, "Transmission type", U8, "rw", trans, None, None, False)]
    if tx:
        subs.append((3, "Inhibit time", U16, "rw", 0, None, None, False))
    return (index, name, subs)


def _pdo_map(index, name, entries):
    subs = [(0, "Number of mapped objects", U8, "rw", len(entries), 0, 8, False)]
    for i in range(8):
        subs.append((i + 1, "Mapped object %d" % (i + 1), U32, "rw",
                     entries[i] if i < len(entries) else 0, None, None, False))
    return (index, name, subs)


def _var(index, name, typ, access, value, lo=None, hi=None, pdo=False):
    return (index, name, [(0, name, typ, access, value, lo, hi, pdo)])


# (index, name, [(sub, name, type, access, factory value, low, high, PDO-mappable)]).
# A single-entry list with sub 0 is a plain variable.
OBJECTS = (
    _var(0x1000, "Device type", U32, "ro", 0x00020192),
    _var(0x1001, "Error register", U8, "ro", 0, pdo=True),
    (0x1003, "Pre-defined error field", [(0, "Number of errors", U8, "rw", 0, None, None, False)]
     + [(i, "Error history %d" % i, U32, "ro", 0, None, None, False) for i in range(1, 6)]),
    _var(0x1005, "COB-ID SYNC", U32, "rw", 0x80),
    _var(0x1008, "Manufacturer device name", STR, "const", DEVICE_NAME),
    _var(0x100C, "Guard time", U16, "rw", 0),
    _var(0x100D, "Life time factor", U8, "rw", 0),
    (0x1010, "Store parameters", [(0, "Highest sub-index supported", U8, "ro", 1, None, None, False),
                                  (1, "Save all parameters", U32, "rw", 1, None, None, False)]),
    (0x1011, "Restore default parameters", [
        (0, "Highest sub-index supported", U8, "ro", 5, None, None, False),
        (1, "Restore all default parameters", U32, "rw", 1, None, None, False),
        (5, "Restore default PDO COB-IDs", U32, "rw", 1, None, None, False)]),
    _var(0x1014, "COB-ID EMCY", U32, "ro", (NODEID, 0x80)),
    (0x1016, "Consumer heartbeat time", [(0, "Number of entries", U8, "ro", 2, None, None, False),
                                         (1, "Consumer heartbeat time 1", U32, "rw", 0, None, None, False),
                                         (2, "Consumer heartbeat time 2", U32, "rw", 0, None, None, False)]),
    _var(0x1017, "Producer heartbeat time", U16, "rw", 0),
    (0x1018, "Identity", [(0, "Number of entries", U8, "ro", 4, None, None, False),
                          (1, "Vendor-ID", U32, "ro", VENDOR_ID, None, None, False),
                          (2, "Product code", U32, "ro", PRODUCT_CODE, None, None, False),
                          (3, "Revision number", U32, "ro", REVISION, None, None, False),
                          (4, "Serial number", U32, "ro", SERIAL, None, None, False)]),
    (0x1200, "SDO server parameter", [(0, "Highest sub-index supported", U8, "ro", 2, None, None, False),
                                      (1, "COB-ID client to server", U32, "ro", (NODEID, 0x600), None, None, False),
                                      (2, "COB-ID server to client", U32, "ro", (NODEID, 0x580), None, None, False)]),
    _pdo_comm(0x1400, "Receive PDO 1 parameter", (NODEID, 0x200)),
    _pdo_comm(0x1401, "Receive PDO 2 parameter", (NODEID, 0x300)),
    _pdo_comm(0x1402, "Receive PDO 3 parameter", (NODEID, 0x400)),
    _pdo_comm(0x1403, "Receive PDO 4 parameter", (NODEID, 0x500)),
    _pdo_map(0x1600, "Receive PDO 1 mapping", (0x60400010,)),
    _pdo_map(0x1601, "Receive PDO 2 mapping", (0x60400010, 0x60600008)),
    _pdo_map(0x1602, "Receive PDO 3 mapping", (0x60400010, 0x607A0020)),
    _pdo_map(0x1603, "Receive PDO 4 mapping", (0x60400010, 0x60FF0020)),
    _pdo_comm(0x1800, "Transmit PDO 1 parameter", (NODEID, 0x40000180), tx=True),
    # TPDO2-4 leave the factory not valid (bit 31), TPDO1 valid (REFERENCE.md, third round)
    _pdo_comm(0x1801, "Transmit PDO 2 parameter", (NODEID, 0xC0000280), tx=True),
    _pdo_comm(0x1802, "Transmit PDO 3 parameter", (NODEID, 0xC0000380), tx=True),
    _pdo_comm(0x1803, "Transmit PDO 4 parameter", (NODEID, 0xC0000480), tx=True),
    _pdo_map(0x1A00, "Transmit PDO 1 mapping", (0x60410010,)),
    _pdo_map(0x1A01, "Transmit PDO 2 mapping", (0x60410010, 0x60610008)),
    _pdo_map(0x1A02, "Transmit PDO 3 mapping", (0x60410010, 0x60640020)),
    _pdo_map(0x1A03, "Transmit PDO 4 mapping", (0x60410010, 0x606C0020)),
    (0x2003, "Version", [(0, "Number of entries", U8, "ro", 4, None, None, False),
                         (1, "Software version", U16, "ro", SOFTWARE_VERSION, None, None, False),
                         (2, "Hardware version", U16, "ro", HARDWARE_VERSION, None, None, False),
                         (3, "Application number", U16, "ro", 0, None, None, False),
                         (4, "Application version", U16, "ro", 0, None, None, False)]),
    _var(0x2027, "Current actual value averaged", I16, "ro", 0, pdo=True),
    _var(0x2028, "Velocity actual value averaged", I32, "ro", 0, pdo=True),
    _var(0x2030, "Current mode setting value", I16, "rww", 0, pdo=True),
    (0x2210, "Sensor configuration", [(0, "Number of entries", U8, "ro", 4, None, None, False),
                                      # UNSIGNED32 16..2,500,000 (EPOS2; REFERENCE.md, third round)
                                      (1, "Encoder pulse number", U32, "rw", 500, 16, 2500000, False),
                                      (2, "Position sensor type", U16, "rw", SENSOR_ENCODER_INDEX, 1, 3, False),
                                      (3, "Internal use", U16, "rw", 0, None, None, False),
                                      (4, "Position sensor polarity", U16, "rw", 0, 0, 3, False)]),
    _var(0x6007, "Abort connection option code", I16, "rw", ABORT_FAULT, 0, 3),  # factory (unconfirmed)
    _var(0x605E, "Fault reaction option code", I16, "rw", 2, 0, 2),  # (unconfirmed)
    _var(0x6040, "Controlword", U16, "rww", 0, pdo=True),
    _var(0x6041, "Statusword", U16, "ro", 0, pdo=True),
    _var(0x6060, "Modes of operation", I8, "rww", 0, pdo=True),  # factory (unconfirmed)
    _var(0x6061, "Modes of operation display", I8, "ro", 0, pdo=True),
    _var(0x6064, "Position actual value", I32, "ro", 0, pdo=True),
    _var(0x606C, "Velocity actual value", I32, "ro", 0, pdo=True),
    _var(0x6078, "Current actual value", I16, "ro", 0, pdo=True),
    _var(0x607A, "Target position", I32, "rww", 0, pdo=True),
    _var(0x60FF, "Target velocity", I32, "rww", 0, pdo=True),
    _var(0x6402, "Motor type", U16, "rw", MOTOR_EC_SINUS),  # factory (unconfirmed)
    (0x6410, "Motor data", [(0, "Number of entries", U8, "ro", 5, None, None, False),
                            (1, "Continuous current limit", U16, "rw", 10000, 0, 10000, False),
                            (2, "Output current limit", U16, "rw", 25000, 0, 25000, False),
                            (3, "Pole pair number", U8, "rw", 1, 1, 255, False),
                            (4, "Maximal speed in current mode", U32, "rw", 25000, 1, 25000, False),
                            (5, "Thermal time constant winding", U16, "rw", 40, 1, 5400, False)]),
    _var(0x6502, "Supported drive modes", U32, "ro", 0x0000006D),  # PPM, PVM, HM, ... (unconfirmed bits)
)

# What the lab does with EPOS Studio before the drive meets Robbit (motor and sensor
# wizard, then "save all parameters"): an EC 60 flat 100 W with a 3-channel encoder.
# (index, sub) -> value; the encoder's pulse number comes from the emulator's config.
STUDIO_SETUP = {
    (0x6402, 0): MOTOR_EC_SINUS,
    (0x6410, 1): 4000,  # continuous current (mA): EC 60 flat 100 W (unconfirmed)
    (0x6410, 2): 8000,  # output current limit (mA): 2 x continuous
    (0x6410, 3): 7,  # pole pairs, EC 60 flat (REFERENCE.md)
    (0x6410, 4): 4270,  # max speed (rpm) (unconfirmed)
    (0x6410, 5): 400,  # winding thermal time constant (0.1 s) (unconfirmed)
    (0x2210, 2): SENSOR_ENCODER_INDEX,
}


def build_dictionary(node_id: int) -> canopen.ObjectDictionary:
    """The factory dictionary of a drive with ``node_id`` (a canopen ObjectDictionary)."""
    od = canopen.ObjectDictionary()
    od.node_id = node_id
    od.device_information.vendor_id = VENDOR_ID
    od.device_information.product_number = PRODUCT_CODE
    od.device_information.revision_number = REVISION
    for index, name, subs in OBJECTS:
        if len(subs) == 1 and subs[0][0] == 0:
            od.add_object(_variable(index, 0, subs[0], node_id, name))
            continue
        record = ODRecord(name, index)
        for sub in subs:
            record.add_member(_variable(index, sub[0], sub, node_id, sub[1]))
        od.add_object(record)
    return od


def _variable(index, sub, spec, node_id, name):
    _, _, typ, access, value, lo, hi, pdo = spec
    var = ODVariable(name, index, sub)
    var.data_type = typ
    var.access_type = access
    if isinstance(value, tuple) and value[0] is NODEID:
        value = node_id + value[1]
    var.default = value
    var.value = value
    var.min = lo
    var.max = hi
    var.pdo_mappable = pdo
    return var
