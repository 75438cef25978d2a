"""How the real-time runner (host/realtime.py) waits for each deadline: sleep, then spin
the last stretch; how long that stretch is, learned from how late the OS wakes us.

Why a learned spin: ``time.sleep`` in this CPython (3.11) already sleeps on an absolute
deadline (``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``, seen with strace), and a
SCHED_FIFO thread gets no timer slack, so what is left of the wake-up error is the
kernel and the hypervisor handing the CPU back late: ~50 us typically on this VM, a
tail of hundreds of us under load. Spinning through that tail costs CPU, and a
real-time thread that spins too much meets the kernel's real-time throttling
(``kernel.sched_rt_runtime_us`` of every ``sched_rt_period_us``, 95 % by default, for
all real-time threads of a CPU together) and is then stopped for tens of ms. So the
spin is the learned p99.9 of the wake-up lateness plus a margin, but never more than
leaves the loop (spin plus its own tick's work) ``cpu_ceiling`` of one CPU: half, well
under the throttle, so that the HIL plant loop or another real-time thread fits beside.
"""

from __future__ import annotations

import gc
import time
from typing import Any

BIN_US = 10  # histogram resolution of the wake-up lateness


class SpinLearner:
    """Learns the wake-up lateness of ``sleep`` (``note(late_ns)`` after each one) and
    says how long before a deadline to stop sleeping (``spin_ns``); ``note_work`` after
    every tick.

    The lateness is kept as a histogram of ``BIN_US`` bins up to the largest spin
    allowed (all later wake-ups in the last bin: spinning cannot hide them anyway), its
    counts halved every ``window`` samples so that it follows a load that comes and
    goes (a new tail counts at once; an old one is forgotten in about ten windows).
    ``spin_us`` = p``quantile`` + ``margin_us``, within [``min_us``, the cap]; the cap
    is ``cpu_ceiling`` of the period minus the mean tick (over ``work_window`` ticks;
    the first estimate after 20): the throttling counts CPU time over a second, so the
    mean is what adds up (one tick stretched by a stall does not). Until the first
    tick estimate the spin is half the ceiling, until ``warmup`` sleeps the cap."""

    def __init__(self, period_us: int, quantile: float = 0.999, margin_us: int = 50, min_us: int = 30,
                 cpu_ceiling: float = 0.5, window: int = 2000, warmup: int = 200, work_window: int = 500) -> None:
        self.period_us = period_us
        self.quantile = quantile
        self.margin_us = margin_us
        self.min_us = min(min_us, period_us // 4)
        self.ceiling_us = int(period_us * cpu_ceiling)
        self.window = window
        self.warmup = warmup
        self.work_window = work_window
        self.bins = [0] * (self.ceiling_us // BIN_US + 1)
        self.n = 0  # samples in the histogram (after halving)
        self.seen = 0  # sleeps since the start
        self.ticks = 0
        self.work_us: int | None = None  # mean tick (None: not yet known)
        self._work_sum = 0
        self._work_n = 0
        self._since_halving = 0
        self.cap_us = self.ceiling_us
        self.spin_us = max(self.min_us, self.ceiling_us // 2)
        self.spin_ns = self.spin_us * 1000
        self.lateness_us: int | None = None  # the learned quantile (None: not yet)
        self.beyond_cap = False

    def note(self, late_ns: int) -> None:
        """One sleep's lateness (woke this long after the time asked; negative: early)."""
        i = late_ns // (BIN_US * 1000)
        if i < 0:
            i = 0
        elif i >= len(self.bins):
            i = len(self.bins) - 1
        self.bins[i] += 1
        self.n += 1
        self.seen += 1
        self._since_halving += 1
        if self._since_halving >= self.window:
            self._since_halving = 0
            for j in range(len(self.bins)):
                self.bins[j] >>= 1
            self.n = sum(self.bins)

    def note_work(self, work_ns: int) -> None:
        """How long one tick (and what runs after it) took [ns]."""
        self._work_sum += work_ns // 1000
        self._work_n += 1
        self.ticks += 1
        if self._work_n >= self.work_window or (self.work_us is None and self._work_n >= 20):
            self.work_us = self._work_sum // self._work_n
            self._work_sum = self._work_n = 0
            self._update()
        elif self.ticks % 50 == 0 and self.work_us is not None:
            self._update()

    def _update(self):
        self.cap_us = max(self.min_us, self.ceiling_us - self.work_us)
        if self.seen < self.warmup:
            self.spin_us = self.cap_us
        else:
            above = 0
            allowed = (1.0 - self.quantile) * self.n
            i = len(self.bins) - 1
            while i > 0 and above + self.bins[i] <= allowed:
                above += self.bins[i]
                i -= 1
            self.lateness_us = (i + 1) * BIN_US  # the upper edge of the quantile's bin
            self.beyond_cap = i == len(self.bins) - 1  # later than any spin could hide
            self.spin_us = min(self.cap_us, max(self.min_us, self.lateness_us + self.margin_us))
        self.spin_ns = self.spin_us * 1000

    def summary(self) -> dict[str, Any]:
        return {"spin_us": self.spin_us, "spin_cap_us": self.cap_us, "learned": True,
                "wake_late_p%s_us" % _pct_name(self.quantile): self.lateness_us,
                "wake_late_beyond_cap": self.beyond_cap, "mean_tick_us": self.work_us}


class FixedSpin:
    """A spin the caller chose (``run_realtime(spin_us=...)``): nothing learned."""

    def __init__(self, spin_us: int) -> None:
        self.spin_us = spin_us
        self.spin_ns = spin_us * 1000
        self._work_sum = 0
        self._work_n = 0

    def note(self, late_ns: int) -> None:
        pass

    def note_work(self, work_ns: int) -> None:
        self._work_sum += work_ns
        self._work_n += 1

    def summary(self) -> dict[str, Any]:
        return {"spin_us": self.spin_us, "learned": False,
                "mean_tick_us": self._work_sum // max(1, self._work_n) // 1000}


def _pct_name(q):
    return ("%g" % (q * 100)).replace(".", "_")


class SlackCollector:
    """The cyclic garbage collector, off during a run but not forgotten: at the start
    everything alive is frozen out of its reach (``gc.freeze``), and after a tick, when
    the young generation has grown past ``threshold`` objects and at least
    ``min_slack_ns`` remain before the loop must wait for its next deadline, a
    young-generation collection (every ``deep_every``-th one of the middle generation
    too) runs in that slack. Reference counting frees what a tick makes, so this
    rarely runs; it keeps a long run's reference cycles from growing without end."""

    def __init__(self, threshold: int = 700, min_slack_ns: int = 300_000, deep_every: int = 10) -> None:
        self.threshold = threshold
        self.min_slack_ns = min_slack_ns
        self.deep_every = deep_every
        self.collections = 0
        self.longest_ns = 0
        self.was_enabled = False

    def begin(self) -> None:
        self.was_enabled = gc.isenabled()
        gc.disable()
        gc.freeze()

    def maybe_collect(self, slack_ns: int) -> int:
        """Collect if worth it and ``slack_ns`` (time to spare now) allows; returns the
        time it took [ns] (0: nothing done)."""
        if slack_ns < self.min_slack_ns or gc.get_count()[0] < self.threshold:
            return 0
        t = time.monotonic_ns()
        self.collections += 1
        gc.collect(1 if self.collections % self.deep_every == 0 else 0)
        took = time.monotonic_ns() - t
        if took > self.longest_ns:
            self.longest_ns = took
        return took

    def end(self) -> None:
        gc.unfreeze()
        if self.was_enabled:
            gc.enable()

    def summary(self) -> dict[str, Any]:
        return {"gc_in_slack": self.collections, "gc_longest_us": round(self.longest_ns / 1000.0, 1)}
