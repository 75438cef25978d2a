"""A stand-in robot for the speed hold: flywheel speed and encoder counts, a servo brake
board (ACK, IN_PLACE, travel) and pins that lock the flywheel when they meet the block.

Integer-only and allocation-free per tick (MicroPython), driven by the controller's
commands; the drive's sample read at a tick is the state of the tick before (as the
TPDO answering the previous SYNC is, in the lock-step rig). Pseudo-random parts (ACK delay = the servo pulse phase, speed drift, sample
noise) come from a small LCG, or from values the caller sets before each tick (the
hypothesis state machine does).

Units: speed in 1/16 rpm at the motor (``rpm16``), position in 1/16 counts (``pos16``)
with 4096 counts per motor revolution and the gear 2.4, so the pin pitch is 52429/16
counts (three pins), as ``ControllerConfig(encoder_counts_per_rev=4096)`` computes it.
"""

from firmware.compat import const

CPR = const(4096)
PITCH16 = const(52429)  # 4096 x 2.4 x 16 / 3
# counts x 16 per (rpm x us): 4096 x 16 / 60e6 = 0.0010923 ~ 143 / 2**17
_POS_NUM = const(143)
_POS_SHIFT = const(17)
# rpm x 16 per mA per tick: 6.4 rpm per ms at 3121 mA (the lock-step plant) ~ 34 / 2**10
_ACC_NUM = const(34)
_ACC_SHIFT = const(10)


class HoldWorld:
    """The plant, the brake board and the measurement they fill (``meas``)."""

    def __init__(self, meas, pin_phase16=12345, travel_ticks=30, seed=7):
        self.meas = meas
        self.rpm16 = 0
        self.pos16 = 4000 * 16
        self.pin_phase16 = pin_phase16 % PITCH16
        self.travel_ticks = travel_ticks  # board ACK -> block in the gap
        self.lcg = seed % 65537
        self.locked = 0
        self.block_in = 0
        self.want = 0  # the controller's last brake command
        self.engaged = 0  # acknowledged state
        self.in_place = 1
        self.cmd_age = 0  # ticks since the last change of command
        self.ack_delay = 0
        self.drift16 = 0  # per-tick speed change of the body's roll (rpm x 16)
        self.noise = 1  # 1: noisy samples
        self.driven_locked = 0  # consecutive ticks with current while locked
        self.driven_locked_max = 0
        self.locks = 0
        self.lock_rpm16 = 0  # speed as the last pin met the block
        self.s_rpm16 = 0  # the drive's sample: the state at the previous tick
        self.s_pos16 = self.pos16
        self.report_lag = 0  # ticks from the board's ACK / block in to the host seeing it (the link)
        self.driven_in = 0  # ticks with current while the block was in the gap
        self.in_count = 0  # ENGAGE IN_PLACE reports the host took (its client's count)
        self.late_in = 0  # ticks until a superseded ENGAGE's IN_PLACE reaches the host (0: none)

    def rand(self):
        self.lcg = (self.lcg * 75 + 74) % 65537
        return self.lcg

    def _crossed(self, a, b):
        """A pin position lies in (a, b] (1/16 counts, b > a)."""
        k0 = (a - self.pin_phase16) // PITCH16
        k1 = (b - self.pin_phase16) // PITCH16
        return k1 > k0

    def step(self, current_mA, brake, dt_us):
        """Advance one tick under the commands of the previous controller step."""
        # the drive samples at the tick, the controller reads it one tick later
        self.s_rpm16 = self.rpm16
        self.s_pos16 = self.pos16
        lag = self.report_lag
        if brake != self.want:
            if self.want and self.engaged and self.block_in and not self.in_place:
                # released with the engage's IN_PLACE (sent at block-in) still on the link:
                # it reaches the host before the RELEASE's ACK, and the client counts it
                self.late_in = self.ack_delay + self.travel_ticks + lag - self.cmd_age
            self.want = brake
            self.cmd_age = 0
            self.ack_delay = 1 + self.rand() % 20  # the wait for the next 20 ms pulse
            self.in_place = 0
        else:
            self.cmd_age += 1
        if self.late_in > 0:
            self.late_in -= 1
            if self.late_in == 0:
                self.in_count += 1
        if self.cmd_age == self.ack_delay + lag:
            self.engaged = self.want
        if self.cmd_age == self.ack_delay + self.travel_ticks:
            self.block_in = self.want
            if not self.want:
                self.locked = 0
        if self.cmd_age == self.ack_delay + self.travel_ticks + lag:
            self.in_place = 1
            if self.want:
                self.in_count += 1
        if self.block_in and current_mA != 0:
            self.driven_in += 1
        if self.locked:
            if current_mA != 0:
                self.driven_locked += 1
                if self.driven_locked > self.driven_locked_max:
                    self.driven_locked_max = self.driven_locked
            else:
                self.driven_locked = 0
            self.rpm16 = 0
            return
        self.driven_locked = 0
        self.rpm16 += ((current_mA * _ACC_NUM) >> _ACC_SHIFT) + self.drift16
        old = self.pos16
        self.pos16 = old + (((self.rpm16 >> 4) * dt_us * _POS_NUM) >> _POS_SHIFT)
        if self.block_in and self.pos16 > old and self._crossed(old, self.pos16):
            self.locks += 1
            self.lock_rpm16 = self.rpm16
            self.locked = 1
            self.rpm16 = 0
            # the pin rests on the block: the counts stop where the pin is
            self.pos16 = self.pin_phase16 + ((self.pos16 - self.pin_phase16) // PITCH16) * PITCH16
            if current_mA != 0:
                self.driven_locked = 1  # the pin met a driven flywheel in this tick
                if self.driven_locked_max < 1:
                    self.driven_locked_max = 1

    def publish(self, now_us, direction=1, statusword=0x0237):
        """A fresh drive sample and the board's state into the measurement."""
        m = self.meas
        n = 0
        if self.noise:
            n = (self.rand() % 3) - 1
        m.set_drive(now_us, direction * ((self.s_rpm16 >> 4) + n), direction * (self.s_pos16 >> 4), statusword)
        m.brake_engaged = self.engaged
        m.brake_in_place = self.in_place
        m.brake_engage_in_count = self.in_count & 0xFF
