"""A scripted stand-in plant and event script, identical on CPython and MicroPython.

Integer-only and allocation-free per tick, so that it can drive the controller both in
the trace-identity test (one printed line per tick, compared between the runtimes) and
in the allocation test. The script covers: speed ramps while torque is applied, speed
collapse a few ticks into each brake, measurement noise from a small LCG, clock jitter,
late samples, a clock wrap-around (the virtual clock starts 1.5 s before 2**30), a stale
measurement fault, a drive fault, an operator stop, and a reset + start after each.

Run as a script it prints the trace: ``python tests/firmware/scenario.py [N_TICKS]``
(with the repository on PYTHONPATH), or the same file through tools/micropython/run.mjs.
"""

import sys

from firmware.clock import VirtualClock
from firmware.compat import const
from firmware.config import ControllerConfig
from firmware.controller import HopController
from firmware.measurement import Measurement
from firmware.ticks import ticks_add

START_US = const(1073741824 - 1500000)  # 2**30 - 1.5 s: the clock wraps 1.5 s in
N_TICKS = const(6000)
SEED = const(12345)
STATUS_ENABLED = const(0x0237)  # operation enabled, remote, offset current measured
STATUS_FAULT = const(0x0208)  # fault bit set, remote
BRAKE_BITE_TICKS = const(3)  # brake commanded this many ticks before the speed collapses

# Event script: tick index -> what happens before that tick's controller step.
STALE_FROM = const(2500)  # samples stop arriving for STALE_TICKS ticks
STALE_TICKS = const(10)
RESET_1 = const(2600)
DRIVE_FAULT_AT = const(4200)  # one sample with the statusword fault bit
RESET_2 = const(4300)
STOP_AT = const(5500)
RESET_3 = const(5600)


def scenario_config():
    """The controller configuration of the scenario (latency compensation on)."""
    return ControllerConfig(brake_latency_ms=5.0)


class Scenario:
    """One controller (or anything with its API, e.g. a ControllerRelay) against the
    stand-in plant; ``tick()`` advances one control period and returns the record."""

    def __init__(self, controller=None, start_us=START_US, seed=SEED):
        self.cfg = scenario_config()
        self.ctl = controller if controller is not None else HopController(self.cfg)
        self.clock = VirtualClock(start_us)
        self.meas = Measurement()
        self.i = 0  # index of the next tick
        self.lcg = seed % 65537
        self.rpm = 0  # true charging-direction motor speed relative to the body
        self.pos = 0  # encoder counts
        self.torque = 0  # last commands applied to the plant
        self.brake = 0
        self.brake_ticks = 0
        self.status = STATUS_ENABLED

    def _rand(self):
        # ZX81 LCG: products stay far below 2**30, so no long ints on MicroPython
        self.lcg = (self.lcg * 75 + 74) % 65537
        return self.lcg

    def _events(self, i):
        ctl = self.ctl
        if i == 0:
            ctl.start()
        elif i == RESET_1 or i == RESET_2 or i == RESET_3:
            ctl.reset()
            ctl.start()
        elif i == STOP_AT:
            ctl.stop()
        self.status = STATUS_FAULT if i == DRIVE_FAULT_AT else STATUS_ENABLED

    def _plant(self):
        r = self._rand()
        if self.torque != 0:
            self.rpm += 4 + (r & 3)
            self.brake_ticks = 0
        elif self.brake:
            self.brake_ticks += 1
            if self.brake_ticks >= BRAKE_BITE_TICKS:
                self.rpm = self.rpm >> 2  # the block caught a pin: the speed collapses
        else:
            self.brake_ticks = 0
            self.rpm -= self.rpm >> 7  # bearing friction while coasting
        self.pos += self.rpm >> 3
        return r

    def tick(self):
        """One control period: events, plant, clock, measurement, controller step."""
        i = self.i
        self._events(i)
        r = self._plant()
        now = self.clock.advance_us(998 + r % 5)  # 1 ms tick with +-2 us jitter
        if not (STALE_FROM <= i < STALE_FROM + STALE_TICKS):
            d = self.cfg.motor_direction
            stamp = now if r % 7 else ticks_add(now, -400)  # every few ticks a late sample
            self.meas.set_drive(stamp, d * (self.rpm + (r >> 4) % 7 - 3), d * self.pos, self.status)
        out = self.ctl.step(now, self.meas)
        self.torque = out.motor_torque_uNm
        self.brake = out.brake
        self.i = i + 1
        return out


def format_record(i, out, hops):
    """One trace line: tick index, the TickRecord fields in contract order, hops."""
    return "%d %d %d %d %d %d %d %d %d %d %d" % (
        i, out.t_us, out.state, out.velocity_rpm, out.statusword, out.motor_torque_uNm, out.current_mA,
        out.brake, out.impulse_uNms, out.fault, hops)


def main(n_ticks=N_TICKS, emit=print):
    """Print (``emit``) one line per tick of the scenario."""
    sc = Scenario()
    for k in range(n_ticks):
        out = sc.tick()
        emit(format_record(k, out, sc.ctl.hops))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else N_TICKS)
