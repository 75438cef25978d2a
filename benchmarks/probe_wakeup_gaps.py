"""How long a real-time sleeper on this machine can go unscheduled, and whether the
hypervisor took the time (steal in /proc/stat): the machine's share of the real-time
tests' rare overruns (issue 16).

    .venv/bin/python -m tests.load --per-core 2 --mb 64 --seconds 70 &
    .venv/bin/python benchmarks/probe_wakeup_gaps.py --seconds 60

A thread at SCHED_FIFO (where granted) sleeps 1 ms at a time; every wake-up later than
``--gap-ms`` is listed with the steal ticks (1/USER_HZ s) counted across it.
"""

import argparse
import os
import time


def steal_ticks():
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="probe duration, s (default 60)")
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (default 50)")
    ap.add_argument("--gap-ms", type=float, default=5.0, help="report wake-ups later than this, ms (default 5)")
    a = ap.parse_args(argv)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.priority))
        policy = "SCHED_FIFO %d" % a.priority
    except (PermissionError, OSError) as e:
        policy = "SCHED_OTHER (FIFO refused: %s)" % e
    end = time.monotonic() + a.seconds
    last, s_last = time.monotonic(), steal_ticks()
    gaps, n = [], 0
    while time.monotonic() < end:
        time.sleep(0.001)
        now, s = time.monotonic(), steal_ticks()
        n += 1
        if now - last > a.gap_ms / 1000.0:
            gaps.append((now - last, s - s_last))
        last, s_last = now, s
    with_steal = sum(1 for _, st in gaps if st > 0)
    print("policy %s, %.0f s, %d sleeps, load average %.1f" % (policy, a.seconds, n, os.getloadavg()[0]))
    print("wake-ups later than %.1f ms: %d, %d of them with steal ticks" % (a.gap_ms, len(gaps), with_steal))
    for g, st in sorted(gaps, reverse=True)[:15]:
        print("  gap %6.1f ms   steal %d ticks" % (g * 1000, st))


if __name__ == "__main__":
    main()
