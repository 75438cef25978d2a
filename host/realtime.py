"""Run a control loop in real time on the lab PC (CPython), failing safe.

Ticks are paced on the monotonic clock (sleep to just before the deadline, then spin
for a stretch learned from the OS's wake-up lateness and kept well below the kernel's
real-time throttling: host/pacing.py);
Ctrl-C, SIGTERM, an exception anywhere or the end of the run all end in
``loop.safe()`` -- torque zero, drive disabled, brake released -- before the runner
returns or re-raises; a second signal during that safe path is only noted.
"""

from __future__ import annotations

import logging
import os
import signal
import time
from types import FrameType
from typing import Any, Callable, Literal, Protocol

from host.pacing import FixedSpin, SlackCollector, SpinLearner
# the OS's grant, here for the callers that import it with the runner (host/sched.py)
from host.sched import (children_without_realtime, drop_realtime, end_with_parent, parent_gone,  # noqa: F401
                        request_realtime, rt_throttle, with_locked_memory)

log = logging.getLogger(__name__)


class RealtimeLoop(Protocol):
    """What ``run_realtime`` ticks: the controller's loop (firmware.control_loop) or a
    test's stand-in."""

    def begin(self) -> object:
        """Before the first tick."""

    def tick(self) -> object:
        """One control tick; returns its record (for ``on_tick``)."""

    def safe(self) -> object:
        """Torque zero, drive disabled, brake released; idempotent."""


class StopRequested(BaseException):
    """Raised inside the run by SIGTERM so that the finally clause makes safe.

    A BaseException, like KeyboardInterrupt: libraries in the tick path turn any
    Exception into their own errors (python-can's slcan wraps its serial I/O so), and a
    stop must never be swallowed as a bus error."""


class PeriodStats:
    """Tick-to-tick period error in microseconds (p50, p99, max)."""

    def __init__(self, capacity: int = 1_000_000) -> None:
        self.errors_us: list[float] = []
        self.capacity = capacity
        self.stopped_by: str | None = None  # the signal's name when a stop ended the run early
        self.stop_reason: str | None = None  # why the run ended early (None: its duration passed)
        self.loop: dict[str, Any] = {}  # how the run was paced (run_realtime)

    def add(self, error_us: float) -> None:
        """One tick-to-tick period error [us] (beyond ``capacity`` dropped)."""
        if len(self.errors_us) < self.capacity:
            self.errors_us.append(error_us)

    def summary(self) -> dict[str, Any]:
        """timing.json's figures: ticks, period error p50/p99/max [us], stopped_by."""
        e = sorted(abs(x) for x in self.errors_us)
        if not e:
            return {"ticks": 0, "stopped_by": self.stopped_by}

        def pct(q: float) -> float:
            return e[min(len(e) - 1, int(q / 100.0 * (len(e) - 1) + 0.5))]

        return {"ticks": len(e) + 1, "period_error_p50_us": pct(50), "period_error_p99_us": pct(99),
                "period_error_max_us": e[-1], "stopped_by": self.stopped_by}


# a tick that starts more than this fraction of a period after its deadline moves the
# schedule to itself instead of catching up: ticks run back to back after a stall only
# make a burst of short periods (and the controller takes its time from the clock)
REANCHOR_FRACTION = 4


# the spin of a thread without real-time scheduling (the learned one needs SCHED_FIFO)
NORMAL_THREAD_SPIN_US = 100


def _realtime_thread() -> bool:
    try:
        return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (OSError, AttributeError) as e:
        log.debug("scheduling policy unknown (%s): taken as not real-time", e)
        return False


class StopSignals:
    """SIGINT and SIGTERM for one run (a context manager; main thread only).

    While ``armed`` the first of them raises StopRequested where the run is; every
    later one, and every one after ``disarm()`` (the safe path), is only noted in
    ``received``: a second Ctrl-C must never interrupt the safe state half-way. On exit
    the previous handlers are back. Off the main thread it installs nothing (the caller
    handles signals there)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: list[str] = []  # signal names, in order of arrival
        self.armed = False
        self.previous: dict[int, Any] = {}  # signal -> the handler it had

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.received.append(signal.Signals(signum).name)
        if self.armed:
            self.armed = False  # before the raise: nothing after this one raises
            raise StopRequested(signal.Signals(signum).name)

    def disarm(self) -> None:
        """From now on a signal is only noted (the safe path)."""
        self.armed = False

    def __enter__(self) -> StopSignals:
        for sig in self.SIGNALS:
            try:
                self.previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: the caller handles signals there
                log.debug("not the main thread: no handler for %s", signal.Signals(sig).name)
        self.armed = bool(self.previous)
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.armed = False
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}
        return False


def safe_uninterruptibly(signals: StopSignals, safe: Callable[[], object]) -> object:
    """Disarm ``signals`` and call ``safe()``; a stop that slipped in before the disarm
    (it raised StopRequested here) only makes it start again -- ``safe`` is idempotent."""
    while True:
        try:
            signals.disarm()
            return safe()
        except StopRequested:
            continue


def run_realtime(loop: RealtimeLoop, period_us: int, duration_s: float | None = None,
                 on_tick: Callable[[Any], object] | None = None,
                 spin_us: int | None = None, signals: StopSignals | None = None,
                 watch: Callable[[], str | None] | None = None, watch_every: int = 50) -> PeriodStats:
    """Tick ``loop`` every ``period_us`` until ``duration_s`` passes or a stop arrives.

    ``on_tick(record)`` runs after each tick (display, recording). ``watch()`` runs
    every ``watch_every`` ticks and returns None, or the reason to end the run now (the
    harness that started us died, the link is gone). ``signals``: a StopSignals the
    caller entered (to keep the safe path it runs afterwards uninterruptible too);
    without one the run uses its own. ``spin_us``: spin this long before each deadline
    (None: learned, host/pacing.py, where the thread has real-time scheduling; 100 us
    where not). Returns PeriodStats, with ``stop_reason`` set
    (None: the duration passed) and ``loop`` (how it was paced: spin, CPU share,
    missed deadlines, collections). The loop is made safe on every way out, and a
    second stop signal cannot interrupt that. The cyclic collector runs only in slack
    time during the run.
    """
    if signals is None:
        with StopSignals() as own:
            return run_realtime(loop, period_us, duration_s, on_tick, spin_us, own, watch, watch_every)
    collector = SlackCollector()
    stats = PeriodStats()
    schedule = _Schedule(period_us, duration_s, _pacer(spin_us, period_us))
    collector.begin()
    loop.begin()
    try:
        stats.stop_reason = _tick_until_done(loop, schedule, stats, collector, on_tick, watch, watch_every)
    except (StopRequested, KeyboardInterrupt) as stop:
        stats.stop_reason = str(stop) or type(stop).__name__
        stats.stopped_by = str(stop) if isinstance(stop, StopRequested) else "SIGINT"
    finally:
        safe_uninterruptibly(signals, loop.safe)
        collector.end()
    stats.loop = dict(schedule.summary(), **collector.summary())
    return stats


def _pacer(spin_us: int | None, period_us: int) -> FixedSpin | SpinLearner:
    """The spin before each deadline: ``spin_us`` when given, else learned on a
    real-time thread, else a fixed short one (host/pacing.py)."""
    if spin_us is not None:
        return FixedSpin(spin_us)
    if _realtime_thread():
        return SpinLearner(period_us)
    # a normal thread that spins is only scheduled worse (the fair scheduler counts
    # the spin against it): p99 4.0 ms against 0.77 ms unloaded (benchmarks/README.md)
    return FixedSpin(NORMAL_THREAD_SPIN_US)


def _tick_until_done(loop: RealtimeLoop, schedule: _Schedule, stats: PeriodStats, collector: SlackCollector,
                     on_tick: Callable[[Any], object] | None, watch: Callable[[], str | None] | None,
                     watch_every: int) -> str | None:
    """Tick on the schedule until its end (returns None) or ``watch()`` gives a reason
    to end (returns it); the collector runs in the slack after each tick."""
    n = 0
    while schedule.more():
        now = schedule.wait(stats)
        rec = loop.tick()
        if on_tick is not None:
            on_tick(rec)
        n += 1
        if watch is not None and n % watch_every == 0:
            reason = watch()
            if reason:
                return reason
        schedule.after_tick(now, collector)
    return None


class _Schedule:
    """The deadlines of one run on the monotonic clock [ns], paced by ``pacer``
    (host/pacing.py): sleep to just before each deadline, then spin to it. A tick that
    starts more than 1/REANCHOR_FRACTION of a period late moves the schedule to itself."""

    def __init__(self, period_us: int, duration_s: float | None, pacer: FixedSpin | SpinLearner) -> None:
        self.pacer = pacer
        self.period_ns = period_us * 1000
        self.reanchor_ns = self.period_ns // REANCHOR_FRACTION
        self.start = time.monotonic_ns()
        self.cpu0 = time.thread_time_ns()
        self.deadline = self.start
        self.end = None if duration_s is None else self.start + int(duration_s * 1e9)
        self.last: int | None = None  # the previous tick's start [ns]
        self.missed = 0  # deadlines passed over after a stall
        self.spun_ns = 0

    def more(self) -> bool:
        """Whether another tick is due before the end."""
        return self.end is None or self.deadline < self.end

    def wait(self, stats: PeriodStats) -> int:
        """Sleep and spin to the next deadline; the period since the last tick goes to
        ``stats``. Returns the tick's start [ns]."""
        mono = time.monotonic_ns
        pacer = self.pacer
        self.deadline += self.period_ns
        deadline = self.deadline
        spin_ns = pacer.spin_ns
        left = deadline - mono()
        if left > spin_ns:
            target = deadline - spin_ns
            time.sleep((left - spin_ns) / 1e9)  # an absolute deadline inside CPython
            woke = mono()
            pacer.note(woke - target)
        else:
            woke = mono()
        while mono() < deadline:
            pass
        now = mono()
        self.spun_ns += now - woke
        if now - deadline > self.reanchor_ns:
            self.missed += (now - deadline) // self.period_ns
            self.deadline = now  # late: the schedule goes on from this tick
        if self.last is not None:
            stats.add((now - self.last - self.period_ns) / 1000.0)
        self.last = now
        return now

    def after_tick(self, now: int, collector: SlackCollector) -> None:
        """The tick that started at ``now`` [ns] is done: its work time to the pacer,
        the slack up to the next spin to the collector."""
        done = time.monotonic_ns()
        self.pacer.note_work(done - now)
        collector.maybe_collect(self.deadline + self.period_ns - self.pacer.spin_ns - done)

    def summary(self) -> dict[str, Any]:
        """How the run was paced: the pacer's figures, CPU and spin shares of the wall
        time, deadlines missed."""
        wall = max(1, time.monotonic_ns() - self.start)
        return dict(self.pacer.summary(), cpu_share=round((time.thread_time_ns() - self.cpu0) / wall, 3),
                    spin_share=round(self.spun_ns / wall, 3), missed_deadlines=self.missed)
