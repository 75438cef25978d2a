# cython: annotation_typing=False
"""``Epos2Emulator``: one emulated drive composed of its parts (``dictionary``,
``state_machine`` (CiA 402), ``pdo`` engine, ``motor`` model, ``heartbeat``), with
power, NMT, frame dispatch, virtual time and the outbox.

The parts know each other only through what they are given: the dictionary's
registries (each part serves and takes its own objects there), the drive's ``emit``
and clock, and the motor model the state machine switches off. The per-substep and
per-frame paths keep the parts' bound methods and the dictionary's cache at hand, so
the composition costs no more calls than the one object it replaced.

(``annotation_typing=False``: see dictionary.py.)
"""

from __future__ import annotations

import logging
from typing import Any

from sim_plant.epos2_emulator.dictionary import (
    INITIALISING,
    OPERATIONAL,
    PRE_OPERATIONAL,
    STOPPED,
    DriveDictionary,
    EmulatorConfig,
)
from sim_plant.epos2_emulator.heartbeat import Heartbeat
from sim_plant.epos2_emulator.motor import FreeShaft, MotorModel
from sim_plant.epos2_emulator.network import LockstepNetwork, serve_sdo_request
from sim_plant.epos2_emulator.pdo_engine import PdoEngine
from sim_plant.epos2_emulator.state_machine import StateMachine

log = logging.getLogger("sim_plant.epos2_emulator")


class Epos2Emulator:
    """One emulated EPOS2 (see the package and module docstrings).

    Parts: ``dictionary`` (``DriveDictionary``; ``node`` is its LocalNode),
    ``state_machine`` (``StateMachine``), ``pdo`` (``PdoEngine``), ``motor``
    (``MotorModel``; ``shaft`` is its shaft), ``heartbeat`` (``Heartbeat``).
    Own state: ``now_s`` (virtual time [s]), ``silent`` (powered off), ``nmt_state``,
    ``emcy_sent`` (the EMCY codes sent), ``frames_in``, ``internal_errors``
    (exceptions caught in handlers: a test asserts 0).
    """

    def __init__(self, shaft: Any = None, config: EmulatorConfig | None = None, eds_path: str | None = None,
                 start_s: float = 0.0, power_on: bool = True) -> None:
        """``eds_path`` None: the EPOS2 70/10's factory dictionary (factory.py); an EDS
        path serves that file instead (a test of another drive's dictionary)."""
        self.cfg = cfg = config or EmulatorConfig()
        self.shaft = shaft if shaft is not None else FreeShaft(gear=cfg.gear)
        self.node_id = cfg.node_id
        self.now_s = float(start_s)
        self._outbox: list[tuple[float, int, bytes]] = []
        self.silent = True  # powered off: sends nothing, hears nothing
        self.nmt_state = INITIALISING
        self._assemble(eds_path)
        # frames of the current bus instant, delivered in arbitration order
        self._bus: list[tuple[int, int, bytes]] = []
        self._bus_t = 0.0  # the instant of the frames in _bus [s] (read only while there are some)
        self.frames_in = 0
        self._ignored = 0
        self.internal_errors = 0
        self.emcy_sent: list[int] = []
        self._boot_at_s: float | None = None
        self._reset_drive()
        if power_on:
            self.power_on(start_s)

    def _assemble(self, eds_path):
        # the parts, each given what it needs of the others
        cfg = self.cfg
        nid = self.node_id
        self.dictionary = d = DriveDictionary(nid, eds_path, cfg.setup, cfg.encoder_lines)
        self.node = d.node
        self.network = LockstepNetwork(self._emit)
        self.network.add_node(self.node)
        # our own gated NMT and SDO handling replaces the library's subscriptions
        self.network.unsubscribe(0x600 + nid, self.node.sdo.on_request)
        self.network.unsubscribe(0, self.node.nmt.on_command)
        self.motor = MotorModel(cfg, self.shaft, d)
        self.state_machine = sm = StateMachine(cfg, d, self.motor, self._send_emcy, self.node.emcy.reset)
        self.motor.on_overcurrent = sm.raise_fault
        self.pdo = PdoEngine(d, self._emit, nid, self._nmt)
        self.heartbeat = Heartbeat(d, self._emit, nid, self._clock)
        # the frame and substep paths: the dictionary's cache and the parts' methods at hand
        self._cache = d.cache
        self._od = d.value
        self._on_sync = self.pdo.on_sync
        self._on_rpdo = self.pdo.on_rpdo
        self._event_tpdos = self.pdo.event_tpdos
        self._motor_step = self.motor.step

    def _nmt(self):
        return self.nmt_state

    def _clock(self):
        return self.now_s

    # -- the parts' state, as the harness and the tests read it ----------------------
    @property
    def state(self) -> int:
        """The CiA 402 state (``firmware.epos2.cia402``)."""
        return self.state_machine.state

    @property
    def statusword(self) -> int:
        """0x6041, the EPOS2's statusword."""
        return self.state_machine.statusword

    @property
    def mode(self) -> int:
        """0x6060, the mode of operation (-3: current mode)."""
        return self.state_machine.mode

    @property
    def fault_code(self) -> int:
        """The EMCY code of the present fault (0: none)."""
        return self.state_machine.fault_code

    @property
    def error_history(self) -> list[int]:
        """0x1003, the EMCY codes of the last errors, newest first."""
        return self.state_machine.error_history

    @property
    def setpoint_mA(self) -> int:
        """0x2030, the current setpoint [mA]."""
        return self.motor.setpoint_mA

    @property
    def current_mA(self) -> float:
        """The motor current the current loop produces now [mA]."""
        return self.motor.current_mA

    @property
    def runaway_mA(self) -> float | None:
        """The current driven whatever the setpoint (``run_away``), or None."""
        return self.motor.runaway_mA

    @property
    def ignored_frames(self) -> int:
        """Frames the drive did not act on (malformed, not for it, not in its NMT state)."""
        return self._ignored + self.pdo.ignored_frames

    # -- fault injection -------------------------------------------------------------
    def raise_fault(self, code: int) -> None:
        """Enter FAULT REACTION ACTIVE -> FAULT with EMCY ``code`` now."""
        self.state_machine.raise_fault(code, self.now_s)

    inject_fault = raise_fault

    def on_write(self, callback: Any) -> None:
        """Call ``callback(index, subindex, od, data)`` before every SDO download is
        stored; raising canopen's SdoAbortedError from it refuses the write (fault
        injection: a drive that aborts a download)."""
        self.node.add_write_callback(callback)

    def run_away(self, current_mA: float | None) -> None:
        """Fault injection: drive ``current_mA`` [mA] whatever the setpoint while enabled
        (None: follow the setpoint again)."""
        self.motor.runaway_mA = current_mA

    # -- power, NMT ------------------------------------------------------------------
    def power_on(self, t_s: float | None = None) -> None:
        """Boot: the boot-up message follows after ``boot_delay_s``."""
        if t_s is not None:
            self.advance(t_s)
        self.silent = False
        self.nmt_state = INITIALISING
        self.dictionary.load_stored()
        self._reset_drive()
        self._boot_at_s = self.now_s + self.cfg.boot_delay_s
        if self.cfg.boot_delay_s <= 0:
            self._boot()

    def power_off(self) -> None:
        """The drive goes silent (cable pulled / supply lost)."""
        self.silent = True
        self._outbox.clear()  # frames not yet on the wire die with the drive
        self._boot_at_s = None
        self.motor.zero_torque()

    def reboot(self, t_s: float | None = None) -> None:
        """Power cycle: a boot-up message mid-run."""
        self.power_off()
        self.power_on(t_s)

    def _boot(self):
        self._boot_at_s = None
        self._cache.clear()
        self.nmt_state = PRE_OPERATIONAL
        self._emit(0x700 + self.node_id, b"\x00")
        self.heartbeat.start(self.now_s)
        if self.cfg.powerup_fault:
            self.raise_fault(self.cfg.powerup_fault)

    def _reset_drive(self):
        self._cache.clear()
        self.state_machine.reset(int(self.node.object_dictionary[0x6060].default))
        self.motor.reset(self.now_s)
        self.heartbeat.reset()
        self.pdo.reset()

    def _nmt_command(self, data):
        if len(data) != 2:
            self._ignored += 1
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
            self.dictionary.reset_communication()
            self.pdo.drop_pending()
            self.nmt_state = INITIALISING
            self._boot()
        else:
            self._ignored += 1

    def _send_emcy(self, code, error_register):
        # the state machine reports an error: EMCY only in PRE-OPERATIONAL / OPERATIONAL
        if self.nmt_state in (PRE_OPERATIONAL, OPERATIONAL):
            self.emcy_sent.append(code)
            self.node.emcy.send(code, error_register)

    # -- time ------------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        """Run the drive model up to virtual time ``t_s`` [s] (earlier times are ignored);
        the frames of an earlier bus instant are delivered first."""
        if self._bus and t_s > self._bus_t + 1e-12:
            self._settle_bus()
        substep_s = self.cfg.substep_s
        step = self._step_model
        motor = self.motor
        while self.now_s < t_s - 1e-12:
            now = self.now_s
            dt = min(substep_s, t_s - now)
            # end a substep on the velocity sample instant, as the drive samples on its
            # own clock: an irregular real-time step must not stretch the window
            to_sample = motor.next_sample_s - now
            if 1e-9 < to_sample < dt:
                dt = to_sample
            self.now_s = now + dt
            step(dt)
        if self.nmt_state == OPERATIONAL and not self.silent:
            self._event_tpdos()

    def _step_model(self, dt):
        # one substep of ``dt`` ending at now_s: boot, current loop and shaft, the end of
        # a fault reaction, heartbeat production and supervision
        if self.silent:
            shaft_advance = getattr(self.shaft, "advance", None)
            if shaft_advance is not None:
                shaft_advance(dt)
            return
        if self._boot_at_s is not None and self.now_s >= self._boot_at_s:
            self._boot()
        sm = self.state_machine
        now = self.now_s
        self._motor_step(dt, now, sm.state, sm.mode)
        until = sm.fault_reaction_until_s
        if until is not None and now >= until:
            sm.end_fault_reaction()
        hb = self.heartbeat
        next_hb = hb.next_s
        if next_hb is not None and now >= next_hb - 1e-12:
            hb.produce(self.nmt_state)
        if hb.consumers and hb.lost(now):
            sm.connection_lost(now)

    # -- frames in -------------------------------------------------------------------
    def notify(self, can_id: int, data: bytes, t_s: float) -> None:
        """Feed one frame sent on the bus at ``t_s`` [s] (virtual time advances to it first).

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

    def deliver(self) -> None:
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
            routes = self._cache.get(-30)
            if routes is None:
                routes = self.pdo.cyclic_routes()
            n = routes.get(can_id) if type(can_id) is int else None
            if n is not None:
                try:
                    if len(data) > 8:
                        self._ignored += 1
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
                self._cache.clear()
            data = bytes(data)
            if not isinstance(can_id, int) or not 0 <= can_id <= 0x7FF or len(data) > 8:
                self._ignored += 1
                return
            self._dispatch(can_id, data, t_s)
        except Exception:  # never take the emulator down; counted for the tests
            self.internal_errors += 1
            log.exception("emulator failed on frame 0x%X %s", can_id, bytes(data).hex())
        finally:
            if can_id == 0 or can_id == 0x600 + self.node_id:
                self._cache.clear()  # the store may have changed after the hooks ran

    def _dispatch(self, can_id, data, t_s):
        # the general way of a well-formed frame (NMT, SYNC, SDO, heartbeat, RPDO)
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
                serve_sdo_request(self.node, self._emit, can_id, data, t_s)
            else:
                self._ignored += 1
        elif 0x701 <= can_id <= 0x77F:
            if not self.heartbeat.on_frame(can_id, data, self.now_s):
                self._ignored += 1
        else:
            n = self.pdo.rpdo_number(can_id)
            if n is not None and self.nmt_state == OPERATIONAL:
                self._on_rpdo(n, data)
            else:
                self._ignored += 1

    # -- frames out ------------------------------------------------------------------
    def _emit(self, can_id, data):
        if not self.silent:
            self._outbox.append((self.now_s, can_id, bytes(data)))

    def take_frames(self) -> list[tuple[float, int, bytes]]:
        """Frames sent since the last call, as ``(t_s, can_id, data)``."""
        if self._bus:
            self._settle_bus()
        out = self._outbox
        self._outbox = []
        return out
