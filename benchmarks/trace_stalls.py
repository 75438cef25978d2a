"""Where a real-time process loses its CPU: run a command under the kernel's scheduler
trace (ftrace, its own instance) and report every stall longer than a threshold.

    .venv/bin/python benchmarks/trace_stalls.py --ms 6 -- .venv/bin/robbit hil --clock realtime

Two kinds of stall, told apart by what the trace holds:

* ``cpu silent``: a CPU that was running a task recorded no event at all -- no timer
  interrupt, no switch, no wake-up -- for that long. A busy CPU takes a timer
  interrupt at least every tick (4 ms at HZ=250: keep ``--ms`` above it), so a longer
  silence means the CPU itself was not running: the hypervisor had descheduled the
  virtual CPU (``steal`` in /proc/stat), or interrupts were off. No scheduling policy
  in the guest helps.
* ``rt wait``: a real-time (SCHED_FIFO/RR) task was runnable but not running, with
  what ran on each CPU meanwhile: same-priority real-time tasks (FIFO does not time-
  slice them), or ordinary tasks in the kernel (a ``PREEMPT_NONE`` kernel preempts
  them only where they yield).

With ``--blocked``, also every uninterruptible sleep (D state) of a real-time task,
by the kernel function it waited in (its stack is traced at the switch), with how long
it waited: a tty read or poll waiting for the tty's flush worker shows as
``n_tty_read`` / ``n_tty_poll``.

Needs root and tracefs (mounted here if it is not). Prints the stalls, the steal time
across the run and the command's exit status; exits with the command's. Setting up
the instance allocates its buffer inside the kernel, which on a PREEMPT_NONE kernel
holds a CPU for most of a second (seen: a SCHED_FIFO controller running beside it
waited 754 ms); that happens before the command starts, so trace the run itself,
never alongside another real-time run.
"""

import argparse
import bisect
import collections
import os
import re
import subprocess
import sys
import time

TRACEFS = "/sys/kernel/tracing"
INSTANCE = "robbit_stalls"
EVENTS = ("sched/sched_switch", "sched/sched_wakeup", "timer/hrtimer_expire_entry",
          "irq_vectors/local_timer_entry")
LINE = re.compile(r"^\s*(.+?)-(\d+)\s+\[(\d+)\]\s+\S+\s+([\d.]+): (\w+): (.*)")
SWITCH = re.compile(r"prev_comm=(.*?) prev_pid=(\d+) prev_prio=(\d+) prev_state=(\S+) ==> "
                    r"next_comm=(.*?) next_pid=(\d+) next_prio=(\d+)")
STACK = re.compile(r"^\s*(.+?)-(\d+)\s+\[(\d+)\]\s+\S+\s+([\d.]+): <stack trace>")
WAKEUP = re.compile(r"comm=(.*?) pid=(\d+) prio=(\d+) target_cpu=(\d+)")
RT_PRIO = 100  # the kernel's prio below 100 is a real-time task (99 - rtprio)


def _write(path, text):
    with open(path, "w") as f:
        f.write(text)


BLOCKED_TRIGGER = "stacktrace if prev_state == 2 && prev_prio < %d" % RT_PRIO
# where a blocked real-time task is said to wait: the first of these (in this order,
# the specific before the generic) found in its stack
WAIT_SITES = ("n_tty_read", "n_tty_poll", "n_tty_write", "n_tty_ioctl", "tty_write", "do_fsync",
              "file_write_and_wait_range", "folio_wait_bit", "exc_page_fault", "kernel_clone",
              "__flush_work", "mutex_lock", "down_read", "down_write")


def open_instance(buffer_mb, blocked=False):
    """A private ftrace instance with the scheduler and timer events, mono clock,
    ``buffer_mb`` per CPU (the oldest events are overwritten when it is full)."""
    if not os.path.isdir(os.path.join(TRACEFS, "instances")):
        subprocess.run(["mount", "-t", "tracefs", "nodev", TRACEFS], check=False)
    inst = os.path.join(TRACEFS, "instances", INSTANCE)
    if not os.path.isdir(inst):
        os.mkdir(inst)
    _write(os.path.join(inst, "tracing_on"), "0")
    _write(os.path.join(inst, "trace_clock"), "mono")  # the same clock as time.monotonic()
    _write(os.path.join(inst, "buffer_size_kb"), str(int(buffer_mb * 1024)))
    _write(os.path.join(inst, "trace"), "")
    for ev in EVENTS:
        p = os.path.join(inst, "events", ev, "enable")
        if os.path.exists(p):
            _write(p, "1")
    set_blocked_trigger(inst, blocked)
    return inst


def set_blocked_trigger(inst, on):
    """The stack trace at each D-state switch of a real-time task, on or off."""
    trigger = os.path.join(inst, "events", "sched", "sched_switch", "trigger")
    try:
        _write(trigger, "!" + BLOCKED_TRIGGER)  # a previous run's, if any
    except OSError:
        pass
    if on:
        _write(trigger, BLOCKED_TRIGGER)


def _syscall_of(frames):
    """The system call a stack is in (the frame below do_syscall_64), else its last frame."""
    if "do_syscall_64" in frames and frames.index("do_syscall_64") > 0:
        return frames[frames.index("do_syscall_64") - 1]
    return frames[-1] if frames else "?"


def blocked_waits(lines):
    """{(task, site): [waits in s]} for real-time tasks switched out in D state.

    The trigger's stack comes after its switch, from the same task and CPU, with other
    CPUs' events possibly in between: it is matched to the task's open wait."""
    out = collections.defaultdict(list)
    pending = {}  # pid -> [since, task, site]
    i = 0
    while i < len(lines):
        line = lines[i]
        i += 1
        st = STACK.match(line)
        if st:
            frames = []
            while i < len(lines) and lines[i].lstrip().startswith("=>"):
                frames.append(lines[i].strip()[3:].split("+")[0])
                i += 1
            wait = pending.get(int(st.group(2)))
            if wait is not None and wait[2] is None:
                wait[2] = next((f for f in WAIT_SITES if f in frames), None) or _syscall_of(frames)
            continue
        m = LINE.match(line)
        if not m or m.group(5) != "sched_switch":
            continue
        s = SWITCH.search(m.group(6))
        if not s:
            continue
        t = float(m.group(4))
        back = pending.pop(int(s.group(6)), None)
        if back is not None:
            out[(back[1], back[2] or "?")].append(t - back[0])
        if s.group(4) == "D" and int(s.group(3)) < RT_PRIO:
            pending[int(s.group(2))] = [t, "%s/%s" % (s.group(1), s.group(2)), None]
    return out


def steal_ticks():
    """Per-CPU steal time [USER_HZ ticks] from /proc/stat."""
    out = {}
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith("cpu") and line[3].isdigit():
                v = line.split()
                out[int(v[0][3:])] = int(v[8])
    return out


def parse(lines, ms):
    """(silences, rt_waits) longer than ``ms`` from ftrace text lines."""
    thr = ms / 1000.0
    last_event, running = {}, {}
    silences, waits = [], []
    runnable = {}  # pid -> since [s], for real-time tasks
    history = collections.defaultdict(list)  # cpu -> [(t, "comm/pid(prio)")]
    for line in lines:
        m = LINE.match(line)
        if not m:
            continue
        cpu, t, ev, rest = int(m.group(3)), float(m.group(4)), m.group(5), m.group(6)
        busy = running.get(cpu)
        if cpu in last_event and busy and not busy.startswith("swapper") and t - last_event[cpu] > thr:
            silences.append((last_event[cpu], cpu, t - last_event[cpu], busy))
        last_event[cpu] = t
        if ev == "sched_switch":
            s = SWITCH.search(rest)
            if not s:
                continue
            prev_pid, prev_prio, prev_state = int(s.group(2)), int(s.group(3)), s.group(4)
            nxt = "%s/%s(p%s)" % (s.group(5), s.group(6), s.group(7))
            running[cpu] = nxt
            history[cpu].append((t, nxt))
            if prev_prio < RT_PRIO and prev_state.startswith("R"):
                runnable[prev_pid] = t
            since = runnable.pop(int(s.group(6)), None)
            if since is not None and t - since > thr:
                waits.append((since, int(s.group(6)), s.group(5), cpu, t - since))
        elif ev == "sched_wakeup":
            w = WAKEUP.search(rest)
            if w and int(w.group(3)) < RT_PRIO:
                runnable.setdefault(int(w.group(2)), t)
    return silences, waits, history


def ran_during(history, t0, t1):
    """What ran on each CPU between t0 and t1 [s]: {cpu: Counter(task -> s)}."""
    out = {}
    for cpu, h in history.items():
        times = [x[0] for x in h]
        i = max(bisect.bisect_right(times, t0) - 1, 0)
        c = collections.Counter()
        while i < len(h) and h[i][0] < t1:
            a = max(h[i][0], t0)
            b = min(h[i + 1][0] if i + 1 < len(h) else t1, t1)
            if b > a:
                c[h[i][1]] += b - a
            i += 1
        out[cpu] = c
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ms", type=float, default=6.0,
                    help="report stalls longer than this [ms]; above the kernel's tick (default 6)")
    ap.add_argument("--buffer-mb", type=float, default=32.0,
                    help="trace buffer per CPU [MB]; about 20 s of a loaded real-time run (default 32)")
    ap.add_argument("--blocked", action="store_true",
                    help="also report the real-time tasks' uninterruptible waits by kernel function")
    ap.add_argument("--keep", help="also write the raw trace to this file")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- the command to run")
    a = ap.parse_args(argv)
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not cmd:
        ap.error("give the command after --")
    if not 0 < a.ms < 1e4:
        ap.error("--ms must be between 0 and 10000")
    if not 1 <= a.buffer_mb <= 1024:
        ap.error("--buffer-mb must be between 1 and 1024")
    if os.geteuid() != 0:
        sys.exit("trace_stalls: needs root (ftrace)")
    inst = open_instance(a.buffer_mb, a.blocked)
    steal0, t0 = steal_ticks(), time.monotonic()
    _write(os.path.join(inst, "tracing_on"), "1")
    try:
        rc = subprocess.call(cmd)
    finally:
        _write(os.path.join(inst, "tracing_on"), "0")
    steal1, t1 = steal_ticks(), time.monotonic()
    with open(os.path.join(inst, "trace"), errors="replace") as f:
        lines = f.readlines()
    if a.keep:
        with open(a.keep, "w") as f:
            f.writelines(lines)
    _write(os.path.join(inst, "trace"), "")
    set_blocked_trigger(inst, False)
    silences, waits, history = parse(lines, a.ms)
    hz = os.sysconf("SC_CLK_TCK")
    print("traced %.1f s, %d events; steal per CPU: %s" % (
        t1 - t0, len(lines), ", ".join("cpu%d %.0f ms" % (c, (steal1[c] - steal0.get(c, 0)) * 1000.0 / hz)
                                       for c in sorted(steal1))))
    print("%d cpu silences and %d rt waits longer than %.1f ms" % (len(silences), len(waits), a.ms))
    for t, cpu, d, busy in silences:
        # the phase of the silence's end in a 100 ms period: ends bunched at one phase
        # point at a periodic cause outside the guest (a host's CPU quota period is 100 ms)
        print("  %.6f cpu silent  cpu%d %7.2f ms  (running %s: no timer interrupt either; ends at %5.1f ms "
              "of 100)" % (t, cpu, d * 1e3, busy, ((t + d) % 0.1) * 1e3))
    for t, pid, comm, cpu, d in waits:
        ran = ran_during(history, t, t + d)
        print("  %.6f rt wait     %s/%d %7.2f ms, then on cpu%d; meanwhile %s" % (
            t, comm, pid, d * 1e3, cpu, "; ".join(
                "cpu%d: %s" % (c, ", ".join("%s %.1f ms" % (k, v * 1e3) for k, v in ran[c].most_common(3)))
                for c in sorted(ran))))
    if a.blocked:
        waits_by = blocked_waits(lines)
        print("uninterruptible waits of real-time tasks (%d kinds):" % len(waits_by))
        for (task, site), w in sorted(waits_by.items(), key=lambda kv: -sum(kv[1])):
            w = sorted(w)
            print("  %-22s %-26s n=%5d  total %8.1f ms  p99 %6.2f ms  max %6.2f ms" % (
                task, site, len(w), sum(w) * 1e3, w[int(0.99 * (len(w) - 1))] * 1e3, w[-1] * 1e3))
    return rc


if __name__ == "__main__":
    sys.exit(main())
