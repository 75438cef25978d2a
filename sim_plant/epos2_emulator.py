"""Emulated Maxon EPOS2 on CANopen, in lock-step with virtual time.

A canopen ``LocalNode`` built from ``firmware/epos2/epos2.eds`` serves SDO; around it
this module adds what the library does not do and the real drive does: NMT states
(SDO silent in STOPPED, PDOs only in OPERATIONAL), boot-up and heartbeat production,
heartbeat consumption (0x1016), the refusals of the real drive (abort codes), the
CiA 402 state machine with EPOS2 statusword values, RPDO application, TPDOs on SYNC
(transmission type 1..240) or on change (254/255), EMCY and FAULT, Current Mode with
a first-order current loop, encoder quantisation and EPOS2-like velocity averaging.

No threads: frames go in with ``notify(can_id, data, t_s)`` (time advances first),
``advance(t_s)`` moves virtual time, ``take_frames()`` returns what the drive sent as
``(t_s, can_id, bytes)``. ``pump(emu, transport, now_s)`` couples it to a transport
(``BusTransport`` for a python-can bus, ``sim_plant.slcan_adapter.SlcanAdapter`` for a
pty); ``RealTimeRunner`` pumps it from a thread with wall-clock time.

The shaft: any object with ``rel_angle_rad`` and ``rel_speed_rad_s`` (flywheel relative
to the body); the emulator writes ``motor_torque_Nm`` (motor side) and
``flywheel_torque_Nm`` (= gear x motor torque). If the object has ``advance(dt_s)``
the emulator integrates it in its substeps (``FreeShaft``); otherwise the harness owns
the physics and the emulator only samples it.

Long module: the object dictionary, CiA 402 state machine, PDO engine and motor model of
one drive, in one file until it becomes the package the floor plan asks for.
"""

from __future__ import annotations

import logging
import math
import os
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass

import canopen
from canopen.sdo import SdoAbortedError

import firmware.epos2
from firmware.epos2 import cia402

log = logging.getLogger(__name__)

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
    peak_current_mA: int = 20000  # what the power stage can push (unconfirmed)
    max_continuous_mA: int = 10000  # highest 0x6410 sub1 accepted (unconfirmed)
    overcurrent_time_s: float = 2e-3  # |I| above 0x6410 sub2 for longer -> FAULT 0x2310
    encoder_lines: int = 500  # counts = 4 x lines per motor revolution (unconfirmed)
    velocity_sample_s: float = 1e-3  # 0x606C: encoder difference per this period
    velocity_average_n: int = 16  # 0x2028 / 0x2027 moving-average length (unconfirmed)
    substep_s: float = 1e-4
    boot_delay_s: float = 0.0  # from reset/power-on to the boot-up message
    fault_reaction_s: float = 0.5e-3  # FAULT REACTION ACTIVE before FAULT
    powerup_fault: int = 0  # EMCY code raised at boot (EPOS's spurious CAN error), 0 = none


class FreeShaft:
    """A flywheel spinning freely relative to a fixed body (for tests without physics).

    ``inertia_kgm2`` is the flywheel's, on the flywheel side; ``friction_Nms`` a
    viscous loss there.
    """

    def __init__(self, inertia_kgm2=1.5e-3, gear=2.4, friction_Nms=0.0):
        self.inertia_kgm2 = inertia_kgm2
        self.gear = gear
        self.friction_Nms = friction_Nms
        self.rel_angle_rad = 0.0
        self.rel_speed_rad_s = 0.0
        self.motor_torque_Nm = 0.0
        self.flywheel_torque_Nm = 0.0

    def advance(self, dt_s):
        torque = self.gear * self.motor_torque_Nm - self.friction_Nms * self.rel_speed_rad_s
        self.rel_speed_rad_s += torque / self.inertia_kgm2 * dt_s
        self.rel_angle_rad += self.rel_speed_rad_s * dt_s


class _NoTask:
    def stop(self):
        pass

    def update(self, data):
        pass


class _LockstepNetwork(canopen.Network):
    """A canopen Network with no bus: sent frames go to the emulator's outbox."""

    def __init__(self, emu):
        super().__init__(None)
        self._emu = emu

    def send_message(self, can_id, data, remote=False):
        self._emu._emit(can_id, bytes(data))

    def send_periodic(self, can_id, data, period, remote=False):
        return _NoTask()  # heartbeat is produced by Epos2Emulator.advance


def _i32(v):
    v = int(v)
    return ((v + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class Epos2Emulator:
    """One emulated EPOS2 (see module docstring)."""

    def __init__(self, shaft=None, config=None, eds_path=EDS_PATH, start_s=0.0, power_on=True):
        self.cfg = config or EmulatorConfig()
        self.shaft = shaft if shaft is not None else FreeShaft(gear=self.cfg.gear)
        self.node_id = self.cfg.node_id
        self.now_s = float(start_s)
        self._outbox = []
        self.network = _LockstepNetwork(self)
        self.node = canopen.LocalNode(self.node_id, canopen.import_od(eds_path, self.node_id))
        self._od_cache = {}
        self._exp_dt = None
        self._exp_gain = 0.0
        self.runaway_mA = None  # fault injection: current driven whatever the setpoint
        self.network.add_node(self.node)
        # our own gated NMT and SDO handling replaces the library's subscriptions
        self.network.unsubscribe(0x600 + self.node_id, self.node.sdo.on_request)
        self.network.unsubscribe(0, self.node.nmt.on_command)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self._stored = {}  # parameters saved with 0x1010 (survive reset/power cycle)
        self.silent = True  # powered off: sends nothing, hears nothing
        self.nmt_state = INITIALISING
        self.frames_in = 0
        self.ignored_frames = 0
        self.internal_errors = 0  # exceptions caught in handlers: a test asserts 0
        self.emcy_sent = []
        self._boot_at_s = None
        self._reset_drive()
        if power_on:
            self.power_on(start_s)

    # -- power, NMT ------------------------------------------------------------------
    def power_on(self, t_s=None):
        """Boot: the boot-up message follows after ``boot_delay_s``."""
        if t_s is not None:
            self.advance(t_s)
        self.silent = False
        self.nmt_state = INITIALISING
        self.node.data_store = {i: dict(s) for i, s in self._stored.items()}
        self._reset_drive()
        self._boot_at_s = self.now_s + self.cfg.boot_delay_s
        if self.cfg.boot_delay_s <= 0:
            self._boot()

    def power_off(self):
        """The drive goes silent (cable pulled / supply lost)."""
        self.silent = True
        self._outbox.clear()  # frames not yet on the wire die with the drive
        self._boot_at_s = None
        self._current_mA = 0.0
        self._set_torque()

    def reboot(self, t_s=None):
        """Power cycle: a boot-up message mid-run."""
        self.power_off()
        self.power_on(t_s)

    def _boot(self):
        self._boot_at_s = None
        self._od_cache.clear()
        self.nmt_state = PRE_OPERATIONAL
        self._emit(0x700 + self.node_id, b"\x00")
        self._next_hb_s = self.now_s + self._hb_period_s() if self._hb_period_s() else None
        if self.cfg.powerup_fault:
            self.raise_fault(self.cfg.powerup_fault)

    def _reset_drive(self):
        self._od_cache.clear()
        self.state = cia402.SWITCH_ON_DISABLED
        self.controlword = 0
        self._cw_result = None  # the state the last controlword led to
        self.setpoint_mA = 0
        self.mode = int(self.node.object_dictionary[0x6060].default)
        self.fault_code = 0
        self.error_register = 0
        self.error_history = []
        self._fra_until_s = None
        self._current_mA = 0.0
        self._oc_time_s = 0.0
        self._counts_offset = self._raw_counts()
        self._prev_counts = 0
        self._next_vel_s = self.now_s + self.cfg.velocity_sample_s
        self._vel_rpm = 0
        self._vel_hist = deque([0] * self.cfg.velocity_average_n, maxlen=self.cfg.velocity_average_n)
        self._cur_hist = deque([0] * self.cfg.velocity_average_n, maxlen=self.cfg.velocity_average_n)
        self._next_hb_s = None
        self._consumer_last_s = None
        self._pending_rpdo = {}
        self._sync_count = [0, 0, 0, 0]  # SYNCs since each TPDO was last sent
        self._last_event_tpdo = {}
        self._set_torque()

    def _nmt_command(self, data):
        if len(data) != 2:
            self.ignored_frames += 1
            return
        cmd, node = data[0], data[1]
        if node not in (0, self.node_id):
            return
        if cmd == 0x01:
            self.nmt_state = OPERATIONAL
        elif cmd == 0x02:
            self.nmt_state = STOPPED
        elif cmd == 0x80:
            self.nmt_state = PRE_OPERATIONAL
        elif cmd == 0x81:  # reset node: application and communication from store
            self.power_on()
        elif cmd == 0x82:  # reset communication: only 0x1000-0x1FFF from store
            for index in [i for i in self.node.data_store if i < 0x2000]:
                del self.node.data_store[index]
            for index, subs in self._stored.items():
                if index < 0x2000:
                    self.node.data_store[index] = dict(subs)
            self._pending_rpdo = {}
            self.nmt_state = INITIALISING
            self._boot()
        else:
            self.ignored_frames += 1

    # -- frames in -------------------------------------------------------------------
    def notify(self, can_id, data, t_s):
        """Feed one frame received at ``t_s`` (virtual time advances to it first)."""
        self.advance(t_s)
        if self.silent:
            return
        self.frames_in += 1
        if self.nmt_state == OPERATIONAL:
            # the frames of every control cycle (SYNC, RPDOs) skip the general dispatch
            routes = self._od_cache.get(-30)
            if routes is None:
                routes = self._cyclic_routes()
            n = routes.get(can_id) if type(can_id) is int else None
            if n is not None:
                try:
                    if len(data) > 8:
                        self.ignored_frames += 1
                    elif n < 0:
                        if len(data) <= 1:
                            self._on_sync()
                    else:
                        self._on_rpdo(n, bytes(data))
                except Exception:  # never take the emulator down; counted for the tests
                    self.internal_errors += 1
                    log.exception("emulator failed on frame 0x%X %s", can_id, bytes(data).hex())
                return
        try:
            if can_id == 0 or can_id == 0x600 + self.node_id:
                self._od_cache.clear()
            data = bytes(data)
            if not isinstance(can_id, int) or not 0 <= can_id <= 0x7FF or len(data) > 8:
                self.ignored_frames += 1
                return
            nid = self.node_id
            if can_id == 0:
                self._nmt_command(data)
            elif self.nmt_state == INITIALISING:
                return
            elif can_id == self._od(0x1005, 0) & 0x7FF:
                if self.nmt_state == OPERATIONAL and len(data) <= 1:
                    self._on_sync()
            elif can_id == 0x600 + nid:
                # an SDO request is always 8 bytes; STOPPED answers no SDO
                if self.nmt_state != STOPPED and len(data) == 8:
                    self._sdo_request(can_id, data, t_s)
                else:
                    self.ignored_frames += 1
            elif 0x701 <= can_id <= 0x77F:
                self._on_heartbeat(can_id, data)
            else:
                n = self._rpdo_number(can_id)
                if n is not None and self.nmt_state == OPERATIONAL:
                    self._on_rpdo(n, data)
                else:
                    self.ignored_frames += 1
        except Exception:  # never take the emulator down; counted for the tests
            self.internal_errors += 1
            log.exception("emulator failed on frame 0x%X %s", can_id, bytes(data).hex())
        finally:
            if can_id == 0 or can_id == 0x600 + self.node_id:
                self._od_cache.clear()  # the store may have changed after the hooks ran

    def _sdo_request(self, can_id, data, t_s):
        server = self.node.sdo
        if data[0] & 0xE0 in (0x00, 0x60) and server._buffer is None:
            # a segment with no transfer open: canopen's server would fail to build its
            # abort (no index yet); the drive answers "invalid command specifier"
            index = server._index if server._index is not None else 0
            sub = server._subindex if server._subindex is not None else 0
            self._emit(0x580 + self.node_id, struct.pack("<BHBL", 0x80, index, sub, 0x05040001))
            return
        if server._index is None:  # canopen builds every abort from the last index
            server._index = data[1] | (data[2] << 8)
            server._subindex = data[3]
        server.on_request(can_id, data, t_s)

    def _cyclic_routes(self):
        """COB-ID -> RPDO number, or -1 for SYNC, of the frames ``notify`` takes the short
        way in OPERATIONAL; the same outcome as the general dispatch, cached with the OD."""
        routes = dict(self._rpdo_numbers())
        routes[self._od(0x1005, 0) & 0x7FF] = -1  # SYNC is tested before the RPDOs
        for cob in list(routes):  # NMT, SDO and heartbeats keep the general dispatch
            if cob == 0 or cob == 0x600 + self.node_id or 0x701 <= cob <= 0x77F:
                del routes[cob]
        self._od_cache[-30] = routes
        return routes

    def _rpdo_number(self, can_id):
        return self._rpdo_numbers().get(can_id)

    def _rpdo_numbers(self):
        numbers = self._od_cache.get(-12)
        if numbers is None:  # COB-ID -> RPDO number of the enabled RPDOs, until the OD changes
            numbers = {}
            for n in range(3, -1, -1):  # the lowest number wins a shared COB-ID
                cob = self._od(0x1400 + n, 1)
                if not cob & 0x80000000:
                    numbers[cob & 0x7FF] = n
            self._od_cache[-12] = numbers
        return numbers

    def _on_heartbeat(self, can_id, data):
        value = self._od(0x1016, 1)
        node, time_ms = (value >> 16) & 0x7F, value & 0xFFFF
        if node and time_ms and can_id == 0x700 + node and len(data) >= 1:
            self._consumer_last_s = self.now_s
        else:
            self.ignored_frames += 1

    def _on_rpdo(self, n, data):
        key = -20 - n  # the RPDO's layout, cached until the OD changes
        layout = self._od_cache.get(key)
        if layout is None:
            entries = self._mapping(0x1600 + n)
            slices, offset = [], 0
            for index, sub, bits in entries:
                slices.append((index, sub, offset, offset + bits // 8))
                offset += bits // 8
            layout = (tuple(slices), sum(bits for _, _, bits in entries) // 8, self._od(0x1400 + n, 2))
            self._od_cache[key] = layout
        slices, total, trans = layout
        if len(data) < total:
            self.ignored_frames += 1  # EPOS2 drops a short RPDO
            return
        values = [(index, sub, data[start:end]) for index, sub, start, end in slices]
        if trans <= 240:
            self._pending_rpdo[n] = values  # applied at the next SYNC
        else:
            self._apply_rpdo(values)

    def _apply_rpdo(self, values):
        for index, sub, raw in values:
            if index == 0x6040:
                self._apply_controlword(int.from_bytes(raw, "little"))
            elif index == 0x2030:
                self.setpoint_mA = int.from_bytes(raw, "little", signed=True)
            else:
                self._od_cache.clear()
                try:
                    self.node.set_data(index, sub, raw)
                except SdoAbortedError:
                    self.ignored_frames += 1

    def _on_sync(self):
        for n in sorted(self._pending_rpdo):
            self._apply_rpdo(self._pending_rpdo.pop(n))
        synced = self._od_cache.get(-11)
        if synced is None:  # the enabled synchronous TPDOs (n, COB-ID, type), until the OD changes
            synced = []
            for n in range(4):
                cob = self._od(0x1800 + n, 1)
                trans = self._od(0x1800 + n, 2)
                if not cob & 0x80000000 and (trans == 0 or 1 <= trans <= 240):
                    synced.append((n, cob & 0x7FF, trans))
            self._od_cache[-11] = synced
        counts = self._sync_count
        for n, cob_id, trans in synced:
            count = counts[n] + 1
            if trans == 0 or count >= trans:
                count = 0
                self._emit(cob_id, self._tpdo_data(n))
            counts[n] = count

    def _tpdo_data(self, n):
        key = -1 - n  # the TPDO's layout lives in the OD cache under a negative key
        layout = self._od_cache.get(key)
        if layout is None:
            entries = []
            readers = []
            whole = "<"
            for index, sub, bits in self._mapping(0x1A00 + n):
                obj = self.node._find_object(index, sub)
                packer = _PACKERS.get(obj.data_type)
                entries.append((index, sub, bits // 8, obj, packer))
                reader = _READERS.get(index)
                if whole is not None and packer is not None and packer.size == bits // 8 and reader is not None:
                    whole += packer.format[1:]
                    readers.append(reader.__get__(self))
                else:
                    whole = None  # not all plain computed integers: go entry by entry
            layout = (entries, struct.Struct(whole) if whole else None, tuple(readers))
            self._od_cache[key] = layout
        entries, whole, readers = layout
        if whole is not None:
            # every entry a computed integer: one pack of what their readers give
            return whole.pack(*[read() for read in readers])
        out = bytearray()
        on_read = self._on_read
        for index, sub, nbytes, obj, packer in entries:
            # the same bytes LocalNode.get_data would return, without its per-call lookups
            value = on_read(index, sub, obj)
            if value is None:
                raw = self.node.get_data(index, sub)
            elif packer is not None:
                raw = packer.pack(value)
            else:
                raw = obj.encode_raw(value)
            out += raw[:nbytes]
        return bytes(out)

    def _event_tpdos(self):
        if self.nmt_state != OPERATIONAL or self.silent:
            return
        event_driven = self._od_cache.get(-10)
        if event_driven is None:  # which TPDOs are event-driven, until the OD changes
            event_driven = [n for n in range(4) if not self._od(0x1800 + n, 1) & 0x80000000
                            and self._od(0x1800 + n, 2) >= 254]
            self._od_cache[-10] = event_driven
        for n in event_driven:
            cob = self._od(0x1800 + n, 1)
            if cob & 0x80000000 or self._od(0x1800 + n, 2) < 254:
                continue
            data = self._tpdo_data(n)
            if self._last_event_tpdo.get(n) != data:
                self._last_event_tpdo[n] = data
                self._emit(cob & 0x7FF, data)

    def _mapping(self, index):
        count = self._od(index, 0)
        out = []
        for sub in range(1, min(count, 8) + 1):
            v = self._od(index, sub)
            out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
        return out

    # -- CiA 402 ---------------------------------------------------------------------
    def _apply_controlword(self, cw):
        # RPDO1 brings the same word every millisecond. A word that changed nothing when
        # it was last applied, in the state it left, changes nothing again: skip it. (A
        # word that did change the state is applied again in full: in FAULT only bit 7
        # counts, so 0x86 resets the fault and only its repeat shuts down.)
        if cw == self.controlword and self.state == self._cw_result:
            return
        before = self.state
        self._controlword_transition(cw)
        self._cw_result = self.state if self.state == before else None

    def _controlword_transition(self, cw):
        prev = self.controlword
        self.controlword = cw
        s = self.state
        if s == cia402.FAULT:
            if cw & 0x80 and not prev & 0x80:
                self.fault_code = 0
                self.error_register = 0
                self.state = cia402.SWITCH_ON_DISABLED
                self.node.emcy.reset(0)
            return
        if s == cia402.FAULT_REACTION_ACTIVE:
            return
        if not cw & 0x02:  # disable voltage
            self.state = cia402.SWITCH_ON_DISABLED
        elif not cw & 0x04:  # quick stop
            self.state = cia402.QUICK_STOP_ACTIVE if s == cia402.OPERATION_ENABLED else (
                s if s == cia402.QUICK_STOP_ACTIVE else cia402.SWITCH_ON_DISABLED
            )
        elif not cw & 0x01:  # shutdown
            if s in (cia402.SWITCH_ON_DISABLED, cia402.SWITCHED_ON, cia402.OPERATION_ENABLED):
                self.state = cia402.READY_TO_SWITCH_ON
        elif not cw & 0x08:  # switch on / disable operation
            if s in (cia402.READY_TO_SWITCH_ON, cia402.OPERATION_ENABLED):
                self.state = cia402.SWITCHED_ON
        else:  # enable operation
            if s in (cia402.READY_TO_SWITCH_ON, cia402.SWITCHED_ON, cia402.QUICK_STOP_ACTIVE):
                self.state = cia402.OPERATION_ENABLED
        if self.state not in (cia402.OPERATION_ENABLED, cia402.QUICK_STOP_ACTIVE):
            self._current_mA = 0.0  # power stage off

    @property
    def statusword(self):
        return STATUSWORD[self.state]

    def raise_fault(self, code):
        """Enter FAULT REACTION ACTIVE -> FAULT with an EMCY (also for injected faults)."""
        if self.state in (cia402.FAULT, cia402.FAULT_REACTION_ACTIVE):
            return
        bits = 0x01
        bits |= {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}.get(code >> 12, 0x80)
        self.error_register |= bits
        self.fault_code = code
        self.error_history = ([code] + self.error_history)[:5]
        self.state = cia402.FAULT_REACTION_ACTIVE
        self._fra_until_s = self.now_s + self.cfg.fault_reaction_s
        self._current_mA = 0.0
        self._set_torque()
        if self.nmt_state in (PRE_OPERATIONAL, OPERATIONAL):
            self.emcy_sent.append(code)
            self.node.emcy.send(code, self.error_register)

    inject_fault = raise_fault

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
        elif index == 0x6410:
            self._check_motor_data(subindex, value)
        elif index == 0x1010:
            if value != STORE_SIGNATURE:
                raise SdoAbortedError(ABORT_STORE)
            self._stored = {i: dict(s) for i, s in self.node.data_store.items() if i not in (0x1010, 0x1011)}
        elif index == 0x1011:
            if value != RESTORE_SIGNATURE:
                raise SdoAbortedError(ABORT_STORE)
            self._stored = {}
        elif index == 0x1003:
            if value != 0:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            self.error_history = []
        elif index == 0x1017:
            self._next_hb_s = self.now_s + value / 1000.0 if value else None
        elif index == 0x1016:
            self._consumer_last_s = None  # monitoring starts at the first heartbeat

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

    def _check_motor_data(self, sub, value):
        if self.state == cia402.OPERATION_ENABLED:
            raise SdoAbortedError(ABORT_DEVICE_STATE)  # motor data with the stage enabled
        if sub == 1:
            if value < 1:
                raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
            if value > self.cfg.max_continuous_mA:
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        elif sub == 2:
            if value < self._od(0x6410, 1):
                raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
            if value > self.cfg.peak_current_mA or value > 2 * self._od(0x6410, 1):
                raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)
        elif sub in (3, 4) and value < 1:
            raise SdoAbortedError(ABORT_VALUE_TOO_LOW)
        elif sub == 4 and value > 25000:
            raise SdoAbortedError(ABORT_VALUE_TOO_HIGH)

    # -- time ------------------------------------------------------------------------
    def advance(self, t_s):
        """Run the drive model up to virtual time ``t_s`` (earlier times are ignored)."""
        substep_s = self.cfg.substep_s
        step = self._step_model
        while self.now_s < t_s - 1e-12:
            now = self.now_s
            dt = min(substep_s, t_s - now)
            # end a substep on the velocity sample instant, as the drive samples on its
            # own clock: an irregular real-time step must not stretch the window
            to_sample = self._next_vel_s - now
            if 1e-9 < to_sample < dt:
                dt = to_sample
            self.now_s = now + dt
            step(dt)
        self._event_tpdos()

    def _step_model(self, dt):
        cfg = self.cfg
        shaft_advance = getattr(self.shaft, "advance", None)
        if self.silent:
            if shaft_advance is not None:
                shaft_advance(dt)
            return
        if self._boot_at_s is not None and self.now_s >= self._boot_at_s:
            self._boot()
        state = self.state
        if state == cia402.OPERATION_ENABLED or state == cia402.QUICK_STOP_ACTIVE:
            target = self.setpoint_mA if (state == cia402.OPERATION_ENABLED and self.mode == -3) else 0
            if self.runaway_mA is not None and state == cia402.OPERATION_ENABLED:
                target = self.runaway_mA  # fault injection: the drive ignores its setpoint
            peak = cfg.peak_current_mA
            if target > peak:
                target = peak
            elif target < -peak:
                target = -peak
            if dt != self._exp_dt:  # the substep rarely changes: reuse the loop's decay
                self._exp_dt = dt
                self._exp_gain = 1.0 - math.exp(-dt / cfg.current_tau_s)
            self._current_mA += (target - self._current_mA) * self._exp_gain
            if abs(self._current_mA) > self._od(0x6410, 2):
                self._oc_time_s += dt
                if self._oc_time_s > cfg.overcurrent_time_s:
                    self.raise_fault(EMCY_OVERCURRENT)
            else:
                self._oc_time_s = 0.0
        else:
            self._current_mA = 0.0
            self._oc_time_s = 0.0
        self._set_torque()
        if shaft_advance is not None:
            shaft_advance(dt)
        now = self.now_s
        if self._fra_until_s is not None and now >= self._fra_until_s:
            self._fra_until_s = None
            self.state = cia402.FAULT
        if now >= self._next_vel_s - 1e-12:
            self._next_vel_s += cfg.velocity_sample_s
            counts = self._raw_counts()
            cpr = 4 * cfg.encoder_lines
            self._vel_rpm = int(round((counts - self._prev_counts) * 60.0 / (cpr * cfg.velocity_sample_s)))
            self._prev_counts = counts
            self._vel_hist.append(self._vel_rpm)
            self._cur_hist.append(self._current_mA)
        if self._next_hb_s is not None and now >= self._next_hb_s - 1e-12:
            self._emit(0x700 + self.node_id, bytes([self.nmt_state]))
            period = self._hb_period_s()
            self._next_hb_s = self._next_hb_s + period if period else None
        if self._consumer_last_s is not None:
            time_ms = self._od(0x1016, 1) & 0xFFFF
            if time_ms and now - self._consumer_last_s > time_ms / 1000.0:
                self._consumer_last_s = None
                self.raise_fault(EMCY_HEARTBEAT)

    def _hb_period_s(self):
        return self._od(0x1017, 0) / 1000.0

    def _raw_counts(self):
        cpr = 4 * self.cfg.encoder_lines
        return math.floor(self.cfg.gear * self.shaft.rel_angle_rad * cpr / (2 * math.pi))

    def _set_torque(self):
        torque = self.cfg.kt_Nm_per_A * self._current_mA / 1000.0
        self.shaft.motor_torque_Nm = torque
        self.shaft.flywheel_torque_Nm = self.cfg.gear * torque

    # -- frames out ------------------------------------------------------------------
    def _emit(self, can_id, data):
        if not self.silent:
            self._outbox.append((self.now_s, can_id, bytes(data)))

    def take_frames(self):
        """Frames sent since the last call, as ``(t_s, can_id, data)``."""
        out = self._outbox
        self._outbox = []
        return out


_READERS.update({
    0x6041: Epos2Emulator.statusword.fget,
    0x6061: Epos2Emulator._read_mode,
    0x6064: Epos2Emulator._read_position,
    0x606C: Epos2Emulator._read_velocity,
    0x2028: Epos2Emulator._read_velocity_avg,
    0x6078: Epos2Emulator._read_current,
    0x2027: Epos2Emulator._read_current_avg,
    0x1001: Epos2Emulator._read_error_register,
})


class BusTransport:
    """The emulator's side of a python-can bus (any interface, e.g. ``virtual``)."""

    def __init__(self, bus):
        self.bus = bus

    def recv_frames(self):
        out = []
        while True:
            msg = self.bus.recv(timeout=0)
            if msg is None:
                return out
            if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.is_fd:
                continue
            out.append((msg.arbitration_id, bytes(msg.data)))

    def send_frame(self, can_id, data):
        import can

        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def pump(emu, transport, now_s):
    """One lock-step exchange: frames in at ``now_s``, advance, frames out."""
    for can_id, data in transport.recv_frames():
        emu.notify(can_id, data, now_s)
    emu.advance(now_s)
    for _, can_id, data in emu.take_frames():
        transport.send_frame(can_id, data)


class RealTimeRunner:
    """Pumps an emulator from a thread with wall-clock time (for canopen's blocking
    SDO client, the CLI, or real-time HIL). ``with RealTimeRunner(emu, t): ...``"""

    def __init__(self, emu, transport, period_s=2e-4):
        self.emu = emu
        self.transport = transport
        self.period_s = period_s
        self.error = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="epos2-emulator", daemon=True)
        self._t0 = time.monotonic() - emu.now_s

    def _run(self):
        try:
            while not self._stop.is_set():
                pump(self.emu, self.transport, time.monotonic() - self._t0)
                time.sleep(self.period_s)
        except Exception as exc:  # surfaced by stop()
            self.error = exc

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(5)
        if self.error is not None:
            raise self.error

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
