"""Faults injected into a lock-step HIL run, each by name.

A fault starts at ``at_s`` (time into the hopping phase) and, if transient, ends
``duration_s`` later. ``expect`` says what the system must do:
  'fault'     -- the controller reaches FAULT and the robot the safe state (drive
                 torque zero and disabled, brake released where the link still exists)
                 within ``bound_s`` of the injection;
  'tolerated' -- no fault; the gait goes on;
  'startup'   -- the run never starts: commissioning fails with a named error and no
                 torque is ever applied.
The injection works at the device or bus level only: the controller and its clients
run unchanged.

Long module: one small class per fault of the matrix; the matrix reads best in one place.
"""

from __future__ import annotations

import random
from typing import Any, Protocol

from firmware.brake.protocol import MAX_FRAME
from firmware.epos2 import cob
from sim_plant.serial_line import BYTE_NS
from sim_plant.epos2_emulator import EMCY_OVERCURRENT


class FaultView(Protocol):
    """What a fault reads and acts on: the lock-step rig (hil.lockstep.LockstepRig) or
    the rehearsal rig's view (hil.rig). ``t0_us`` (the run's start) and ``rec`` (its
    recorder) may be missing: read them with getattr."""

    drive_emu: Any  # the emulated EPOS2 (sim_plant.epos2_emulator.Epos2Emulator)
    brake_emu: Any  # the brake board (BrakeEmulator or AvrBoard)
    shaft: Any  # hil.robot.PlantShaft
    plant: Any  # sim_plant.physics.Plant
    ctl_bus: Any  # the controller's end of the CAN bus (take_off / put_on)
    drive: Any  # the controller's EPOS2 client (.config)
    brake: Any  # the controller's brake client (.config)
    cfg: Any  # firmware.config.ControllerConfig
    period_us: int  # the control period
    time: Any  # .us: virtual (or elapsed) us since the start
    sc: Any  # hil.scenario.Scenario


class Fault:
    """Base: subclasses set the class attributes and override start/stop/frames."""

    name = ""
    doc = ""
    expect = "fault"
    transient = True
    duration_s = 0.2
    detect_names: tuple[str, ...] = ()  # controller fault names that count as the right detection
    board_releases = False  # the brake board must release on its own (hil.fault_matrix checks)

    def __init__(self, seed: int = 0) -> None:
        self.rng = random.Random(seed)
        self.active = False
        self.rig: FaultView | None = None  # the rig it is injected into, set before start()

    def bound_s(self, rig: FaultView) -> float:
        """Latest time after injection by which the safe state must hold."""
        return 0.01

    def start(self, rig: FaultView) -> None:
        pass

    def stop(self, rig: FaultView) -> None:
        pass

    def to_drive(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        """Frames from the controller towards the drive: a list of (delay_s, id, data)."""
        return [(0.0, can_id, data)]

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        """Frames from the drive towards the controller: a list of (delay_s, id, data)."""
        return [(0.0, can_id, data)]


def _period(rig: FaultView) -> float:
    return rig.period_us * 1e-6


def _stale_bound(rig: FaultView) -> float:
    """Detection by the staleness check: its bound plus a few ticks."""
    return rig.cfg.stale_after_us * 1e-6 + 3 * _period(rig)


def _tpdo(can_id: int, rig: FaultView) -> bool:
    nid = rig.drive.config.node_id
    return can_id in (cob.TPDO1 + nid, cob.TPDO2 + nid)


class DropTpdo(Fault):
    name = "can_drop"
    doc = "CAN frames lost: every TPDO from the drive dropped for 50 ms"
    duration_s = 0.05
    detect_names = ("stale measurement",)

    def bound_s(self, rig: FaultView) -> float:
        return _stale_bound(rig)

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        rig = self.rig
        assert rig is not None  # FaultSchedule sets it before the fault acts
        return [] if _tpdo(can_id, rig) else [(0.0, can_id, data)]


class DropRandom(Fault):
    name = "can_drop_random"
    doc = "CAN frames lost at random: 1 % of all frames, both ways, for 1 s"
    expect = "tolerated"
    duration_s = 1.0

    def _keep(self, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return [] if self.rng.random() < 0.01 else [(0.0, can_id, data)]

    def to_drive(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return self._keep(can_id, data)

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return self._keep(can_id, data)


class Delay(Fault):
    name = "can_delay"
    doc = "CAN frames delayed: the drive's frames arrive 15 ms late for 100 ms"
    duration_s = 0.1
    detect_names = ("stale measurement",)

    def bound_s(self, rig: FaultView) -> float:
        return _stale_bound(rig)

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return [(0.015, can_id, data)]


class Duplicate(Fault):
    name = "can_duplicate"
    doc = "CAN frames duplicated: every frame, both ways, delivered twice for 0.5 s"
    expect = "tolerated"
    duration_s = 0.5

    def to_drive(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return [(0.0, can_id, data), (0.0, can_id, data)]

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        return [(0.0, can_id, data), (0.0, can_id, data)]


class Corrupt(Fault):
    name = "can_corrupt"
    doc = "CAN frames corrupted: the drive's TPDO payloads bit-flipped or cut short for 30 ms"
    duration_s = 0.03
    detect_names = ("stale measurement", "drive fault", "implausible speed (encoder stuck or jumping)",
                    "measurement out of bounds", "flywheel overspeed")

    def bound_s(self, rig: FaultView) -> float:
        return _stale_bound(rig)

    def to_controller(self, t_s: float, can_id: int, data: bytes) -> list[tuple[float, int, bytes]]:
        rig = self.rig
        assert rig is not None  # FaultSchedule sets it before the fault acts
        if not _tpdo(can_id, rig):
            return [(0.0, can_id, data)]
        b = bytearray(data)
        if self.rng.random() < 0.5 and len(b) > 1:
            b = b[: self.rng.randrange(1, len(b))]
        else:
            for _ in range(3):
                b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
        return [(0.0, can_id, bytes(b))]


class BusOff(Fault):
    name = "bus_off"
    doc = "the controller's CAN adapter goes bus-off for 150 ms (its sends fail, it hears nothing)"
    duration_s = 0.15
    detect_names = ("drive fault", "stale measurement")

    def bound_s(self, rig: FaultView) -> float:
        # the controller cannot reach the drive: the drive's own heartbeat consumer ends
        # the torque when the controller's heartbeat stops
        c = rig.drive.config
        return (c.master_heartbeat_timeout_ms + 2 * c.master_heartbeat_ms) * 1e-3 + 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.ctl_bus.take_off()

    def stop(self, rig: FaultView) -> None:
        rig.ctl_bus.put_on()


class DriveEmcy(Fault):
    name = "drive_emcy"
    doc = "the drive raises EMCY 0x2310 (overcurrent) and enters FAULT"
    detect_names = ("drive fault",)

    def bound_s(self, rig: FaultView) -> float:
        return 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.drive_emu.inject_fault(EMCY_OVERCURRENT)


class DriveReboot(Fault):
    name = "drive_reboot"
    doc = "the drive reboots mid-run (boot-up message, pre-operational, disabled)"
    detect_names = ("drive fault", "stale measurement")

    def bound_s(self, rig: FaultView) -> float:
        return 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.drive_emu.reboot(rig.time.us * 1e-6)


class HeartbeatLoss(Fault):
    name = "heartbeat_loss"
    doc = "the drive goes silent (power lost) for 200 ms: no heartbeat, no TPDO"
    duration_s = 0.2
    detect_names = ("stale measurement", "drive fault")

    def bound_s(self, rig: FaultView) -> float:
        return _stale_bound(rig)

    def start(self, rig: FaultView) -> None:
        rig.drive_emu.power_off()

    def stop(self, rig: FaultView) -> None:
        rig.drive_emu.power_on(rig.time.us * 1e-6)


class SdoAbortAtStartup(Fault):
    name = "sdo_abort_startup"
    doc = "the drive refuses the mode write (0x6060) with SDO abort 0x06090030 at start-up"
    expect = "startup"
    transient = True

    def arm(self, rig: FaultView) -> None:
        from canopen.sdo import SdoAbortedError

        self.left = 1

        def refuse(index: int, subindex: int, od: Any, data: bytes) -> None:
            if index == 0x6060 and self.left > 0:
                self.left -= 1
                raise SdoAbortedError(0x06090030)

        rig.drive_emu.on_write(refuse)


class SerialGarbage(Fault):
    name = "serial_garbage"
    doc = "garbage bytes on the brake link from the board for 300 ms"
    expect = "tolerated"
    duration_s = 0.3

    def tick(self, rig: FaultView) -> None:
        n = self.rng.randrange(1, 12)
        rig.brake_emu.inject_garbage(bytes(self.rng.randrange(256) for _ in range(n)))


class SerialVanish(Fault):
    name = "serial_vanish"
    doc = "the brake's serial port vanishes (USB unplugged)"
    transient = False
    detect_names = ("brake link",)

    def bound_s(self, rig: FaultView) -> float:
        return 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.brake_emu.vanish()


class BrakeNoAck(Fault):
    name = "brake_no_ack"
    doc = "the brake board never acknowledges ENGAGE/RELEASE (it still answers pings)"
    duration_s = 0.8
    detect_names = ("brake link",)

    def bound_s(self, rig: FaultView) -> float:
        # detected at the next brake command: up to one charge, then the retries
        b = rig.brake.config
        return 0.8 + (b.max_retries + 1) * b.ack_timeout_us * 1e-6 + 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.brake_emu.stop_acknowledging()

    def stop(self, rig: FaultView) -> None:
        rig.brake_emu.resume_acknowledging()


class ServoStall(Fault):
    name = "servo_stall"
    doc = "the brake servo stalls: the block never reaches the gap"
    duration_s = 0.8
    # the Python twin withholds IN_PLACE (a missed deadline on the brake link); the real
    # image cannot know and reports it: the flywheel that does not stop tells
    detect_names = ("brake link", "brake not stopping the flywheel")

    def bound_s(self, rig: FaultView) -> float:
        # up to one charge, then whichever comes first
        return 0.8 + min(rig.brake.config.engage_deadline_us, rig.cfg.brake_stop_us) * 1e-6 + 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.brake_emu.stall_servo()

    def stop(self, rig: FaultView) -> None:
        rig.brake_emu.unstall_servo()


class BrakeHostSilent(Fault):
    name = "brake_host_silent"
    doc = ("the host -> brake board direction of the serial link is cut while the brake is "
           "engaged (the board -> host direction still works): the board's host watchdog "
           "must release the brake by itself")
    transient = False
    detect_names = ("brake link",)
    board_releases = True

    def __init__(self, seed: int = 0) -> None:
        super().__init__(seed)
        self.cut_s = None  # when the cut took effect, from the run's start

    def bound_s(self, rig: FaultView) -> float:
        # the cut waits for the next engage (up to one charge); then the controller's
        # unanswered brake command or ping (its retries, its heartbeat timeout) and the
        # board's watchdog (its timeout, the next servo pulse) end it, the later of them
        b = rig.brake.config
        ctl = max((b.max_retries + 1) * b.ack_timeout_us + rig.cfg.brake_hold_us, b.heartbeat_timeout_us)
        board = rig.brake_emu.host_timeout_us + rig.brake_emu.servo.pulse_period_us
        return 0.8 + max(ctl, board) * 1e-6 + 3 * _period(rig)

    def release_bound_s(self, rig: FaultView) -> float:
        """From the host's last byte sent to the block out of the gap: that frame's line
        time, the board's watchdog, the next pulse, the horn's travel from the engaged
        angle out of the gap, one plant record and one tick."""
        s = rig.brake_emu.servo
        travel_us = (abs(s.engaged_deg - s.released_deg) - s.engage_travel_deg + 1) * s.us_per_deg
        line_us = MAX_FRAME * BYTE_NS / 1000.0
        return ((line_us + rig.brake_emu.host_timeout_us + s.pulse_period_us + travel_us) * 1e-6
                + 1.0 / rig.sc.plant_rate_hz + _period(rig))

    def tick(self, rig: FaultView) -> None:
        # cut once the board holds the brake: only then has its watchdog something to do
        if self.cut_s is None and rig.brake_emu.block_inserted:
            rig.brake_emu.cut_host_link()
            self.cut_s = (rig.time.us - getattr(rig, "t0_us", 0)) * 1e-6
            rec = getattr(rig, "rec", None)  # the rehearsal rig (hil.rig) has no recorder here
            if rec is not None:
                rec.event(self.cut_s, "host_cut", fault=self.name, host_timeout_ms=rig.brake_emu.host_timeout_us * 1e-3,
                          release_bound_ms=round(self.release_bound_s(rig) * 1e3, 1))


class EncoderStuck(Fault):
    name = "encoder_stuck"
    doc = "the motor encoder sticks: the drive sees a frozen shaft angle"
    duration_s = 0.8
    detect_names = ("implausible speed (encoder stuck or jumping)",)

    def bound_s(self, rig: FaultView) -> float:
        c = rig.cfg
        return (c.flight_pause_us + c.brake_hold_us + c.stall_check_us) * 1e-6 + 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.shaft.freeze_encoder()

    def stop(self, rig: FaultView) -> None:
        rig.shaft.release_encoder()


class EncoderJump(Fault):
    name = "encoder_jump"
    doc = "the motor encoder jumps by 300 counts (a glitch on the lines)"
    duration_s = 0.01
    detect_names = ("implausible speed (encoder stuck or jumping)", "measurement out of bounds",
                    "flywheel overspeed")

    def bound_s(self, rig: FaultView) -> float:
        return 3 * _period(rig)

    def start(self, rig: FaultView) -> None:
        cpr = 4 * rig.drive_emu.cfg.encoder_lines
        rig.shaft.shift_encoder(300 * 2 * 3.141592653589793 / (cpr * rig.drive_emu.cfg.gear))


class DriveRunaway(Fault):
    name = "drive_runaway"
    doc = "the drive runs away: it ignores its setpoint and drives its current limit"
    transient = False
    detect_names = ("motor current beyond command",)

    def bound_s(self, rig: FaultView) -> float:
        return (rig.cfg.current_fault_ticks + 4) * _period(rig)

    def start(self, rig: FaultView) -> None:
        rig.drive_emu.run_away(rig.cfg.current_limit_mA)


class Overspeed(Fault):
    name = "flywheel_overspeed"
    doc = ("the flywheel is spun up past the overspeed limit by something the current check "
           "cannot see (+40 rpm per ms at the motor)")
    transient = False
    detect_names = ("flywheel overspeed",)
    rise_rpm_per_tick = 40  # below the jump check: a fast but physical spin-up

    def bound_s(self, rig: FaultView) -> float:
        cfg = rig.cfg
        return (cfg.overspeed_rpm / self.rise_rpm_per_tick + 5) * _period(rig)

    def tick(self, rig: FaultView) -> None:
        import math

        st = rig.plant.state_dict()
        st["dphi_R"] += self.rise_rpm_per_tick * 2 * math.pi / 60.0 / rig.cfg.gear_ratio
        rig.plant.set_state(st)


FAULTS = {f.name: f for f in (DropTpdo, DropRandom, Delay, Duplicate, Corrupt, BusOff, DriveEmcy, DriveReboot,
                              HeartbeatLoss, SdoAbortAtStartup, SerialGarbage, SerialVanish, BrakeNoAck,
                              BrakeHostSilent, ServoStall, EncoderStuck, EncoderJump, DriveRunaway, Overspeed)}


def make_fault(name: str, seed: int = 0) -> Fault:
    """The fault called ``name``; ValueError listing the names otherwise."""
    try:
        return FAULTS[name](seed)
    except KeyError:
        raise ValueError("unknown fault %r; known: %s" % (name, ", ".join(sorted(FAULTS)))) from None
