"""Run a control loop in real time on the lab PC (CPython), failing safe.

Ticks are paced on the monotonic clock (sleep to just before the deadline, then spin
for a stretch learned from the OS's wake-up lateness and kept well below the kernel's
real-time throttling: host/pacing.py);
Ctrl-C, SIGTERM, an exception anywhere or the end of the run all end in
``loop.safe()`` -- torque zero, drive disabled, brake released -- before the runner
returns or re-raises; a second signal during that safe path is only noted.
"""

import contextlib
import os
import signal
import time

from host.pacing import FixedSpin, SlackCollector, SpinLearner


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
        self.loop = {}  # how the run was paced (run_realtime)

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


# a tick that starts more than this fraction of a period after its deadline moves the
# schedule to itself instead of catching up: ticks run back to back after a stall only
# make a burst of short periods (and the controller takes its time from the clock)
REANCHOR_FRACTION = 4


# the spin of a thread without real-time scheduling (the learned one needs SCHED_FIFO)
NORMAL_THREAD_SPIN_US = 100


def _realtime_thread():
    try:
        return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except (OSError, AttributeError):
        return False


class StopSignals:
    """SIGINT and SIGTERM for one run (a context manager; main thread only).

    While ``armed`` the first of them raises StopRequested where the run is; every
    later one, and every one after ``disarm()`` (the safe path), is only noted in
    ``received``: a second Ctrl-C must never interrupt the safe state half-way. On exit
    the previous handlers are back. Off the main thread it installs nothing (the caller
    handles signals there)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received = []  # signal names, in order of arrival
        self.armed = False
        self.previous = {}

    def _handler(self, signum, frame):
        self.received.append(signal.Signals(signum).name)
        if self.armed:
            self.armed = False  # before the raise: nothing after this one raises
            raise StopRequested(signal.Signals(signum).name)

    def disarm(self):
        self.armed = False

    def __enter__(self):
        for sig in self.SIGNALS:
            try:
                self.previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread
                pass
        self.armed = bool(self.previous)
        return self

    def __exit__(self, *exc):
        self.armed = False
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
        self.previous = {}
        return False


def safe_uninterruptibly(signals, safe):
    """Disarm ``signals`` and call ``safe()``; a stop that slipped in before the disarm
    (it raised StopRequested here) only makes it start again -- ``safe`` is idempotent."""
    while True:
        try:
            signals.disarm()
            return safe()
        except StopRequested:
            continue


def run_realtime(loop, period_us, duration_s=None, on_tick=None, spin_us=None, signals=None, watch=None,
                 watch_every=50):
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
    if spin_us is not None:
        pacer = FixedSpin(spin_us)
    elif _realtime_thread():
        pacer = SpinLearner(period_us)
    else:
        # a normal thread that spins is only scheduled worse (the fair scheduler counts
        # the spin against it): p99 4.0 ms against 0.77 ms unloaded (benchmarks/README.md)
        pacer = FixedSpin(NORMAL_THREAD_SPIN_US)
    collector = SlackCollector()
    stats = PeriodStats()
    stats.stop_reason = None
    period_ns = period_us * 1000
    reanchor_ns = period_ns // REANCHOR_FRACTION
    mono = time.monotonic_ns
    start = mono()
    cpu0 = time.thread_time_ns()
    deadline = start
    end = None if duration_s is None else start + int(duration_s * 1e9)
    last = None
    n = 0
    missed = 0
    spun_ns = 0
    collector.begin()
    loop.begin()
    try:
        while end is None or deadline < end:
            deadline += period_ns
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
            spun_ns += now - woke
            if now - deadline > reanchor_ns:
                missed += (now - deadline) // period_ns
                deadline = now  # late: the schedule goes on from this tick
            if last is not None:
                stats.add((now - last - period_ns) / 1000.0)
            last = now
            rec = loop.tick()
            if on_tick is not None:
                on_tick(rec)
            n += 1
            if watch is not None and n % watch_every == 0:
                reason = watch()
                if reason:
                    stats.stop_reason = reason
                    break
            done = mono()
            pacer.note_work(done - now)
            collector.maybe_collect(deadline + period_ns - pacer.spin_ns - done)
    except (StopRequested, KeyboardInterrupt) as stop:
        stats.stop_reason = str(stop) or type(stop).__name__
        stats.stopped_by = str(stop) if isinstance(stop, StopRequested) else "SIGINT"
    finally:
        safe_uninterruptibly(signals, loop.safe)
        collector.end()
    wall = max(1, mono() - start)
    stats.loop = dict(pacer.summary(), cpu_share=round((time.thread_time_ns() - cpu0) / wall, 3),
                      spin_share=round(spun_ns / wall, 3), missed_deadlines=missed, **collector.summary())
    return stats


PR_SET_PDEATHSIG = 1


def end_with_parent(parent_pid, sig=signal.SIGTERM):
    """Have the kernel send ``sig`` to this process when ``parent_pid`` (our parent,
    e.g. the HIL harness) dies (Linux prctl PR_SET_PDEATHSIG), so that a SIGKILLed
    harness does not leave its controller running against a dead link. Returns False
    when ``parent_pid`` is no longer our parent (it died before the call and we were
    re-parented: the caller must stop at once). Where prctl is missing (not Linux) only
    the pid check is left: the run polls ``parent_gone``."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass
    return not parent_gone(parent_pid)


def parent_gone(parent_pid):
    """True when our parent is no longer ``parent_pid`` (it died and we were re-parented)."""
    return os.getppid() != parent_pid


MCL_CURRENT, MCL_FUTURE = 1, 2
GRANT_HINT = ("real-time scheduling was refused: allow it for the lab user with an rtprio limit "
              "(/etc/security/limits.d/robbit.conf: '@robbit - rtprio 95' and '@robbit - memlock unlimited', "
              "then log in again), or run as root / with CAP_SYS_NICE and CAP_IPC_LOCK "
              "(setcap cap_sys_nice,cap_ipc_lock+ep on the interpreter); a PREEMPT_RT kernel "
              "(uname -v shows PREEMPT_RT) bounds the latency further")


def request_realtime(priority, lock_memory=True):
    """Ask for SCHED_FIFO at ``priority`` (1-99; 0: do not ask) for the calling thread
    (and the threads it starts later) and, with ``lock_memory``, mlockall so that no page
    of the run is paged out under memory pressure. Never raises: returns what was
    granted, for timing.json -- ``{"policy", "priority", "memory_locked", "errors",
    "how_to_grant"}`` (the last only when something was refused)."""
    got = {"requested_priority": priority, "policy": "SCHED_OTHER", "priority": 0, "memory_locked": False,
           "errors": []}
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError, ValueError) as e:
            got["errors"].append("SCHED_FIFO %d: %s" % (priority, e))
    if lock_memory:
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                got["errors"].append("mlockall: %s" % os.strerror(ctypes.get_errno()))
            else:
                got["memory_locked"] = True
        except (OSError, AttributeError) as e:
            got["errors"].append("mlockall: %s" % e)
    try:
        policy = os.sched_getscheduler(0)
        got["policy"] = {getattr(os, "SCHED_FIFO", -1): "SCHED_FIFO", getattr(os, "SCHED_RR", -2): "SCHED_RR"}.get(
            policy, "SCHED_OTHER")
        got["priority"] = os.sched_getparam(0).sched_priority
    except (OSError, AttributeError):
        pass
    try:
        got["preempt_rt"] = "PREEMPT_RT" in os.uname().version or os.path.exists("/sys/kernel/realtime")
    except OSError:
        got["preempt_rt"] = False
    got["timer_slack_ns"] = _least_timer_slack()
    got["rt_throttle"] = rt_throttle()
    try:
        got["cpus"] = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        pass
    if got["errors"]:
        got["how_to_grant"] = GRANT_HINT
    return got


def with_locked_memory(granted: dict, locked: dict | None) -> dict:
    """``granted`` (request_realtime for a run's thread, without locking) completed by
    ``locked`` (an earlier request_realtime that locked the memory, or None): its
    memory lock, its errors and its hint how to grant what was refused."""
    locked = locked or {"memory_locked": False, "errors": []}
    granted["memory_locked"] = locked["memory_locked"]
    granted["errors"] += [e for e in locked["errors"] if e not in granted["errors"]]
    if granted["errors"]:
        granted.setdefault("how_to_grant", locked.get("how_to_grant"))
    return granted


PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30


def _least_timer_slack():
    """Ask for 1 ns of timer slack (the kernel's default is 50 us, by which it may delay
    a wake-up of a normal thread to group it with others; a real-time thread gets none
    anyway). Returns the slack now in force [ns], or None where prctl is missing."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
        return int(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
    except (OSError, AttributeError):
        return None


def rt_throttle(root="/proc/sys/kernel"):
    """The kernel's real-time throttling: real-time threads of a CPU together may run
    ``sched_rt_runtime_us`` of every ``sched_rt_period_us`` (-1: no limit), then are
    stopped for the rest; ``rt_share_limit`` is that fraction (None: unlimited/unknown)."""
    out = {}
    for name in ("sched_rt_runtime_us", "sched_rt_period_us"):
        try:
            with open(os.path.join(root, name)) as f:
                out[name] = int(f.read().strip())
        except (OSError, ValueError):
            out[name] = None
    runtime, period = out["sched_rt_runtime_us"], out["sched_rt_period_us"]
    out["rt_share_limit"] = round(runtime / period, 4) if runtime is not None and runtime >= 0 and period else None
    return out


def drop_realtime():
    """Back to SCHED_OTHER and unlocked memory (after the run; never raises)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        import ctypes

        ctypes.CDLL(None).munlockall()
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def children_without_realtime():
    """Processes started inside this block begin with the normal policy, not this
    thread's real-time one (SCHED_RESET_ON_FORK on the calling thread for the block;
    threads it started before keep theirs). A harness starts ``robbit run`` so: the
    controller asks for its own priority as it does from a shell, instead of running
    its interpreter start-up (about 175 ms of CPU) at the harness's, where ftrace saw it
    hold a CPU that the harness's brake thread waited 174 ms for."""
    flag = getattr(os, "SCHED_RESET_ON_FORK", 0)
    try:
        policy = os.sched_getscheduler(0) & ~flag
        param = os.sched_getparam(0)
    except (OSError, AttributeError):
        policy = None
    if not flag or policy not in (getattr(os, "SCHED_FIFO", None), getattr(os, "SCHED_RR", None)):
        yield
        return
    os.sched_setscheduler(0, policy | flag, param)
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)
