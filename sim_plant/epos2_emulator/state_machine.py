# cython: annotation_typing=False
"""CiA 402 state machine of the emulated EPOS2 (``StateMachine``, a part of
``Epos2Emulator``): controlword transitions, statusword, the mode of operation, fault
entry with EMCY and error history, and the reaction to a lost heartbeat that 0x6007
(abort connection option code, CiA 402) selects: 0 no action, 1 fault, 2 disable
voltage, 3 quick stop; each reported with EMCY 0x8130 (REFERENCE.md).

It serves 0x6041, 0x6061, 0x1001 and 0x1003 and takes the writes of 0x6040, 0x6060
and 0x1003 through the dictionary's registries; it refuses motor and sensor data
(0x6410, 0x6402, 0x2210) while the power stage is enabled. It switches the power
stage off through the motor model it is given.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

from collections.abc import Callable

from canopen.sdo import SdoAbortedError

from firmware.epos2 import cia402

from sim_plant.epos2_emulator.dictionary import (
    ABORT_DEVICE_STATE,
    ABORT_VALUE_RANGE,
    EMCY_HEARTBEAT,
    STATUSWORD,
    SUPPORTED_MODES,
    DriveDictionary,
    EmulatorConfig,
)
from sim_plant.epos2_emulator.motor import MotorModel

# error register (0x1001) bit of an EMCY code's class (its top hex digit); 0x80 other
_ERROR_BITS = {0x2: 0x02, 0x3: 0x04, 0x4: 0x08, 0x8: 0x10}


class StateMachine:
    """CiA 402 device control of one emulated drive (see module docstring).

    ``state`` (cia402 state), ``controlword`` (last applied), ``mode`` (0x6060),
    ``fault_code`` (the EMCY code of the present fault, 0 none), ``error_register``
    (0x1001), ``error_history`` (0x1003, newest first, at most 5),
    ``fault_reaction_until_s`` (when FAULT REACTION ACTIVE ends, None when not in it).
    ``send_emcy(code, error_register)`` reports an error; ``reset_emcy(0)`` reports
    its end (the fault reset).
    """

    def __init__(self, cfg: EmulatorConfig, dictionary: DriveDictionary, motor: MotorModel,
                 send_emcy: Callable[[int, int], None], reset_emcy: Callable[[int], None]) -> None:
        self.cfg = cfg
        self.motor = motor
        self._od = dictionary.value
        self._send_emcy = send_emcy
        self._reset_emcy = reset_emcy
        self.reset(0)
        dictionary.readers.update({0x6041: self.read_statusword, 0x6061: self.read_mode,
                                   0x1001: self.read_error_register})
        dictionary.array_readers[0x1003] = self.read_error_history
        writers = dictionary.writers
        writers[0x6040] = self._write_controlword
        writers[0x6060] = self._write_mode
        writers[0x1003] = self._write_error_history
        for index in (0x6410, 0x6402, 0x2210):
            writers[index] = self._refuse_when_enabled
        dictionary.direct_writers[0x6040] = self.apply_raw_controlword

    def reset(self, mode: int) -> None:
        """Power-on state: switch-on disabled, no fault, the mode ``mode`` (0x6060's default)."""
        self.state = cia402.SWITCH_ON_DISABLED
        self.controlword = 0
        self._cw_result = None  # the state the last controlword led to
        self.mode = mode
        self.fault_code = 0
        self.error_register = 0
        self.error_history: list[int] = []
        self.fault_reaction_until_s: float | None = None

    # -- controlword -----------------------------------------------------------------
    def apply_controlword(self, cw: int) -> None:
        """Apply controlword ``cw`` (SDO or RPDO): the CiA 402 transition it asks for."""
        # RPDO1 brings the same word every millisecond. A word that changed nothing when
        # it was last applied, in the state it left, changes nothing again: skip it. (A
        # word that did change the state is applied again in full: in FAULT only bit 7
        # counts, so 0x86 resets the fault and only its repeat shuts down.)
        if cw == self.controlword and self.state == self._cw_result:
            return
        before = self.state
        self._controlword_transition(cw)
        self._cw_result = self.state if self.state == before else None

    def apply_raw_controlword(self, raw: bytes) -> None:
        """``apply_controlword`` of the little-endian bytes an RPDO carries."""
        self.apply_controlword(int.from_bytes(raw, "little"))

    def _controlword_transition(self, cw):
        prev = self.controlword
        self.controlword = cw
        s = self.state
        if s == cia402.FAULT:
            if cw & 0x80 and not prev & 0x80:
                self.fault_code = 0
                self.error_register = 0
                self.state = cia402.SWITCH_ON_DISABLED
                self._reset_emcy(0)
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
            self.motor.zero_current()  # power stage off

    # -- the objects it serves -------------------------------------------------------
    @property
    def statusword(self) -> int:
        """0x6041: the EPOS2's statusword of the present state."""
        return STATUSWORD[self.state]

    def read_statusword(self) -> int:
        """0x6041 (the ``statusword``), as a reader."""
        return STATUSWORD[self.state]

    def read_mode(self) -> int:
        """0x6061, modes of operation display."""
        return self.mode

    def read_error_register(self) -> int:
        """0x1001, the error register."""
        return self.error_register

    def read_error_history(self, subindex: int) -> int:
        """0x1003: sub 0 the number of errors, sub n the n-th newest (0 beyond)."""
        if subindex == 0:
            return len(self.error_history)
        return self.error_history[subindex - 1] if subindex <= len(self.error_history) else 0

    def _write_controlword(self, index, subindex, value):
        self.apply_controlword(value)

    def _write_mode(self, index, subindex, value):
        if value not in SUPPORTED_MODES:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        self.mode = value

    def _write_error_history(self, index, subindex, value):
        if value != 0:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        self.error_history = []

    def _refuse_when_enabled(self, index, subindex, value):
        if self.state == cia402.OPERATION_ENABLED:
            raise SdoAbortedError(ABORT_DEVICE_STATE)  # motor/sensor data with the stage enabled

    # -- faults ----------------------------------------------------------------------
    def raise_fault(self, code: int, now_s: float) -> None:
        """Enter FAULT REACTION ACTIVE at ``now_s`` [s], FAULT after ``cfg.fault_reaction_s``,
        with an EMCY of ``code`` (also for injected faults)."""
        if self.state in (cia402.FAULT, cia402.FAULT_REACTION_ACTIVE):
            return
        bits = 0x01
        bits |= _ERROR_BITS.get(code >> 12, 0x80)
        self.error_register |= bits
        self.fault_code = code
        self.error_history = ([code] + self.error_history)[:5]
        self.state = cia402.FAULT_REACTION_ACTIVE
        self.fault_reaction_until_s = now_s + self.cfg.fault_reaction_s
        self.motor.zero_torque()
        self._send_emcy(code, self.error_register)

    def end_fault_reaction(self) -> None:
        """The fault reaction is over (``fault_reaction_until_s`` came): FAULT."""
        self.fault_reaction_until_s = None
        self.state = cia402.FAULT

    def connection_lost(self, now_s: float) -> None:
        """A consumed heartbeat timed out (0x1016) at ``now_s`` [s]: EMCY 0x8130 and the
        0x6007 reaction."""
        option = self._od(0x6007, 0)
        if option == 1:
            self.raise_fault(EMCY_HEARTBEAT, now_s)
            return
        # not a device fault: the error is reported (EMCY, register bit 4, history) and
        # the state machine does what the option says
        self.error_register |= 0x10
        self.error_history = ([EMCY_HEARTBEAT] + self.error_history)[:5]
        self._send_emcy(EMCY_HEARTBEAT, self.error_register)
        s = self.state
        if option == 2 and s in (cia402.READY_TO_SWITCH_ON, cia402.SWITCHED_ON, cia402.OPERATION_ENABLED,
                                 cia402.QUICK_STOP_ACTIVE):
            self.state = cia402.SWITCH_ON_DISABLED
            self.motor.zero_torque()  # power stage off at once
        elif option == 3 and s == cia402.OPERATION_ENABLED:
            self.state = cia402.QUICK_STOP_ACTIVE  # current ramps to zero (motor model)
        self._cw_result = None
