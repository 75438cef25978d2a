"""Speed hold from the brake command to the engagement, aware of where the pins are.

Why: the block meets a pin tens of milliseconds after the brake command (servo pulse,
travel, the wait for one of the pins). With the torque off the relative speed drifts
in that time (the body rolls under gravity), and the impulse with it. The hold keeps
the relative speed at the trigger speed by current commands (a PI loop on a
lag-free least-squares estimate over the last ``hold_window_ticks`` samples, within
the current limit) and takes the torque off around every pin passage that could meet
the block, so the brake never meets a driven flywheel.

Where the pins are: the encoder counts give the relative angle; the pins sit where the
counts stood while the flywheel was locked on the block at the last engagement (speed
zero for a few samples after the collapse). Before the first engagement the pins are
unknown and the torque goes off once the block may be in.

When the block may be in: the board's IN_PLACE report; earlier, the board's ACK plus
the servo travel time (ACK to IN_PLACE, learned at every engagement, first guess
``servo_travel_ms``), less a margin; with the travel unknown (0), from the brake
command on. The travel is learned in BRAKE, or, when the speed collapsed before the
IN_PLACE crossed the link, in FLIGHT from the late IN_PLACE the brake client still
counts (``meas.brake_engage_in_count``, ``travel_after_collapse``).

Everything in the tick is small-int arithmetic on preallocated state (MicroPython).
"""

from firmware.ticks import ticks_diff

WINDOW_MAX = 16
# probe: pushed with the block in, and the counts unchanged for this many ticks, is a pin
# on the block (free, the probe current turns the flywheel by a count within ~7 ms)
_PROBE_STILL_TICKS = 15


class SpeedHold:
    """The hold's state; ``cfg`` is a ``firmware.config.ControllerConfig``. Speeds are
    motor rpm in the charging direction, positions counts in the charging direction."""

    def __init__(self, cfg):
        self.cfg = cfg
        w = cfg.hold_window_ticks
        self._buf = [0] * WINDOW_MAX
        # least-squares line through the last w samples, at the newest: weights over
        # the samples oldest..newest, in units of 1/(w (w+1))
        self._wt = [0] * WINDOW_MAX
        i = 0
        while i < w:
            self._wt[i] = (w + 1) + 3 * (2 * i - w + 1)
            i += 1
        self.den = w * (w + 1)
        self.target = cfg.hold_target_rpm * self.den
        self._n = 0
        self._i = 0  # where the newest sample is
        self._stamp = -1
        self.travel_us = cfg.servo_travel_us  # ACK -> block in the gap (learned)
        self.pin_known = 0
        self.phase16 = 0  # 1/16 counts travelled since the last pin position
        self._pos = 0
        self._pos_t = 0
        self._pos_valid = 0
        self._learn = 0  # 1 after a collapse, until the pins are learned or given up
        self._learn_t = 0
        self._lock_n = 0
        self.begin(0)

    def begin(self, now_us, probe=0):
        """A brake command at ``now_us``: the hold starts from zero integral. ``probe``:
        the pin probe instead of a hop (hold the probe speed once the block is in)."""
        self.probe = probe
        self._moving = 0
        self._stuck = 0
        self.acc = 0
        self._cmd_t = now_us
        self._ack = 0
        self._ack_t = now_us
        self._in = 0
        self._in_count = 0  # meas.brake_engage_in_count as the ACK was seen
        self.coasting = 0

    # -- every tick ------------------------------------------------------------------
    def sample(self, now_us, meas, rpm, pos):
        """Take a fresh speed sample into the window; follow the pins on the counts."""
        if meas.stamp_us != self._stamp:
            self._stamp = meas.stamp_us
            i = self._i + 1
            if i >= self.cfg.hold_window_ticks:
                i = 0
            self._i = i
            self._buf[i] = rpm
            if self._n < self.cfg.hold_window_ticks:
                self._n += 1
        if not self._pos_valid:
            self._pos = pos
            self._pos_t = now_us
            self._pos_valid = 1
        elif pos != self._pos:
            if self.pin_known:
                step = pos - self._pos
                pitch = self.cfg.pin_pitch16 >> 4
                if -pitch <= step <= pitch:
                    self.phase16 = (self.phase16 + (step << 4)) % self.cfg.pin_pitch16
                else:
                    self.pin_known = 0  # a jump of the counts: where the pins are is lost
            self._pos = pos
            self._pos_t = now_us

    def estimate(self):
        """Speed now, in rpm x ``den`` (least squares over the window; the plain
        newest sample x ``den`` until the window is full)."""
        w = self.cfg.hold_window_ticks
        if self._n < w:
            return self._buf[self._i] * self.den
        s = 0
        k = w - 1  # weight index of the newest
        j = self._i
        while k >= 0:
            s += self._wt[k] * self._buf[j]
            k -= 1
            j -= 1
            if j < 0:
                j = w - 1
        return s

    # -- in BRAKE ----------------------------------------------------------------------
    def engaged(self, rpm):
        """The speed collapse of an engagement (a sample below half the target; in the
        probe, below a quarter of the probe speed once it was reached)."""
        if self.probe:
            return self._stuck or (self._moving and rpm * 4 < self.cfg.pin_probe_rpm)
        return rpm * 2 < self.cfg.hold_target_rpm

    def current_mA(self, now_us, meas, rpm):
        """The hold's current (charging direction, mA) for this tick; 0 while coasting."""
        cfg = self.cfg
        if self.probe:
            # the probe: nothing until the block is in, then up to the probe speed at the
            # probe's small current and coast onto the next pin (pushed again only if
            # the speed decays below 3/4 of it)
            if not (meas.brake_engaged and meas.brake_in_place):
                return 0
            if not self._in:
                self._in = 1
                self._ack_t = now_us  # here: when the block was reported in
            if rpm * 2 >= cfg.pin_probe_rpm:
                self._moving = 1
            still = _PROBE_STILL_TICKS * cfg.tick_period_us
            if ticks_diff(now_us, self._ack_t) >= still and ticks_diff(now_us, self._pos_t) >= still:
                # pushed, and the counts have stood still this long: a pin rests on the block
                self._stuck = 1
                return 0
            if self._moving and rpm * 4 >= cfg.pin_probe_rpm * 3:
                self.coasting = 1  # up to speed: coast onto the pin, no push against it
                return 0
            self.coasting = 0
            return self._pi(cfg.pin_probe_rpm * self.den, cfg.probe_limit_mA)
        if meas.brake_engaged and not self._ack:
            self._ack = 1
            self._ack_t = now_us
            self._in_count = meas.brake_engage_in_count
        if meas.brake_engaged and meas.brake_in_place and not self._in:
            self._in = 1
            if self._ack:
                d = ticks_diff(now_us, self._ack_t)
                if d > 0:
                    self.travel_us = d
        maybe_in = self._in
        if not maybe_in and self.travel_us <= 0:
            # the travel is unknown (no engage test, none learned yet): the block may be
            # in from the command on; IN_PLACE comes a link's crossing after it is
            maybe_in = 1
        elif not maybe_in and self._ack:
            margin = (self.travel_us >> 3) + 2 * cfg.tick_period_us
            maybe_in = ticks_diff(now_us, self._ack_t) >= self.travel_us - margin
        if maybe_in and (not self.pin_known or self._pin_near(now_us, rpm)):
            self.coasting = 1
            return 0
        self.coasting = 0
        return self._pi(self.target, cfg.hold_limit_mA)

    def _pi(self, target, lim):
        cfg = self.cfg
        e = target - self.estimate()
        cur = (e * cfg.hold_kp_num) >> cfg.hold_kp_shift
        if cfg.hold_ki_num:
            acc = self.acc + e
            if acc > cfg.hold_acc_max:
                acc = cfg.hold_acc_max
            elif acc < -cfg.hold_acc_max:
                acc = -cfg.hold_acc_max
            self.acc = acc
            cur += (acc * cfg.hold_ki_num) >> cfg.hold_ki_shift
        if cur > lim:
            return lim
        if cur < -lim:
            return -lim
        return cur

    def _pin_near(self, now_us, rpm):
        """A pin passes the gap within ``pin_coast_us`` of now (before or after)."""
        if rpm < 1:
            return True  # no speed to time the pins with: keep the torque off
        cfg = self.cfg
        age = ticks_diff(now_us, self._pos_t) + cfg.tick_period_us  # the counts' sample time
        ahead = ((cfg.pin_pitch16 - self.phase16) * cfg.pin_k_num >> cfg.pin_k_shift) // rpm - age
        since = (self.phase16 * cfg.pin_k_num >> cfg.pin_k_shift) // rpm + age
        return ahead <= cfg.pin_coast_us or since <= cfg.pin_coast_us

    # -- after the engagement -------------------------------------------------------
    def collapsed(self, now_us):
        """The engagement was seen: learn where the pins are from the locked counts."""
        self._learn = 1
        self._learn_t = now_us
        self._lock_n = 0

    def learning(self):
        return self._learn

    def travel_after_collapse(self, now_us, meas):
        """In FLIGHT after a hop's brake, until the next brake command: the engage's
        IN_PLACE that arrived after the speed collapsed (counted by the brake client in
        ``meas.brake_engage_in_count``, even once the RELEASE went out) gives the ACK to
        IN_PLACE travel [us, host ticks as in BRAKE] for the next hop."""
        if self.probe or not self._ack or self._in:
            return
        if meas.brake_engage_in_count != self._in_count:
            self._in = 1
            d = ticks_diff(now_us, self._ack_t)
            if d > 0:
                self.travel_us = d

    def learn(self, now_us, meas, rpm, pos):
        """In FLIGHT: three samples at standstill in a row after a collapse mean the
        flywheel rests on the block, the pin at the gap: its counts are the pin's."""
        if not self._learn:
            return
        if ticks_diff(now_us, self._learn_t) > 20 * self.cfg.tick_period_us + self.travel_us:
            self._learn = 0  # released before we saw it locked: keep what we knew
            return
        r = self.cfg.brake_release_rpm
        if -r <= rpm <= r:
            self._lock_n += 1
            if self._lock_n >= 3:
                self.pin_known = 1
                self.phase16 = 0
                self._pos = pos
                self._pos_t = now_us
                self._pos_valid = 1
                self._learn = 0
        else:
            self._lock_n = 0

    def forget(self):
        """After a reset: the counts may have jumped (drive re-commissioned)."""
        self.pin_known = 0
        self._pos_valid = 0
        self._n = 0
        self._learn = 0


def block_out(meas):
    """The board reported the block out of the gap (release acknowledged, in place)."""
    return (not meas.brake_engaged) and meas.brake_in_place
