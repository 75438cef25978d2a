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

Long module: one CANopen client whose commissioning sequence and cyclic path share the
node's state; on a board every extra module costs RAM for its own globals.
"""

from firmware.compat import const
from firmware.ticks import ticks_diff
from firmware.epos2 import cob, nmt, sdo, pdo, cia402, emcy
from firmware.epos2.heartbeat import HeartbeatConsumer

# start_up_step results
DONE = const(0)
BUSY = const(1)
FAILED = const(-1)

# phases
OFF = const(0)
STARTING = const(1)
RUNNING = const(2)
FAULTED = const(3)
START_FAILED = const(4)

# commissioning errors (``client.error``)
ERR_NONE = const(0)
ERR_SDO = const(1)  # an SDO transfer aborted, timed out or was malformed: see error_text()
ERR_BOOTUP_TIMEOUT = const(2)
ERR_UNEXPECTED_VALUE = const(3)  # identity or mode display not what we configured
ERR_ENABLE_TIMEOUT = const(4)  # the drive did not reach Operation Enabled in time
ERR_SEND = const(5)  # the port refused a frame
ERR_TIMEOUT = const(6)  # the whole start-up took longer than start_up_timeout_us

_ERR_NAMES = ("NONE", "SDO", "BOOTUP_TIMEOUT", "UNEXPECTED_VALUE", "ENABLE_TIMEOUT", "SEND", "TIMEOUT")

# script step kinds
_NMT = const(0)
_WAIT_BOOTUP = const(1)
_WRITE = const(2)
_READ_EXPECT = const(3)
_ENABLE = const(4)
_FINISH = const(5)
_READ_AT_LEAST = const(6)
_CONFIRM = const(7)

_INT16_MAX = const(32767)
_MAX_FRAMES = const(32)  # frames drained per read(): bounds the tick's work


class Epos2Config:
    """Drive link settings (units in names; floats only used at construction).

    ``current_limit_mA`` clamps every setpoint the client sends; ``output_current_mA``
    and ``continuous_current_mA`` (0x6410 sub2/sub1, 0 = leave the drive's value) are
    written at commissioning. ``heartbeat_ms`` is the drive's producer time (0x1017)
    and ``heartbeat_timeout_us`` the loss bound (0 = no heartbeat supervision);
    ``tpdo_timeout_us`` bounds the gap between TPDO1 frames while running, counted
    from the first ``write`` after commissioning (0 = off).
    ``master_heartbeat_ms`` > 0 makes the client produce its own heartbeat (node
    ``master_node_id``) and configures the drive to consume it (0x1016) with
    ``master_heartbeat_timeout_ms`` and to react by ``abort_connection_option`` (0x6007);
    0 leaves a drive that outlives a dead controller at its last current. The lab
    configuration (host/lab_config.py) turns it on by default; ``robbit run`` refuses
    to arm without it unless told otherwise.
    """

    def __init__(
        self,
        node_id=1,
        gear=2.4,
        kt_Nm_per_A=0.0534,
        current_limit_mA=4000,
        output_current_mA=0,
        continuous_current_mA=0,
        heartbeat_ms=10,
        heartbeat_timeout_us=35000,
        tpdo_timeout_us=20000,
        velocity_index=pdo.VELOCITY_ACTUAL,
        master_node_id=0x7F,
        master_heartbeat_ms=0,
        master_heartbeat_timeout_ms=100,
        sdo_timeout_us=100000,
        reset_node=True,
        bootup_timeout_us=5000000,
        enable_timeout_us=500000,
        start_up_timeout_us=10000000,
        vendor_id=0x000000FB,
        disable_controlword=cia402.CW_DISABLE_VOLTAGE,
        required_output_current_mA=0,
        abort_connection_option=1,
    ):
        if not 1 <= node_id <= 127:
            raise ValueError("node_id must be 1..127, got %d" % node_id)
        if not 0 < current_limit_mA <= _INT16_MAX:
            raise ValueError("current_limit_mA must be 1..32767, got %d" % current_limit_mA)
        if gear <= 0 or kt_Nm_per_A <= 0:
            raise ValueError("gear and kt_Nm_per_A must be positive")
        if velocity_index not in (pdo.VELOCITY_ACTUAL, pdo.VELOCITY_AVERAGED):
            raise ValueError("velocity_index must be 0x606C or 0x2028")
        if abort_connection_option not in (1, 2, 3):
            raise ValueError("abort_connection_option (0x6007) must be 1 fault, 2 disable voltage or 3 quick stop")
        self.node_id = node_id
        self.gear = gear
        self.kt_Nm_per_A = kt_Nm_per_A
        self.current_limit_mA = current_limit_mA
        self.output_current_mA = output_current_mA
        self.continuous_current_mA = continuous_current_mA
        self.heartbeat_ms = heartbeat_ms
        self.heartbeat_timeout_us = heartbeat_timeout_us
        self.tpdo_timeout_us = tpdo_timeout_us
        self.velocity_index = velocity_index
        self.master_node_id = master_node_id
        self.master_heartbeat_ms = master_heartbeat_ms
        self.master_heartbeat_timeout_ms = master_heartbeat_timeout_ms
        self.sdo_timeout_us = sdo_timeout_us
        self.reset_node = reset_node
        self.bootup_timeout_us = bootup_timeout_us
        self.enable_timeout_us = enable_timeout_us
        self.start_up_timeout_us = start_up_timeout_us
        self.vendor_id = vendor_id
        self.disable_controlword = disable_controlword
        # commissioning fails when the drive's output current limit (0x6410:02) is below
        # this (0: not checked), so that a configured torque is never silently clipped
        self.required_output_current_mA = required_output_current_mA
        # 0x6007, what the drive does when it loses our heartbeat (CiA 402): 1 fault
        # (current off, EMCY 0x8130 in the error history, a fault reset needed), 2
        # disable voltage, 3 quick stop; "no action" is never written
        self.abort_connection_option = abort_connection_option


class Epos2Client:
    """CANopen master for one EPOS2 on ``port`` (see module docstring)."""

    def __init__(self, port, config=None):
        if config is None:
            config = Epos2Config()
        self.port = port
        self.config = config
        self._running_us = 0  # when commissioning finished (grace for the NMT start)
        self._op_seen = 0  # an OPERATIONAL heartbeat was seen since then
        nid = config.node_id
        self.node_id = nid
        self.sdo = sdo.SdoClient(port, nid, config.sdo_timeout_us)
        self.heartbeat = HeartbeatConsumer(config.heartbeat_timeout_us)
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
        self._nmt = bytearray(2)
        self._mhb = bytearray(1)
        self._mhb[0] = nmt.STATE_OPERATIONAL
        self._master_hb_us = config.master_heartbeat_ms * 1000
        self._last_master_hb_us = 0
        self._last_tpdo_us = 0
        self._tpdo_armed = False
        self.phase = OFF
        self.fault = 0
        self.last_emcy = 0  # last EMCY code seen (also during commissioning)
        self.error = ERR_NONE
        self._error_detail = ""
        self.controlword = cia402.CW_DISABLE_VOLTAGE
        # counters for diagnostics (never reset in the tick)
        self.bad_frames = 0
        self.unknown_frames = 0
        self.send_errors = 0
        self.tpdo_count = 0
        self._tpdo_sw = 0  # statusword of the last TPDO1 (start-up confirms from it)
        self._confirm_count = 0
        self._confirm_sync_us = 0
        self._script = []
        self._step = 0
        self._step_started = False
        self._step_t0_us = 0
        self._start_t0_us = 0
        self._bootups_before = 0
        self._enable_last_cw = 0
        self._enable_reading = True
        self._init_torque_scale()

    # -- torque conversion -------------------------------------------------------
    def _init_torque_scale(self):
        # I[mA] = T[uNm] / (gear * k_t * 1000) = T * num // den with integers: den is
        # gear * k_t in uNm/mA scaled by num, a power of ten chosen so that |T| * num
        # stays below 2**29 (a small int on the board) for torques up to the limit.
        uNm_per_mA = self.config.gear * self.config.kt_Nm_per_A * 1000.0
        self._torque_max_uNm = int(self.config.current_limit_mA * uNm_per_mA) + 1
        num = 1
        while self._torque_max_uNm * num * 10 < (1 << 29):
            num *= 10
        if self._torque_max_uNm >= (1 << 29):
            raise ValueError("current_limit_mA x gear x k_t too large for small-int torque")
        self._num = num
        self._den = int(uNm_per_mA * num + 0.5)
        self._half = self._den // 2

    def torque_to_current_mA(self, torque_uNm):
        """Motor current for a flywheel torque: I = T / (gear * k_t), rounded half away
        from zero and clamped to +-current_limit_mA. Small-int arithmetic only."""
        t = torque_uNm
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
            self._tpdo_sw = meas.statusword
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
        c = self.config
        nid = self.node_id
        s = []
        if c.reset_node:
            s.append((_NMT, nmt.CMD_RESET_NODE))
            s.append((_WAIT_BOOTUP,))
        else:
            s.append((_NMT, nmt.CMD_PRE_OPERATIONAL))
        s.append((_READ_EXPECT, 0x1000, 0, 0xFFFF, 0x0192))  # CiA 402 device profile
        if c.vendor_id is not None:
            s.append((_READ_EXPECT, 0x1018, 1, 0xFFFFFFFF, c.vendor_id))
        s.append((_WRITE, 0x6040, 0, cia402.CW_DISABLE_VOLTAGE, 2))
        s.append((_WRITE, 0x6060, 0, cia402.MODE_CURRENT, 1))
        if c.continuous_current_mA:
            s.append((_WRITE, 0x6410, 1, c.continuous_current_mA, 2))
        if c.output_current_mA:
            s.append((_WRITE, 0x6410, 2, c.output_current_mA, 2))
        if c.required_output_current_mA:
            # the drive's own output limit must allow the current the controller commands
            s.append((_READ_AT_LEAST, 0x6410, 2, c.required_output_current_mA))
        s.append((_WRITE, 0x2030, 0, 0, 2))
        s.append((_WRITE, 0x1017, 0, c.heartbeat_ms, 2))
        if c.master_heartbeat_ms > 0:
            s.append((_WRITE, 0x6007, 0, c.abort_connection_option, 2))
            s.append((_WRITE, 0x1016, 1, (c.master_node_id << 16) | c.master_heartbeat_timeout_ms, 4))
        for index, sub, value, size in pdo.mapping_script(nid, c.velocity_index):
            s.append((_WRITE, index, sub, value, size))
        s.append((_READ_EXPECT, 0x6061, 0, 0xFF, cia402.MODE_CURRENT & 0xFF))
        s.append((_ENABLE,))
        s.append((_NMT, nmt.CMD_START))
        s.append((_CONFIRM,))
        s.append((_FINISH,))
        self._script = s
        self._step = 0
        self._step_started = False
        self._start_t0_us = now_us
        self.phase = STARTING
        self.fault = 0
        self.last_emcy = 0
        self.error = ERR_NONE
        self._error_detail = ""
        self.heartbeat.disarm()
        return BUSY

    def start_up_step(self, now_us, meas):
        """Advance commissioning; returns BUSY, DONE or FAILED (see ``error_text``)."""
        if self.phase == RUNNING:
            return DONE
        if self.phase != STARTING:
            return FAILED
        self.read(now_us, meas)
        if ticks_diff(now_us, self._start_t0_us) > self.config.start_up_timeout_us:
            return self._fail(ERR_TIMEOUT, "start-up took longer than %d us" % self.config.start_up_timeout_us)
        # several steps may complete in one call (e.g. NMT then the first SDO request)
        for _ in range(4):
            r = self._run_step(now_us)
            if r != DONE:
                return r
            if self.phase == RUNNING:
                return DONE
        return BUSY

    def _fail(self, err, detail):
        self.error = err
        self._error_detail = detail
        self.phase = START_FAILED
        return FAILED

    def _next(self):
        self._step += 1
        self._step_started = False
        return DONE

    def _run_step(self, now_us):
        step = self._script[self._step]
        kind = step[0]
        first = not self._step_started
        if first:
            self._step_started = True
            self._step_t0_us = now_us
        if kind == _NMT:
            st = nmt.send_command(self.port, self._nmt, step[1], self.node_id)
            if st < 0:
                return self._fail(ERR_SEND, "NMT 0x%02X not sent (port status %d)" % (step[1], st))
            if step[1] == nmt.CMD_RESET_NODE:
                self._bootups_before = self.heartbeat.bootups
            return self._next()
        if kind == _WAIT_BOOTUP:
            if self.heartbeat.bootups > self._bootups_before:
                return self._next()
            if ticks_diff(now_us, self._step_t0_us) > self.config.bootup_timeout_us:
                return self._fail(ERR_BOOTUP_TIMEOUT, "no boot-up from node %d" % self.node_id)
            return BUSY
        if kind == _WRITE:
            if first:
                return self._sdo_start(now_us, False, step[1], step[2], step[3], step[4])
            r = self._sdo_result(now_us)
            return self._next() if r == DONE else r
        if kind == _READ_AT_LEAST:
            if first:
                return self._sdo_start(now_us, True, step[1], step[2], 0, 0)
            r = self._sdo_result(now_us)
            if r != DONE:
                return r
            if self.sdo.value < step[3]:
                return self._fail(
                    ERR_UNEXPECTED_VALUE,
                    "0x%04X:%02X is %d, below the %d the controller needs"
                    % (step[1], step[2], self.sdo.value, step[3]),
                )
            return self._next()
        if kind == _READ_EXPECT:
            if first:
                return self._sdo_start(now_us, True, step[1], step[2], 0, 0)
            r = self._sdo_result(now_us)
            if r != DONE:
                return r
            if (self.sdo.value & step[3]) != step[4]:
                return self._fail(
                    ERR_UNEXPECTED_VALUE,
                    "0x%04X:%02X is 0x%X, expected 0x%X under mask 0x%X"
                    % (step[1], step[2], self.sdo.value, step[4], step[3]),
                )
            return self._next()
        if kind == _ENABLE:
            return self._enable_step(now_us, first)
        if kind == _CONFIRM:
            return self._confirm_step(now_us, first)
        # _FINISH
        self.phase = RUNNING
        self._running_us = now_us
        self._op_seen = 0
        self.fault = 0
        self.controlword = cia402.CW_ENABLE_OPERATION
        self._tpdo_armed = False
        self._last_master_hb_us = now_us
        if self.config.heartbeat_ms > 0 and self.config.heartbeat_timeout_us > 0:
            self.heartbeat.arm(now_us)
        return DONE

    def _sdo_start(self, now_us, upload, index, sub, value, size):
        if upload:
            st = self.sdo.upload(now_us, index, sub)
        else:
            st = self.sdo.download(now_us, index, sub, value, size)
        if st < 0:
            return self._fail(ERR_SEND, "SDO request 0x%04X:%02X not sent (port status %d)" % (index, sub, st))
        return BUSY

    def _sdo_result(self, now_us):
        st = self.sdo.poll(now_us)
        if st == sdo.BUSY:
            return BUSY
        if st == sdo.DONE:
            return DONE
        return self._fail(ERR_SDO, self.sdo.describe())

    def _enable_step(self, now_us, first):
        # Alternate: read the statusword, then write the controlword that moves the
        # drive one step on (fault reset included) until Operation Enabled.
        if first:
            self._enable_reading = True
            self._enable_last_cw = cia402.CW_DISABLE_VOLTAGE
            return self._sdo_start(now_us, True, 0x6041, 0, 0, 0)
        r = self._sdo_result(now_us)
        if r != DONE:
            return r
        if self._enable_reading:
            state = cia402.state_of(self.sdo.value)
            if state == cia402.OPERATION_ENABLED:
                self.controlword = cia402.CW_ENABLE_OPERATION
                return self._next()
            if ticks_diff(now_us, self._step_t0_us) > self.config.enable_timeout_us:
                return self._fail(
                    ERR_ENABLE_TIMEOUT,
                    "drive stuck in %s (statusword 0x%04X, last EMCY %s)"
                    % (cia402.state_name(state), self.sdo.value, emcy.fault_name(self.last_emcy)),
                )
            cw = cia402.next_controlword(state, self._enable_last_cw)
            self._enable_last_cw = cw
            self._enable_reading = False
            return self._sdo_start(now_us, False, 0x6040, 0, cw, 2)
        self._enable_reading = True
        return self._sdo_start(now_us, True, 0x6041, 0, 0, 0)

    def _confirm_step(self, now_us, first):
        # The SDO answers said Operation Enabled; only a TPDO1 the drive sends after
        # that, in reply to our SYNC, counts. Meanwhile RPDO1 keeps the enable word
        # with zero current, as the tick will.
        if first:
            self._confirm_count = self.tpdo_count
            self._confirm_sync_us = now_us
        elif self.tpdo_count != self._confirm_count:
            state = cia402.state_of(self._tpdo_sw)
            if state == cia402.OPERATION_ENABLED:
                return self._next()
            if state == cia402.FAULT or state == cia402.FAULT_REACTION_ACTIVE:
                return self._fail(ERR_ENABLE_TIMEOUT, "TPDO1 says %s (statusword 0x%04X, last EMCY %s)"
                                  % (cia402.state_name(state), self._tpdo_sw, emcy.fault_name(self.last_emcy)))
        if ticks_diff(now_us, self._step_t0_us) > self.config.enable_timeout_us:
            if self.tpdo_count == self._confirm_count:
                return self._fail(ERR_ENABLE_TIMEOUT, "no TPDO1 from node %d after the NMT start" % self.node_id)
            return self._fail(ERR_ENABLE_TIMEOUT, "the SDO answer said Operation Enabled but TPDO1 says %s "
                              "(statusword 0x%04X)" % (cia402.state_name(cia402.state_of(self._tpdo_sw)),
                                                       self._tpdo_sw))
        if first or ticks_diff(now_us, self._confirm_sync_us) >= 1000:  # one SYNC per ms at most
            self._confirm_sync_us = now_us
            pdo.encode_rpdo1(self._rpdo, cia402.CW_ENABLE_OPERATION, 0)
            st = self._send_cycle(now_us)
            if st < 0:
                return self._fail(ERR_SEND, "RPDO1/SYNC not sent (port status %d)" % st)
        return BUSY

    def reset_fault(self):
        """Forget a latched fault; the drive stays safe until ``start_up`` again."""
        self.fault = 0
        if self.phase == FAULTED:
            self.phase = OFF

    def error_text(self):
        """Why commissioning failed (or the latched fault), for logs and the CLI."""
        if self.phase == FAULTED or (self.fault and self.phase != START_FAILED):
            return "fault %s (0x%X)" % (emcy.fault_name(self.fault), self.fault)
        if self.error == ERR_NONE:
            return "ok"
        return "%s: %s" % (_ERR_NAMES[self.error], self._error_detail)


def commission(client, clock, meas, poll=None):
    """Blocking start-up for commissioning scripts and tests (never in the loop).

    ``clock.ticks_us()`` gives time; ``poll(now_us)`` is called between steps (sleep,
    pump an emulator, ...). Returns DONE or FAILED.
    """
    client.start_up(clock.ticks_us())
    while True:
        now = clock.ticks_us()
        r = client.start_up_step(now, meas)
        if r != BUSY:
            return r
        if poll is not None:
            poll(now)
