"""A model of the staleness contract for the state-machine tests (tests/test_controller_state_machine.py)."""

from firmware.ticks import ticks_diff


class SilenceModel:
    """The staleness contract of firmware/freshness.py, restated for the model: since
    the last new sample the drive's silence grows by the time between ticks, at most two
    periods per tick (a stalled host gave the drive no chance to answer); stale beyond
    stale_after_us of it, or at an age beyond twice that, or stamped ahead by more."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.stamp = None
        self.quiet = 0
        self.last = None

    def stale(self, now, stamp):
        lim = self.cfg.stale_after_us
        age = ticks_diff(now, stamp)
        if stamp != self.stamp:
            self.stamp = stamp
            quiet = max(age, 0)
        else:
            quiet = self.quiet + min(max(ticks_diff(now, self.last), 0), 2 * self.cfg.tick_period_us)
        self.quiet = min(quiet, 2 * lim)
        self.last = now
        return quiet > lim or age > 2 * lim or age < -lim
