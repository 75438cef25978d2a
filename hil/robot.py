"""The simulated robot, assembled in one place: the rigid-body plant, the flywheel shaft
that the drive's encoder reads, the emulated EPOS2 and the brake board (``make_brake_board``:
the Python twin or the sketch's AVR image), and the controller settings that match them.

Every driver of the simulation -- the lock-step rig (virtual clock, in-process ports),
the board runs, the real-time HIL and the rehearsal rig (wall clock, ptys) -- builds
its robot here and adds only a clock, a pacing and its ports. Faults act through the
parts' own methods (``robot.drive.run_away``, ``robot.brake.stop_acknowledging``,
``robot.shaft.freeze_encoder`` ...).
"""

from __future__ import annotations

import dataclasses
import random
from typing import Any

from firmware.epos2 import cia402
from hil.scenario import Scenario, make_shape
from sim_plant.brake_emulator import BrakeEmulator, ServoParams
from sim_plant.epos2_emulator import EmulatorConfig, Epos2Emulator
from sim_plant.physics import Disc, Plant, RobotParams
from sim_plant.plant_file import PlantFile, load_plant, plant_from_parts

ENCODER_LINES = 1024  # the emulated drive's encoder (the controller is told its counts)
TWO_PI = 6.283185307179586


def initial_pin_phase_rad(seed: int) -> float:
    """Where the brake pins start relative to the body [rad, 0..2 pi): the seed's first
    uniform draw, so that a seed names one start everywhere."""
    return random.Random(seed).uniform(0.0, TWO_PI)


class PlantShaft:
    """The drive emulator's view of the flywheel: it samples the relative angle and
    speed and steps the plant with the torque its current loop produces. Encoder faults
    are injected here: a frozen reading or an offset."""

    # a flywheel torque above this while a pin rests on the block is "driven against it"
    DRIVEN_NM = 0.005
    # the flywheel bearing's viscous friction [Nm s/rad]: none in the built-in robot
    BEARING_FRICTION_NMS = 0.0

    def __init__(self, plant: Plant, bearing_friction_Nms: float = BEARING_FRICTION_NMS) -> None:
        self.plant = plant
        self.bearing_friction_Nms = bearing_friction_Nms
        self.motor_torque_Nm = 0.0
        self.flywheel_torque_Nm = 0.0
        self.frozen_angle_rad: float | None = None
        self.angle_offset_rad = 0.0
        self.driven_s = 0.0  # the current stretch of torque against the engaged block
        self.driven_max_s = 0.0
        self.driven_stretches = 0

    @property
    def rel_angle_rad(self) -> float:
        if self.frozen_angle_rad is not None:
            return self.frozen_angle_rad
        return self.plant.rel_angle_rad + self.angle_offset_rad

    @property
    def rel_speed_rad_s(self) -> float:
        return self.plant.rel_speed_rad_s

    def freeze_encoder(self) -> None:
        """Fault injection: the encoder reads the present angle from now on."""
        self.frozen_angle_rad = self.plant.rel_angle_rad

    def release_encoder(self) -> None:
        """The encoder follows the shaft again (after ``freeze_encoder``)."""
        self.frozen_angle_rad = None

    def shift_encoder(self, offset_rad: float) -> None:
        """Fault injection: the encoder's reading jumps by ``offset_rad`` [rad, at the flywheel]."""
        self.angle_offset_rad += offset_rad

    def reset_driven(self) -> None:
        """Forget the torque-against-the-block figures (a run's own start after a probe)."""
        self.driven_s = self.driven_max_s = 0.0
        self.driven_stretches = 0

    def advance(self, dt_s: float) -> None:
        plant = self.plant
        locked = plant.brake_locked
        if self.bearing_friction_Nms:  # the bearing's loss over the substep, from its start speed
            plant.advance(dt_s, self.flywheel_torque_Nm - self.bearing_friction_Nms * plant.rel_speed_rad_s)
        else:
            plant.advance(dt_s, self.flywheel_torque_Nm)
        if (locked or plant.brake_locked) and abs(self.flywheel_torque_Nm) > self.DRIVEN_NM:
            if self.driven_s == 0.0:
                self.driven_stretches += 1
            self.driven_s += dt_s
            if self.driven_s > self.driven_max_s:
                self.driven_max_s = self.driven_s
        else:
            self.driven_s = 0.0


def controller_config(sc: Scenario) -> dict[str, Any]:
    """The controller's keyword arguments (``firmware.config.ControllerConfig``) for
    ``sc``: its torque, impulse limit and latency compensation, the robot's encoder
    counts, and the scenario's own controller settings over them."""
    lines = ENCODER_LINES if sc.plant is None else sc.plant.integer("encoder", "lines")
    kw: dict[str, Any] = dict(motor_torque_Nm=sc.motor_torque_Nm, impulse_limit_Nms=sc.impulse_limit_Nms,
                              brake_latency_ms=sc.brake_latency_ms, encoder_counts_per_rev=4 * lines)
    kw.update(sc.controller)
    return kw


def drive_config(sc: Scenario, gear: float, kt_Nm_per_A: float) -> EmulatorConfig:
    """The emulated EPOS2 of ``sc``: the controller's gear and torque constant, the
    scenario's current-loop substep, the robot's 1024-line encoder; with a plant file
    (``sc.plant``), its motor, current loop and encoder instead (the controller keeps
    believing its own gear and torque constant)."""
    plant = sc.plant
    if plant is not None:
        return EmulatorConfig(gear=plant.number("drive", "gear"), kt_Nm_per_A=plant.number("drive", "kt_Nm_per_A"),
                              substep_s=sc.drive_substep_s, current_tau_s=plant.number("drive", "current_tau_s"),
                              peak_current_mA=plant.integer("drive", "peak_current_mA"),
                              encoder_lines=plant.integer("encoder", "lines"))
    return EmulatorConfig(gear=gear, kt_Nm_per_A=kt_Nm_per_A, substep_s=sc.drive_substep_s,
                          encoder_lines=ENCODER_LINES)


def servo_params(sc: Scenario) -> ServoParams:
    """The brake servo of ``sc``: its travel and speed, the pulse period of the plant
    file (``sc.plant``) or the sketch's."""
    if sc.plant is None:
        return ServoParams(engage_travel_deg=sc.servo_travel_deg, us_per_deg=sc.servo_us_per_deg)
    return ServoParams(engage_travel_deg=sc.servo_travel_deg, us_per_deg=sc.servo_us_per_deg,
                       pulse_period_us=sc.plant.integer("brake", "pulse_period_us"))


def default_plant() -> PlantFile:
    """Today's robot as a plant file: the parts ``SimulatedRobot`` builds for the default
    scenario (Table I, the drive the controller's defaults configure, the servo, no
    bearing loss), read from those parts so that the two cannot drift apart."""
    from firmware.config import ControllerConfig

    sc = Scenario()
    cfg = ControllerConfig(**controller_config(sc))
    return plant_from_parts(RobotParams(), drive_config(sc, cfg.gear_ratio, cfg.torque_constant_Nm_per_A),
                            servo_params(sc), PlantShaft.BEARING_FRICTION_NMS)


def with_plant(sc: Scenario, plant: PlantFile) -> Scenario:
    """``sc`` on the robot of ``plant``: the scenario's servo travel and speed are the
    plant's (every harness reads them there), the rest through ``sc.plant``."""
    return dataclasses.replace(sc, plant=plant, servo_travel_deg=plant.integer("brake", "servo_travel_deg"),
                               servo_us_per_deg=plant.integer("brake", "servo_us_per_deg"))


def plant_summary(sc: Scenario) -> dict[str, Any]:
    """What summary.json records of the plant: the plant file's values and path, or
    nothing for the built-in robot (its summaries stay as they were)."""
    if sc.plant is None:
        return {}
    return {"plant": sc.plant.as_dict(), "plant_file": sc.plant.source}


def scenario_with_plant_file(sc: Scenario, path: str) -> Scenario:
    """``sc`` on the robot of the plant file at ``path`` (fields it leaves out: today's
    robot); PlantFileError (one line) when the file is refused, or when the brake board
    cannot take it (the AVR image's pulse period is built in)."""
    from sim_plant.plant_file import PlantFileError

    plant = load_plant(path, default_plant())
    period = plant.value("brake", "pulse_period_us")
    if sc.brake_board == "avr" and period != ServoParams().pulse_period_us:
        raise PlantFileError("plant file %s: brake.pulse_period_us = %d us: the AVR image's pulse period is "
                             "built in (%d us); use --brake-board python or leave the field out"
                             % (path, period, ServoParams().pulse_period_us))
    on_plant = with_plant(sc, plant)
    from firmware.config import ConfigError, ControllerConfig

    try:  # the controller is told the robot's encoder: it must be one the controller takes
        ControllerConfig(**controller_config(on_plant))
    except ConfigError as e:
        raise PlantFileError("plant file %s: the controller refuses this robot: %s" % (path, e)) from None
    return on_plant


class StartUpError(RuntimeError):
    """The devices could not be brought up (commissioning failed, brake never ready)."""


def make_brake_board(sc: Scenario, start_us: int, avr_class: type | None = None) -> Any:
    """The brake board of ``sc``: the Python twin, or the sketch's real image in simavr,
    built (once per servo travel) with the scenario's geometry. ``avr_class``: the
    AvrBoard (sub)class to run it in (the real-time harness paces one to the wall clock).
    ``start_us``: the clock's ticks now [us]. StartUpError when the image cannot run."""
    servo = servo_params(sc)
    if sc.brake_board == "python":
        return BrakeEmulator(servo=servo, boot_delay_us=sc.brake_boot_ms * 1000, start_us=start_us)
    from host import brake_build
    from sim_plant.avr_board import AvrBoard, AvrBoardError, missing_runner

    why = brake_build.missing_toolchain() or missing_runner()
    if why:
        raise StartUpError("--brake-board avr: %s" % why)
    try:
        # the servo speed too, where it is not the sketch's default (bench_impulse varies it)
        speed = "" if servo.us_per_deg == 3167 else "_us%d" % servo.us_per_deg
        image = brake_build.build(out_dir=brake_build.BUILD_DIR.parent / ("arduino_brake_travel%d%s"
                                                                          % (servo.engage_travel_deg, speed)),
                                  defines=("BRAKE_ENGAGE_TRAVEL_DEG=%d" % servo.engage_travel_deg,
                                           "BRAKE_US_PER_DEG=%d" % servo.us_per_deg))
        return (avr_class or AvrBoard)(image=image.elf, servo=servo, boot_delay_us=sc.brake_boot_ms * 1000,
                                       start_us=start_us)
    except (brake_build.BrakeBuildError, AvrBoardError) as e:
        raise StartUpError("--brake-board avr: %s" % e) from None


def _rigid_body(sc: Scenario) -> Plant:
    """The rigid-body plant of ``sc``: Table I on the scenario's foot, or the plant
    file's robot (``sc.plant``), whose disc is the foot unless the scenario names another."""
    if sc.plant is None:
        return Plant(params=RobotParams(), shape=make_shape(sc.shape), dt_s=sc.plant_dt_s)
    params = sc.plant.robot_params()
    shape = Disc(params.R_m, params.a_m) if sc.shape == "disc" else make_shape(sc.shape)
    return Plant(params=params, shape=shape, dt_s=sc.plant_dt_s)


class SimulatedRobot:
    """Plant, shaft, emulated drive and brake board of one scenario, wired together.

    ``brake``: the brake board (the Python twin or the AVR image, lock-step or paced by
    its driver); it moves the block, the plant learns of each change in ``set_block``.
    ``drive``: the emulated EPOS2 stepping the plant through ``shaft``.
    """

    def __init__(self, sc: Scenario, brake: Any, drive: EmulatorConfig, start_s: float = 0.0) -> None:
        self.sc = sc
        self.plant = _rigid_body(sc)
        st = self.plant.state_dict()
        st["phi_R"] = st["phi"] + initial_pin_phase_rad(sc.seed)  # where the pins start
        self.plant.set_state(st)
        self.shaft = (PlantShaft(self.plant) if sc.plant is None else
                      PlantShaft(self.plant, sc.plant.number("drive", "bearing_friction_Nms")))
        self.drive = Epos2Emulator(shaft=self.shaft, config=drive, start_s=start_s)
        self.brake = brake
        self._block: bool | None = None  # the block state last given to the plant
        self._engagements_seen = 0

    def put_at_rest(self) -> None:
        """The robot carried back between runs: at rest on the start mark (x = 0, the
        foot on the ground at the rest angle, nothing moving, the flywheel spun down
        where it stands relative to the body: the encoder reads no jump); plant time
        and the brake block's state are kept."""
        p = self.plant
        rest = p.shape.rest_angle_rad
        p.set_state({"phi": rest, "phi_R": rest + p.rel_angle_rad})
        if self._block:
            self._block = None  # set_state took the block out: set_block puts it back
            self.set_block(True)

    def set_block(self, inserted: bool) -> None:
        """Give the plant the brake block's state (only its changes cost anything)."""
        if inserted != self._block:
            self._block = inserted
            self.plant.set_block(inserted)

    def drive_safe(self) -> bool:
        """The drive's side of the safe state: unpowered, or not enabled with no current."""
        d = self.drive
        return d.silent or (d.state != cia402.OPERATION_ENABLED and abs(d.current_mA) < 1.0)

    def brake_safe(self) -> bool:
        """The brake's side of the safe state: released, unless its link is gone."""
        return self.brake.vanished or self.brake.release_commanded

    def safe_now(self) -> bool:
        """Drive torque zero and not enabled (or unpowered); brake released (or gone)."""
        return self.drive_safe() and self.brake_safe()

    def plant_row(self, t_s: float) -> tuple:
        """One row of plant.csv at ``t_s`` [s]: x, y, phi, dx, the flywheel's relative
        speed, its torque, the contact forces, the contact phase, the block."""
        p = self.plant
        return (t_s, p.x, p.y, p.phi, p.dx, p.rel_speed_rad_s, self.shaft.flywheel_torque_Nm,
                p.normal_force_N, p.tangential_force_N, p.phase, int(self.brake.block_inserted))

    def skip_engagements(self) -> None:
        """Count the engagements so far as seen (a run's hops start after them)."""
        self._engagements_seen = len(self.plant.engagement_details)

    def engagements_since(self, t0_s: float) -> list[Any]:
        """The plant's brake engagements at or after ``t0_s`` [s] (a run's own hops)."""
        return [e for e in self.plant.engagement_details if e.t_s >= t0_s]

    def new_engagements(self) -> list[tuple[int, Any]]:
        """(number, engagement) of each brake engagement not yet seen, numbered from 1.
        (A list, not a generator: the lock-step rig asks at every tick, and mostly
        there is none.)"""
        details = self.plant.engagement_details
        seen = self._engagements_seen
        if seen == len(details):
            return []
        self._engagements_seen = len(details)
        return [(n + 1, details[n]) for n in range(seen, len(details))]
