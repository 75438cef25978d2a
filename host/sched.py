"""The OS side of a real-time run on the lab PC (Linux): SCHED_FIFO and locked memory
(``request_realtime``, ``drop_realtime``), what the kernel allows (``rt_throttle``),
children started without the caller's policy (``children_without_realtime``) and a
controller that ends with the harness that started it (``end_with_parent``,
``parent_gone``). Nothing here raises for what the OS refuses: it is reported.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
from typing import Any, Iterator

log = logging.getLogger(__name__)

PR_SET_PDEATHSIG = 1


def end_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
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
    except (OSError, AttributeError) as e:
        log.debug("no parent-death signal (%s): the run polls parent_gone", e)
    return not parent_gone(parent_pid)


def parent_gone(parent_pid: int) -> bool:
    """True when our parent is no longer ``parent_pid`` (it died and we were re-parented)."""
    return os.getppid() != parent_pid


MCL_CURRENT, MCL_FUTURE = 1, 2
GRANT_HINT = ("real-time scheduling was refused: allow it for the lab user with an rtprio limit "
              "(/etc/security/limits.d/robbit.conf: '@robbit - rtprio 95' and '@robbit - memlock unlimited', "
              "then log in again), or run as root / with CAP_SYS_NICE and CAP_IPC_LOCK "
              "(setcap cap_sys_nice,cap_ipc_lock+ep on the interpreter); a PREEMPT_RT kernel "
              "(uname -v shows PREEMPT_RT) bounds the latency further")


def request_realtime(priority: int, lock_memory: bool = True) -> dict[str, Any]:
    """Ask for SCHED_FIFO at ``priority`` (1-99; 0: do not ask) for the calling thread
    (and the threads it starts later) and, with ``lock_memory``, mlockall so that no page
    of the run is paged out under memory pressure. Never raises: returns what was
    granted, for timing.json -- ``{"policy", "priority", "memory_locked", "errors",
    "how_to_grant"}`` (the last only when something was refused)."""
    errors: list[str] = []
    got: dict[str, Any] = {"requested_priority": priority, "policy": "SCHED_OTHER", "priority": 0,
                           "memory_locked": False, "errors": errors}
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError, ValueError) as e:
            errors.append("SCHED_FIFO %d: %s" % (priority, e))
    if lock_memory:
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                errors.append("mlockall: %s" % os.strerror(ctypes.get_errno()))
            else:
                got["memory_locked"] = True
        except (OSError, AttributeError) as e:
            errors.append("mlockall: %s" % e)
    try:
        policy = os.sched_getscheduler(0)
        got["policy"] = {getattr(os, "SCHED_FIFO", -1): "SCHED_FIFO", getattr(os, "SCHED_RR", -2): "SCHED_RR"}.get(
            policy, "SCHED_OTHER")
        got["priority"] = os.sched_getparam(0).sched_priority
    except (OSError, AttributeError) as e:
        log.debug("scheduling policy unknown (%s)", e)
    try:
        got["preempt_rt"] = "PREEMPT_RT" in os.uname().version or os.path.exists("/sys/kernel/realtime")
    except OSError:
        got["preempt_rt"] = False
    got["timer_slack_ns"] = _least_timer_slack()
    got["rt_throttle"] = rt_throttle()
    try:
        got["cpus"] = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError) as e:
        log.debug("CPU affinity unknown (%s)", e)
    if errors:
        got["how_to_grant"] = GRANT_HINT
    return got


def with_locked_memory(granted: dict[str, Any], locked: dict[str, Any] | None) -> dict[str, Any]:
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


def _least_timer_slack() -> int | None:
    """Ask for 1 ns of timer slack (the kernel's default is 50 us, by which it may delay
    a wake-up of a normal thread to group it with others; a real-time thread gets none
    anyway). Returns the slack now in force [ns], or None where prctl is missing."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
        return int(libc.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))
    except (OSError, AttributeError) as e:
        log.debug("timer slack unknown (%s)", e)
        return None


def rt_throttle(root: str = "/proc/sys/kernel") -> dict[str, int | float | None]:
    """The kernel's real-time throttling: real-time threads of a CPU together may run
    ``sched_rt_runtime_us`` of every ``sched_rt_period_us`` (-1: no limit), then are
    stopped for the rest; ``rt_share_limit`` is that fraction (None: unlimited/unknown)."""
    out: dict[str, int | float | None] = {}
    for name in ("sched_rt_runtime_us", "sched_rt_period_us"):
        try:
            with open(os.path.join(root, name)) as f:
                out[name] = int(f.read().strip())
        except (OSError, ValueError):
            out[name] = None
    runtime, period = out["sched_rt_runtime_us"], out["sched_rt_period_us"]
    out["rt_share_limit"] = round(runtime / period, 4) if runtime is not None and runtime >= 0 and period else None
    return out


def drop_realtime() -> None:
    """Back to SCHED_OTHER and unlocked memory (after the run; never raises)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError) as e:
        log.debug("SCHED_OTHER not set again (%s)", e)
    try:
        import ctypes

        ctypes.CDLL(None).munlockall()
    except (OSError, AttributeError) as e:
        log.debug("memory not unlocked (%s)", e)


@contextlib.contextmanager
def children_without_realtime() -> Iterator[None]:
    """Processes started inside this block begin with the normal policy, not this
    thread's real-time one (SCHED_RESET_ON_FORK on the calling thread for the block;
    threads it started before keep theirs). A harness starts ``robbit run`` so: the
    controller asks for its own priority as it does from a shell, instead of running
    its interpreter start-up (about 175 ms of CPU) at the harness's, where ftrace saw it
    hold a CPU that the harness's brake thread waited 174 ms for."""
    flag = getattr(os, "SCHED_RESET_ON_FORK", 0)
    policy: int | None
    try:
        policy = os.sched_getscheduler(0) & ~flag
        param = os.sched_getparam(0)
    except (OSError, AttributeError):
        policy = None
    if not flag or policy is None or policy not in (getattr(os, "SCHED_FIFO", None), getattr(os, "SCHED_RR", None)):
        yield
        return
    os.sched_setscheduler(0, policy | flag, param)
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy, param)
