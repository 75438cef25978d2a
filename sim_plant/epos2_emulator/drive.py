"""``Epos2Emulator``: one emulated drive assembled from its parts (dictionary, CiA 402,
PDO engine, motor model), with power, NMT, frame dispatch and the outbox."""

import logging
import struct
from collections import deque

import canopen

from firmware.epos2 import cia402

from sim_plant.epos2_emulator import factory
from sim_plant.epos2_emulator.dictionary import (
    _READERS,
    INITIALISING,
    OPERATIONAL,
    PRE_OPERATIONAL,
    STOPPED,
    DictionaryMixin,
    EmulatorConfig,
)
from sim_plant.epos2_emulator.motor import FreeShaft, MotorMixin
from sim_plant.epos2_emulator.pdo_engine import PdoMixin
from sim_plant.epos2_emulator.state_machine import StateMachineMixin

log = logging.getLogger("sim_plant.epos2_emulator")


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


class Epos2Emulator(DictionaryMixin, StateMachineMixin, PdoMixin, MotorMixin):
    """One emulated EPOS2 (see module docstring)."""

    def __init__(self, shaft=None, config=None, eds_path=None, start_s=0.0, power_on=True):
        """``eds_path`` None: the EPOS2 70/10's factory dictionary (factory.py); an EDS
        path serves that file instead (a test of another drive's dictionary)."""
        self.cfg = config or EmulatorConfig()
        self.shaft = shaft if shaft is not None else FreeShaft(gear=self.cfg.gear)
        self.node_id = self.cfg.node_id
        self.now_s = float(start_s)
        self._outbox = []
        self.network = _LockstepNetwork(self)
        od = factory.build_dictionary(self.node_id) if eds_path is None else canopen.import_od(eds_path, self.node_id)
        self.node = canopen.LocalNode(self.node_id, od)
        self._od_cache = {}
        self._exp_dt = None
        self._exp_gain = 0.0
        self.runaway_mA = None  # fault injection (run_away): current driven whatever the setpoint
        self.network.add_node(self.node)
        # our own gated NMT and SDO handling replaces the library's subscriptions
        self.network.unsubscribe(0x600 + self.node_id, self.node.sdo.on_request)
        self.network.unsubscribe(0, self.node.nmt.on_command)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self._stored = {}  # parameters saved with 0x1010 (survive reset/power cycle)
        if self.cfg.setup == "studio":
            self._stored = self._studio_setup()
        self._bus = []  # frames of the current bus instant, delivered in arbitration order
        self._bus_t = None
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

    def _studio_setup(self):
        """The stored parameters of a drive the lab set up with EPOS Studio."""
        values = dict(factory.STUDIO_SETUP)
        values[(0x2210, 1)] = self.cfg.encoder_lines
        stored = {}
        for (index, sub), value in values.items():
            obj = self.node._find_object(index, sub)
            stored.setdefault(index, {})[sub] = obj.encode_raw(value)
        return stored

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

    @property
    def current_mA(self):
        """The motor current the current loop produces now [mA]."""
        return self._current_mA

    def on_write(self, callback):
        """Call ``callback(index, subindex, od, data)`` before every SDO download is
        stored; raising canopen's SdoAbortedError from it refuses the write (fault
        injection: a drive that aborts a download)."""
        self.node.add_write_callback(callback)

    def run_away(self, current_mA):
        """Fault injection: drive ``current_mA`` [mA] whatever the setpoint while enabled
        (None: follow the setpoint again)."""
        self.runaway_mA = current_mA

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
        self._consumers = {}  # producer node -> when its last heartbeat came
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
        """Feed one frame sent on the bus at ``t_s`` (virtual time advances to it first).

        Frames sent at the same instant compete for the bus: the drive receives them
        lowest COB-ID first (CAN arbitration), once time moves on (``advance``) or its
        answers are collected (``take_frames``). A SYNC (0x080) therefore overtakes an
        RPDO (0x200 + node) queued just before it, as on a real bus."""
        if self._bus and t_s > self._bus_t + 1e-12:
            self._settle_bus()
        if t_s > self.now_s + 1e-12:
            self.advance(t_s)
        if type(can_id) is not int or not 0 <= can_id <= 0x7FF:
            self._receive(can_id, data, t_s)  # counted as ignored there
            return
        self._bus.append((can_id, len(self._bus), bytes(data)))
        self._bus_t = max(t_s, self.now_s)

    def deliver(self):
        """Deliver the frames of the pending bus instant now (tests that look at the
        drive's state right after ``notify``)."""
        if self._bus:
            self._settle_bus()

    def _settle_bus(self):
        """Deliver the frames of the pending bus instant in arbitration order."""
        frames = self._bus
        self._bus = []
        frames.sort()
        for can_id, _, data in frames:
            self._receive(can_id, data, self._bus_t)

    def _receive(self, can_id, data, t_s):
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

    def _on_heartbeat(self, can_id, data):
        for node, _ in self._consumer_entries():
            if can_id == 0x700 + node and len(data) >= 1:
                self._consumers[node] = self.now_s
                return
        self.ignored_frames += 1

    def _consumer_entries(self):
        """(producer node, timeout in ms) of the active 0x1016 entries, until the OD changes."""
        entries = self._od_cache.get(-40)
        if entries is None:
            entries = []
            for sub in (1, 2):
                value = self._od(0x1016, sub)
                node, time_ms = (value >> 16) & 0x7F, value & 0xFFFF
                if node and time_ms:
                    entries.append((node, time_ms))
            entries = tuple(entries)
            self._od_cache[-40] = entries
        return entries

    # -- frames out ------------------------------------------------------------------
    def _emit(self, can_id, data):
        if not self.silent:
            self._outbox.append((self.now_s, can_id, bytes(data)))

    def take_frames(self):
        """Frames sent since the last call, as ``(t_s, can_id, data)``."""
        if self._bus:
            self._settle_bus()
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
