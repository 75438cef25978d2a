"""Run a control loop in real time on the lab PC (CPython), failing safe.

Ticks are paced on the monotonic clock (sleep to just before the deadline, then spin);
Ctrl-C, SIGTERM, an exception anywhere or the end of the run all end in
``loop.safe()`` -- torque zero, drive disabled, brake released -- before the runner
returns or re-raises.
"""

import gc
import signal
import time


class StopRequested(BaseException):
    """Raised inside the run by SIGTERM so that the finally clause makes safe.

    A BaseException, like KeyboardInterrupt: libraries in the tick path turn any
    Exception into their own errors (python-can's slcan wraps its serial I/O so), and a
    stop must never be swallowed as a bus error."""


class PeriodStats:
    """Tick-to-tick period error in microseconds (p50, p99, max)."""

    def __init__(self, capacity=1_000_000):
        self.errors_us = []
        self.capacity = capacity
        self.stopped_by = None  # the signal's name when a stop ended the run early

    def add(self, error_us):
        if len(self.errors_us) < self.capacity:
            self.errors_us.append(error_us)

    def summary(self):
        e = sorted(abs(x) for x in self.errors_us)
        if not e:
            return {"ticks": 0, "stopped_by": self.stopped_by}

        def pct(q):
            return e[min(len(e) - 1, int(q / 100.0 * (len(e) - 1) + 0.5))]

        return {"ticks": len(e) + 1, "period_error_p50_us": pct(50), "period_error_p99_us": pct(99),
                "period_error_max_us": e[-1], "stopped_by": self.stopped_by}


def run_realtime(loop, period_us, duration_s=None, on_tick=None, spin_us=100):
    """Tick ``loop`` every ``period_us`` until ``duration_s`` passes or a stop arrives.

    ``on_tick(record)`` runs after each tick (display, recording). Returns PeriodStats.
    The loop is made safe on every way out. The cyclic collector is off during the run.
    """
    stats = PeriodStats()
    previous = {}

    def _stop(signum, frame):
        raise StopRequested(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, _stop)
        except ValueError:  # not the main thread: the caller handles signals
            pass
    period_ns = period_us * 1000
    start = time.monotonic_ns()
    deadline = start
    end = None if duration_s is None else start + int(duration_s * 1e9)
    last = None
    # cyclic GC pauses of several ms would show as overruns; reference counting frees
    # what the tick makes, so the collector can wait until the run ends
    gc_was_enabled = gc.isenabled()
    gc.disable()
    loop.begin()
    try:
        while end is None or deadline < end:
            deadline += period_ns
            while True:
                left = deadline - time.monotonic_ns()
                if left <= 0:
                    break
                if left > spin_us * 1000:
                    time.sleep((left - spin_us * 1000) / 1e9)
            now = time.monotonic_ns()
            if last is not None:
                stats.add((now - last - period_ns) / 1000.0)
            last = now
            rec = loop.tick()
            if on_tick is not None:
                on_tick(rec)
            if time.monotonic_ns() - deadline > 10 * period_ns:
                deadline = time.monotonic_ns()  # hopelessly late: re-anchor, the loop saw the overrun
    except (StopRequested, KeyboardInterrupt) as e:
        stats.stopped_by = str(e) if isinstance(e, StopRequested) else "SIGINT"
    finally:
        loop.safe()
        if gc_was_enabled:
            gc.enable()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return stats
