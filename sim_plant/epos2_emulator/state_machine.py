"""CiA 402 state machine of the emulated EPOS2: controlword transitions, statusword,
fault entry with EMCY and error history, and the reaction to a lost heartbeat that
0x6007 (abort connection option code, CiA 402) selects: 0 no action, 1 fault,
2 disable voltage, 3 quick stop; each reported with EMCY 0x8130 (REFERENCE.md)."""

from firmware.epos2 import cia402

from sim_plant.epos2_emulator.dictionary import EMCY_HEARTBEAT, OPERATIONAL, PRE_OPERATIONAL, STATUSWORD


class StateMachineMixin:
    """CiA 402 part of ``Epos2Emulator``."""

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

    def connection_lost(self):
        """A consumed heartbeat timed out (0x1016): EMCY 0x8130 and the 0x6007 reaction."""
        option = self._od(0x6007, 0)
        if option == 1:
            self.raise_fault(EMCY_HEARTBEAT)
            return
        # not a device fault: the error is reported (EMCY, register bit 4, history) and
        # the state machine does what the option says
        self.error_register |= 0x10
        self.error_history = ([EMCY_HEARTBEAT] + self.error_history)[:5]
        if self.nmt_state in (PRE_OPERATIONAL, OPERATIONAL):
            self.emcy_sent.append(EMCY_HEARTBEAT)
            self.node.emcy.send(EMCY_HEARTBEAT, self.error_register)
        s = self.state
        if option == 2 and s in (cia402.READY_TO_SWITCH_ON, cia402.SWITCHED_ON, cia402.OPERATION_ENABLED,
                                 cia402.QUICK_STOP_ACTIVE):
            self.state = cia402.SWITCH_ON_DISABLED
            self._current_mA = 0.0  # power stage off at once
            self._set_torque()
        elif option == 3 and s == cia402.OPERATION_ENABLED:
            self.state = cia402.QUICK_STOP_ACTIVE  # current ramps to zero (motor model)
        self._cw_result = None
