"""The PDO layout Robbit uses, its SDO mapping script, and allocation-free codecs.

RPDO1 [0x6040 controlword u16, 0x2030 current setpoint i16 mA]   4 bytes, type 255
TPDO1 [0x6041 statusword u16, 0x606C (or 0x2028) velocity i32 rpm] 6 bytes, type 1
TPDO2 [0x6064 position i32 counts, 0x6078 current actual i16 mA]  6 bytes, type 1
RPDO1 is asynchronous (255): the drive applies it when it arrives. On the bus the SYNC
(COB-ID 0x080) wins arbitration over an RPDO1 (0x200 + node) queued just before it, so a
synchronous RPDO1 would be applied one SYNC late; asynchronous, every setpoint applies
within the period it was sent in, whichever frame goes first. Both TPDOs answer every
SYNC (type 1, the synchronous type REFERENCE.md documents for the EPOS2; type 2 is not
confirmed for it): with the heartbeats 4.2 frames per millisecond, 33 % of a 1 Mbit/s
bus before bit stuffing (measured in the lock-step HIL's can.log; 28 % with TPDO2 on
every second SYNC).
(0x6041+0x606C+0x6064 would be 10 bytes, more than one CAN frame, hence the split.)
The factory drive has RPDO2-4 valid and TPDO2-4 not valid (COB-IDs 0xC0000280/380/480 +
node, REFERENCE.md), but a drive someone set up may have them on (TPDO3/4 asynchronous:
they would send on every position/velocity change): the script relies on neither; it
writes every COB-ID, enabling the PDOs we use and disabling the others.
"""

from firmware.compat import const

VELOCITY_ACTUAL = const(0x606C)
VELOCITY_AVERAGED = const(0x2028)
RPDO1_LEN = const(4)
TPDO1_LEN = const(6)
TPDO2_LEN = const(6)
TRANSMISSION_SYNC = const(1)
TRANSMISSION_ASYNC = const(255)
RPDO1_TRANSMISSION = const(255)  # applied on arrival (see the module docstring)
TPDO2_TRANSMISSION = const(1)
_COB_INVALID = const(0x80000000)
_COB_NO_RTR = const(0x40000000)  # TPDO COB-ID bit 30, as the EPOS2 sets it


def _entry(index, subindex, bits):
    return (index << 16) | (subindex << 8) | bits


def mapping_script(node_id, velocity_index=VELOCITY_ACTUAL):
    """SDO writes (index, subindex, value, size) that install the layout above.

    Each PDO is disabled (COB-ID bit 31), remapped (count 0, entries, count), given
    its transmission type and re-enabled, as CiA 301 requires; RPDO2-4 and TPDO3-4
    are left disabled. Commissioning only.
    """
    steps = []

    def pdo(comm, mapping, cob_id, entries, transmission):
        steps.append((comm, 1, _COB_INVALID | cob_id, 4))
        steps.append((mapping, 0, 0, 1))
        for i in range(len(entries)):
            steps.append((mapping, i + 1, entries[i], 4))
        steps.append((mapping, 0, len(entries), 1))
        steps.append((comm, 2, transmission, 1))
        steps.append((comm, 1, cob_id, 4))

    pdo(0x1400, 0x1600, 0x200 + node_id, (_entry(0x6040, 0, 16), _entry(0x2030, 0, 16)), RPDO1_TRANSMISSION)
    pdo(0x1800, 0x1A00, _COB_NO_RTR | (0x180 + node_id), (_entry(0x6041, 0, 16), _entry(velocity_index, 0, 32)),
        TRANSMISSION_SYNC)
    pdo(0x1801, 0x1A01, _COB_NO_RTR | (0x280 + node_id), (_entry(0x6064, 0, 32), _entry(0x6078, 0, 16)),
        TPDO2_TRANSMISSION)
    for comm, base in ((0x1401, 0x300), (0x1402, 0x400), (0x1403, 0x500)):
        steps.append((comm, 1, _COB_INVALID | (base + node_id), 4))
    for comm, base in ((0x1802, 0x380), (0x1803, 0x480)):
        steps.append((comm, 1, _COB_INVALID | _COB_NO_RTR | (base + node_id), 4))
    return steps


def _i16(d, o):
    v = d[o] | (d[o + 1] << 8)
    if v & 0x8000:
        v -= 0x10000
    return v


def _i32(d, o):
    # Two's complement by inverting bytes so small negatives never build a big int
    # (values beyond +-2**30 are big ints on MicroPython anyway).
    b3 = d[o + 3]
    if b3 & 0x80:
        return -(
            ((d[o] ^ 0xFF) | ((d[o + 1] ^ 0xFF) << 8) | ((d[o + 2] ^ 0xFF) << 16) | ((b3 ^ 0xFF) << 24)) + 1
        )
    return d[o] | (d[o + 1] << 8) | (d[o + 2] << 16) | (b3 << 24)


def encode_rpdo1(buf, controlword, current_mA):
    """Write RPDO1 into ``buf`` (>= 4 bytes); returns its length. ``current_mA`` must
    already be clamped to the INT16 range."""
    buf[0] = controlword & 0xFF
    buf[1] = (controlword >> 8) & 0xFF
    c = current_mA & 0xFFFF
    buf[2] = c & 0xFF
    buf[3] = c >> 8
    return RPDO1_LEN


def decode_tpdo1(data, dlc, meas):
    """Statusword and velocity into ``meas``; False (meas untouched) on a bad length."""
    if dlc != TPDO1_LEN:
        return False
    meas.statusword = data[0] | (data[1] << 8)
    meas.velocity_rpm = _i32(data, 2)
    return True


def decode_tpdo2(data, dlc, meas):
    """Position and actual current into ``meas``; False (untouched) on a bad length."""
    if dlc != TPDO2_LEN:
        return False
    meas.position_counts = _i32(data, 0)
    meas.current_mA = _i16(data, 4)
    return True
