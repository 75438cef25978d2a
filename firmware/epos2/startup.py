"""Commissioning of an EPOS2: ``StartUp``, the object an ``Epos2Client`` holds (as
``client.startup``) to run the SDO script from NMT reset to Operation Enabled in
Current Mode, confirmed by the drive's own TPDO1, and the blocking ``commission``
helper. Outside the control tick; allocates freely. Also the result, phase and error
codes the client shares with it.

``StartUp`` keeps its own state (the script, the step it is at, why it failed) and
reads the client (its port, configuration, SDO client, heartbeat consumer, TPDO1
count and statusword); what commissioning changes in the client (phase, fault, the
tick's supervision) the client does itself when ``run`` returns DONE or FAILED."""

from firmware.compat import const
from firmware.ticks import ticks_diff
from firmware.epos2 import nmt, sdo, pdo, cia402, emcy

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


class StartUp:
    """Commissioning of one ``Epos2Client`` (see module docstring).

    ``script``: the steps of the last ``begin`` (tuples, kind first); ``step``: the
    index of the one running; ``error`` (ERR_*) and ``detail``: why it failed;
    ``controlword``: the word commissioning last brought the drive to.
    """

    def __init__(self, client):
        self.client = client
        self.script = []
        self.step = 0
        self.error = ERR_NONE
        self.detail = ""
        self.controlword = cia402.CW_DISABLE_VOLTAGE
        self._nmt = bytearray(2)
        self._started = False  # the running step has begun (its request is out)
        self._step_t0_us = 0
        self._t0_us = 0
        self._bootups_before = 0
        self._enable_last_cw = 0
        self._enable_reading = True
        self._confirm_count = 0
        self._confirm_sync_us = 0

    def begin(self, now_us):
        """Start the script from its first step at ``now_us``; returns BUSY."""
        self.script = build_script(self.client.config, self.client.node_id)
        self.step = 0
        self._started = False
        self._t0_us = now_us
        self.error = ERR_NONE
        self.detail = ""
        return BUSY

    def run(self, now_us):
        """Advance the script (the client has read its port); returns BUSY, DONE once
        it reached its end (the drive is confirmed enabled) or FAILED (see ``error``)."""
        timeout_us = self.client.config.start_up_timeout_us
        if ticks_diff(now_us, self._t0_us) > timeout_us:
            return self._fail(ERR_TIMEOUT, "start-up took longer than %d us" % timeout_us)
        # several steps may complete in one call (e.g. NMT then the first SDO request)
        for _ in range(4):
            if self.script[self.step][0] == _FINISH:
                self.controlword = cia402.CW_ENABLE_OPERATION
                return DONE
            r = self._run_step(now_us)
            if r != DONE:
                return r
        return BUSY

    def error_text(self):
        """The text "ok", or why commissioning failed ("NAME: detail")."""
        if self.error == ERR_NONE:
            return "ok"
        return "%s: %s" % (_ERR_NAMES[self.error], self.detail)

    def _fail(self, err, detail):
        # what the drive accepted before the failure, so nothing half-written goes
        # unreported (the drive itself is left disabled: 0x6040 = 0 came first, and
        # every later write() of a client that is not running sends the disable word)
        written = []
        for step in self.script[:self.step]:
            if step[0] == _WRITE:
                written.append("0x%04X:%02X" % (step[1], step[2]))
        self.error = err
        self.detail = "%s; written before it: %s" % (detail, " ".join(written) if written else "nothing")
        return FAILED

    def _next(self):
        self.step += 1
        self._started = False
        return DONE

    def _run_step(self, now_us):
        # one step of the script: DONE when it completed (the next one may run at once)
        step = self.script[self.step]
        kind = step[0]
        first = not self._started
        if first:
            self._started = True
            self._step_t0_us = now_us
        if kind == _NMT:
            return self._nmt_step(step)
        if kind == _WAIT_BOOTUP:
            return self._bootup_step(now_us)
        if kind == _WRITE:
            if first:
                return self._sdo_start(now_us, False, step[1], step[2], step[3], step[4])
            r = self._sdo_result(now_us)
            return self._next() if r == DONE else r
        if kind == _READ_EXPECT or kind == _READ_AT_LEAST:
            return self._read_step(now_us, step, first)
        if kind == _ENABLE:
            return self._enable_step(now_us, first)
        return self._confirm_step(now_us, first)  # _CONFIRM

    def _nmt_step(self, step):
        c = self.client
        st = nmt.send_command(c.port, self._nmt, step[1], c.node_id)
        if st < 0:
            return self._fail(ERR_SEND, "NMT 0x%02X not sent (port status %d)" % (step[1], st))
        if step[1] == nmt.CMD_RESET_NODE:
            self._bootups_before = c.heartbeat.bootups
        return self._next()

    def _bootup_step(self, now_us):
        c = self.client
        if c.heartbeat.bootups > self._bootups_before:
            return self._next()
        if ticks_diff(now_us, self._step_t0_us) > c.config.bootup_timeout_us:
            return self._fail(ERR_BOOTUP_TIMEOUT, "no boot-up from node %d" % c.node_id)
        return BUSY

    def _read_step(self, now_us, step, first):
        # _READ_EXPECT (value under a mask) or _READ_AT_LEAST (a lower bound)
        if first:
            return self._sdo_start(now_us, True, step[1], step[2], 0, 0)
        r = self._sdo_result(now_us)
        if r != DONE:
            return r
        value = self.client.sdo.value
        if step[0] == _READ_AT_LEAST:
            if value < step[3]:
                return self._fail(
                    ERR_UNEXPECTED_VALUE,
                    "0x%04X:%02X is %d, below the %d the controller needs" % (step[1], step[2], value, step[3]),
                )
        elif (value & step[3]) != step[4]:
            return self._fail(
                ERR_UNEXPECTED_VALUE,
                "0x%04X:%02X is 0x%X, expected 0x%X under mask 0x%X" % (step[1], step[2], value, step[4], step[3]),
            )
        return self._next()

    def _sdo_start(self, now_us, upload, index, sub, value, size):
        sdo_client = self.client.sdo
        if upload:
            st = sdo_client.upload(now_us, index, sub)
        else:
            st = sdo_client.download(now_us, index, sub, value, size)
        if st < 0:
            return self._fail(ERR_SEND, "SDO request 0x%04X:%02X not sent (port status %d)" % (index, sub, st))
        return BUSY

    def _sdo_result(self, now_us):
        sdo_client = self.client.sdo
        st = sdo_client.poll(now_us)
        if st == sdo.BUSY:
            return BUSY
        if st == sdo.DONE:
            return DONE
        return self._fail(ERR_SDO, sdo_client.describe())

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
        if not self._enable_reading:
            self._enable_reading = True
            return self._sdo_start(now_us, True, 0x6041, 0, 0, 0)
        c = self.client
        statusword = c.sdo.value
        state = cia402.state_of(statusword)
        if state == cia402.OPERATION_ENABLED:
            self.controlword = cia402.CW_ENABLE_OPERATION
            return self._next()
        if ticks_diff(now_us, self._step_t0_us) > c.config.enable_timeout_us:
            return self._fail(
                ERR_ENABLE_TIMEOUT,
                "drive stuck in %s (statusword 0x%04X, last EMCY %s)"
                % (cia402.state_name(state), statusword, emcy.fault_name(c.last_emcy)),
            )
        cw = cia402.next_controlword(state, self._enable_last_cw)
        self._enable_last_cw = cw
        self._enable_reading = False
        return self._sdo_start(now_us, False, 0x6040, 0, cw, 2)

    def _confirm_step(self, now_us, first):
        # The SDO answers said Operation Enabled; only a TPDO1 the drive sends after
        # that, in reply to our SYNC, counts. Meanwhile RPDO1 keeps the enable word
        # with zero current, as the tick will.
        c = self.client
        if first:
            self._confirm_count = c.tpdo_count
            self._confirm_sync_us = now_us
        elif c.tpdo_count != self._confirm_count:
            statusword = c.tpdo_statusword
            state = cia402.state_of(statusword)
            if state == cia402.OPERATION_ENABLED:
                return self._next()
            if state == cia402.FAULT or state == cia402.FAULT_REACTION_ACTIVE:
                return self._fail(ERR_ENABLE_TIMEOUT, "TPDO1 says %s (statusword 0x%04X, last EMCY %s)"
                                  % (cia402.state_name(state), statusword, emcy.fault_name(c.last_emcy)))
        if ticks_diff(now_us, self._step_t0_us) > c.config.enable_timeout_us:
            return self._confirm_timeout()
        if first or ticks_diff(now_us, self._confirm_sync_us) >= 1000:  # one SYNC per ms at most
            self._confirm_sync_us = now_us
            st = c.hold_enabled(now_us)
            if st < 0:
                return self._fail(ERR_SEND, "RPDO1/SYNC not sent (port status %d)" % st)
        return BUSY

    def _confirm_timeout(self):
        c = self.client
        if c.tpdo_count == self._confirm_count:
            return self._fail(ERR_ENABLE_TIMEOUT, "no TPDO1 from node %d after the NMT start" % c.node_id)
        statusword = c.tpdo_statusword
        return self._fail(ERR_ENABLE_TIMEOUT, "the SDO answer said Operation Enabled but TPDO1 says %s "
                          "(statusword 0x%04X)" % (cia402.state_name(cia402.state_of(statusword)), statusword))


def build_script(c, nid):
    """The commissioning steps for configuration ``c`` (an ``Epos2Config``) and node
    ``nid``: tuples, kind first (_NMT, _WAIT_BOOTUP, _READ_EXPECT, _WRITE, ...)."""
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
    return s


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
