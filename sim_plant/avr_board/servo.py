"""The hobby servo driven by the AVR image's pulse on pin 9 (Timer1 OC1A).

Input: the pulse widths as the runner measures them, in timer ticks (0.5 us at 16 MHz
with prescaler 8), each with the simulated cycle of the period it starts in. Output:
the horn angle and whether the brake block is in the flywheel gap, for the plant.

Model (the same straight-line travel as the Python board's servo model, so that the
two boards can be compared): a pulse width maps linearly to an angle, 750..2250 us for
0..180 degrees (Parallax standard); from the first pulse with a new width the horn
moves towards it at ``us_per_deg``; the block is in the gap once the horn is
``engage_travel_deg`` or more from the released angle towards the engaged one.
Resolution: one timer tick is 0.5 us of pulse, 0.06 degrees.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim_plant.brake_emulator import ServoParams

MDEG_PER_TICK = 60  # 180000 mdeg / 1500 us, one tick = 0.5 us
PULSE_MIN_TICKS = 1500  # 750 us


class ServoModel:
    """Horn position in millidegrees over simulated cycles (16 per us)."""

    def __init__(self, servo: ServoParams, cycles_per_us: int = 16) -> None:
        self.servo = servo
        self.cycles_per_us = cycles_per_us
        self.p0 = servo.released_deg * 1000  # at power-up the horn sits released
        self.c0 = 0
        self.target = self.p0
        self.stalled = False
        self._stall_pos = 0
        self.pulses: list[tuple[int, int]] = []  # (start cycle, width ticks) of each new width

    @staticmethod
    def angle_mdeg(width_ticks: int) -> int:
        """Angle a pulse of ``width_ticks`` high-time ticks asks for (mdeg, clipped to 0..180 deg)."""
        m = (width_ticks - PULSE_MIN_TICKS) * MDEG_PER_TICK
        return 0 if m < 0 else (180000 if m > 180000 else m)

    def pulse(self, start_cycle: int, width_ticks: int) -> None:
        """A new width from the period that starts at ``start_cycle``."""
        start_cycle = max(start_cycle, 0)
        self.p0 = self.position_mdeg(start_cycle)
        self.c0 = start_cycle
        self.target = self.angle_mdeg(width_ticks)
        self.pulses.append((start_cycle, width_ticks))

    def position_mdeg(self, cycle: int) -> int:
        """The horn's angle at ``cycle`` [mdeg]."""
        if self.stalled:
            return self._stall_pos
        dc = cycle - self.c0
        if dc <= 0:
            return self.p0
        dist = abs(self.target - self.p0)
        moved = min(dc * 1000 // (self.servo.us_per_deg * self.cycles_per_us), dist)
        return self.p0 + moved if self.target >= self.p0 else self.p0 - moved

    def inserted(self, cycle: int) -> bool:
        """Whether the block is in the gap at ``cycle``."""
        s = self.servo
        sgn = 1 if s.engaged_deg > s.released_deg else -1
        return (self.position_mdeg(cycle) - s.released_deg * 1000) * sgn >= s.engage_travel_deg * 1000

    def stall(self, cycle: int) -> None:
        """Fault injection: the horn stops where it is (the board cannot know)."""
        self._stall_pos = self.position_mdeg(cycle)
        self.stalled = True

    def unstall(self, cycle: int) -> None:
        if self.stalled:
            self.stalled = False
            self.p0, self.c0 = self._stall_pos, cycle
