"""Benchmark of the hardware-in-the-loop harness (hil/).

(1) lock-step, whole protocol stack at 1 kHz: realtime factor (simulated s / wall s of
    the hopping phase) of the default 6 s scenario, median of N interleaved rounds,
    against the 20x target; baselines measured in the same rounds: everything
    interpreted (``ROBBIT_ACCEL=0``, in a process of its own), the logs formatted
    inline instead of in the log writer process, python-can's own ``virtual``
    interface instead of the in-process lock-step pair, and the bare plant alone
    (Plant.advance per 1 ms, a bang-bang brake, no devices);
(2) real time at 1 kHz (controller in its own process on slcan + pty): control period
    error p50 / p99 and the delay from brake command to engagement (median, p95);
(3) transferred impulse against the limit (median and p95 over the hops of the default
    scenario) for several values of the controller's latency compensation.

Writes benchmarks/results/hil.json. Not part of the test suite.

    .venv/bin/python benchmarks/bench_hil.py [--repeat 3] [--duration 6] [--latencies 0,20,40,50]
                                             [--no-realtime] [--rt-attempts 3]
"""

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import hil.realtime as hil_realtime  # noqa: E402
from sim_plant import accel  # noqa: E402
from hil.lockstep import run_lockstep  # noqa: E402
from hil.realtime import brake_delays  # noqa: E402
from hil.scenario import Scenario  # noqa: E402
from hil.summary import percentile  # noqa: E402

TARGET_FACTOR = 20.0
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "hil.json")


def _timing(folder):
    with open(os.path.join(folder, "timing.json")) as f:
        return json.load(f)


_INTERPRETED = """
import json, sys
sys.path.insert(0, %r)
from hil.lockstep import run_lockstep
from hil.scenario import Scenario
from sim_plant import accel
_, summary = run_lockstep(Scenario(duration_s=%r), folder=%r, progress=False, plots=False)
assert set(accel.loaded().values()) == {"source"}, accel.loaded()
print(json.dumps(summary["hops"]))
"""


def lockstep_run_factor(folder, duration_s, log_writer="auto", interpreted=False, **kw):
    """Realtime factor of one run (simulated s / wall s of the hopping phase).
    ``interpreted``: in a process of its own with the compiled modules off."""
    if interpreted:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        out = subprocess.run([sys.executable, "-c", _INTERPRETED % (root, duration_s, folder)], check=True,
                             capture_output=True, text=True, env=dict(os.environ, ROBBIT_ACCEL="0")).stdout
        summary = {"hops": json.loads(out.splitlines()[-1])}
    else:
        _, summary = run_lockstep(Scenario(duration_s=duration_s, **kw), folder=folder, progress=False,
                                  plots=False, log_writer=log_writer)
    t = _timing(folder)
    return duration_s / t["wall_s"], t["total_wall_s"], summary


VARIANTS = (  # name, lockstep_run_factor keywords
    ("lock-step pair (whole stack)", {}),
    ("  same, interpreted (ROBBIT_ACCEL=0)", {"interpreted": True}),
    ("  same, logs written inline", {"log_writer": "inline"}),
    ("python-can virtual (whole stack)", {"can_interface": "virtual"}),
)


def lockstep_factors(root, duration_s, repeat):
    """Every variant once per round, ``repeat`` rounds (interleaved, so that a change
    of the machine's speed during the benchmark hits all variants alike)."""
    out = {name: {"factors": [], "totals": []} for name, _ in VARIANTS}
    folder = None
    for i in range(repeat):
        for j, (name, kw) in enumerate(VARIANTS):
            f = os.path.join(root, "ls%d_%d" % (j, i))
            factor, total, summary = lockstep_run_factor(f, duration_s, **kw)
            out[name]["factors"].append(factor)
            out[name]["totals"].append(total)
            out[name]["hops"] = summary["hops"]
            if j == 0:
                folder = f
    for r in out.values():
        r["factor_median"] = statistics.median(r["factors"])
        r["total_wall_s_median"] = statistics.median(r.pop("totals"))
    return out, folder


def bare_plant_factor(duration_s, repeat):
    """The plant alone as the HIL steps it: one advance per 1 ms at plant_dt_s = 2e-4."""
    from sim_plant.physics import Plant

    factors = []
    for _ in range(repeat):
        p = Plant(dt_s=2e-4)
        p.advance(1e-3, 0.0)  # compile / load the numba cache outside the timing
        n = int(round(duration_s * 1000))
        block_until = -1
        t0 = time.perf_counter()
        for k in range(n):
            torque = 0.16 if block_until < 0 else 0.0
            p.advance(1e-3, torque)
            if block_until < 0 and p.rel_speed_rad_s >= 59.0:
                p.set_block(True)
                block_until = k + 100
            elif block_until >= 0 and k >= block_until:
                p.set_block(False)
                block_until = -1
        factors.append(duration_s / (time.perf_counter() - t0))
    return {"factor_median": statistics.median(factors), "factors": factors}


def lockstep_brake_delays_ms(folder):
    """Brake command (ticks.csv) to plant engagement (hops.csv), both on the run's time."""
    import csv

    with open(os.path.join(folder, "hops.csv"), newline="") as f:
        eng = [float(r["t_s"]) for r in csv.DictReader(f)]
    return [d * 1e3 for d in brake_delays(os.path.join(folder, "ticks.csv"), 0.0, eng)]


def realtime_run(root, duration_s):
    captured = {}
    real = hil_realtime.brake_delays

    def capture(*a, **kw):
        d = real(*a, **kw)
        captured["delays_s"] = d
        return d

    hil_realtime.brake_delays = capture
    folder = os.path.join(root, "run")
    try:
        _, summary = hil_realtime.run_realtime_hil(Scenario(duration_s=duration_s, clock="realtime"),
                                                   folder=folder, plots=False, progress=False)
    finally:
        hil_realtime.brake_delays = real
    t = _timing(folder)
    delays_ms = [d * 1e3 for d in captured.get("delays_s", [])]
    return {
        "period_error_p50_us": t.get("period_error_p50_us"),
        "period_error_p99_us": t.get("period_error_p99_us"),
        "period_error_max_us": t.get("period_error_max_us"),
        "ticks": t.get("ticks"),
        "brake_command_to_engagement_ms": {"n": len(delays_ms), "median": statistics.median(delays_ms)
                                           if delays_ms else None, "p95": percentile(delays_ms, 95)},
        "hops": summary["hops"],
        "faults": [(f["fault"], f["t_s"]) for f in summary["faults"]],
    }


def impulse_errors(root, duration_s, latency_ms):
    folder = os.path.join(root, "lat_%g" % latency_ms)
    _, s = run_lockstep(Scenario(duration_s=duration_s, brake_latency_ms=latency_ms), folder=folder,
                        progress=False, plots=False)
    err = [v - s["impulse_limit_Nms"] for v in s["hop_impulses_Nms"]]
    delays = lockstep_brake_delays_ms(folder)
    return {"latency_ms": latency_ms, "hops": s["hops"], "faults": len(s["faults"]),
            "error_median_Nms": statistics.median(err) if err else None,
            "error_p95_abs_Nms": percentile([abs(e) for e in err], 95),
            "error_median_pct": 100.0 * statistics.median(err) / s["impulse_limit_Nms"] if err else None,
            "brake_delay_median_ms": statistics.median(delays) if delays else None,
            "mean_speed_m_per_s": s["mean_speed_m_per_s"]}


def _parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=6.0, help="scenario duration [s]")
    ap.add_argument("--latencies", default="0,20,40,50",
                    help="latency compensation values [ms]; ControllerConfig allows 0..50")
    ap.add_argument("--no-realtime", action="store_true")
    ap.add_argument("--rt-attempts", type=int, default=3, help="real-time runs tried until one has no fault")
    ap.add_argument("--busy-core", action="store_true",
                    help="section (1) with a busy-looping process pinned to the second CPU and the benchmark to "
                         "the first: what a neighbour's load on this 2-core machine costs")
    ap.add_argument("--out", default=RESULTS)
    return ap.parse_args(argv)


def main(argv=None):
    args = _parse(argv)
    cmd = ".venv/bin/python benchmarks/bench_hil.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print("reproduce: %s" % cmd.strip())
    print("host: %s, %d CPUs, python %s, load average %s" % (platform.machine(), os.cpu_count(),
                                                             platform.python_version(), os.getloadavg()))
    res = {"command": cmd.strip(), "duration_s": args.duration, "repeat": args.repeat,
           "load_average": os.getloadavg()}
    with tempfile.TemporaryDirectory(prefix="bench_hil_") as root:
        run_lockstep(Scenario(duration_s=0.2), folder=os.path.join(root, "warm"), progress=False, plots=False)
        res["lockstep"], ls_folder = _section_lockstep(root, args)
        res["busy_core"] = bool(args.busy_core)
        if not args.no_realtime:
            res["realtime"] = _section_realtime(root, args)
        res["impulse_vs_latency"], res["brake_model"] = _section_impulse(root, args, ls_folder)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(res, f, indent=2, sort_keys=True)
        f.write("\n")
    print("\nwrote %s" % args.out)
    return 0


def _section_lockstep(root, args):
    """(1) the lock-step factors of every variant and the bare plant, printed; returns
    the result dict and the folder of the compiled pair's last run."""
    spinner = _busy_core() if args.busy_core else None
    try:
        variants, ls_folder = lockstep_factors(root, args.duration, args.repeat)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()
            os.sched_setaffinity(0, spinner.affinity_before)
    ls, interp, inline, vi = (variants[name] for name, _ in VARIANTS)
    bare = bare_plant_factor(args.duration, args.repeat)
    r = {"lockstep_pair": ls, "lockstep_pair_interpreted": interp,
         "lockstep_pair_inline_logs": inline, "python_can_virtual": vi,
         "bare_plant": bare, "target_factor": TARGET_FACTOR, "compiled_modules": accel.loaded(),
         "ratio_lockstep_to_interpreted": ls["factor_median"] / interp["factor_median"],
         "ratio_lockstep_to_inline_logs": ls["factor_median"] / inline["factor_median"],
         "ratio_lockstep_to_virtual": ls["factor_median"] / vi["factor_median"],
         "ratio_lockstep_to_bare_plant": ls["factor_median"] / bare["factor_median"]}
    print("\n(1) lock-step, %g s default scenario, %d interleaved rounds%s"
          % (args.duration, args.repeat, ", the other CPU kept busy" if args.busy_core else ""))
    print("  %-34s %10s %8s %8s %10s" % ("", "median", "min", "max", "vs target"))
    for name, v in list(variants.items()) + [("bare plant (no devices)", bare)]:
        print("  %-34s %9.1fx %7.1fx %7.1fx %10.2f" % (name, v["factor_median"], min(v["factors"]),
                                                     max(v["factors"]), v["factor_median"] / TARGET_FACTOR))
    print("  lock-step / interpreted = %.2f, / inline logs = %.2f, / virtual = %.2f, / bare plant = %.3f;"
          " start-up + run wall %.2f s" % (r["ratio_lockstep_to_interpreted"], r["ratio_lockstep_to_inline_logs"],
                                          r["ratio_lockstep_to_virtual"], r["ratio_lockstep_to_bare_plant"],
                                          ls["total_wall_s_median"]))
    compiled = sorted(n for n, st in r["compiled_modules"].items() if st == "compiled")
    print("  compiled modules (sim_plant/accel.py): %s" % (", ".join(compiled) or "none: run robbit accel build"))
    return r, ls_folder


def _section_realtime(root, args):
    """(2) a real-time run: on a shared host one can fault (overrun, start-up races), so
    the first clean one of ``--rt-attempts`` is kept and every attempt reported."""
    attempts = []
    for i in range(args.rt_attempts):
        rt = realtime_run(os.path.join(root, "rt%d" % i), args.duration)
        attempts.append({"faults": rt["faults"], "hops": rt["hops"],
                         "period_error_p99_us": rt["period_error_p99_us"]})
        if not rt["faults"]:
            break
    rt["attempts"] = attempts
    b = rt["brake_command_to_engagement_ms"]
    print("\n(2) real time, %g s, 1 kHz (load average %.2f)" % (args.duration, os.getloadavg()[0]))
    print("  period error p50 %s us, p99 %s us, max %s us over %s ticks"
          % (rt["period_error_p50_us"], rt["period_error_p99_us"], rt["period_error_max_us"], rt["ticks"]))
    print("  brake command -> engagement: median %s ms, p95 %s ms (n = %d); hops %d, faults %s"
          % (_f(b["median"]), _f(b["p95"]), b["n"], rt["hops"], rt["faults"] or "none"))
    for i, a in enumerate(attempts):
        print("  attempt %d: hops %d, p99 %s us, faults %s" % (i + 1, a["hops"], a["period_error_p99_us"],
                                                               a["faults"] or "none"))
    return rt


def _section_impulse(root, args, ls_folder):
    """(3) transferred impulse against the limit for each latency compensation, and the
    brake model's delays, printed; returns (rows, brake model dict)."""
    from sim_plant.brake_emulator import ServoParams

    lats = [float(v) for v in args.latencies.split(",") if v.strip()]
    rows = [impulse_errors(root, args.duration, lat) for lat in lats]
    sp = ServoParams(engage_travel_deg=Scenario().servo_travel_deg)
    travel_ms = sp.engage_travel_deg * sp.us_per_deg / 1000.0
    pin_wait_ms = (2 * 3.141592653589793 / 3) / 59.0 * 1e3  # 1/3 rev at the trigger speed
    model = {"servo_travel_deg": sp.engage_travel_deg, "servo_travel_ms": travel_ms,
             "servo_pulse_period_ms": sp.pulse_period_us / 1000.0,
             "pin_wait_max_ms_at_59_rad_s": pin_wait_ms,
             "lockstep_brake_delay_ms": lockstep_brake_delays_ms(ls_folder)}
    print("\n(3) transferred impulse vs limit (%g Nms), default %g s scenario, lock-step"
          % (Scenario().impulse_limit_Nms, args.duration))
    print("  brake model: servo travel %d deg = %.0f ms (+ up to %.0f ms pulse period), pin wait <= %.0f ms"
          % (sp.engage_travel_deg, travel_ms, sp.pulse_period_us / 1000.0, pin_wait_ms))
    print("  %-14s %5s %16s %10s %18s %16s %10s" % ("compensation", "hops", "error median", "(%)",
                                                   "|error| p95", "brake delay med", "speed"))
    for r in rows:
        print("  %11g ms %5d %+13.5f Nms %+9.1f%% %14.5f Nms %13s ms %7.3f m/s"
              % (r["latency_ms"], r["hops"], r["error_median_Nms"], r["error_median_pct"],
                 r["error_p95_abs_Nms"], _f(r["brake_delay_median_ms"]), r["mean_speed_m_per_s"]))
    return rows, model


def _busy_core():
    """A process looping on CPU 1 while this one (and what it starts) runs on CPU 0."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit("--busy-core needs two CPUs, this process may use %s" % cpus)
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    os.sched_setaffinity(spinner.pid, {cpus[1]})
    spinner.affinity_before = set(cpus)
    os.sched_setaffinity(0, {cpus[0]})
    return spinner


def _f(v):
    return "-" if v is None else "%.1f" % v


if __name__ == "__main__":
    sys.exit(main())
