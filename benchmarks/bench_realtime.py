"""Control-period error of the real-time runner (host/realtime.py) at 1 kHz: p50, p99
and max of |period - 1 ms|, with and without a competing load (``tests/load.py``: two
memory-hungry busy processes per core), as SCHED_OTHER and as SCHED_FIFO with locked
memory (``request_realtime``; refused without the rights: the row says so).

Each case runs in its own process (the scheduling policy is per thread) and ticks a
loop that does the work of a controller tick (~50 us of Python); the cases are
interleaved over ``--repeat`` rounds, so that the machine's other load falls on all.

    .venv/bin/python benchmarks/bench_realtime.py [--seconds 5] [--repeat 3] [--priority 40] [--spin-us N]

Target (issue 16): p99 <= 200 us with the load, where real-time scheduling is granted.
"""

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

CHILD = r"""
import json, sys, time
from host.realtime import request_realtime, run_realtime, drop_realtime

class WorkLoop:
    # about the controller tick's share of a period: decode, step, encode
    def begin(self): pass
    def tick(self):
        x = 0
        for i in range(400):
            x += i * i
        return x
    def safe(self): pass

prio, seconds, spin = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]) or None
got = request_realtime(prio) if prio else {"policy": "SCHED_OTHER", "priority": 0, "memory_locked": False, "errors": []}
stats = run_realtime(WorkLoop(), 1000, duration_s=seconds, spin_us=spin)
s = stats.summary()
s["realtime"] = got
s["loop"] = stats.loop
print(json.dumps(s))
"""


GAPS = r"""
import json, os, sys, time
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[1])))
gaps = []
for _ in range(4):  # 0.8 s of spinning at a time: under the kernel's 95 % RT throttling
    end = time.monotonic_ns() + 800_000_000
    last = time.monotonic_ns()
    while last < end:
        now = time.monotonic_ns()
        if now - last > 50_000:
            gaps.append(now - last)
        last = now
    time.sleep(0.3)
gaps.sort()
print(json.dumps({"gaps_over_50us": len(gaps), "largest_us": [round(g / 1e3) for g in gaps[-5:]]}))
"""


def _gaps(prio):
    """A SCHED_FIFO process that only spins and notes when it did not run for > 50 us:
    what the host (hypervisor, interrupts) takes, whatever our code does."""
    out = subprocess.run([sys.executable, "-c", GAPS, str(prio)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def _case(prio, seconds, spin):
    out = subprocess.run([sys.executable, "-c", CHILD, str(prio), str(seconds), str(spin)], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    from tests.load import busy_load

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="run length per case [s]")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    ap.add_argument("--priority", type=int, default=40, help="SCHED_FIFO priority of the RT cases")
    ap.add_argument("--spin-us", type=int, default=0,
                    help="spin before each deadline [us] (default 0: the runner's own, learned)")
    ap.add_argument("--per-core", type=int, default=2, help="busy processes per CPU in the loaded cases")
    ap.add_argument("--json", default=None, help="write the results here too")
    a = ap.parse_args(argv)
    cases = [("SCHED_OTHER", 0, False), ("SCHED_OTHER", 0, True), ("SCHED_FIFO", a.priority, False),
             ("SCHED_FIFO", a.priority, True)]
    runs = {c: [] for c in cases}
    load0 = os.getloadavg()  # the machine's own load (shared), before ours
    for _ in range(a.repeat):
        for c in cases:
            name, prio, loaded = c
            if loaded:
                with busy_load(per_core=a.per_core):
                    runs[c].append(_case(prio, a.seconds, a.spin_us))
            else:
                runs[c].append(_case(prio, a.seconds, a.spin_us))
    rows = []
    print("load average (1/5/15 min) before: %s, at the end: %s" % (" ".join("%.2f" % x for x in load0),
                                                                    " ".join("%.2f" % x for x in os.getloadavg())))
    print("%-12s %-7s %7s %9s %9s %9s %7s %6s %7s  %s" % ("policy", "load", "ticks", "p50 us", "p99 us", "max us",
                                                         "spin us", "cpu", "missed", "granted"))
    for c in cases:
        name, prio, loaded = c
        rs = runs[c]
        p99s = sorted(r["period_error_p99_us"] for r in rs)
        row = {"policy": name, "priority": prio, "load_per_core": a.per_core if loaded else 0,
               "ticks": sum(r["ticks"] for r in rs),
               "p50_us": sorted(r["period_error_p50_us"] for r in rs)[len(rs) // 2],
               "p99_us_median": p99s[len(p99s) // 2], "p99_us_worst": p99s[-1],
               "max_us": max(r["period_error_max_us"] for r in rs),
               "granted": rs[0]["realtime"], "loop": [r["loop"] for r in rs],
               "spin_us_median": sorted(r["loop"]["spin_us"] for r in rs)[len(rs) // 2],
               "cpu_share_max": max(r["loop"]["cpu_share"] for r in rs),
               "missed_deadlines": sum(r["loop"]["missed_deadlines"] for r in rs)}
        rows.append(row)
        g = row["granted"]
        print("%-12s %-7s %7d %9.1f %9.1f %9.1f %7d %6.2f %7d  %s %s%s" % (
            name, "%d/core" % a.per_core if loaded else "none", row["ticks"], row["p50_us"], row["p99_us_median"],
            row["max_us"], row["spin_us_median"], row["cpu_share_max"], row["missed_deadlines"], g["policy"],
            g["priority"], " mlock" if g["memory_locked"] else ""))
    print("p99 per round (loaded, FIFO): %s us" % [round(r["period_error_p99_us"], 1)
                                                   for r in runs[cases[3]]])
    base, rt = rows[1]["p99_us_median"], rows[3]["p99_us_median"]
    print("loaded p99, SCHED_FIFO against SCHED_OTHER in this run: %.3fx (%.1f us / %.1f us)%s"
          % (rt / base if base else float("nan"), rt, base,
             "; target p99 <= 200 us: %s" % ("met" if rt <= 200 else "NOT met") if rows[3]["granted"]["policy"]
             == "SCHED_FIFO" else "; SCHED_FIFO was refused"))
    thr = rows[3]["granted"].get("rt_throttle", {})
    print("kernel RT throttling: %s us of every %s us (%s of a CPU); the loaded FIFO loop took at most %.2f"
          % (thr.get("sched_rt_runtime_us"), thr.get("sched_rt_period_us"), thr.get("rt_share_limit"),
             rows[3]["cpu_share_max"]))
    gaps = _gaps(a.priority) if os.geteuid() == 0 else None
    if gaps:
        print("SCHED_FIFO %d spinning 3.2 s, no load of ours: %d gaps > 50 us, largest %s us"
              % (a.priority, gaps["gaps_over_50us"], gaps["largest_us"]))
    if a.json:
        from atomic_io import write_json_atomic

        write_json_atomic(a.json, {"args": vars(a), "rows": rows, "spin_gaps": gaps,
                                   "loadavg_before": list(load0), "loadavg_after": list(os.getloadavg())})


if __name__ == "__main__":
    main()
