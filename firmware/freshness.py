"""Is the drive's latest sample stale? Judged on the drive's silence as the host heard it.

The drive answers every SYNC of ours with its TPDO1, so a silent drive is one that let
the host's ticks go by unanswered. Silence is counted in the time between ticks since
the last new sample (a new ``meas.stamp_us``), at most two periods per tick, and the
sample is stale beyond ``stale_after_us`` of it. A host that itself stalled (no tick, no
SYNC sent, no frame read) did not give the drive its chance: its first tick after the
stall may not find the answer in yet, and that is no fault (issue 16: a loaded host
ended real-time runs in "stale measurement" so; the loop's overrun check judges the
host's own lateness). Whatever the host does, a sample older than twice
``stale_after_us`` on the clock is stale, and one stamped more than ``stale_after_us``
ahead of now is wrong. So with ticks on time a silent link is found after
``stale_after_us``, as before, and at the first tick past twice that at the latest.

Allocation-free, small ints: runs in the control tick on the board too.
"""

from firmware.ticks import ticks_diff


class Freshness:
    """Call ``stale(now_us, meas)`` once every tick, in any state; 1 when stale."""

    def __init__(self, config):
        self.limit_us = config.stale_after_us
        self.wall_us = 2 * config.stale_after_us
        self.step_us = 2 * config.tick_period_us  # the most one tick adds to the silence
        self.quiet_us = 0  # the drive's silence as heard, since its last new sample
        self._stamp = 0
        self._seen = 0
        self._last_us = 0

    def stale(self, now_us, meas):
        age = ticks_diff(now_us, meas.stamp_us)
        if meas.stamp_us != self._stamp or not self._seen:
            self._stamp = meas.stamp_us  # a new sample: silent since it arrived
            self._seen = 1
            quiet = age if age > 0 else 0
        else:
            dt = ticks_diff(now_us, self._last_us)
            if dt > self.step_us:
                dt = self.step_us  # the host was late: not the drive's silence
            elif dt < 0:
                dt = 0
            quiet = self.quiet_us + dt
        if quiet > self.wall_us:
            quiet = self.wall_us  # bounded (a small int on the board)
        self._last_us = now_us
        self.quiet_us = quiet
        if quiet > self.limit_us or age > self.wall_us or age < -self.limit_us:
            return 1
        return 0
