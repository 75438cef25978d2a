"""What one HIL run is: control, duration, shape, runtime, clock, seed, faults."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_plant.physics import Shape
    from sim_plant.plant_file import PlantFile

# cpython: the lab-PC firmware (clients driven by hil/lockstep.py); board: the board's
# whole firmware (firmware/board/main.py) on CPython; micropython: the same inside
# MicroPython (hil/board_run.py). board and micropython give identical logs.
RUNTIMES = ("cpython", "board", "micropython", "mcu")
CLOCKS = ("lockstep", "realtime")
BRAKE_BOARDS = ("python", "avr")  # the Python twin, or the real AVR image in simavr


class ScenarioError(ValueError):
    """A scenario value that is refused; the message names the option and its range."""


@dataclass
class Scenario:
    """One HIL run. Defaults: the paper's experiment (T = 0.16 Nm motor torque, 0.384 Nm at
    the flywheel; dzeta_lim = 0.059 Nms; 6 s from rest) in lock-step with the controller on
    CPython."""

    motor_torque_Nm: float = 0.16  # at the motor shaft (firmware/config.py: the convention)
    impulse_limit_Nms: float = 0.059
    duration_s: float = 6.0
    shape: str = "disc"  # disc | ellipse:SEMI_X_M,SEMI_Y_M[,OFFSET_X_M,OFFSET_Y_M]
    runtime: str = "cpython"
    clock: str = "lockstep"
    seed: int = 0
    plant_rate_hz: float = 250.0
    brake_latency_ms: float = 0.0  # controller's latency compensation (0: off)
    servo_travel_deg: int = 12  # servo travel from released until the block is in the gap
    servo_us_per_deg: int = 3167  # servo speed (0.19 s per 60 deg unloaded)
    find_pins: bool = True  # with the speed hold: the pin probe before the run
    brake_boot_ms: int = 200  # Arduino reset-to-READY after the port opens
    drive_substep_s: float = 1e-3  # EPOS2 model substep (current loop, encoder sampling)
    plant_dt_s: float = 2e-4
    brake_board: str = "python"  # python (the twin) | avr (the sketch's image, simavr)
    can_interface: str = "lockstep"  # lockstep (in-process pair) | virtual (python-can's)
    faults: tuple[str, ...] = ()  # fault injections: names from hil.faults
    fault_at_s: float = 1.5  # when the faults start, into the hopping phase
    recover: bool = True  # after a transient fault clears: explicit reset, run on
    controller: dict[str, Any] = field(default_factory=dict)  # further ControllerConfig overrides
    # the robot of a plant file (hil.robot.with_plant sets it and the servo's fields above);
    # None: the built-in robot
    plant: PlantFile | None = None

    def validate(self) -> Scenario:
        """This scenario, checked; ScenarioError naming the first value refused."""
        if self.runtime not in RUNTIMES:
            raise ScenarioError("runtime must be one of %s, got %r" % (", ".join(RUNTIMES), self.runtime))
        if self.clock not in CLOCKS:
            raise ScenarioError("clock must be one of %s, got %r" % (", ".join(CLOCKS), self.clock))
        if self.brake_board not in BRAKE_BOARDS:
            raise ScenarioError("brake_board must be one of %s, got %r" % (", ".join(BRAKE_BOARDS), self.brake_board))
        if self.clock == "realtime" and self.runtime != "cpython":
            raise ScenarioError("runtime %s runs in lock-step only; use --clock lockstep (the real-time run "
                                "is the lab PC's firmware on CPython)" % self.runtime)
        if self.can_interface not in ("lockstep", "virtual"):
            raise ScenarioError("can_interface must be lockstep or virtual, got %r" % (self.can_interface,))
        _in("duration_s", self.duration_s, 0.01, 600.0, "s")
        _in("plant_rate_hz", self.plant_rate_hz, 1.0, 5000.0, "Hz")
        _in("plant_dt_s", self.plant_dt_s, 1e-6, 1e-3, "s")
        _in("drive_substep_s", self.drive_substep_s, 1e-5, 1e-3, "s")
        _in("servo_travel_deg", self.servo_travel_deg, 1, 60, "deg")
        _in("servo_us_per_deg", self.servo_us_per_deg, 100, 100000, "us/deg")
        if not isinstance(self.servo_us_per_deg, int):
            raise ScenarioError("servo_us_per_deg must be a whole number of us/deg, got %r" % (self.servo_us_per_deg,))
        _in("brake_boot_ms", self.brake_boot_ms, 0, 5000, "ms")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError("seed must be an int >= 0, got %r" % (self.seed,))
        make_shape(self.shape)
        from hil.faults import FAULTS

        for name in self.faults:
            if name not in FAULTS:
                raise ScenarioError("unknown fault %r; known: %s" % (name, ", ".join(sorted(FAULTS))))
        _in("fault_at_s", self.fault_at_s, 0.0, 600.0, "s")
        if any(FAULTS[n].expect != "startup" for n in self.faults) and self.fault_at_s >= self.duration_s:
            raise ScenarioError("fault at %s s is not before the run's end (duration_s = %s s): it would never be "
                                "injected; lengthen the run beyond %s s" % (self.fault_at_s, self.duration_s,
                                                                          self.fault_at_s))
        return self

    def label(self) -> str:
        """The run folder's name for this scenario."""
        # the AVR image says so in the folder's name; the python twin, the default, does not
        return "Tm%.3f_D%.4f_%s_%s_s%d%s" % (self.motor_torque_Nm, self.impulse_limit_Nms, self.shape.split(":")[0],
                                           self.runtime, self.seed, "_avr" if self.brake_board == "avr" else "")


def _in(name, value, lo, hi, unit):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError("%s must be a number in %s, got %r" % (name, unit, value))
    if not lo <= value <= hi:
        raise ScenarioError("%s = %s %s is out of range [%s, %s] %s" % (name, value, unit, lo, hi, unit))


def make_shape(spec: str) -> Shape:
    """The plant foot for a shape spec: 'disc' (Table I) or 'ellipse:A,B[,OX,OY]' in m."""
    from sim_plant.physics import Disc, Ellipse, ShapeError

    if not isinstance(spec, str):
        raise ScenarioError("shape must be text such as 'disc' or 'ellipse:A,B', got %r" % (spec,))
    name, _, args = spec.partition(":")
    try:
        if name == "disc":
            if _ or args:  # "disc:" with nothing after it is a mistake, not the default disc
                vals = _floats(spec, args)
                if len(vals) != 2:
                    raise ScenarioError("shape disc takes R_M,A_M, got %r" % spec)
                return Disc(*vals)
            return Disc(0.2, 0.1)
        if name == "ellipse":
            vals = _floats(spec, args)
            if len(vals) not in (2, 4):
                raise ScenarioError("shape ellipse takes SEMI_X_M,SEMI_Y_M[,OFFSET_X_M,OFFSET_Y_M], got %r" % spec)
            off = (vals[2], vals[3]) if len(vals) == 4 else (0.0, 0.0)
            return Ellipse(vals[0], vals[1], offset_m=off)
    except ScenarioError:
        raise
    except ShapeError as e:
        raise ScenarioError("shape %r refused: %s" % (spec, e)) from None
    except ValueError as e:
        raise ScenarioError("shape %r: %s" % (spec, e)) from None
    raise ScenarioError("shape must be 'disc' or 'ellipse:A,B[,OX,OY]', got %r" % spec)


def _floats(spec: str, args: str) -> list[float]:
    """The comma-separated lengths after the colon, finite numbers in m."""
    import math

    if not args.strip():
        raise ScenarioError("shape %r has nothing after the colon; give 'disc' for the paper's disc, or "
                            "disc:R_M,A_M / ellipse:SEMI_X_M,SEMI_Y_M[,OFFSET_X_M,OFFSET_Y_M]" % spec)
    vals = [float(v) for v in args.split(",")]  # ValueError: reported by make_shape
    if not all(math.isfinite(v) for v in vals):
        raise ScenarioError("shape %r: lengths must be finite numbers in m" % spec)
    return vals
