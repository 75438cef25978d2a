"""Epos2Client: one Maxon EPOS2 in Current Mode over a CAN port.

Two parts with different rules:

* Commissioning (``start_up`` then ``start_up_step`` until it is not BUSY, or the
  blocking ``commission`` helper): NMT reset, identity check, SDO configuration and
  PDO mapping, fault reset and the CiA 402 sequence to Operation Enabled in Current
  Mode (-3), NMT start, and then the drive's own TPDO1 must say Operation Enabled
  (an SDO answer alone is never trusted). Outside the control tick; allocates freely.
* The control tick: ``read(now_us, meas)`` drains the port and decodes TPDO1/TPDO2,
  EMCY, heartbeat and boot-up into ``meas``; ``write(now_us, current_mA)`` sends RPDO1
  (controlword + 0x2030) and then SYNC; ``safe(now_us)`` sends zero current with the
  disable word at once. Allocation-free, no SDO, no exceptions; port errors are
  returned as negative statuses and a lost link latches a fault.

Any fault (EMCY, statusword FAULT, heartbeat or TPDO silence, boot-up while running,
lost link) is latched in ``fault`` and ``meas.drive_fault``; from then on ``write``
sends the safe frames only, until ``start_up`` commissions the drive again.

The link settings are ``Epos2Config`` (``firmware.epos2.config``, importable from here
too). The commissioning script lives in ``firmware.epos2.startup``: a ``StartUp`` object the
client holds (``client.startup``) and drives from ``start_up``/``start_up_step``; its
names (DONE, BUSY, FAILED, phases, ERR_*, ``commission``) are importable from here too.
"""

from firmware.compat import const
from firmware.ticks import ticks_add, ticks_diff
from firmware.epos2 import cob, nmt, sdo, pdo, cia402, emcy
from firmware.epos2.config import Epos2Config
from firmware.epos2.heartbeat import HeartbeatConsumer
from firmware.epos2.startup import (  # noqa: F401 (re-exported)
    BUSY,
    DONE,
    ERR_BOOTUP_TIMEOUT,
    ERR_ENABLE_TIMEOUT,
    ERR_NONE,
    ERR_SDO,
    ERR_SEND,
    ERR_TIMEOUT,
    ERR_UNEXPECTED_VALUE,
    FAILED,
    FAULTED,
    OFF,
    RUNNING,
    START_FAILED,
    STARTING,
    StartUp,
    commission,
)


_MAX_FRAMES = const(32)  # frames drained per read(): bounds the tick's work


class Epos2Client:
    """CANopen master for one EPOS2 on ``port`` (see module docstring)."""

    def __init__(self, port, config=None):
        if config is None:
            config = Epos2Config()
        self.port = port
        self.config = config
        nid = config.node_id
        self.node_id = nid
        self.sdo = sdo.SdoClient(port, nid, config.sdo_timeout_us)
        self.heartbeat = HeartbeatConsumer(config.heartbeat_timeout_us)
        self._init_frames(nid, config)
        self._init_state()
        self._init_torque_scale()
        self.startup = StartUp(self)

    def _init_frames(self, nid, config):
        # the COB-IDs this node answers on and the buffers of every frame the tick
        # sends or receives (allocated once: the tick allocates nothing)
        self._id_tpdo1 = cob.TPDO1 + nid
        self._id_tpdo2 = cob.TPDO2 + nid
        self._id_rpdo1 = cob.RPDO1 + nid
        self._id_emcy = cob.EMCY + nid
        self._id_hb = cob.HEARTBEAT + nid
        self._id_sdo = cob.SDO_TX + nid
        self._id_master_hb = cob.HEARTBEAT + config.master_node_id
        self._msg = [0, 0, bytearray(8)]
        self._rpdo = bytearray(8)
        self._sync = bytearray(1)
        self._mhb = bytearray(1)
        self._mhb[0] = nmt.STATE_OPERATIONAL
        self._master_hb_us = config.master_heartbeat_ms * 1000

    def _init_state(self):
        self.phase = OFF
        self.fault = 0
        self.last_emcy = 0  # last EMCY code seen (also during commissioning)
        self._running_us = 0  # when commissioning finished (grace for the NMT start)
        self._op_seen = 0  # an OPERATIONAL heartbeat was seen since then
        self._last_master_hb_us = 0
        self._last_tpdo_us = 0
        self._tpdo_armed = False
        self.tpdo_statusword = 0  # statusword of the last TPDO1 (start-up confirms from it)
        # counters for diagnostics (never reset in the tick)
        self.bad_frames = 0
        self.unknown_frames = 0
        self.send_errors = 0
        self.tpdo_count = 0

    @property
    def error(self):
        """Why commissioning failed (ERR_*; ERR_NONE while it did not)."""
        return self.startup.error

    @property
    def controlword(self):
        """The controlword commissioning last brought the drive to."""
        return self.startup.controlword

    # -- torque conversion -------------------------------------------------------
    def _init_torque_scale(self):
        # I[mA] = T_motor[uNm] / (k_t * 1000) = T * num // den with integers: den is
        # k_t in uNm/mA scaled by num, a power of ten chosen so that |T| * num stays
        # below 2**29 (a small int on the board) for torques up to the limit. The drive
        # speaks motor torque (firmware/config.py: the torque convention).
        uNm_per_mA = self.config.kt_Nm_per_A * 1000.0
        self._torque_max_uNm = int(self.config.current_limit_mA * uNm_per_mA) + 1
        num = 1
        while self._torque_max_uNm * num * 10 < (1 << 29):
            num *= 10
        if self._torque_max_uNm >= (1 << 29):
            raise ValueError("current_limit_mA x k_t too large for small-int torque")
        self._num = num
        self._den = int(uNm_per_mA * num + 0.5)
        self._half = self._den // 2

    def motor_torque_to_current_mA(self, motor_torque_uNm):
        """Motor current for a motor torque (uNm at the motor shaft): I = T / k_t,
        rounded half away from zero and clamped to +-current_limit_mA. Small-int
        arithmetic only."""
        t = motor_torque_uNm
        if t > self._torque_max_uNm:
            t = self._torque_max_uNm
        elif t < -self._torque_max_uNm:
            t = -self._torque_max_uNm
        if t >= 0:
            i = (t * self._num + self._half) // self._den
        else:
            i = -((-t * self._num + self._half) // self._den)
        return self._clamp(i)

    def _clamp(self, current_mA):
        lim = self.config.current_limit_mA
        if current_mA > lim:
            return lim
        if current_mA < -lim:
            return -lim
        return current_mA

    # -- control tick ------------------------------------------------------------
    def read(self, now_us, meas):
        """Drain up to 32 pending frames into ``meas``; supervise the link.

        Returns the number of frames handled. Sets ``meas.drive_fault``.
        """
        msg = self._msg
        n = 0
        while n < _MAX_FRAMES and self.port.recv_into(msg):
            self._dispatch(now_us, msg, meas)
            n += 1
        if self.phase == RUNNING:
            if self.heartbeat.lost(now_us):
                self._set_fault(emcy.DRIVE_SILENT)
            elif (
                self._tpdo_armed
                and self.config.tpdo_timeout_us > 0
                and ticks_diff(now_us, self._last_tpdo_us) > self.config.tpdo_timeout_us
            ):
                self._set_fault(emcy.DRIVE_SILENT)
        meas.drive_fault = self.fault
        return n

    def write(self, now_us, current_mA):
        """Send RPDO1 (enable word, clamped ``current_mA``) then SYNC.

        Not running (faulted, not commissioned): sends the safe frames instead.
        Returns 0 or the first negative port status.
        """
        if self.phase != RUNNING:
            return self.safe(now_us)
        if not self._tpdo_armed:  # TPDO supervision starts with the first SYNC we send
            self._tpdo_armed = True
            self._last_tpdo_us = now_us
        pdo.encode_rpdo1(self._rpdo, cia402.CW_ENABLE_OPERATION, self._clamp(current_mA))
        return self._send_cycle(now_us)

    def safe(self, now_us):
        """Zero current and the disable controlword, then SYNC so it applies now."""
        pdo.encode_rpdo1(self._rpdo, self.config.disable_controlword, 0)
        return self._send_cycle(now_us)

    def hold_enabled(self, now_us):
        """The enable controlword with zero current, then SYNC, while not yet running
        (start-up's confirmation: what the tick will send). Returns 0 or the first
        negative port status."""
        pdo.encode_rpdo1(self._rpdo, cia402.CW_ENABLE_OPERATION, 0)
        return self._send_cycle(now_us)

    def _send_cycle(self, now_us):
        s = self.port.send(self._id_rpdo1, self._rpdo, pdo.RPDO1_LEN)
        s2 = self.port.send(cob.SYNC, self._sync, 0)
        if s == 0:
            s = s2
        if self._master_hb_us > 0 and ticks_diff(now_us, self._last_master_hb_us) >= self._master_hb_us:
            self._last_master_hb_us = now_us
            s3 = self.port.send(self._id_master_hb, self._mhb, 1)
            if s == 0:
                s = s3
        if s < 0:
            self.send_errors += 1
            if s == -1:  # ports.ERR_LINK
                self._set_fault(emcy.CAN_LINK)
        return s

    def _set_fault(self, code):
        if self.fault == 0:
            self.fault = code
        if self.phase == RUNNING:
            self.phase = FAULTED

    def _dispatch(self, now_us, msg, meas):
        cid = msg[0]
        dlc = msg[1]
        data = msg[2]
        if dlc < 0 or dlc > 8:
            self.bad_frames += 1
            return
        if cid == self._id_tpdo1:
            if not pdo.decode_tpdo1(data, dlc, meas):
                self.bad_frames += 1
                return
            meas.stamp_us = now_us
            meas.valid = 1
            self.tpdo_statusword = meas.statusword
            self.tpdo_count += 1
            self._last_tpdo_us = now_us
            if self.phase == RUNNING:
                st = cia402.state_of(meas.statusword)
                if st == cia402.FAULT or st == cia402.FAULT_REACTION_ACTIVE:
                    self._set_fault(emcy.DRIVE_FAULT_STATE)
                elif st != cia402.OPERATION_ENABLED:
                    self._set_fault(emcy.DRIVE_DISABLED)
        elif cid == self._id_tpdo2:
            if not pdo.decode_tpdo2(data, dlc, meas):
                self.bad_frames += 1
        elif cid == self._id_emcy:
            code = emcy.decode(data, dlc)
            if code < 0:
                self.bad_frames += 1
            elif code != 0:
                self.last_emcy = code
                if self.phase == RUNNING:
                    self._set_fault(code)
        elif cid == self._id_hb:
            if dlc != 1:
                self.bad_frames += 1
                return
            if self.heartbeat.on_frame(now_us, data, dlc):
                if self.phase == RUNNING:
                    self._set_fault(emcy.DRIVE_REBOOTED)
            elif self.phase == RUNNING:
                if self.heartbeat.nmt_state == nmt.STATE_OPERATIONAL:
                    self._op_seen = 1
                elif self._op_seen or ticks_diff(now_us, self._running_us) > self.config.heartbeat_timeout_us:
                    # a heartbeat sent before the drive handled our NMT start still says
                    # pre-operational: only once it said operational is a change a fault
                    self._set_fault(emcy.DRIVE_NOT_OPERATIONAL)
        elif cid == self._id_sdo:
            self.sdo.on_frame(data, dlc)
        else:
            self.unknown_frames += 1

    # -- commissioning -----------------------------------------------------------
    def start_up(self, now_us):
        """Begin commissioning (clears a latched fault); then call ``start_up_step``."""
        self.phase = STARTING
        self.fault = 0
        self.last_emcy = 0
        self.heartbeat.disarm()
        return self.startup.begin(now_us)

    def start_up_step(self, now_us, meas):
        """Advance commissioning; returns BUSY, DONE or FAILED (see ``error_text``)."""
        if self.phase == RUNNING:
            return DONE
        if self.phase != STARTING:
            return FAILED
        self.read(now_us, meas)
        r = self.startup.run(now_us)
        if r == DONE:
            self._enter_running(now_us)
        elif r == FAILED:
            self.phase = START_FAILED
        return r

    def _enter_running(self, now_us):
        # commissioning confirmed the drive enabled: the tick takes over
        self.phase = RUNNING
        self._running_us = now_us
        self._op_seen = 0
        self.fault = 0
        self._tpdo_armed = False
        # the first write sends our heartbeat: the drive's consumer (0x1016) only starts
        # watching at the first one it hears, so it must come before any torque
        self._last_master_hb_us = ticks_add(now_us, -self._master_hb_us)
        if self.config.heartbeat_ms > 0 and self.config.heartbeat_timeout_us > 0:
            self.heartbeat.arm(now_us)

    def reset_fault(self):
        """Forget a latched fault; the drive stays safe until ``start_up`` again."""
        self.fault = 0
        if self.phase == FAULTED:
            self.phase = OFF

    def error_text(self):
        """Why commissioning failed (or the latched fault), for logs and the CLI."""
        if self.phase == FAULTED or (self.fault and self.phase != START_FAILED):
            return "fault %s (0x%X)" % (emcy.fault_name(self.fault), self.fault)
        return self.startup.error_text()
