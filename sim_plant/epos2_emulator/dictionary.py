"""The emulated EPOS2's object dictionary: constants, drive model parameters, and the
dictionary hooks (cached reads, computed objects, the drive's refusals on write).

A canopen ``LocalNode`` serves SDO from the EPOS2 70/10's factory dictionary
(``factory.py``, from the drive's reference, not from our client's EDS): an object or
sub-index the drive lacks aborts 0x06020000 / 0x06090011 (canopen's own lookup), a
value outside the drive's limits 0x06090031 / 0x06090032, an unsupported option
0x06090030. The mixin below adds the values the drive computes on every read and the
drive's other refusals.
"""

import os
import struct
from dataclasses import dataclass

import canopen
from canopen.sdo import SdoAbortedError

import firmware.epos2
from firmware.epos2 import cia402

EDS_PATH = os.path.join(os.path.dirname(firmware.epos2.__file__), "epos2.eds")

# NMT states (heartbeat byte)
INITIALISING = 0x00
STOPPED = 0x04
OPERATIONAL = 0x05
PRE_OPERATIONAL = 0x7F

# EPOS2 statusword per CiA 402 state (REFERENCE.md)
STATUSWORD = {
    cia402.SWITCH_ON_DISABLED: 0x0140,
    cia402.READY_TO_SWITCH_ON: 0x0121,
    cia402.SWITCHED_ON: 0x0123,
    cia402.OPERATION_ENABLED: 0x0137,
    cia402.QUICK_STOP_ACTIVE: 0x0117,
    cia402.FAULT_REACTION_ACTIVE: 0x011F,
    cia402.FAULT: 0x0108,
}

SUPPORTED_MODES = (-6, -5, -3, -2, -1, 1, 3, 6, 7)
STORE_SIGNATURE = 0x65766173  # "save"
RESTORE_SIGNATURE = 0x64616F6C  # "load"

ABORT_READ_ONLY = 0x06010002
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_NO_OBJECT = 0x06020000
ABORT_NO_SUBINDEX = 0x06090011
ABORT_VALUE_RANGE = 0x06090030
ABORT_VALUE_TOO_HIGH = 0x06090031
ABORT_VALUE_TOO_LOW = 0x06090032
ABORT_STORE = 0x08000020
ABORT_DEVICE_STATE = 0x08000022
ABORT_NMT_STATE = 0x0F00FFC0

EMCY_OVERCURRENT = 0x2310
EMCY_HEARTBEAT = 0x8130
EMCY_CAN_ERROR = 0x8120  # what a spurious power-up CAN error is reported as here

# little-endian packers of the CANopen integer types a TPDO may carry
_PACKERS = {
    canopen.objectdictionary.datatypes.INTEGER8: struct.Struct("<b"),
    canopen.objectdictionary.datatypes.INTEGER16: struct.Struct("<h"),
    canopen.objectdictionary.datatypes.INTEGER32: struct.Struct("<i"),
    canopen.objectdictionary.datatypes.UNSIGNED8: struct.Struct("<B"),
    canopen.objectdictionary.datatypes.UNSIGNED16: struct.Struct("<H"),
    canopen.objectdictionary.datatypes.UNSIGNED32: struct.Struct("<I"),
}

# index -> the Epos2Emulator method computing the object on every read (filled after the
# class); 0x1003, the error history, is read by subindex in _on_read
_READERS = {}


@dataclass
class EmulatorConfig:
    """Drive model parameters. Figures marked (unconfirmed) are plausible defaults."""

    node_id: int = 1
    gear: float = 2.4  # flywheel -> motor
    kt_Nm_per_A: float = 0.0534
    current_tau_s: float = 0.3e-3  # first-order current loop time constant
    peak_current_mA: int = 25000  # what the power stage can push: 0x6410:02's upper limit
    overcurrent_time_s: float = 2e-3  # |I| above 0x6410 sub2 for longer -> FAULT 0x2310
    # the encoder on the motor: counts = 4 x lines per revolution. The drive scales its
    # velocity with the pulse number it was told (0x2210:01); they differ on a drive
    # not set up for this motor
    encoder_lines: int = 500
    # "studio": the lab set the drive up with EPOS Studio and stored it (factory.STUDIO_SETUP,
    # 0x2210:01 = encoder_lines); "factory": as maxon ships it
    setup: str = "studio"
    velocity_sample_s: float = 1e-3  # 0x606C: encoder difference per this period
    velocity_average_n: int = 16  # 0x2028 / 0x2027 moving-average length (unconfirmed)
    substep_s: float = 1e-4
    boot_delay_s: float = 0.0  # from reset/power-on to the boot-up message
    fault_reaction_s: float = 0.5e-3  # FAULT REACTION ACTIVE before FAULT
    powerup_fault: int = 0  # EMCY code raised at boot (EPOS's spurious CAN error), 0 = none

    def __post_init__(self):
        if self.setup not in ("studio", "factory"):
            raise ValueError("EmulatorConfig.setup must be 'studio' or 'factory', got %r" % (self.setup,))


def _i32(v):
    v = int(v)
    return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class DictionaryMixin:
    """Object dictionary hooks of ``Epos2Emulator`` (see module docstring)."""

    # -- object dictionary hooks -----------------------------------------------------
    def _od(self, index, sub):
        # The model reads configuration objects every substep; decoding them through
        # canopen each time dominated the lock-step HIL. The cache is dropped whenever
        # the store can change (SDO, NMT, RPDO application, reset, power cycle).
        key = (index << 8) | sub
        cache = self._od_cache
        if key in cache:
            return cache[key]
        obj = self.node._find_object(index, sub)
        try:
            raw = self.node.data_store[index][sub]
        except KeyError:
            value = obj.default if obj.default is not None else 0
        else:
            value = obj.decode_raw(raw)
        cache[key] = value
        return value

    def _on_read(self, index, subindex, od):
        if index == 0x1003:
            if subindex == 0:
                return len(self.error_history)
            return self.error_history[subindex - 1] if subindex <= len(self.error_history) else 0
        reader = _READERS.get(index)
        return None if reader is None else reader(self)

    # the objects the drive computes on every read (the TPDO contents among them;
    # the statusword is the ``statusword`` property)
    def _read_mode(self):
        return self.mode

    def _read_position(self):
        return _i32(self._raw_counts() - self._counts_offset)

    def _read_velocity(self):
        return _i32(self._vel_rpm)

    def _read_velocity_avg(self):
        return _i32(round(sum(self._vel_hist) / len(self._vel_hist)))

    def _read_current(self):
        return max(-32768, min(32767, int(round(self._current_mA))))

    def _read_current_avg(self):
        return max(-32768, min(32767, int(round(sum(self._cur_hist) / len(self._cur_hist)))))

    def _read_error_register(self):
        return self.error_register

    def _on_write(self, index, subindex, od, data):
        value = od.decode_raw(data)
        # the drive's own limits (factory dictionary), before any other rule
        if od.min is not None and value < od.min:
            raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
        if od.max is not None and value > od.max:
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        if 0x1400 <= index <= 0x1403 or 0x1800 <= index <= 0x1803 or 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03:
            self._check_pdo_write(index, subindex, value)
        elif index == 0x6040:
            self._apply_controlword(value)
        elif index == 0x6060:
            if value not in SUPPORTED_MODES:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.mode = value
        elif index == 0x2030:
            self.setpoint_mA = value
        elif index in (0x6410, 0x6402, 0x2210):
            if self.state == cia402.OPERATION_ENABLED:
                raise SdoAbortedError(ABORT_DEVICE_STATE)  # motor/sensor data with the stage enabled
        elif index == 0x1010:
            if value != STORE_SIGNATURE:
                raise SdoAbortedError(ABORT_STORE)
            self._stored = {i: dict(s) for i, s in self.node.data_store.items() if i not in (0x1010, 0x1011)}
        elif index == 0x1011:
            if value != RESTORE_SIGNATURE:
                raise SdoAbortedError(ABORT_STORE)
            if subindex == 5:  # default PDO COB-IDs only
                for i in list(range(0x1400, 0x1404)) + list(range(0x1800, 0x1804)):
                    self._stored.get(i, {}).pop(1, None)
            else:
                self._stored = {}
        elif index == 0x1003:
            if value != 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.error_history = []
        elif index == 0x1017:
            self._next_hb_s = self.now_s + value / 1000.0 if value else None
        elif index == 0x1016:
            self._consumers = {}  # monitoring starts at each producer's first heartbeat

    def _check_pdo_write(self, index, sub, value):
        if self.nmt_state == OPERATIONAL:
            raise SdoAbortedError(ABORT_NMT_STATE)
        is_mapping = 0x1600 <= index <= 0x1603 or 0x1A00 <= index <= 0x1A03
        is_tx = index >= 0x1800
        if not is_mapping:
            if sub == 2 and not (value <= 240 or value >= (252 if is_tx else 254)):
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            if sub == 1:
                current = self._od(index, 1)
                # CiA 301: the COB-ID of a valid PDO cannot change; disable it first
                if not current & 0x80000000 and not value & 0x80000000 and (value & 0x7FF) != (current & 0x7FF):
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
            return
        comm = (0x1800 if is_tx else 0x1400) + (index & 0x3)
        if not self._od(comm, 1) & 0x80000000:
            raise SdoAbortedError(ABORT_DEVICE_STATE)  # mapping a valid PDO
        if sub == 0:
            if value > 8:
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
            total = 0
            for s in range(1, value + 1):
                entry = self._od(index, s)
                m_index, m_sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
                try:
                    obj = self.node._find_object(m_index, m_sub)
                except SdoAbortedError:
                    raise SdoAbortedError(ABORT_NOT_MAPPABLE)
                if not obj.pdo_mappable or len(obj) != bits:
                    raise SdoAbortedError(ABORT_NOT_MAPPABLE)
                if is_tx and not obj.readable or not is_tx and not obj.writable:
                    raise SdoAbortedError(ABORT_NOT_MAPPABLE)
                total += bits
            if total > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
