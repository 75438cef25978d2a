"""Benchmark: the impulse each hop transfers against the limit, per brake strategy.

Lock-step HIL (the whole protocol stack, the plant's own record of each engagement),
6 s from rest, over the experiment's control range: motor torque 0.1-0.3 Nm, dzeta_lim
0.04-0.07 Nms, the servo's travel time at 70 %, 100 % and 130 % of the model's (its
speed, us per degree), the pin phase random (each run's seed puts the pins elsewhere).

Strategies, every run of the grid for each:
- ``none``: today's controller, no compensation (torque off from the brake command);
- ``comp``: today's latency compensation (``brake_latency_ms``, --comp-ms);
- ``hold``: the speed hold (``speed_hold = 1``, firmware/speed_hold.py), pin probe first;
- ``hold_noprobe`` (only when asked for): the hold without the probe (the first hop
  does not know where the pins are and coasts once the block is in).

Torque convention: the controls are MOTOR torques (the lab's and the drive's, as the
controller's ``motor_torque_Nm``); the full-model comparison takes the flywheel torque,
through firmware.config.flywheel_torque_Nm (the one conversion).

Per strategy: the error of every hop's impulse (eq. 9 with the plant's relative speed
as the pin meets the block) against dzeta_lim, pooled over all runs: median, p95 of
|error|, share within 1 %; the longest torque against an engaged block; faults. And the
gait: mean speed and impulse per distance (second half), against the full model from
rest with exact impulses (the paper's assumption, `analysis.reduced.simulate`, same
pause law): the mean relative difference per control.

Writes benchmarks/results/impulse.json (or --out NAME there). Not part of the test suite.

    .venv/bin/python benchmarks/bench_impulse.py [--torques 0.1,0.15,0.2,0.25,0.3]
        [--limits 0.04,0.05,0.06,0.07] [--servo 0.7,1.0,1.3] [--seeds 1] [--jobs 2]
        [--comp-ms 40] [--duration 6]
"""

import argparse
import json
import multiprocessing
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hil.summary import percentile  # noqa: E402

GEAR = 2.4  # motor turns per flywheel turn (Table I robot, firmware/config.py default)
SERVO_US_PER_DEG = 3167  # the servo model's speed (sim_plant/brake_emulator.ServoParams)
RESULTS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
STRATEGIES = ("none", "comp", "hold", "hold_noprobe")


def flywheel_torque_Nm(motor_torque_Nm):
    """The flywheel torque [Nm] of a motor torque [Nm], through the default gear."""
    from firmware.config import flywheel_torque_Nm as convert

    return convert(motor_torque_Nm, GEAR)


def _run(job):
    from hil.lockstep import run_lockstep
    from hil.scenario import Scenario

    strategy, motor_Nm, limit, servo, seed, comp_ms, duration = job
    ctl = {}
    if strategy in ("hold", "hold_noprobe"):
        ctl["speed_hold"] = 1
    sc = Scenario(motor_torque_Nm=motor_Nm, impulse_limit_Nms=limit, duration_s=duration,
                  seed=seed, brake_latency_ms=comp_ms if strategy == "comp" else 0.0,
                  servo_us_per_deg=int(round(SERVO_US_PER_DEG * servo)), controller=ctl,
                  find_pins=strategy != "hold_noprobe")
    with tempfile.TemporaryDirectory() as d:
        _, s = run_lockstep(sc, folder=d, progress=False, plots=False, log_writer="inline")
    return dict(strategy=strategy, motor_torque_Nm=motor_Nm, impulse_limit_Nms=limit, servo_scale=servo,
                seed=seed, hops=s["hops"], hop_impulses_Nms=s["hop_impulses_Nms"],
                mean_speed_m_per_s=s["mean_speed_m_per_s"], impulse_per_distance_Ns=s["impulse_per_distance_Ns"],
                driven_ms=s["driven_against_block_max_ms"], driven_stretches=s["driven_against_block_stretches"],
                faults=len(s["faults"]))


def _model(job):
    from analysis.reduced.simulate import simulate

    motor_Nm, limit, duration = job
    r = simulate(model="full", flywheel_torque_Nm=flywheel_torque_Nm(motor_Nm), impulse_limit_Nms=limit,
                 duration_s=duration, resume="pause", pause_s=0.1)
    return (motor_Nm, limit), (r["mean_speed_m_per_s"], r["impulse_per_distance_Ns"])


def _rel(a, b):
    if a is None or b is None or not b:
        return None
    return abs(a - b) / abs(b)


def summarize(runs, models):
    table = {}
    for strat in STRATEGIES:
        rs = [r for r in runs if r["strategy"] == strat]
        if not rs:
            continue
        errs, errs_later = [], []
        for r in rs:
            e = [(i - r["impulse_limit_Nms"]) / r["impulse_limit_Nms"] * 100.0 for i in r["hop_impulses_Nms"]]
            errs += e
            errs_later += e[1:]
        abs_e = [abs(e) for e in errs]
        dv = [_rel(r["mean_speed_m_per_s"], models[(r["motor_torque_Nm"], r["impulse_limit_Nms"])][0]) for r in rs]
        di = [_rel(r["impulse_per_distance_Ns"], models[(r["motor_torque_Nm"], r["impulse_limit_Nms"])][1])
              for r in rs]
        dv = [v for v in dv if v is not None]
        di = [v for v in di if v is not None]
        ipd = [r["impulse_per_distance_Ns"] for r in rs if r["impulse_per_distance_Ns"] is not None]
        table[strat] = dict(
            runs=len(rs), hops=len(errs),
            error_median_pct=round(statistics.median(errs), 3),
            error_p95_abs_pct=round(percentile(abs_e, 95), 3),
            error_max_abs_pct=round(max(abs_e), 3),
            within_1pct=round(sum(1 for e in abs_e if e <= 1.0) / len(abs_e), 4),
            error_p95_abs_pct_after_first_hop=round(percentile([abs(e) for e in errs_later], 95), 3),
            driven_max_ms=max(r["driven_ms"] for r in rs),
            runs_driven_over_1ms=sum(1 for r in rs if r["driven_ms"] > 1.0 + 1e-9),
            faults=sum(r["faults"] for r in rs),
            mean_speed_m_per_s=round(statistics.mean(r["mean_speed_m_per_s"] for r in rs), 4),
            impulse_per_distance_Ns_median=round(statistics.median(ipd), 4) if ipd else None,
            speed_vs_model_mean_rel=round(statistics.mean(dv), 4) if dv else None,
            impulse_per_distance_vs_model_mean_rel=round(statistics.mean(di), 4) if di else None,
        )
    return table


def print_table(table, models):
    cols = ("strategy", "runs", "hops", "err median %", "|err| p95 %", "|err| max %", "within 1 %",
            "p95 after hop 1 %", "driven max ms", "runs driven >1 ms", "faults", "speed m/s",
            "I/dist Ns", "speed vs model", "I/dist vs model")
    print("| " + " | ".join(cols) + " |")
    print("|" + " --- |" * len(cols))
    for strat, t in table.items():
        print("| %s | %d | %d | %+.2f | %.2f | %.2f | %.1f %% | %.2f | %.1f | %d | %d | %.3f | %s | %s | %s |" % (
            strat, t["runs"], t["hops"], t["error_median_pct"], t["error_p95_abs_pct"], t["error_max_abs_pct"],
            100 * t["within_1pct"], t["error_p95_abs_pct_after_first_hop"], t["driven_max_ms"],
            t["runs_driven_over_1ms"], t["faults"], t["mean_speed_m_per_s"], t["impulse_per_distance_Ns_median"],
            "%.1f %%" % (100 * t["speed_vs_model_mean_rel"]) if t["speed_vs_model_mean_rel"] is not None else "-",
            "%.1f %%" % (100 * t["impulse_per_distance_vs_model_mean_rel"])
            if t["impulse_per_distance_vs_model_mean_rel"] is not None else "-"))
    sp = [v[0] for v in models.values()]
    print("full model, exact impulses: mean speed %.3f m/s over %d controls" % (statistics.mean(sp), len(sp)))


def gait_table(runs, models):
    """Per control (means over the servo variants): speed and impulse per distance of
    today's controller and of the hold, beside the exact-impulse model from rest."""
    rows = []
    for (T, D), (v_m, i_m) in sorted(models.items()):
        row = [T, D]
        for strat in ("none", "hold"):
            rs = [r for r in runs if r["strategy"] == strat and r["motor_torque_Nm"] == T
                  and r["impulse_limit_Nms"] == D]
            v = [r["mean_speed_m_per_s"] for r in rs]
            i = [r["impulse_per_distance_Ns"] for r in rs if r["impulse_per_distance_Ns"] is not None]
            row += [statistics.mean(v) if v else None, statistics.mean(i) if i else None]
        rows.append(row + [v_m, i_m])
    return rows


def print_gait(rows):
    print("| motor T [Nm] | dzeta_lim [Nms] | speed none | speed hold | speed model | I/dist none [Ns] "
          "| I/dist hold [Ns] | I/dist model [Ns] |")
    print("|" + " ---: |" * 8)
    f = lambda v, fmt: "-" if v is None else fmt % v  # noqa: E731
    for T, D, vn, inn, vh, ih, vm, im in rows:
        print("| %.2f | %.3f | %s | %s | %s | %s | %s | %s |" % (
            T, D, f(vn, "%.3f"), f(vh, "%.3f"), f(vm, "%.3f"), f(inn, "%.3f"), f(ih, "%.3f"), f(im, "%.3f")))
    closer_v = sum(1 for r in rows if None not in (r[2], r[4], r[6]) and abs(r[4] - r[6]) < abs(r[2] - r[6]))
    closer_i = sum(1 for r in rows if None not in (r[3], r[5], r[7]) and abs(r[5] - r[7]) < abs(r[3] - r[7]))
    print("hold closer to the model than none: speed %d of %d controls, impulse per distance %d of %d"
          % (closer_v, len(rows), closer_i, len(rows)))


def _floats(text):
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError("expected comma-separated numbers, got %r" % text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--torques", type=_floats, default=[0.1, 0.15, 0.2, 0.25, 0.3], help="MOTOR torques [Nm]")
    ap.add_argument("--limits", type=_floats, default=[0.04, 0.05, 0.06, 0.07], help="impulse limits [Nms]")
    ap.add_argument("--servo", type=_floats, default=[0.7, 1.0, 1.3], help="servo travel time scales")
    ap.add_argument("--seeds", type=int, default=1, help="runs (pin phases) per grid point")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--comp-ms", type=float, default=40.0, help="today's compensation: brake_latency_ms [ms]")
    ap.add_argument("--duration", type=float, default=6.0, help="run length [s]")
    ap.add_argument("--strategies", default="none,comp,hold",
                    help="subset of none,comp,hold,hold_noprobe (the hold without the pin probe)")
    ap.add_argument("--out", default=None, help="results file name in benchmarks/results (impulse.json)")
    args = ap.parse_args(argv)
    strategies = [s for s in args.strategies.split(",") if s]
    for s in strategies:
        if s not in STRATEGIES:
            ap.error("unknown strategy %r; known: %s" % (s, ", ".join(STRATEGIES)))
    jobs, k = [], 0
    for T in args.torques:
        for D in args.limits:
            for sv in args.servo:
                for _ in range(args.seeds):
                    k += 1  # the same seed (pin phase) for every strategy at a grid point
                    for strat in strategies:
                        jobs.append((strat, T, D, sv, k, args.comp_ms, args.duration))
    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        models = dict(pool.map(_model, [(T, D, args.duration) for T in args.torques for D in args.limits]))
        runs = pool.map(_run, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    table = summarize(runs, models)
    print_table(table, models)
    gait = gait_table(runs, models)
    if "none" in strategies and "hold" in strategies:
        print()
        print_gait(gait)
    print("%d runs in %.0f s" % (len(runs), wall))
    os.makedirs(RESULTS_DIR, exist_ok=True)
    name = "impulse.json" if args.out is None else args.out
    with open(os.path.join(RESULTS_DIR, name), "w") as f:
        json.dump(dict(args=vars(args), table=table, gait=gait, runs=runs,
                       model={"%g,%g" % k: v for k, v in models.items()}, wall_s=round(wall, 1)), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
