# cython: annotation_typing=False
"""The emulated EPOS2's object dictionary: constants, drive model parameters, and
``DriveDictionary``, the part of ``Epos2Emulator`` that serves the objects.

A canopen ``LocalNode`` serves SDO from the EPOS2 70/10's factory dictionary
(``factory.py``, from the drive's reference, not from our client's EDS): an object or
sub-index the drive lacks aborts 0x06020000 / 0x06090011 (canopen's own lookup), a
value outside the drive's limits 0x06090031 / 0x06090032, an unsupported option
0x06090030. ``DriveDictionary`` adds a cache of decoded values, the parameters saved
with 0x1010, and three registries through which the other parts serve what they own:
``readers`` (objects computed on every read, the TPDO contents among them),
``writers`` (what an SDO download of an object does in the drive, or the drive's
refusal) and ``direct_writers`` (objects an RPDO sets in the drive at once, without
the store).

(``annotation_typing=False``: the compiled copy, sim_plant/accel.py, keeps Python
semantics for the annotated arguments, as the source has.)
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import canopen
from canopen.sdo import SdoAbortedError

import firmware.epos2
from firmware.epos2 import cia402

from sim_plant.epos2_emulator import factory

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
PACKERS = {
    canopen.objectdictionary.datatypes.INTEGER8: struct.Struct("<b"),
    canopen.objectdictionary.datatypes.INTEGER16: struct.Struct("<h"),
    canopen.objectdictionary.datatypes.INTEGER32: struct.Struct("<i"),
    canopen.objectdictionary.datatypes.UNSIGNED8: struct.Struct("<B"),
    canopen.objectdictionary.datatypes.UNSIGNED16: struct.Struct("<H"),
    canopen.objectdictionary.datatypes.UNSIGNED32: struct.Struct("<I"),
}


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

    def __post_init__(self) -> None:
        if self.setup not in ("studio", "factory"):
            raise ValueError("EmulatorConfig.setup must be 'studio' or 'factory', got %r" % (self.setup,))


class DriveDictionary:
    """The objects of one emulated drive (see module docstring).

    ``node``: the canopen LocalNode; ``cache``: decoded values by ``index << 8 | sub``,
    and under negative keys what the parts derive from them (PDO layouts, routes),
    dropped whenever the store can change; ``stored``: index -> {sub: raw bytes}
    saved with 0x1010, loaded at power-on; ``readers``: index -> a function of no
    argument computing the object's value; ``array_readers``: index -> a function of
    the sub-index (0x1003); ``writers``: index -> ``f(index, sub, value)`` run before
    an SDO download is stored (raising SdoAbortedError refuses it); ``direct_writers``:
    index -> ``f(raw)`` for the objects an RPDO sets without the store; ``packers``:
    CANopen integer type -> its little-endian struct.
    """

    def __init__(self, node_id: int, eds_path: str | None = None, setup: str = "studio",
                 encoder_lines: int = 500) -> None:
        """``eds_path`` None: the EPOS2 70/10's factory dictionary; ``setup`` "studio"
        stores the lab's EPOS Studio parameters (``encoder_lines`` into 0x2210:01)."""
        od = factory.build_dictionary(node_id) if eds_path is None else canopen.import_od(eds_path, node_id)
        self.node = canopen.LocalNode(node_id, od)
        self.cache: dict[int, Any] = {}
        self.readers: dict[int, Callable[[], int]] = {}
        self.array_readers: dict[int, Callable[[int], int]] = {}
        self.writers: dict[int, Callable[[int, int, int], None]] = {0x1010: self._store, 0x1011: self._restore}
        self.direct_writers: dict[int, Callable[[bytes], None]] = {}
        self.packers: dict[int, struct.Struct] = PACKERS
        self.stored: dict[int, dict[int, bytes]] = {}
        if setup == "studio":
            self.stored = self._studio_setup(encoder_lines)
        self.node.add_read_callback(self.on_read)
        self.node.add_write_callback(self.on_write)

    def _studio_setup(self, encoder_lines):
        """The stored parameters of a drive the lab set up with EPOS Studio."""
        values = dict(factory.STUDIO_SETUP)
        values[(0x2210, 1)] = encoder_lines
        stored = {}
        for (index, sub), value in values.items():
            obj = self.node._find_object(index, sub)
            stored.setdefault(index, {})[sub] = obj.encode_raw(value)
        return stored

    # -- values ----------------------------------------------------------------------
    def value(self, index: int, sub: int) -> Any:
        """The decoded value of ``index:sub`` in the store (its default if never written)."""
        # The model reads configuration objects every substep; decoding them through
        # canopen each time dominated the lock-step HIL. The cache is dropped whenever
        # the store can change (SDO, NMT, RPDO application, reset, power cycle).
        key = (index << 8) | sub
        cache = self.cache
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

    def invalidate(self) -> None:
        """Drop the cache (the store changed behind ``value``)."""
        self.cache.clear()

    def find(self, index: int, sub: int) -> Any:
        """The ODVariable of ``index:sub`` (SdoAbortedError when the drive lacks it)."""
        return self.node._find_object(index, sub)

    def mapping(self, index: int) -> list[tuple[int, int, int]]:
        """(index, sub, bits) of the objects PDO mapping object ``index`` maps."""
        count = self.value(index, 0)
        out = []
        for sub in range(1, min(count, 8) + 1):
            v = self.value(index, sub)
            out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
        return out

    # -- the store -------------------------------------------------------------------
    def load_stored(self) -> None:
        """Power-on / reset node: the store becomes what 0x1010 saved."""
        self.node.data_store = {i: dict(s) for i, s in self.stored.items()}

    def reset_communication(self) -> None:
        """NMT reset communication: only 0x1000-0x1FFF come back from the saved values."""
        data_store = self.node.data_store
        for index in [i for i in data_store if i < 0x2000]:
            del data_store[index]
        for index, subs in self.stored.items():
            if index < 0x2000:
                data_store[index] = dict(subs)

    def _store(self, index, subindex, value):
        if value != STORE_SIGNATURE:
            raise SdoAbortedError(ABORT_STORE)
        self.stored = {i: dict(s) for i, s in self.node.data_store.items() if i not in (0x1010, 0x1011)}

    def _restore(self, index, subindex, value):
        if value != RESTORE_SIGNATURE:
            raise SdoAbortedError(ABORT_STORE)
        if subindex == 5:  # default PDO COB-IDs only
            for i in list(range(0x1400, 0x1404)) + list(range(0x1800, 0x1804)):
                self.stored.get(i, {}).pop(1, None)
        else:
            self.stored = {}

    # -- LocalNode hooks -------------------------------------------------------------
    def on_read(self, index: int, subindex: int, od: Any) -> int | None:
        """The value the drive computes for ``index:subindex`` now, or None (the store's)."""
        reader = self.readers.get(index)
        if reader is not None:
            return reader()
        reader = self.array_readers.get(index)
        return None if reader is None else reader(subindex)

    def on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        """Before an SDO download is stored: the drive's limits, then its ``writers``."""
        value = od.decode_raw(data)
        # the drive's own limits (factory dictionary), before any other rule
        if od.min is not None and value < od.min:
            raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
        if od.max is not None and value > od.max:
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        writer = self.writers.get(index)
        if writer is not None:
            writer(index, subindex, value)
